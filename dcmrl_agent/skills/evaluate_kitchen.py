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

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.common.checkpoint import atomic_write_bytes
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.pretrained import run_dir_label
from dcmrl_agent.skills.evaluate import (
    default_steps,
    episode_seeds,
    load_skills_for,
    prior_latents,
    result_paths,
    run_label,
    save_png,
    uniform_actions,
)
from dcmrl_agent.skills.model import SkillModel
from dcmrl_agent.skills.skill_env import SkillEnv, TorchSkillPolicy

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


def _run_episodes(env: gym.Env, seeds: list[int], act: Callable[[np.ndarray], np.ndarray]) -> list[list[str]]:
    """Each episode's completed subtasks (any order), ``act(obs) -> action`` choosing every step."""
    out = []
    for reset_seed in seeds:
        obs, info = env.reset(seed=reset_seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(act(obs))
            done = terminated or truncated
        out.append(list(info.get("episode_task_completions", ())))
    return out


def rollout_prior_skills(
    model: SkillModel, env_id: str, episodes: int, steps: int, seed: int, latent_bound: float = 4.0, device: str | torch.device = "cpu"
) -> list[list[str]]:
    """Episodes driven by skills ``z ~ p(z | s)`` (latents from a ``torch.Generator`` seeded with ``seed``)."""
    dev = torch.device(device)
    cfg = model.config
    env = SkillEnv(make_kitchen_env(env_id, steps), TorchSkillPolicy(model, dev), cfg.latent_dim, cfg.horizon, latent_bound)
    try:
        return _run_episodes(env, episode_seeds(seed, episodes), prior_latents(model, dev, torch.Generator().manual_seed(seed)))
    finally:
        env.close()


def rollout_random(env_id: str, episodes: int, steps: int, seed: int) -> list[list[str]]:
    """Episodes of uniform random actions in the env's action box (``numpy`` generator from ``seed``)."""
    env = make_kitchen_env(env_id, steps)
    try:
        return _run_episodes(env, episode_seeds(seed, episodes), uniform_actions(env.action_space, seed))
    finally:
        env.close()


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
    fig.tight_layout()
    return save_png(fig, path)


@dataclass(frozen=True)
class KitchenSkillEvaluation:
    """What :func:`evaluate_kitchen_skills` returns (also written to ``subtasks.json``)."""

    prior_skills: SubtaskStats
    random: SubtaskStats
    json_path: str
    png_path: str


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

    json_path, png_path = result_paths(out_dir, (JSON_NAME, PNG_NAME), episodes, steps, overwrite)
    out_dir = os.fspath(out_dir)
    steps = steps or default_steps(env_id)
    dev = resolve_device(device)
    probe = make_kitchen_env(env_id, steps)
    try:
        model, cfg = load_skills_for(skills_dir, "kitchen", "subtask completion", probe, env_id, dev)
    finally:
        probe.close()

    subtasks = tuple(KITCHEN_SUBTASKS)
    prior = subtask_stats(rollout_prior_skills(model, env_id, episodes, steps, seed, latent_bound, dev), subtasks, steps)
    random = subtask_stats(rollout_random(env_id, episodes, steps, seed), subtasks, steps)
    os.makedirs(out_dir, exist_ok=True)
    plot_subtasks(
        {"prior skills": prior, "random actions": random},
        f"{env_id}: skills {run_label(skills_dir)}, {episodes} episodes x {steps} steps, seed {seed}",
        png_path,
    )
    result = {
        "skills": run_dir_label(skills_dir),
        "env": env_id,
        "episodes": episodes,
        "steps": steps,
        "seed": seed,
        "horizon": cfg.horizon,
        "latent_bound": latent_bound,
        "prior_skills": asdict(prior),
        "random": asdict(random),
    }
    atomic_write_bytes(json_path, (json.dumps(result, indent=2) + "\n").encode())
    return KitchenSkillEvaluation(prior, random, json_path, png_path)
