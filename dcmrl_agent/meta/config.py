"""Meta-training settings (:class:`MetaConfig`) and their presets ``smoke`` / ``quick`` / ``paper``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Optional

from dcmrl_agent.common.config import ConfigError, lookup_preset
from dcmrl_agent.common.validation import (
    DEPTH,
    FINITE,
    STEPS,
    WIDTH,
    CheckedConfig,
    Checks,
    Relations,
    between,
    non_negative,
    positive,
)

#: the most codes a codebook may have (each code is a Gaussian matched against every input)
MAX_CODES = 65_536

STAGE = "meta-train"


# ------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class MetaConfig(CheckedConfig):
    """Meta-training settings (SiMPL + DCMRL). Sizes per task unless said otherwise."""

    domain: str = "maze"
    #: number of meta-training tasks used: the first ``tasks`` of the env's family (0 = all)
    tasks: int = 0
    #: cap on low-level steps per episode (0 = the env's own time limit: 2000 maze, 280 kitchen)
    max_episode_steps: int = 0
    #: executed skills are clipped to [-latent_bound, latent_bound]
    latent_bound: float = 4.0
    #: the critic values the skill that is executed, ``clip(z, -latent_bound, latent_bound)``, in the
    #: actor's loss and the critic target (the replay only ever holds clipped skills), so the actor
    #: gets no Q gradient outside the box and only the KL acts there. False = the public code's raw
    #: sample (SiMPL's, :func:`simpl_config`), whose Q outside the box is the critic's extrapolation; the
    #: runs that chose this: docs/fidelity.md, row "critic on the actor's skill"
    critic_clips_skills: bool = True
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
    #: the KL coefficients only ever rise (the public code's ``allow_decrease=False``): a step whose
    #: KL is below its target leaves the coefficient alone; False = SAC-style, they also fall
    kl_coefs_increase_only: bool = True
    # ---- conditioning and batches
    #: transitions the encoder sees in prior mode (4 maze, 2 kitchen) and in posterior mode (8192 / 1024)
    prior_transitions: int = 4
    posterior_transitions: int = 8192
    #: tasks per update in prior / posterior mode (SiMPL's code: 4 + 26 maze, 3 + 27 kitchen; the
    #: paper: 20 in all)
    prior_tasks_per_update: int = 4
    posterior_tasks_per_update: int = 26
    #: actor-critic transitions per task per update (1024 maze, 256 kitchen)
    batch_per_task: int = 1024
    #: capacity of each task's actor-critic buffer (20000 maze, 3000 kitchen)
    buffer_size: int = 20_000
    #: capacity of each task's encoder buffer in high-level transitions (the code: 20000 maze, 3000
    #: kitchen); whole prior-mode episodes are kept, the oldest dropped first; 0 = no limit
    encoder_buffer: int = 20_000
    #: also keep at most this many prior-mode episodes per task in the encoder buffer (0 = no limit;
    #: earlier versions used 50, and 4 in the quick preset)
    encoder_episodes: int = 0
    #: context samples in an update: ``"transition"`` = one per actor-critic transition (the code's
    #: ``e_dists.rsample((batch_size,))``), ``"task"`` = one per task shared by its transitions
    context_sample: Literal["transition", "task"] = "transition"
    #: DCMRL's goal-transition forcing (the public DCMRL code, not in the paper): every task's
    #: actor-critic batch holds one stored goal-reaching (terminated) transition once the task has one
    goal_forcing: bool = True
    # ---- the loop
    #: meta-training epochs (1000 maze, 500 kitchen in the paper)
    epochs: int = 1000
    #: warm-up (the code): prior-mode episodes until every task's encoder buffer holds at least
    #: ``warmup_encoder_transitions`` transitions (8192 maze, 1024 kitchen), then posterior-mode
    #: episodes until every actor-critic buffer holds ``warmup_ac_transitions`` (1024)
    warmup_encoder_transitions: int = 8192
    warmup_ac_transitions: int = 1024
    #: at least this many prior-mode episodes per task in the warm-up (earlier versions: only this)
    warmup_episodes: int = 1
    #: prior-mode and posterior-mode episodes per task per epoch
    prior_episodes: int = 1
    posterior_episodes: int = 1
    #: gradient steps per epoch; 0 = ceil(reuse_rate * new transitions / transitions per update)
    updates_per_epoch: int = 0
    #: SiMPL's reuse rate (256)
    reuse_rate: float = 256.0
    #: write a checkpoint every this many epochs (and at the end)
    checkpoint_every: int = 10
    #: the context probe after every epoch (:mod:`dcmrl_agent.meta.diagnostics`): this many
    #: posterior-mode sets per task make its centroid and as many are held back; 0 = no probe
    probe_sets: int = 2
    # ---- DCMRL: contrastive task contexts
    contrastive: bool = True
    #: weight of the triplet loss (the code: 0.1 in both domains; the paper: 1e-4 maze, 1e-1 kitchen)
    #: and its margin (1.0)
    contrastive_weight: float = 0.1
    contrastive_margin: float = 1.0
    #: how anchors, positives and negatives are drawn: ``"code"`` (the public DCMRL code: per anchor
    #: task, ``contrastive_pool`` random transitions of its whole encoder buffer, anchor and positive
    #: two sorted random draws of ``contrastive_set`` of them; ``contrastive_negatives`` sets of
    #: ``contrastive_set`` random transitions from tasks outside the anchors; the anchor's similarity
    #: to the negatives averaged before the hinge; cosine on ``[loc, scale]``) or ``"two-stage"``
    #: (the paper's reading: segments of one trajectory, one negative per anchor, cosine on the means)
    contrastive_sampler: Literal["code", "two-stage"] = "code"
    #: anchor tasks per update (the code: 8), pool and set sizes (512 / 256), negative sets (16)
    contrastive_anchors: int = 8
    contrastive_pool: int = 512
    contrastive_set: int = 256
    contrastive_negatives: int = 16
    #: ``"two-stage"``: triplets per update; stage-one segment length and sub-sample size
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

    CHECKS: ClassVar[Checks] = {
        "context_dim": between(1, 1024), "encoder_layers": DEPTH, "encoder_heads": between(1, 256),
        "encoder_inducing": between(1, 65_536), "enc_prior_coef": positive(), "enc_post_coef": positive(),
        "enc_prior_target": FINITE, "enc_post_target": FINITE, "policy_prior_coef": positive(),
        "policy_post_coef": positive(), "policy_prior_target": FINITE, "policy_post_target": FINITE,
        "prior_transitions": between(1, 1_000_000), "posterior_transitions": between(1, 1_000_000),
        "prior_tasks_per_update": between(0, 100_000), "posterior_tasks_per_update": between(1, 100_000),
        "encoder_buffer": between(0, 100_000_000), "encoder_episodes": between(0, 10_000_000),
        "warmup_encoder_transitions": STEPS, "warmup_ac_transitions": STEPS, "warmup_episodes": between(0, 10_000_000),
        "probe_sets": between(0, 10_000), "contrastive_weight": non_negative(), "contrastive_margin": non_negative(),
        "contrastive_anchors": between(0, 100_000), "contrastive_pool": between(0, 1_000_000),
        "contrastive_set": between(0, 1_000_000), "contrastive_negatives": between(0, 100_000),
        "contrastive_batch": between(0, 1_000_000), "contrastive_segment": between(0, 1_000_000),
        "contrastive_subsample": between(0, 1_000_000),
        "context_codes": between(0, MAX_CODES, why="0 = no GQ-VAE there"), "skill_codes": between(0, MAX_CODES, why="0 = no GQ-VAE there"),
        "gq_mu": non_negative(), "context_gq_weight": non_negative(), "skill_gq_weight": non_negative(),
        "gq_decoder_hidden": WIDTH, "context_commitment_weight": non_negative(), "skill_commitment_weight": non_negative(),
    }  # fmt: skip
    RELATIONS: ClassVar[Relations] = (
        ("encoder_hidden divisible by encoder_heads", lambda c: c.encoder_hidden % c.encoder_heads == 0),
    )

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
        """``"simpl"`` with every DCMRL addition off (triplet loss, GQ-VAEs, goal forcing), else ``"dcmrl"``."""
        return "dcmrl" if (self.contrastive or self.gqvae or self.goal_forcing) else "simpl"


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
        prior_tasks_per_update=3,
        posterior_tasks_per_update=27,
        batch_per_task=256,
        buffer_size=3_000,
        encoder_buffer=3_000,
        warmup_encoder_transitions=1024,
        epochs=500,
    )


def _meta_quick(domain: str) -> MetaConfig:
    """The CPU preset: chosen from the maze-scaling study (docs/results/maze-scaling/, issue #28).

    Maze: one meta-training on the paper's 40-task family costs about 2 CPU-hours (300 epochs of
    100 updates of 8 posterior-mode tasks x 256 transitions, posterior sets of 1024; about 23 CPU-s an
    epoch with one torch thread), inside the study's 3 CPU-hour cap. Of the settings measured it is the
    cheapest that meets the study's aims for DCMRL (DCMRL's goal forcing on; 2 meta seeds): the context
    steers on the training tasks, and on the targets episodes 21-30 and 91-100 reach 0.47 and 0.94
    (200 epochs: 0.32 and 0.81; docs/fidelity.md, "The quick preset and why"). The kitchen's physics
    is ~150x slower per step (one epoch over all 23 orderings took ~80 s on a busy machine), so its
    quick preset meta-trains on 10 orderings for 50 epochs, with the sizes of earlier versions.
    """
    return dataclasses.replace(
        _meta_paper(domain),
        encoder_hidden=64,
        encoder_layers=1,
        encoder_inducing=16,
        hidden_sizes=(128, 128, 128),
        # maze: posterior sets of 1024 from a 4000-transition encoder buffer (the code: 8192 of 20000),
        # so that most sets hold a rewarded transition (0.57-0.67 of them in maze-scaling; the
        # earlier 256 of 2000: the study's q setting); kitchen: unmeasured, kept at 256
        posterior_transitions=1024 if domain == "maze" else 256,
        prior_tasks_per_update=2,
        posterior_tasks_per_update=8,
        batch_per_task=256,
        buffer_size=20_000 if domain == "maze" else 3_000,
        # the code's transition-count encoder buffer and warm-up, scaled to the posterior sets: maze
        # 4000 transitions = 20 full episodes, warm-up one set of 1024 (the code: 20000 and one set of
        # 8192); kitchen 2000 and twice its 256-transition sets; one actor-critic batch of warm-up
        encoder_buffer=4_000 if domain == "maze" else 2_000,
        warmup_encoder_transitions=1_024 if domain == "maze" else 512,
        warmup_ac_transitions=256,
        # goal forcing (DCMRL; SiMPL has none): maze on, the cheapest measured setting whose context steers;
        # kitchen unmeasured, off (docs/fidelity.md, row "goal-transition forcing")
        goal_forcing=domain == "maze",
        # maze: the paper's triplet weight 1e-4, not the code's 0.1, which diverged at quick sizes
        # (docs/fidelity.md, row "triplet loss weight")
        contrastive_weight=1e-4 if domain == "maze" else 0.1,
        epochs=300 if domain == "maze" else 50,  # maze: maze-epochs (the cheapest of 100 / 200 / 300 to meet the aims)
        tasks=0 if domain == "maze" else 10,  # kitchen: the first 10 of the 23 training orderings
        updates_per_epoch=100,
        checkpoint_every=5,
        contrastive_pool=128,
        contrastive_set=64,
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
        encoder_buffer=200,
        warmup_encoder_transitions=8,
        warmup_ac_transitions=16,
        epochs=2,
        warmup_episodes=1,
        updates_per_epoch=3,
        checkpoint_every=1,
        contrastive_anchors=2,
        contrastive_pool=8,
        contrastive_set=4,
        contrastive_negatives=2,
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
    return lookup_preset(_META_PRESETS, "MetaConfig", name, domain)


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
    goal_forcing: Optional[bool] = None,
    contrastive_sampler: Optional[str] = None,
    critic_clips_skills: Optional[bool] = None,
) -> MetaConfig:
    """``config`` with the ablation switches that are not ``None`` applied (the CLI's flags)."""
    changes: dict[str, Any] = {}
    if execute_codes is not None:
        changes.update(context_gq_execute=execute_codes, skill_gq_execute=execute_codes)
    for name, value in (("contrastive", contrastive), ("gqvae", gqvae), ("quantizer", quantizer),
                        ("context_codes", context_codes), ("skill_codes", skill_codes), ("epochs", epochs),
                        ("goal_forcing", goal_forcing), ("contrastive_sampler", contrastive_sampler),
                        ("critic_clips_skills", critic_clips_skills)):  # fmt: skip
        if value is not None:
            changes[name] = value
    if changes.get("contrastive_sampler", config.contrastive_sampler) not in ("code", "two-stage"):
        raise ConfigError(f"unknown contrastive sampler {changes['contrastive_sampler']!r}; known samplers: code, two-stage")
    if changes.get("quantizer", config.quantizer) not in ("gq", "vq"):
        raise ConfigError(f"unknown quantizer {changes['quantizer']!r}; known quantizers: gq, vq")
    for name in ("context_codes", "skill_codes"):
        if name in changes and changes[name] < 0:
            raise ConfigError(f"{name} must be positive (or 0: no GQ-VAE there), got {changes[name]}")
    if "epochs" in changes and changes["epochs"] < 1:
        raise ConfigError(f"epochs must be positive, got {changes['epochs']}")
    return dataclasses.replace(config, **changes)


def simpl_config(config: MetaConfig) -> MetaConfig:
    """SiMPL: ``config`` with every DCMRL addition off (triplet loss, GQ-VAEs, goal-transition forcing),
    and the critic on the raw skill sample as SiMPL's code (``critic_clips_skills=False``)."""
    return dataclasses.replace(config, contrastive=False, gqvae=False, goal_forcing=False, critic_clips_skills=False)


def check_feasible(config: MetaConfig, n_tasks: int, high_level_steps: int) -> None:
    """Refuse, before training, a setting that cannot work with the env (no silent switch-off).

    Args:
        n_tasks: meta-training tasks of the run.
        high_level_steps: the most high-level steps an episode can have (time limit / skill horizon).

    Raises:
        ConfigError: naming the setting, its value and the limit.
    """
    c = config
    if c.encoder_buffer and c.warmup_encoder_transitions > c.encoder_buffer:
        raise ConfigError(
            f"warmup_encoder_transitions={c.warmup_encoder_transitions} exceeds encoder_buffer={c.encoder_buffer}: "
            "the warm-up could never end"
        )
    if c.warmup_ac_transitions > c.buffer_size:
        raise ConfigError(
            f"warmup_ac_transitions={c.warmup_ac_transitions} exceeds buffer_size={c.buffer_size}: the warm-up could never end"
        )
    if not c.contrastive:
        return
    if n_tasks < 2:
        raise ConfigError(f"the contrastive loss needs at least 2 meta-training tasks (negatives), the run has {n_tasks}")
    if c.contrastive_sampler == "code":
        if not 0 < c.contrastive_set <= c.contrastive_pool:
            raise ConfigError(
                f"contrastive_set={c.contrastive_set} must be in 1..contrastive_pool={c.contrastive_pool}"
            )
        if c.contrastive_anchors < 1 or c.contrastive_negatives < 1:
            raise ConfigError(
                f"contrastive_anchors={c.contrastive_anchors} and contrastive_negatives={c.contrastive_negatives} must be >= 1"
            )
    elif c.contrastive_subsample > high_level_steps:
        raise ConfigError(
            f"contrastive_subsample={c.contrastive_subsample} high-level transitions per set, but an episode of this env "
            f"has at most {high_level_steps}: the two-stage sampler could never draw a triplet (use "
            "contrastive_sampler='code', or a smaller contrastive_subsample)"
        )
