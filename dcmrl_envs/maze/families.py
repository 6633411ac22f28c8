"""The paper's maze task families (goal lists), read from the copy shipped with the package."""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources

import numpy as np

from dcmrl_envs.maze.layout import PAPER_LAYOUT_SIZE, free_cells

#: shape of the paper's layout, border included
PAPER_SHAPE = (PAPER_LAYOUT_SIZE + 2, PAPER_LAYOUT_SIZE + 2)

#: family name (as used in env ids and in ``DCMRLMazeEnv(family=...)``) -> key in maze_tasks.json
FAMILY_KEYS: dict[str, str] = {
    "train": "train-40",
    "train20": "train-20",
    "train10": "train-10",
    "target": "target",
    "top-train": "top-train",
    "top-target": "top-target",
    "bottom-target": "bottom-target",
}

Point = tuple[float, float]


@lru_cache(maxsize=1)
def _task_file() -> dict:
    return json.loads(resources.files("dcmrl_envs.maze").joinpath("data/maze_tasks.json").read_text())


def family_names() -> list[str]:
    """Names of the built-in maze families, in registration order."""
    return list(FAMILY_KEYS)


def family_goals(name: str) -> tuple[Point, ...]:
    """The goals of a built-in family, in the paper's layout's (row, column) frame.

    Raises:
        ValueError: ``name`` is not a built-in family.
    """
    if name not in FAMILY_KEYS:
        raise ValueError(f"unknown maze family {name!r}; known families: {', '.join(FAMILY_KEYS)}")
    return tuple((float(r), float(c)) for r, c in _task_file()["families"][FAMILY_KEYS[name]])


def paper_start() -> Point:
    """The start position of every paper task (before the reset noise)."""
    r, c = _task_file()["start"]
    return float(r), float(c)


def paper_success_radius() -> float:
    """The success radius of the paper's maze tasks (1.0)."""
    return float(_task_file()["success_radius"])


def transfer_points(points: Sequence[Point], layout: np.ndarray, paper_shape: tuple[int, int]) -> tuple[Point, ...]:
    """Carry points of the paper's layout over to another layout.

    Each point keeps its relative position inside the maze interior (so the top/bottom split stays a
    top/bottom split), then moves to the centre of the nearest free cell (ties: the first in
    row-major order). Used when a family is built on a layout other than the paper's.
    """
    free = free_cells(layout).astype(np.float64)
    (ph, pw), (h, w) = paper_shape, np.shape(layout)
    out = []
    for r, c in points:
        rr = 1 + (r - 1) * (h - 3) / (ph - 3)
        cc = 1 + (c - 1) * (w - 3) / (pw - 3)
        k = int(np.argmin((free[:, 0] - rr) ** 2 + (free[:, 1] - cc) ** 2))
        out.append((float(free[k, 0]), float(free[k, 1])))
    return tuple(out)
