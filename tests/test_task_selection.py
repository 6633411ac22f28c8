"""Which task an episode runs: ``set_task`` pins, reset options, and the task generator's seeding."""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import dcmrl_envs  # noqa: F401  (registers the ids)
from dcmrl_envs.maze.env import DCMRLMazeEnv
from dcmrl_envs.tasks import KitchenTask, MazeTask

WALLED_OFF = (13.0, 16.0)  # a free cell of the paper's maze in a pocket not connected to the start


def task_ids(env: gym.Env, n: int, seed=None) -> list[int]:
    """Task ids of ``n`` resets, the first one with ``seed``."""
    ids = [env.reset(seed=seed)[1]["task_id"]]
    return ids + [env.reset()[1]["task_id"] for _ in range(n - 1)]


def short_vec(env_id: str, num_envs: int, steps: int, **kwargs) -> gym.vector.VectorEnv:
    """``gym.make_vec`` in sync mode with a time limit of ``steps``, so that it autoresets often."""
    spec = dataclasses.replace(gym.spec(env_id), max_episode_steps=steps)
    return gym.make_vec(spec, num_envs=num_envs, vectorization_mode="sync", **kwargs)


# ---------------------------------------------------------------------------------------------- set_task
def test_set_task_persists_over_resets_and_reseeding_until_none():
    env = gym.make("DCMRLMaze-train-v0")
    env.reset(seed=0)
    env.unwrapped.set_task(7)
    assert env.unwrapped.pinned_task == env.unwrapped.tasks[7]
    assert task_ids(env, 50) == [7] * 50
    assert task_ids(env, 5, seed=123) == [7] * 5  # reset(seed=...) keeps the pin
    assert env.unwrapped.task == env.unwrapped.tasks[7]
    env.unwrapped.set_task(None)
    assert env.unwrapped.pinned_task is None
    assert len(set(task_ids(env, 50, seed=0))) > 10  # drawn again


def test_set_task_takes_a_task_of_the_family_as_its_id():
    env = gym.make("DCMRLMaze-target-v0")
    task = env.unwrapped.tasks[4]
    env.unwrapped.set_task(MazeTask(start=(10, 10), goal=tuple(int(v) for v in task.goal)))  # ints compare equal
    assert task_ids(env, 10, seed=0) == [4] * 10


def test_reset_options_override_the_pin_for_one_episode():
    env = gym.make("DCMRLMaze-target-v0")
    env.unwrapped.set_task(2)
    assert env.reset(seed=0, options={"task_id": 5})[1]["task_id"] == 5
    assert env.reset()[1]["task_id"] == 2
    assert env.reset(options={"task": env.unwrapped.tasks[8]})[1]["task_id"] == 8
    assert env.reset()[1]["task_id"] == 2


def test_a_pinned_episode_leaves_the_physics_noise_alone():
    free = gym.make("DCMRLMaze-train-v0")
    pinned = gym.make("DCMRLMaze-train-v0")
    pinned.unwrapped.set_task(0)
    for seed in (0, 1, 2):
        np.testing.assert_array_equal(free.reset(seed=seed)[0], pinned.reset(seed=seed)[0])


def test_set_task_persists_over_vector_env_autoresets():
    envs = short_vec("DCMRLMaze-target-v0", num_envs=3, steps=3)
    envs.reset(seed=0)
    envs.call("set_task", 6)
    _, info = envs.reset()
    assert info["task_id"].tolist() == [6, 6, 6]
    envs.action_space.seed(0)
    autoresets = 0
    done = np.zeros(3, dtype=bool)
    for _ in range(20):
        _, _, terminated, truncated, info = envs.step(envs.action_space.sample())
        autoresets += int(done.sum())  # these sub-envs were reset by this step
        done = terminated | truncated
        assert info["task_id"].tolist() == [6, 6, 6]
    assert autoresets >= 12
    envs.call("set_task", None)
    seen = set()
    for _ in range(30):
        seen.update(envs.step(envs.action_space.sample())[4]["task_id"].tolist())
    assert len(seen) > 3
    envs.close()


def test_maze_set_task_accepts_a_reachable_custom_task():
    env = gym.make("DCMRLMaze-train-v0")
    task = MazeTask(start=(1.0, 1.0), goal=(20.0, 20.0))
    env.unwrapped.set_task(task)
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        assert info["task_id"] == -1 and env.unwrapped.task == task
        assert abs(obs[0] - 1.0) <= 0.1 and abs(obs[1] - 1.0) <= 0.1


@pytest.mark.parametrize(
    "task, message",
    [
        (40, r"out of range: this family has tasks 0..39"),
        (-1, "out of range"),
        (True, "must be a MazeTask"),
        ("3", "must be a MazeTask"),
        (MazeTask(start=(10.0, 10.0), goal=(10.0, 7.0)), "wall"),
        (MazeTask(start=(10.0, 10.0), goal=WALLED_OFF), "cannot be reached from the start"),
    ],
)
def test_maze_set_task_refuses_bad_tasks(task, message):
    env = gym.make("DCMRLMaze-train-v0").unwrapped
    env.set_task(3)
    with pytest.raises(ValueError, match=message):
        env.set_task(task)
    assert env.pinned_task == env.tasks[3]  # a refused task leaves the pin as it was


def test_unreachable_custom_task_is_refused_at_reset():
    env = gym.make("DCMRLMaze-train-v0")
    with pytest.raises(ValueError, match="cannot be reached"):
        env.reset(options={"task": MazeTask(start=(10.0, 10.0), goal=WALLED_OFF)})


def test_the_pin_survives_pickling():
    env = DCMRLMazeEnv("target", task_seed=3)
    env.set_task(5)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.pinned_task == env.tasks[5] and clone.task_seed == 3
    assert clone.reset(seed=0)[1]["task_id"] == 5


def test_the_env_checker_is_quiet_with_a_pin_and_a_task_seed():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("DCMRLMaze-target-v0", task_seed=1)
    env.unwrapped.set_task(2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


# ---------------------------------------------------------------------------------------------- task seeding
def test_reset_seed_fixes_the_task_sequence():
    env = gym.make("DCMRLMaze-train-v0")
    a = task_ids(env, 30, seed=0)
    assert task_ids(env, 30, seed=0) == a
    assert task_ids(gym.make("DCMRLMaze-train-v0"), 30, seed=0) == a
    assert task_ids(env, 30, seed=1) != a


def test_a_fixed_task_seed_gives_the_same_tasks_whatever_the_physics_seed():
    env = gym.make("DCMRLMaze-train-v0", task_seed=11)
    ids_0 = task_ids(env, 30, seed=0)
    obs_0 = env.reset(seed=0)[0]
    ids_1 = task_ids(env, 30, seed=1)
    obs_1 = env.reset(seed=1)[0]
    assert ids_0 == ids_1
    assert not np.array_equal(obs_0, obs_1)  # the physics noise follows the seed
    # a fresh env with the same task_seed and no seed at all: the same tasks again
    assert task_ids(gym.make("DCMRLMaze-train-v0", task_seed=11), 30) == ids_0


def test_another_task_seed_changes_the_tasks_but_not_the_physics():
    a = gym.make("DCMRLMaze-train-v0", task_seed=1)
    b = gym.make("DCMRLMaze-train-v0", task_seed=2)
    assert task_ids(a, 30, seed=0) != task_ids(b, 30, seed=0)
    for seed in (0, 5):
        np.testing.assert_array_equal(a.reset(seed=seed)[0], b.reset(seed=seed)[0])


def test_vector_env_copies_draw_different_tasks_unless_task_seed_is_fixed():
    envs = short_vec("DCMRLMaze-train-v0", num_envs=2, steps=1)
    ids = [envs.reset(seed=0)[1]["task_id"].tolist()]
    ids += [envs.step(envs.action_space.sample())[4]["task_id"].tolist() for _ in range(20)]
    assert [a for a, _ in ids] != [b for _, b in ids]  # seeds 0 and 1: two task sequences
    envs = short_vec("DCMRLMaze-train-v0", num_envs=2, steps=1, task_seed=3)
    ids = [envs.reset(seed=0)[1]["task_id"].tolist()]
    ids += [envs.step(envs.action_space.sample())[4]["task_id"].tolist() for _ in range(20)]
    assert [a for a, _ in ids] == [b for _, b in ids]  # one task sequence for every copy


@pytest.mark.parametrize("task_seed", [-1, 1.5, "3", True])
def test_bad_task_seed_is_refused(task_seed):
    with pytest.raises(ValueError, match="task_seed must be None or a non-negative integer"):
        DCMRLMazeEnv("target", task_seed=task_seed)


# ---------------------------------------------------------------------------------------------- kitchen
@pytest.fixture(scope="module")
def kitchen():
    env = gym.make("DCMRLKitchen-train-v0", task_seed=7)
    yield env
    env.close()


def test_kitchen_set_task_persists_until_none(kitchen):
    env = kitchen.unwrapped
    env.set_task(4)
    assert task_ids(kitchen, 12, seed=0) == [4] * 12
    env.set_task(env.tasks[9])
    assert task_ids(kitchen, 4) == [9] * 4
    assert kitchen.reset(options={"task": env.tasks[1]})[1]["task_id"] == 1
    assert kitchen.reset()[1]["task_id"] == 9
    env.set_task(None)
    assert len(set(task_ids(kitchen, 20))) > 5


def test_kitchen_task_seed_fixes_the_tasks_whatever_the_physics_seed(kitchen):
    kitchen.unwrapped.set_task(None)
    ids = task_ids(kitchen, 10, seed=0)
    obs_0 = kitchen.reset(seed=0)[0]
    assert task_ids(kitchen, 10, seed=1) == ids
    assert not np.array_equal(obs_0, kitchen.reset(seed=1)[0])  # observation noise follows the seed


def test_kitchen_refuses_a_task_outside_its_family(kitchen):
    env = kitchen.unwrapped
    outside = KitchenTask(("kettle", "microwave"))
    with pytest.raises(ValueError, match=r"not a task of this env's family 'train'"):
        env.set_task(outside)
    with pytest.raises(ValueError, match="not a task of this env's family"):
        kitchen.reset(options={"task": outside})
    with pytest.raises(ValueError, match="must be a KitchenTask"):
        env.set_task(MazeTask(start=(1.0, 1.0), goal=(2.0, 2.0)))
    with pytest.raises(ValueError, match="out of range"):
        env.set_task(23)
    with pytest.raises(ValueError, match="cannot be combined"):
        kitchen.reset(options={"task": env.tasks[0], "task_id": 0})


def test_kitchen_set_task_persists_over_vector_env_autoresets():
    envs = short_vec("DCMRLKitchen-target-v0", num_envs=2, steps=1)
    envs.reset(seed=0)
    envs.call("set_task", 3)
    ids = [envs.reset()[1]["task_id"].tolist()]
    for _ in range(4):  # steps 1 and 3 truncate, steps 2 and 4 autoreset
        ids.append(envs.step(np.zeros((2, 9), dtype=np.float32))[4]["task_id"].tolist())
    assert ids == [[3, 3]] * 5
    envs.close()
