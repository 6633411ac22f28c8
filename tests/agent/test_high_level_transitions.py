"""What a high-level transition holds, written out: a skill chunk's states and actions are aligned
step by step, and a collected skill's reward is the sum of its low-level rewards."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from dcmrl_agent.common.collect import collect_episodes
from dcmrl_agent.skills.data import ChunkSampler, Episodes


def test_chunk_states_and_actions_are_the_same_steps():
    """Step t of an episode has s_t = a_t = t (+ 100 * episode): a chunk must pair s_t with a_t."""
    lengths = [12, 15]
    obs = [np.repeat(np.arange(n + 1, dtype=np.float32)[:, None] + 100 * i, 4, 1) for i, n in enumerate(lengths)]
    act = [np.repeat(np.arange(n, dtype=np.float32)[:, None] + 100 * i, 2, 1) for i, n in enumerate(lengths)]
    sampler = ChunkSampler(Episodes(obs, act, [0, 1]), horizon=5)
    o, a = sampler.chunks(np.arange(len(sampler)))
    np.testing.assert_array_equal(o[:, :, :2], a)  # s_t beside a_t
    np.testing.assert_array_equal(np.diff(a[:, :, 0], axis=1), np.ones((len(sampler), 4)))  # consecutive steps
    starts = sorted(a[:, 0, 0].tolist())
    assert starts == [float(t) for t in range(12 - 5 + 1)] + [100.0 + t for t in range(15 - 5 + 1)]


class Counting(gym.Env):
    """Reward t at low-level step t (1, 2, 3, ...); truncated after ``n`` steps."""

    observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, n: int) -> None:
        self.n = n

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([self.t], np.float32), float(self.t), False, self.t >= self.n, {}


def test_a_skills_reward_is_the_sum_of_its_low_level_rewards():
    def high(obs, idx):
        return torch.zeros(obs.shape[0], 2), torch.zeros(obs.shape[0], 2)

    def low(obs, z):
        return torch.zeros(obs.shape[0], 1)

    (ep,) = collect_episodes([Counting(12)], high, low, [0], horizon=5)
    # skills of 5, 5 and 2 steps: 1+..+5, 6+..+10, 11+12
    assert ep.rewards.tolist() == [15.0, 40.0, 23.0]
    assert ep.ret == 78.0 and ep.length == 12
    assert ep.obs[:, 0].tolist() == [0.0, 5.0, 10.0] and ep.next_obs[:, 0].tolist() == [5.0, 10.0, 12.0]
    assert ep.terminated.tolist() == [0.0, 0.0, 0.0]  # truncation is not termination


def test_sampled_skills_are_clipped_to_the_latent_bound():
    def high(obs, idx):  # mean 10 and -10, beyond the bound of 4
        mean = torch.tensor([[10.0, -10.0]]).expand(obs.shape[0], 2)
        return mean, torch.full_like(mean, -3.0)

    def low(obs, z):
        return torch.zeros(obs.shape[0], 1)

    (ep,) = collect_episodes([Counting(10)], high, low, [0], horizon=5, latent_bound=4.0)
    np.testing.assert_array_equal(ep.skills, np.array([[4.0, -4.0], [4.0, -4.0]], np.float32))
