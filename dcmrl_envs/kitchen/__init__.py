"""The kitchen domain: FrankaKitchen with ordered subtask credit, its task families, and a scripted expert.

The names are imported lazily, so that ``dcmrl_envs.kitchen.families`` (the task lists) can be used
without importing MuJoCo and Gymnasium-Robotics.
"""

from __future__ import annotations

from dcmrl_envs.lazy import lazy_names

#: the modules and the names they define
_EXPORTS, __getattr__ = lazy_names(__name__, {
    "dcmrl_envs.kitchen.env": ("DCMRLKitchenEnv", "subtask_complete", "subtask_distance"),
    "dcmrl_envs.kitchen.expert": ("ExpertConfig", "KitchenExpert", "run_expert_episode"),
    "dcmrl_envs.kitchen.families": ("family_names", "family_tasks"),
})  # fmt: skip
__all__ = sorted(_EXPORTS)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
