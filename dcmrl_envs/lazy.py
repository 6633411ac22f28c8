"""A package's names imported on first access (PEP 562), so that importing the package imports none of its modules.

Every package here that re-exports its modules' names lazily (so that, say, a CLI can build its parser, or the
task lists be read, without importing torch or MuJoCo) gets its ``__getattr__`` from :func:`lazy_names`::

    _WHERE, __getattr__ = lazy_names(__name__, {"mypkg.model": ("Model", "load_model"), "mypkg.train": ("train",)})
    __all__ = sorted(_WHERE)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_names(package: str, names: Mapping[str, Sequence[str]]) -> tuple[dict[str, str], Callable[[str], Any]]:
    """``(where, __getattr__)`` of the package named ``package`` that re-exports ``names`` (module -> its names).

    ``where`` maps each name to the module defining it; ``__getattr__(name)`` imports that module and returns
    its ``name``, and raises ``AttributeError`` (as Python words it) for any other name.
    """
    where = {name: module for module, its in names.items() for name in its}

    def __getattr__(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(where[name]), name)

    return where, __getattr__
