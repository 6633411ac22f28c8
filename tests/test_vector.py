"""Vector envs with per-copy tasks: ``dcmrl_envs.make_vec`` (own task streams, pinned tasks) and
``set_attr("pinned_task", [...])`` on Gymnasium's own vector envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dcmrl_envs


def _task_ids(envs, resets: int = 4, seed: int = 0) -> np.ndarray:
    rows = [envs.reset(seed=seed)[1]["task_id"]]
    rows += [envs.reset()[1]["task_id"] for _ in range(resets - 1)]
    return np.stack(rows)  # (resets, copies)


def test_each_copy_draws_its_own_task_stream_fixed_by_task_seed():
    envs = dcmrl_envs.make_vec("DCMRLMaze-train-v0", num_envs=4, task_seed=7)
    ids = _task_ids(envs)
    assert len({tuple(col) for col in ids.T}) == 4  # four different streams (gym.make_vec: four equal ones)
    np.testing.assert_array_equal(_task_ids(envs, seed=1), ids)  # the physics seed leaves the tasks alone
    envs.close()
    again = dcmrl_envs.make_vec("DCMRLMaze-train-v0", num_envs=4, task_seed=7)
    np.testing.assert_array_equal(_task_ids(again), ids)
    again.close()
    same = gym.make_vec("DCMRLMaze-train-v0", num_envs=4, task_seed=7)
    assert (_task_ids(same) == _task_ids(same)[:, :1]).all()  # what make_vec fixes
    same.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_tasks_per_copy_hold_over_autoresets(mode):
    envs = dcmrl_envs.make_vec("DCMRLMaze-target-v0", num_envs=3, tasks=[4, 5, 6], vectorization_mode=mode,
                               max_episode_steps=3)  # fmt: skip
    _, info = envs.reset(seed=0)
    assert info["task_id"].tolist() == [4, 5, 6]
    for _ in range(8):  # past the 3-step limit: autoresets keep each copy's pin
        _, _, _, _, info = envs.step(envs.action_space.sample())
    assert info["task_id"].tolist() == [4, 5, 6]
    envs.close()


def test_set_attr_pins_one_task_per_copy_of_a_gymnasium_vector_env():
    envs = gym.make_vec("DCMRLMaze-target-v0", num_envs=3, vectorization_mode="sync")
    envs.set_attr("pinned_task", [0, 2, 9])
    assert envs.reset(seed=0)[1]["task_id"].tolist() == [0, 2, 9]
    envs.set_attr("pinned_task", [None, None, None])
    assert envs.get_attr("pinned_task") == (None, None, None)
    envs.close()


def test_bad_arguments():
    with pytest.raises(ValueError, match="one entry per copy"):
        dcmrl_envs.make_vec("DCMRLMaze-target-v0", num_envs=2, tasks=[0])
    with pytest.raises(ValueError, match="num_envs"):
        dcmrl_envs.make_vec("DCMRLMaze-target-v0", num_envs=0)
    with pytest.raises(ValueError, match="task_seed"):
        dcmrl_envs.make_vec("DCMRLMaze-target-v0", num_envs=2, task_seed=-1)
