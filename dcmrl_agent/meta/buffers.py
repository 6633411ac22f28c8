"""Per-task replay buffers of meta-training: the encoder buffer (prior-mode episodes) and the actor-critic buffer."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import torch
from torch import nn

from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.meta.config import MetaConfig
from dcmrl_agent.meta.encoder import transition_features
from dcmrl_agent.rl.replay import Batch, ReplayBuffer

#: goal-reaching transitions kept per task for goal forcing (the code keeps all of them)
REACH_CAPACITY = 10_000


# ------------------------------------------------------------------------------------------ buffers
class TaskBuffers:
    """Per-task replay: an actor-critic :class:`~dcmrl_agent.rl.replay.ReplayBuffer`, an encoder buffer
    and, for goal-transition forcing, the task's goal-reaching transitions.

    The encoder buffer of a task holds the transition features ``(T, feat)`` of its prior-mode
    episodes in time order (for two-stage sampling): whole episodes, the oldest dropped first while
    the buffer holds more than ``config.encoder_buffer`` transitions (or more than
    ``config.encoder_episodes`` episodes, where that is set); the newest episode always stays.
    Posterior-mode episodes never enter it. Every terminated transition also goes to the task's
    ``reach`` buffer (never emptied, as the code's ``reach_point`` list), which
    :meth:`sample_ac` mixes into the actor-critic batch when ``config.goal_forcing`` is on.
    """

    def __init__(
        self, n_tasks: int, obs_dim: int, latent_dim: int, config: MetaConfig, device: torch.device, prior: Optional[nn.Module] = None
    ) -> None:
        self.n_tasks, self.device = n_tasks, device
        self.max_episodes = config.encoder_episodes
        self.max_transitions = config.encoder_buffer
        self.goal_forcing = config.goal_forcing
        self.ac = [ReplayBuffer(obs_dim, latent_dim, config.buffer_size, device, prior=prior) for _ in range(n_tasks)]
        self.reach = [ReplayBuffer(obs_dim, latent_dim, REACH_CAPACITY, device, prior=prior) for _ in range(n_tasks)]
        self.enc: list[list[torch.Tensor]] = [[] for _ in range(n_tasks)]
        self._flat: list[Optional[torch.Tensor]] = [None] * n_tasks

    def add(self, task: int, episode: EpisodeResult, to_encoder: bool) -> None:
        """Store a finished episode's high-level transitions."""
        if episode.high_level_steps == 0:
            return
        self.ac[task].add_batch(episode.obs, episode.skills, episode.rewards, episode.next_obs, episode.terminated)
        done = np.flatnonzero(np.asarray(episode.terminated).reshape(-1) > 0)
        if len(done):
            self.reach[task].add_batch(
                episode.obs[done], episode.skills[done], np.asarray(episode.rewards)[done], episode.next_obs[done],
                np.asarray(episode.terminated)[done],
            )  # fmt: skip
        if to_encoder:
            feats = episode_features(episode).to(self.device)
            kept = self.enc[task] + [feats]
            if self.max_episodes > 0:
                kept = kept[-self.max_episodes :]
            total = sum(t.shape[0] for t in kept)
            while self.max_transitions > 0 and len(kept) > 1 and total > self.max_transitions:
                total -= kept.pop(0).shape[0]
            self.enc[task] = kept
            self._flat[task] = torch.cat(kept)

    def encoder_size(self, task: int) -> int:
        """Transitions in the task's encoder buffer."""
        flat = self._flat[task]
        return 0 if flat is None else int(flat.shape[0])

    def encoder_set(self, task: int, n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` transitions of the task's encoder buffer drawn uniformly with replacement: ``(n, feat)``."""
        flat = self._flat[task]
        if flat is None:
            raise RuntimeError(f"task {task} has an empty encoder buffer")
        idx = torch.randint(0, flat.shape[0], (n,), generator=generator, device=generator.device).to(flat.device)
        return flat[idx]

    def sample_ac(self, task: int, n: int, generator: torch.Generator) -> Batch:
        """``n`` actor-critic transitions of the task; with goal forcing, the last one is a stored
        goal-reaching transition once the task has any (the code's ``sample_reach_Maze``)."""
        if not (self.goal_forcing and len(self.reach[task]) > 0 and n > 1):
            return self.ac[task].sample(n, generator)
        rest, goal = self.ac[task].sample(n - 1, generator), self.reach[task].sample(1, generator)
        cat = lambda a, b: torch.cat([a, b])  # noqa: E731
        prior = None if rest.prior is None else tuple(cat(a, b) for a, b in zip(rest.prior, goal.prior))  # type: ignore[arg-type]
        return Batch(
            cat(rest.obs, goal.obs), cat(rest.actions, goal.actions), cat(rest.rewards, goal.rewards),
            cat(rest.next_obs, goal.next_obs), cat(rest.terminated, goal.terminated), prior,  # type: ignore[arg-type]
        )  # fmt: skip

    def state_dict(self) -> dict[str, Any]:
        return {
            "ac": [b.state_dict() for b in self.ac],
            "reach": [b.state_dict() for b in self.reach],
            "enc": [[t.cpu() for t in task] for task in self.enc],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for b, s in zip(self.ac, state["ac"]):
            b.load_state_dict(s)
        for b, s in zip(self.reach, state.get("reach", [])):
            b.load_state_dict(s)
        self.enc = [[t.to(self.device) for t in task] for task in state["enc"]]
        self._flat = [torch.cat(task) if task else None for task in self.enc]


def episode_features(episode: EpisodeResult) -> torch.Tensor:
    """:func:`~dcmrl_agent.meta.encoder.transition_features` of an episode's high-level transitions, ``(n, feat)``."""
    return transition_features(
        torch.as_tensor(episode.obs), torch.as_tensor(episode.skills), torch.as_tensor(episode.rewards),
        torch.as_tensor(episode.terminated), torch.as_tensor(episode.next_obs),
    )  # fmt: skip
