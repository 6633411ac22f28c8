"""Pickling an env mid-episode: the maze keeps its episode (the copy steps on as the original),
the kitchen refuses with one clear error (its physics state cannot be carried over)."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import dcmrl_envs  # noqa: F401


def test_a_maze_pickled_mid_episode_steps_on_as_the_original():
    env = gym.make("DCMRLMaze-target-v0", max_episode_steps=80)
    env.unwrapped.set_task(3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(51):
        env.step(rng.uniform(-1, 1, 2))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.unwrapped.task_id == 3 and copy.unwrapped.pinned_task == env.unwrapped.pinned_task
    actions = rng.uniform(-1, 1, (40, 2))
    for a in actions:
        want, got = env.step(a), copy.step(a)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:4] == want[1:4]  # reward, terminated, truncated (the TimeLimit count too)
        if want[2] or want[3]:
            break
    assert want[3]  # the 80-step limit came at the same step in both
    # the next episodes agree too: the physics and task generators were carried over
    np.testing.assert_array_equal(env.reset()[0], copy.reset()[0])


@pytest.mark.slow
def test_a_kitchen_refuses_to_be_pickled_mid_episode():
    env = gym.make("DCMRLKitchen-target-v0")
    env.reset(seed=0)
    pickle.loads(pickle.dumps(env)).close()  # right after reset: a fresh copy, fine
    env.step(np.zeros(env.action_space.shape))
    with pytest.raises(pickle.PicklingError, match="mid-episode"):
        pickle.dumps(env)
    env.close()
