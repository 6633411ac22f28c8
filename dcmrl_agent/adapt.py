"""Meta-testing: condition the meta-trained policy on a target task, then fine-tune it (SiMPL / DCMRL).

1. **Conditioning.** ``condition_episodes`` episodes on the target task with the meta-trained
   policy in *prior mode* (a fresh context ``c ~ N(0, I)`` per episode, as the prior-mode episodes
   that filled the encoder buffers during meta-training), all run in lockstep by
   :func:`~dcmrl_agent.common.collect.collect_episodes`.
2. **Task inference.** The encoder reads the conditioning transitions (all of them, or at most
   ``context_transitions``); the context is the mean of its (quantised, with a context GQ-VAE) Gaussian.
3. **Fine-tuning.** With the context fixed, the high-level policy ``pi(z | s, c)``, its Q-functions
   and, with GQ-VAEs, the skill codebook (and its decoder) are trained by KL-regularised SAC toward
   the skill prior (``target_kl``: 1 maze, 5 kitchen, the public code's; the paper's appendix says
   0.1 / 2, see ``docs/fidelity.md``) on a replay buffer that starts empty (the code, the ``paper``
   preset) or, in the maze's ``quick`` preset, with the conditioning transitions
   (``buffer_includes_conditioning``). After each
   episode the learner takes ``gradient_steps`` updates per high-level step of that episode (the
   episode-level equivalent of SAC's one update per step).

``episodes.csv`` has the shared schema ``episode, env_steps, return, success`` (kitchen: plus
``subtasks``, those credited in order) plus ``conditioning`` (1 for the conditioning episodes, 0 for
fine-tuning episodes); ``env_steps`` counts low-level steps from the first conditioning episode on
(:class:`~dcmrl_agent.common.run.EpisodeLog`). In the maze, ``trajectories.npz`` holds each
episode's positions at its skill boundaries (key ``episode_<n>``, ``n`` as in the CSV).

Resuming: ``checkpoint.pt`` is written (atomically) once the context is inferred and then every
``checkpoint_every`` fine-tuning episodes, with everything the run needs to continue exactly (the
agent, its optimiser and KL coefficient, the replay buffer, both random generators, the context);
``adapt(..., resume=True)`` (``dcmrl adapt --resume``) continues from it and gives the same
episodes as an uninterrupted run. A run interrupted during conditioning starts over.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import numpy as np
import torch

from dcmrl_agent.common.collect import EpisodeResult, collect_episodes
from dcmrl_agent.common.config import ConfigError, lookup_preset, with_counts
from dcmrl_agent.common.envs import FixedTask, domain_of_env, make_env
from dcmrl_agent.common.nets import fast_adam_kwargs, polyak_update_
from dcmrl_agent.common.run import EpisodeLog, Run, adapt_record
from dcmrl_agent.common.utils import EPISODE_FIELDS as BASE_EPISODE_FIELDS
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.common.validation import STEPS, CheckedConfig, Checks, between, non_negative
from dcmrl_agent.meta.actor_critic import actor_critic_losses
from dcmrl_agent.meta.agent import MetaAgent, load_meta_agent
from dcmrl_agent.meta.buffers import episode_features
from dcmrl_agent.meta.gqvae import gq_loss
from dcmrl_agent.rl.replay import ReplayBuffer

STAGE = "adapt"
EPISODE_FIELDS = (*BASE_EPISODE_FIELDS, "conditioning")
#: what a resumable adaptation checkpoint holds
RESUME_KEYS = ("agent", "optimizer", "log_kl_coef", "buffer", "context", "episode", "env_steps", "numpy_rng", "torch_rng", "successes", "trajectories")


@dataclass(frozen=True)
class AdaptConfig(CheckedConfig):
    """Meta-test settings: conditioning, then KL-regularised SAC fine-tuning on one target task."""

    domain: str = "maze"
    #: conditioning episodes collected with the meta-trained policy in prior mode (20)
    condition_episodes: int = 20
    #: fine-tuning episodes after conditioning
    episodes: int = 500
    #: conditioning transitions the encoder reads for the context: 0 = all of them (the code's
    #: fine-tuning script); N = a time-ordered random N of them when there are more. Earlier versions
    #: read at most the meta-training's ``posterior_transitions`` (256 in the quick preset): of the
    #: ~3000 transitions of 20 maze episodes, with one rewarded transition per successful episode,
    #: such a subset most often held none, and the context could not say where the goal is
    context_transitions: int = 0
    #: cap on low-level steps per episode (0 = the env's own limit)
    max_episode_steps: int = 0
    #: KL(pi || prior) the learnable coefficient steers toward (the code: 1 maze, 5 kitchen; the
    #: paper's appendix: 0.1 maze, 2 kitchen)
    target_kl: float = 1.0
    #: clamp of the critic target's KL term (the code: 5 maze, 20 kitchen); 0 = the meta-training value
    kl_clip: float = 5.0
    #: initial KL coefficient; 0 = the meta-trained posterior-mode coefficient
    init_kl_coef: float = 0.0
    #: the coefficient only ever rises (the code's ``increasing_alpha=True``); False = it also falls
    kl_coef_increase_only: bool = True
    #: fine-tuning starts with an empty buffer (the code); True = the conditioning episodes go in too
    buffer_includes_conditioning: bool = False
    #: updates start once the buffer holds this many transitions (the code: 256, one batch)
    learning_starts: int = 256
    lr: float = 3e-4
    #: minibatch size of one update
    batch_size: int = 256
    buffer_size: int = 20_000
    #: updates per high-level step of the last episode
    gradient_steps: int = 1
    #: also fine-tune the skill GQ-VAE (codebook and decoder) when the meta-trained agent has one
    finetune_skill_codebook: bool = True
    #: fine-tuning episodes between resumable checkpoints (and one after the last)
    checkpoint_every: int = 10

    CHECKS: ClassVar[Checks] = {
        "context_transitions": STEPS, "init_kl_coef": non_negative(), "gradient_steps": between(0, 10_000),
    }  # fmt: skip


def _adapt_paper(domain: str) -> AdaptConfig:
    if domain == "maze":
        return AdaptConfig()
    return AdaptConfig(domain="kitchen", episodes=200, target_kl=5.0, kl_clip=20.0, buffer_size=3_000)


def _adapt_quick(domain: str) -> AdaptConfig:
    # maze: the conditioning transitions start the fine-tuning buffer (the code's starts empty); on the
    # maze-scaling study's DCMRL run it lifted episodes 91-100 from 0.51 to 0.77 (+0.26 [+0.03, +0.53],
    # 10 target tasks paired, docs/fidelity.md); kitchen: unmeasured, the code's
    return dataclasses.replace(
        _adapt_paper(domain), episodes=50 if domain == "maze" else 30, batch_size=256, buffer_includes_conditioning=domain == "maze"
    )


def _adapt_smoke(domain: str) -> AdaptConfig:
    return dataclasses.replace(
        _adapt_paper(domain), condition_episodes=2, episodes=2, max_episode_steps=60, batch_size=16, buffer_size=500,
        learning_starts=1,
    )


_ADAPT_PRESETS = {"smoke": _adapt_smoke, "quick": _adapt_quick, "paper": _adapt_paper}


def adapt_preset(name: str, domain: str = "maze") -> AdaptConfig:
    """The named :class:`AdaptConfig` preset for ``domain``.

    Raises:
        ConfigError: unknown preset or domain.
    """
    return lookup_preset(_ADAPT_PRESETS, "AdaptConfig", name, domain)


@dataclass(frozen=True)
class AdaptResult:
    """What :func:`adapt` returns."""

    out_dir: str
    context: list[float]
    condition_success: float
    finetune_success: float
    episodes: int


@torch.no_grad()
def infer_context(agent: MetaAgent, episodes: list[EpisodeResult], max_transitions: int, generator: torch.Generator) -> torch.Tensor:
    """The context ``(ctx,)`` of a task from its episodes: the mean of the (quantised) encoder Gaussian.

    ``max_transitions`` > 0 caps the transitions read (a time-ordered random subset); 0 reads them all.
    """
    feats = torch.cat([episode_features(e) for e in episodes if e.high_level_steps > 0])
    dev = next(agent.parameters()).device
    if 0 < max_transitions < feats.shape[0]:
        idx = torch.randperm(feats.shape[0], generator=generator)[:max_transitions]
        feats = feats[idx.sort().values]
    _, _, mean, _ = agent.context_dist(feats[None].to(dev))
    return mean[0]


def condition(envs: Sequence[Any], agent: MetaAgent, skills: Any, config: AdaptConfig, run: Run) -> list[EpisodeResult]:
    """One prior-mode episode per env (a fresh ``c ~ N(0, I)`` each), all in lockstep."""
    dev = next(agent.parameters()).device
    prior_ctx = torch.randn((len(envs), agent.config.context_dim), generator=run.gen).to(dev)
    return collect_episodes(
        envs, lambda obs, idx: agent.policy_dist(obs, prior_ctx[torch.as_tensor(idx, device=dev)]), skills.act,
        run.env_seeds(len(envs)), skills.config.horizon, agent.config.latent_bound, max_steps=config.max_episode_steps, device=dev,
    )  # fmt: skip


def finetune_optimizer(agent: MetaAgent, config: AdaptConfig) -> tuple[torch.nn.Parameter, torch.optim.Optimizer]:
    """Freeze the agent but its policy, its critic and (``finetune_skill_codebook``) its skill GQ-VAE; return
    the learnable log KL coefficient (initialised from ``init_kl_coef`` or the meta-trained posterior-mode
    coefficient) and the Adam optimiser of them all."""
    dev = next(agent.parameters()).device
    agent.requires_grad_(False)
    trained = [agent.policy, agent.critic]
    if config.finetune_skill_codebook and agent.skill_gq is not None:
        trained.append(agent.skill_gq)
    for module in trained:
        module.requires_grad_(True)
    init_coef = config.init_kl_coef if config.init_kl_coef > 0 else float(agent.log_policy_post.detach().exp())
    log_alpha = torch.nn.Parameter(torch.tensor(float(np.log(init_coef)), device=dev))
    params = [p for m in trained for p in m.parameters()] + [log_alpha]
    return log_alpha, torch.optim.Adam(params, lr=config.lr, betas=(0.9, 0.999), **fast_adam_kwargs(dev))


def finetune_updates(
    agent: MetaAgent, buffer: ReplayBuffer, optimizer: torch.optim.Optimizer, log_alpha: torch.nn.Parameter,
    ctx_row: torch.Tensor, config: AdaptConfig, n_updates: int, gen: torch.Generator,
) -> None:  # fmt: skip
    """``n_updates`` steps of KL-regularised SAC toward the skill prior with the context ``ctx_row`` fixed."""
    meta_cfg = agent.config
    kl_clip = config.kl_clip if config.kl_clip > 0 else None
    agent.train()
    for _ in range(n_updates):
        b = buffer.sample(config.batch_size, gen)
        alpha = log_alpha.detach().exp().reshape(1, 1)
        out = actor_critic_losses(
            agent, b.obs[None], b.actions[None], b.rewards[None], b.next_obs[None], b.terminated[None], ctx_row, alpha, gen,
            prior=tuple(x[None] for x in b.prior), kl_clip=kl_clip,  # type: ignore[union-attr]
        )
        gap = config.target_kl - out["kl"].mean()
        loss = out["critic"] + out["actor"] + log_alpha * (gap.clamp(max=0.0) if config.kl_coef_increase_only else gap)
        if "skill_gq" in out and config.finetune_skill_codebook:
            loss = loss + gq_loss(out["skill_gq"], meta_cfg.skill_gq_weight, meta_cfg.skill_commitment_weight, meta_cfg.gq_mu)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        polyak_update_(agent.critic_target, agent.critic, meta_cfg.tau)


def save_adapt_checkpoint(
    run: Run, agent: MetaAgent, optimizer: torch.optim.Optimizer, log_alpha: torch.Tensor, buffer: ReplayBuffer,
    context: torch.Tensor, log: EpisodeLog,
) -> None:  # fmt: skip
    """Everything an adaptation run needs to continue exactly (:data:`RESUME_KEYS`)."""
    run.save(
        agent=agent.agent_state(), optimizer=optimizer.state_dict(), log_kl_coef=log_alpha.detach().cpu(),
        buffer=buffer.state_dict(), context=context.cpu(), **log.state(),
    )  # fmt: skip


def adapt(
    config: AdaptConfig,
    meta_dir: str | os.PathLike[str],
    env_id: str,
    task: int,
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    progress_bar: bool = True,
    resume: bool = False,
    tensorboard: Optional[str] = None,
    skills_dir: Optional[str | os.PathLike[str]] = None,
    env_kwargs: Optional[dict[str, Any]] = None,
) -> AdaptResult:
    """Condition on, then fine-tune on, task ``task`` of ``env_id``; write ``episodes.csv`` under ``out_dir``.

    Args:
        resume: continue the run in ``out_dir`` exactly from its checkpoint.
        skills_dir: where the meta-training run's skills are now, if they moved (default: where it recorded them).
        env_kwargs: ``gym.make`` keyword arguments of the target env (recorded in ``config.json``), e.g.
            ``{"goals": [(12, 7)]}``: a target family of your own, ``task`` indexing its goals.

    Raises:
        FileExistsError: ``out_dir`` already holds a run and ``resume`` is False.
        CheckpointError: ``meta_dir`` is not a (complete) meta-training run, or the run to resume was
            started with other settings.
        ConfigError: ``env_id`` is of another domain than the meta-training run, or unknown.
        ValueError: ``task`` is out of range.
    """
    out_dir, meta_dir = os.fspath(out_dir), os.fspath(meta_dir)
    run = Run(out_dir, resume, seed)
    dev = resolve_device(device)
    agent, skills, record = load_meta_agent(meta_dir, dev, skills_dir)
    meta_cfg = agent.config
    env_domain = domain_of_env(env_id)
    if meta_cfg.domain != env_domain:
        raise ConfigError(f"{meta_dir!r} was meta-trained on the {meta_cfg.domain} domain, but {env_id!r} is a {env_domain} env")
    if config.domain != env_domain:
        raise ConfigError(f"the adaptation config is for the {config.domain} domain, but {env_id!r} is a {env_domain} env")
    n_cond = max(config.condition_episodes, 0)
    envs = [FixedTask(make_env(env_id, config.max_episode_steps, env_kwargs), task) for _ in range(max(n_cond, 1))]
    run.own(envs)
    with run:  # closes the envs and the log, also when the run is refused below
        run.start(adapt_record(STAGE, record["method"], meta_dir, env_id, task, seed, config, env_kwargs))
        state = run.resume_state(RESUME_KEYS, map_location=dev)
        log = EpisodeLog(run, env_id, keep_trajectories=meta_cfg.domain == "maze", state=state, tensorboard=tensorboard)

        # ---- 1. conditioning episodes in prior mode (c ~ N(0, I) each), all in lockstep
        agent.eval()
        cond: list[EpisodeResult] = []
        if n_cond and state is None:
            cond = condition(envs[:n_cond], agent, skills, config, run)
            for ep in cond:
                log.write(ep, True)

        # ---- 2. task inference from the conditioning transitions
        context = run.fixed_context(
            state, cond, lambda: infer_context(agent, cond, config.context_transitions, run.gen), meta_cfg.context_dim, dev
        )
        ctx_row = context.detach()[None]

        # ---- 3. fine-tuning: KL-regularised SAC with the context fixed
        buffer = ReplayBuffer(agent.obs_dim, agent.latent_dim, config.buffer_size, dev, prior=agent.prior)
        for ep in cond if config.buffer_includes_conditioning else []:
            if ep.high_level_steps:
                buffer.add_batch(ep.obs, ep.skills, ep.rewards, ep.next_obs, ep.terminated)
        log_alpha, optimizer = finetune_optimizer(agent, config)
        if state is not None:
            agent.load_agent_state(state["agent"])
            optimizer.load_state_dict(state["optimizer"])
            with torch.no_grad():
                log_alpha.copy_(state["log_kl_coef"])
            buffer.load_state_dict(state["buffer"])
        else:  # conditioning done: a resumed run starts from here
            save_adapt_checkpoint(run, agent, optimizer, log_alpha, buffer, context, log)
        for _ in run.finetune_episodes(
            log, n_cond, config.episodes, config.checkpoint_every, f"adapt task {task}", progress_bar,
            lambda: save_adapt_checkpoint(run, agent, optimizer, log_alpha, buffer, context, log),
        ):  # fmt: skip
            agent.eval()
            (ep,) = collect_episodes(
                envs[:1], lambda obs, idx: agent.policy_dist(obs, ctx_row.expand(obs.shape[0], -1)), skills.act,
                run.env_seeds(1), skills.config.horizon, meta_cfg.latent_bound, max_steps=config.max_episode_steps, device=dev,
            )  # fmt: skip
            log.write(ep, False)
            if ep.high_level_steps:
                buffer.add_batch(ep.obs, ep.skills, ep.rewards, ep.next_obs, ep.terminated)
            if len(buffer) >= max(config.learning_starts, 1):
                finetune_updates(agent, buffer, optimizer, log_alpha, ctx_row, config, ep.high_level_steps * config.gradient_steps, run.gen)
    run.write_npz("trajectories.npz", log.trajectories)
    return AdaptResult(
        out_dir=out_dir, context=[float(x) for x in context.tolist()],
        condition_success=log.success_rate(0, n_cond) if n_cond else float("nan"),
        finetune_success=log.success_rate(n_cond) if config.episodes else float("nan"), episodes=log.episode,
    )  # fmt: skip


def adapt_config_from(preset_name: str, domain: str, condition_episodes: Optional[int], episodes: Optional[int]) -> AdaptConfig:
    """The preset with the CLI's ``--condition-episodes`` / ``--episodes`` applied."""
    return with_counts(adapt_preset(preset_name, domain), condition_episodes=condition_episodes, episodes=episodes)
