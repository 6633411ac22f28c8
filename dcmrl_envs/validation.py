"""The one validation layer's core, shared by the env constructors and the agent's configs.

:class:`Check` says what one value allows (bounds, finiteness, an extra "0 = off" value, choices) and
:func:`check_value` checks a value of a kind (``int``, ``float``, ``bool``, ``str``) against it, with
one line naming the value and what is allowed. The agent's config dataclasses declare a ``Check`` per
field (:mod:`dcmrl_agent.common.validation`); the env constructors check their keyword arguments with
:func:`check_number` and :func:`check_flag`, built on the same ``Check``.

No torch and no gymnasium here.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Optional

__all__ = [
    "Check", "ValidationError", "between", "check_flag", "check_number", "check_value", "non_negative", "one_of", "positive",
]  # fmt: skip


class ValidationError(ValueError):
    """A value is outside what its field allows (the base of ``ConfigError`` callers catch)."""


@dataclass(frozen=True)
class Check:
    """What one field allows.

    :param low: the smallest allowed value (``None``: no lower bound)
    :param high: the largest allowed value (``None``: no upper bound)
    :param low_open: ``low`` itself is excluded (``> low``)
    :param high_open: ``high`` itself is excluded (``< high``)
    :param zero: 0 is allowed besides the range (a "0 = off / automatic" switch)
    :param choices: the allowed values (strings); overrides the bounds
    :param why: a short note added to the error, e.g. "memory grows with it"
    """

    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    high_open: bool = False
    zero: bool = False
    choices: Optional[tuple[Any, ...]] = None
    why: str = ""

    def allows(self, value: Any) -> bool:
        """Whether ``value`` (already of the right type) passes the bounds or choices."""
        if self.choices is not None:
            return value in self.choices
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            if not math.isfinite(value):
                return False
            if self.zero and value == 0:
                return True
            if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
                return False
            if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
                return False
        return True

    def describe(self, kind: str = "a number") -> str:
        """What is allowed, in words: ``an integer in [1, 8192]``, ``a finite number > 0``."""
        if self.choices is not None:
            return "one of " + ", ".join(map(repr, self.choices))
        if kind == "a number":
            kind = "a finite number"
        if self.low is not None and self.high is not None:
            text = f"{kind} in {'(' if self.low_open else '['}{_fmt(self.low)}, {_fmt(self.high)}{')' if self.high_open else ']'}"
        elif self.low is not None:
            text = f"{kind} {'>' if self.low_open else '>='} {_fmt(self.low)}"
        elif self.high is not None:
            text = f"{kind} {'<' if self.high_open else '<='} {_fmt(self.high)}"
        else:
            text = kind
        if self.zero:
            text += " (or 0)"
        return text + (f" ({self.why})" if self.why else "")


def _fmt(x: float) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) >= 1e6:
        return f"{x:.0e}"
    if isinstance(x, int) and abs(x) >= 10**6:
        return f"{x:_}"
    return repr(x) if isinstance(x, float) else str(x)


def between(low: float, high: float, *, low_open: bool = False, high_open: bool = False, zero: bool = False, why: str = "") -> Check:
    """A value in ``[low, high]`` (ends excluded with ``low_open`` / ``high_open``; ``zero``: 0 too)."""
    return Check(low=low, high=high, low_open=low_open, high_open=high_open, zero=zero, why=why)


def positive(high: Optional[float] = None, *, zero: bool = False, why: str = "") -> Check:
    """A value ``> 0`` (and ``<= high``); ``zero``: 0 too, as "off"."""
    return Check(low=0, high=high, low_open=True, zero=zero, why=why)


def non_negative(high: Optional[float] = None, *, why: str = "") -> Check:
    """A value ``>= 0`` (and ``<= high``)."""
    return Check(low=0, high=high, why=why)


def one_of(*choices: Any) -> Check:
    """One of ``choices``."""
    return Check(choices=tuple(choices))


_KIND_WORDS = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string"}


def check_value(label: str, kind: str, value: Any, check: Optional[Check] = None) -> None:
    """Check one value of ``kind`` (``int``, ``float``, ``bool``, ``str``) against ``check``.

    Raises:
        ValidationError: ``label=value: expected ...``.
    """
    if kind == "bool":
        ok = isinstance(value, bool)
    elif kind == "int":
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    elif kind == "float":
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    elif kind == "str":
        ok = isinstance(value, str)
    else:
        ok = True
    if ok and check is not None:
        ok = check.allows(value)
    if not ok:
        allowed = check.describe(_KIND_WORDS.get(kind, "a value")) if check is not None else _KIND_WORDS.get(kind, "a value")
        if kind == "float" and check is None:
            allowed = "a finite number"
        raise ValidationError(f"{label}={value!r}: expected {allowed}")


def check_flag(name: str, value: Any) -> bool:
    """``value`` as a bool if it is one (``True`` / ``False``, numpy's too); strings such as ``"no"`` are refused.

    Raises:
        ValueError: ``name must be True or False, got 'no'``.
    """
    import numpy as np

    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_number(
    name: str,
    value: Any,
    *,
    low: Optional[float] = None,
    high: Optional[float] = None,
    low_open: bool = False,
    integer: bool = False,
) -> Any:
    """``value`` if it is a finite number (an integer with ``integer``) in ``[low, high]`` (``(low, high]`` with
    ``low_open``); bools and strings are refused. The same :class:`Check` as a config field's.

    Raises:
        ValueError: ``name must be a finite number > 0, got inf``.
    """
    check = Check(low=low, high=high, low_open=low_open)
    try:
        check_value(name, "int" if integer else "float", value, check)
    except ValidationError:
        raise ValueError(f"{name} must be {check.describe('an integer' if integer else 'a number')}, got {value!r}") from None
    return int(value) if integer else float(value)
