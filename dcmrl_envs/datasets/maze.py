"""The task-agnostic maze dataset: planner-driven point-mass episodes between random cells (D4RL maze2d style).

Each episode picks a random start and goal among the free cells that are connected to the paper's
start (with in-cell noise), plans the shortest grid path with BFS, and drives the point mass along
it with the PD waypoint controller of :mod:`dcmrl_envs.maze.planner` plus Gaussian action noise.
It ends at the goal (within ``goal_radius``) or at ``max_episode_steps``; episodes shorter than
``min_episode_steps`` are dropped. No goal lies within ``exclusion_radius`` of a goal of the
excluded families (by default the target family): the tasks' success radius plus ``goal_radius``,
since an episode ends anywhere within ``goal_radius`` of its goal, so no episode ends inside a
target task's success disc and the data holds no demonstration of a target task. Rewards are all zero: the data carries neither reward nor task labels.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from dcmrl_envs.datasets.common import Episode, check_episode_arrays, episode_rng, generate_dataset
from dcmrl_envs.datasets.workers import GenerationSummary, collect_episodes
from dcmrl_envs.maze.env import DCMRLMazeEnv
from dcmrl_envs.maze.families import family_goals, family_names, paper_start, paper_success_radius
from dcmrl_envs.maze.layout import cell_of, free_cells, is_free
from dcmrl_envs.maze.planner import WaypointController, bfs_distances
from dcmrl_envs.registration import MAZE_IDS
from dcmrl_envs.tasks import MazeTask

DEFAULT_DATASET_ID = "dcmrl/maze-planner-v0"
GENERATOR_NAME = "dcmrl-maze-planner"
BALL_RADIUS = 0.1  # the point mass' collision sphere

DESCRIPTION = (
    "Task-agnostic point-mass maze trajectories on the DCMRL paper's 20x20 maze (Gymnasium-Robotics "
    "PointMaze physics). Each episode drives the point mass from a random start to a random goal cell "
    "along the BFS shortest path with a PD waypoint controller and Gaussian action noise. Observations "
    "are the env's float32 (x, y, vx, vy) in the task files' (row, column) frame; actions the 2-D force. "
    "Rewards are all zeros: the data has no reward and no task labels. Episode metadata ('start', "
    "'goal', 'reached') is for analysis only. Every episode ends truncated, never terminated: the recovered "
    "task env terminates only at a task goal, and an episode's own goal is none. No goal lies within the success radius of a goal of the "
    "excluded families (metadata 'dcmrl' -> 'excluded_families'), and no episode ends inside one's success radius; "
    "paths may pass through such a disc on their way (the guarantee covers goals and episode ends, not paths)."
)


@dataclass(frozen=True)
class MazeDatasetConfig:
    """Settings of the maze dataset generator (all of them are stored in the dataset's metadata).

    Exactly one of ``episodes`` and ``steps`` sets the size.
    """

    episodes: Optional[int] = None  #: number of episodes to keep
    steps: Optional[int] = None  #: keep episodes until at least this many steps
    seed: int = 0  #: episode i draws from np.random.default_rng([seed, i])
    action_noise: float = 0.5  #: std of the Gaussian noise added to the controller's action
    max_episode_steps: int = 1000  #: time limit of an episode (truncation)
    min_episode_steps: int = 20  #: shorter episodes are dropped
    goal_radius: float = 0.5  #: an episode ends when the point mass is this close to its goal
    cell_noise: float = 0.3  #: start and goal are uniform within +-cell_noise of a cell centre
    exclude_families: tuple[str, ...] = ("target",)  #: no goal near a goal of these families
    #: "near": within this distance; ``None`` = the tasks' success radius (1.0) plus ``goal_radius``,
    #: so that an episode, which ends anywhere within ``goal_radius`` of its goal, never ends inside
    #: a target task's success disc (with 1.0 alone, 8 of 150 episodes did)
    exclusion_radius: Optional[float] = None
    p_gain: float = 10.0  #: controller gain on the position error (D4RL's)
    d_gain: float = -1.0  #: controller gain on the velocity (D4RL's)
    env_id: str = "DCMRLMaze-train-v0"  #: the env recorded in the dataset (recover_environment)
    eval_env_id: str = "DCMRLMaze-target-v0"  #: the evaluation env recorded in the dataset

    def __post_init__(self) -> None:
        if (self.episodes is None) == (self.steps is None):
            raise ValueError("give exactly one of episodes and steps")
        for name in ("episodes", "steps"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value <= 0):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0 <= self.action_noise <= 2:
            raise ValueError(f"action_noise must be in [0, 2], got {self.action_noise}")
        if self.min_episode_steps < 1 or self.max_episode_steps <= self.min_episode_steps:
            raise ValueError(
                f"need 1 <= min_episode_steps < max_episode_steps, got {self.min_episode_steps}, {self.max_episode_steps}"
            )
        if not 0 < self.goal_radius <= 2:
            raise ValueError(f"goal_radius must be in (0, 2], got {self.goal_radius}")
        if not 0 <= self.cell_noise <= 0.5 - BALL_RADIUS:
            raise ValueError(f"cell_noise must be in [0, {0.5 - BALL_RADIUS}], got {self.cell_noise}")
        if self.exclusion_radius is None:
            object.__setattr__(self, "exclusion_radius", paper_success_radius() + self.goal_radius)
        elif self.exclusion_radius < 0:
            raise ValueError(f"exclusion_radius must be >= 0, got {self.exclusion_radius}")
        unknown = [f for f in self.exclude_families if f not in family_names()]
        if unknown:
            raise ValueError(f"unknown family(ies) to exclude {unknown}; known: {', '.join(family_names())}")
        object.__setattr__(self, "exclude_families", tuple(self.exclude_families))
        for name in ("env_id", "eval_env_id"):
            if getattr(self, name) not in MAZE_IDS:
                raise ValueError(f"{name} must be a maze env id ({', '.join(MAZE_IDS)}), got {getattr(self, name)!r}")


#: named sizes; ``quick`` is what the agent's quick preset trains on
PRESETS: dict[str, dict[str, Any]] = {
    "smoke": {"steps": 3_000},
    "quick": {"steps": 200_000},
    "paper": {"steps": 1_000_000},
}


def excluded_goals(cfg: MazeDatasetConfig) -> np.ndarray:
    """``(n, 2)`` goals that no dataset goal may come near."""
    goals = [g for name in cfg.exclude_families for g in family_goals(name)]
    return np.asarray(goals, dtype=np.float64).reshape(-1, 2)


@dataclass
class _WorkerState:
    env: DCMRLMazeEnv
    cells: np.ndarray
    excluded: np.ndarray
    controllers: dict[tuple[int, int], WaypointController]


def _build_state(cfg: MazeDatasetConfig) -> _WorkerState:
    env = DCMRLMazeEnv(family=MAZE_IDS[cfg.env_id], success_radius=cfg.goal_radius)
    reachable = np.isfinite(bfs_distances(env.layout, [int(v) for v in paper_start()]))
    cells = np.asarray([c for c in free_cells(env.layout) if reachable[tuple(c)]], dtype=np.float64)
    return _WorkerState(env=env, cells=cells, excluded=excluded_goals(cfg), controllers={})


def _sample_point(rng: np.random.Generator, cells: np.ndarray, noise: float) -> np.ndarray:
    return cells[rng.integers(len(cells))] + rng.uniform(-noise, noise, size=2)


def make_maze_episode(cfg: MazeDatasetConfig, state: _WorkerState, index: int) -> Optional[Episode]:
    """Episode ``index`` of the dataset ``cfg``, or ``None`` if it is shorter than ``min_episode_steps``."""
    rng = episode_rng(cfg.seed, index)
    start = _sample_point(rng, state.cells, cfg.cell_noise)
    while True:  # a goal away from the excluded goals and from the start
        goal = _sample_point(rng, state.cells, cfg.cell_noise)
        far = len(state.excluded) == 0 or np.min(np.linalg.norm(state.excluded - goal, axis=1)) > cfg.exclusion_radius
        if far and np.linalg.norm(goal - start) > 2 * cfg.goal_radius:
            break
    noise = rng.normal(0.0, cfg.action_noise, size=(cfg.max_episode_steps, 2))
    env = state.env
    obs, info = env.reset(seed=int(rng.integers(2**31)), options={"task": MazeTask(tuple(start), tuple(goal))})
    goal_cell = cell_of(env.layout, goal)
    ctrl = state.controllers.get(goal_cell)
    if ctrl is None:
        ctrl = state.controllers[goal_cell] = WaypointController(env.layout, goal, cfg.p_gain, cfg.d_gain)
    ctrl.goal = (float(goal[0]), float(goal[1]))  # same cell, same plan: only the final target moves

    observations = [obs]
    actions = np.empty((cfg.max_episode_steps, 2), dtype=np.float32)
    reached = bool(info["success"])
    t = 0
    # plain floats in the loop (numpy's per-call overhead would rival the physics); the action row is
    # written first and handed to the env, so the stored float32 action is exactly the one applied
    noise_rows = noise.tolist()
    x, y, vx, vy = obs.tolist()
    while t < cfg.max_episode_steps and not reached:
        ax, ay = ctrl.act(x, y, vx, vy)
        nx, ny = noise_rows[t]
        row = actions[t]
        row[0] = min(max(ax + nx, -1.0), 1.0)
        row[1] = min(max(ay + ny, -1.0), 1.0)
        obs, _, reached, _, _ = env.step(row)
        t += 1
        observations.append(obs)
        x, y, vx, vy = obs.tolist()
    if t < cfg.min_episode_steps:
        return None
    # the task env that recover_environment() returns terminates only at a task goal, which the
    # planner's own goal is not: every episode ends truncated ('reached' in the metadata says more)
    terminations = np.zeros(t, dtype=bool)
    truncations = np.zeros(t, dtype=bool)
    truncations[-1] = True
    return Episode(
        observations=np.stack(observations),
        actions=actions[:t].copy(),
        terminations=terminations,
        truncations=truncations,
        metadata={"start": start, "goal": goal, "reached": reached, "generator_index": index},
    )


def generate_maze_episodes(
    cfg: MazeDatasetConfig, workers: int = 1, progress: bool = True
) -> tuple[list[Episode], GenerationSummary]:
    """Generate the episodes of ``cfg`` (identical for any ``workers``), with a progress bar."""
    return collect_episodes(
        functools.partial(_build_state, cfg),
        functools.partial(make_maze_episode, cfg),
        episodes=cfg.episodes,
        steps=cfg.steps,
        workers=workers,
        success_key="reached",
        desc="maze dataset",
        progress=progress,
    )


def generate_maze_dataset(
    cfg: MazeDatasetConfig,
    dataset_id: str = DEFAULT_DATASET_ID,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> tuple[Path, GenerationSummary]:
    """Generate and write the maze dataset; returns its folder and a summary.

    Raises:
        FileExistsError: ``dataset_id`` exists and ``overwrite`` is False (checked before generating).
    """
    return generate_dataset(
        cfg,
        dataset_id,
        generate_maze_episodes,
        lambda episodes: {
            "excluded_families": list(cfg.exclude_families),
            "excluded_goals": excluded_goals(cfg).tolist(),
            "exclusion_radius": cfg.exclusion_radius,
        },
        workers=workers,
        overwrite=overwrite,
        progress=progress,
        description=DESCRIPTION,
        algorithm_name="BFS grid planner + PD waypoint controller + Gaussian action noise",
        code_permalink="dcmrl_envs/datasets/maze.py (dcmrl package)",
        generator=GENERATOR_NAME,
        domain="maze",
    )


# ---------------------------------------------------------------------------------------------- checks
def check_maze_dataset(dataset: Any, min_success_rate: float = 0.8, max_step: float = 0.1) -> list[str]:
    """Problems found in a maze dataset (an empty list means it passed).

    Checks: shapes and dtypes; actions within [-1, 1]; no position jump larger than ``max_step``
    inside an episode (the physics move at most ~0.053 per step); no position inside a wall (the
    ball's centre stays out of every wall cell); zero rewards; the planner episodes' success rate;
    no goal near an excluded goal; every episode ends truncated, not terminated (the recovered env
    terminates only at a task goal); an episode marked ``reached`` ends at its recorded goal.
    """
    problems: list[str] = []
    meta = dataset.storage.metadata.get("dcmrl", {})
    excluded = np.asarray(meta.get("excluded_goals", []), dtype=np.float64).reshape(-1, 2)
    radius = float(meta.get("exclusion_radius", paper_success_radius()))
    goal_radius = float(meta.get("config", {}).get("goal_radius", 0.5))
    env = dataset.recover_environment()
    layout = env.unwrapped.layout
    env.close()
    ep_meta = list(dataset.storage.get_episode_metadata(dataset.episode_indices))
    reached = []
    for episode, m in zip(dataset.iterate_episodes(), ep_meta):
        name = f"episode {episode.id}"
        found, usable = check_episode_arrays(episode, 4, 2)
        problems += found
        if not usable:
            continue
        obs = episode.observations
        jumps = np.linalg.norm(np.diff(obs[:, :2], axis=0), axis=1)
        if jumps.max() > max_step:
            k = int(jumps.argmax())
            problems.append(f"{name}: position jumps by {jumps[k]:.3f} at step {k} (more than {max_step})")
        inside = [k for k, p in enumerate(obs[:, :2]) if not is_free(layout, p)]
        if inside:
            problems.append(f"{name}: position {obs[inside[0], :2].tolist()} at step {inside[0]} is inside a wall")
        goal = np.asarray(m.get("goal", [np.nan, np.nan]), dtype=np.float64)
        if not np.isfinite(goal).all():
            problems.append(f"{name}: no goal recorded in the episode metadata")
            continue
        if len(excluded) and np.min(np.linalg.norm(excluded - goal, axis=1)) <= radius:
            problems.append(f"{name}: its goal {goal.tolist()} lies within {radius} of an excluded goal")
        success = paper_success_radius()
        if len(excluded) and np.min(np.linalg.norm(excluded - obs[-1, :2], axis=1)) < success:
            problems.append(
                f"{name}: ends {np.min(np.linalg.norm(excluded - obs[-1, :2], axis=1)):.3f} from an excluded goal, "
                f"inside its success radius {success}: a solved target task"
            )
        if episode.terminations.any() or not episode.truncations[-1]:
            problems.append(f"{name}: terminations / truncations do not end it truncated (the recovered env has no terminal state there)")
        hit = bool(m.get("reached", False))
        if hit and np.linalg.norm(obs[-1, :2] - goal) > goal_radius + 1e-4:
            problems.append(f"{name}: marked reached but ends {np.linalg.norm(obs[-1, :2] - goal):.3f} away from its goal")
        reached.append(hit)
    if reached and np.mean(reached) < min_success_rate:
        problems.append(f"success rate {np.mean(reached):.2f} of the planner episodes is below {min_success_rate}")
    return problems


def target_visits(dataset: Any) -> tuple[int, int, int]:
    """``(ended, passed, episodes)``: episodes that end, and that pass, within the success radius of
    an excluded (target) goal. Passing through is normal in a maze's corridors; ending there is a
    solved target task (:func:`check_maze_dataset` reports it as a problem)."""
    meta = dataset.storage.metadata.get("dcmrl", {})
    excluded = np.asarray(meta.get("excluded_goals", []), dtype=np.float64).reshape(-1, 2)
    radius = paper_success_radius()
    ended = passed = n = 0
    for episode in dataset.iterate_episodes():
        n += 1
        if len(excluded) == 0:
            continue
        pos = np.asarray(episode.observations)[:, None, :2]
        dist = np.linalg.norm(pos - excluded[None], axis=-1).min(axis=1)
        ended += int(dist[-1] < radius)
        passed += int((dist < radius).any())
    return ended, passed, n


# ---------------------------------------------------------------------------------------------- picture
def plot_maze_dataset(dataset: Any, out: Path, trajectories: int = 30, seed: int = 0) -> Path:
    """Coverage heat map (visits per cell, log scale) beside a sample of trajectories; saves a PNG."""
    from dcmrl_envs.maze.plot import draw_goals, draw_layout, pyplot, save_figure

    plt = pyplot()
    env = dataset.recover_environment()
    layout = env.unwrapped.layout
    env.close()
    h, w = layout.shape
    counts = np.zeros((h, w))
    episodes = list(dataset.iterate_episodes())
    for ep in episodes:
        cells = np.floor(ep.observations[:, :2] + 0.5).astype(int)
        np.add.at(counts, (cells[:, 0], cells[:, 1]), 1)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 5.4))
    draw_layout(ax1, layout)
    shown = np.where(layout == 0, counts, np.nan)
    im = ax1.imshow(
        np.log10(1 + shown.T), origin="lower", extent=(-0.5, h - 0.5, -0.5, w - 0.5), cmap="viridis", interpolation="nearest"
    )
    fig.colorbar(im, ax=ax1, fraction=0.046, label="log10(1 + visits)")
    visited = int(((counts > 0) & (layout == 0)).sum())
    ax1.set_title(f"coverage: {visited}/{int((layout == 0).sum())} free cells visited")
    draw_layout(ax2, layout)
    rng = np.random.default_rng(seed)
    for k in rng.choice(len(episodes), size=min(trajectories, len(episodes)), replace=False):
        p = episodes[k].observations[:, :2]
        ax2.plot(p[:, 0], p[:, 1], lw=0.8, alpha=0.8)
        ax2.plot(p[0, 0], p[0, 1], "o", ms=3, color="black")
    excluded = dataset.storage.metadata.get("dcmrl", {}).get("excluded_goals", [])
    if excluded:
        draw_goals(ax2, excluded, "tab:red", "excluded goals")
        ax2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, frameon=False)
    ax2.set_title(f"{min(trajectories, len(episodes))} of {len(episodes)} episodes")
    fig.suptitle(dataset.spec.dataset_id)
    return save_figure(fig, out)
