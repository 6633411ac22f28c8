"""The kitchen domain: FrankaKitchen with ordered subtask credit, its task families, and a scripted expert.

The names are imported lazily, so that ``dcmrl_envs.kitchen.families`` (the task lists) can be used
without importing MuJoCo and Gymnasium-Robotics.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "DCMRLKitchenEnv": "dcmrl_envs.kitchen.env",
    "subtask_complete": "dcmrl_envs.kitchen.env",
    "subtask_distance": "dcmrl_envs.kitchen.env",
    "ExpertConfig": "dcmrl_envs.kitchen.expert",
    "KitchenExpert": "dcmrl_envs.kitchen.expert",
    "run_expert_episode": "dcmrl_envs.kitchen.expert",
    "family_names": "dcmrl_envs.kitchen.families",
    "family_tasks": "dcmrl_envs.kitchen.families",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
