"""One validation layer for the frozen config dataclasses, whatever the way a value gets in.

Each config class declares, beside its fields, what every field allows (:class:`Check`: bounds,
finiteness, an extra "0 = off" value, choices) in a ``CHECKS`` class variable, and the relations
between fields (``log_std_min < log_std_max``) in ``RELATIONS``; its ``__post_init__`` calls
:func:`validate`. So a value is checked wherever the config is built: a preset, ``--config``,
``--set``, a CLI flag applied with :func:`dataclasses.replace`, or plain Python construction, and
always before anything is written to a run folder. A violation raises
:class:`~dcmrl_agent.common.config.ConfigError` with one line naming the field, the value and what
is allowed, e.g. ``SkillConfig.beta=nan: expected a finite number >= 0``.

Types come from the field annotations: ``int`` means an integer (not a bool, not 2.0), ``float`` a
finite number, ``bool`` ``True`` / ``False`` only, ``Literal[...]`` one of its values and
``tuple[int, ...]`` a tuple whose items each pass the field's check. Upper bounds sit where memory or
time would otherwise explode (a codebook of 1e8 codes, a batch of 1e12).

The core (:class:`Check`, :func:`check_value`) is :mod:`dcmrl_envs.validation`, which the env
constructors' keyword checks use too: one definition of what a value allows. No torch here.

Example::

    @dataclass(frozen=True)
    class MyConfig:
        width: int = 64
        lr: float = 1e-3
        CHECKS: ClassVar[Checks] = {"width": between(1, 8192), "lr": positive()}
        RELATIONS: ClassVar[Relations] = ()

        def __post_init__(self) -> None:
            validate(self)
"""

from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Optional

from dcmrl_envs.validation import (
    Check,
    ValidationError,
    between,
    check_value,
    non_negative,
    one_of,
    positive,
)

__all__ = [
    "Check", "Checks", "CheckedConfig", "Relation", "Relations", "ValidationError", "between", "check_value", "less_than",
    "non_negative", "one_of", "positive", "validate", "FINITE", "WIDTH", "DEPTH", "BATCH", "BUFFER", "EPISODES", "STEPS",
    "UNIT", "DISCOUNT", "TAU", "DOMAINS", "FIELD_CHECKS", "FIELD_RELATIONS",
]  # fmt: skip


#: a field name -> its check
Checks = Mapping[str, Check]
#: (what must hold, in words, e.g. ``"log_std_min < log_std_max"``; the test on the config)
Relation = tuple[str, Callable[[Any], bool]]
Relations = Sequence[Relation]


def less_than(low: str, high: str) -> Relation:
    """The relation ``config.low < config.high``."""
    return (f"{low} < {high}", lambda c: getattr(c, low) < getattr(c, high))


# shared bounds, where memory or time would explode
#: a hidden layer's width (a 8192 x 8192 layer is already 256 MB of float32)
WIDTH = between(1, 8192)
#: a network's number of layers
DEPTH = between(1, 64)
#: a minibatch
BATCH = between(1, 1_000_000)
#: a replay buffer's capacity in transitions (per task where the buffers are per task)
BUFFER = between(1, 100_000_000)
#: a count of episodes / epochs
EPISODES = between(1, 10_000_000)
#: a count of steps (0 = automatic / off where the field says so)
STEPS = between(0, 1_000_000_000)
#: a fraction strictly between 0 and 1
UNIT = between(0, 1, low_open=True, high_open=True)
#: a discount factor
DISCOUNT = between(0, 1)
#: a Polyak coefficient
TAU = between(0, 1, low_open=True)
#: any finite number (a target that may be negative, e.g. a KL target set below 0 to make a coefficient fall)
FINITE = Check()
#: a learning rate
LR = positive(10.0)
#: a log-std clamp
LOG_STD = between(-100, 100)

#: the env domains a config may name
DOMAINS: tuple[str, ...] = ("maze", "kitchen")

#: the check of every field that means the same in each config class that has it (a field named ``gamma``
#: is a discount wherever it stands); :class:`CheckedConfig` fills a class's ``CHECKS`` from it, and a
#: class's own entry wins where its field of that name means something else (``SkillConfig.epochs`` is a
#: float, ``PearlAdaptConfig.lr`` takes 0 for "the meta-training one")
FIELD_CHECKS: Mapping[str, Check] = {
    # the task family and its episodes
    "domain": one_of(*DOMAINS), "tasks": between(0, 100_000), "max_episode_steps": STEPS,
    "condition_episodes": between(0, 10_000_000), "episodes": between(0, 10_000_000),
    # the networks
    "latent_dim": between(1, 1024), "latent_bound": positive(1e6), "hidden_sizes": WIDTH, "encoder_hidden": WIDTH,
    "n_critics": between(1, 100), "log_std_min": LOG_STD, "log_std_max": LOG_STD,
    # the learner
    "lr": LR, "gamma": DISCOUNT, "tau": TAU, "kl_clip": non_negative(), "target_kl": FINITE, "init_kl_coef": positive(),
    "batch_size": BATCH, "batch_per_task": BATCH, "buffer_size": BUFFER, "learning_starts": STEPS,
    # the loop
    "epochs": EPISODES, "prior_episodes": between(0, 10_000), "posterior_episodes": between(0, 10_000),
    "updates_per_epoch": between(0, 10_000_000), "reuse_rate": positive(1e6), "checkpoint_every": between(1, 10_000_000),
}  # fmt: skip

#: the relations every config class holds that has all of their fields
FIELD_RELATIONS: Sequence[tuple[tuple[str, ...], Relation]] = (
    (("log_std_min", "log_std_max"), less_than("log_std_min", "log_std_max")),
)


class CheckedConfig:
    """The base of the frozen config dataclasses: built however, a config is checked (:func:`validate`).

    A subclass declares in ``CHECKS`` only what its own fields allow beyond :data:`FIELD_CHECKS` (or where a
    field of a shared name allows something else), and in ``RELATIONS`` only its own relations; on the
    subclass, ``CHECKS`` and ``RELATIONS`` then hold all of them, the shared ones first.
    """

    CHECKS: ClassVar[Checks] = {}
    RELATIONS: ClassVar[Relations] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        names = {n: None for c in reversed(cls.__mro__) for n in vars(c).get("__annotations__", {})}
        own_checks, own_relations = vars(cls).get("CHECKS", {}), vars(cls).get("RELATIONS", ())
        cls.CHECKS = {**{n: FIELD_CHECKS[n] for n in names if n in FIELD_CHECKS}, **own_checks}
        cls.RELATIONS = (*(r for needs, r in FIELD_RELATIONS if all(n in names for n in needs)), *own_relations)

    def __post_init__(self) -> None:
        validate(self)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _kind(annotation: Any) -> tuple[str, Any]:
    """(kind, detail) of a field annotation: int, float, bool, str, literal, tuple (item kind), dataclass, other."""
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return "literal", typing.get_args(annotation)
    if origin is tuple:
        args = typing.get_args(annotation)
        return "tuple", _kind(args[0])[0] if args else "other"
    if annotation in (int, float, bool, str):
        return annotation.__name__, None
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return "dataclass", annotation
    return "other", None


def validate(config: Any, checks: Optional[Checks] = None, relations: Optional[Relations] = None) -> None:
    """Check every field of the dataclass instance ``config`` against its type, ``checks`` (default: the
    class's ``CHECKS``) and ``relations`` (default: its ``RELATIONS``).

    Floats must be finite whether or not they have a check; an int field takes no bool or float.

    Raises:
        ValidationError: (a ``ConfigError`` in the config modules) one line naming the field, its value and
            what is allowed.
    """
    from dcmrl_agent.common.config import ConfigError

    cls = type(config)
    checks = getattr(cls, "CHECKS", {}) if checks is None else checks
    relations = getattr(cls, "RELATIONS", ()) if relations is None else relations
    hints = _hints(cls)
    try:
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            label = f"{cls.__name__}.{f.name}"
            kind, detail = _kind(hints.get(f.name))
            check = checks.get(f.name)
            if kind == "literal":
                if value not in detail:
                    raise ValidationError(f"{label}={value!r}: expected one of {', '.join(map(repr, detail))}")
            elif kind == "tuple":
                if not isinstance(value, tuple):
                    raise ValidationError(f"{label}={value!r}: expected a list")
                if len(value) > 64:
                    raise ValidationError(f"{label}: {len(value)} items, expected at most 64")
                for i, item in enumerate(value):
                    check_value(f"{label}[{i}]", detail, item, check)
            elif kind == "dataclass":
                if not isinstance(value, detail):
                    raise ValidationError(f"{label}: expected a {detail.__name__}, got {type(value).__name__}")
            else:
                check_value(label, kind, value, check)
        for text, holds in relations:
            if not holds(config):
                words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text))
                names = [f.name for f in dataclasses.fields(config) if f.name in words]
                values = ", ".join(f"{n}={getattr(config, n)!r}" for n in names)
                raise ValidationError(f"{cls.__name__}: {values}: expected {text}")
    except ValidationError as err:
        raise ConfigError(str(err)) from None


def unknown_fields(cls: type, names: Sequence[str]) -> list[str]:
    """The names that are not fields of the dataclass ``cls`` (sorted)."""
    known = {f.name for f in dataclasses.fields(cls)}
    return sorted(set(names) - known)
