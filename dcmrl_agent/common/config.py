"""Frozen configuration dataclasses and their named presets (``smoke`` / ``quick`` / ``paper``).

Every stage of the agent reads one frozen dataclass. Each field's docstring-style comment is its
documentation; presets are plain functions of the domain (``maze`` or ``kitchen``) that return a
config, so nothing is computed at import time.

* ``smoke``: seconds on a laptop CPU, for tests and CI.
* ``quick``: minutes on a 2-core CPU; big enough to see learning.
* ``paper``: the numbers of the DCMRL paper and of the public SPiRL / SiMPL code it builds on.

Configs round-trip through JSON and YAML (:func:`save_config`, :func:`load_config`); an unknown
field, preset or domain raises :class:`ConfigError` naming it. Every config class declares what each
field allows beside its fields (``CHECKS``, ``RELATIONS``: :mod:`dcmrl_agent.common.validation`)
and checks it when built, however it is built; a bad value raises :class:`ConfigError` in one line.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal, Optional, TypeVar, Union

from dcmrl_agent.common.validation import (
    DEPTH,
    DOMAINS,
    EPISODES,
    STEPS,
    UNIT,
    WIDTH,
    CheckedConfig,
    Checks,
    between,
    non_negative,
    positive,
)

PRESETS: tuple[str, ...] = ("smoke", "quick", "paper")


class ConfigError(ValueError):
    """A configuration file, preset name or field is invalid."""


@dataclass(frozen=True)
class SkillConfig(CheckedConfig):
    """Skill pre-training (SPiRL-style, closed-loop skill policy) on an offline dataset."""

    domain: str = "maze"
    #: observation (state) dimension the dataset must have; 4 for the maze (x, y, vx, vy)
    obs_dim: int = 4
    #: action dimension the dataset must have; 2 for the maze
    action_dim: int = 2
    #: skill horizon H: low-level steps per skill
    horizon: int = 10
    #: dimension of the skill latent z
    latent_dim: int = 10
    #: hidden size of the 1-layer LSTM skill encoder q(z | s, a)
    encoder_hidden: int = 128
    #: hidden size and number of hidden layers of the closed-loop skill policy pi(a_t | s_t, z)
    policy_hidden: int = 128
    policy_layers: int = 4
    #: hidden size and number of hidden layers of the skill prior p(z | s_0)
    prior_hidden: int = 128
    prior_layers: int = 6
    #: behaviour-cloning loss of the skill policy: "mse" (SPiRL's fixed-variance Gaussian decoder,
    #: the reference code's choice) or "gaussian" (negative log-likelihood of a learnt diagonal Gaussian)
    policy_loss: Literal["mse", "gaussian"] = "mse"
    #: weight beta of KL(q(z | s, a) || N(0, I)): 1e-2 maze, 5e-4 kitchen
    beta: float = 1e-2
    #: Adam learning rate and batch size (number of H-step chunks)
    lr: float = 1e-3
    batch_size: int = 128
    #: training length in epochs; one epoch = ``steps_per_epoch`` gradient steps
    epochs: float = 200.0
    #: gradient steps per epoch; 0 = number of training chunks // batch_size (one pass over the data)
    steps_per_epoch: int = 0
    #: fraction of the dataset's episodes held out for validation (at least one episode)
    val_fraction: float = 0.1
    #: evaluate on the validation split every this many steps (and at the end)
    eval_every: int = 500
    #: number of validation chunks per evaluation (0 = all of them)
    val_chunks: int = 2048
    #: write a resumable checkpoint every this many steps (and at the end)
    checkpoint_every: int = 2000
    #: clamp of the Gaussian heads' log-std
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    #: gradient-norm clip (0 = none)
    grad_clip: float = 0.0

    CHECKS: ClassVar[Checks] = {
        "obs_dim": between(1, 4096), "action_dim": between(1, 4096), "horizon": between(1, 1000), "policy_hidden": WIDTH,
        "policy_layers": DEPTH, "prior_hidden": WIDTH, "prior_layers": DEPTH, "beta": non_negative(),
        "epochs": positive(1e7), "steps_per_epoch": STEPS, "val_fraction": UNIT, "eval_every": between(1, 1e9),
        "val_chunks": between(0, 10_000_000), "checkpoint_every": between(1, 1e9), "grad_clip": non_negative(),
    }  # fmt: skip


@dataclass(frozen=True)
class SACConfig(CheckedConfig):
    """KL-regularised soft actor-critic over skills (SPiRL / SiMPL high level), or over raw actions."""

    #: hidden layer sizes of the Gaussian policy and of each Q-function
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    #: Adam learning rate (policy, Q-functions and KL coefficient), betas 0.9/0.999
    lr: float = 3e-4
    #: discount per high-level step
    gamma: float = 0.99
    #: Polyak coefficient of the target Q-networks
    tau: float = 0.005
    #: minibatch size of one gradient step
    batch_size: int = 256
    #: replay buffer capacity (transitions)
    buffer_size: int = 1_000_000
    #: environment steps collected before the first update (with actions drawn from the prior)
    learning_starts: int = 1000
    #: gradient steps per environment step
    gradient_steps: int = 1
    #: number of Q-functions (evaluated as one batched ensemble); the target uses their minimum
    n_critics: int = 2
    #: KL(pi || prior) the learnable coefficient alpha steers toward (0.1 maze, 2 kitchen in SiMPL's fine-tuning)
    target_kl: float = 0.1
    #: initial value of the KL coefficient alpha
    init_kl_coef: float = 0.1
    #: learn alpha (True) or keep it fixed at ``init_kl_coef``
    learn_kl_coef: bool = True
    #: the KL term in the actor loss and in the target is clamped to this value (SiMPL; 0 = no clamp)
    kl_clip: float = 5.0
    #: the policy is a residual on the skill prior (SiMPL's SPiRL baseline: mean = prior mean +
    #: MLP, log-std = prior log-std + MLP, starting near the prior); False = a plain Gaussian MLP
    residual_policy: bool = False
    #: clamp of the policy's log-std
    log_std_min: float = -10.0
    log_std_max: float = 2.0

    CHECKS: ClassVar[Checks] = {"gradient_steps": between(1, 10_000)}


@dataclass(frozen=True)
class BaselineConfig(CheckedConfig):
    """Settings of ``dcmrl baseline {spirl,sac}``: the RL loop around the agent."""

    #: the low-level learner of ``baseline sac`` (SB3's SAC reads the sizes, learning rate, buffer,
    #: batch, tau, gamma, gradient steps)
    sac: SACConfig = field(default_factory=SACConfig)
    #: the high-level learner of ``baseline spirl`` (KL-SAC over skills; SiMPL's SPiRL baseline)
    spirl: SACConfig = field(default_factory=lambda: SACConfig(residual_policy=True, target_kl=1.0, init_kl_coef=0.05, kl_clip=10.0))
    #: clip the skill latent to [-latent_bound, latent_bound] in the skill env (its action space)
    latent_bound: float = 4.0
    #: number of training episodes
    episodes: int = 500
    #: cap on low-level steps per episode (0 = the env's own time limit)
    max_episode_steps: int = 0

    # training episodes: at least one (the meta-test configs' ``episodes`` may be 0)
    CHECKS: ClassVar[Checks] = {"episodes": EPISODES}


_C = TypeVar("_C", SkillConfig, SACConfig, BaselineConfig)
_T = TypeVar("_T")
AnyConfig = Union[SkillConfig, SACConfig, BaselineConfig]


# ---------------------------------------------------------------------------------------- presets
def _check_domain(domain: str) -> None:
    if domain not in DOMAINS:
        raise ConfigError(f"unknown domain {domain!r}; known domains: {', '.join(DOMAINS)}")


def _skill_paper(domain: str) -> SkillConfig:
    if domain == "maze":
        return SkillConfig(domain="maze", obs_dim=4, action_dim=2, beta=1e-2, epochs=200.0)
    # FrankaKitchen-v1 state: 59-dim robot + object state, 9-dim joint velocity action; the reference's
    # kitchen checkpoints (DCMRL reproduce/test/spirl_pretrained_kitchen.pt) have a 6-layer skill
    # policy and a 7-layer prior (the maze's: 4 and 6)
    return SkillConfig(domain="kitchen", obs_dim=59, action_dim=9, beta=5e-4, epochs=100.0, policy_layers=6, prior_layers=7)


def _skill_quick(domain: str) -> SkillConfig:
    # kitchen: 400 epochs and beta 1.5e-4, the shortest training whose prior-driven skills complete every subtask
    # (the measurements: docs/fidelity.md, Skills, row "quick kitchen skills"); the maze's 20 epochs cover it
    paper, maze = _skill_paper(domain), domain == "maze"
    return dataclasses.replace(
        paper, beta=paper.beta if maze else 1.5e-4, epochs=20.0 if maze else 400.0, steps_per_epoch=200, eval_every=200,
        val_chunks=1024, checkpoint_every=1000,
    )  # fmt: skip


def _skill_smoke(domain: str) -> SkillConfig:
    return dataclasses.replace(
        _skill_paper(domain),
        encoder_hidden=32,
        policy_hidden=32,
        policy_layers=2,
        prior_hidden=32,
        prior_layers=2,
        batch_size=32,
        epochs=4.0,
        steps_per_epoch=25,
        eval_every=25,
        val_chunks=256,
        checkpoint_every=50,
    )


def _sac_paper(domain: str) -> SACConfig:
    if domain == "maze":
        return SACConfig(hidden_sizes=(256, 256, 256), target_kl=0.1, kl_clip=5.0, buffer_size=20_000)
    return SACConfig(hidden_sizes=(128,) * 5, target_kl=2.0, kl_clip=6.0, buffer_size=3_000)


def _sac_quick(domain: str) -> SACConfig:
    return dataclasses.replace(_sac_paper(domain), hidden_sizes=(128, 128), batch_size=128, learning_starts=200)


def _sac_smoke(domain: str) -> SACConfig:
    return dataclasses.replace(
        _sac_paper(domain), hidden_sizes=(32, 32), batch_size=32, learning_starts=16, buffer_size=2_000
    )


def _spirl_as_simpl(sac: SACConfig, domain: str) -> SACConfig:
    """SiMPL's SPiRL baseline: a residual policy on the prior; maze target KL 1, initial coefficient
    0.05, KL clip 10; kitchen target KL 5, initial coefficient 1 (clip not stated there: 20, its
    fine-tuning value)."""
    if domain == "maze":
        return dataclasses.replace(sac, residual_policy=True, target_kl=1.0, init_kl_coef=0.05, kl_clip=10.0)
    return dataclasses.replace(sac, residual_policy=True, target_kl=5.0, init_kl_coef=1.0, kl_clip=20.0)


def _baseline_paper(domain: str) -> BaselineConfig:
    return BaselineConfig(sac=_sac_paper(domain), spirl=_spirl_as_simpl(_sac_paper(domain), domain), episodes=500 if domain == "maze" else 200)


def _baseline_quick(domain: str) -> BaselineConfig:
    return BaselineConfig(sac=_sac_quick(domain), spirl=_spirl_as_simpl(_sac_quick(domain), domain), episodes=50 if domain == "maze" else 20)


def _baseline_smoke(domain: str) -> BaselineConfig:
    return BaselineConfig(sac=_sac_smoke(domain), spirl=_spirl_as_simpl(_sac_smoke(domain), domain), episodes=2, max_episode_steps=100)


_PRESET_TABLE: dict[type, dict[str, Callable[[str], Any]]] = {
    SkillConfig: {"smoke": _skill_smoke, "quick": _skill_quick, "paper": _skill_paper},
    SACConfig: {"smoke": _sac_smoke, "quick": _sac_quick, "paper": _sac_paper},
    BaselineConfig: {"smoke": _baseline_smoke, "quick": _baseline_quick, "paper": _baseline_paper},
}


def preset(cls: type[_C], name: str, domain: str = "maze") -> _C:
    """The named preset of config class ``cls`` for ``domain``.

    Raises:
        ConfigError: unknown preset name or domain.
    """
    return lookup_preset(_PRESET_TABLE[cls], cls.__name__, name, domain)


def lookup_preset(table: Mapping[str, Callable[[str], _T]], kind: str, name: str, domain: str) -> _T:
    """``table[name](domain)``: the preset ``name`` of the config class named ``kind``, every table's lookup.

    Raises:
        ConfigError: unknown preset name or domain.
    """
    _check_domain(domain)
    if name not in table:
        raise ConfigError(f"unknown preset {name!r} for {kind}; known presets: {', '.join(table)}")
    return table[name](domain)


def with_counts(config: _T, **counts: Optional[int]) -> _T:
    """``config`` with the CLI's count flags that were given (not ``None``) applied: ``with_counts(c, epochs=5)``.

    Raises:
        ConfigError: a count below 0, as ``--NAME must be >= 0`` (``condition_episodes``: ``--condition-episodes``).
    """
    changes: dict[str, int] = {}
    for name, value in counts.items():
        if value is not None:
            if value < 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, got {value}")
            changes[name] = value
    return dataclasses.replace(config, **changes) if changes else config  # type: ignore[type-var]


def skill_preset(name: str, domain: str = "maze") -> SkillConfig:
    """Shorthand for ``preset(SkillConfig, name, domain)``."""
    return preset(SkillConfig, name, domain)


def sac_preset(name: str, domain: str = "maze") -> SACConfig:
    """Shorthand for ``preset(SACConfig, name, domain)``."""
    return preset(SACConfig, name, domain)


def baseline_preset(name: str, domain: str = "maze") -> BaselineConfig:
    """Shorthand for ``preset(BaselineConfig, name, domain)``."""
    return preset(BaselineConfig, name, domain)


# ------------------------------------------------------------------------------ (de)serialisation
def to_dict(config: AnyConfig) -> dict[str, Any]:
    """A JSON-serialisable dict of ``config`` (tuples become lists)."""

    def convert(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: convert(getattr(value, f.name)) for f in fields(value)}
        if isinstance(value, tuple):
            return [convert(v) for v in value]
        return value

    return convert(config)


def from_dict(cls: type[_C], data: Mapping[str, Any], *, where: str = "") -> _C:
    """Build ``cls`` from a (possibly partial) mapping; missing fields keep their defaults.

    Raises:
        ConfigError: a key is not a field of ``cls``, or a value has the wrong type.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping of fields, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(
            f"unknown field(s) {', '.join(map(repr, unknown))} in {where or cls.__name__}; "
            f"known fields: {', '.join(known)}"
        )
    kwargs: dict[str, Any] = {}
    defaults = cls()
    for name, value in data.items():
        default = getattr(defaults, name)
        label = f"{where + '.' if where else ''}{name}"
        if dataclasses.is_dataclass(default):
            kwargs[name] = from_dict(type(default), value, where=label)
        elif isinstance(default, tuple):
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{label}: expected a list, got {value!r}")
            kwargs[name] = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{label}: expected true/false, got {value!r}")
            kwargs[name] = value
        elif isinstance(default, (int, float)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{label}: expected a number, got {value!r}")
            if isinstance(default, int) and not isinstance(default, bool) and not float(value).is_integer():
                raise ConfigError(f"{label}: expected an integer, got {value!r}")
            kwargs[name] = type(default)(value)
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}" if where else str(err)) from None


def save_config(config: AnyConfig, path: str | os.PathLike[str]) -> None:
    """Write ``config`` to ``path`` as JSON (``.json``) or YAML (``.yaml`` / ``.yml``)."""
    path = os.fspath(path)
    data = {"type": type(config).__name__, **to_dict(config)}
    if path.endswith((".yaml", ".yml")):
        import yaml

        text = yaml.safe_dump(data, sort_keys=False)
    else:
        text = json.dumps(data, indent=2) + "\n"
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def load_config(cls: type[_C], path: str | os.PathLike[str]) -> _C:
    """Read a config of class ``cls`` written by :func:`save_config` (JSON or YAML by extension).

    A top-level ``"preset"`` key (with optional ``"domain"``) starts from that preset and the
    remaining keys override it, so a file can be as short as ``{"preset": "quick", "epochs": 5}``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ConfigError: unparsable file, wrong config type, unknown preset or field.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"config file {path!r} does not exist")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    try:
        if path.endswith((".yaml", ".yml")):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as err:  # yaml.YAMLError / json.JSONDecodeError
        raise ConfigError(f"cannot parse config file {path!r}: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path!r} must hold a mapping of fields")
    data = dict(data)
    kind = data.pop("type", cls.__name__)
    if kind != cls.__name__:
        raise ConfigError(f"config file {path!r} holds a {kind}, expected a {cls.__name__}")
    name = data.pop("preset", None)
    if name is None:
        return from_dict(cls, data, where=path)
    base = preset(cls, name, data.get("domain", "maze") if cls is SkillConfig else data.pop("domain", "maze"))
    merged = to_dict(base)
    for key, value in data.items():
        if isinstance(merged.get(key), dict) and isinstance(value, Mapping):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return from_dict(cls, merged, where=path)


def apply_overrides(config: _C, items: Optional[Sequence[str]]) -> _C:
    """``config`` with ``--set KEY=VALUE`` overrides (values read as JSON, else as strings), type-checked.

    A nested config's field is ``PART.KEY`` (``--set spirl.target_kl=2``). Every value goes through the
    class's validation (:mod:`dcmrl_agent.common.validation`: types, ranges, relations).

    Raises:
        ConfigError: not ``KEY=VALUE``, an unknown key (the message lists the valid ones), or an invalid value.
    """
    if not items:
        return config
    data = to_dict(config)
    keys = [f"{k}.{n}" if isinstance(v, dict) else k for k, v in data.items() for n in (v if isinstance(v, dict) else [None])]
    for item in items:
        key, sep, text = item.partition("=")
        part, dot, name = key.partition(".")
        target = data[part] if dot and isinstance(data.get(part), dict) else data
        field_name = name if dot else key
        if not sep or field_name not in target or isinstance(target[field_name], dict):
            raise ConfigError(f"--set expects KEY=VALUE with KEY one of {', '.join(keys)}; got {item!r}")
        try:
            target[field_name] = json.loads(text)
        except json.JSONDecodeError:
            target[field_name] = text
    return from_dict(type(config), data, where="--set")
