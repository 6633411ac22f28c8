"""PEARL and PEARL-ft at meta-test time on one target task (``dcmrl adapt --meta PEARL_RUN``).

1. **Conditioning** (SiMPL's protocol, as for every meta-learner here): ``condition_episodes``
   episodes in prior mode, a fresh ``c ~ N(0, I)`` per episode, all in lockstep.
2. **Task inference**: the posterior over *all* conditioning transitions (product of the encoder's
   per-transition Gaussians, up to ``posterior_transitions`` of them); its mean is the context,
   fixed for the rest of the run. The encoder is frozen.
3. Then either **PEARL** (``fine_tune=False``, ``--no-fine-tune``): the meta-trained policy acts with
   that context and nothing is updated (what the papers plot as PEARL); or **PEARL-ft**: SAC
   fine-tuning of the actor, the Q-functions and the temperature, starting from their meta-trained
   values, on a replay buffer that starts with the conditioning transitions.

``from_scratch=True`` (``--from-scratch``) is the control: the same SAC learner and networks freshly
initialised from the seed, no conditioning, a zero context: SAC without meta-training.

``episodes.csv`` has the common schema (``episode, env_steps, return, success[, subtasks],
conditioning``); ``checkpoint.pt`` is written after conditioning and every ``checkpoint_every``
episodes, and ``resume=True`` continues exactly. In the maze, ``trajectories.npz`` keeps every
episode's positions every 10 steps.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from dcmrl_agent.baselines.pearl.buffers import collect_primitive
from dcmrl_agent.baselines.pearl.config import STAGE as PEARL_STAGE
from dcmrl_agent.baselines.pearl.config import PearlAdaptConfig, PearlConfig, method_of
from dcmrl_agent.baselines.pearl.losses import sac_losses
from dcmrl_agent.baselines.pearl.model import PearlAgent, load_pearl_agent, product_of_gaussians, transition_features
from dcmrl_agent.common.checkpoint import CheckpointError, load_config_json
from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.common.config import ConfigError, from_dict
from dcmrl_agent.common.envs import FixedTask, domain_of_env, make_env
from dcmrl_agent.common.nets import fast_adam_kwargs, polyak_update_
from dcmrl_agent.common.run import EpisodeLog, Run, adapt_record
from dcmrl_agent.common.utils import resolve_device
from dcmrl_agent.rl.replay import ReplayBuffer

STAGE = "adapt"
#: what a resumable PEARL adaptation checkpoint holds (besides the generators)
RESUME_KEYS = ("agent", "optimizer", "buffer", "context", "episode", "env_steps", "trajectories")


@torch.no_grad()
def infer_posterior(
    agent: PearlAgent, episodes: list[EpisodeResult], max_transitions: int, generator: torch.Generator
) -> torch.Tensor:
    """The posterior mean ``(latent,)`` over the episodes' transitions (product of Gaussians)."""
    feats = torch.cat(
        [
            transition_features(e.obs, np.tanh(e.skills), e.rewards, e.next_obs)
            for e in episodes
            if e.high_level_steps > 0
        ]
    )
    if 0 < max_transitions < feats.shape[0]:
        feats = feats[torch.randperm(feats.shape[0], generator=generator)[:max_transitions].sort().values]
    dev = next(agent.parameters()).device
    mean, _ = product_of_gaussians(*agent.encoder.factors(feats.to(dev)))
    return mean


@dataclass(frozen=True)
class PearlAdaptResult:
    out_dir: str
    method: str
    context: list[float]
    condition_success: float
    after_success: float
    episodes: int


def meta_trained_config(meta_dir: str) -> tuple[PearlConfig, dict[str, Any]]:
    """The config and ``config.json`` record of a PEARL run (its checkpoint is not read: the from-scratch control).

    Raises:
        CheckpointError: not a PEARL run.
    """
    record = load_config_json(meta_dir)
    if record.get("stage") != PEARL_STAGE:
        raise CheckpointError(f"{meta_dir!r} is a {record.get('stage')!r} run, not a {PEARL_STAGE!r} run")
    return from_dict(PearlConfig, record["config"]), record


def finetune_optimizer(agent: PearlAgent, config: PearlAdaptConfig) -> Optional[torch.optim.Optimizer]:
    """PEARL-ft: unfreeze the actor, the critic and (when meta-training learned it) the temperature, and
    return their Adam optimiser; PEARL (``fine_tune=False``): ``None``, nothing is trained."""
    if not config.fine_tune:
        return None
    meta_cfg = agent.config
    trained = [agent.actor, agent.critic]
    for module in trained:
        module.requires_grad_(True)
    agent.log_alpha.requires_grad_(meta_cfg.learn_temperature)
    params = [p for m in trained for p in m.parameters()] + ([agent.log_alpha] if meta_cfg.learn_temperature else [])
    return torch.optim.Adam(params, lr=config.lr or meta_cfg.lr, **fast_adam_kwargs(next(agent.parameters()).device))


def finetune_updates(
    agent: PearlAgent, buffer: ReplayBuffer, optimizer: torch.optim.Optimizer, ctx_row: torch.Tensor,
    config: PearlAdaptConfig, n_updates: int, gen: torch.Generator,
) -> None:  # fmt: skip
    """``n_updates`` SAC steps (actor, critics, temperature) with the context ``ctx_row`` fixed."""
    agent.train()
    for _ in range(n_updates):
        b = buffer.sample(config.batch_size, gen)
        out = sac_losses(agent, b.obs[None], b.actions[None], b.rewards[None], b.next_obs[None], b.terminated[None], ctx_row, gen)
        optimizer.zero_grad(set_to_none=True)
        (out["critic"] + out["actor"] + out["alpha"]).backward()
        optimizer.step()
        polyak_update_(agent.critic_target, agent.critic, agent.config.tau)
    agent.eval()


def add_episodes(buffer: ReplayBuffer, episodes: Sequence[EpisodeResult]) -> None:
    """Store episodes of primitive actions (the collector's pre-tanh samples squashed) in ``buffer``."""
    for ep in episodes:
        if ep.high_level_steps:
            buffer.add_batch(ep.obs, np.tanh(ep.skills), ep.rewards, ep.next_obs, ep.terminated)


def save_pearl_adapt_checkpoint(
    run: Run, agent: PearlAgent, optimizer: Optional[torch.optim.Optimizer], buffer: ReplayBuffer, context: torch.Tensor,
    log: EpisodeLog,
) -> None:  # fmt: skip
    """Everything a PEARL adaptation run needs to continue exactly (:data:`RESUME_KEYS`)."""
    run.save(
        agent=agent.state_dict(), optimizer=optimizer.state_dict() if optimizer is not None else {},
        buffer=buffer.state_dict(), context=context.cpu(), **log.state(),
    )  # fmt: skip


def adapt_pearl(
    config: PearlAdaptConfig,
    meta_dir: str | os.PathLike[str],
    env_id: str,
    task: int,
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    progress_bar: bool = True,
    resume: bool = False,
    env_kwargs: Optional[Mapping[str, Any]] = None,
) -> PearlAdaptResult:
    """Condition PEARL on task ``task`` of ``env_id``, then act (PEARL) or fine-tune (PEARL-ft); write ``episodes.csv``.

    Args:
        env_kwargs: ``gym.make`` keyword arguments of the target env (default: the meta-training run's).

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: ``meta_dir`` is not a PEARL run, or the run to resume differs.
        ConfigError: ``env_id`` of another domain, or an unknown id.
        ValueError: ``task`` out of range.
    """
    out_dir, meta_dir = os.fspath(out_dir), os.fspath(meta_dir)
    dev = resolve_device(device)
    run = Run(out_dir, resume, seed)
    if config.from_scratch:
        meta_cfg, record = meta_trained_config(meta_dir)
    else:
        agent, record = load_pearl_agent(meta_dir, dev)
        meta_cfg = agent.config
    if meta_cfg.domain != domain_of_env(env_id) or config.domain != domain_of_env(env_id):
        raise ConfigError(
            f"{env_id!r} is a {domain_of_env(env_id)} env; the PEARL run / adaptation config are for {meta_cfg.domain} / {config.domain}"
        )
    kwargs = dict(record.get("env_kwargs", {}) if env_kwargs is None else env_kwargs)
    max_steps = config.max_episode_steps or meta_cfg.max_episode_steps
    n_cond = max(config.condition_episodes, 0)
    envs = run.own([FixedTask(make_env(env_id, max_steps, kwargs), task) for _ in range(max(n_cond, 1))])
    if config.from_scratch:  # the control: the same networks, freshly initialised from the seed
        obs_dim, action_dim = int(envs[0].observation_space.shape[0]), int(envs[0].action_space.shape[0])
        agent = PearlAgent(meta_cfg, obs_dim, action_dim, torch.Generator().manual_seed(seed)).to(dev)
    method = method_of(config)
    with run:  # closes the envs, the log and the bar
        run.start(adapt_record(STAGE, method, meta_dir, env_id, task, seed, config, kwargs))
        state = run.resume_state(RESUME_KEYS, map_location=dev)
        log = EpisodeLog(run, env_id, keep_trajectories=meta_cfg.domain == "maze", trajectory_every=10, state=state)

        # ---- 1. conditioning in prior mode, 2. the posterior mean as the fixed context
        agent.eval()
        agent.requires_grad_(False)
        cond: list[EpisodeResult] = []
        if state is None and n_cond:
            prior_ctx = torch.randn((n_cond, meta_cfg.latent_dim), generator=run.gen).to(dev)
            cond = collect_primitive(envs[:n_cond], agent, prior_ctx, run.env_seeds(n_cond), None, max_steps, dev)
            for ep in cond:
                log.write(ep, True)
        context = run.fixed_context(
            state, cond, lambda: infer_posterior(agent, cond, config.posterior_transitions, run.gen), meta_cfg.latent_dim, dev
        )
        ctx_row = context.detach()[None]

        # ---- 3. act with the context fixed; PEARL-ft also fine-tunes actor, critics and temperature
        buffer = ReplayBuffer(agent.obs_dim, agent.action_dim, config.buffer_size, dev)
        optimizer = finetune_optimizer(agent, config)
        if optimizer is not None:
            add_episodes(buffer, cond)  # the fine-tuning buffer starts with the conditioning transitions
        if state is not None:
            agent.load_agent_state(state["agent"])
            if optimizer is not None:
                optimizer.load_state_dict(state["optimizer"])
            buffer.load_state_dict(state["buffer"])
        else:
            save_pearl_adapt_checkpoint(run, agent, optimizer, buffer, context, log)
        deterministic = config.deterministic and not config.fine_tune
        for _ in run.finetune_episodes(
            log, n_cond, config.episodes, config.checkpoint_every, f"{method} task {task}", progress_bar,
            lambda: save_pearl_adapt_checkpoint(run, agent, optimizer, buffer, context, log),
        ):  # fmt: skip
            (ep,) = collect_primitive(envs[:1], agent, ctx_row, run.env_seeds(1), None, max_steps, dev, deterministic)
            log.write(ep, False)
            if optimizer is not None and ep.high_level_steps:
                add_episodes(buffer, [ep])
                if len(buffer) >= max(config.learning_starts, 1):
                    finetune_updates(agent, buffer, optimizer, ctx_row, config, int(round(ep.length * config.updates_per_step)), run.gen)
    run.write_npz("trajectories.npz", log.trajectories)
    return PearlAdaptResult(
        out_dir=out_dir, method=method, context=[float(x) for x in context.tolist()],
        condition_success=log.success_rate(0, n_cond) if n_cond and len(log.successes) >= n_cond else float("nan"),
        after_success=log.success_rate(-config.episodes) if config.episodes and log.successes else float("nan"),
        episodes=log.episode,
    )  # fmt: skip
