"""Evidence that pre-trained kitchen skills are real: the subtasks prior-driven skills complete vs random actions.

:func:`evaluate_kitchen_skills` is the kitchen's counterpart of the maze coverage check
(:mod:`dcmrl_agent.skills.evaluate`). It rolls out ``episodes`` episodes of ``steps`` low-level steps in a
kitchen env, twice from the same starts (episode ``i`` of both sets resets the env with the same
seed):

* **prior skills**: at every high-level step a latent ``z ~ p(z | s)`` is drawn from the learned
  skill prior and run for ``horizon`` low-level steps by the closed-loop skill policy, through
  :class:`~dcmrl_agent.skills.skill_env.SkillEnv`;
* **random**: uniform random actions in ``[-1, 1]^9``, one per low-level step.

For each of the seven subtasks it counts the episodes in which FrankaKitchen reports the subtask
completed, in *any* order (``info["episode_task_completions"]``): the skills, pre-trained on
task-agnostic demonstrations, know no task order, so this is what they can be asked for. A
meta-learner can only earn reward with subtasks the skills reach; a skill set that completes none
explains a flat learning curve. Results go to ``subtasks.json``; ``subtasks.png`` compares the two
sets subtask by subtask.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.skills.evaluate import (
    SkillEvaluation,
    prior_skill_episodes,
    random_episodes,
    run_label,
    save_png,
    start_evaluation,
    write_evaluation,
)
from dcmrl_agent.skills.model import SkillModel

JSON_NAME = "subtasks.json"
PNG_NAME = "subtasks.png"


@dataclass(frozen=True)
class SubtaskStats:
    """Which subtasks a set of episodes completed (in any order)."""

    #: per subtask, the fraction of episodes that completed it
    per_subtask: dict[str, float]
    #: mean and standard deviation over episodes of the number of distinct subtasks completed
    mean_completed: float
    std_completed: float
    #: fraction of episodes that completed at least one subtask
    any_rate: float
    #: each episode's completed subtasks, in the order they were completed
    per_episode: list[list[str]]
    #: low-level steps per episode (the time limit; an episode ends earlier only when its task's
    #: four subtasks are all credited in order)
    steps: int


def subtask_stats(completions: list[list[str]], subtasks: tuple[str, ...], steps: int) -> SubtaskStats:
    """Summarise each episode's completed subtasks (``completions[i]``, names from ``subtasks``)."""
    unknown = sorted({s for c in completions for s in c} - set(subtasks))
    if unknown:
        raise ValueError(f"unknown subtasks {unknown}; known: {', '.join(subtasks)}")
    n = max(len(completions), 1)
    counts = np.array([len(set(c)) for c in completions], dtype=np.float64)
    return SubtaskStats(
        per_subtask={s: sum(s in c for c in completions) / n for s in subtasks},
        mean_completed=float(counts.mean()) if len(counts) else 0.0,
        std_completed=float(counts.std()) if len(counts) else 0.0,
        any_rate=float((counts > 0).mean()) if len(counts) else 0.0,
        per_episode=[list(c) for c in completions],
        steps=int(steps),
    )


def make_kitchen_env(env_id: str, steps: int) -> gym.Env:
    """The kitchen env ``env_id`` with a ``steps`` time limit.

    Raises:
        ValueError: ``env_id`` is not a dcmrl kitchen env.
    """
    import dcmrl_envs  # noqa: F401  (registers the ids)
    from dcmrl_envs.kitchen.env import DCMRLKitchenEnv

    env = gym.make(env_id, max_episode_steps=steps)
    if not isinstance(env.unwrapped, DCMRLKitchenEnv):
        env.close()
        raise ValueError(f"{env_id!r} is not a dcmrl kitchen env (subtask completion needs one)")
    return env


def _completed(info: dict[str, Any]) -> list[str]:
    """An episode's completed subtasks (any order), from its last ``info``."""
    return list(info.get("episode_task_completions", ()))


def rollout_prior_skills(
    model: SkillModel, env_id: str, episodes: int, steps: int, seed: int, latent_bound: float = 4.0, device: str | torch.device = "cpu"
) -> list[list[str]]:
    """Episodes driven by skills ``z ~ p(z | s)`` (latents from a ``torch.Generator`` seeded with ``seed``)."""
    return prior_skill_episodes(model, make_kitchen_env(env_id, steps), episodes, seed, latent_bound, torch.device(device), _completed)


def rollout_random(env_id: str, episodes: int, steps: int, seed: int) -> list[list[str]]:
    """Episodes of uniform random actions in the env's action box (``numpy`` generator from ``seed``)."""
    return random_episodes(make_kitchen_env(env_id, steps), episodes, seed, _completed)


def plot_subtasks(sets: dict[str, SubtaskStats], title: str, path: str | os.PathLike[str]) -> str:
    """Grouped bars: per subtask, the fraction of episodes of each set that completed it; saves a PNG."""
    from dcmrl_envs.maze.plot import pyplot

    plt = pyplot()
    names = list(next(iter(sets.values())).per_subtask)
    x = np.arange(len(names))
    width = 0.8 / len(sets)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for k, (label, stats) in enumerate(sets.items()):
        ax.bar(
            x + (k - (len(sets) - 1) / 2) * width, [stats.per_subtask[s] for s in names], width,
            label=f"{label}: {stats.mean_completed:.2f} subtasks per episode, {stats.any_rate:.0%} with any",
        )  # fmt: skip
    ax.set_xticks(x, names, rotation=20)
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction of episodes that completed it")
    ax.set_title(title)
    ax.legend(loc="upper right")
    return save_png(fig, path)


#: what :func:`evaluate_kitchen_skills` returns (also written to ``subtasks.json``)
KitchenSkillEvaluation = SkillEvaluation[SubtaskStats]


def evaluate_kitchen_skills(
    skills_dir: str | os.PathLike[str],
    env_id: str,
    out_dir: str | os.PathLike[str],
    episodes: int = 20,
    seed: int = 0,
    steps: int = 0,
    latent_bound: float = 4.0,
    device: str | torch.device = "cpu",
    overwrite: bool = False,
) -> KitchenSkillEvaluation:
    """Roll out prior-driven skills and random actions in ``env_id``; write ``subtasks.json`` and ``subtasks.png``.

    Arguments as :func:`dcmrl_agent.skills.evaluate.evaluate_skills`, with kitchen skills and a kitchen env.

    Raises:
        FileExistsError: ``out_dir`` already holds results and ``overwrite`` is False.
        CheckpointError: ``skills_dir`` is not a skill run, its checkpoint is unusable, or its
            skills belong to another domain or do not fit the env's observations / actions.
        ValueError: bad ``episodes`` / ``steps``, or ``env_id`` is not a kitchen env.
    """
    from dcmrl_envs.tasks import KITCHEN_SUBTASKS

    start = start_evaluation(
        skills_dir, env_id, out_dir, (JSON_NAME, PNG_NAME), episodes, steps, overwrite, device, make_kitchen_env, "kitchen",
        "subtask completion",
    )  # fmt: skip
    steps, subtasks = start.steps, tuple(KITCHEN_SUBTASKS)
    prior = subtask_stats(rollout_prior_skills(start.model, env_id, episodes, steps, seed, latent_bound, start.device), subtasks, steps)
    random = subtask_stats(rollout_random(env_id, episodes, steps, seed), subtasks, steps)
    os.makedirs(out_dir, exist_ok=True)
    plot_subtasks(
        {"prior skills": prior, "random actions": random},
        f"{env_id}: skills {run_label(skills_dir)}, {episodes} episodes x {steps} steps, seed {seed}",
        start.png_path,
    )
    write_evaluation(start, skills_dir, env_id, episodes, seed, latent_bound, prior_skills=asdict(prior), random=asdict(random))
    return KitchenSkillEvaluation(prior, random, start.json_path, start.png_path)
