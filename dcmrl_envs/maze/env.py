"""The DCMRL maze task families: a point mass in a 2-D maze, the goal hidden from the agent.

Physics are Gymnasium-Robotics' PointMaze (the D4RL maze2d point mass): the MJCF model is built by
:class:`gymnasium_robotics.envs.maze.maze_v4.Maze` and loaded through its ``PointEnv``; a step
clips the ball's velocity to +-5, applies the clipped 2-D force and calls ``mj_step`` once, exactly
as ``PointEnv.step`` does (a test checks the two trajectories are identical).

Everything the agent sees and does is in the *task frame* of the paper's task files:
``(x, y) = (row, column)`` of the layout grid, one unit per cell. The action is the force along
those two axes, in ``[-1, 1]^2``.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from os import path
from typing import Any, Optional, SupportsFloat

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from dcmrl_envs.maze import families as fam
from dcmrl_envs.maze.layout import (
    PAPER_LAYOUT_SEED,
    PAPER_LAYOUT_SIZE,
    LayoutLike,
    cell_of,
    is_free,
    paper_layout,
    parse_layout,
    sample_layout,
)
from dcmrl_envs.tasks import MazeTask, TaskFamilyMixin
from dcmrl_envs.validation import check_flag, check_number

REWARD_TYPES = ("sparse", "dense", "distance")
#: the most pixels per maze cell in a rendered frame (a 22 x 22 maze at 256 px is a 5632-pixel square)
MAX_CELL_PX = 256
MAX_SPEED = 5.0  # PointEnv clips each velocity component to +-5 before every step
OBS_SPEED_BOUND = 10.0  # bound of the velocity entries of the observation space
START_NOISE = 0.1  # U(-0.1, 0.1) on each start coordinate
VELOCITY_NOISE = 0.1  # N(0, 0.1) on each start velocity component

_WALL_RGB = np.array([179, 128, 77], dtype=np.uint8)
_FREE_RGB = np.array([235, 235, 235], dtype=np.uint8)
_GOAL_RGB = np.array([220, 40, 40], dtype=np.uint8)
_AGENT_RGB = np.array([40, 90, 220], dtype=np.uint8)


def _build_point_env(layout: np.ndarray):
    """Build Gymnasium-Robotics' point-mass model on ``layout``; leave no temporary file behind."""
    import gymnasium_robotics.envs.maze.point as point_module
    from gymnasium_robotics.envs.maze.maze_v4 import Maze
    from gymnasium_robotics.envs.maze.point import PointEnv

    agent_xml = path.join(path.dirname(point_module.__file__), "../assets/point/point.xml")
    _, xml_path = Maze.make_maze(agent_xml, layout.tolist(), maze_size_scaling=1, maze_height=0.4)
    try:
        return PointEnv(xml_file=xml_path)
    finally:
        os.remove(xml_path)


class DCMRLMazeEnv(TaskFamilyMixin, gym.Env[np.ndarray, np.ndarray], EzPickle):
    """A family of point-mass maze tasks that differ only in their (hidden) goal.

    Observation: ``float32 (4,)`` = ``(x, y, vx, vy)`` in the task frame; with
    ``goal_observable=True``, ``(6,)`` with the goal appended.
    Action: ``float32 (2,)`` force along x (rows) and y (columns), clipped to ``[-1, 1]``.
    Reward: ``sparse`` gives 1.0 when the position after the step is within ``success_radius`` of
    the goal (and the episode terminates); ``dense`` gives ``exp(-distance)`` and ``distance`` gives
    ``-distance`` (the reward of PEARL's point-robot tasks), both terminating in the same way. The
    time limit (2000 steps for the registered ids) comes from ``gym.make``.

    Tasks: each reset draws one of :attr:`tasks` from the task generator :attr:`task_np_random`,
    which is separate from the physics' ``np_random`` (start noise) and reseeded by every
    ``reset(seed=s)``: from ``task_seed`` if given, else from ``s``. ``reset(seed=s)`` thus fixes the
    whole task sequence, as before; a fixed ``task_seed`` fixes it whatever the physics seed.
    ``env.unwrapped.set_task(k_or_task)`` pins a task for every later episode (vector-env autoresets
    included) until ``set_task(None)``; ``reset(options={"task_id": k})`` or ``{"task": MazeTask}``
    chooses the task of one episode. A :class:`MazeTask` of the family stands for its id; another
    one is accepted too (``info["task_id"]`` is then -1) if its start and goal are free cells and the
    goal is reachable from the start. See :class:`~dcmrl_envs.tasks.TaskFamilyMixin`.

    Args:
        family: a built-in family (``train``, ``train20``, ``train10``, ``target``, ``top-train``,
            ``top-target``, ``bottom-target``); ignored if ``goals`` is given.
        goals: custom goals ``[(row, col), ...]`` instead of a family; each must lie in a free cell.
        start: custom start ``(row, col)``; default the paper's ``(10, 10)``.
        reward_type: ``"sparse"`` (the paper's), ``"dense"`` (``exp(-d)``) or ``"distance"`` (``-d``).
        goal_observable: append the goal to the observation (oracle / multi-task use).
        success_radius: distance to the goal that counts as success (the paper's 1.0).
        layout: a custom layout (text of ``#``/``O`` rows or a 0/1 grid, border included).
        layout_size, layout_seed: sample a layout with :func:`~dcmrl_envs.maze.layout.sample_layout`
            instead (``20, 0`` is the paper's). On a layout other than the paper's, the family's start
            moves to the nearest free cell of the largest connected region and its goals keep their
            relative position and move to the nearest free cell reachable from the start (see
            :func:`~dcmrl_envs.maze.families.transfer_family`). If the family then degenerates (two of
            its goals, a goal and the start, or a goal and one of the other split's goals, closer than
            the success radius; :func:`~dcmrl_envs.maze.families.family_collisions`), construction
            raises a ``ValueError`` listing the collisions.
        allow_degenerate: build such a degenerate family anyway, with one
            :class:`~dcmrl_envs.maze.families.DegenerateFamilyWarning` that lists the collisions.
            Explicit ``goals=`` are taken as given (only walls and unreachable goals are refused).
        task_seed: seed of the task generator (``None``: seeded by ``reset(seed=...)``); see "Tasks".
        render_mode: ``None`` or ``"rgb_array"`` (a top-down picture of maze, agent and goal).
        render_cell_px: pixels per maze cell in rendered frames, 1 to :data:`MAX_CELL_PX`.

    Raises:
        ValueError: a bad argument, in one line naming it (``goal_observable must be True or False, got 'no'``,
            ``success_radius must be a finite number > 0, got inf``); an unknown keyword is Python's ``TypeError``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        family: str = "train",
        *,
        goals: Optional[Sequence[Sequence[float]]] = None,
        start: Optional[Sequence[float]] = None,
        reward_type: str = "sparse",
        goal_observable: bool = False,
        success_radius: Optional[float] = None,
        layout: Optional[LayoutLike] = None,
        layout_size: Optional[int] = None,
        layout_seed: Optional[int] = None,
        render_mode: Optional[str] = None,
        render_cell_px: int = 16,
        task_seed: Optional[int] = None,
        allow_degenerate: bool = False,
    ) -> None:
        EzPickle.__init__(
            self,
            family,
            goals=goals,
            start=start,
            reward_type=reward_type,
            goal_observable=goal_observable,
            success_radius=success_radius,
            layout=layout,
            layout_size=layout_size,
            layout_seed=layout_seed,
            render_mode=render_mode,
            render_cell_px=render_cell_px,
            task_seed=task_seed,
            allow_degenerate=allow_degenerate,
        )
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {', '.join(map(repr, REWARD_TYPES))}, got {reward_type!r}")
        goal_observable = check_flag("goal_observable", goal_observable)
        allow_degenerate = check_flag("allow_degenerate", allow_degenerate)
        if success_radius is not None:
            success_radius = check_number("success_radius", success_radius, low=0, low_open=True)
        render_cell_px = check_number("render_cell_px", render_cell_px, low=1, high=MAX_CELL_PX, integer=True)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.layout = self._make_layout(layout, layout_size, layout_seed)
        self.success_radius = float(fam.paper_success_radius() if success_radius is None else success_radius)
        if not self.success_radius > 0:
            raise ValueError(f"success_radius must be positive, got {success_radius!r}")
        self.reward_type = reward_type
        self.goal_observable = bool(goal_observable)
        self.render_mode = render_mode
        self.render_cell_px = int(render_cell_px)

        self.family = "custom" if goals is not None else family
        self._components = fam.components(self.layout)
        self.allow_degenerate = bool(allow_degenerate)
        self.tasks: tuple[MazeTask, ...]
        self.task: MazeTask
        self._init_task_family(self._make_tasks(family, goals, start), task_seed)

        self._point_env = _build_point_env(self.layout)
        self.model: mujoco.MjModel = self._point_env.model
        self.data: mujoco.MjData = self._point_env.data
        self._h, self._w = self.layout.shape
        # task frame (row, column) = (x_offset - centred y, centred x + y_offset)
        self._x_offset = self._h / 2 - 0.5
        self._y_offset = self._w / 2 - 0.5
        self._background: Optional[np.ndarray] = None

        # Velocities are clipped to +-5 before each step; one step of full force adds ~0.24 more.
        lo = np.array([-0.5, -0.5, -OBS_SPEED_BOUND, -OBS_SPEED_BOUND], dtype=np.float32)
        hi = np.array([self._h - 0.5, self._w - 0.5, OBS_SPEED_BOUND, OBS_SPEED_BOUND], dtype=np.float32)
        if self.goal_observable:
            lo, hi = np.concatenate([lo, lo[:2]]), np.concatenate([hi, hi[:2]])
        self.observation_space = spaces.Box(lo, hi, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    # ------------------------------------------------------------------ construction helpers
    @staticmethod
    def _make_layout(layout: Optional[LayoutLike], size: Optional[int], seed: Optional[int]) -> np.ndarray:
        if layout is not None and (size is not None or seed is not None):
            raise ValueError("give either layout= or layout_size=/layout_seed=, not both")
        if layout is not None:
            return parse_layout(layout)
        if size is None and seed is None:
            return paper_layout()
        return sample_layout(
            PAPER_LAYOUT_SIZE if size is None else size, PAPER_LAYOUT_SEED if seed is None else seed
        )

    def _check_point(self, point: Sequence[float], what: str) -> tuple[float, float]:
        try:
            x, y = (float(v) for v in point)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{what} must be a (row, column) pair of numbers, got {point!r}") from err
        h, w = self.layout.shape
        if not (0 <= x <= h - 1 and 0 <= y <= w - 1):
            raise ValueError(f"{what} {point!r} lies outside the maze (rows 0..{h - 1}, columns 0..{w - 1})")
        if not is_free(self.layout, (x, y)):
            raise ValueError(f"{what} {point!r} lies in a wall cell of the layout; choose a free ('O') cell")
        return x, y

    def _check_reachable(self, start: tuple[float, float], goal: tuple[float, float], what: str) -> None:
        labels = self._components
        if labels[cell_of(self.layout, start)] != labels[cell_of(self.layout, goal)]:
            raise ValueError(
                f"{what} {goal!r} lies in a free cell that cannot be reached from the start {start!r} "
                "(walled off); choose a cell connected to the start"
            )

    def _make_tasks(
        self, family: str, goals: Optional[Sequence[Sequence[float]]], start: Optional[Sequence[float]]
    ) -> tuple[MazeTask, ...]:
        start_point = None if start is None else self._check_point(start, "start")
        if goals is None:
            if family not in fam.FAMILY_KEYS:
                fam.family_goals(family)  # raises the unknown-family error
            start_point, goal_list = fam.transfer_family(family, self.layout, start_point)
            if start is not None or not fam.is_paper_layout(self.layout):
                self._check_collisions(family, start_point)
        else:
            if len(goals) == 0:
                raise ValueError("goals must list at least one (row, column) goal")
            goal_list = goals
            if start_point is None:
                start_point = fam.transfer_start(self.layout)
        start_point = self._check_point(start_point, "start")
        tasks = []
        for k, g in enumerate(goal_list):
            goal = self._check_point(g, f"goal {k}")
            self._check_reachable(start_point, goal, f"goal {k}")
            tasks.append(MazeTask(start=start_point, goal=goal))
        return tuple(tasks)

    def _check_collisions(self, family: str, start: tuple[float, float]) -> None:
        problems = fam.family_collisions(family, self.layout, start, self.success_radius)
        if not problems:
            return
        shown = problems[:12] + ([f"... and {len(problems) - 12} more"] if len(problems) > 12 else [])
        listing = "\n  ".join(shown)
        head = f"maze family {family!r} degenerates on this layout ({len(problems)} collision(s)):\n  {listing}"
        if not self.allow_degenerate:
            raise ValueError(
                f"{head}\nUse a larger layout, another layout_seed, or goals=...; "
                "or pass allow_degenerate=True to build it anyway (with a warning)"
            )
        warnings.warn(head, fam.DegenerateFamilyWarning, stacklevel=3)

    def _resolve_task_object(self, task: Any, what: str) -> tuple[int, MazeTask]:
        if not isinstance(task, MazeTask):
            also = " or a task id (int)" if what == "set_task" else ""
            raise ValueError(f"{what} must be a MazeTask(start, goal){also}, got {task!r}")
        if task in self.tasks:
            return self.tasks.index(task), self.tasks[self.tasks.index(task)]
        start, goal = self._check_point(task.start, "start"), self._check_point(task.goal, "goal")
        self._check_reachable(start, goal, "goal")
        return -1, MazeTask(start=start, goal=goal)

    # ------------------------------------------------------------------ Gymnasium API
    def _task_xy(self) -> tuple[float, float]:
        """The ball's position in the task frame (row, column), from the centred frame (x right, y up)."""
        qpos = self.data.qpos
        return self._x_offset - float(qpos[1]), float(qpos[0]) + self._y_offset

    def _obs_at(self, x: float, y: float) -> np.ndarray:
        qvel = self.data.qvel
        if self.goal_observable:
            gx, gy = self.task.goal
            return np.array([x, y, -qvel[1], qvel[0], gx, gy], dtype=np.float32)
        return np.array([x, y, -qvel[1], qvel[0]], dtype=np.float32)

    def _obs(self) -> np.ndarray:
        return self._obs_at(*self._task_xy())

    def _distance(self) -> float:
        x, y = self._task_xy()
        gx, gy = self.task.goal
        return math.hypot(x - gx, y - gy)

    def _info(self, success: bool) -> dict[str, Any]:
        return {"task_id": self.task_id, "success": success, "is_success": success}

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: of the pinned task (:meth:`set_task`), else of one drawn from :attr:`task_np_random`.

        Options:
            task_id: run this task of the family instead, for this episode.
            task: run this :class:`MazeTask` instead, for this episode: a task of the family stands
                for its id; another one (used by the dataset generator) must have free, connected
                start and goal cells, and ``info["task_id"]`` is then -1.
        """
        super().reset(seed=seed)
        self.task_id, self.task = self._select_task(seed, options)
        rng = self.np_random
        sx, sy = self.task.start
        x, y = sx + rng.uniform(-START_NOISE, START_NOISE), sy + rng.uniform(-START_NOISE, START_NOISE)
        vx, vy = rng.normal(0.0, VELOCITY_NOISE, size=2)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = (y + 0.5 - self._w / 2, self._h / 2 - 0.5 - x)
        self.data.qvel[:] = (vy, -vx)
        mujoco.mj_forward(self.model, self.data)
        return self._obs(), self._info(self._distance() <= self.success_radius)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        # Plain-float arithmetic on 2-vectors: numpy's per-call overhead would cost more than the physics.
        try:
            a0, a1 = action
            a0, a1 = float(a0), float(a1)
        except (TypeError, ValueError):
            raise ValueError(f"action must be 2 finite numbers (force along rows, columns), got {action!r}") from None
        if not (math.isfinite(a0) and math.isfinite(a1)):
            raise ValueError(f"action must be 2 finite numbers (force along rows, columns), got {action!r}")
        data = self.data
        qvel = data.qvel
        for k in (0, 1):  # PointEnv clips the velocity to +-5 before each step
            v = qvel[k]
            if v > MAX_SPEED:
                qvel[k] = MAX_SPEED
            elif v < -MAX_SPEED:
                qvel[k] = -MAX_SPEED
        # task-frame force (rows, columns) -> centred-frame actuators (x right, y up)
        ctrl = data.ctrl
        ctrl[0] = min(max(a1, -1.0), 1.0)
        ctrl[1] = -min(max(a0, -1.0), 1.0)
        mujoco.mj_step(self.model, data)
        x, y = self._task_xy()
        gx, gy = self.task.goal
        dist = math.hypot(x - gx, y - gy)
        success = dist <= self.success_radius
        if self.reward_type == "sparse":
            reward = 1.0 if success else 0.0
        elif self.reward_type == "dense":
            reward = math.exp(-dist)
        else:
            reward = -dist
        return self._obs_at(x, y), reward, success, False, self._info(success)

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        """The constructor's arguments (EzPickle) plus the episode: physics state, task, pin and both generators,
        so a copy pickled mid-episode steps on exactly as the original would."""
        state = EzPickle.__getstate__(self)
        state["_episode"] = {
            "qpos": self.data.qpos.copy(), "qvel": self.data.qvel.copy(), "time": float(self.data.time),
            "task_id": self.task_id, "task": self.task, "pinned": self._pinned, "task_rng": self._task_rng,
            "np_random": self._np_random, "np_random_seed": self._np_random_seed,
        }  # fmt: skip
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        episode = state.pop("_episode", None)
        EzPickle.__setstate__(self, state)
        if episode is None:
            return
        self.data.qpos[:], self.data.qvel[:], self.data.time = episode["qpos"], episode["qvel"], episode["time"]
        mujoco.mj_forward(self.model, self.data)
        self.task_id, self.task, self._pinned, self._task_rng = episode["task_id"], episode["task"], episode["pinned"], episode["task_rng"]
        self._np_random, self._np_random_seed = episode["np_random"], episode["np_random_seed"]

    # ------------------------------------------------------------------ rendering
    def render(self) -> Optional[np.ndarray]:
        """A top-down ``uint8 (H*px, W*px, 3)`` picture: walls, the goal's success disc, the agent.

        The task frame's x (row) runs to the right and y (column) up, as in the paper's figures and
        in :mod:`dcmrl_envs.maze.plot`. Drawn with numpy, so it works without an OpenGL context.
        """
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        px = self.render_cell_px
        if self._background is None:
            picture = self.layout.T[::-1]  # image row 0 = the largest y, image column = x
            cells = np.where(picture[..., None] == 1, _WALL_RGB, _FREE_RGB).astype(np.uint8)
            self._background = np.repeat(np.repeat(cells, px, axis=0), px, axis=1)
        frame = self._background.copy()
        obs = self._obs()
        self._disc(frame, self.task.goal, self.success_radius, _GOAL_RGB, alpha=0.35)
        self._disc(frame, self.task.goal, 0.15, _GOAL_RGB, alpha=1.0)
        self._disc(frame, (obs[0], obs[1]), 0.3, _AGENT_RGB, alpha=1.0)
        return frame

    def _disc(self, frame: np.ndarray, centre: Sequence[float], radius: float, rgb: np.ndarray, alpha: float) -> None:
        px = self.render_cell_px
        ys = self._w - 0.5 - (np.arange(frame.shape[0]) + 0.5) / px  # image rows, top = largest y
        xs = (np.arange(frame.shape[1]) + 0.5) / px - 0.5  # image columns
        mask = (xs[None, :] - centre[0]) ** 2 + (ys[:, None] - centre[1]) ** 2 <= radius**2
        frame[mask] = (alpha * rgb + (1 - alpha) * frame[mask]).astype(np.uint8)

    def close(self) -> None:
        if getattr(self, "_point_env", None) is not None:
            self._point_env.close()
            self._point_env = None
        super().close()
