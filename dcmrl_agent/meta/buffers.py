"""Per-task replay buffers of meta-training: the encoder buffer (prior-mode episodes) and the actor-critic buffer."""

from __future__ import annotations

from typing import Any, Optional

import torch
from torch import nn

from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.meta.config import MetaConfig
from dcmrl_agent.meta.encoder import transition_features
from dcmrl_agent.rl.replay import ReplayBuffer


# ------------------------------------------------------------------------------------------ buffers
class TaskBuffers:
    """Per-task replay: an actor-critic :class:`~dcmrl_agent.rl.replay.ReplayBuffer` and an encoder buffer.

    The encoder buffer of a task holds the transition features ``(T, feat)`` of its last
    ``encoder_episodes`` prior-mode episodes (time order kept, for two-stage sampling).
    """

    def __init__(
        self, n_tasks: int, obs_dim: int, latent_dim: int, config: MetaConfig, device: torch.device, prior: Optional[nn.Module] = None
    ) -> None:
        self.n_tasks, self.device = n_tasks, device
        self.max_episodes = config.encoder_episodes
        self.ac = [ReplayBuffer(obs_dim, latent_dim, config.buffer_size, device, prior=prior) for _ in range(n_tasks)]
        self.enc: list[list[torch.Tensor]] = [[] for _ in range(n_tasks)]
        self._flat: list[Optional[torch.Tensor]] = [None] * n_tasks

    def add(self, task: int, episode: EpisodeResult, to_encoder: bool) -> None:
        """Store a finished episode's high-level transitions."""
        if episode.high_level_steps == 0:
            return
        self.ac[task].add_batch(episode.obs, episode.skills, episode.rewards, episode.next_obs, episode.terminated)
        if to_encoder:
            feats = episode_features(episode).to(self.device)
            self.enc[task] = (self.enc[task] + [feats])[-self.max_episodes :]
            self._flat[task] = torch.cat(self.enc[task])

    def encoder_set(self, task: int, n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` transitions of the task's encoder buffer drawn uniformly with replacement: ``(n, feat)``."""
        flat = self._flat[task]
        if flat is None:
            raise RuntimeError(f"task {task} has an empty encoder buffer")
        idx = torch.randint(0, flat.shape[0], (n,), generator=generator, device=generator.device).to(flat.device)
        return flat[idx]

    def state_dict(self) -> dict[str, Any]:
        return {"ac": [b.state_dict() for b in self.ac], "enc": [[t.cpu() for t in task] for task in self.enc]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for b, s in zip(self.ac, state["ac"]):
            b.load_state_dict(s)
        self.enc = [[t.to(self.device) for t in task] for task in state["enc"]]
        self._flat = [torch.cat(task) if task else None for task in self.enc]


def episode_features(episode: EpisodeResult) -> torch.Tensor:
    """:func:`~dcmrl_agent.meta.encoder.transition_features` of an episode's high-level transitions, ``(n, feat)``."""
    return transition_features(
        torch.as_tensor(episode.obs), torch.as_tensor(episode.skills), torch.as_tensor(episode.rewards),
        torch.as_tensor(episode.terminated), torch.as_tensor(episode.next_obs),
    )  # fmt: skip
