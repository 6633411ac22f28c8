"""MTRL's settings (:class:`MTRLConfig`, its presets) and the SPiRL config of its target-task stage."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar, Optional

from dcmrl_agent.common.config import (
    BaselineConfig,
    baseline_preset,
    lookup_preset,
    with_counts,
)
from dcmrl_agent.common.validation import FINITE, STEPS, CheckedConfig, Checks, between, non_negative, positive

STAGE = "baseline-mtrl"


# ------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class MTRLConfig(CheckedConfig):
    """MTRL settings. The networks' sizes follow SPiRL's preset, so its learner can start from the shared policy."""

    domain: str = "maze"
    #: training tasks used: the first ``tasks`` of the env's family (0 = all)
    tasks: int = 0
    #: cap on low-level steps per episode (0 = the env's own limit)
    max_episode_steps: int = 0
    latent_bound: float = 4.0
    #: hidden layers of every policy and Q-function (SPiRL's: 256 x 3 maze, 128 x 5 kitchen)
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    n_critics: int = 2
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    #: the KL term of the critic target is clamped to this (SiMPL: 5 maze, 6 kitchen)
    kl_clip: float = 5.0
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    #: KL(pi_k || pi_0) the learnable coefficient steers toward, and its initial value
    target_kl: float = 1.0
    init_kl_coef: float = 0.1
    #: KL(pi_k || skill prior) its own learnable coefficient steers toward, and its initial value: Distral's
    #: entropy term in SPiRL's form, which keeps the task policies (hence the shared one) on the skills
    prior_target_kl: float = 1.0
    init_prior_kl_coef: float = 0.1
    #: weight of the distillation loss of the shared policy
    distill_weight: float = 1.0
    #: high-level transitions per task per update, and each task's replay capacity
    batch_per_task: int = 256
    buffer_size: int = 20_000
    epochs: int = 500
    #: episodes per task driven by the skill prior before anything is trained
    warmup_episodes: int = 1
    #: steps fitting every policy to the skill prior on the warm-up states
    prior_fit_steps: int = 500
    #: episodes per task per epoch (task policies)
    episodes_per_epoch: int = 1
    #: gradient steps per epoch; 0 = ceil(reuse_rate * new transitions / transitions per update)
    updates_per_epoch: int = 0
    reuse_rate: float = 256.0
    #: an episode of the shared policy on every task every this many epochs (0 = never)
    eval_every: int = 10
    checkpoint_every: int = 10

    CHECKS: ClassVar[Checks] = {
        "prior_target_kl": FINITE, "init_prior_kl_coef": positive(), "distill_weight": non_negative(),
        "warmup_episodes": between(1, 10_000_000), "prior_fit_steps": STEPS, "episodes_per_epoch": between(1, 10_000),
        "eval_every": between(0, 10_000_000),
    }  # fmt: skip


def _from_spirl(config: MTRLConfig, spirl: BaselineConfig) -> MTRLConfig:
    s = spirl.sac
    return dataclasses.replace(
        config, hidden_sizes=s.hidden_sizes, log_std_min=s.log_std_min, log_std_max=s.log_std_max, kl_clip=s.kl_clip,
        latent_bound=spirl.latent_bound,
    )  # fmt: skip


def _mtrl_paper(domain: str) -> MTRLConfig:
    base = (
        MTRLConfig()
        if domain == "maze"
        else MTRLConfig(domain="kitchen", target_kl=4.0, buffer_size=3_000, batch_per_task=256, epochs=300)
    )
    return _from_spirl(base, baseline_preset("paper", domain))


def _mtrl_quick(domain: str) -> MTRLConfig:
    base = dataclasses.replace(
        _mtrl_paper(domain), batch_per_task=128, epochs=60 if domain == "maze" else 20, tasks=0 if domain == "maze" else 10,
        prior_fit_steps=300, updates_per_epoch=50, eval_every=5, checkpoint_every=5,
    )  # fmt: skip
    return _from_spirl(base, baseline_preset("quick", domain))


def _mtrl_smoke(domain: str) -> MTRLConfig:
    base = dataclasses.replace(
        _mtrl_paper(domain), tasks=2, max_episode_steps=60, batch_per_task=16, buffer_size=500, epochs=2,
        prior_fit_steps=5, updates_per_epoch=3, eval_every=1, checkpoint_every=1,
    )  # fmt: skip
    return _from_spirl(base, baseline_preset("smoke", domain))


_PRESETS = {"smoke": _mtrl_smoke, "quick": _mtrl_quick, "paper": _mtrl_paper}


def mtrl_preset(name: str, domain: str = "maze") -> MTRLConfig:
    """The named :class:`MTRLConfig` preset for ``domain``.

    Raises:
        ConfigError: unknown preset or domain.
    """
    return lookup_preset(_PRESETS, "MTRLConfig", name, domain)


def mtrl_config_from(preset: str, domain: str, epochs: Optional[int] = None) -> MTRLConfig:
    """The preset with the CLI's ``--epochs`` applied."""
    return with_counts(mtrl_preset(preset, domain), epochs=epochs)



# ------------------------------------------------------------------------------ target-task stage
def finetune_config_from(preset: str, domain: str, mtrl_config: Optional[MTRLConfig] = None) -> BaselineConfig:
    """SPiRL's config of ``preset``, with the networks' sizes of the MTRL run (its actor starts from the shared policy)."""
    config = baseline_preset(preset, domain)
    if mtrl_config is None:
        return config
    sac = dataclasses.replace(
        config.sac,
        hidden_sizes=mtrl_config.hidden_sizes,
        log_std_min=mtrl_config.log_std_min,
        log_std_max=mtrl_config.log_std_max,
    )
    return dataclasses.replace(config, sac=sac, latent_bound=mtrl_config.latent_bound)


