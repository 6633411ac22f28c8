"""The skill model of SPiRL-style pre-training: skill encoder ``q(z | s, a)`` (LSTM), closed-loop
skill policy ``pi(a | s, z)`` and skill prior ``p(z | s)``; and how a ``pretrain-skills`` run
directory is read back (:func:`load_skill_model`). Training is in :mod:`dcmrl_agent.skills.pretrain`."""

from __future__ import annotations

import os
from typing import Optional

import torch
from torch import nn

from dcmrl_agent.common.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    file_digest,
    load_checkpoint,
    load_config_json,
)
from dcmrl_agent.common.config import SkillConfig, from_dict
from dcmrl_agent.common.nets import (
    GaussianMLP,
    LSTMEncoder,
    gaussian_log_prob,
    kl_diag_gaussians,
    kl_to_standard_normal,
    mlp,
    rsample,
)
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.pretrained import resolve_run_dir

STAGE = "pretrain-skills"


# ------------------------------------------------------------------------------------------ model
class SkillModel(nn.Module):
    """Skill encoder q(z | s, a), closed-loop skill policy pi(a | s, z) and skill prior p(z | s_0).

    Args:
        config: sizes of the three networks (``obs_dim``, ``action_dim``, ``latent_dim``, ...).
    """

    def __init__(self, config: SkillConfig) -> None:
        super().__init__()
        c = config
        self.config = c
        self.encoder = LSTMEncoder(c.obs_dim + c.action_dim, c.encoder_hidden, c.latent_dim, c.log_std_min, c.log_std_max)
        policy_hidden = [c.policy_hidden] * c.policy_layers
        if c.policy_loss == "gaussian":
            self.policy: nn.Module = GaussianMLP(c.obs_dim + c.latent_dim, c.action_dim, policy_hidden, c.log_std_min, c.log_std_max)
        elif c.policy_loss == "mse":
            self.policy = mlp(c.obs_dim + c.latent_dim, policy_hidden, c.action_dim)
        else:
            raise ValueError(f"policy_loss must be 'mse' or 'gaussian', got {c.policy_loss!r}")
        self.prior = GaussianMLP(c.obs_dim, c.latent_dim, [c.prior_hidden] * c.prior_layers, c.log_std_min, c.log_std_max)

    def encode(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | s, a) of chunks ``obs (B, H, obs_dim)``, ``actions (B, H, action_dim)`` -> ``(mean, log_std)``."""
        return self.encoder(torch.cat([obs, actions], dim=-1))

    def policy_dist(self, obs: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
        """pi(a | s, z): ``(mean, log_std)``; ``log_std`` is ``None`` for the MSE policy."""
        out = self.policy(torch.cat([obs, z], dim=-1))
        if isinstance(out, tuple):
            return out
        return out, None

    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The skill policy's deterministic action (its mean), clipped to ``[-1, 1]``."""
        return self.policy_dist(obs, z)[0].clamp(-1.0, 1.0)

    def prior_dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """p(z | s_0): ``(mean, log_std)``."""
        return self.prior(obs)

    def losses(
        self, obs: torch.Tensor, actions: torch.Tensor, generator: Optional[torch.Generator] = None
    ) -> dict[str, torch.Tensor]:
        """Training losses of a batch of chunks; ``"loss"`` is the total to minimise.

        Keys: ``loss``, ``rec`` (behaviour cloning), ``kl`` (KL(q || N(0, I))), ``prior_kl`` (KL(sg[q] || p)).
        """
        mean_q, log_std_q = self.encode(obs, actions)
        z = rsample(mean_q, log_std_q, generator)
        horizon = obs.shape[1]
        act_mean, act_log_std = self.policy_dist(obs, z[:, None, :].expand(-1, horizon, -1))
        if act_log_std is None:
            rec = (act_mean - actions).pow(2).sum(-1).mean()
        else:
            rec = -gaussian_log_prob(actions, act_mean, act_log_std).mean()
        kl = kl_to_standard_normal(mean_q, log_std_q).mean()
        mean_p, log_std_p = self.prior_dist(obs[:, 0])
        prior_kl = kl_diag_gaussians(mean_q.detach(), log_std_q.detach(), mean_p, log_std_p).mean()
        loss = rec + self.config.beta * kl + prior_kl
        return {"loss": loss, "rec": rec, "kl": kl, "prior_kl": prior_kl}

    @torch.no_grad()
    def validation_metrics(self, obs: torch.Tensor, actions: torch.Tensor) -> dict[str, float]:
        """Deterministic validation numbers (z = the encoder's mean).

        ``val_rec_mse``: mean squared action error per action dimension; ``val_kl``: KL(q || N(0, I));
        ``val_prior_kl``: KL(q || p).
        """
        mean_q, log_std_q = self.encode(obs, actions)
        horizon = obs.shape[1]
        act = self.policy_dist(obs, mean_q[:, None, :].expand(-1, horizon, -1))[0]
        mean_p, log_std_p = self.prior_dist(obs[:, 0])
        return {
            "val_rec_mse": float((act - actions).pow(2).mean()),
            "val_kl": float(kl_to_standard_normal(mean_q, log_std_q).mean()),
            "val_prior_kl": float(kl_diag_gaussians(mean_q, log_std_q, mean_p, log_std_p).mean()),
        }


def load_skill_model(run_dir: str | os.PathLike[str], device: str | torch.device = "cpu") -> tuple[SkillModel, SkillConfig]:
    """The trained :class:`SkillModel` of a ``pretrain-skills`` run directory (in eval mode) and its config.

    Raises:
        CheckpointError: the directory is not a skill run, or its checkpoint is missing or unreadable.
    """
    run_dir = resolve_run_dir(run_dir)
    record = load_config_json(run_dir)
    if record.get("stage") != STAGE:
        raise CheckpointError(f"--skills {os.fspath(run_dir)!r} is a {record.get('stage')!r} run, not a {STAGE!r} run")
    if not isinstance(record.get("config"), dict):
        raise CheckpointError(f"{os.path.join(os.fspath(run_dir), 'config.json')!r} has no skill config")
    config = from_dict(SkillConfig, record["config"])
    state = load_checkpoint(os.path.join(os.fspath(run_dir), CHECKPOINT_NAME), ["model"], map_location="cpu")
    model = SkillModel(config)
    model.load_state_dict(state["model"])
    return model.to(resolve_device(device)).eval(), config


def skills_digest(run_dir: str | os.PathLike[str]) -> str:
    """The SHA-256 of a ``pretrain-skills`` run's checkpoint: identifies the skills wherever the folder moves."""
    path = os.path.join(resolve_run_dir(run_dir), CHECKPOINT_NAME)
    if not os.path.isfile(path):
        raise CheckpointError(f"no checkpoint at {path!r}")
    return file_digest(path)
