"""The kitchen task families: task lists, ordered credit, Gymnasium conventions and bad input."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import functools
import json
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dcmrl_envs
from dcmrl_envs.kitchen.env import SUBTASK_QPOS, DCMRLKitchenEnv, subtask_complete
from dcmrl_envs.tasks import KITCHEN_SUBTASKS, KitchenTask

KITCHEN_IDS = list(dcmrl_envs.KITCHEN_IDS)


@functools.cache
def offscreen_gl_problem() -> str:
    """Why MuJoCo cannot render offscreen here ('' when it can): a GL context is opened in a child
    process, so a broken driver cannot take the test run down with it."""
    probe = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"
    try:
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, env=os.environ.copy())
    except subprocess.TimeoutExpired:
        return "opening a GL context timed out"
    if done.returncode == 0:
        return ""
    last = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
    return last


@pytest.fixture
def offscreen_gl():
    """Skip (with the reason) where MuJoCo has no offscreen OpenGL, e.g. no EGL on a headless machine."""
    problem = offscreen_gl_problem()
    if problem:
        pytest.skip(
            f"rendering needs offscreen OpenGL for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}), unavailable here: "
            f"{problem}. Install EGL (libegl1) or OSMesa and set MUJOCO_GL=egl|osmesa."
        )

MW, KE, BB, TB, LS, SC, HC = (
    "microwave",
    "kettle",
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
)
# the paper's (SiMPL's) orderings, typed here independently of the shipped JSON
TRAIN = [
    (MW, KE, BB, SC), (MW, BB, TB, SC), (MW, TB, LS, HC), (KE, BB, LS, HC), (MW, BB, HC, TB),
    (KE, TB, LS, SC), (MW, KE, SC, BB), (KE, LS, SC, BB), (MW, KE, BB, TB), (MW, KE, SC, HC),
    (MW, BB, SC, TB), (KE, BB, LS, TB), (MW, KE, TB, LS), (MW, KE, LS, HC), (MW, BB, LS, SC),
    (KE, BB, TB, LS), (MW, LS, SC, HC), (MW, BB, TB, HC), (KE, BB, SC, HC), (BB, TB, SC, LS),
    (MW, KE, LS, SC), (KE, BB, TB, HC), (BB, TB, LS, SC),
]  # fmt: skip
TARGET = [
    (MW, BB, LS, TB), (MW, BB, TB, LS), (KE, BB, LS, SC), (MW, KE, TB, HC), (KE, BB, SC, TB),
    (KE, LS, SC, HC), (KE, BB, TB, SC), (MW, BB, SC, HC), (BB, TB, SC, HC), (MW, KE, BB, HC),
]  # fmt: skip


def set_done(env: DCMRLKitchenEnv, *names: str) -> None:
    """Put the objects of ``names`` at their goals (true state), at rest."""
    for name in names:
        idx, goal = SUBTASK_QPOS[name]
        env.data.qpos[idx] = goal
        env.data.qvel[idx[idx < env.model.nv]] = 0.0
    mujoco.mj_forward(env.model, env.data)


def set_undone(env: DCMRLKitchenEnv, name: str) -> None:
    """Put the object of ``name`` back at its reset value."""
    idx, _ = SUBTASK_QPOS[name]
    env.data.qpos[idx] = env.kitchen.robot_env.init_qpos[idx]
    mujoco.mj_forward(env.model, env.data)


HOLD = np.zeros(9, dtype=np.float32)


def make(tasks) -> DCMRLKitchenEnv:
    return DCMRLKitchenEnv(tasks=[list(t) for t in tasks])


@pytest.fixture(scope="module")
def custom_env():
    env = make([(MW, KE, BB, SC), (LS, SC)])
    yield env
    env.close()


# --------------------------------------------------------------------------- task lists
def test_task_lists_equal_the_papers():
    env_train = gym.make("DCMRLKitchen-train-v0").unwrapped
    env_target = gym.make("DCMRLKitchen-target-v0").unwrapped
    assert [t.subtasks for t in env_train.tasks] == TRAIN
    assert [t.subtasks for t in env_target.tasks] == TARGET
    assert len(TRAIN) == 23 and len(TARGET) == 10
    assert not set(TRAIN) & set(TARGET), "a target ordering is also a training ordering"
    for t in env_train.tasks + env_target.tasks:
        assert isinstance(t, KitchenTask) and len(t.subtasks) == 4 and len(set(t.subtasks)) == 4
    env_train.close()
    env_target.close()


def test_shipped_json_is_package_data():
    from importlib import resources

    data = json.loads(resources.files("dcmrl_envs.kitchen").joinpath("data/kitchen_tasks.json").read_text())
    assert tuple(data["subtasks"]) == KITCHEN_SUBTASKS
    assert [tuple(t) for t in data["train"]] == TRAIN


def test_registered_ids_and_time_limit():
    for env_id in KITCHEN_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 280
        assert spec.entry_point == "dcmrl_envs.kitchen.env:DCMRLKitchenEnv"
        json.loads(spec.to_json())
    env = gym.make("DCMRLKitchen-train-v0", max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(HOLD)[3] for _ in range(3)]
    assert flags == [False, False, True]
    env.close()


def test_spec_json_round_trip():
    env = gym.make("DCMRLKitchen-target-v0")
    spec = gym.envs.registration.EnvSpec.from_json(env.spec.to_json())
    env2 = gym.make(spec)
    assert [t.subtasks for t in env2.unwrapped.tasks] == TARGET
    env.close()
    env2.close()


# --------------------------------------------------------------------------- ordered credit
def test_in_order_completion_credits_each_once_and_terminates(custom_env):
    env = custom_env
    _, info = env.reset(seed=0, options={"task_id": 0})
    assert env.task.subtasks == (MW, KE, BB, SC) and info["completed"] == () and not info["success"]
    _, r, term, trunc, info = env.step(HOLD)
    assert (r, term, info["completed"]) == (0.0, False, ())
    set_done(env, MW)
    _, r, term, _, info = env.step(HOLD)
    assert (r, term, info["completed"]) == (1.0, False, (MW,))
    _, r, _, _, info = env.step(HOLD)  # already credited: no second reward
    assert r == 0.0 and info["completed"] == (MW,)
    set_done(env, KE)
    _, r, _, _, info = env.step(HOLD)
    assert (r, info["completed"]) == (1.0, (MW, KE))
    set_done(env, BB, SC)  # two at once
    _, r, term, trunc, info = env.step(HOLD)
    assert (r, term, trunc) == (2.0, True, False)
    assert info["completed"] == (MW, KE, BB, SC) and info["success"] and info["is_success"]
    assert info["task_id"] == 0


def test_out_of_order_completion_waits_for_earlier_subtasks(custom_env):
    env = custom_env
    env.reset(seed=1, options={"task_id": 0})
    set_done(env, SC, BB)  # last two first: nothing counts
    _, r, term, _, info = env.step(HOLD)
    assert (r, term, info["completed"]) == (0.0, False, ())
    assert set(info["episode_task_completions"]) == {SC, BB}  # FrankaKitchen's any-order list
    set_done(env, KE)  # second before first: still nothing
    _, r, _, _, info = env.step(HOLD)
    assert (r, info["completed"]) == (0.0, ())
    set_done(env, MW)  # the first unlocks all four in one step
    _, r, term, _, info = env.step(HOLD)
    assert (r, term, info["completed"]) == (4.0, True, (MW, KE, BB, SC))


def test_a_later_subtask_undone_before_its_turn_does_not_count(custom_env):
    env = custom_env
    env.reset(seed=2, options={"task_id": 1})  # (light switch, slide cabinet)
    set_done(env, SC)
    env.step(HOLD)
    set_undone(env, SC)
    set_done(env, LS)
    _, r, term, _, info = env.step(HOLD)
    assert (r, term, info["completed"]) == (1.0, False, (LS,))
    set_undone(env, LS)  # credited subtasks stay credited
    set_done(env, SC)
    _, r, term, _, info = env.step(HOLD)
    assert (r, term, info["completed"]) == (1.0, True, (LS, SC))


def test_completion_uses_frankakitchens_threshold():
    env = make([(SC,)])
    env.reset(seed=0)
    assert not subtask_complete(env.data.qpos, SC)
    idx, goal = SUBTASK_QPOS[SC]
    env.data.qpos[idx] = goal - 0.31  # outside 0.3
    mujoco.mj_forward(env.model, env.data)
    assert env.step(HOLD)[1] == 0.0
    env.data.qpos[idx] = goal - 0.25  # inside
    env.data.qvel[idx] = 0.0
    mujoco.mj_forward(env.model, env.data)
    assert env.step(HOLD)[1] == 1.0
    env.close()


def test_info_is_fresh_every_step(custom_env):
    env = custom_env
    env.reset(seed=3, options={"task_id": 0})
    set_done(env, LS)
    _, _, _, _, info1 = env.step(HOLD)
    set_done(env, HC)
    _, _, _, _, info2 = env.step(HOLD)
    assert info1["episode_task_completions"] == (LS,)
    assert set(info2["episode_task_completions"]) == {LS, HC}
    assert isinstance(info1["completed"], tuple) and isinstance(info1["episode_task_completions"], tuple)


# --------------------------------------------------------------------------- spaces and seeding
def test_observation_is_float32_59_without_task_information():
    env = gym.make("DCMRLKitchen-train-v0").unwrapped
    obs_a, _ = env.reset(seed=5, options={"task_id": 0})
    obs_b, _ = env.reset(seed=5, options={"task_id": 7})
    assert obs_a.shape == (59,) and obs_a.dtype == np.float32
    np.testing.assert_array_equal(obs_a, obs_b)  # the task is hidden
    assert env.action_space.shape == (9,) and env.action_space.dtype == np.float32
    assert obs_a in env.observation_space
    env.close()


def test_seeding_is_deterministic_and_tasks_are_drawn():
    def episode(seed):
        env = gym.make("DCMRLKitchen-train-v0")
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        out, ids = [obs], [info["task_id"]]
        for _ in range(10):
            out.append(env.step(env.action_space.sample())[0])
        for _ in range(5):
            ids.append(env.reset()[1]["task_id"])
        env.close()
        return np.asarray(out), ids

    a, ids_a = episode(0)
    b, ids_b = episode(0)
    c, ids_c = episode(1)
    np.testing.assert_array_equal(a, b)
    assert ids_a == ids_b
    assert not np.array_equal(a, c) or ids_a != ids_c
    seen = set()
    env = gym.make("DCMRLKitchen-train-v0")
    env.reset(seed=0)
    for _ in range(60):
        seen.add(env.reset()[1]["task_id"])
    assert len(seen) > 15  # tasks are drawn, not fixed
    _, info = env.reset(options={"task_id": 22})
    assert info["task_id"] == 22 and env.unwrapped.task.subtasks == TRAIN[22]
    env.close()


# --------------------------------------------------------------------------- checkers, pickling, vector envs, render
@pytest.mark.parametrize("env_id", KITCHEN_IDS)
def test_gymnasium_env_checker_passes_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    env.close()


@pytest.mark.parametrize("kwargs", [{"goal_observable": True}, {"reward_type": "dense"}])
def test_oracle_observation_and_dense_reward_pass_both_checkers(kwargs):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("DCMRLKitchen-target-v0", **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []
    env.close()


def test_oracle_observation_is_the_ordering_one_hot_and_dense_reward_the_distance_to_the_next_subtask():
    from dcmrl_envs.kitchen.env import SUBTASK_QPOS
    from dcmrl_envs.tasks import KITCHEN_SUBTASKS

    oracle = gym.make("DCMRLKitchen-target-v0", goal_observable=True)
    plain = gym.make("DCMRLKitchen-target-v0")
    dense = gym.make("DCMRLKitchen-target-v0", reward_type="dense")
    for env in (oracle, plain, dense):
        env.unwrapped.set_task(3)
    o, _ = oracle.reset(seed=0)
    p, _ = plain.reset(seed=0)
    dense.reset(seed=0)
    task = oracle.unwrapped.task
    assert o.shape == (59 + 4 * 7,)
    np.testing.assert_array_equal(o[:59], p)  # the same state, the ordering appended
    code = o[59:].reshape(4, 7)
    assert [KITCHEN_SUBTASKS[int(k)] for k in code.argmax(1)] == list(task.subtasks) and code.sum() == 4
    _, r, *_ = dense.step(np.zeros(9))
    _, r_plain, *_ = plain.step(np.zeros(9))
    idx, goal = SUBTASK_QPOS[task.subtasks[0]]
    assert r == pytest.approx(r_plain - np.linalg.norm(dense.unwrapped.data.qpos[idx] - goal))
    with pytest.raises(ValueError, match="goal_observable must be True or False"):
        gym.make("DCMRLKitchen-target-v0", goal_observable="no")
    with pytest.raises(ValueError, match="reward_type"):
        gym.make("DCMRLKitchen-target-v0", reward_type="shaped")
    for env in (oracle, plain, dense):
        env.close()


def test_gymnasium_render_check_passes(offscreen_gl):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(KITCHEN_IDS[0], render_mode="rgb_array", width=96, height=64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    env.close()


def test_sb3_env_checker_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("DCMRLKitchen-train-v0")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []
    env.close()


def test_pickling_round_trip():
    env = gym.make("DCMRLKitchen-target-v0", robot_noise_ratio=0.02).unwrapped
    clone = pickle.loads(pickle.dumps(env))
    assert clone.tasks == env.tasks and clone.family == "target"
    assert clone.kitchen.robot_env.robot_noise_ratio == 0.02
    o1, _ = env.reset(seed=4)
    o2, _ = clone.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    a = np.full(9, 0.3, dtype=np.float32)
    np.testing.assert_array_equal(env.step(a)[0], clone.step(a)[0])
    env.close()
    clone.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    envs = gym.make_vec("DCMRLKitchen-train-v0", num_envs=2, vectorization_mode=mode)
    obs, info = envs.reset(seed=[0, 1])
    assert obs.shape == (2, 59) and obs.dtype == np.float32
    assert info["task_id"].shape == (2,)
    obs, reward, term, trunc, info = envs.step(np.zeros((2, 9), dtype=np.float32))
    assert obs.shape == (2, 59) and reward.shape == (2,) and not term.any()
    assert list(info["success"]) == [False, False]
    envs.close()


def test_render_rgb_array(offscreen_gl):
    env = gym.make("DCMRLKitchen-train-v0", render_mode="rgb_array", width=96, height=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


# --------------------------------------------------------------------------- bad input
def test_unknown_subtask_names_the_allowed_ones():
    with pytest.raises(ValueError, match="unknown kitchen subtask.*'oven'.*allowed names.*'bottom burner'"):
        DCMRLKitchenEnv(tasks=[["microwave", "oven"]])
    with pytest.raises(ValueError, match="allowed names"):
        KitchenTask(("kettle", "Kettle"))
    with pytest.raises(ValueError, match="allowed names"):
        KitchenTask("kettle")  # a string, not a sequence of names


def test_repeated_subtask_is_rejected():
    with pytest.raises(ValueError, match="repeats subtask.*'kettle'"):
        DCMRLKitchenEnv(tasks=[["kettle", "microwave", "kettle"]])


def test_unknown_task_id_family_and_option():
    env = make([(MW,), (KE,)])
    with pytest.raises(ValueError, match=r"out of range.*0\.\.1"):
        env.reset(options={"task_id": 2})
    with pytest.raises(ValueError, match="must be an integer"):
        env.reset(options={"task_id": "0"})
    with pytest.raises(ValueError, match=r"unknown reset option.*'goal'.*'task_id'"):
        env.reset(options={"goal": 1})
    with pytest.raises(ValueError, match="unknown kitchen family 'test'.*train, target"):
        DCMRLKitchenEnv("test")
    with pytest.raises(ValueError, match="non-empty list"):
        DCMRLKitchenEnv(tasks=[])
    with pytest.raises(ValueError, match="render_mode"):
        DCMRLKitchenEnv(render_mode="human")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="9 finite numbers"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="9 finite numbers"):
        env.step(np.full(9, np.nan))
    env.close()
