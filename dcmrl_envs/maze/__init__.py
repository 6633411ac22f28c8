"""The maze domain: layouts, task families, the point-mass env, and a grid planner with a waypoint controller.

The names are imported lazily, so that the layouts and families can be used without importing MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "DCMRLMazeEnv": "dcmrl_envs.maze.env",
    "family_goals": "dcmrl_envs.maze.families",
    "family_names": "dcmrl_envs.maze.families",
    "paper_layout": "dcmrl_envs.maze.layout",
    "parse_layout": "dcmrl_envs.maze.layout",
    "sample_layout": "dcmrl_envs.maze.layout",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
