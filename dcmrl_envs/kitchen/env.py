"""The DCMRL kitchen task families: the Franka kitchen with subtasks credited only in a given order.

Physics, action, observation noise and reset are Gymnasium-Robotics' ``FrankaKitchen-v1``
(:class:`gymnasium_robotics.envs.franka_kitchen.kitchen_env.KitchenEnv`): this env holds one
``KitchenEnv`` and calls its ``step`` and ``reset``. On top it adds the paper's ordered credit (SiMPL):
a task is an ordering of distinct subtasks; a step rewards +1 for each subtask that is complete
*while every earlier subtask of the task has been credited* (so several can count in one step), and
the episode terminates when the last one is credited. Completion is checked on the true simulator
state with FrankaKitchen's own rule, ``||qpos[idx] - goal|| < BONUS_THRESH`` (0.3); once credited,
a subtask stays credited.

The observation is FrankaKitchen's flat 59-dim state (robot qpos 9, robot qvel 9, object qpos 21,
object qvel 20, with its small observation noise) as ``float32``; neither the goal nor the task id
is part of it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, Optional, SupportsFloat

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
    KitchenEnv,
)

from dcmrl_envs.kitchen.families import family_names, family_tasks
from dcmrl_envs.tasks import KITCHEN_SUBTASKS, KitchenTask, TaskFamilyMixin
from dcmrl_envs.validation import check_flag, check_number

OBS_DIM = 59
ACTION_DIM = 9

if set(OBS_ELEMENT_INDICES) != set(KITCHEN_SUBTASKS):  # pragma: no cover - guards a Gymnasium-Robotics change
    raise ImportError(
        f"FrankaKitchen's subtasks {sorted(OBS_ELEMENT_INDICES)} differ from dcmrl's {sorted(KITCHEN_SUBTASKS)}"
    )

#: subtask -> (qpos indices, goal) of FrankaKitchen's completion rule
SUBTASK_QPOS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    name: (np.asarray(OBS_ELEMENT_INDICES[name]), np.asarray(OBS_ELEMENT_GOALS[name], dtype=np.float64))
    for name in KITCHEN_SUBTASKS
}


def subtask_distance(qpos: np.ndarray, name: str) -> float:
    """FrankaKitchen's distance of subtask ``name`` to its goal on the (true) state ``qpos``."""
    idx, goal = SUBTASK_QPOS[name]
    diff = qpos[idx] - goal
    return float(np.sqrt(np.dot(diff, diff)))


def subtask_complete(qpos: np.ndarray, name: str) -> bool:
    """Whether subtask ``name`` counts as complete on ``qpos`` (distance below ``BONUS_THRESH``)."""
    return subtask_distance(qpos, name) < BONUS_THRESH


#: margin added to every joint range in the observation bounds (MuJoCo's limits are soft, plus noise)
_QPOS_MARGIN = 0.5
#: bound on every velocity in the observation, far beyond what the simulation produces
_QVEL_BOUND = 1e3
#: bound on the kettle's free-joint position (metres; the kitchen spans about 2 m) and quaternion
_KETTLE_POS_BOUND = 10.0
_QUAT_BOUND = 1.5


def _observation_bounds(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Finite observation bounds: joint ranges widened by a margin, generous velocity bounds.

    The observation is ``(qpos[:9], qvel[:9], qpos[9:], qvel[9:])`` of FrankaKitchen's model.
    """
    qlow = np.empty(model.nq)
    qhigh = np.empty(model.nq)
    for j in range(model.njnt):
        adr = model.jnt_qposadr[j]
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            qlow[adr : adr + 3], qhigh[adr : adr + 3] = -_KETTLE_POS_BOUND, _KETTLE_POS_BOUND
            qlow[adr + 3 : adr + 7], qhigh[adr + 3 : adr + 7] = -_QUAT_BOUND, _QUAT_BOUND
        else:
            lo, hi = model.jnt_range[j]
            qlow[adr], qhigh[adr] = lo - _QPOS_MARGIN, hi + _QPOS_MARGIN
    vbound = np.full(model.nv, _QVEL_BOUND)
    low = np.concatenate([qlow[:9], -vbound[:9], qlow[9:], -vbound[9:]])
    high = np.concatenate([qhigh[:9], vbound[:9], qhigh[9:], vbound[9:]])
    assert low.shape == (OBS_DIM,)
    return low.astype(np.float32), high.astype(np.float32)


#: the largest rendered frame side in pixels
MAX_FRAME_PX = 4096

class DCMRLKitchenEnv(TaskFamilyMixin, gym.Env[np.ndarray, np.ndarray], EzPickle):
    """A family of Franka-kitchen tasks that differ only in the (hidden) order of their subtasks.

    Observation: ``float32 (59,)``, FrankaKitchen's state (see the module docstring); with
    ``goal_observable=True``, ``(59 + 7 L,)``: the task's ordering appended as one one-hot over the 7
    subtasks per position (``L`` = the longest task of the family, 4; shorter tasks padded with zeros).
    Action: ``float32 (9,)`` in ``[-1, 1]``: 7 arm joint velocities and 2 finger velocities, scaled
    by 2 rad/s by FrankaKitchen (which turns them into position-servo targets).
    Reward: the number of subtasks credited in this step (ordered credit, at most one per subtask
    and episode); ``reward_type="dense"`` adds ``-distance`` of the next uncredited subtask's
    elements from their goal (``||qpos[idx] - goal||``, FrankaKitchen's own measure; 0 once all are
    credited), as the maze's ``"distance"`` reward. Terminates when all of the task's subtasks are credited; the time limit (280 steps
    for the registered ids) comes from ``gym.make``.

    ``info``: ``task_id``; ``completed``, the subtasks credited so far, in order; ``success`` and
    ``is_success``, whether all are; ``episode_task_completions``, FrankaKitchen's own list of the
    subtasks completed in *any* order this episode (a copy).

    Tasks: each reset draws one of :attr:`tasks` from the task generator :attr:`task_np_random`,
    separate from the physics' ``np_random`` (FrankaKitchen's observation noise) and reseeded by every
    ``reset(seed=s)``: from ``task_seed`` if given, else from ``s``. ``env.unwrapped.set_task(k_or_task)``
    pins a task of the family (an id or a :class:`~dcmrl_envs.tasks.KitchenTask` in :attr:`tasks`)
    for every later episode, vector-env autoresets included, until ``set_task(None)``;
    ``reset(options={"task_id": k})`` or ``{"task": KitchenTask(...)}`` chooses the task of one
    episode. A task outside the family is refused (build the env with ``tasks=[...]`` instead).

    Args:
        family: a built-in family, ``"train"`` (23 orderings) or ``"target"`` (10); ignored if
            ``tasks`` is given.
        tasks: custom tasks instead of a family, each a sequence of distinct subtask names from
            :data:`dcmrl_envs.tasks.KITCHEN_SUBTASKS` (or a :class:`~dcmrl_envs.tasks.KitchenTask`).
        render_mode: ``None`` or ``"rgb_array"`` (MuJoCo's offscreen renderer). Without a display and
            with ``MUJOCO_GL`` unset, this sets ``MUJOCO_GL=egl`` (offscreen rendering).
        width, height: size of rendered frames in pixels, 1 to :data:`MAX_FRAME_PX`.
        robot_noise_ratio, object_noise_ratio: FrankaKitchen's observation-noise scales (its defaults), finite, in [0, 1].
        task_seed: seed of the task generator (``None``: seeded by ``reset(seed=...)``); see "Tasks".
        goal_observable: append the task's ordering to the observation (oracle / multi-task use).
        reward_type: ``"sparse"`` (default, the papers') or ``"dense"`` (see "Reward").
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        family: str = "train",
        *,
        tasks: Optional[Sequence[Sequence[str]]] = None,
        render_mode: Optional[str] = None,
        width: int = 480,
        height: int = 480,
        robot_noise_ratio: float = 0.01,
        object_noise_ratio: float = 0.0005,
        task_seed: Optional[int] = None,
        goal_observable: bool = False,
        reward_type: str = "sparse",
    ) -> None:
        EzPickle.__init__(
            self,
            family,
            tasks=tasks,
            render_mode=render_mode,
            width=width,
            height=height,
            robot_noise_ratio=robot_noise_ratio,
            object_noise_ratio=object_noise_ratio,
            task_seed=task_seed,
            goal_observable=goal_observable,
            reward_type=reward_type,
        )
        goal_observable = check_flag("goal_observable", goal_observable)
        width = check_number("width", width, low=1, high=MAX_FRAME_PX, integer=True)
        height = check_number("height", height, low=1, high=MAX_FRAME_PX, integer=True)
        robot_noise_ratio = check_number("robot_noise_ratio", robot_noise_ratio, low=0, high=1)
        object_noise_ratio = check_number("object_noise_ratio", object_noise_ratio, low=0, high=1)
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        self.goal_observable, self.reward_type = bool(goal_observable), reward_type
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if render_mode is not None and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
            # no display: MuJoCo's default (GLFW) cannot open a window, EGL renders offscreen
            os.environ["MUJOCO_GL"] = "egl"
        if tasks is None:
            if family not in family_names():
                raise ValueError(f"unknown kitchen family {family!r}; known families: {', '.join(family_names())}")
            self.family = family
            task_list = family_tasks(family)
        else:
            if isinstance(tasks, (str, KitchenTask)) or len(tasks) == 0:
                raise ValueError("tasks must be a non-empty list of tasks, each a list of subtask names")
            self.family = "custom"
            task_list = tuple(t if isinstance(t, KitchenTask) else KitchenTask(tuple(t)) for t in tasks)
        self.tasks: tuple[KitchenTask, ...]
        self.task: KitchenTask
        self._init_task_family(task_list, task_seed)
        self.render_mode = render_mode

        self._kitchen = KitchenEnv(
            tasks_to_complete=list(KITCHEN_SUBTASKS),
            terminate_on_tasks_completed=False,
            remove_task_when_completed=True,
            object_noise_ratio=object_noise_ratio,
            robot_noise_ratio=robot_noise_ratio,
            render_mode=render_mode,
            width=int(width),
            height=int(height),
        )
        self.model: mujoco.MjModel = self._kitchen.model
        self.data: mujoco.MjData = self._kitchen.data
        #: seconds of simulated time per env step (0.08)
        self.dt: float = float(self._kitchen.robot_env.dt)
        self._n_credited = 0
        self._subtask_checks: tuple[tuple[np.ndarray, np.ndarray], ...] = ()

        low, high = _observation_bounds(self.model)
        self._positions = max(len(t.subtasks) for t in self.tasks)
        if self.goal_observable:
            extra = self._positions * len(KITCHEN_SUBTASKS)
            low, high = np.concatenate([low, np.zeros(extra, np.float32)]), np.concatenate([high, np.ones(extra, np.float32)])
        self._goal_code = np.zeros(0, np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)

    @property
    def kitchen(self) -> KitchenEnv:
        """The underlying Gymnasium-Robotics ``KitchenEnv`` (its robot is ``kitchen.robot_env``)."""
        return self._kitchen

    @property
    def completed(self) -> tuple[str, ...]:
        """The subtasks of the current task credited so far, in order."""
        return self.task.subtasks[: self._n_credited]

    def _resolve_task_object(self, task: Any, what: str) -> tuple[int, KitchenTask]:
        if not isinstance(task, KitchenTask):
            also = " or a task id (int)" if what == "set_task" else ""
            raise ValueError(f"{what} must be a KitchenTask(subtasks){also}, got {task!r}")
        if task not in self.tasks:
            raise ValueError(
                f"{what}: {list(task.subtasks)} is not a task of this env's family {self.family!r} "
                f"({len(self.tasks)} tasks, see env.unwrapped.tasks); build the env with tasks=[...] to run it"
            )
        return self.tasks.index(task), task

    # ------------------------------------------------------------------ Gymnasium API
    def _info(self, any_order: Sequence[str]) -> dict[str, Any]:
        success = self._n_credited == len(self.task.subtasks)
        return {
            "task_id": self.task_id,
            "completed": self.task.subtasks[: self._n_credited],
            "success": success,
            "is_success": success,
            "episode_task_completions": tuple(any_order),
        }

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: of the pinned task (:meth:`set_task`), else of one drawn from :attr:`task_np_random`.

        Options:
            task_id: run this task of the family instead, for this episode.
            task: run this :class:`~dcmrl_envs.tasks.KitchenTask` of the family instead, for this episode.
        """
        super().reset(seed=seed)
        self.task_id, self.task = self._select_task(seed, options)
        self._subtask_checks = tuple(SUBTASK_QPOS[name] for name in self.task.subtasks)
        self._n_credited = 0
        self._stepped = False
        if self.goal_observable:
            code = np.zeros((self._positions, len(KITCHEN_SUBTASKS)), np.float32)
            for k, name in enumerate(self.task.subtasks):
                code[k, KITCHEN_SUBTASKS.index(name)] = 1.0
            self._goal_code = code.reshape(-1)
        # one random stream: the inner env's observation noise is seeded from this env's np_random
        inner_seed = int(self.np_random.integers(2**31 - 1))
        obs, inner_info = self._kitchen.reset(seed=inner_seed)
        return self._observation(obs), self._info(inner_info["episode_task_completions"])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,) or not np.isfinite(a).all():
            raise ValueError(f"action must be {ACTION_DIM} finite numbers in [-1, 1], got {action!r}")
        obs, _, _, _, inner_info = self._kitchen.step(a)
        self._stepped = True
        qpos = self.data.qpos
        checks = self._subtask_checks
        reward = 0.0
        while self._n_credited < len(checks):
            idx, goal = checks[self._n_credited]
            diff = qpos[idx] - goal
            if np.dot(diff, diff) >= BONUS_THRESH * BONUS_THRESH:
                break
            self._n_credited += 1
            reward += 1.0
        terminated = self._n_credited == len(checks)
        if self.reward_type == "dense" and not terminated:
            idx, goal = checks[self._n_credited]
            reward -= float(np.linalg.norm(qpos[idx] - goal))
        return (
            self._observation(obs),
            reward,
            terminated,
            False,
            self._info(inner_info["episode_task_completions"]),
        )

    def _observation(self, obs: dict[str, Any]) -> np.ndarray:
        state = obs["observation"].astype(np.float32)
        return np.concatenate([state, self._goal_code]) if self.goal_observable else state

    def __getstate__(self) -> dict[str, Any]:
        """The constructor's arguments (EzPickle): a copy is a fresh env. Refused mid-episode, where the copy
        would silently restart the physics (the robot's and the objects' state is not carried over)."""
        if getattr(self, "_stepped", False):
            import pickle

            raise pickle.PicklingError(
                "a DCMRLKitchen env cannot be pickled mid-episode (its physics state would be lost); pickle it before "
                "the first step after reset(), or pickle what makes it (gym.make's id and keyword arguments)"
            )
        return EzPickle.__getstate__(self)

    def render(self) -> Optional[np.ndarray]:
        """A ``uint8 (height, width, 3)`` frame from FrankaKitchen's default camera."""
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        return self._kitchen.render()

    def close(self) -> None:
        if getattr(self, "_kitchen", None) is not None:
            self._kitchen.close()
            self._kitchen = None
        super().close()
