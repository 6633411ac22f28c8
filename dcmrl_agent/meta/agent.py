"""The meta-learner: the residual skill policy, the task encoder, twin Q on (s, c, z), KL coefficients and GQ-VAEs."""

from __future__ import annotations

import copy
import math
import os
from typing import TYPE_CHECKING, Any, Optional

import torch
from torch import nn

from dcmrl_agent.common.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    load_checkpoint,
    load_config_json,
)
from dcmrl_agent.common.config import ConfigError, from_dict
from dcmrl_agent.common.nets import (
    EnsembleMLP,
    ResidualSkillPolicy,
    init_params_,
)
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.meta.config import STAGE, MetaConfig
from dcmrl_agent.meta.encoder import TaskEncoder, feature_dim
from dcmrl_agent.meta.gqvae import GQVAE
from dcmrl_agent.pretrained import resolve_run_dir

if TYPE_CHECKING:
    from dcmrl_agent.meta.losses import UpdateBatch


# ------------------------------------------------------------------------------------------- model
def _coef(value: float) -> nn.Parameter:
    return nn.Parameter(torch.tensor(math.log(value)))


class MetaAgent(nn.Module):
    """Encoder, residual skill policy, Q-functions, optional GQ-VAEs and the four KL coefficients.

    Args:
        config: sizes and switches.
        obs_dim, latent_dim: the skill model's state and skill dimensions.
        skill_prior: the frozen skill prior ``s -> (mean, log_std)`` (not part of :meth:`agent_state`).
        generator: draws every initial parameter.
    """

    def __init__(self, config: MetaConfig, obs_dim: int, latent_dim: int, skill_prior: nn.Module, generator: torch.Generator) -> None:
        super().__init__()
        c = config
        if c.skill_code_frame not in ("prior", "absolute"):
            raise ConfigError(f"unknown skill_code_frame {c.skill_code_frame!r}; known: prior, absolute")
        self.config = c
        self.obs_dim, self.latent_dim = obs_dim, latent_dim
        self.feature_dim = feature_dim(obs_dim, latent_dim)
        self.prior = skill_prior.requires_grad_(False)
        self.encoder = TaskEncoder(
            self.feature_dim, c.context_dim, c.encoder_hidden, c.encoder_layers, c.encoder_heads, c.encoder_inducing,
            log_std_min=c.log_std_min, log_std_max=c.log_std_max, generator=generator,
        )  # fmt: skip
        hidden = list(c.hidden_sizes)
        self.policy = init_params_(ResidualSkillPolicy(obs_dim, c.context_dim, latent_dim, hidden, c.log_std_min, c.log_std_max), generator)
        self.policy.start_near_prior_()
        self.critic = init_params_(EnsembleMLP(c.n_critics, obs_dim + c.context_dim + latent_dim, hidden, 1), generator)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.context_gq: Optional[GQVAE] = None
        self.skill_gq: Optional[GQVAE] = None
        if c.has_context_gq:
            self.context_gq = GQVAE(c.context_dim, self.feature_dim, c.context_codes, c.quantizer, c.gq_mu, c.gq_decoder_hidden, generator=generator)
        if c.has_skill_gq:
            spread = math.sqrt(2.0 * c.policy_prior_target / latent_dim) if c.skill_code_frame == "prior" else 1.0
            self.skill_gq = GQVAE(
                latent_dim, obs_dim + c.context_dim, c.skill_codes, c.quantizer, c.gq_mu, c.gq_decoder_hidden,
                init_mean_std=spread, generator=generator,
            )  # fmt: skip
            if c.skill_code_frame == "prior":
                # code 0 is the prior itself; the others start as deviations whose KL to the prior
                # is about the policy's prior-mode KL target (mean u ~ N(0, spread^2), scale 1)
                with torch.no_grad():
                    self.skill_gq.codebook.means[0] = 0.0
                    if self.skill_gq.codebook.log_scales is not None:
                        self.skill_gq.codebook.log_scales[0] = 0.0
        self.log_enc_prior, self.log_enc_post = _coef(c.enc_prior_coef), _coef(c.enc_post_coef)
        self.log_policy_prior, self.log_policy_post = _coef(c.policy_prior_coef), _coef(c.policy_post_coef)

    # ---------------------------------------------------------------------------- state
    def agent_state(self) -> dict[str, torch.Tensor]:
        """The state dict without the frozen skill prior."""
        return {k: v for k, v in self.state_dict().items() if not k.startswith("prior.")}

    def load_agent_state(self, state: dict[str, torch.Tensor]) -> None:
        missing, unexpected = self.load_state_dict(state, strict=False)
        bad = [k for k in missing if not k.startswith("prior.")] + list(unexpected)
        if bad:
            raise CheckpointError(f"the checkpoint does not match this model (switches or sizes differ): {bad[:6]}")

    def trainable(self) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if p.requires_grad and not n.startswith("prior.")]

    # ---------------------------------------------------------------------------- context
    def context_dist(self, transitions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Encode sets ``(T, n, feat)``: ``(mean, log_std)`` of the encoder and the (quantised) context Gaussian."""
        mean, log_std = self.encoder(transitions)
        if self.context_gq is None or not self.config.context_gq_execute:
            return mean, log_std, mean, log_std
        q = self.context_gq.quantize(mean, log_std)
        return mean, log_std, q.mean, q.log_std

    # ---------------------------------------------------------------------------- skills
    def policy_dist(self, obs: torch.Tensor, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The skill Gaussian that is executed: the policy's residual Gaussian, quantised when a skill GQ-VAE is on."""
        prior_mean, prior_log_std = self.prior(obs)
        mean, log_std = self.policy(obs, context, prior_mean, prior_log_std)
        return self.quantize_skill(mean, log_std, prior_mean, prior_log_std)

    def skill_to_code_frame(
        self, mean: torch.Tensor, log_std: torch.Tensor, prior_mean: torch.Tensor, prior_log_std: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The skill Gaussian in the coordinates its codebook works in (see ``skill_code_frame``)."""
        if self.config.skill_code_frame == "absolute":
            return mean, log_std
        return (mean - prior_mean) * torch.exp(-prior_log_std), log_std - prior_log_std

    def skill_from_code_frame(
        self, mean: torch.Tensor, log_std: torch.Tensor, prior_mean: torch.Tensor, prior_log_std: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Inverse of :meth:`skill_to_code_frame` (``log_std`` clamped to the policy's range)."""
        if self.config.skill_code_frame == "absolute":
            return mean, log_std
        c = self.config
        return prior_mean + mean * torch.exp(prior_log_std), (prior_log_std + log_std).clamp(c.log_std_min, c.log_std_max)

    def quantize_skill(
        self, mean: torch.Tensor, log_std: torch.Tensor, prior_mean: torch.Tensor, prior_log_std: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The executed skill Gaussian: ``(mean, log_std)`` snapped to its nearest skill code (straight-through)."""
        if self.skill_gq is None or not self.config.skill_gq_execute:
            return mean, log_std
        q = self.skill_gq.quantize(*self.skill_to_code_frame(mean, log_std, prior_mean, prior_log_std))
        return self.skill_from_code_frame(q.mean, q.log_std, prior_mean, prior_log_std)

    @torch.no_grad()
    def restart_codes(
        self,
        batch: UpdateBatch,
        ctx_counts: Optional[torch.Tensor],
        skill_counts: Optional[torch.Tensor],
        generator: torch.Generator,
        initial: bool = False,
    ) -> None:
        """Move codes with a zero count onto random encoder outputs of ``batch`` (``None`` = every code).

        ``initial=True`` is the data-dependent initialisation of the first update; it leaves skill codes
        in the prior's frame alone (they keep their spread around the prior, as policy outputs start at ~0).
        """
        sets = [s for s in (batch.prior_sets, batch.post_sets) if s.shape[0] > 0]
        outs = [self.encoder(s) for s in sets]
        mean, log_std = torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])
        c = self.config
        if self.context_gq is not None and (initial or c.context_restart_dead):
            counts = torch.zeros(self.context_gq.num_codes) if ctx_counts is None else ctx_counts
            self.context_gq.codebook.restart_dead_codes_(counts, mean, log_std, generator)
        if self.skill_gq is None or (initial and c.skill_code_frame == "prior") or not (initial or c.skill_restart_dead):
            return
        T, B = batch.obs.shape[:2]
        ctx = mean[:, None, :].expand(T, B, -1)
        pm, pls = batch.prior[:2] if batch.prior is not None else self.prior(batch.obs)
        sm, sls = self.skill_to_code_frame(*self.policy(batch.obs, ctx, pm, pls), pm, pls)
        counts = torch.zeros(self.skill_gq.num_codes) if skill_counts is None else skill_counts
        self.skill_gq.codebook.restart_dead_codes_(counts, sm, sls, generator)

    def kl_coefs(self) -> dict[str, torch.Tensor]:
        return {
            "enc_prior": self.log_enc_prior.detach().exp(),
            "enc_post": self.log_enc_post.detach().exp(),
            "policy_prior": self.log_policy_prior.detach().exp(),
            "policy_post": self.log_policy_post.detach().exp(),
        }


def load_meta_agent(
    run_dir: str | os.PathLike[str], device: str | torch.device = "cpu", skills_dir: Optional[str | os.PathLike[str]] = None
) -> tuple[MetaAgent, Any, dict[str, Any]]:
    """The meta-trained agent of a ``meta-train`` run directory, its skill model and its ``config.json`` record.

    Args:
        skills_dir: where the run's skills are now (``adapt --skills``), when they were moved since
            meta-training; checked against the recorded ``skills_sha256``. Default: the recorded path.

    Raises:
        CheckpointError: not a meta-training run, its checkpoint is missing / truncated / mismatched,
            or its skills are not where it recorded them (or not the same skills).
    """
    run_dir = resolve_run_dir(run_dir)
    from dcmrl_agent.skills.model import load_skill_model, skills_digest

    run_dir = os.fspath(run_dir)
    record = load_config_json(run_dir)
    if record.get("stage") != STAGE:
        raise CheckpointError(f"--meta {run_dir!r} is a {record.get('stage')!r} run, not a {STAGE!r} run")
    if not isinstance(record.get("config"), dict) or "skills" not in record:
        raise CheckpointError(f"{os.path.join(run_dir, 'config.json')!r} lacks the run's config or its skills")
    if record["config"].get("gqvae", True) and "skill_code_frame" not in record["config"]:
        raise CheckpointError(
            f"{run_dir!r} was meta-trained by an older dcmrl whose GQ-VAEs acted differently (executed codes, "
            "absolute skill codes); meta-train it again"
        )
    # runs recorded before the switch existed valued the raw skill sample
    config = from_dict(MetaConfig, {"critic_clips_skills": False, **record["config"]})
    state = load_checkpoint(os.path.join(run_dir, CHECKPOINT_NAME), ["agent", "epoch"], map_location="cpu")
    dev = resolve_device(device)
    if skills_dir is None:
        skills_dir = record["skills"]
        if not os.path.isdir(resolve_run_dir(skills_dir)):
            raise CheckpointError(
                f"the skills that {run_dir!r} was meta-trained with are gone from {skills_dir!r} (moved or deleted?); "
                "pass --skills DIR with their new place"
            )
        if record.get("skills_sha256") and skills_digest(skills_dir) != record["skills_sha256"]:
            raise CheckpointError(
                f"the skills in {skills_dir!r} changed since {run_dir!r} was meta-trained with them (their checkpoint's "
                "sha256 differs: continued or replaced?); pass --skills DIR with the original skills"
            )
    elif record.get("skills_sha256") and skills_digest(skills_dir) != record["skills_sha256"]:
        raise CheckpointError(
            f"--skills {os.fspath(skills_dir)!r} are not the skills {run_dir!r} was meta-trained with "
            f"(those were in {record['skills']!r}; their checkpoints differ)"
        )
    skills, _ = load_skill_model(skills_dir, dev)
    agent = MetaAgent(config, skills.config.obs_dim, skills.config.latent_dim, skills.prior, torch.Generator().manual_seed(0))
    try:
        agent.load_agent_state(state["agent"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(
            f"the checkpoint of {run_dir!r} does not fit its config and skills ({str(err).splitlines()[0][:120]})"
        ) from None
    return agent.to(dev), skills, record
