"""Tasks and task families shared by every dcmrl environment.

A *task* is a frozen dataclass that holds what is hidden from the agent (a maze goal, a kitchen
subtask order). A *family* is the ordered tuple of tasks an environment id stands for; an env
draws one task on every reset from a task generator of its own, unless ``set_task`` or
``reset(options={"task_id": k})`` pins one (the Meta-World task-sampling convention, with
Gymnasium seeding); see :class:`TaskFamilyMixin`.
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

    The dcmrl envs use :class:`TaskFamilyMixin` instead (pins, ``options["task"]``, a task generator
    of their own); this helper stays for code that samples tasks with a generator it owns.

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
    return check_task_id(task_id, len(tasks))


# ---------------------------------------------------------------------------------------------- task sampling
#: spawn key of the task stream: the task generator of ``seed`` s is ``SeedSequence(s, spawn_key=(TASK_STREAM,))``,
#: a stream independent of Gymnasium's ``np_random`` seeded with the same s
TASK_STREAM = 0x7A5C


def check_task_seed(task_seed: Any) -> Optional[int]:
    """``task_seed`` as an int, or ``None``.

    Raises:
        ValueError: not ``None`` and not a non-negative integer.
    """
    if task_seed is None:
        return None
    if isinstance(task_seed, (bool, np.bool_)) or not isinstance(task_seed, (int, np.integer)) or task_seed < 0:
        raise ValueError(f"task_seed must be None or a non-negative integer, got {task_seed!r}")
    return int(task_seed)


def task_generator(seed: Optional[int]) -> np.random.Generator:
    """The generator tasks are drawn from, seeded with ``seed`` (``None``: fresh entropy).

    It runs on a stream of its own (spawn key :data:`TASK_STREAM`), so it is independent of the
    physics' ``env.np_random`` even when both come from the same integer.
    """
    if seed is None:
        return np.random.default_rng()
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(TASK_STREAM,))))


def check_task_id(task_id: Any, n_tasks: int) -> int:
    """``task_id`` as an int in ``[0, n_tasks)``.

    Raises:
        ValueError: not an integer, or out of range.
    """
    if isinstance(task_id, (bool, np.bool_)) or not isinstance(task_id, (int, np.integer)):
        raise ValueError(f"task_id must be an integer, got {task_id!r}")
    if not 0 <= task_id < n_tasks:
        raise ValueError(f"task_id {task_id} is out of range: this family has tasks 0..{n_tasks - 1}")
    return int(task_id)


class TaskFamilyMixin:
    """Task selection shared by the dcmrl envs: sampling, pinning with :meth:`set_task`, reset options.

    Which task an episode runs, by precedence:

    1. ``reset(options={"task_id": k})`` or ``reset(options={"task": task})``: that task, for this
       episode only;
    2. the task pinned with ``env.unwrapped.set_task(task_or_id)``, for every episode (vector-env
       autoresets included) until ``set_task(None)``;
    3. otherwise one drawn uniformly from the task generator :attr:`task_np_random`.

    The task generator is separate from the physics' ``env.np_random``. It is (re)seeded on every
    ``reset(seed=s)``: from ``task_seed`` if the env was built with one, else from ``s`` (on a
    stream of its own, see :func:`task_generator`). So ``reset(seed=s)`` fixes the whole sequence of
    tasks and of physics noise; with a fixed ``task_seed`` the task sequence stays the same whatever
    the physics seed, and changing ``task_seed`` changes the tasks but not the physics noise. Pinned
    or option-chosen episodes do not draw from the task generator.

    An env sets :attr:`tasks` and calls :meth:`_init_task_family` in ``__init__``, calls
    :meth:`_select_task` in ``reset`` after ``super().reset(seed=seed)``, and implements
    :meth:`_resolve_task_object` (what a task dataclass given to ``set_task`` or ``options["task"]``
    means for it).
    """

    tasks: tuple[Any, ...]
    task_id: int
    task: Any

    def _init_task_family(self, tasks: Sequence[Any], task_seed: Any) -> None:
        self.tasks = tuple(tasks)
        self.task_id = 0
        self.task = self.tasks[0]
        #: the seed of the task generator given at construction, or ``None`` (then ``reset(seed=)`` seeds it)
        self.task_seed: Optional[int] = check_task_seed(task_seed)
        self._task_rng: Optional[np.random.Generator] = None
        self._pinned: Optional[tuple[int, Any]] = None

    @property
    def task_np_random(self) -> np.random.Generator:
        """The generator tasks are drawn from (created from ``task_seed`` or fresh entropy on first use)."""
        if self._task_rng is None:
            self._task_rng = task_generator(self.task_seed)
        return self._task_rng

    @property
    def pinned_task(self) -> Optional[Any]:
        """The task pinned with :meth:`set_task`, or ``None`` when tasks are drawn.

        Assigning it is :meth:`set_task`, so a vector env gives each copy its own task with
        ``envs.set_attr("pinned_task", [0, 1, 2])`` (``envs.call("set_task", k)`` pins one task on all).
        """
        return None if self._pinned is None else self._pinned[1]

    @pinned_task.setter
    def pinned_task(self, task: Any) -> None:
        self.set_task(task)

    def set_task(self, task: Any) -> None:
        """Run ``task`` in every episode from the next ``reset()`` on, until ``set_task(None)``.

        ``task`` is a task id (an index into :attr:`tasks`) or a task dataclass; ``None`` restores
        sampling. The pin survives ``reset(seed=...)`` and vector-env autoresets; a reset option
        ``task_id``/``task`` overrides it for one episode. The current episode is not changed: call
        ``reset()`` next.

        Raises:
            ValueError: an id out of range, or a task this env cannot run (see the env's docs).
        """
        if task is None:
            self._pinned = None
        else:
            self._pinned = self._resolve_task(task, "set_task")

    def _resolve_task(self, task: Any, what: str) -> tuple[int, Any]:
        if isinstance(task, (int, np.integer)) and not isinstance(task, (bool, np.bool_)):
            task_id = check_task_id(task, len(self.tasks))
            return task_id, self.tasks[task_id]
        return self._resolve_task_object(task, what)

    def _resolve_task_object(self, task: Any, what: str) -> tuple[int, Any]:  # pragma: no cover - overridden
        raise NotImplementedError

    def _select_task(
        self, seed: Optional[int], options: Optional[Mapping[str, Any]], other_options: Sequence[str] = ()
    ) -> tuple[int, Any]:
        """``(task_id, task)`` of the episode that starts; reseeds the task generator when ``seed`` is given.

        Raises:
            ValueError: unknown options, ``task_id`` and ``task`` together, or a bad id or task.
        """
        if seed is not None:
            self._task_rng = task_generator(seed if self.task_seed is None else self.task_seed)
        options = dict(options or {})
        task_id = options.pop("task_id", None)
        task = options.pop("task", None)
        unknown = sorted(k for k in options if k not in other_options)
        if unknown:
            known = ", ".join(repr(k) for k in ("task_id", "task", *other_options))
            raise ValueError(f"unknown reset option(s) {unknown}; known options: {known}")
        if task_id is not None and task is not None:
            raise ValueError("reset option 'task' cannot be combined with 'task_id'; give one of them")
        if task_id is not None:
            task_id = check_task_id(task_id, len(self.tasks))
            return task_id, self.tasks[task_id]
        if task is not None:
            return self._resolve_task_object(task, "reset option 'task'")
        if self._pinned is not None:
            return self._pinned
        task_id = int(self.task_np_random.integers(len(self.tasks)))
        return task_id, self.tasks[task_id]

    # the pin travels with a pickled env (EzPickle rebuilds the rest from the constructor arguments)
    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()  # type: ignore[misc]
        return {**state, "_dcmrl_pinned": self._pinned}

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        pinned = state.pop("_dcmrl_pinned", None)
        super().__setstate__(state)  # type: ignore[misc]
        self._pinned = pinned
