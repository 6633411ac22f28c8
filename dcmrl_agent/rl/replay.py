"""Replay buffer of high-level transitions, with the frozen skill prior's outputs cached per transition."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

#: ``obs (B, obs_dim) -> (mean, log_std)`` of the skill prior, evaluated without gradients
PriorFn = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


# ------------------------------------------------------------------------------------ replay buffer
@dataclass
class Batch:
    """A minibatch of transitions (tensors on the agent's device)."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor  # (B, 1)
    next_obs: torch.Tensor
    terminated: torch.Tensor  # (B, 1), 1.0 where the episode ended by termination (no bootstrap)
    #: the frozen prior's ``(mean, log_std, next_mean, next_log_std)`` of ``obs`` / ``next_obs``,
    #: when the buffer caches them (``ReplayBuffer(prior=...)``); ``None`` = compute on demand
    prior: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = None


class ReplayBuffer:
    """A ring buffer of transitions in one preallocated torch tensor on ``device``.

    Each row packs ``obs | action | reward | next_obs | terminated``, so a minibatch is a single
    gather; :attr:`obs`, :attr:`actions`, ... are column views of it. Truncated (time-limit)
    transitions are stored with ``terminated=0`` so the target bootstraps.

    With a frozen ``prior`` (``obs -> (mean, log_std)`` of dimension ``action_dim``), each row also
    caches the prior's Gaussians of ``obs`` and ``next_obs``, computed once when the transition is
    added: a transition is sampled many times, and the prior never changes, so updates skip its
    forward pass (:attr:`Batch.prior`).
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        capacity: int,
        device: str | torch.device = "cpu",
        prior: Optional[PriorFn] = None,
    ) -> None:
        self.capacity = int(capacity)
        self.device = torch.device(device)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.prior = prior
        o, a = obs_dim, action_dim
        self._cols = {
            "obs": slice(0, o),
            "actions": slice(o, o + a),
            "rewards": slice(o + a, o + a + 1),
            "next_obs": slice(o + a + 1, 2 * o + a + 1),
            "terminated": slice(2 * o + a + 1, 2 * o + a + 2),
        }
        width = 2 * o + a + 2
        if prior is not None:
            for name in ("prior_mean", "prior_log_std", "next_prior_mean", "next_prior_log_std"):
                self._cols[name] = slice(width, width + a)
                width += a
        self.data = torch.zeros(self.capacity, width, device=self.device)
        self.pos = 0
        self.size = 0

    @property
    def obs(self) -> torch.Tensor:
        return self.data[:, self._cols["obs"]]

    @property
    def actions(self) -> torch.Tensor:
        return self.data[:, self._cols["actions"]]

    @property
    def rewards(self) -> torch.Tensor:
        return self.data[:, self._cols["rewards"]]

    @property
    def next_obs(self) -> torch.Tensor:
        return self.data[:, self._cols["next_obs"]]

    @property
    def terminated(self) -> torch.Tensor:
        return self.data[:, self._cols["terminated"]]

    def __len__(self) -> int:
        return self.size

    def _rows(self, obs: Any, actions: Any, rewards: Any, next_obs: Any, terminated: Any, n: int) -> torch.Tensor:
        def col(x: Any, width: int) -> torch.Tensor:
            return torch.as_tensor(np.asarray(x, dtype=np.float32).reshape(n, width))

        parts = [col(obs, self.obs_dim), col(actions, self.action_dim), col(rewards, 1), col(next_obs, self.obs_dim), col(terminated, 1)]
        parts = [x.to(self.device) for x in parts]
        if self.prior is not None:
            with torch.no_grad():
                mean, log_std = self.prior(torch.cat([parts[0], parts[3]]))
            parts += [mean[:n], log_std[:n], mean[n:], log_std[n:]]
        return torch.cat(parts, dim=1)

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        """Store one transition."""
        self.data[self.pos] = self._rows(obs, action, reward, next_obs, float(terminated), 1)[0]
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(
        self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
    ) -> None:
        """Store ``n`` transitions at once (first dimension ``n``), e.g. from a vector env."""
        n = len(obs)
        idx = (self.pos + torch.arange(n, device=self.device)) % self.capacity
        self.data[idx] = self._rows(obs, actions, rewards, next_obs, np.asarray(terminated, dtype=np.float32), n)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: Optional[torch.Generator] = None) -> Batch:
        """``batch_size`` transitions uniformly with replacement (indices drawn from ``generator``)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        gen_device = generator.device if generator is not None else self.device
        idx = torch.randint(0, self.size, (batch_size,), generator=generator, device=gen_device).to(self.device)
        rows = self.data[idx]
        c = self._cols
        prior = None
        if self.prior is not None:
            prior = (rows[:, c["prior_mean"]], rows[:, c["prior_log_std"]], rows[:, c["next_prior_mean"]], rows[:, c["next_prior_log_std"]])
        return Batch(rows[:, c["obs"]], rows[:, c["actions"]], rows[:, c["rewards"]], rows[:, c["next_obs"]], rows[:, c["terminated"]], prior)

    def state_dict(self) -> dict[str, Any]:
        """The filled part of the buffer (for checkpoints)."""
        return {"data": self.data[: self.size].cpu(), "pos": self.pos, "size": self.size}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        if state["data"].shape[1:] != self.data.shape[1:]:
            raise ValueError(
                f"replay buffer state has rows of width {tuple(state['data'].shape[1:])}, this buffer "
                f"{tuple(self.data.shape[1:])} (different dimensions, or saved with/without a cached prior)"
            )
        self.data[:n] = state["data"].to(self.device)
        self.pos, self.size = int(state["pos"]), n
