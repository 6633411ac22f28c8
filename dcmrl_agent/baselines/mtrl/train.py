"""MTRL: multi-task RL over the pre-trained skills, distilled Distral-style into one shared policy.

Trained on a family of meta-training tasks with the frozen skills pre-trained on the offline data
(SiMPL's MTRL baseline, after Distral, Teh et al. 2017):

* one high-level policy ``pi_k(z | s)`` per task and twin Q-functions ``Q_k(s, z)`` per task (all
  tasks' networks evaluated as one :class:`~dcmrl_agent.common.nets.EnsembleMLP`), trained by
  KL-regularised SAC whose regulariser is the **shared policy**: ``KL(pi_k || sg[pi_0])`` with a
  learnable coefficient steered toward ``target_kl`` (the skill prior's role in SPiRL);
* the shared policy ``pi_0(z | s)`` fitted to the task policies on their own states:
  ``mean_k E_{s ~ D_k} KL(sg[pi_k] || pi_0)`` (Distral's distillation, the likelihood of the task
  policies' skills under ``pi_0``);
* every policy starts as the skill prior (fitted to it by ``prior_fit_steps`` steps of
  ``KL(p || pi)`` on the states of the warm-up episodes, which the skill prior drives), so the
  offline data enter through the skills and their prior, and learning starts from the prior's skills.

The shared policy has SPiRL's actor architecture (a :class:`~dcmrl_agent.common.nets.GaussianMLP` of the
SPiRL preset's sizes), so the target-task stage is SPiRL's learner with its actor initialised from
it: :func:`finetune_mtrl` (``dcmrl adapt --meta MTRL_RUN ...``).

A run directory holds ``config.json`` (stage ``baseline-mtrl``), ``progress.csv`` (one row per
epoch; ``shared_success`` from an episode of the shared policy on every task every ``eval_every``
epochs) and ``checkpoint.pt``; ``resume=True`` continues exactly.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, Optional

import numpy as np
import torch

from dcmrl_agent.baselines.mtrl.config import STAGE, MTRLConfig
from dcmrl_agent.baselines.mtrl.losses import fit_to_prior, mtrl_losses
from dcmrl_agent.baselines.mtrl.model import MTRLAgent
from dcmrl_agent.common.collect import EpisodeResult, collect_episodes
from dcmrl_agent.common.config import (
    ConfigError,
    to_dict,
)
from dcmrl_agent.common.envs import check_skills_domain, domain_of_env, make_env
from dcmrl_agent.common.nets import (
    fast_adam_kwargs,
    kl_diag_gaussians,
    update_and_track,
)
from dcmrl_agent.common.run import EpochsResult, Run, end_epoch, skills_record, stop_epoch
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.rl.replay import ReplayBuffer

#: what a resumable MTRL checkpoint holds (besides the generators)
RESUME_KEYS = ("agent", "optimizer", "buffers", "epoch", "env_steps", "episodes", "updates", "last_eval")


# ------------------------------------------------------------------------------------ training loop
def progress_fields() -> list[str]:
    return [
        "epoch", "env_steps", "episodes", "updates", "task_return", "task_success", "shared_return", "shared_success",
        "loss/critic", "loss/actor", "loss/distill", "kl/task_to_shared", "kl/task_to_prior", "kl/shared_to_prior",
        "coef", "prior_coef", "q", "time_s",
    ]  # fmt: skip


class MTRLResult(EpochsResult):
    """What :func:`train_mtrl` returns."""


def mtrl_tasks(env_id: str, config: MTRLConfig) -> list[int]:
    """The task ids trained on: the first ``config.tasks`` of the env's family (all with 0)."""
    probe = make_env(env_id, config.max_episode_steps)
    n_family = len(probe.unwrapped.tasks)
    probe.close()
    return list(range(n_family if config.tasks <= 0 else min(config.tasks, n_family)))


def collect_tasks(
    envs: Sequence[Any], agent: MTRLAgent, skills: Any, task_ids: Sequence[int], who: str, per_task: int, run: Run
) -> tuple[list[int], list[EpisodeResult]]:
    """``per_task`` episodes per task in lockstep, driven by the ``"prior"``, the ``"task"`` or the ``"shared"``
    policies; returns each episode's task and the episodes."""
    config, dev = agent.config, next(agent.parameters()).device
    jobs = [k for _ in range(per_task) for k in task_ids]
    job_task = torch.as_tensor(jobs, device=dev)

    def high_policy(obs: torch.Tensor, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        if who == "prior":
            return skills.prior(obs)
        if who == "shared":
            return agent.shared(obs)
        mean, log_std = agent.task_dists(obs)  # (K, n, latent): row j uses its task's member
        rows = torch.arange(obs.shape[0], device=dev)
        k = job_task[torch.as_tensor(idx, device=dev)]
        return mean[k, rows], log_std[k, rows]

    results = collect_episodes(
        envs[: len(jobs)], high_policy, skills.act, run.env_seeds(len(jobs)), skills.config.horizon, config.latent_bound,
        [{"task_id": k} for k in jobs], max_steps=config.max_episode_steps, device=dev,
    )  # fmt: skip
    return jobs, results


def store(buffers: Sequence[ReplayBuffer], jobs: Sequence[int], results: Sequence[EpisodeResult]) -> None:
    """Add each episode to its task's replay buffer."""
    for k, ep in zip(jobs, results):
        if ep.high_level_steps:
            buffers[k].add_batch(ep.obs, ep.skills, ep.rewards, ep.next_obs, ep.terminated)


def task_batches(buffers: Sequence[ReplayBuffer], batch: int, gen: torch.Generator) -> tuple[torch.Tensor, ...]:
    """``batch`` transitions of every task, stacked ``(K, batch, .)``: obs, skills, rewards, next obs, terminated, and
    the cached skill prior of obs and next obs (a 4-tuple)."""
    bs = [b.sample(batch, gen) for b in buffers]
    fields = (torch.stack([getattr(b, f) for b in bs]) for f in ("obs", "actions", "rewards", "next_obs", "terminated"))
    prior = tuple(torch.stack([b.prior[j] for b in bs]) for j in range(4))  # type: ignore[index]
    return (*fields, prior)


def updates_for(config: MTRLConfig, new_transitions: int, n_tasks: int) -> int:
    """Gradient steps of an epoch: ``updates_per_epoch``, or ``reuse_rate * new transitions / transitions per update``."""
    return config.updates_per_epoch or max(1, math.ceil(config.reuse_rate * new_transitions / (n_tasks * config.batch_per_task)))


def success_of(results: Sequence[EpisodeResult], prefix: str) -> dict[str, float]:
    """``{prefix}_return`` and ``{prefix}_success`` of some episodes."""
    return {f"{prefix}_return": float(np.mean([e.ret for e in results])), f"{prefix}_success": float(np.mean([e.success for e in results]))}


def train_mtrl(
    config: MTRLConfig,
    env_id: str,
    skills_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    resume: bool = False,
    max_epochs: Optional[int] = None,
    progress_bar: bool = True,
    preset: Optional[str] = None,
) -> MTRLResult:
    """Train MTRL on the tasks of ``env_id`` with the skills of ``skills_dir``; write ``config.json``, ``progress.csv``, ``checkpoint.pt``.

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: unreadable skills / checkpoint, or resuming with other settings.
        ConfigError: skills of another domain, or an unknown env id.
    """
    from dcmrl_agent.skills.model import load_skill_model

    out_dir, skills_dir = os.fspath(out_dir), os.fspath(skills_dir)
    dev = resolve_device(device)
    if config.domain != domain_of_env(env_id):
        raise ConfigError(f"the config is for the {config.domain} domain, but {env_id!r} is a {domain_of_env(env_id)} env")
    run = Run(out_dir, resume, seed)
    skills, skill_cfg = load_skill_model(skills_dir, dev)
    check_skills_domain(skill_cfg.domain, env_id, skills_dir)
    task_ids = mtrl_tasks(env_id, config)
    n_tasks = len(task_ids)
    run.start({
        "stage": STAGE, "method": "mtrl", "preset": preset, "env": env_id, **skills_record(skills_dir), "seed": seed,
        "task_ids": task_ids, "config": to_dict(config),
    })  # fmt: skip
    obs_dim, latent_dim = skill_cfg.obs_dim, skill_cfg.latent_dim
    agent = MTRLAgent(config, n_tasks, obs_dim, latent_dim, run.gen).to(dev)
    buffers = [ReplayBuffer(obs_dim, latent_dim, config.buffer_size, dev, prior=skills.prior) for _ in task_ids]
    optimizer = torch.optim.Adam(agent.parameters(), lr=config.lr, **fast_adam_kwargs(dev))
    epoch = env_steps = episodes = updates = 0
    last_eval: dict[str, float] = {"shared_return": float("nan"), "shared_success": float("nan")}
    state = run.resume_state(RESUME_KEYS, map_location=dev)
    if state is not None:
        agent.load_agent_state(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        for b, s in zip(buffers, state["buffers"]):
            b.load_state_dict(s)
        epoch, env_steps, episodes, updates = (int(state[k]) for k in ("epoch", "env_steps", "episodes", "updates"))
        last_eval = {k: float(v) for k, v in state["last_eval"].items()}
    progress = run.log("progress.csv", progress_fields(), "epoch", epoch)
    envs = run.own([make_env(env_id, config.max_episode_steps) for _ in range(n_tasks * max(config.warmup_episodes, config.episodes_per_epoch, 1))])
    stop_at = stop_epoch(config.epochs, max_epochs)
    bar = run.progress_bar(config.epochs, epoch, "mtrl", "epoch", progress_bar)
    last_row: dict[str, Any] = {}
    with run:  # closes the envs, the log and the bar
        if state is None:  # warm-up on the skill prior, then every policy fitted to the prior on its states
            jobs, warm = collect_tasks(envs, agent, skills, task_ids, "prior", config.warmup_episodes, run)
            store(buffers, jobs, warm)
            env_steps, episodes = env_steps + sum(ep.length for ep in warm), episodes + len(warm)
            states = torch.cat([torch.as_tensor(ep.obs) for ep in warm if ep.high_level_steps]).to(dev)
            fit_to_prior(agent, skills.prior, states, config.prior_fit_steps, config.batch_per_task, run.gen)
            agent.critic_target.load_state_dict(agent.critic.state_dict())
            save_mtrl_checkpoint(run, agent, optimizer, buffers, epoch, env_steps, episodes, updates, last_eval)
        while epoch < stop_at:
            # ---- collect: one episode per task with its own policy
            jobs, results = collect_tasks(envs, agent, skills, task_ids, "task", config.episodes_per_epoch, run)
            store(buffers, jobs, results)
            env_steps, episodes = env_steps + sum(ep.length for ep in results), episodes + len(results)

            # ---- update every task's policy and critics, and the shared policy
            n_updates = updates_for(config, sum(ep.high_level_steps for ep in results), n_tasks)
            sums: dict[str, torch.Tensor] = {}
            for _ in range(n_updates):
                obs, z, r, nxt, term, prior = task_batches(buffers, config.batch_per_task, run.gen)
                stats = mtrl_losses(agent, obs, z, r, nxt, term, run.gen, prior)  # type: ignore[arg-type]
                update_and_track(optimizer, stats, agent.critic_target, agent.critic, config.tau, sums)
                updates += 1
            epoch += 1

            # ---- the shared policy on every task, every eval_every epochs; the progress row
            if config.eval_every and (epoch % config.eval_every == 0 or epoch == stop_at):
                with torch.no_grad():
                    last_eval = success_of(collect_tasks(envs, agent, skills, task_ids, "shared", 1, run)[1], "shared")
            with torch.no_grad():
                s = obs.reshape(-1, obs_dim)
                shared_prior_kl = float(kl_diag_gaussians(*agent.shared(s), *skills.prior(s)).mean())
            row = {
                "epoch": epoch, "env_steps": env_steps, "episodes": episodes, "updates": updates, **success_of(results, "task"),
                **last_eval, **{k: float(v) / n_updates for k, v in sums.items()}, "kl/shared_to_prior": shared_prior_kl,
                "time_s": round(run.elapsed(), 3),
            }  # fmt: skip
            last_row = row
            postfix = {"task": f"{row['task_success']:.2f}", "shared": f"{row['shared_success']:.2f}"}
            if end_epoch(progress, bar, row, epoch, stop_at, config.checkpoint_every, **postfix):
                save_mtrl_checkpoint(run, agent, optimizer, buffers, epoch, env_steps, episodes, updates, last_eval)
    return MTRLResult(out_dir, epoch, config.epochs, last_row)


def save_mtrl_checkpoint(
    run: Run, agent: MTRLAgent, optimizer: torch.optim.Optimizer, buffers: Sequence[ReplayBuffer], epoch: int,
    env_steps: int, episodes: int, updates: int, last_eval: dict[str, float],
) -> None:  # fmt: skip
    """Everything an MTRL run needs to continue exactly (:data:`RESUME_KEYS`, the generators, the clock)."""
    run.save(
        agent=agent.state_dict(), optimizer=optimizer.state_dict(), buffers=[b.state_dict() for b in buffers], epoch=epoch,
        env_steps=env_steps, episodes=episodes, updates=updates, last_eval=last_eval,
    )  # fmt: skip
