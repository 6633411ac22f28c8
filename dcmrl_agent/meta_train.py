"""DCMRL meta-training (SiMPL's skill-based meta-RL plus contrastive task contexts and GQ-VAEs).

What is trained, on a family of meta-training tasks with a frozen pre-trained skill model:

* a task-context encoder ``q(c | X)`` (:class:`~dcmrl_agent.encoder.TaskEncoder`, a set transformer
  over high-level transitions ``X = {(s, z, r, done, s')}``) giving a Gaussian context, regularised
  toward ``N(0, I)`` by learnable coefficients ``beta_prior`` / ``beta_post`` with target KLs;
* a high-level skill policy ``pi(z | s, c)``: a Gaussian *residual* on the skill prior ``p(z | s)``
  (mean = prior mean + MLP output; log-std = prior log-std + MLP output), regularised toward the
  prior by learnable coefficients ``alpha_prior`` / ``alpha_post`` with target KLs;
* Q-functions ``Q(s, c, z)`` (an :class:`~dcmrl_agent.nets.EnsembleMLP`, minimum over them in the
  target), whose loss also trains the encoder (as in SiMPL and PEARL); the actor sees ``c`` detached.
* DCMRL's additions (each a switch): a cosine triplet loss on the contexts of anchor / positive /
  negative transition sets from :class:`~dcmrl_agent.contrastive.TwoStageSampler`
  (``contrastive``), and GQ-VAEs (:class:`~dcmrl_agent.gqvae.GQVAE`) on the task context and on the
  policy's skill Gaussian (``gqvae``, ``quantizer="gq"|"vq"``, ``context_codes``, ``skill_codes``).
  SiMPL is this code with both switches off.

"Prior" and "posterior" modes (SiMPL): in every update some tasks are conditioned on only
``prior_transitions`` transitions (4 in the maze) and the others on ``posterior_transitions``
(8192); each mode has its own KL coefficients and targets. During collection, prior-mode episodes
use ``c ~ N(0, I)`` (the encoder's prior: exploration, what meta-testing starts from) and fill the
task's *encoder buffer* (its last ``encoder_episodes`` prior-mode episodes) as well as its
actor-critic buffer; posterior-mode episodes use ``c ~ q(c | X)`` with ``X`` drawn from the
encoder buffer and fill the actor-critic buffer only.

One epoch = one prior-mode and one posterior-mode episode per task (``prior_episodes`` /
``posterior_episodes``), all of them collected in lockstep by :func:`~dcmrl_agent.collect.collect_episodes`,
then ``updates_per_epoch`` gradient steps (default: from ``reuse_rate``, SiMPL's number of times a
collected transition is reused: ``reuse_rate * new transitions / transitions per update``).

Choices of this implementation (the paper leaves them open; see also :class:`MetaConfig`):

* the context GQ-VAE reconstructs the mean transition feature of the conditioning set (a fixed-size
  summary of the set ``X``); the skill GQ-VAE reconstructs the policy's input ``(s, sg[c])``; both
  targets are standardised (:func:`reconstruction_target`);
* by default the GQ-VAEs *cluster* the encoders' Gaussians (their three losses train the codes, the
  decoders and, through commitment and reconstruction, the encoders) while the critic, the actor
  and the collector use the encoders' own Gaussians (``context_gq_execute`` / ``skill_gq_execute``
  = False). Executing the matched codes instead (True) is implemented and tested, but on the maze
  it stalled meta-training in every variant measured: executed context codes stopped carrying task
  information (the policy's prior- and posterior-mode KLs became identical), and skills snapped to
  16 global Gaussians could not get near the state-dependent skill prior, so the policy's KL
  coefficient grew 200-fold and the Q-values went negative;
* skill codes live in the skill prior's standardised frame (``skill_code_frame="prior"``): a code is
  a deviation ``((mean - prior_mean) / prior_std, log_std - prior_log_std)``, the same in every
  state, and code 0 starts as the prior itself;
* the KL terms are computed on the encoder's own Gaussian for the encoder and on the executed
  Gaussian for the policy;
* context codes are initialised from data on the first update (each code copies a random encoder
  output of that batch), skill codes spread around the prior; after every epoch, codes no input
  matched are restarted onto random encoder outputs (``*_restart_dead``);
* posterior contexts for an epoch's posterior-mode episodes come from the encoder buffer as it was
  before the epoch's prior-mode episodes (they are collected in the same lockstep batch).

A run directory holds ``config.json``, ``progress.csv`` (one row per epoch) and ``checkpoint.pt``
(model, optimiser, every buffer, both random generators); ``resume=True`` continues exactly.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Optional

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from dcmrl_agent.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    check_same_run,
    load_checkpoint,
    load_config_json,
    numpy_rng_state,
    refuse_existing_run,
    save_checkpoint,
    save_config_json,
    set_numpy_rng_state,
    set_torch_rng_state,
    torch_rng_state,
)
from dcmrl_agent.collect import EpisodeResult, collect_episodes
from dcmrl_agent.config import DOMAINS, PRESETS, ConfigError, from_dict, to_dict
from dcmrl_agent.contrastive import TwoStageSampler, cosine_triplet_loss
from dcmrl_agent.encoder import TaskEncoder, feature_dim, transition_features
from dcmrl_agent.gqvae import GQVAE
from dcmrl_agent.nets import (
    EnsembleMLP,
    GaussianHead,
    init_params_,
    kl_diag_gaussians,
    kl_to_standard_normal,
    mlp,
    rsample,
)
from dcmrl_agent.sac import ReplayBuffer, _fast_adam_kwargs
from dcmrl_agent.utils import CSVLog, resolve_device

STAGE = "meta-train"


# ------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class MetaConfig:
    """Meta-training settings (SiMPL + DCMRL). Sizes per task unless said otherwise."""

    domain: str = "maze"
    #: number of meta-training tasks used: the first ``tasks`` of the env's family (0 = all)
    tasks: int = 0
    #: cap on low-level steps per episode (0 = the env's own time limit: 2000 maze, 280 kitchen)
    max_episode_steps: int = 0
    #: executed skills are clipped to [-latent_bound, latent_bound]
    latent_bound: float = 4.0
    # ---- task-context encoder (set transformer)
    #: context dimension e (5 maze, 6 kitchen)
    context_dim: int = 5
    encoder_hidden: int = 128
    encoder_layers: int = 2
    encoder_heads: int = 4
    encoder_inducing: int = 32
    # ---- high-level policy and Q-functions
    #: hidden layers of the residual policy and of each Q-function (256 x 3 maze, 128 x 5 kitchen)
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    n_critics: int = 2
    #: Adam learning rate of everything (betas 0.9 / 0.999)
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    #: the KL term of the critic target is clamped to this value (5 maze, 6 kitchen)
    kl_clip: float = 5.0
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    # ---- learnable KL coefficients: initial values and target KLs (prior / posterior modes)
    enc_prior_coef: float = 1e-5
    enc_post_coef: float = 3e-6
    enc_prior_target: float = 1.0
    enc_post_target: float = 10.0
    policy_prior_coef: float = 3e-3
    policy_post_coef: float = 1e-3
    policy_prior_target: float = 0.5
    policy_post_target: float = 1.0
    # ---- conditioning and batches
    #: transitions the encoder sees in prior mode (4 maze, 2 kitchen) and in posterior mode (8192 / 1024)
    prior_transitions: int = 4
    posterior_transitions: int = 8192
    #: tasks per update in prior / posterior mode (SiMPL's code: 4 + 26; the paper: 20 in all)
    prior_tasks_per_update: int = 4
    posterior_tasks_per_update: int = 16
    #: actor-critic transitions per task per update (1024 maze, 256 kitchen)
    batch_per_task: int = 1024
    #: capacity of each task's actor-critic buffer (20000 maze, 3000 kitchen)
    buffer_size: int = 20_000
    #: prior-mode episodes kept per task in its encoder buffer
    encoder_episodes: int = 50
    # ---- the loop
    #: meta-training epochs (1000 maze, 500 kitchen in the paper)
    epochs: int = 1000
    #: prior-mode episodes per task collected before the first update
    warmup_episodes: int = 2
    #: prior-mode and posterior-mode episodes per task per epoch
    prior_episodes: int = 1
    posterior_episodes: int = 1
    #: gradient steps per epoch; 0 = ceil(reuse_rate * new transitions / transitions per update)
    updates_per_epoch: int = 0
    #: SiMPL's reuse rate (256)
    reuse_rate: float = 256.0
    #: write a checkpoint every this many epochs (and at the end)
    checkpoint_every: int = 10
    # ---- DCMRL: contrastive task contexts
    contrastive: bool = True
    #: weight of the triplet loss (1e-4 maze, 1e-1 kitchen) and its margin (1.0)
    contrastive_weight: float = 1e-4
    contrastive_margin: float = 1.0
    #: triplets per update; stage-one segment length and sub-sample size (high-level transitions)
    contrastive_batch: int = 32
    contrastive_segment: int = 64
    contrastive_subsample: int = 32
    # ---- DCMRL: GQ-VAEs on contexts and skills
    gqvae: bool = True
    quantizer: Literal["gq", "vq"] = "gq"
    context_codes: int = 16
    skill_codes: int = 16
    #: weight mu of the codebook term (mu = eta = iota = 0.25)
    gq_mu: float = 0.25
    #: weights of the context and skill GQ losses in the total (the public code's 1e-5 / 1e-4)
    context_gq_weight: float = 1e-5
    skill_gq_weight: float = 1e-4
    #: hidden layers of both GQ decoders
    gq_decoder_hidden: tuple[int, ...] = (128, 128)
    #: initialise the context codes (and skill codes with skill_code_frame="absolute") from the first update's encoder outputs
    gq_data_init: bool = True
    #: weights of the commitment terms (encoder toward its code) in the total loss, separate from
    #: the part weights above (default: the same). When the codes are executed, the critic's and the
    #: actor's gradients reach the encoders straight through the quantisers and only this term pulls
    #: them back: at 1e-5 the context encoder ran away from its codes (KL > 200), at 1.0 it was pinned
    #: to them and stopped telling tasks apart, and a skill policy at 1.0 was pinned to the prior
    context_commitment_weight: float = 1e-5
    skill_commitment_weight: float = 1e-4
    #: re-initialise, after every epoch's updates, each code no input matched during the epoch to a
    #: random encoder output of the last update (without it the context codes collapsed to one or two)
    context_restart_dead: bool = True
    skill_restart_dead: bool = True
    #: downstream use of the quantised Gaussians: True = the matched code is what the critic and the
    #: actor see and what is executed; False (default) = the encoder's own Gaussian is, and the GQ-VAE
    #: clusters it through its losses. Executing the codes stalled meta-training on the maze in every
    #: variant measured (see the README's DCMRL notes), hence the default
    context_gq_execute: bool = False
    skill_gq_execute: bool = False
    #: where skill codes live: ``"prior"`` (default) = in the skill prior's standardised frame,
    #: ``u = (mean - prior_mean) / prior_std``, ``log_std - prior_log_std``, so a code is a
    #: state-independent deviation from the state's prior and code (0, 0) is the prior itself;
    #: ``"absolute"`` = the policy's Gaussian itself is snapped to one of K global Gaussians
    #: (measured on the maze: KL(pi || prior) cannot reach its target and meta-training stalls)
    skill_code_frame: Literal["prior", "absolute"] = "prior"

    @property
    def has_context_gq(self) -> bool:
        """Whether the task context has a GQ-VAE (``gqvae`` on and ``context_codes > 0``)."""
        return self.gqvae and self.context_codes > 0

    @property
    def has_skill_gq(self) -> bool:
        """Whether the skill has a GQ-VAE (``gqvae`` on and ``skill_codes > 0``)."""
        return self.gqvae and self.skill_codes > 0

    @property
    def method(self) -> str:
        """``"simpl"`` with both additions off, else ``"dcmrl"``."""
        return "dcmrl" if (self.contrastive or self.gqvae) else "simpl"


def _meta_paper(domain: str) -> MetaConfig:
    if domain == "maze":
        return MetaConfig()
    return MetaConfig(
        domain="kitchen",
        context_dim=6,
        hidden_sizes=(128,) * 5,
        kl_clip=6.0,
        enc_prior_coef=1e-3,
        enc_post_coef=1e-4,
        enc_prior_target=2.0,
        enc_post_target=10.0,
        policy_prior_coef=0.05,
        policy_post_coef=0.03,
        policy_prior_target=0.1,
        policy_post_target=4.0,
        prior_transitions=2,
        posterior_transitions=1024,
        batch_per_task=256,
        buffer_size=3_000,
        epochs=500,
        contrastive_weight=1e-1,
    )


def _meta_quick(domain: str) -> MetaConfig:
    """Sized to meta-train on DCMRLMaze-train10-v0 in about an hour on a 2-core CPU.

    Measured: ~14 s per epoch with one torch thread (100 updates of 10 tasks x 256 transitions ~12 s,
    20 lockstep episodes of 2000 steps ~2 s), so 200 epochs ~47 min. The kitchen's physics is ~150x
    slower per step (one epoch over all 23 orderings took ~80 s on a busy machine), so its quick
    preset meta-trains on 10 orderings for 50 epochs.
    """
    return dataclasses.replace(
        _meta_paper(domain),
        encoder_hidden=64,
        encoder_layers=1,
        encoder_inducing=16,
        hidden_sizes=(128, 128, 128),
        posterior_transitions=256,
        prior_tasks_per_update=2,
        posterior_tasks_per_update=8,
        batch_per_task=256,
        buffer_size=20_000 if domain == "maze" else 3_000,
        encoder_episodes=4,
        epochs=200 if domain == "maze" else 50,
        tasks=0 if domain == "maze" else 10,  # kitchen: the first 10 of the 23 training orderings
        updates_per_epoch=100,
        checkpoint_every=5,
        contrastive_batch=16,
        contrastive_segment=48,
        contrastive_subsample=16,
        gq_decoder_hidden=(64,),
    )


def _meta_smoke(domain: str) -> MetaConfig:
    return dataclasses.replace(
        _meta_paper(domain),
        tasks=2,
        max_episode_steps=60,
        encoder_hidden=16,
        encoder_layers=1,
        encoder_heads=2,
        encoder_inducing=4,
        hidden_sizes=(32, 32),
        posterior_transitions=16,
        prior_tasks_per_update=1,
        posterior_tasks_per_update=2,
        batch_per_task=16,
        buffer_size=500,
        encoder_episodes=2,
        epochs=2,
        warmup_episodes=1,
        updates_per_epoch=3,
        checkpoint_every=1,
        contrastive_batch=4,
        contrastive_segment=4,
        contrastive_subsample=2,
        context_codes=4,
        skill_codes=4,
        gq_decoder_hidden=(16,),
    )


_META_PRESETS = {"smoke": _meta_smoke, "quick": _meta_quick, "paper": _meta_paper}


def meta_preset(name: str, domain: str = "maze") -> MetaConfig:
    """The named :class:`MetaConfig` preset (``smoke`` / ``quick`` / ``paper``) for ``domain``.

    Raises:
        ConfigError: unknown preset name or domain.
    """
    if domain not in DOMAINS:
        raise ConfigError(f"unknown domain {domain!r}; known domains: {', '.join(DOMAINS)}")
    if name not in _META_PRESETS:
        raise ConfigError(f"unknown preset {name!r} for MetaConfig; known presets: {', '.join(PRESETS)}")
    return _META_PRESETS[name](domain)


def with_switches(
    config: MetaConfig,
    *,
    contrastive: Optional[bool] = None,
    gqvae: Optional[bool] = None,
    quantizer: Optional[str] = None,
    context_codes: Optional[int] = None,
    skill_codes: Optional[int] = None,
    epochs: Optional[int] = None,
    execute_codes: Optional[bool] = None,
) -> MetaConfig:
    """``config`` with the ablation switches that are not ``None`` applied (the CLI's flags)."""
    changes: dict[str, Any] = {}
    if execute_codes is not None:
        changes.update(context_gq_execute=execute_codes, skill_gq_execute=execute_codes)
    for name, value in (("contrastive", contrastive), ("gqvae", gqvae), ("quantizer", quantizer),
                        ("context_codes", context_codes), ("skill_codes", skill_codes), ("epochs", epochs)):  # fmt: skip
        if value is not None:
            changes[name] = value
    if changes.get("quantizer", config.quantizer) not in ("gq", "vq"):
        raise ConfigError(f"unknown quantizer {changes['quantizer']!r}; known quantizers: gq, vq")
    for name in ("context_codes", "skill_codes"):
        if name in changes and changes[name] < 0:
            raise ConfigError(f"{name} must be positive (or 0: no GQ-VAE there), got {changes[name]}")
    if "epochs" in changes and changes["epochs"] < 1:
        raise ConfigError(f"epochs must be positive, got {changes['epochs']}")
    return dataclasses.replace(config, **changes)


def domain_of_env(env_id: str) -> str:
    """``"maze"`` or ``"kitchen"`` from a dcmrl env id.

    Raises:
        ConfigError: the id names neither domain.
    """
    low = env_id.lower()
    if "kitchen" in low:
        return "kitchen"
    if "maze" in low:
        return "maze"
    raise ConfigError(f"env id {env_id!r} is neither a maze nor a kitchen id (e.g. DCMRLMaze-train10-v0, DCMRLKitchen-train-v0)")


def make_env(env_id: str, max_episode_steps: int = 0) -> gym.Env:
    """``gym.make(env_id)`` (dcmrl ids registered), with a clear error for an unknown id."""
    import dcmrl_envs  # noqa: F401  (registers the ids)

    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as err:
        raise ConfigError(f"cannot make env {env_id!r}: {err}") from err


# ------------------------------------------------------------------------------------------- model
class ResidualSkillPolicy(nn.Module):
    """``pi(z | s, c)``: a Gaussian residual on the skill prior ``p(z | s)``.

    ``mean = prior_mean + delta_mean(s, c)``, ``log_std = clamp(prior_log_std + delta_log_std(s, c))``.
    The last layer starts at 1/100 of its default scale, so the initial policy is close to the prior.
    """

    def __init__(self, obs_dim: int, context_dim: int, latent_dim: int, hidden: Sequence[int], log_std_min: float, log_std_max: float) -> None:
        super().__init__()
        self.body = mlp(obs_dim + context_dim, hidden)
        self.head = GaussianHead(hidden[-1] if hidden else obs_dim + context_dim, latent_dim, -1e9, 1e9)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)

    def forward(
        self, obs: torch.Tensor, context: torch.Tensor, prior_mean: torch.Tensor, prior_log_std: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        d_mean, d_log_std = self.head(self.body(torch.cat([obs, context], -1)))
        return prior_mean + d_mean, (prior_log_std + d_log_std).clamp(self.log_std_min, self.log_std_max)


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
        with torch.no_grad():
            self.policy.head.linear.weight.mul_(0.01)
            self.policy.head.linear.bias.mul_(0.01)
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

    def kl_coefs(self) -> dict[str, torch.Tensor]:
        return {
            "enc_prior": self.log_enc_prior.detach().exp(),
            "enc_post": self.log_enc_post.detach().exp(),
            "policy_prior": self.log_policy_prior.detach().exp(),
            "policy_post": self.log_policy_post.detach().exp(),
        }


# ------------------------------------------------------------------------------------------ buffers
class TaskBuffers:
    """Per-task replay: an actor-critic :class:`~dcmrl_agent.sac.ReplayBuffer` and an encoder buffer.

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
    """:func:`~dcmrl_agent.encoder.transition_features` of an episode's high-level transitions, ``(n, feat)``."""
    return transition_features(
        torch.as_tensor(episode.obs), torch.as_tensor(episode.skills), torch.as_tensor(episode.rewards),
        torch.as_tensor(episode.terminated), torch.as_tensor(episode.next_obs),
    )  # fmt: skip


# ------------------------------------------------------------------------------------------ losses
@dataclass
class UpdateBatch:
    """One update's data: ``T = Tp + Tq`` tasks, the first ``Tp`` in prior mode.

    ``prior_sets (Tp, n_p, feat)``, ``post_sets (Tq, n_q, feat)``; actor-critic tensors ``(T, B, .)``;
    optional contrastive ``triplets`` = (anchor, positive, negative) ``(M, n, feat)``.
    """

    prior_sets: torch.Tensor
    post_sets: torch.Tensor
    obs: torch.Tensor
    skills: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    triplets: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = None
    #: the skill prior's cached ``(mean, log_std, next_mean, next_log_std)``, each ``(T, B, latent)``
    prior: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = None


def reconstruction_target(x: torch.Tensor, reference: Optional[torch.Tensor] = None) -> torch.Tensor:
    """What a GQ-VAE decoder reconstructs from ``x`` ``(..., D)``: ``x`` standardised per feature
    with the statistics of ``reference`` (``(..., D)``, default ``x``; detached) and divided by
    ``sqrt(D)``, so the summed squared error is a mean over features of order one whatever the raw
    scale (maze positions reach 20).

    Why: the reconstruction gradient reaches the encoder straight through the quantiser, and only
    the commitment term pulls the encoder back toward its code, so the encoder settles where the two
    balance, at a distance that grows with the reconstruction error's scale. On raw features
    (errors in the hundreds) the encoders ran far from their codes (encoder KL above 200).
    """
    x = x.detach()
    flat = (x if reference is None else reference.detach()).reshape(-1, x.shape[-1])
    std = flat.std(0, unbiased=False).clamp(min=1e-3) if flat.shape[0] > 1 else torch.ones_like(flat[0])
    return (x - flat.mean(0)) / (std * math.sqrt(x.shape[-1]))


def actor_critic_losses(
    agent: MetaAgent,
    obs: torch.Tensor,
    skills: torch.Tensor,
    rewards: torch.Tensor,
    next_obs: torch.Tensor,
    terminated: torch.Tensor,
    context: torch.Tensor,
    alpha: torch.Tensor,
    generator: torch.Generator,
    prior: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = None,
) -> dict[str, torch.Tensor]:
    """KL-regularised SAC losses over skills, for ``T`` tasks of ``B`` transitions each.

    Args:
        obs, skills, next_obs: ``(T, B, .)``; ``rewards``, ``terminated``: ``(T, B, 1)``.
        context: ``(T, ctx)``; the critic sees it with gradient (it trains the encoder), the actor detached.
        alpha: ``(T, 1)`` the policy KL coefficient of each task (no gradient).
        prior: the skill prior's ``(mean, log_std)`` of ``obs`` and of ``next_obs`` when the replay
            buffer cached them (:attr:`~dcmrl_agent.sac.Batch.prior`); ``None`` = evaluate the prior.

    Returns:
        ``critic``, ``actor``, ``kl`` (``(T,)`` mean KL(pi || prior) per task, detached), ``q``, and,
        with a skill GQ-VAE, ``skill_gq`` (its :class:`~dcmrl_agent.gqvae.GQOutput`'s losses) and
        ``skill_indices``.
    """
    c = agent.config
    T, B = obs.shape[:2]
    ctx = context[:, None, :].expand(T, B, context.shape[-1])
    ctx_d = ctx.detach()
    if prior is not None:
        pm_now, pls_now, pm_next, pls_next = prior
    else:
        with torch.no_grad():
            prior_mean, prior_log_std = agent.prior(torch.cat([obs, next_obs], 1))
        pm_now, pls_now = prior_mean[:, :B], prior_log_std[:, :B]
        pm_next, pls_next = prior_mean[:, B:], prior_log_std[:, B:]

    # ---- critic target (no gradients)
    with torch.no_grad():
        nm, nls = agent.policy(next_obs, ctx_d, pm_next, pls_next)
        nm, nls = agent.quantize_skill(nm, nls, pm_next, pls_next)
        next_z = rsample(nm, nls, generator)
        next_kl = kl_diag_gaussians(nm, nls, pm_next, pls_next)[..., None]
        if c.kl_clip > 0:
            next_kl = next_kl.clamp(max=c.kl_clip)
        next_q = agent.critic_target(torch.cat([next_obs, ctx_d, next_z], -1).reshape(T * B, -1)).amin(0).reshape(T, B, 1)
        target = rewards + c.gamma * (1.0 - terminated) * (next_q - alpha[:, :, None] * next_kl)

    # ---- critic loss (gradient reaches the encoder through the context)
    q = agent.critic(torch.cat([obs, ctx, skills], -1).reshape(T * B, -1))
    critic_loss = 0.5 * (q - target.reshape(1, T * B, 1)).pow(2).mean(dim=(1, 2)).sum()

    # ---- actor loss (context detached, critic weights read without gradient)
    mean, log_std = agent.policy(obs, ctx_d, pm_now, pls_now)
    out: dict[str, Any] = {}
    if agent.skill_gq is not None:
        gq_target = reconstruction_target(torch.cat([obs, ctx_d], -1))
        gq = agent.skill_gq(*agent.skill_to_code_frame(mean, log_std, pm_now, pls_now), gq_target)
        if c.skill_gq_execute:
            mean, log_std = agent.skill_from_code_frame(gq.mean, gq.log_std, pm_now, pls_now)
        out["skill_gq"] = gq.losses
        out["skill_indices"] = gq.indices
    z = rsample(mean, log_std, generator)
    kl = kl_diag_gaussians(mean, log_std, pm_now, pls_now)  # (T, B)
    q_pi = agent.critic(torch.cat([obs, ctx_d, z], -1).reshape(T * B, -1), detach_params=True).amin(0).reshape(T, B)
    actor_loss = (alpha * kl - q_pi).mean()
    out.update(critic=critic_loss, actor=actor_loss, kl=kl.detach().mean(1), q=q.detach().mean())
    return out


def gq_loss(losses: dict[str, torch.Tensor], weight: float, commitment_weight: float, mu: float) -> torch.Tensor:
    """A GQ-VAE's share of the total: ``weight * (mu * codebook + reconstruction) + commitment_weight * commitment``."""
    return weight * (mu * losses["codebook"] + losses["reconstruction"]) + commitment_weight * losses["commitment"]


def meta_losses(agent: MetaAgent, batch: UpdateBatch, generator: torch.Generator) -> dict[str, Any]:
    """Every loss of one meta-training update; ``"total"`` is what one backward pass minimises."""
    c = agent.config
    n_prior = batch.prior_sets.shape[0]
    # ---- contexts: prior-mode and posterior-mode sets through the encoder (and the context GQ-VAE)
    enc_mean, enc_log_std, gq_losses, ctx_indices = [], [], [], []
    all_transitions = torch.cat([s.reshape(-1, s.shape[-1]) for s in (batch.prior_sets, batch.post_sets)])
    ctx_mean, ctx_log_std = [], []
    for sets in (batch.prior_sets, batch.post_sets):
        if sets.shape[0] == 0:
            continue
        m, ls = agent.encoder(sets)
        enc_mean.append(m)
        enc_log_std.append(ls)
        if agent.context_gq is not None:
            # the set's mean feature, standardised with the statistics of every transition in the update
            gq = agent.context_gq(m, ls, reconstruction_target(sets.mean(-2), all_transitions))
            ctx_mean.append(gq.mean if c.context_gq_execute else m)
            ctx_log_std.append(gq.log_std if c.context_gq_execute else ls)
            gq_losses.append((gq.losses, sets.shape[0]))
            ctx_indices.append(gq.indices)
        else:
            ctx_mean.append(m)
            ctx_log_std.append(ls)
    mean, log_std = torch.cat(enc_mean), torch.cat(enc_log_std)
    context = rsample(torch.cat(ctx_mean), torch.cat(ctx_log_std), generator)
    enc_kl = kl_to_standard_normal(mean, log_std)  # (T,)
    T = mean.shape[0]
    is_prior = torch.arange(T, device=mean.device) < n_prior

    coefs = agent.kl_coefs()
    alpha = torch.where(is_prior, coefs["policy_prior"], coefs["policy_post"])[:, None]
    beta = torch.where(is_prior, coefs["enc_prior"], coefs["enc_post"])

    ac = actor_critic_losses(
        agent, batch.obs, batch.skills, batch.rewards, batch.next_obs, batch.terminated, context, alpha, generator,
        prior=batch.prior,
    )
    enc_loss = (beta * enc_kl).mean()

    # ---- learnable KL coefficients: each grows while its mode's KL exceeds the target
    def mode_mean(x: torch.Tensor, prior: bool) -> torch.Tensor:
        sel = is_prior if prior else ~is_prior
        return x.detach()[sel].mean() if bool(sel.any()) else x.new_tensor(float("nan"))

    kl_pol_prior, kl_pol_post = mode_mean(ac["kl"], True), mode_mean(ac["kl"], False)
    kl_enc_prior, kl_enc_post = mode_mean(enc_kl, True), mode_mean(enc_kl, False)
    coef_loss = mean.new_zeros(())
    for log_coef, target, kl in (
        (agent.log_policy_prior, c.policy_prior_target, kl_pol_prior),
        (agent.log_policy_post, c.policy_post_target, kl_pol_post),
        (agent.log_enc_prior, c.enc_prior_target, kl_enc_prior),
        (agent.log_enc_post, c.enc_post_target, kl_enc_post),
    ):
        if not torch.isnan(kl):
            coef_loss = coef_loss + log_coef * (target - kl)

    total = ac["critic"] + ac["actor"] + enc_loss + coef_loss
    stats: dict[str, Any] = {
        "loss/critic": ac["critic"].detach(),
        "loss/actor": ac["actor"].detach(),
        "loss/encoder_kl": enc_loss.detach(),
        "loss/kl_coefs": coef_loss.detach(),
        "q": ac["q"],
        "kl/policy_prior": kl_pol_prior,
        "kl/policy_post": kl_pol_post,
        "kl/encoder_prior": kl_enc_prior,
        "kl/encoder_post": kl_enc_post,
        **{f"coef/{k}": v for k, v in coefs.items()},
    }

    # ---- DCMRL: contrastive task contexts (encoder means of anchor / positive / negative sets)
    if c.contrastive:
        if batch.triplets is not None:
            a, p, n = batch.triplets
            m_all, _ = agent.encoder(torch.cat([a, p, n]))
            ma, mp, mn = m_all.chunk(3)
            ctr = cosine_triplet_loss(ma, mp, mn, margin=c.contrastive_margin)
        else:
            ctr = mean.new_zeros(())
        total = total + c.contrastive_weight * ctr
        stats["loss/contrastive"] = ctr.detach()

    # ---- DCMRL: GQ-VAEs of the context and of the skill
    if agent.context_gq is not None:
        n_sets = sum(k for _, k in gq_losses)
        cgq = {key: sum(part[key] * k for part, k in gq_losses) / n_sets for key in gq_losses[0][0]}
        total = total + gq_loss(cgq, c.context_gq_weight, c.context_commitment_weight, c.gq_mu)
        stats.update({f"loss/context_gq_{key}": v.detach() for key, v in cgq.items()})
        stats["_context_indices"] = torch.cat(ctx_indices)
    if agent.skill_gq is not None:
        sgq = ac["skill_gq"]
        total = total + gq_loss(sgq, c.skill_gq_weight, c.skill_commitment_weight, c.gq_mu)
        stats.update({f"loss/skill_gq_{key}": v.detach() for key, v in sgq.items()})
        stats["_skill_indices"] = ac["skill_indices"]
    stats["total"] = total
    return stats


def progress_fields(config: MetaConfig) -> list[str]:
    """The columns of ``progress.csv`` for this config (switched-off parts have no columns)."""
    fields_ = [
        "epoch", "env_steps", "episodes", "updates",
        "train_return", "train_success", "prior_return", "prior_success", "posterior_return", "posterior_success",
        "loss/critic", "loss/actor", "loss/encoder_kl", "loss/kl_coefs", "q",
        "kl/policy_prior", "kl/policy_post", "kl/encoder_prior", "kl/encoder_post",
        "coef/enc_prior", "coef/enc_post", "coef/policy_prior", "coef/policy_post",
    ]  # fmt: skip
    if config.contrastive:
        fields_.append("loss/contrastive")
    for part, on in (("context", config.has_context_gq), ("skill", config.has_skill_gq)):
        if on:
            fields_ += [f"loss/{part}_gq_{k}" for k in ("commitment", "codebook", "reconstruction", "total")]
            fields_ += [f"{part}_codes_used", f"{part}_usage_fraction", f"{part}_perplexity"]
    fields_.append("time_s")
    return fields_


def _usage(counts: torch.Tensor, prefix: str) -> dict[str, float]:
    total = float(counts.sum())
    if total == 0:
        return {f"{prefix}codes_used": 0.0, f"{prefix}usage_fraction": 0.0, f"{prefix}perplexity": 0.0}
    p = counts.double() / total
    p = p[p > 0]
    return {
        f"{prefix}codes_used": float((counts > 0).sum()),
        f"{prefix}usage_fraction": float((counts > 0).sum()) / counts.numel(),
        f"{prefix}perplexity": float((-(p * p.log()).sum()).exp()),
    }


# ------------------------------------------------------------------------------------- run helpers
def run_record(
    config: MetaConfig, env_id: str, skills_dir: str, seed: int, task_ids: Sequence[int], preset: Optional[str] = None
) -> dict[str, Any]:
    """What ``config.json`` of a meta-training run holds (checked on resume)."""
    return {
        "stage": STAGE,
        "method": config.method,
        "preset": preset,
        "env": env_id,
        "skills": os.path.abspath(skills_dir),
        "seed": seed,
        "task_ids": list(task_ids),
        "config": to_dict(config),
    }


def load_meta_agent(run_dir: str | os.PathLike[str], device: str | torch.device = "cpu") -> tuple[MetaAgent, Any, dict[str, Any]]:
    """The meta-trained agent of a ``meta-train`` run directory, its skill model and its ``config.json`` record.

    Raises:
        CheckpointError: not a meta-training run, or its checkpoint is missing / truncated / mismatched.
    """
    from dcmrl_agent.skills import load_skill_model

    run_dir = os.fspath(run_dir)
    record = load_config_json(run_dir)
    if record.get("stage") != STAGE:
        raise CheckpointError(f"{run_dir!r} is a {record.get('stage')!r} run, not a {STAGE!r} run")
    if record["config"].get("gqvae", True) and "skill_code_frame" not in record["config"]:
        raise CheckpointError(
            f"{run_dir!r} was meta-trained by an older dcmrl whose GQ-VAEs acted differently (executed codes, "
            "absolute skill codes); meta-train it again"
        )
    config = from_dict(MetaConfig, record["config"])
    state = load_checkpoint(os.path.join(run_dir, CHECKPOINT_NAME), ["agent", "epoch"], map_location="cpu")
    dev = resolve_device(device)
    skills, _ = load_skill_model(record["skills"], dev)
    agent = MetaAgent(config, skills.config.obs_dim, skills.config.latent_dim, skills.prior, torch.Generator().manual_seed(0))
    agent.load_agent_state(state["agent"])
    return agent.to(dev), skills, record


@dataclass(frozen=True)
class MetaTrainResult:
    """What :func:`meta_train` returns."""

    out_dir: str
    epoch: int
    total_epochs: int
    last_row: dict[str, Any] = field(default_factory=dict)


def check_skills_domain(skill_domain: str, env_id: str, skills_dir: str) -> None:
    """Raise :class:`ConfigError` when the skills were trained for another domain than ``env_id``'s."""
    env_domain = domain_of_env(env_id)
    if skill_domain != env_domain:
        raise ConfigError(
            f"the skills in {skills_dir!r} were trained for the {skill_domain} domain, but {env_id!r} is a {env_domain} env"
        )


# ------------------------------------------------------------------------------------ training loop
def meta_train(
    config: MetaConfig,
    env_id: str,
    skills_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    resume: bool = False,
    max_epochs: Optional[int] = None,
    progress_bar: bool = True,
    preset: Optional[str] = None,
) -> MetaTrainResult:
    """Meta-train on the tasks of ``env_id``; write ``config.json``, ``progress.csv``, ``checkpoint.pt`` under ``out_dir``.

    Args:
        config: see :class:`MetaConfig` (``config.method`` tells DCMRL from SiMPL).
        env_id: a meta-training family, e.g. ``DCMRLMaze-train10-v0``; env ``k`` of the lockstep
            batch runs task ``k`` (``reset(options={"task_id": k})``).
        skills_dir: a ``pretrain-skills`` run directory of the same domain.
        out_dir: the run directory.
        seed: seeds initialisation, task batches, contexts, skills noise and env resets.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``.
        resume: continue the run in ``out_dir`` exactly from its checkpoint.
        max_epochs: stop (with a checkpoint) after this many epochs in total; to split a run.
        progress_bar: show a tqdm bar over epochs.
        preset: the preset name ``config`` came from, recorded in ``config.json`` (meta-testing
            uses the same preset by default).

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: unreadable skills / checkpoint, or resuming with different settings.
        ConfigError: skills of another domain, or an unknown env id.
    """
    from dcmrl_agent.skills import load_skill_model

    out_dir, skills_dir = os.fspath(out_dir), os.fspath(skills_dir)
    dev = resolve_device(device)
    domain_of_env(env_id)
    if config.domain != domain_of_env(env_id):
        raise ConfigError(f"the config is for the {config.domain} domain, but {env_id!r} is a {domain_of_env(env_id)} env")
    ckpt_path = os.path.join(out_dir, CHECKPOINT_NAME)
    has_run = refuse_existing_run(out_dir, resume)

    # ---- skills (frozen) and envs: one env per task, all stepping together
    skills, skill_cfg = load_skill_model(skills_dir, dev)
    check_skills_domain(skill_cfg.domain, env_id, skills_dir)
    probe = make_env(env_id, config.max_episode_steps)
    n_family = len(probe.unwrapped.tasks)
    if probe.observation_space.shape != (skill_cfg.obs_dim,):
        raise ConfigError(f"{env_id!r} observations have shape {probe.observation_space.shape}, the skills expect ({skill_cfg.obs_dim},)")
    probe.close()
    n_tasks = n_family if config.tasks <= 0 else min(config.tasks, n_family)
    task_ids = list(range(n_tasks))
    record = run_record(config, env_id, skills_dir, seed, task_ids, preset)
    if has_run:
        check_same_run(out_dir, record)
    os.makedirs(out_dir, exist_ok=True)
    save_config_json(out_dir, record)
    per_epoch = config.prior_episodes + config.posterior_episodes
    envs = [make_env(env_id, config.max_episode_steps) for _ in range(n_tasks * max(per_epoch, config.warmup_episodes))]

    # ---- model, optimiser, buffers, generators (all from the seed)
    gen = torch.Generator().manual_seed(seed)
    agent = MetaAgent(config, skill_cfg.obs_dim, skill_cfg.latent_dim, skills.prior, gen).to(dev)
    optimizer = torch.optim.Adam(agent.trainable(), lr=config.lr, betas=(0.9, 0.999), **_fast_adam_kwargs(dev))
    buffers = TaskBuffers(n_tasks, skill_cfg.obs_dim, skill_cfg.latent_dim, config, dev, prior=agent.prior)
    rng = np.random.default_rng(seed)
    epoch = env_steps = episodes = updates = 0
    elapsed = 0.0
    gq_initialised = False
    if has_run and os.path.exists(ckpt_path):
        state = load_checkpoint(ckpt_path, ["agent", "optimizer", "buffers", "epoch", "numpy_rng", "torch_rng"], map_location=dev)
        agent.load_agent_state(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        buffers.load_state_dict(state["buffers"])
        set_numpy_rng_state(rng, state["numpy_rng"])
        set_torch_rng_state(gen, state["torch_rng"])
        epoch, env_steps, episodes, updates = (int(state[k]) for k in ("epoch", "env_steps", "episodes", "updates"))
        elapsed, gq_initialised = float(state["elapsed"]), bool(state["gq_initialised"])
    progress = CSVLog(os.path.join(out_dir, "progress.csv"), progress_fields(config), truncate_after=epoch if epoch else -1, key="epoch")

    def checkpoint() -> None:
        save_checkpoint(
            ckpt_path,
            {
                "agent": agent.agent_state(),
                "optimizer": optimizer.state_dict(),
                "buffers": buffers.state_dict(),
                "epoch": epoch,
                "env_steps": env_steps,
                "episodes": episodes,
                "updates": updates,
                "numpy_rng": numpy_rng_state(rng),
                "torch_rng": torch_rng_state(gen),
                "elapsed": elapsed,
                "gq_initialised": gq_initialised,
            },
        )

    def skill_policy(obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return skills.act(obs, z)

    def collect(modes: list[str]) -> list[tuple[int, str, EpisodeResult]]:
        """One episode per (mode, task) in one lockstep batch; modes are "prior" or "post"."""
        jobs = [(k, m) for m in modes for k in task_ids]
        with torch.no_grad():
            contexts = torch.randn((len(jobs), config.context_dim), generator=gen).to(dev)  # prior mode: c ~ N(0, I)
            post = [j for j, (_, m) in enumerate(jobs) if m == "post"]
            if post:
                sets = torch.stack([buffers.encoder_set(jobs[j][0], config.posterior_transitions, gen) for j in post])
                _, _, cm, cls = agent.context_dist(sets)
                contexts[post] = rsample(cm, cls, gen)

        def high_policy(obs: torch.Tensor, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
            return agent.policy_dist(obs, contexts[torch.as_tensor(idx, device=dev)])

        seeds = rng.integers(0, 2**31 - 1, size=len(jobs)).tolist()
        results = collect_episodes(
            envs[: len(jobs)], high_policy, skill_policy, seeds, skill_cfg.horizon, config.latent_bound,
            [{"task_id": k} for k, _ in jobs], max_steps=config.max_episode_steps, device=dev,
        )  # fmt: skip
        return [(k, m, r) for (k, m), r in zip(jobs, results)]

    def sample_batch() -> UpdateBatch:
        """Tasks for one update (prior mode first), their conditioning sets, actor-critic batches, triplets."""
        def pick(k: int) -> np.ndarray:
            return rng.choice(n_tasks, size=k, replace=k > n_tasks) if k > 0 else np.zeros(0, dtype=np.int64)

        prior_tasks, post_tasks = pick(config.prior_tasks_per_update), pick(config.posterior_tasks_per_update)
        feat = agent.feature_dim

        def sets(tasks: np.ndarray, n: int) -> torch.Tensor:
            if len(tasks) == 0:
                return torch.zeros((0, n, feat), device=dev)
            return torch.stack([buffers.encoder_set(int(k), n, gen) for k in tasks])

        prior_sets, post_sets = sets(prior_tasks, config.prior_transitions), sets(post_tasks, config.posterior_transitions)
        rows = [buffers.ac[int(k)].sample(config.batch_per_task, gen) for k in np.concatenate([prior_tasks, post_tasks])]
        triplets = None
        if config.contrastive and sampler is not None:
            a, p, n, _ = sampler.batch(config.contrastive_batch, rng, device=dev)
            triplets = (a, p, n)
        return UpdateBatch(
            prior_sets, post_sets,
            torch.stack([b.obs for b in rows]), torch.stack([b.actions for b in rows]), torch.stack([b.rewards for b in rows]),
            torch.stack([b.next_obs for b in rows]), torch.stack([b.terminated for b in rows]), triplets,
            tuple(torch.stack([b.prior[i] for b in rows]) for i in range(4)),  # type: ignore[index]
        )  # fmt: skip

    from tqdm.auto import tqdm

    stop_at = config.epochs if max_epochs is None else min(config.epochs, max_epochs)
    bar = tqdm(total=config.epochs, initial=epoch, disable=not progress_bar, desc=f"meta-train ({config.method})", unit="epoch")
    t_start = time.perf_counter() - elapsed
    last_row: dict[str, Any] = {}
    try:
        # ---- warm-up: prior-mode episodes of the initial policy fill every buffer
        if epoch == 0 and len(buffers.ac[0]) == 0:
            agent.eval()
            for k, _m, ep in collect(["prior"] * max(config.warmup_episodes, 1)):
                buffers.add(k, ep, to_encoder=True)
                env_steps += ep.length
                episodes += 1

        while epoch < stop_at:
            # ---- collect: prior-mode and posterior-mode episodes of every task, in one lockstep batch
            agent.eval()
            results = collect(["prior"] * config.prior_episodes + ["post"] * config.posterior_episodes)
            new_transitions = 0
            for k, m, ep in results:
                buffers.add(k, ep, to_encoder=(m == "prior"))
                env_steps += ep.length
                episodes += 1
                new_transitions += ep.high_level_steps
            sampler = TwoStageSampler(buffers.enc, config.contrastive_segment, config.contrastive_subsample) if config.contrastive else None
            if sampler is not None and sum(int((lens >= config.contrastive_subsample).any()) for lens in sampler.lengths) < 2:
                sampler = None  # fewer than two tasks with a long enough trajectory: no triplets yet

            # ---- update
            agent.train()
            per_update = (config.prior_tasks_per_update + config.posterior_tasks_per_update) * config.batch_per_task
            n_updates = config.updates_per_epoch or max(1, math.ceil(config.reuse_rate * new_transitions / per_update))
            sums: dict[str, torch.Tensor] = {}
            ctx_counts = torch.zeros(max(config.context_codes, 1), dtype=torch.long)
            skill_counts = torch.zeros(max(config.skill_codes, 1), dtype=torch.long)
            for _ in range(n_updates):
                batch = sample_batch()
                if config.gqvae and config.gq_data_init and not gq_initialised:
                    _restart_codes(agent, batch, None, None, gen, initial=True)
                    gq_initialised = True
                stats = meta_losses(agent, batch, gen)
                optimizer.zero_grad(set_to_none=True)
                stats.pop("total").backward()
                optimizer.step()
                with torch.no_grad():
                    torch._foreach_lerp_(list(agent.critic_target.parameters()), list(agent.critic.parameters()), config.tau)
                updates += 1
                if config.has_context_gq:
                    ctx_counts += torch.bincount(stats.pop("_context_indices").reshape(-1).cpu(), minlength=config.context_codes)
                if config.has_skill_gq:
                    skill_counts += torch.bincount(stats.pop("_skill_indices").reshape(-1).cpu(), minlength=config.skill_codes)
                for key, value in stats.items():
                    sums[key] = sums.get(key, 0.0) + value.detach()
            if config.gqvae and (config.context_restart_dead or config.skill_restart_dead):
                _restart_codes(agent, batch, ctx_counts, skill_counts, gen)
            epoch += 1

            # ---- progress row
            def mean_of(mode: Optional[str], attr: str, results: list[tuple[int, str, EpisodeResult]] = results) -> float:
                vals = [float(getattr(ep, attr)) for _, m, ep in results if mode is None or m == mode]
                return float(np.mean(vals)) if vals else float("nan")

            main_mode = "post" if config.posterior_episodes > 0 else "prior"
            elapsed = time.perf_counter() - t_start
            row: dict[str, Any] = {
                "epoch": epoch, "env_steps": env_steps, "episodes": episodes, "updates": updates,
                "train_return": mean_of(main_mode, "ret"), "train_success": mean_of(main_mode, "success"),
                "prior_return": mean_of("prior", "ret"), "prior_success": mean_of("prior", "success"),
                "posterior_return": mean_of("post", "ret"), "posterior_success": mean_of("post", "success"),
                **{k: float(v) / n_updates for k, v in sums.items()},
                "time_s": round(elapsed, 3),
            }  # fmt: skip
            if config.has_context_gq:
                row.update(_usage(ctx_counts, "context_"))
            if config.has_skill_gq:
                row.update(_usage(skill_counts, "skill_"))
            progress.write(row)
            last_row = row
            bar.update(1)
            bar.set_postfix(success=f"{row['train_success']:.2f}", critic=f"{row['loss/critic']:.3g}")
            if epoch % config.checkpoint_every == 0 or epoch == stop_at:
                checkpoint()
    finally:
        bar.close()
        for env in envs:
            env.close()
    return MetaTrainResult(out_dir=out_dir, epoch=epoch, total_epochs=config.epochs, last_row=last_row)


@torch.no_grad()
def _restart_codes(
    agent: MetaAgent,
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
    outs = [agent.encoder(s) for s in sets]
    mean, log_std = torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])
    c = agent.config
    if agent.context_gq is not None and (initial or c.context_restart_dead):
        counts = torch.zeros(agent.context_gq.num_codes) if ctx_counts is None else ctx_counts
        agent.context_gq.codebook.restart_dead_codes_(counts, mean, log_std, generator)
    if agent.skill_gq is None or (initial and c.skill_code_frame == "prior") or not (initial or c.skill_restart_dead):
        return
    T, B = batch.obs.shape[:2]
    ctx = mean[:, None, :].expand(T, B, -1)
    pm, pls = batch.prior[:2] if batch.prior is not None else agent.prior(batch.obs)
    sm, sls = agent.skill_to_code_frame(*agent.policy(batch.obs, ctx, pm, pls), pm, pls)
    counts = torch.zeros(agent.skill_gq.num_codes) if skill_counts is None else skill_counts
    agent.skill_gq.codebook.restart_dead_codes_(counts, sm, sls, generator)
