"""The batched lockstep collector: same episodes as one env at a time, episodes of different lengths."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import dcmrl_envs  # noqa: F401
from dcmrl_agent.common.collect import collect_episodes, collect_sequential, fast_step_target
from dcmrl_agent.common.nets import GaussianMLP, init_params_, mlp

H = 5


def _policies(use_index: bool = True):
    gen = torch.Generator().manual_seed(0)
    high = init_params_(GaussianMLP(4 + 1, 3, [16]), gen)
    low = init_params_(mlp(4 + 3, [16], 2), gen)
    calls: list[int] = []

    def high_fn(obs, idx):
        calls.append(obs.shape[0])
        task = torch.as_tensor(idx, dtype=torch.float32)[:, None] * float(use_index)
        return high(torch.cat([obs, task], -1))

    def low_fn(obs, z):
        return torch.tanh(low(torch.cat([obs, z], -1)))

    return high_fn, low_fn, calls


def _envs():
    # different time limits (not multiples of H) and one env whose goal is at the start: it terminates at once
    envs = [gym.make("DCMRLMaze-train10-v0", max_episode_steps=n) for n in (23, 40, 17)]
    envs.append(gym.make("DCMRLMaze-train10-v0", goals=[(10.0, 10.0)], max_episode_steps=30))
    return envs


def test_batched_equals_one_at_a_time_and_lengths_differ():
    high, low, calls = _policies()
    seeds = [3, 4, 5, 6]
    opts = [{"task_id": k} for k in (0, 1, 2)] + [None]
    batched = collect_episodes(_envs(), high, low, seeds, H, 4.0, opts)
    n_calls = len(calls)
    seq = collect_sequential(_envs(), high, low, seeds, H, 4.0, opts)
    assert [e.length for e in batched] == [23, 40, 17, 1]
    assert [e.length for e in seq] == [23, 40, 17, 1]
    # one high-level call per skill boundary for all active envs: 40 steps -> 8 boundaries; sizes shrink
    assert n_calls == math.ceil(40 / H)
    assert calls[:n_calls] == [4, 3, 3, 3, 2, 1, 1, 1]  # the goal-at-start env ended after one step
    for b, s in zip(batched, seq):
        assert b.high_level_steps == math.ceil(b.length / H)
        for name in ("obs", "skills", "rewards", "terminated", "next_obs"):
            np.testing.assert_allclose(getattr(b, name), getattr(s, name), rtol=1e-5, atol=1e-5)
        assert b.ret == pytest.approx(s.ret) and b.success == s.success
        np.testing.assert_array_equal(b.next_obs[:-1], b.obs[1:])  # consecutive skills chain
    assert batched[3].success and batched[3].terminated.tolist() == [1.0] and batched[3].rewards.tolist() == [1.0]
    assert batched[0].terminated.sum() == 0  # truncation is not termination


def test_same_seed_same_episode_different_seed_different():
    high, low, _ = _policies(use_index=False)
    envs = [gym.make("DCMRLMaze-train10-v0", max_episode_steps=20) for _ in range(2)]
    a = collect_episodes(envs, high, low, [1, 1], H, 4.0, [{"task_id": 0}] * 2)
    np.testing.assert_allclose(a[0].skills, a[1].skills, atol=1e-6)
    b = collect_episodes(envs, high, low, [1, 2], H, 4.0, [{"task_id": 0}] * 2)
    assert not np.allclose(b[0].skills, b[1].skills)
    d = collect_episodes(envs, high, low, [1, 2], H, 4.0, [{"task_id": 0}] * 2, deterministic=True)
    assert d[0].skills.shape == (4, 3)


def test_max_steps_and_wrappers():
    high, low, _ = _policies()
    env = gym.make("DCMRLMaze-train10-v0")
    inner, limit = fast_step_target(env)
    assert inner is env.unwrapped and limit == 2000
    from dcmrl_agent.common.envs import FixedTask

    wrapped = FixedTask(gym.make("DCMRLMaze-train10-v0"), 2)
    assert fast_step_target(wrapped) == (wrapped, 0)  # an unknown wrapper: step through it
    (ep,) = collect_episodes([wrapped], high, low, [0], H, 4.0, max_steps=12)
    assert ep.length == 12 and ep.high_level_steps == 3 and ep.info["task_id"] == 2
