"""PEARL (Rakelly et al. 2019) meta-trained on primitive actions: no skills, no offline data.

What is trained, on a family of meta-training tasks (oyster, the reference implementation, where
the DCMRL / SiMPL papers are silent):

* a task encoder ``q(c | X)``: an MLP over single transitions ``(s, a, r, s')`` giving a Gaussian per
  transition (mean, variance = softplus), combined over a context set by a **product of Gaussians**
  (:func:`product_of_gaussians`); its KL to ``N(0, I)`` (summed over the tasks of an update, as
  oyster's ``compute_kl_div``) is weighted by ``kl_weight`` (oyster 0.1; 1.0 for sparse tasks);
* SAC with entropy regularisation on the raw actions: a tanh-squashed Gaussian actor
  ``pi(a | s, sg[c])``, twin Q-functions ``Q(s, a, c)`` (an :class:`~dcmrl_agent.common.nets.EnsembleMLP`;
  their loss also trains the encoder) with a Polyak-averaged target, and a learnable temperature
  ``alpha`` steered toward ``target_entropy_per_dim * action_dim`` (SAC v2; oyster keeps alpha = 1
  and scales rewards by 5 instead, see ``docs/fidelity.md``).

One context sample per task per update (oyster's ``task_z``), shared by its ``batch_size``
transitions; the context set (``context_batch`` transitions) comes from the task's *encoder
buffer*, the actor-critic batch from its RL buffer.

Collection (oyster's ``collect_data``): a warm-up of ``initial_episodes`` prior-mode episodes on
every task, then per epoch ``tasks_per_epoch`` tasks, each with its encoder buffer cleared,
``prior_episodes`` in prior mode (``c ~ N(0, I)`` per episode; they fill the encoder buffer and the
RL buffer) and ``posterior_episodes`` in posterior mode (``c ~ q(c | X)``, ``X`` drawn from the
fresh encoder buffer; RL buffer only), then ``updates_per_epoch`` gradient steps. Episodes of all
tasks run in lockstep through :func:`~dcmrl_agent.common.collect.collect_episodes` with horizon 1:
the collector samples the pre-tanh Gaussian ``u`` and the "skill policy" is ``tanh`` (no skill env).

A run directory holds ``config.json`` (stage ``baseline-pearl``), ``progress.csv`` (one row per
epoch) and ``checkpoint.pt`` (model, optimiser, every buffer, both generators); ``resume=True``
continues exactly.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any, Optional

import torch

from dcmrl_agent.baselines.pearl.buffers import PearlBuffers, collect_primitive
from dcmrl_agent.baselines.pearl.config import STAGE, PearlConfig
from dcmrl_agent.baselines.pearl.losses import PearlBatch, pearl_losses
from dcmrl_agent.baselines.pearl.model import PearlAgent
from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.common.config import ConfigError, to_dict
from dcmrl_agent.common.envs import domain_of_env, make_env
from dcmrl_agent.common.nets import (
    fast_adam_kwargs,
    rsample,
    update_and_track,
)
from dcmrl_agent.common.run import EpochsResult, Run, end_epoch, mean_of, stop_epoch
from dcmrl_agent.common.utils import resolve_device

#: what a resumable PEARL checkpoint holds (besides the generators)
RESUME_KEYS = ("agent", "optimizer", "buffers", "epoch", "env_steps", "episodes", "updates")


# ------------------------------------------------------------------------------------ training loop
def progress_fields() -> list[str]:
    return [
        "epoch", "env_steps", "episodes", "updates", "prior_return", "prior_success", "posterior_return", "posterior_success",
        "loss/critic", "loss/actor", "loss/alpha", "loss/kl", "kl", "entropy", "temperature", "q", "time_s",
    ]  # fmt: skip


def run_record(
    config: PearlConfig,
    env_id: str,
    seed: int,
    task_ids: Sequence[int],
    preset: Optional[str],
    env_kwargs: Mapping[str, Any],
) -> dict[str, Any]:
    record = {
        "stage": STAGE,
        "method": "pearl",
        "preset": preset,
        "env": env_id,
        "seed": seed,
        "task_ids": list(task_ids),
        "config": to_dict(config),
    }
    if env_kwargs:
        record["env_kwargs"] = dict(env_kwargs)
    return record


class PearlResult(EpochsResult):
    """What :func:`meta_train_pearl` returns."""


def pearl_tasks(env_id: str, config: PearlConfig, env_kwargs: Mapping[str, Any]) -> tuple[list[int], int, int]:
    """The task ids trained on (the first ``config.tasks`` of the family), the observation and the action sizes."""
    probe = make_env(env_id, config.max_episode_steps, env_kwargs)
    n_family = len(probe.unwrapped.tasks)
    obs_dim, action_dim = int(probe.observation_space.shape[0]), int(probe.action_space.shape[0])
    probe.close()
    n_tasks = n_family if config.tasks <= 0 else min(config.tasks, n_family)
    return list(range(n_tasks)), obs_dim, action_dim


def collect_jobs(
    envs: Sequence[Any], agent: PearlAgent, buffers: PearlBuffers, jobs: Sequence[tuple[int, str]], run: Run
) -> list[tuple[int, str, EpisodeResult]]:
    """One episode per (task, mode) job in one lockstep batch, stored in the task's buffers; mode ``"prior"``
    (``c ~ N(0, I)``; encoder and RL buffers) or ``"post"`` (``c ~ q(c | X)``; RL buffer only)."""
    config, dev, gen = agent.config, next(agent.parameters()).device, run.gen
    with torch.no_grad():
        contexts = torch.randn((len(jobs), config.latent_dim), generator=gen).to(dev)
        post = [j for j, (_, m) in enumerate(jobs) if m == "post"]
        if post:
            sets = torch.stack([buffers.context(jobs[j][0], config.context_batch, gen) for j in post])
            contexts[post] = rsample(*agent.encoder(sets), gen)
    results = collect_primitive(
        envs[: len(jobs)], agent, contexts, run.env_seeds(len(jobs)), [{"task_id": k} for k, _ in jobs], config.max_episode_steps, dev
    )
    for (k, m), ep in zip(jobs, results):
        buffers.add(k, ep, to_encoder=m == "prior")
    return [(k, m, r) for (k, m), r in zip(jobs, results)]


def sample_batch(agent: PearlAgent, buffers: PearlBuffers, n_tasks: int, run: Run) -> PearlBatch:
    """``meta_batch`` tasks (with replacement, as oyster), their context sets and RL batches."""
    config = agent.config
    tasks = run.rng.integers(0, n_tasks, size=config.meta_batch)
    ctx = torch.stack([buffers.context(int(k), config.context_batch, run.gen) for k in tasks])
    bs = [buffers.rl[int(k)].sample(config.batch_size, run.gen) for k in tasks]
    return PearlBatch(ctx, *(torch.stack([getattr(b, f) for b in bs]) for f in ("obs", "actions", "rewards", "next_obs", "terminated")))


def epoch_means(results: Sequence[tuple[int, str, EpisodeResult]], sums: Mapping[str, torch.Tensor], n_updates: int) -> dict[str, float]:
    """The return / success columns of each mode and the mean losses of an epoch (NaN where absent)."""
    row = {}
    for name, mode in (("prior", "prior"), ("posterior", "post")):
        row[f"{name}_return"] = mean_of(ep.ret for _, m, ep in results if m == mode)
        row[f"{name}_success"] = mean_of(ep.success for _, m, ep in results if m == mode)
    row.update({f"loss/{k}": float(sums[k]) / n_updates for k in ("critic", "actor", "alpha") if k in sums})
    for column, key in (("loss/kl", "kl_loss"), ("kl", "kl"), ("entropy", "entropy"), ("q", "q")):
        row[column] = float(sums[key]) / n_updates if key in sums else float("nan")
    return row


def meta_train_pearl(
    config: PearlConfig,
    env_id: str,
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    device: str | torch.device = "auto",
    resume: bool = False,
    max_epochs: Optional[int] = None,
    progress_bar: bool = True,
    preset: Optional[str] = None,
    env_kwargs: Optional[Mapping[str, Any]] = None,
) -> PearlResult:
    """Meta-train PEARL on the tasks of ``env_id``; write ``config.json``, ``progress.csv``, ``checkpoint.pt``.

    Args:
        env_kwargs: passed to ``gym.make`` (e.g. ``{"reward_type": "dense", "layout": ...}``), recorded in ``config.json``.
        max_epochs: stop (with a checkpoint) after this many epochs in total.

    Raises:
        FileExistsError: ``out_dir`` holds a run and ``resume`` is False.
        CheckpointError: resuming with other settings, or a broken checkpoint.
        ConfigError: an unknown env id, or a config of another domain.
    """
    out_dir = os.fspath(out_dir)
    env_kwargs = dict(env_kwargs or {})
    dev = resolve_device(device)
    if config.domain != domain_of_env(env_id):
        raise ConfigError(f"the config is for the {config.domain} domain, but {env_id!r} is a {domain_of_env(env_id)} env")
    run = Run(out_dir, resume, seed)
    task_ids, obs_dim, action_dim = pearl_tasks(env_id, config, env_kwargs)
    n_tasks = len(task_ids)
    # nothing in the loop depends on the number of epochs: a finished run continues to more
    run.start(run_record(config, env_id, seed, task_ids, preset, env_kwargs), may_differ=("config.epochs",))

    agent = PearlAgent(config, obs_dim, action_dim, run.gen).to(dev)
    optimizer = torch.optim.Adam(agent.trainable(), lr=config.lr, **fast_adam_kwargs(dev))
    buffers = PearlBuffers(n_tasks, obs_dim, action_dim, config, dev)
    epoch = env_steps = episodes = updates = 0
    state = run.resume_state(RESUME_KEYS, map_location=dev)
    if state is not None:
        agent.load_agent_state(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        buffers.load_state_dict(state["buffers"])
        epoch, env_steps, episodes, updates = (int(state[k]) for k in ("epoch", "env_steps", "episodes", "updates"))
    progress = run.log("progress.csv", progress_fields(), "epoch", epoch)
    per_batch = max(
        n_tasks * config.initial_episodes, min(config.tasks_per_epoch, n_tasks) * max(config.prior_episodes, config.posterior_episodes), 1
    )
    envs = run.own([make_env(env_id, config.max_episode_steps, env_kwargs) for _ in range(per_batch)])
    stop_at = stop_epoch(config.epochs, max_epochs)
    bar = run.progress_bar(config.epochs, epoch, "pearl", "epoch", progress_bar)
    last_row: dict[str, Any] = {}
    with run:  # closes the envs, the log and the bar
        if state is None:  # the warm-up: initial_episodes prior-mode episodes on every task
            warm = [(k, "prior") for _ in range(config.initial_episodes) for k in task_ids]
            for _k, _m, ep in collect_jobs(envs, agent, buffers, warm, run) if warm else []:
                env_steps, episodes = env_steps + ep.length, episodes + 1
            save_pearl_checkpoint(run, agent, optimizer, buffers, epoch, env_steps, episodes, updates)
        while epoch < stop_at:
            # ---- collect (oyster's collect_data): chosen tasks, encoder buffers cleared, prior then posterior mode
            chosen = run.rng.choice(n_tasks, size=min(config.tasks_per_epoch, n_tasks), replace=False).tolist()
            if config.clear_encoder_buffer and config.prior_episodes > 0:
                for k in chosen:
                    buffers.clear_encoder(k)
            results = collect_jobs(envs, agent, buffers, [(k, "prior") for _ in range(config.prior_episodes) for k in chosen], run)
            if config.posterior_episodes > 0:
                results += collect_jobs(envs, agent, buffers, [(k, "post") for _ in range(config.posterior_episodes) for k in chosen], run)
            for _k, _m, ep in results:
                env_steps, episodes = env_steps + ep.length, episodes + 1

            # ---- update
            sums: dict[str, torch.Tensor] = {}
            agent.train()
            for _ in range(config.updates_per_epoch):
                stats = pearl_losses(agent, sample_batch(agent, buffers, n_tasks, run), run.gen)
                update_and_track(optimizer, stats, agent.critic_target, agent.critic, config.tau, sums)
                updates += 1
            epoch += 1

            # ---- progress row
            row = {
                "epoch": epoch, "env_steps": env_steps, "episodes": episodes, "updates": updates,
                **epoch_means(results, sums, max(config.updates_per_epoch, 1)),
                "temperature": float(agent.log_alpha.detach().exp()), "time_s": round(run.elapsed(), 3),
            }  # fmt: skip
            last_row = row
            postfix = {"post": f"{row['posterior_return']:.3g}", "prior": f"{row['prior_return']:.3g}"}
            if end_epoch(progress, bar, row, epoch, stop_at, config.checkpoint_every, **postfix):
                save_pearl_checkpoint(run, agent, optimizer, buffers, epoch, env_steps, episodes, updates)
    return PearlResult(out_dir, epoch, config.epochs, last_row)


def save_pearl_checkpoint(
    run: Run, agent: PearlAgent, optimizer: torch.optim.Optimizer, buffers: PearlBuffers, epoch: int, env_steps: int,
    episodes: int, updates: int,
) -> None:  # fmt: skip
    """Everything a PEARL run needs to continue exactly (:data:`RESUME_KEYS`, the generators, the clock)."""
    run.save(
        agent=agent.state_dict(), optimizer=optimizer.state_dict(), buffers=buffers.state_dict(), epoch=epoch,
        env_steps=env_steps, episodes=episodes, updates=updates,
    )  # fmt: skip


