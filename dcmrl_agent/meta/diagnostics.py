"""Does the inferred task context carry the task? Diagnostics written into every meta-training run.

Three measurements, each cheap next to an epoch's updates:

* :func:`rewarded_share`: the share of posterior-mode conditioning sets that hold at least one
  rewarded transition. In the maze a successful episode ends at the goal, so it holds exactly one
  rewarded high-level transition; a set without one cannot say where the goal is.
* the share of the update's actor-critic task batches that hold a rewarded transition
  (``diag/rewarded_batches``, also :func:`rewarded_share`): the critic learns where a goal is only
  from those, and the encoder learns only through the critic.
* :func:`context_probe`: the episodes of each task's encoder buffer are split in two halves
  (alternately: episodes 0, 2, 4, ... and 1, 3, 5, ...); ``sets_per_task`` posterior-mode sets drawn
  from the first half make the task's centroid (the mean of their context means), as many sets drawn
  from the second half are held back and classified by the nearest centroid (Euclidean).
  ``probe_accuracy`` is the share of held-back sets given their own task; chance is ``1 / tasks``.
  The halves share no episode, so the probe cannot recognise a task by the particular trajectories
  in its buffer (sets drawn from one pool of transitions are told apart by any encoder, a random
  one included): prior-mode episodes are drawn alike on every task, and only where they reach the
  goal tells the tasks apart. A task whose buffer holds a single episode draws both from it. The
  same pass gives each task's encoder KL to ``N(0, I)`` (the mean over its sets), the context's
  own measure of how much it says.
* posterior-mode vs prior-mode training success, already in ``progress.csv``
  (``posterior_success``, ``prior_success``): a context that steers makes the first higher.

The probe draws from a generator of its own, seeded from the run's seed and the epoch, so it
changes nothing the training does (the same seed gives the same training with or without it).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from dcmrl_agent.common.nets import kl_to_standard_normal
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.buffers import TaskBuffers

#: the diagnostics' columns in ``progress.csv`` (in this order)
DIAGNOSTIC_FIELDS = (
    "diag/rewarded_sets",
    "diag/rewarded_batches",
    "diag/probe_accuracy",
    "diag/encoder_kl_mean",
    "diag/encoder_kl_min",
    "diag/encoder_kl_max",
)


def reward_column(obs_dim: int, latent_dim: int) -> int:
    """Index of the reward in a transition feature ``(s, z, r, done, s')``."""
    return obs_dim + latent_dim


def rewarded_share(sets: torch.Tensor, column: int) -> torch.Tensor:
    """Share of the sets ``(T, n, feat)`` with at least one transition whose reward is > 0 (a 0-dim tensor; NaN for T = 0)."""
    if sets.shape[0] == 0:
        return torch.tensor(float("nan"))
    return (sets[..., column] > 0).any(dim=1).float().mean()


def probe_generator(seed: int, epoch: int) -> torch.Generator:
    """The probe's own generator for ``epoch`` of a run seeded ``seed`` (the training's generators are left alone)."""
    return torch.Generator().manual_seed(1_000_003 * (seed + 1) + epoch)


@torch.no_grad()
def context_probe(
    agent: MetaAgent,
    buffers: TaskBuffers,
    task_ids: Sequence[int],
    set_size: int,
    sets_per_task: int,
    generator: torch.Generator,
) -> dict[str, object]:
    """Nearest-centroid accuracy of the posterior means, and the encoder's KL to ``N(0, I)`` per task.

    Args:
        agent: the meta-learner (its encoder is run in whatever mode it is in; the caller sets eval).
        buffers: the tasks' encoder buffers (every task must hold at least one transition).
        task_ids: the tasks probed.
        set_size: transitions per set (the run's ``posterior_transitions``).
        sets_per_task: sets per task for the centroid, and as many again held back (>= 1).
        generator: draws the sets (see :func:`probe_generator`).

    Returns:
        ``{"diag/probe_accuracy", "diag/encoder_kl_mean", "diag/encoder_kl_min", "diag/encoder_kl_max"}``
        as floats and ``"per_task_kl"``: a list of one KL per task of ``task_ids``.
    """
    if sets_per_task < 1:
        raise ValueError(f"sets_per_task must be >= 1, got {sets_per_task}")
    means, kls = [], []
    for k in task_ids:
        episodes = buffers.enc[int(k)]
        if not episodes:
            raise RuntimeError(f"task {k} has an empty encoder buffer")
        halves = [torch.cat(episodes[0::2]), torch.cat(episodes[1::2]) if len(episodes) > 1 else torch.cat(episodes)]
        sets = torch.stack([
            half[torch.randint(0, half.shape[0], (set_size,), generator=generator).to(half.device)]
            for half in halves for _ in range(sets_per_task)
        ])  # fmt: skip
        mean, log_std = agent.encoder(sets)
        means.append(mean)
        kls.append(kl_to_standard_normal(mean, log_std).mean())
    m = torch.stack(means)  # (tasks, n_sets, ctx)
    centroids = m[:, :sets_per_task].mean(1)  # (tasks, ctx)
    held = m[:, sets_per_task:]  # (tasks, sets_per_task, ctx)
    dist = torch.cdist(held.reshape(-1, m.shape[-1]), centroids)  # (tasks * sets_per_task, tasks)
    truth = torch.arange(len(task_ids)).repeat_interleave(sets_per_task)
    accuracy = float((dist.argmin(1).cpu() == truth).float().mean())
    kl = torch.stack(kls).cpu()
    return {
        "diag/probe_accuracy": accuracy,
        "diag/encoder_kl_mean": float(kl.mean()),
        "diag/encoder_kl_min": float(kl.min()),
        "diag/encoder_kl_max": float(kl.max()),
        "per_task_kl": [float(v) for v in kl],
    }
