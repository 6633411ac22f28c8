"""PEARL's settings: :class:`PearlConfig` (meta-training, ``dcmrl baseline pearl``) and
:class:`PearlAdaptConfig` (meta-test, ``dcmrl adapt --meta PEARL_RUN``), with their presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, Optional

from dcmrl_agent.common.config import ConfigError, lookup_preset, with_counts
from dcmrl_agent.common.validation import BUFFER, STEPS, CheckedConfig, Checks, between, non_negative, positive

STAGE = "baseline-pearl"


# ------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class PearlConfig(CheckedConfig):
    """PEARL meta-training settings (oyster's defaults unless said otherwise)."""

    domain: str = "maze"
    #: meta-training tasks used: the first ``tasks`` of the env's family (0 = all)
    tasks: int = 0
    #: cap on steps per episode (0 = the env's own time limit: 2000 maze, 280 kitchen)
    max_episode_steps: int = 0
    #: context dimension (oyster's latent_size 5)
    latent_dim: int = 5
    #: hidden layers of the per-transition encoder (oyster 200 x 3)
    encoder_hidden: tuple[int, ...] = (200, 200, 200)
    #: hidden layers of the actor and of each Q-function (oyster 300 x 3)
    hidden_sizes: tuple[int, ...] = (300, 300, 300)
    n_critics: int = 2
    #: Adam learning rate of everything (oyster 3e-4)
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    #: rewards are multiplied by this in the critic target (oyster's 5; oyster keeps alpha at 1, here it starts there and is learnt)
    reward_scale: float = 5.0
    #: weight of KL(q(c | X) || N(0, I)), summed over the update's tasks (oyster kl_lambda 0.1; 1.0 for sparse tasks)
    kl_weight: float = 0.1
    #: learn the temperature alpha toward ``target_entropy_per_dim * action_dim`` (SAC v2)
    learn_temperature: bool = True
    init_temperature: float = 1.0
    target_entropy_per_dim: float = -1.0
    log_std_min: float = -20.0
    log_std_max: float = 2.0
    #: the critic bootstraps through terminations too (as if the episode went on): oyster's goal tasks
    #: never terminate, ours stop on success, where a dense reward would otherwise teach to avoid the goal
    bootstrap_terminal: bool = False
    # ---- batches
    #: tasks per gradient step (oyster meta_batch 16), drawn with replacement as oyster does
    meta_batch: int = 16
    #: actor-critic transitions per task per gradient step (oyster 256)
    batch_size: int = 256
    #: transitions of a context set (oyster embedding_batch_size 64)
    context_batch: int = 64
    #: capacity of each task's RL buffer (oyster 1e6) and of its encoder buffer
    buffer_size: int = 1_000_000
    encoder_buffer_size: int = 100_000
    #: clear a task's encoder buffer before its prior-mode episodes of an epoch (oyster does)
    clear_encoder_buffer: bool = True
    # ---- the loop
    epochs: int = 500
    #: prior-mode episodes on every task before the first update (oyster num_initial_steps 2000)
    initial_episodes: int = 1
    #: tasks collected per epoch (oyster num_tasks_sample 5) and their episodes per mode
    tasks_per_epoch: int = 5
    prior_episodes: int = 1
    posterior_episodes: int = 1
    #: gradient steps per epoch (oyster num_train_steps_per_itr 2000)
    updates_per_epoch: int = 2000
    checkpoint_every: int = 10

    CHECKS: ClassVar[Checks] = {
        "reward_scale": positive(), "kl_weight": non_negative(), "init_temperature": positive(),
        "meta_batch": between(1, 100_000), "context_batch": between(1, 1_000_000), "encoder_buffer_size": BUFFER,
        "initial_episodes": between(0, 10_000_000), "tasks_per_epoch": between(1, 100_000),
    }  # fmt: skip


def _pearl_paper(domain: str) -> PearlConfig:
    if domain == "maze":
        return PearlConfig()
    return PearlConfig(domain="kitchen", epochs=300)


def _pearl_quick(domain: str) -> PearlConfig:
    """CPU-sized: smaller networks and batches, 500-step episodes (maze) / the kitchen's 280."""
    return dataclasses.replace(
        _pearl_paper(domain),
        max_episode_steps=500 if domain == "maze" else 0,
        encoder_hidden=(128, 128),
        hidden_sizes=(128, 128),
        meta_batch=8,
        batch_size=128,
        context_batch=64,
        buffer_size=100_000,
        encoder_buffer_size=10_000,
        epochs=40 if domain == "maze" else 20,
        tasks=0 if domain == "maze" else 10,
        tasks_per_epoch=5,
        updates_per_epoch=200,
        checkpoint_every=5,
    )


def _pearl_smoke(domain: str) -> PearlConfig:
    return dataclasses.replace(
        _pearl_paper(domain),
        tasks=2,
        max_episode_steps=30,
        encoder_hidden=(16,),
        hidden_sizes=(32, 32),
        meta_batch=2,
        batch_size=16,
        context_batch=8,
        buffer_size=500,
        encoder_buffer_size=200,
        epochs=2,
        tasks_per_epoch=2,
        updates_per_epoch=3,
        checkpoint_every=1,
    )


_PRESETS = {"smoke": _pearl_smoke, "quick": _pearl_quick, "paper": _pearl_paper}


def pearl_preset(name: str, domain: str = "maze") -> PearlConfig:
    """The named :class:`PearlConfig` preset for ``domain``.

    Raises:
        ConfigError: unknown preset name or domain.
    """
    return lookup_preset(_PRESETS, "PearlConfig", name, domain)


def pearl_config_from(preset: str, domain: str, epochs: Optional[int] = None) -> PearlConfig:
    """The preset with the CLI's ``--epochs`` applied."""
    return with_counts(pearl_preset(preset, domain), epochs=epochs)



# ------------------------------------------------------------------------------------ meta-test config
@dataclass(frozen=True)
class PearlAdaptConfig(CheckedConfig):
    """Meta-test settings of PEARL / PEARL-ft (and of the from-scratch SAC control)."""

    domain: str = "maze"
    #: conditioning episodes in prior mode (20)
    condition_episodes: int = 20
    #: episodes after conditioning
    episodes: int = 500
    #: cap on steps per episode; 0 = the meta-training run's cap (0 there: the env's own limit)
    max_episode_steps: int = 0
    #: PEARL-ft (True) or PEARL (False: no gradient update at all)
    fine_tune: bool = True
    #: the control: SAC from freshly initialised networks, no conditioning, zero context
    from_scratch: bool = False
    #: without fine-tuning, act with the policy's mean (oyster's eval_deterministic); fine-tuning samples
    deterministic: bool = True
    #: conditioning transitions the posterior combines (0 = all of them)
    posterior_transitions: int = 0
    batch_size: int = 256
    buffer_size: int = 1_000_000
    #: gradient steps per environment step of the last episode (SAC: 1)
    updates_per_step: float = 1.0
    #: transitions in the buffer before the first update
    learning_starts: int = 256
    #: 0 = the meta-training learning rate
    lr: float = 0.0
    checkpoint_every: int = 10

    CHECKS: ClassVar[Checks] = {
        "posterior_transitions": STEPS, "updates_per_step": non_negative(1000), "lr": positive(10.0, zero=True),
    }  # fmt: skip


def _adapt_paper(domain: str) -> PearlAdaptConfig:
    return PearlAdaptConfig() if domain == "maze" else PearlAdaptConfig(domain="kitchen", episodes=200)


def _adapt_quick(domain: str) -> PearlAdaptConfig:
    return dataclasses.replace(
        _adapt_paper(domain),
        episodes=30 if domain == "maze" else 15,
        batch_size=128,
        buffer_size=100_000,
        learning_starts=128,
    )


def _adapt_smoke(domain: str) -> PearlAdaptConfig:
    return dataclasses.replace(
        _adapt_paper(domain),
        condition_episodes=2,
        episodes=2,
        batch_size=16,
        buffer_size=500,
        learning_starts=16,
        checkpoint_every=1,
    )


_ADAPT_PRESETS = {"smoke": _adapt_smoke, "quick": _adapt_quick, "paper": _adapt_paper}


def pearl_adapt_preset(name: str, domain: str = "maze") -> PearlAdaptConfig:
    """The named :class:`PearlAdaptConfig` preset for ``domain``.

    Raises:
        ConfigError: unknown preset or domain.
    """
    return lookup_preset(_ADAPT_PRESETS, "PearlAdaptConfig", name, domain)


def pearl_adapt_config_from(
    preset: str, domain: str, condition_episodes: Optional[int] = None, episodes: Optional[int] = None,
    fine_tune: bool = True, from_scratch: bool = False,
) -> PearlAdaptConfig:  # fmt: skip
    """The preset with the CLI's ``--condition-episodes`` / ``--episodes`` / ``--no-fine-tune`` / ``--from-scratch``."""
    config = with_counts(pearl_adapt_preset(preset, domain), condition_episodes=condition_episodes, episodes=episodes)
    changes: dict[str, Any] = {"fine_tune": fine_tune or from_scratch, "from_scratch": from_scratch}
    if from_scratch:
        if not fine_tune:
            raise ConfigError("--from-scratch trains SAC from scratch; it cannot be combined with --no-fine-tune")
        changes["condition_episodes"] = 0
    return dataclasses.replace(config, **changes)


def method_of(config: PearlAdaptConfig) -> str:
    """``pearl`` (no fine-tuning), ``pearl-ft`` or ``pearl-sac`` (from scratch)."""
    return "pearl-sac" if config.from_scratch else ("pearl-ft" if config.fine_tune else "pearl")


