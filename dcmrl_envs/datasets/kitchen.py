"""The task-agnostic kitchen dataset: scripted-expert episodes of random subtask orderings.

The human teleoperation data of earlier work cannot be had, so each episode runs the scripted
expert of :mod:`dcmrl_envs.kitchen.expert` through a random ordering of 4 of the 7 subtasks
(never one of the 10 target orderings), with Gaussian action noise and the expert's randomised
start posture, waypoints, speed and grasp holds. An episode ends when all four subtasks are
credited in order, when the expert's scripts are over, or at ``max_episode_steps``; every episode
ends truncated, never terminated (the task env that ``recover_environment()`` returns terminates
only when *its* task's ordering is done, which the data does not know). Rewards are all zero; each episode's metadata records its ordering and the subtasks
actually completed.
"""

from __future__ import annotations

import functools
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dcmrl_envs.datasets.common import Episode, check_episode_arrays, episode_rng, generate_dataset
from dcmrl_envs.datasets.workers import GenerationSummary, collect_episodes
from dcmrl_envs.tasks import KITCHEN_SUBTASKS

DEFAULT_DATASET_ID = "dcmrl/kitchen-scripted-v0"
GENERATOR_NAME = "dcmrl-kitchen-scripted"
OBS_DIM, ACTION_DIM = 59, 9
TASK_LIMIT = 280  #: the kitchen tasks' time limit (steps); the data should finish four subtasks within it

DESCRIPTION = (
    "Task-agnostic Franka-kitchen trajectories (Gymnasium-Robotics FrankaKitchen-v1 physics) from a "
    "closed-loop scripted expert. Each episode performs a random ordering of 4 of the 7 subtasks, never "
    "one of the 10 DCMRL target orderings, with Gaussian action noise and randomised start posture, "
    "waypoints and speed. Observations are the env's float32 59-dim state; actions the 9-dim joint "
    "velocities. Rewards are all zeros: no reward and no task labels. Episode metadata: 'ordering' and "
    "'completed' (JSON lists of subtask names), 'ordering_ids' (indices into the 7 subtasks), "
    "'n_completed', 'all_done'."
)


@dataclass(frozen=True)
class KitchenDatasetConfig:
    """Settings of the kitchen dataset generator (stored in the dataset's metadata)."""

    episodes: int = 600  #: number of episodes (the size of the human dataset the paper used)
    seed: int = 0  #: episode i draws from np.random.default_rng([seed, i])
    action_noise: float = 0.1  #: std of the Gaussian noise on the expert's action
    max_episode_steps: int = 300  #: time limit of an episode (the tasks' 280 steps plus a small margin)
    randomize: bool = True  #: the expert's start-pose / waypoint / speed randomisation
    env_id: str = "DCMRLKitchen-train-v0"  #: the env recorded in the dataset (recover_environment)
    eval_env_id: str = "DCMRLKitchen-target-v0"  #: the evaluation env recorded in the dataset

    def __post_init__(self) -> None:
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes <= 0:
            raise ValueError(f"episodes must be a positive integer, got {self.episodes!r}")
        if not 0 <= self.action_noise <= 1:
            raise ValueError(f"action_noise must be in [0, 1], got {self.action_noise}")
        if self.max_episode_steps < 10:
            raise ValueError(f"max_episode_steps must be at least 10, got {self.max_episode_steps}")


def dataset_orderings() -> tuple[tuple[str, ...], ...]:
    """Every ordering of 4 distinct subtasks except the 10 target orderings (830 of 840)."""
    from dcmrl_envs.kitchen.families import family_tasks

    target = {t.subtasks for t in family_tasks("target")}
    return tuple(p for p in itertools.permutations(KITCHEN_SUBTASKS, 4) if p not in target)


def _build_env() -> Any:
    from dcmrl_envs.kitchen.env import DCMRLKitchenEnv

    return DCMRLKitchenEnv(tasks=[list(o) for o in dataset_orderings()])


def start_episode(seed: int, env: Any, index: int) -> tuple[np.random.Generator, np.ndarray, dict[str, Any]]:
    """Reset ``env`` as episode ``index`` of a dataset with ``seed`` starts: ``(rng, obs, info)``.

    ``rng`` continues where the reset left it (the expert draws from it next). A replay of a
    recorded episode calls this to restart it from its own first state.
    """
    rng = episode_rng(seed, index)
    task_id = int(rng.integers(len(env.tasks)))
    obs, info = env.reset(seed=int(rng.integers(2**31)), options={"task_id": task_id})
    return rng, obs, info


def make_kitchen_episode(cfg: KitchenDatasetConfig, env: Any, index: int) -> Episode:
    """Episode ``index`` of the dataset ``cfg``, run on ``env`` (whose tasks are :func:`dataset_orderings`)."""
    from dcmrl_envs.kitchen.expert import ExpertConfig, KitchenExpert

    rng, obs, info = start_episode(cfg.seed, env, index)
    ordering = env.task.subtasks
    config = ExpertConfig() if cfg.randomize else ExpertConfig.deterministic()
    expert = KitchenExpert(env, ordering, rng, noise=cfg.action_noise, config=config)
    observations = np.empty((cfg.max_episode_steps + 1, OBS_DIM), dtype=np.float32)
    actions = np.empty((cfg.max_episode_steps, ACTION_DIM), dtype=np.float32)
    observations[0] = obs
    terminated = False
    t = 0
    while t < cfg.max_episode_steps and not terminated and not expert.done:
        action = expert(obs)
        obs, _, terminated, _, info = env.step(action)
        actions[t] = action
        t += 1
        observations[t] = obs
    terminations = np.zeros(t, dtype=bool)
    truncations = np.zeros(t, dtype=bool)
    truncations[-1] = True  # see the module docstring; 'all_done' in the metadata says whether all four were
    completed = list(info["completed"])
    return Episode(
        observations=observations[: t + 1].copy(),
        actions=actions[:t].copy(),
        terminations=terminations,
        truncations=truncations,
        metadata={
            "ordering": json.dumps(list(ordering)),
            "ordering_ids": np.asarray([KITCHEN_SUBTASKS.index(s) for s in ordering], dtype=np.int64),
            "completed": json.dumps(completed),
            "any_order_completed": json.dumps(list(info["episode_task_completions"])),
            "n_completed": len(completed),
            "all_done": bool(terminated),
            "generator_index": index,
        },
    )


def generate_kitchen_episodes(
    cfg: KitchenDatasetConfig, workers: int = 1, progress: bool = True
) -> tuple[list[Episode], GenerationSummary]:
    """Generate the episodes of ``cfg`` (identical for any ``workers``), with a progress bar."""
    return collect_episodes(
        _build_env,
        functools.partial(make_kitchen_episode, cfg),
        episodes=cfg.episodes,
        workers=workers,
        success_key="all_done",
        desc="kitchen dataset",
        progress=progress,
    )


def generate_kitchen_dataset(
    cfg: KitchenDatasetConfig,
    dataset_id: str = DEFAULT_DATASET_ID,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> tuple[Path, GenerationSummary]:
    """Generate and write the kitchen dataset; returns its folder and a summary.

    Raises:
        FileExistsError: ``dataset_id`` exists and ``overwrite`` is False (checked before generating).
    """
    return generate_dataset(
        cfg,
        dataset_id,
        generate_kitchen_episodes,
        _kitchen_metadata,
        workers=workers,
        overwrite=overwrite,
        progress=progress,
        description=DESCRIPTION,
        algorithm_name="scripted closed-loop expert (operational-space control) + Gaussian action noise",
        code_permalink="dcmrl_envs/datasets/kitchen.py (dcmrl package)",
        generator=GENERATOR_NAME,
        domain="kitchen",
    )


def _kitchen_metadata(episodes: list[Episode]) -> dict[str, Any]:
    """The kitchen dataset's own metadata: its subtasks, the excluded orderings, how often each subtask comes where."""
    counts = np.zeros((len(KITCHEN_SUBTASKS), 4), dtype=int)
    for ep in episodes:
        for position, sid in enumerate(ep.metadata["ordering_ids"]):
            counts[sid, position] += 1
    return {
        "subtasks": list(KITCHEN_SUBTASKS),
        "excluded_orderings": "the 10 orderings of DCMRLKitchen-target-v0",
        "mean_subtasks_completed": float(np.mean([ep.metadata["n_completed"] for ep in episodes])),
        "ordering_position_counts": counts.tolist(),
    }


# ---------------------------------------------------------------------------------------------- checks
def kitchen_dataset_stats(dataset: Any) -> dict[str, Any]:
    """Episode counts of a kitchen dataset: all four credited, and all four within :data:`TASK_LIMIT` steps."""
    ep_meta = list(dataset.storage.get_episode_metadata(dataset.episode_indices))
    n = len(ep_meta)
    lengths = [len(ep) for ep in dataset.iterate_episodes()]
    all_four = [int(m["n_completed"]) == 4 for m in ep_meta]
    within = [a and t <= TASK_LIMIT for a, t in zip(all_four, lengths)]
    return {
        "episodes": n,
        "all_four": int(sum(all_four)),
        "all_four_within_limit": int(sum(within)),
        "task_limit": TASK_LIMIT,
        "fraction_all_four": float(np.mean(all_four)) if n else 0.0,
        "fraction_within_limit": float(np.mean(within)) if n else 0.0,
        "mean_length": float(np.mean(lengths)) if n else 0.0,
    }


def format_kitchen_stats(stats: dict[str, Any]) -> str:
    """One line for ``dcmrl-datasets check``."""
    return (
        f"all four subtasks within {stats['task_limit']} steps: {stats['all_four_within_limit']}/{stats['episodes']} "
        f"({stats['fraction_within_limit']:.0%}); all four at all: {stats['all_four']}/{stats['episodes']} "
        f"({stats['fraction_all_four']:.0%}); mean length {stats['mean_length']:.0f} steps"
    )


def check_kitchen_dataset(dataset: Any, min_success_rate: float = 0.8, max_joint_step: float = 0.5) -> list[str]:
    """Problems found in a kitchen dataset (an empty list means it passed).

    Checks: shapes and dtypes; finite values; actions within [-1, 1]; no robot joint jumping more than
    ``max_joint_step`` rad in one step (commands are at most 0.16 rad/step); zero rewards; each
    ordering is 4 distinct known subtasks and not a target ordering; the completed subtasks are a
    prefix of the ordering; every episode ends truncated, not terminated; the share of episodes that complete all
    four, and the share that complete all four within the tasks' 280 steps (:data:`TASK_LIMIT`), both
    at least ``min_success_rate``.
    """
    from dcmrl_envs.kitchen.families import family_tasks

    target = {t.subtasks for t in family_tasks("target")}
    problems: list[str] = []
    done = []
    within = []
    ep_meta = list(dataset.storage.get_episode_metadata(dataset.episode_indices))
    for episode, m in zip(dataset.iterate_episodes(), ep_meta):
        name = f"episode {episode.id}"
        found, usable = check_episode_arrays(episode, OBS_DIM, ACTION_DIM)
        problems += found
        if not usable:
            continue
        obs, t = episode.observations, len(episode)
        jumps = np.abs(np.diff(obs[:, :7], axis=0)).max(axis=1) if t else np.zeros(1)
        if jumps.max() > max_joint_step:
            k = int(jumps.argmax())
            problems.append(f"{name}: a robot joint jumps by {jumps[k]:.3f} rad at step {k}")
        try:
            ordering = tuple(json.loads(m["ordering"]))
            completed = tuple(json.loads(m["completed"]))
        except (KeyError, TypeError, ValueError):
            problems.append(f"{name}: no readable 'ordering'/'completed' in the episode metadata")
            continue
        if len(ordering) != 4 or len(set(ordering)) != 4 or not set(ordering) <= set(KITCHEN_SUBTASKS):
            problems.append(f"{name}: ordering {list(ordering)} is not 4 distinct known subtasks")
        if ordering in target:
            problems.append(f"{name}: ordering {list(ordering)} is a target ordering")
        if completed != ordering[: len(completed)]:
            problems.append(f"{name}: completed {list(completed)} is not a prefix of its ordering {list(ordering)}")
        if episode.terminations.any() or not episode.truncations[-1]:
            problems.append(f"{name}: terminations / truncations do not end it truncated (the recovered env has no terminal state there)")
        done.append(len(completed) == 4)
        within.append(len(completed) == 4 and t <= TASK_LIMIT)
    if done and np.mean(done) < min_success_rate:
        problems.append(f"all-four success rate {np.mean(done):.2f} is below {min_success_rate}")
    if within and np.mean(within) < min_success_rate:
        problems.append(
            f"all four within {TASK_LIMIT} steps in {np.mean(within):.2f} of the episodes, below {min_success_rate}"
        )
    return problems


# ---------------------------------------------------------------------------------------------- picture
def plot_kitchen_dataset(dataset: Any, out: Path) -> Path:
    """Subtask frequency by position in the ordering, and completion rate by subtask; saves a PNG."""
    from dcmrl_envs.maze.plot import pyplot, save_figure

    plt = pyplot()
    n = len(KITCHEN_SUBTASKS)
    counts = np.zeros((n, 4))
    attempted = np.zeros(n)
    completed = np.zeros(n)
    n_done = []
    for m in dataset.storage.get_episode_metadata(dataset.episode_indices):
        ordering, done = json.loads(m["ordering"]), json.loads(m["completed"])
        n_done.append(len(done))
        for position, s in enumerate(ordering):
            counts[KITCHEN_SUBTASKS.index(s), position] += 1
            attempted[KITCHEN_SUBTASKS.index(s)] += 1
        for s in done:
            completed[KITCHEN_SUBTASKS.index(s)] += 1
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.6), gridspec_kw={"width_ratios": [1.1, 1.2, 0.8]})
    im = ax1.imshow(counts, cmap="Blues", aspect="auto")
    for i in range(n):
        for j in range(4):
            ax1.text(j, i, int(counts[i, j]), ha="center", va="center", fontsize=8)
    ax1.set_xticks(range(4), [f"{k + 1}." for k in range(4)])
    ax1.set_yticks(range(n), KITCHEN_SUBTASKS)
    ax1.set_xlabel("position in the ordering")
    ax1.set_title("how often each subtask comes where")
    fig.colorbar(im, ax=ax1, fraction=0.046)
    rate = np.divide(completed, attempted, out=np.zeros(n), where=attempted > 0)
    ax2.barh(range(n), rate, color="tab:green")
    ax2.set_yticks(range(n), KITCHEN_SUBTASKS)
    ax2.set_xlim(0, 1)
    ax2.invert_yaxis()
    ax2.set_xlabel("credited in order / attempted")
    ax2.set_title("completion rate by subtask")
    ax3.hist(n_done, bins=np.arange(-0.5, 5.5, 1.0), color="tab:purple", rwidth=0.8)
    ax3.set_xlabel("subtasks completed in order")
    ax3.set_ylabel("episodes")
    ax3.set_title(f"{len(n_done)} episodes")
    fig.suptitle(dataset.spec.dataset_id)
    return save_figure(fig, out)
