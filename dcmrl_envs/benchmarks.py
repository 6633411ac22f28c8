"""Task families as benchmarks (Meta-World style): a train split and named test splits, one env id each.

::

    import dcmrl_envs
    bench = dcmrl_envs.benchmark("maze-top")
    bench.train_tasks, bench.test_tasks          # tuples of frozen task dataclasses
    env = bench.make_train_env()                 # gym.make(bench.train_env_id)
    env = bench.make_env("misaligned")           # a named test split

Building a benchmark reads the shipped task files only: it imports neither MuJoCo nor torch (the
envs are imported by ``gym.make`` when one is made).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from types import MappingProxyType
from typing import Any, Union

from dcmrl_envs.registration import KITCHEN_IDS, MAZE_IDS
from dcmrl_envs.tasks import KitchenTask, MazeTask

Task = Union[MazeTask, KitchenTask]


@dataclass(frozen=True)
class Split:
    """One split of a benchmark: its name, its registered env id and its tasks (those of ``gym.make(env_id)``)."""

    name: str
    env_id: str
    tasks: tuple[Task, ...]


@dataclass(frozen=True)
class Benchmark:
    """A meta-RL benchmark: meta-train on :attr:`train_tasks`, meta-test on :attr:`test_tasks`.

    ``test_splits`` names every test split (the first is the default one, that of ``test_tasks``
    and ``test_env_id``); ``maze-top`` has two, the goals aligned with the training goals (top of
    the maze) and the misaligned ones (bottom). ``make_*env(**kwargs)`` is ``gym.make(env_id,
    **kwargs)``; kwargs that change the tasks (``layout=``, ``goals=``, ...) make the env's
    ``unwrapped.tasks`` differ from the benchmark's.
    """

    name: str
    domain: str
    description: str
    train: Split
    tests: tuple[Split, ...]

    @property
    def train_tasks(self) -> tuple[Task, ...]:
        """The meta-training tasks."""
        return self.train.tasks

    @property
    def train_env_id(self) -> str:
        """The registered env id whose tasks are :attr:`train_tasks`."""
        return self.train.env_id

    @property
    def test_tasks(self) -> tuple[Task, ...]:
        """The tasks of the default (first) test split."""
        return self.tests[0].tasks

    @property
    def test_env_id(self) -> str:
        """The env id of the default (first) test split."""
        return self.tests[0].env_id

    @property
    def test_splits(self) -> Mapping[str, Split]:
        """Test split name -> :class:`Split`, the default one first (read-only)."""
        return MappingProxyType({s.name: s for s in self.tests})

    def split(self, name: str) -> Split:
        """The split ``name``: ``"train"`` or a name of :attr:`test_splits`.

        Raises:
            ValueError: an unknown split name.
        """
        if name == "train":
            return self.train
        splits = self.test_splits
        if name not in splits:
            allowed = ", ".join(repr(n) for n in ("train", *splits))
            raise ValueError(f"benchmark {self.name!r} has no split {name!r}; its splits: {allowed}")
        return splits[name]

    def make_env(self, split: str, **kwargs: Any) -> Any:
        """``gym.make`` the env of split ``split`` (``"train"`` or a test split), kwargs passed through."""
        import gymnasium as gym

        return gym.make(self.split(split).env_id, **kwargs)

    def make_train_env(self, **kwargs: Any) -> Any:
        """``gym.make(self.train_env_id, **kwargs)``."""
        return self.make_env("train", **kwargs)

    def make_test_env(self, **kwargs: Any) -> Any:
        """``gym.make(self.test_env_id, **kwargs)`` (the default test split)."""
        return self.make_env(self.tests[0].name, **kwargs)


_ID_OF_MAZE = {family: env_id for env_id, family in MAZE_IDS.items()}
_ID_OF_KITCHEN = {family: env_id for env_id, family in KITCHEN_IDS.items()}

#: benchmark name -> (domain, description, train family, ((test split name, family), ...))
_SPECS: dict[str, tuple[str, str, str, tuple[tuple[str, str], ...]]] = {
    "maze": (
        "maze",
        "40 meta-training goals, 10 target goals (the paper's main maze split)",
        "train",
        (("target", "target"),),
    ),
    "maze-20": ("maze", "20 meta-training goals, the same 10 target goals", "train20", (("target", "target"),)),
    "maze-10": ("maze", "10 meta-training goals, the same 10 target goals", "train10", (("target", "target"),)),
    "maze-top": (
        "maze",
        "10 meta-training goals on the top of the maze; test on 10 aligned (top) and 10 misaligned (bottom) goals",
        "top-train",
        (("aligned", "top-target"), ("misaligned", "bottom-target")),
    ),
    "kitchen": (
        "kitchen",
        "23 meta-training subtask orderings, 10 target orderings (SiMPL's split)",
        "train",
        (("target", "target"),),
    ),
}


def list_benchmarks() -> list[str]:
    """Names of the benchmarks :func:`benchmark` knows."""
    return list(_SPECS)


def _maze_split(name: str, family: str) -> Split:
    from dcmrl_envs.maze.families import family_goals, paper_start

    start = paper_start()
    return Split(name, _ID_OF_MAZE[family], tuple(MazeTask(start=start, goal=g) for g in family_goals(family)))


def _kitchen_split(name: str, family: str) -> Split:
    from dcmrl_envs.kitchen.families import family_tasks

    return Split(name, _ID_OF_KITCHEN[family], family_tasks(family))


@cache
def _build(name: str) -> Benchmark:
    domain, description, train, tests = _SPECS[name]
    make = _maze_split if domain == "maze" else _kitchen_split
    return Benchmark(
        name=name,
        domain=domain,
        description=description,
        train=make("train", train),
        tests=tuple(make(split, family) for split, family in tests),
    )


def benchmark(name: str) -> Benchmark:
    """The benchmark ``name`` (one of :func:`list_benchmarks`): its train and test tasks and env ids.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    if not isinstance(name, str) or name not in _SPECS:
        raise ValueError(f"unknown benchmark {name!r}; known benchmarks: {', '.join(_SPECS)}")
    return _build(name)
