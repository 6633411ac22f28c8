"""The kitchen task families of the paper (SiMPL's split): 23 meta-training and 10 target orderings.

The orderings come from ``data/kitchen_tasks.json`` shipped with the package.
"""

from __future__ import annotations

import json
from functools import cache, lru_cache
from importlib import resources

from dcmrl_envs.tasks import KITCHEN_SUBTASKS, KitchenTask

#: family name (as used in env ids and in ``DCMRLKitchenEnv(family=...)``) -> key in kitchen_tasks.json
FAMILY_KEYS: dict[str, str] = {"train": "train", "target": "target"}


@lru_cache(maxsize=1)
def _task_file() -> dict:
    data = json.loads(resources.files("dcmrl_envs.kitchen").joinpath("data/kitchen_tasks.json").read_text())
    if tuple(data["subtasks"]) != KITCHEN_SUBTASKS:
        raise RuntimeError("kitchen_tasks.json lists other subtasks than dcmrl_envs.tasks.KITCHEN_SUBTASKS")
    return data


def family_names() -> list[str]:
    """Names of the built-in kitchen families, in registration order."""
    return list(FAMILY_KEYS)


@cache
def family_tasks(name: str) -> tuple[KitchenTask, ...]:
    """The tasks (subtask orderings) of a built-in kitchen family.

    Raises:
        ValueError: ``name`` is not a built-in family.
    """
    if name not in FAMILY_KEYS:
        raise ValueError(f"unknown kitchen family {name!r}; known families: {', '.join(FAMILY_KEYS)}")
    return tuple(KitchenTask(tuple(order)) for order in _task_file()[FAMILY_KEYS[name]])
