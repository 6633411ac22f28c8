"""The maze domain: layouts, task families, the point-mass env, and a grid planner with a waypoint controller.

The names are imported lazily, so that the layouts and families can be used without importing MuJoCo.
"""

from __future__ import annotations

from dcmrl_envs.lazy import lazy_names

#: the modules and the names they define
_EXPORTS, __getattr__ = lazy_names(__name__, {
    "dcmrl_envs.maze.env": ("DCMRLMazeEnv",),
    "dcmrl_envs.maze.families": ("family_goals", "family_names"),
    "dcmrl_envs.maze.layout": ("paper_layout", "parse_layout", "sample_layout"),
})  # fmt: skip
__all__ = sorted(_EXPORTS)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
