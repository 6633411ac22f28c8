"""The paper's maze task families (goal lists), read from the copy shipped with the package."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources
from typing import Optional

import numpy as np
from scipy import ndimage

from dcmrl_envs.maze.layout import PAPER_LAYOUT_SIZE, cell_of, free_cells, paper_layout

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


def transfer_points(
    points: Sequence[Point],
    layout: np.ndarray,
    paper_shape: tuple[int, int],
    allowed: Optional[np.ndarray] = None,
) -> tuple[Point, ...]:
    """Carry points of the paper's layout over to another layout.

    Each point keeps its relative position inside the maze interior (so the top/bottom split stays a
    top/bottom split), then moves to the centre of the nearest free cell (ties: the first in
    row-major order). Used when a family is built on a layout other than the paper's.

    Args:
        allowed: optional boolean mask of the cells a point may move to (default: every free cell);
            :func:`transfer_family` passes the cells reachable from the start.
    """
    free = free_cells(layout)
    if allowed is not None:
        free = free[np.asarray(allowed, dtype=bool)[free[:, 0], free[:, 1]]]
    free = free.astype(np.float64)
    (ph, pw), (h, w) = paper_shape, np.shape(layout)
    out = []
    for r, c in points:
        rr = 1 + (r - 1) * (h - 3) / (ph - 3)
        cc = 1 + (c - 1) * (w - 3) / (pw - 3)
        k = int(np.argmin((free[:, 0] - rr) ** 2 + (free[:, 1] - cc) ** 2))
        out.append((float(free[k, 0]), float(free[k, 1])))
    return tuple(out)


# ---------------------------------------------------------------------------------------------- other layouts
#: each family -> the families on the other side of its benchmark's train/test split; on another
#: layout a goal of one must not fall within the success radius of a goal of the other
PAIRED_FAMILIES: dict[str, tuple[str, ...]] = {
    "train": ("target",),
    "train20": ("target",),
    "train10": ("target",),
    "target": ("train", "train20", "train10"),
    "top-train": ("top-target", "bottom-target"),
    "top-target": ("top-train",),
    "bottom-target": ("top-train",),
}

#: the most the reset noise moves the start away from its point (U(-0.1, 0.1) on each coordinate)
START_REACH = 0.1 * math.sqrt(2.0)


class DegenerateFamilyWarning(UserWarning):
    """A maze family built on another layout with ``allow_degenerate=True`` has degenerate goals."""


def components(layout: np.ndarray) -> np.ndarray:
    """Label of the 4-connected region of free cells each cell belongs to (0 for walls, 1.. for regions)."""
    labels, _ = ndimage.label(np.asarray(layout) == 0)
    return labels


def reachable_cells(layout: np.ndarray, point: Point) -> np.ndarray:
    """Boolean mask of the cells reachable from the cell of ``point`` (a free cell)."""
    labels = components(layout)
    label = labels[cell_of(layout, point)]
    if label == 0:
        raise ValueError(f"{point!r} lies in a wall cell of the layout")
    return labels == label


def is_paper_layout(layout: np.ndarray) -> bool:
    """Whether ``layout`` is the paper's maze."""
    return np.shape(layout) == PAPER_SHAPE and bool((np.asarray(layout) == paper_layout()).all())


def transfer_start(layout: np.ndarray) -> Point:
    """The paper's start on ``layout``: itself on the paper's layout, else moved to the nearest free
    cell of the largest connected region (see :func:`transfer_points`)."""
    if is_paper_layout(layout):
        return paper_start()
    labels = components(layout)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return transfer_points([paper_start()], layout, PAPER_SHAPE, allowed=labels == int(np.argmax(sizes)))[0]


def transfer_family(name: str, layout: np.ndarray, start: Optional[Point] = None) -> tuple[Point, tuple[Point, ...]]:
    """``(start, goals)`` of built-in family ``name`` on ``layout``.

    On the paper's layout, the paper's start (unless ``start`` is given) and goals. On another layout,
    the start (unless given) moves to the nearest free cell of the largest connected region, and each
    goal to the nearest free cell *reachable from the start* (see :func:`transfer_points`), so a
    transferred goal is never walled off; the goals may then collide, see :func:`family_collisions`.

    Raises:
        ValueError: ``name`` is not a built-in family, or ``start`` is a wall cell.
    """
    goals = family_goals(name)
    if is_paper_layout(layout):
        return (paper_start() if start is None else start), goals
    if start is None:
        start = transfer_start(layout)
    return start, transfer_points(goals, layout, PAPER_SHAPE, allowed=reachable_cells(layout, start))


def family_collisions(
    name: str,
    layout: np.ndarray,
    start: Optional[Point] = None,
    success_radius: Optional[float] = None,
    start_reach: float = START_REACH,
) -> list[str]:
    """What makes family ``name`` degenerate on ``layout`` (an empty list: nothing).

    Checked, on the goals :func:`transfer_family` gives:

    - a goal closer than ``success_radius`` to another goal of the family (two tasks in one);
    - a goal the agent reaches at reset: within ``success_radius + start_reach`` of the start;
    - a goal closer than ``success_radius`` to a goal of a family on the other side of its split
      (:data:`PAIRED_FAMILIES`: a test goal that a training goal solves).

    The paper's own train and target goals lie exactly one cell (= the success radius) apart in
    places, which the paper accepts, hence "closer than". Each line names the goals and families.
    """
    radius = paper_success_radius() if success_radius is None else float(success_radius)
    start, goals = transfer_family(name, layout, start)
    g = np.asarray(goals, dtype=np.float64)
    problems = []
    seen = set()
    for i in range(len(g)):
        d = np.hypot(*(g - g[i]).T)
        for j in np.flatnonzero(d < radius):
            if j > i and j not in seen:
                seen.add(int(j))
                where = "on the same cell as" if d[j] == 0 else f"{d[j]:.2f} (< success radius {radius:g}) from"
                problems.append(f"goal {j} {goals[j]} of {name!r} lies {where} its goal {i} {goals[i]}")
    d_start = np.hypot(*(g - np.asarray(start, dtype=np.float64)).T)
    for k in np.flatnonzero(d_start <= radius + start_reach):
        where = "on the start cell" if d_start[k] < 0.5 else f"{d_start[k]:.2f} from the start"
        problems.append(f"goal {k} {goals[k]} of {name!r} lies {where} {tuple(start)}: solved at reset")
    for other in PAIRED_FAMILIES[name]:
        _, other_goals = transfer_family(other, layout, start)
        o = np.asarray(other_goals, dtype=np.float64)
        for k in range(len(g)):
            d = np.hypot(*(o - g[k]).T)
            j = int(np.argmin(d))
            if d[j] < radius:
                where = "on the same cell as" if d[j] == 0 else f"{d[j]:.2f} (< success radius {radius:g}) from"
                problems.append(f"goal {k} {goals[k]} of {name!r} lies {where} goal {j} {other_goals[j]} of {other!r}")
    return problems
