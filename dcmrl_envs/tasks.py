"""Tasks and task families shared by every dcmrl environment.

A *task* is a frozen dataclass that holds what is hidden from the agent (a maze goal, a kitchen
subtask order). A *family* is the ordered tuple of tasks an environment id stands for; an env
draws one task from ``env.np_random`` on every reset, unless ``reset(options={"task_id": k})``
pins one (the Meta-World task-sampling convention, with Gymnasium seeding).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np


@dataclass(frozen=True)
class MazeTask:
    """A maze task: the point mass starts near ``start`` and must reach ``goal``.

    Both are ``(x, y) = (row, column)`` points of the layout grid (the task files' frame).
    """

    start: tuple[float, float]
    goal: tuple[float, float]


#: The seven Franka-kitchen subtasks, in the order of the task files (``kitchen_tasks.json``).
KITCHEN_SUBTASKS: tuple[str, ...] = (
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
    "microwave",
    "kettle",
)


@dataclass(frozen=True)
class KitchenTask:
    """A kitchen task: distinct subtasks to complete in this order (credit is given only in order).

    ``subtasks`` may be any sequence of names from :data:`KITCHEN_SUBTASKS`; it is stored as a tuple.
    The paper's tasks have four subtasks each.

    Raises:
        ValueError: an unknown subtask name, a repeated subtask, or no subtask at all.
    """

    subtasks: tuple[str, ...]

    def __post_init__(self) -> None:
        if isinstance(self.subtasks, str):
            raise ValueError(
                f"subtasks must be a sequence of subtask names, got the string {self.subtasks!r}; "
                f"allowed names: {list(KITCHEN_SUBTASKS)}"
            )
        subtasks = tuple(self.subtasks)
        if not subtasks:
            raise ValueError(f"a kitchen task needs at least one subtask; allowed names: {list(KITCHEN_SUBTASKS)}")
        unknown = [s for s in subtasks if s not in KITCHEN_SUBTASKS]
        if unknown:
            raise ValueError(f"unknown kitchen subtask(s) {unknown}; allowed names: {list(KITCHEN_SUBTASKS)}")
        repeated = sorted({s for s in subtasks if subtasks.count(s) > 1})
        if repeated:
            raise ValueError(f"kitchen task {list(subtasks)} repeats subtask(s) {repeated}; each may appear once")
        object.__setattr__(self, "subtasks", subtasks)


def select_task_id(
    np_random: np.random.Generator,
    tasks: Sequence[Any],
    options: Optional[Mapping[str, Any]],
    other_options: Sequence[str] = (),
) -> int:
    """The task of the next episode: ``options["task_id"]`` if given, else one drawn from ``np_random``.

    ``other_options`` names the env's other reset options, for the error message only.

    Raises:
        ValueError: ``task_id`` is not an integer in ``[0, len(tasks))``, or ``options`` has keys
            this env does not know.
    """
    options = dict(options or {})
    task_id = options.pop("task_id", None)
    if options:
        known = ", ".join(repr(k) for k in ("task_id", *other_options))
        raise ValueError(f"unknown reset option(s) {sorted(options)}; known options: {known}")
    if task_id is None:
        return int(np_random.integers(len(tasks)))
    if isinstance(task_id, (bool, np.bool_)) or not isinstance(task_id, (int, np.integer)):
        raise ValueError(f"task_id must be an integer, got {task_id!r}")
    if not 0 <= task_id < len(tasks):
        raise ValueError(f"task_id {task_id} is out of range: this family has tasks 0..{len(tasks) - 1}")
    return int(task_id)
