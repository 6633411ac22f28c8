"""A shortest-path planner on the maze grid and a PD waypoint controller that follows it.

The planner computes breadth-first-search distances to the goal cell over 4-connected free cells
(every move costs one cell). The controller looks up, from the cell the point mass is in, the
neighbouring cell that is closest to the goal and steers toward its centre with a PD law, so it
re-plans for free when noise pushes it into another cell (like D4RL's Q-iteration controller).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from dcmrl_envs.maze.layout import cell_of

_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


def _check_cell(layout: np.ndarray, cell: Sequence[int], what: str) -> tuple[int, int]:
    r, c = int(cell[0]), int(cell[1])
    h, w = layout.shape
    if not (0 <= r < h and 0 <= c < w):
        raise ValueError(f"{what} cell {tuple(cell)} is outside the {h}x{w} layout")
    if layout[r, c]:
        raise ValueError(f"{what} cell {tuple(cell)} is a wall")
    return r, c


def bfs_distances(layout: np.ndarray, goal_cell: Sequence[int]) -> np.ndarray:
    """Grid distance (in cells) from every cell to ``goal_cell``; ``inf`` for walls and unreachable cells."""
    layout = np.asarray(layout)
    gr, gc = _check_cell(layout, goal_cell, "goal")
    h, w = layout.shape
    dist = np.full((h, w), np.inf)
    dist[gr, gc] = 0.0
    queue = deque([(gr, gc)])
    while queue:
        r, c = queue.popleft()
        d = dist[r, c] + 1.0
        for dr, dc in _MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and not layout[nr, nc] and dist[nr, nc] == np.inf:
                dist[nr, nc] = d
                queue.append((nr, nc))
    return dist


def next_cells(layout: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """For each free cell, the neighbouring cell one step closer to the goal (the goal maps to itself).

    Returns an int array ``(H, W, 2)``; unreachable cells and walls map to ``(-1, -1)``.
    """
    h, w = dist.shape
    nxt = np.full((h, w, 2), -1, dtype=np.int64)
    for r in range(h):
        for c in range(w):
            if not np.isfinite(dist[r, c]):
                continue
            if dist[r, c] == 0:
                nxt[r, c] = (r, c)
                continue
            best = min(
                ((dist[r + dr, c + dc], (r + dr, c + dc)) for dr, dc in _MOVES if 0 <= r + dr < h and 0 <= c + dc < w),
                key=lambda t: t[0],
            )
            nxt[r, c] = best[1]
    return nxt


def shortest_path(layout: np.ndarray, start_cell: Sequence[int], goal_cell: Sequence[int]) -> list[tuple[int, int]]:
    """A shortest 4-connected path of cells from ``start_cell`` to ``goal_cell`` (both included).

    Raises:
        ValueError: a cell is a wall or outside the layout, or the goal cannot be reached.
    """
    layout = np.asarray(layout)
    start = _check_cell(layout, start_cell, "start")
    dist = bfs_distances(layout, goal_cell)
    if not np.isfinite(dist[start]):
        raise ValueError(f"goal cell {tuple(goal_cell)} cannot be reached from start cell {tuple(start_cell)}")
    nxt = next_cells(layout, dist)
    path = [start]
    while dist[path[-1]] > 0:
        r, c = nxt[path[-1]]
        path.append((int(r), int(c)))
    return path


class WaypointController:
    """PD controller that drives the point mass along the grid's shortest path to ``goal``.

    ``action = clip(p_gain * (waypoint - position) + d_gain * velocity, -1, 1)`` in the task frame,
    where the waypoint is the centre of the next cell on the path, or the goal itself once the point
    mass is in the goal's cell.

    Args:
        layout: the maze layout (1 wall, 0 free, border included).
        goal: the goal point ``(row, col)`` in the task frame.
        p_gain: proportional gain on the position error.
        d_gain: gain on the velocity (negative damps).
    """

    def __init__(self, layout: np.ndarray, goal: Sequence[float], p_gain: float = 10.0, d_gain: float = -1.0) -> None:
        self.layout = np.asarray(layout)
        self.goal = (float(goal[0]), float(goal[1]))
        self.goal_cell = cell_of(self.layout, self.goal)
        self.dist = bfs_distances(self.layout, self.goal_cell)
        self._next = next_cells(self.layout, self.dist).tolist()  # python lists: fast per-step lookups
        self.p_gain = float(p_gain)
        self.d_gain = float(d_gain)

    def waypoint(self, x: float, y: float) -> tuple[float, float]:
        """The point to steer toward from position ``(x, y)``."""
        r, c = math.floor(x + 0.5), math.floor(y + 0.5)
        if (r, c) == self.goal_cell:
            return self.goal
        nr, nc = self._next[r][c]
        if nr < 0:  # in a wall (touching it) or cut off from the goal: head for this cell's centre
            return float(r), float(c)
        return float(nr), float(nc)

    def act(self, x: float, y: float, vx: float, vy: float) -> tuple[float, float]:
        """The action for position ``(x, y)`` and velocity ``(vx, vy)``, as plain floats in ``[-1, 1]``."""
        wx, wy = self.waypoint(x, y)
        ax = self.p_gain * (wx - x) + self.d_gain * vx
        ay = self.p_gain * (wy - y) + self.d_gain * vy
        return min(max(ax, -1.0), 1.0), min(max(ay, -1.0), 1.0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x, y, vx, vy = (float(v) for v in obs[:4])
        return np.array(self.act(x, y, vx, vy), dtype=np.float32)
