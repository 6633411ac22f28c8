"""DCMRL meta-training (SiMPL's skill-based meta-RL plus contrastive task contexts and GQ-VAEs).

What is trained, on a family of meta-training tasks with a frozen pre-trained skill model:

* a task-context encoder ``q(c | X)`` (:class:`~dcmrl_agent.meta.encoder.TaskEncoder`, a set transformer
  over high-level transitions ``X = {(s, z, r, done, s')}``) giving a Gaussian context, regularised
  toward ``N(0, I)`` by learnable coefficients ``beta_prior`` / ``beta_post`` with target KLs;
* a high-level skill policy ``pi(z | s, c)``: a Gaussian *residual* on the skill prior ``p(z | s)``
  (mean = prior mean + MLP output; log-std = prior log-std + MLP output), regularised toward the
  prior by learnable coefficients ``alpha_prior`` / ``alpha_post`` with target KLs;
* Q-functions ``Q(s, c, z)`` (an :class:`~dcmrl_agent.common.nets.EnsembleMLP`, minimum over them in the
  target), whose loss also trains the encoder (as in SiMPL and PEARL); the actor sees ``c`` detached.
* DCMRL's additions (each a switch): a cosine triplet loss on the contexts of anchor / positive /
  negative transition sets from :class:`~dcmrl_agent.meta.contrastive.TwoStageSampler`
  (``contrastive``), and GQ-VAEs (:class:`~dcmrl_agent.meta.gqvae.GQVAE`) on the task context and on the
  policy's skill Gaussian (``gqvae``, ``quantizer="gq"|"vq"``, ``context_codes``, ``skill_codes``).
  SiMPL is this code with both switches off.

"Prior" and "posterior" modes (SiMPL): in every update some tasks are conditioned on only
``prior_transitions`` transitions (4 in the maze) and the others on ``posterior_transitions``
(8192); each mode has its own KL coefficients and targets, which only ever rise (the code's
``allow_decrease=False``; ``kl_coefs_increase_only``). During collection, prior-mode episodes use
``c ~ N(0, I)`` (the encoder's prior: exploration, what meta-testing starts from) and fill the
task's *encoder buffer* (its most recent prior-mode episodes, up to ``encoder_buffer``
transitions) as well as its actor-critic buffer; posterior-mode episodes use ``c ~ q(c | X)`` with
``X`` drawn from the encoder buffer and fill the actor-critic buffer only. Inside an update each
actor-critic transition gets its own context sample (``context_sample="transition"``, the code).

Warm-up (the code): prior-mode episodes until every encoder buffer holds
``warmup_encoder_transitions``, then posterior-mode episodes until every actor-critic buffer holds
``warmup_ac_transitions``. One epoch = one prior-mode and one posterior-mode episode per task
(``prior_episodes`` / ``posterior_episodes``), all of them collected in lockstep by
:func:`~dcmrl_agent.common.collect.collect_episodes`, then ``updates_per_epoch`` gradient steps
(default: from ``reuse_rate``, SiMPL's number of times a collected transition is reused:
``reuse_rate * new transitions / transitions per update``).

DCMRL's goal-transition forcing (the public code, ``goal_forcing``): every task's actor-critic batch
holds one stored goal-reaching transition once the task has one. Every departure from the public
code, and why, is in ``docs/fidelity.md``.

Choices of this implementation (the paper leaves them open; see also :class:`MetaConfig`):

* the context GQ-VAE reconstructs the mean transition feature of the conditioning set (a fixed-size
  summary of the set ``X``); the skill GQ-VAE reconstructs the policy's input ``(s, sg[c])``; both
  targets are standardised (:func:`reconstruction_target`);
* by default the GQ-VAEs *cluster* the encoders' Gaussians (their three losses train the codes, the
  decoders and, through commitment and reconstruction, the encoders) while the critic, the actor
  and the collector use the encoders' own Gaussians (``context_gq_execute`` / ``skill_gq_execute``
  = False). Executing the matched codes instead (True) is implemented and tested, but on the maze
  it stalled meta-training in every variant measured: executed context codes stopped carrying task
  information (the policy's prior- and posterior-mode KLs became identical), and skills snapped to
  16 global Gaussians could not get near the state-dependent skill prior, so the policy's KL
  coefficient grew 200-fold and the Q-values went negative;
* skill codes live in the skill prior's standardised frame (``skill_code_frame="prior"``): a code is
  a deviation ``((mean - prior_mean) / prior_std, log_std - prior_log_std)``, the same in every
  state, and code 0 starts as the prior itself;
* the KL terms are computed on the encoder's own Gaussian for the encoder and on the executed
  Gaussian for the policy;
* context codes are initialised from data on the first update (each code copies a random encoder
  output of that batch), skill codes spread around the prior; after every epoch, codes no input
  matched are restarted onto random encoder outputs (``*_restart_dead``);
* posterior contexts for an epoch's posterior-mode episodes come from the encoder buffer as it was
  before the epoch's prior-mode episodes (they are collected in the same lockstep batch).

Every epoch's row of ``progress.csv`` also says whether the context carries the task
(:mod:`dcmrl_agent.meta.diagnostics`): posterior- and prior-mode success side by side, the shares of
posterior sets and of actor-critic task batches holding a rewarded transition
(``diag/rewarded_sets``, ``diag/rewarded_batches``), a nearest-centroid probe of the posterior means
(``diag/probe_accuracy``, chance = 1 / tasks) and the encoder's KL to N(0, I) (``diag/encoder_kl_*``;
per task in ``encoder_kl.csv``); ``cpu_s`` is the run's process CPU time.

A run directory holds ``config.json``, ``progress.csv`` (one row per epoch), ``encoder_kl.csv`` and
``checkpoint.pt`` (model, optimiser, every buffer, both random generators); ``resume=True``
continues exactly.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.common.collect import EnvPool, EpisodeResult, collect_episodes
from dcmrl_agent.common.config import ConfigError, to_dict
from dcmrl_agent.common.envs import check_skills_domain, domain_of_env, make_env
from dcmrl_agent.common.nets import fast_adam_kwargs, polyak_update_, rsample
from dcmrl_agent.common.run import EpochsResult, Run, end_epoch, mean_of, skills_record, stop_epoch
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.buffers import TaskBuffers
from dcmrl_agent.meta.config import STAGE, MetaConfig, check_feasible
from dcmrl_agent.meta.contrastive import TwoStageSampler, sample_code_sets
from dcmrl_agent.meta.diagnostics import (
    DIAGNOSTIC_FIELDS,
    context_probe,
    probe_generator,
    reward_column,
    rewarded_share,
)
from dcmrl_agent.meta.losses import UpdateBatch, meta_losses
from dcmrl_agent.skills.model import load_skill_model

#: what a resumable meta-training checkpoint holds (besides the generators)
RESUME_KEYS = ("agent", "optimizer", "buffers", "epoch", "env_steps", "episodes", "updates", "gq_initialised")
#: one collected episode: its task, its mode ("prior" or "post") and the episode
Job = tuple[int, str, EpisodeResult]


def progress_fields(config: MetaConfig) -> list[str]:
    """The columns of ``progress.csv`` for this config (switched-off parts have no columns)."""
    fields_ = [
        "epoch", "env_steps", "episodes", "updates",
        "train_return", "train_success", "prior_return", "prior_success", "posterior_return", "posterior_success",
        "loss/critic", "loss/actor", "loss/encoder_kl", "loss/kl_coefs", "q",
        "kl/policy_prior", "kl/policy_post", "kl/encoder_prior", "kl/encoder_post",
        "coef/enc_prior", "coef/enc_post", "coef/policy_prior", "coef/policy_post",
    ]  # fmt: skip
    fields_ += [f for f in DIAGNOSTIC_FIELDS if config.probe_sets > 0 or not f.startswith(("diag/probe", "diag/encoder_kl"))]
    if config.contrastive:
        fields_.append("loss/contrastive")
    for part, on in (("context", config.has_context_gq), ("skill", config.has_skill_gq)):
        if on:
            fields_ += [f"loss/{part}_gq_{k}" for k in ("commitment", "codebook", "reconstruction", "total")]
            fields_ += [f"{part}_codes_used", f"{part}_usage_fraction", f"{part}_perplexity"]
    fields_ += ["time_s", "cpu_s"]
    return fields_


def _usage(counts: torch.Tensor, prefix: str) -> dict[str, float]:
    total = float(counts.sum())
    if total == 0:
        return {f"{prefix}codes_used": 0.0, f"{prefix}usage_fraction": 0.0, f"{prefix}perplexity": 0.0}
    p = counts.double() / total
    p = p[p > 0]
    return {
        f"{prefix}codes_used": float((counts > 0).sum()),
        f"{prefix}usage_fraction": float((counts > 0).sum()) / counts.numel(),
        f"{prefix}perplexity": float((-(p * p.log()).sum()).exp()),
    }


# ------------------------------------------------------------------------------------- run helpers
def run_record(
    config: MetaConfig, env_id: str, skills_dir: str, seed: int, task_ids: Sequence[int], preset: Optional[str] = None
) -> dict[str, Any]:
    """What ``config.json`` of a meta-training run holds (checked on resume).

    ``skills_sha256`` identifies the skills by content: a run whose skills folder moved resumes
    with ``--skills`` at the new place, and adaptation finds them with ``adapt --skills``.
    """
    return {
        "stage": STAGE, "method": config.method, "preset": preset, "env": env_id, **skills_record(skills_dir),
        "seed": seed, "task_ids": list(task_ids), "config": to_dict(config),
    }  # fmt: skip


class MetaTrainResult(EpochsResult):
    """What :func:`meta_train` returns."""


def meta_tasks(config: MetaConfig, env_id: str, obs_dim: int) -> tuple[list[int], int]:
    """The task ids meta-trained on (the first ``config.tasks`` of the family) and the episode step limit.

    Raises:
        ConfigError: the env's observations do not fit the skills.
    """
    probe = make_env(env_id, config.max_episode_steps)
    try:
        n_family = len(probe.unwrapped.tasks)
        if probe.observation_space.shape != (obs_dim,):
            raise ConfigError(f"{env_id!r} observations have shape {probe.observation_space.shape}, the skills expect ({obs_dim},)")
        limit = config.max_episode_steps or (probe.spec.max_episode_steps if probe.spec is not None else 0) or 2000
    finally:
        probe.close()
    n_tasks = n_family if config.tasks <= 0 else min(config.tasks, n_family)
    return list(range(n_tasks)), limit


def make_lockstep_envs(env_id: str, config: MetaConfig, n_tasks: int, workers: int) -> list[gym.Env] | EnvPool:
    """One env per task and episode of an epoch, all stepping together (in ``workers`` processes when > 1)."""
    per_epoch = config.prior_episodes + config.posterior_episodes
    n_envs = n_tasks * max(per_epoch, config.warmup_episodes, 1)
    if workers > 1:
        return EnvPool([functools.partial(make_env, env_id, config.max_episode_steps)] * n_envs, workers=workers)
    return [make_env(env_id, config.max_episode_steps) for _ in range(n_envs)]


# ------------------------------------------------------------------------------------- collection
def collect_modes(
    envs: Sequence[gym.Env] | EnvPool, agent: MetaAgent, skills: Any, buffers: TaskBuffers, task_ids: Sequence[int],
    modes: Sequence[str], run: Run,
) -> list[Job]:  # fmt: skip
    """One episode per (mode, task) in one lockstep batch; modes are ``"prior"`` (``c ~ N(0, I)``) or ``"post"``
    (``c ~ q(c | X)``, ``X`` from the task's encoder buffer)."""
    config, dev, gen = agent.config, next(agent.parameters()).device, run.gen
    jobs = [(k, m) for m in modes for k in task_ids]
    with torch.no_grad():
        contexts = torch.randn((len(jobs), config.context_dim), generator=gen).to(dev)  # prior mode: c ~ N(0, I)
        post = [j for j, (_, m) in enumerate(jobs) if m == "post"]
        if post:
            sets = torch.stack([buffers.encoder_set(jobs[j][0], config.posterior_transitions, gen) for j in post])
            _, _, cm, cls = agent.context_dist(sets)
            contexts[post] = rsample(cm, cls, gen)

    def high_policy(obs: torch.Tensor, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        return agent.policy_dist(obs, contexts[torch.as_tensor(idx, device=dev)])

    results = collect_episodes(
        envs[: len(jobs)], high_policy, skills.act, run.env_seeds(len(jobs)), skills.config.horizon, config.latent_bound,
        [{"task_id": k} for k, _ in jobs], max_steps=config.max_episode_steps, device=dev,
    )  # fmt: skip
    return [(k, m, r) for (k, m), r in zip(jobs, results)]


def warm_up(
    envs: Sequence[gym.Env] | EnvPool, agent: MetaAgent, skills: Any, buffers: TaskBuffers, task_ids: Sequence[int], run: Run
) -> list[Job]:
    """The code's warm-up: prior-mode episodes until every encoder buffer holds ``warmup_encoder_transitions``
    (and at least ``warmup_episodes`` rounds), then posterior-mode episodes until every actor-critic buffer
    holds ``warmup_ac_transitions``; each round is one episode per task, in lockstep. Returns the episodes."""
    config = agent.config
    agent.eval()
    done: list[Job] = []
    rounds = 0
    while rounds < config.warmup_episodes or min(buffers.encoder_size(k) for k in task_ids) < config.warmup_encoder_transitions:
        for k, m, ep in collect_modes(envs, agent, skills, buffers, task_ids, ["prior"], run):
            buffers.add(k, ep, to_encoder=True)
            done.append((k, m, ep))
        rounds += 1
    while min(len(buffers.ac[k]) for k in task_ids) < config.warmup_ac_transitions:
        for k, m, ep in collect_modes(envs, agent, skills, buffers, task_ids, ["post"], run):
            buffers.add(k, ep, to_encoder=False)
            done.append((k, m, ep))
    return done


# ----------------------------------------------------------------------------------------- update
def contrastive_sampler(config: MetaConfig, buffers: TaskBuffers) -> Optional[TwoStageSampler]:
    """The epoch's two-stage triplet sampler (``contrastive_sampler="two-stage"``), or ``None`` (off, or
    fewer than two tasks with a long enough trajectory: no triplets yet)."""
    if not (config.contrastive and config.contrastive_sampler == "two-stage"):
        return None
    sampler = TwoStageSampler(buffers.enc, config.contrastive_segment, config.contrastive_subsample)
    if sum(int((lens >= config.contrastive_subsample).any()) for lens in sampler.lengths) < 2:
        return None
    return sampler


def sample_batch(
    agent: MetaAgent, buffers: TaskBuffers, sampler: Optional[TwoStageSampler], n_tasks: int, run: Run
) -> UpdateBatch:
    """Tasks for one update (prior mode first), their conditioning sets, actor-critic batches, triplets."""
    config, dev, gen, rng = agent.config, next(agent.parameters()).device, run.gen, run.rng

    def pick(k: int) -> np.ndarray:
        return rng.choice(n_tasks, size=k, replace=k > n_tasks) if k > 0 else np.zeros(0, dtype=np.int64)

    def sets(tasks: np.ndarray, n: int) -> torch.Tensor:
        if len(tasks) == 0:
            return torch.zeros((0, n, agent.feature_dim), device=dev)
        return torch.stack([buffers.encoder_set(int(k), n, gen) for k in tasks])

    prior_tasks, post_tasks = pick(config.prior_tasks_per_update), pick(config.posterior_tasks_per_update)
    prior_sets, post_sets = sets(prior_tasks, config.prior_transitions), sets(post_tasks, config.posterior_transitions)
    rows = [buffers.sample_ac(int(k), config.batch_per_task, gen) for k in np.concatenate([prior_tasks, post_tasks])]
    triplets = None
    if config.contrastive and config.contrastive_sampler == "code":
        a, p, n, _ = sample_code_sets(
            buffers._flat, config.contrastive_anchors, config.contrastive_negatives, config.contrastive_pool,
            config.contrastive_set, rng,
        )  # fmt: skip
        triplets = (a.to(dev), p.to(dev), n.to(dev))
    elif config.contrastive and sampler is not None:
        a, p, n, _ = sampler.batch(config.contrastive_batch, rng, device=dev)
        triplets = (a, p, n)
    return UpdateBatch(
        prior_sets, post_sets,
        torch.stack([b.obs for b in rows]), torch.stack([b.actions for b in rows]), torch.stack([b.rewards for b in rows]),
        torch.stack([b.next_obs for b in rows]), torch.stack([b.terminated for b in rows]), triplets,
        tuple(torch.stack([b.prior[i] for b in rows]) for i in range(4)),  # type: ignore[index]
    )  # fmt: skip


def updates_for(config: MetaConfig, new_transitions: int) -> int:
    """Gradient steps of an epoch: ``updates_per_epoch``, or SiMPL's ``reuse_rate * new transitions / transitions per update``."""
    per_update = (config.prior_tasks_per_update + config.posterior_tasks_per_update) * config.batch_per_task
    return config.updates_per_epoch or max(1, math.ceil(config.reuse_rate * new_transitions / per_update))


def code_stats(config: MetaConfig, ctx_counts: torch.Tensor, skill_counts: torch.Tensor) -> dict[str, float]:
    """The progress columns of the GQ-VAEs' code usage over an epoch's updates (none without GQ-VAEs)."""
    row: dict[str, float] = {}
    if config.has_context_gq:
        row.update(_usage(ctx_counts, "context_"))
    if config.has_skill_gq:
        row.update(_usage(skill_counts, "skill_"))
    return row


def mode_means(results: Sequence[Job], config: MetaConfig) -> dict[str, float]:
    """The return and success columns of an epoch's episodes: the training mode's, the prior mode's and the posterior mode's."""
    main_mode = "post" if config.posterior_episodes > 0 else "prior"
    row = {}
    for name, mode in (("train", main_mode), ("prior", "prior"), ("posterior", "post")):
        row[f"{name}_return"] = mean_of(ep.ret for _, m, ep in results if m == mode)
        row[f"{name}_success"] = mean_of(ep.success for _, m, ep in results if m == mode)
    return row


# ---------------------------------------------------------------------------------- training loop
def auto_env_workers(domain: str) -> int:
    """Worker processes for the lockstep envs when the CLI is not told: 2 for the kitchen (physics
    about 2 ms a step) when torch may use two or more threads, i.e. the run may have two cores,
    else 1. Measured on the 2-core CPU with the machine to itself: a quick kitchen epoch 22.7 s in
    one process, 18.2 s with two (identical progress rows); with both cores already busy the pool
    is slower (0.92x), and the maze's cheap steps never gain. The episodes are the same either way."""
    return 2 if domain == "kitchen" and torch.get_num_threads() >= 2 else 1


def meta_train(
    config: MetaConfig,
    env_id: str,
    skills_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    resume: bool = False,
    max_epochs: Optional[int] = None,
    progress_bar: bool = True,
    preset: Optional[str] = None,
    tensorboard: Optional[str] = None,
    env_workers: int = 1,
) -> MetaTrainResult:
    """Meta-train on the tasks of ``env_id``; write ``config.json``, ``progress.csv``, ``checkpoint.pt`` under ``out_dir``.

    Args:
        config: see :class:`MetaConfig` (``config.method`` tells DCMRL from SiMPL).
        env_id: a meta-training family, e.g. ``DCMRLMaze-train10-v0``; env ``k`` of the lockstep
            batch runs task ``k`` (``reset(options={"task_id": k})``).
        skills_dir: a ``pretrain-skills`` run directory of the same domain.
        out_dir: the run directory.
        seed: seeds initialisation, task batches, contexts, skills noise and env resets.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``.
        resume: continue the run in ``out_dir`` exactly from its checkpoint.
        max_epochs: stop (with a checkpoint) after this many epochs in total; to split a run.
        progress_bar: show a tqdm bar over epochs.
        preset: the preset name ``config`` came from, recorded in ``config.json`` (meta-testing
            uses the same preset by default).
        tensorboard: also write the logged rows as TensorBoard scalars to this directory.
        env_workers: step the lockstep envs in this many worker processes (:class:`~dcmrl_agent.common.collect.EnvPool`;
            the same episodes): worth it for the kitchen, not the maze. 1 = in this process (spawned workers need an
            ``if __name__ == "__main__":`` guard in a script); the CLI's default is :func:`auto_env_workers`.

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: unreadable skills / checkpoint, or resuming with different settings.
        ConfigError: skills of another domain, or an unknown env id.
    """

    out_dir, skills_dir = os.fspath(out_dir), os.fspath(skills_dir)
    if max_epochs is not None and max_epochs < 1:
        raise ConfigError(f"--stop-after must be >= 1, got {max_epochs}")
    if env_workers < 1:
        raise ConfigError(f"--env-workers must be >= 1, got {env_workers}")
    dev = resolve_device(device)
    if config.domain != domain_of_env(env_id):
        raise ConfigError(f"the config is for the {config.domain} domain, but {env_id!r} is a {domain_of_env(env_id)} env")
    run = Run(out_dir, resume, seed)

    # ---- skills (frozen), tasks
    skills, skill_cfg = load_skill_model(skills_dir, dev)
    check_skills_domain(skill_cfg.domain, env_id, skills_dir)
    task_ids, limit = meta_tasks(config, env_id, skill_cfg.obs_dim)
    n_tasks = len(task_ids)
    check_feasible(config, n_tasks, math.ceil(limit / skill_cfg.horizon))
    run.start(run_record(config, env_id, skills_dir, seed, task_ids, preset), may_differ=("config.epochs",))

    # ---- model, optimiser, buffers (initialised from the run's generator), or the checkpoint's
    agent = MetaAgent(config, skill_cfg.obs_dim, skill_cfg.latent_dim, skills.prior, run.gen).to(dev)
    optimizer = torch.optim.Adam(agent.trainable(), lr=config.lr, betas=(0.9, 0.999), **fast_adam_kwargs(dev))
    buffers = TaskBuffers(n_tasks, skill_cfg.obs_dim, skill_cfg.latent_dim, config, dev, prior=agent.prior)
    epoch = env_steps = episodes = updates = 0
    gq_initialised = False
    state = run.resume_state(RESUME_KEYS[:5], map_location=dev)
    if state is not None:
        agent.load_agent_state(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        buffers.load_state_dict(state["buffers"])
        epoch, env_steps, episodes, updates = (int(state[k]) for k in ("epoch", "env_steps", "episodes", "updates"))
        gq_initialised = bool(state["gq_initialised"])
    progress = run.log("progress.csv", progress_fields(config), "epoch", epoch, tensorboard)
    kl_log = (  # the probe's per-task encoder KL, one column per task (progress.csv has their min / mean / max)
        run.log("encoder_kl.csv", ["epoch", *(f"task_{k}" for k in task_ids)], "epoch", epoch, required=False)
        if config.probe_sets > 0 else None
    )  # fmt: skip
    reward_col = reward_column(skill_cfg.obs_dim, skill_cfg.latent_dim)
    stop_at = stop_epoch(config.epochs, max_epochs)
    bar = run.progress_bar(config.epochs, epoch, f"meta-train ({config.method})", "epoch", progress_bar)
    last_row: dict[str, Any] = {}
    # envs made last, just before the block that closes them (an EnvPool's workers must not outlive a failed resume)
    envs = run.own(make_lockstep_envs(env_id, config, n_tasks, env_workers))
    with run:  # closes the envs, the logs and the bar
        if state is None:  # checkpoints are written after epochs, so after the warm-up
            for _k, _m, ep in warm_up(envs, agent, skills, buffers, task_ids, run):
                env_steps, episodes = env_steps + ep.length, episodes + 1

        while epoch < stop_at:
            # ---- collect: prior-mode and posterior-mode episodes of every task, in one lockstep batch
            agent.eval()
            modes = ["prior"] * config.prior_episodes + ["post"] * config.posterior_episodes
            results = collect_modes(envs, agent, skills, buffers, task_ids, modes, run)
            for k, m, ep in results:
                buffers.add(k, ep, to_encoder=(m == "prior"))
                env_steps, episodes = env_steps + ep.length, episodes + 1
            sampler = contrastive_sampler(config, buffers)

            # ---- update
            agent.train()
            n_updates = updates_for(config, sum(ep.high_level_steps for _, _, ep in results))
            sums: dict[str, torch.Tensor] = {}
            ctx_counts = torch.zeros(max(config.context_codes, 1), dtype=torch.long)
            skill_counts = torch.zeros(max(config.skill_codes, 1), dtype=torch.long)
            for _ in range(n_updates):
                batch = sample_batch(agent, buffers, sampler, n_tasks, run)
                if config.gqvae and config.gq_data_init and not gq_initialised:
                    agent.restart_codes(batch, None, None, run.gen, initial=True)
                    gq_initialised = True
                stats = meta_losses(agent, batch, run.gen)
                stats["diag/rewarded_sets"] = rewarded_share(batch.post_sets, reward_col)
                stats["diag/rewarded_batches"] = rewarded_share(batch.rewards, 0)
                optimizer.zero_grad(set_to_none=True)
                stats.pop("total").backward()
                optimizer.step()
                polyak_update_(agent.critic_target, agent.critic, config.tau)
                updates += 1
                if config.has_context_gq:
                    ctx_counts += torch.bincount(stats.pop("_context_indices").reshape(-1).cpu(), minlength=config.context_codes)
                if config.has_skill_gq:
                    skill_counts += torch.bincount(stats.pop("_skill_indices").reshape(-1).cpu(), minlength=config.skill_codes)
                for key, value in stats.items():
                    sums[key] = sums.get(key, 0.0) + value.detach()
            if config.gqvae and (config.context_restart_dead or config.skill_restart_dead):
                agent.restart_codes(batch, ctx_counts, skill_counts, run.gen)
            epoch += 1

            # ---- diagnostics and the progress row
            probe: dict[str, Any] = {}
            if kl_log is not None:
                agent.eval()
                probe = context_probe(agent, buffers, task_ids, config.posterior_transitions, config.probe_sets,
                                      probe_generator(seed, epoch))  # fmt: skip
                kl_log.write({"epoch": epoch, **{f"task_{k}": v for k, v in zip(task_ids, probe.pop("per_task_kl"))}})
            row: dict[str, Any] = {
                "epoch": epoch, "env_steps": env_steps, "episodes": episodes, "updates": updates, **mode_means(results, config),
                **{k: float(v) / n_updates for k, v in sums.items()}, **probe,
                "time_s": round(run.elapsed(), 3), "cpu_s": round(run.cpu_elapsed(), 3),
                **code_stats(config, ctx_counts, skill_counts),
            }  # fmt: skip
            last_row = row
            postfix = {"success": f"{row['train_success']:.2f}", "critic": f"{row['loss/critic']:.3g}"}
            if end_epoch(progress, bar, row, epoch, stop_at, config.checkpoint_every, **postfix):
                run.save(
                    agent=agent.agent_state(), optimizer=optimizer.state_dict(), buffers=buffers.state_dict(), epoch=epoch,
                    env_steps=env_steps, episodes=episodes, updates=updates, gq_initialised=gq_initialised,
                )  # fmt: skip
    return MetaTrainResult(out_dir=out_dir, epoch=epoch, total_epochs=config.epochs, last_row=last_row)

