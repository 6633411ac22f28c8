import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from dcmrl_agent.common.config import skill_preset
from dcmrl_agent.common.envs import FixedTask
from dcmrl_agent.skills.model import SkillModel
from dcmrl_agent.skills.skill_env import SkillEnv, TorchSkillPolicy


class _Counter(gym.Env):
    """Reward 1 per step; terminates after ``end`` steps."""

    observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def __init__(self, end=25):
        self.end, self.t = end, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([self.t], np.float32), 1.0, self.t >= self.end, False, {"t": self.t}


def _model_policy():
    model = SkillModel(skill_preset("smoke")).eval()
    return TorchSkillPolicy(model)


@pytest.mark.parametrize("normalize", [True, False])
def test_passes_the_env_checker(normalize):
    env = SkillEnv(gym.make("DCMRLMaze-train-v0"), _model_policy(), latent_dim=10, horizon=10, normalize_actions=normalize)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    messages = [str(w.message) for w in caught if "different from the unwrapped" not in str(w.message)]
    if normalize:
        assert messages == []
    else:  # z-space actions: only the checker's advice to normalise the action box
        assert all("symmetric and normalized" in m for m in messages), messages
    env.close()


def test_sums_rewards_and_stops_early():
    calls = []

    def policy(obs, z):
        calls.append(z.copy())
        return np.zeros(2, np.float32)

    env = SkillEnv(_Counter(end=25), policy, latent_dim=3, horizon=10, latent_bound=2.0)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.array([5.0, -5.0, 0.5], np.float32))
    assert (r, term, info["low_level_steps"], info["t"], obs[0]) == (10.0, False, 10, 10, 10.0)
    assert np.allclose(calls[0], [2.0, -2.0, 0.5])  # clipped to the latent box
    env.step(np.zeros(3, np.float32))
    obs, r, term, trunc, info = env.step(np.zeros(3, np.float32))
    assert (r, term, info["low_level_steps"], info["t"]) == (5.0, True, 5, 25)
    assert len(calls) == 25


def test_fixed_task_and_truncation_through_time_limit():
    low = FixedTask(gym.make("DCMRLMaze-target-v0", max_episode_steps=15), 3)
    env = SkillEnv(low, _model_policy(), latent_dim=10, horizon=10)
    _, info = env.reset(seed=0)
    assert info["task_id"] == 3
    _, _, _, trunc, info = env.step(np.zeros(10, np.float32))
    assert not trunc and info["low_level_steps"] == 10
    _, _, term, trunc, info = env.step(np.zeros(10, np.float32))
    assert trunc and info["low_level_steps"] == 5
    with pytest.raises(ValueError, match="out of range"):
        FixedTask(gym.make("DCMRLMaze-target-v0"), 99)


def test_torch_skill_policy_is_deterministic():
    policy = _model_policy()
    obs, z = np.ones(4, np.float32), np.zeros(10, np.float32)
    a, b = policy(obs, z), policy(obs, z)
    assert a.shape == (2,) and a.dtype == np.float32 and np.array_equal(a, b) and np.abs(a).max() <= 1
