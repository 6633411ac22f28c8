"""A Gymnasium wrapper that turns a low-level env and a frozen skill policy into a high-level env.

The high-level action is a skill latent ``z``; one high-level step runs the skill policy
``pi(a | s, z)`` for ``horizon`` low-level steps (fewer if the episode terminates or is
truncated), returns the summed reward, and the ``info`` of the last low-level step with
``info["low_level_steps"]`` (steps run in this high-level step) added. The observation is the
low-level observation after the last step, so it is the ``s_0`` of the next skill.

Any RL library that speaks Gymnasium can learn on it (SB3, CleanRL, :mod:`dcmrl_agent.rl.sac`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Optional, SupportsFloat

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

#: ``(observation (obs_dim,), latent (latent_dim,)) -> action (action_dim,)``
SkillPolicyFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class TorchSkillPolicy:
    """Adapts a skill model (anything with ``act(obs, z) -> action`` on tensors) to :data:`SkillPolicyFn`.

    Runs under ``torch.no_grad`` on the model's device; returns ``float32`` numpy actions.
    """

    def __init__(self, model: Any, device: str | torch.device = "cpu") -> None:
        self.model = model
        self.device = torch.device(device)

    def __call__(self, obs: np.ndarray, z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)[None]
            zz = torch.as_tensor(np.asarray(z, dtype=np.float32), device=self.device)[None]
            return self.model.act(o, zz)[0].cpu().numpy().astype(np.float32)


class SkillEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """High-level env: action = skill latent ``z`` in ``[-latent_bound, latent_bound]^latent_dim``.

    Args:
        env: the low-level env (flat ``Box`` observations).
        skill_policy: the frozen closed-loop skill policy ``(obs, z) -> action``.
        latent_dim: dimension of ``z``.
        horizon: low-level steps per high-level step (the skill horizon H).
        latent_bound: ``z`` is clipped to this box (also the action space's bounds; a Gaussian
            policy over skills rarely leaves it, but libraries need finite bounds).
        normalize_actions: make the action space ``[-1, 1]^latent_dim`` and use
            ``z = latent_bound * action`` (what SB3 and Gymnasium's checker recommend); the default
            keeps actions in z-space, as KL-regularised SAC on the skill prior needs.
    """

    def __init__(
        self,
        env: gym.Env,
        skill_policy: SkillPolicyFn,
        latent_dim: int = 10,
        horizon: int = 10,
        latent_bound: float = 4.0,
        normalize_actions: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, skill_policy=skill_policy, latent_dim=latent_dim, horizon=horizon, latent_bound=latent_bound,
            normalize_actions=normalize_actions,
        )
        gym.Wrapper.__init__(self, env)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if not isinstance(env.observation_space, spaces.Box):
            raise TypeError(f"SkillEnv needs a Box observation space, got {env.observation_space}")
        self.skill_policy = skill_policy
        self.horizon = int(horizon)
        self.latent_dim = int(latent_dim)
        self.latent_bound = float(latent_bound)
        self.normalize_actions = bool(normalize_actions)
        high = 1.0 if self.normalize_actions else self.latent_bound
        self.action_space = spaces.Box(-high, high, shape=(self.latent_dim,), dtype=np.float32)
        self._obs: Optional[np.ndarray] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("SkillEnv.step() called before reset()")
        z = np.asarray(action, dtype=np.float32).reshape(self.latent_dim)
        if self.normalize_actions:
            z = z * np.float32(self.latent_bound)
        z = np.clip(z, -self.latent_bound, self.latent_bound)
        total = 0.0
        terminated = truncated = False
        info: dict[str, Any] = {}
        obs = self._obs
        steps = 0
        for _ in range(self.horizon):
            obs, reward, terminated, truncated, info = self.env.step(self.skill_policy(obs, z))
            total += float(reward)
            steps += 1
            if terminated or truncated:
                break
        self._obs = obs
        info = dict(info)
        info["low_level_steps"] = steps
        return obs, total, terminated, truncated, info
