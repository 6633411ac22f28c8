"""The maze task families: Gymnasium conventions, physics, reward, coordinates and bad input."""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import warnings

import gymnasium as gym
import numpy as np
import pytest

import dcmrl_envs
from dcmrl_envs.maze.env import DCMRLMazeEnv
from dcmrl_envs.maze.layout import is_free, mujoco_to_task, task_to_mujoco
from dcmrl_envs.maze.planner import WaypointController
from dcmrl_envs.tasks import MazeTask

ALL_IDS = list(dcmrl_envs.MAZE_IDS)


def rollout(env: gym.Env, seed: int, steps: int, options=None) -> np.ndarray:
    """Observations of an episode of seeded random actions (reset on termination)."""
    obs, _ = env.reset(seed=seed, options=options)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        out.append(obs)
        if terminated or truncated:
            obs, _ = env.reset()
            out.append(obs)
    return np.asarray(out)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_env_checker_passes_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_sb3_env_checker_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    for kwargs in ({}, {"goal_observable": True, "reward_type": "dense"}):
        env = gym.make("DCMRLMaze-train-v0", **kwargs)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, warn=True)
        assert [str(w.message) for w in caught] == []


def test_render_check_passes():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("DCMRLMaze-target-v0", render_mode="rgb_array").unwrapped)


def test_same_seed_same_episode_and_different_seed_differs():
    a = rollout(gym.make("DCMRLMaze-train-v0"), seed=7, steps=300)
    b = rollout(gym.make("DCMRLMaze-train-v0"), seed=7, steps=300)
    c = rollout(gym.make("DCMRLMaze-train-v0"), seed=8, steps=300)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_observation_layout_and_reset_noise():
    env = gym.make("DCMRLMaze-train-v0")
    starts, vels = [], []
    for seed in range(200):
        obs, info = env.reset(seed=seed)
        assert obs.dtype == np.float32 and obs.shape == (4,)
        assert set(info) >= {"task_id", "success", "is_success"}
        starts.append(obs[:2])
        vels.append(obs[2:])
    starts, vels = np.asarray(starts), np.asarray(vels)
    assert np.abs(starts - 10.0).max() <= 0.1 + 1e-6
    assert np.abs(starts - 10.0).max() > 0.08  # the noise is really U(-0.1, 0.1), not smaller
    assert (starts - 10.0).min() < -0.08 and np.abs(starts.mean(0) - 10.0).max() < 0.02  # and centred
    assert 0.07 < vels.std() < 0.13  # N(0, 0.1)


def test_goal_observable_appends_the_goal():
    env = gym.make("DCMRLMaze-target-v0", goal_observable=True)
    obs, info = env.reset(seed=0, options={"task_id": 3})
    assert obs.shape == (6,) and env.observation_space.shape == (6,)
    np.testing.assert_allclose(obs[4:], env.unwrapped.task.goal)
    hidden, _ = gym.make("DCMRLMaze-target-v0").reset(seed=0, options={"task_id": 3})
    np.testing.assert_allclose(obs[:4], hidden)


def test_tasks_are_frozen_dataclasses_and_task_id_pins_the_task():
    env = gym.make("DCMRLMaze-target-v0")
    tasks = env.unwrapped.tasks
    assert all(isinstance(t, MazeTask) for t in tasks)
    with pytest.raises(AttributeError):
        tasks[0].goal = (1.0, 1.0)  # type: ignore[misc]
    for k in range(len(tasks)):
        _, info = env.reset(seed=k, options={"task_id": k})
        assert info["task_id"] == k and env.unwrapped.task == tasks[k]
    _, info = env.reset(options={})  # an empty options dict is accepted
    assert 0 <= info["task_id"] < len(tasks)


def test_reset_with_a_custom_task():
    env = gym.make("DCMRLMaze-train-v0")
    task = MazeTask(start=(1.0, 1.0), goal=(20.0, 20.0))
    obs, info = env.reset(seed=0, options={"task": task})
    assert info["task_id"] == -1 and env.unwrapped.task == task
    assert abs(obs[0] - 1.0) <= 0.1 and abs(obs[1] - 1.0) <= 0.1
    with pytest.raises(ValueError, match="wall"):
        env.reset(options={"task": MazeTask(start=(1.0, 1.0), goal=(10.0, 7.0))})
    with pytest.raises(ValueError, match="cannot be combined"):
        env.reset(options={"task": task, "task_id": 0})
    with pytest.raises(ValueError, match="must be a MazeTask"):
        env.reset(options={"task": (1, 1)})


def test_sampled_tasks_cover_the_family_and_follow_the_seed():
    env = gym.make("DCMRLMaze-train-v0")
    env.reset(seed=0)
    seen = [env.reset()[1]["task_id"] for _ in range(600)]
    assert set(seen) == set(range(40))
    env.reset(seed=0)
    again = [env.reset()[1]["task_id"] for _ in range(600)]
    assert seen == again


@pytest.mark.parametrize("env_id", ["DCMRLMaze-target-v0", "DCMRLMaze-bottom-target-v0"])
def test_pd_controller_reaches_each_goal_reward_one_and_terminates_there(env_id):
    env = gym.make(env_id)
    for k, task in enumerate(env.unwrapped.tasks):
        obs, _ = env.reset(seed=k, options={"task_id": k})
        ctrl = WaypointController(env.unwrapped.layout, task.goal)
        rewards, dists = [], []
        terminated = truncated = False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(ctrl(obs))
            rewards.append(reward)
            dists.append(math.dist(obs[:2], task.goal))
        assert terminated and not truncated, f"task {k} not reached"
        assert info["success"] and info["is_success"]
        assert rewards[-1] == 1.0 and sum(rewards) == 1.0
        assert dists[-1] <= 1.0 + 1e-5 and min(dists[:-1]) > 1.0 - 1e-5  # not before


@pytest.mark.parametrize(
    "reward_type, of_distance",
    [("dense", lambda d: math.exp(-d)), ("distance", lambda d: -d)],  # distance: PEARL's point-robot reward
)
def test_dense_rewards_are_functions_of_the_distance(reward_type, of_distance):
    env = gym.make("DCMRLMaze-target-v0", reward_type=reward_type)
    env.reset(seed=0, options={"task_id": 0})
    goal = env.unwrapped.task.goal
    for _ in range(20):
        obs, reward, terminated, _, _ = env.step(np.array([0.3, -0.2], dtype=np.float32))
        assert reward == pytest.approx(of_distance(math.dist(obs[:2], goal)), rel=1e-5)
        assert not terminated


def test_an_unknown_reward_type_is_named():
    with pytest.raises(ValueError, match="reward_type must be one of 'sparse', 'dense', 'distance', got 'linear'"):
        gym.make("DCMRLMaze-target-v0", reward_type="linear")


def test_time_limit_is_2000_steps():
    env = gym.make("DCMRLMaze-target-v0")
    env.reset(seed=0, options={"task_id": 0})
    steps = 0
    truncated = False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))  # stays near the start
        assert not terminated
        steps += 1
    assert steps == 2000


def test_agent_cannot_cross_a_wall():
    # Row 10 of the paper's layout: "#O#O####OOOOOOOO#OOOO#": column 7 is a wall, 8..15 free.
    env = DCMRLMazeEnv(goals=[(20.0, 20.0)], start=(10.0, 9.0))
    obs, _ = env.reset(seed=0)
    for _ in range(400):
        obs, *_ = env.step(np.array([0.0, -1.0], dtype=np.float32))  # full force toward column 7
    assert 7.5 < obs[1] < 8.0 and abs(obs[3]) < 0.5  # resting against the wall, not through it
    # random forcing for a long time never puts the ball inside a wall cell
    env = gym.make("DCMRLMaze-train-v0")
    positions = rollout(env, seed=3, steps=6000)[:, :2]
    assert all(is_free(env.unwrapped.layout, p) for p in positions)


def test_physics_equal_gymnasium_robotics_point_env_step():
    """Our lean step is PointEnv.step with the task-frame force rotated into its frame."""
    from dcmrl_envs.maze.env import _build_point_env

    env = DCMRLMazeEnv("target")
    obs, _ = env.reset(seed=5)
    ref = _build_point_env(env.layout)
    ref.reset(seed=0)
    ref.set_state(env.data.qpos.copy(), env.data.qvel.copy())
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = rng.uniform(-1.2, 1.2, size=2)  # also beyond the bounds: both must clip
        obs, *_ = env.step(a.astype(np.float32))
        ref_obs, *_ = ref.step(np.array([a[1], -a[0]], dtype=np.float32))
        np.testing.assert_allclose(obs[:2], mujoco_to_task(ref_obs[:2], env.layout.shape), atol=1e-5)
        np.testing.assert_allclose(obs[2:], [-ref_obs[3], ref_obs[2]], atol=1e-5)


def test_coordinate_conversion_on_known_cells():
    from gymnasium_robotics.envs.maze.maze_v4 import Maze

    env = DCMRLMazeEnv("train")
    maze = Maze(env.layout.tolist(), maze_size_scaling=1, maze_height=0.4)
    for cell in [(1, 1), (10, 10), (20, 20), (1, 20), (20, 1), (8, 2)]:
        centred = maze.cell_rowcol_to_xy(np.array(cell))
        np.testing.assert_allclose(task_to_mujoco(cell, env.layout.shape), centred)
        np.testing.assert_allclose(mujoco_to_task(centred, env.layout.shape), cell)
        # and the env reads a ball placed at that cell's centre as (row, column)
        env.reset(seed=0)
        env.data.qpos[:] = centred
        env.data.qvel[:] = 0
        assert tuple(env._obs()[:2]) == pytest.approx(cell)
    # corners of the paper grid (22x22): cell (1, 1) is top-left = (-9.5, 9.5) in the centred frame
    np.testing.assert_allclose(task_to_mujoco((1, 1), (22, 22)), (-9.5, 9.5))


def test_pickle_round_trip_gives_the_same_env():
    env = gym.make("DCMRLMaze-top-target-v0", reward_type="dense")
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(rollout(env, 11, 100), rollout(clone, 11, 100))
    assert clone.unwrapped.tasks == env.unwrapped.tasks and clone.unwrapped.reward_type == "dense"


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    envs = gym.make_vec("DCMRLMaze-train-v0", num_envs=8, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=0)
        assert obs.shape == (8, 4) and obs.dtype == np.float32
        assert len(set(info["task_id"].tolist())) > 1  # each sub-env draws its own task
        for _ in range(5):
            obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert obs.shape == (8, 4) and rewards.shape == (8,)
    finally:
        envs.close()


def test_spec_is_json_serialisable_and_round_trips():
    env = gym.make("DCMRLMaze-train20-v0", goal_observable=True)
    spec = gym.envs.registration.EnvSpec.from_json(env.spec.to_json())
    remade = gym.make(spec)
    assert remade.observation_space.shape == (6,) and len(remade.unwrapped.tasks) == 20
    assert json.loads(env.spec.to_json())["max_episode_steps"] == 2000


def test_make_with_module_prefix_works_without_prior_import():
    code = "import gymnasium as gym; e = gym.make('dcmrl_envs:DCMRLMaze-train-v0'); print(len(e.unwrapped.tasks))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "40"


def test_construction_leaves_no_temporary_file(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for env_id in ALL_IDS[:3]:
        gym.make(env_id).close()
    assert os.listdir(tmp_path) == []


def test_render_rgb_array_shows_maze_agent_and_goal():
    env = gym.make("DCMRLMaze-target-v0", render_mode="rgb_array")
    env.reset(seed=0, options={"task_id": 0})
    frame = env.render()
    px = env.unwrapped.render_cell_px
    assert frame.dtype == np.uint8 and frame.shape == (22 * px, 22 * px, 3)

    def pixel(point):  # x to the right, y up
        return frame[int((21.5 - point[1]) * px), int((point[0] + 0.5) * px)]

    agent = env.unwrapped._obs()[:2]
    assert pixel(agent)[2] > 150 and pixel(agent)[0] < 100  # blue agent
    goal = env.unwrapped.task.goal
    assert pixel(goal)[0] > 150 and pixel(goal)[2] < 100  # red goal
    assert tuple(frame[0, 0]) == tuple(frame[-1, -1])  # border walls


def test_custom_layout_sizes_via_make():
    env = gym.make("DCMRLMaze-top-train-v0", layout_size=40, layout_seed=0)
    layout = env.unwrapped.layout
    assert layout.shape == (42, 42)
    tasks = env.unwrapped.tasks
    assert len(tasks) == 10 and all(is_free(layout, t.goal) and is_free(layout, t.start) for t in tasks)
    assert min(t.goal[1] for t in tasks) > 30  # "top" goals stay on top (large y)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4,)


def test_a_family_degenerate_on_another_layout_is_refused_with_the_collisions_listed():
    with pytest.raises(ValueError) as err:
        DCMRLMazeEnv("target", layout_size=10, layout_seed=0)
    text = str(err.value)
    assert "maze family 'target' degenerates on this layout" in text
    assert "on the same cell as goal 12 (6.0, 3.0) of 'train'" in text  # a target goal on a training goal
    assert "from the start (5.0, 5.0): solved at reset" in text
    assert "allow_degenerate=True" in text
    with pytest.raises(ValueError, match=r"goal \d+ \(.*\) of 'train' lies on the same cell as its goal"):
        DCMRLMazeEnv("train", layout_size=10, layout_seed=0)  # 40 goals on a 10x10 maze: duplicates


def test_allow_degenerate_builds_it_with_one_warning_listing_the_collisions():
    from dcmrl_envs.maze.families import DegenerateFamilyWarning, family_collisions

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make("DCMRLMaze-target-v0", layout_size=10, layout_seed=0, allow_degenerate=True)
    ours = [w for w in caught if issubclass(w.category, DegenerateFamilyWarning)]
    assert len(ours) == 1 and [w for w in caught if w not in ours] == []
    problems = family_collisions("target", env.unwrapped.layout)
    assert len(problems) == 8 and all(p in str(ours[0].message) for p in problems)
    assert len(env.unwrapped.tasks) == 10
    env.reset(seed=0)


def test_a_goal_on_the_start_cell_is_degenerate():
    goal = DCMRLMazeEnv("target").tasks[0].goal
    with pytest.raises(ValueError, match=r"goal 0 .* of 'target' lies on the start cell .*solved at reset"):
        DCMRLMazeEnv("target", start=goal)


def test_the_papers_own_families_are_not_degenerate():
    from dcmrl_envs.maze.families import family_collisions
    from dcmrl_envs.maze.layout import paper_layout

    for name in dcmrl_envs.maze.family_names():  # train and target goals one cell apart are the paper's
        assert family_collisions(name, paper_layout()) == [], name
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        DCMRLMazeEnv("top-train", layout_size=40, layout_seed=0)


def test_transferred_goals_are_reachable_from_the_start():
    from dcmrl_envs.maze.families import PAPER_SHAPE, family_goals, transfer_points
    from dcmrl_envs.maze.planner import bfs_distances

    env = DCMRLMazeEnv("train10", layout_size=20, layout_seed=5)
    start = env.tasks[0].start
    dist = bfs_distances(env.layout, [int(v) for v in start])
    assert all(np.isfinite(dist[int(t.goal[0]), int(t.goal[1])]) for t in env.tasks)
    # the nearest free cell alone would have put goal (6, 14) in a pocket walled off from the start
    nearest = transfer_points(family_goals("train10"), env.layout, PAPER_SHAPE)
    assert any(not np.isfinite(dist[int(r), int(c)]) for r, c in nearest)


def test_a_goal_walled_off_from_the_start_is_refused_like_a_wall():
    with pytest.raises(ValueError, match=r"goal 1 \(13.0, 16.0\) lies in a free cell that cannot be reached from the start"):
        DCMRLMazeEnv(goals=[(20.0, 20.0), (13.0, 16.0)])
    with pytest.raises(ValueError, match="cannot be reached"):
        DCMRLMazeEnv(goals=[(20.0, 20.0)], start=(13.0, 17.0))  # start in the pocket
    with pytest.raises(ValueError, match="cannot be reached"):
        DCMRLMazeEnv(goals=[(13.0, 16.0)], allow_degenerate=True)  # no opt-in for this one


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"family": "nope"}, "unknown maze family 'nope'"),
        ({"goals": [(10.0, 7.0)]}, "lies in a wall"),
        ({"goals": [(30.0, 3.0)]}, "outside the maze"),
        ({"goals": []}, "at least one"),
        ({"goals": [(1.0,)]}, "(row, column) pair"),
        ({"start": (0.0, 0.0)}, "start"),
        ({"reward_type": "shaped"}, "reward_type must be"),
        ({"render_mode": "human"}, "render_mode must be"),
        ({"layout": "###\n#O\n###"}, "same length"),
        ({"layout": "####\n#OX#\n####"}, "only contain"),
        ({"layout": "OOOO\n#OO#\n####"}, "enclosed by walls"),
        ({"layout": [[1, 1, 1], [1, 2, 1], [1, 1, 1]]}, "values must be 0"),
        ({"layout": "####\n#OO#\n####", "layout_size": 20}, "not both"),
        ({"layout_size": 3}, "layout_size must be"),
        ({"success_radius": 0.0}, "success_radius"),
    ],
)
def test_bad_input_raises_a_clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        DCMRLMazeEnv(**kwargs)


@pytest.mark.parametrize(
    "options, message",
    [({"task_id": 10}, r"out of range: this family has tasks 0..9"), ({"task_id": "3"}, "integer"), ({"goal": 1}, "unknown reset option")],
)
def test_bad_reset_options_raise(options, message):
    env = gym.make("DCMRLMaze-target-v0")
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options=options)


def test_bad_action_raises():
    env = gym.make("DCMRLMaze-target-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(np.zeros(3))


def test_unknown_env_id_is_refused():
    with pytest.raises(gym.error.Error, match="DCMRLMaze-nope"):
        gym.make("DCMRLMaze-nope-v0")
