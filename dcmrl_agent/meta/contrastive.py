"""Contrastive task contexts of DCMRL: two-stage positive sampling, negatives from other tasks, triplet loss.

Two-stage sampling (for each anchor, from a per-task store of trajectories in time order):

1. draw one trajectory of the anchor's task (uniformly among its trajectories with at least
   ``subsample_size`` transitions) and in it one contiguous *segment* of ``segment_length``
   transitions (the whole trajectory when it is shorter), its start uniform;
2. draw two independent order-preserving sub-samples of that segment (sorted random subsets of
   ``subsample_size`` distinct time indices): the *anchor* and the *positive*.

The *negative* comes from another task (uniform over the other eligible tasks, never the anchor's)
by the same procedure, with one sub-sample of its segment, so anchors, positives and negatives
have the same temporal structure and differ only in their task.

All randomness comes from an explicit ``np.random.Generator``. :func:`sample_triplets` works on
trajectory lengths only and returns indices (:class:`TripletIndices`); :func:`gather_transitions`
turns them into ``(batch, subsample_size, feat)`` arrays for the encoder; :class:`TwoStageSampler`
bundles both around one store.

:func:`cosine_triplet_loss` is ``mean(max(0, margin - cos(anchor, positive) + cos(anchor, negative)))``
(margin 1.0 as in the public code).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, Optional, Union

import numpy as np
import torch
import torch.nn.functional as F

ArrayLike = Union[np.ndarray, torch.Tensor]
#: a per-task store of trajectories: ``store[task][trajectory]`` is an array ``(T, feat)`` in time order
TrajectoryStore = Sequence[Sequence[ArrayLike]]


# ----------------------------------------------------------------------------------- triplet loss
def cosine_triplet_loss(
    anchor: torch.Tensor,
    positive: torch.Tensor,
    negative: torch.Tensor,
    margin: float = 1.0,
    reduction: Literal["mean", "sum", "none"] = "mean",
    eps: float = 1e-8,
) -> torch.Tensor:
    """Triplet loss on cosine similarity: ``max(0, margin - cos(a, p) + cos(a, n))`` per row.

    Args:
        anchor, positive, negative: ``(..., e)`` task contexts (e.g. posterior means or samples).
        margin: required gap between the anchor-positive and anchor-negative similarities.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` (shape ``(...)``).
        eps: guards the cosine against zero vectors (as in :func:`torch.nn.functional.cosine_similarity`).
    """
    pos = F.cosine_similarity(anchor, positive, dim=-1, eps=eps)
    neg = F.cosine_similarity(anchor, negative, dim=-1, eps=eps)
    loss = torch.clamp(margin - pos + neg, min=0.0)
    if reduction == "mean":
        return loss.mean()
    if reduction == "sum":
        return loss.sum()
    if reduction == "none":
        return loss
    raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


def averaged_triplet_loss(
    anchor: torch.Tensor, positive: torch.Tensor, negatives: torch.Tensor, margin: float = 1.0, eps: float = 1e-8
) -> torch.Tensor:
    """The public DCMRL code's triplet loss: every anchor against every negative, similarities averaged.

    ``mean_a max(0, margin - cos(a, p_a) + mean_n cos(a, n))`` for anchors and positives ``(A, e)``
    and negatives ``(N, e)`` shared by all anchors.
    """
    pos = F.cosine_similarity(anchor, positive, dim=-1, eps=eps)  # (A,)
    neg = F.cosine_similarity(anchor[None], negatives[:, None], dim=-1, eps=eps).mean(0)  # (N, A) -> (A,)
    return torch.clamp(margin - pos + neg, min=0.0).mean()


def sample_code_sets(
    store: Sequence[Optional[torch.Tensor]],
    n_anchors: int,
    n_negatives: int,
    pool: int,
    size: int,
    rng: np.random.Generator,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, np.ndarray]:
    """Anchor, positive and negative sets as the public DCMRL code draws them.

    For each of ``n_anchors`` tasks drawn with replacement: ``pool`` transitions drawn with
    replacement from the task's whole encoder buffer, then the anchor and the positive as two sorted
    draws (with replacement) of ``size`` of them. ``n_negatives`` sets of ``size`` transitions drawn
    with replacement, each from a task outside the anchor tasks (drawn with replacement). When the
    anchors cover every task (few tasks), one random task is kept out of the anchors first.

    Args:
        store: per task, its encoder buffer ``(n_t, feat)`` (``None`` or empty: not eligible).
        rng: every random choice.

    Returns:
        ``(anchor (A, size, feat), positive (A, size, feat), negative (N, size, feat), anchor_tasks (A,))``.
    """
    eligible = np.array([k for k, t in enumerate(store) if t is not None and t.shape[0] > 0])
    if len(eligible) < 2:
        raise ValueError(f"contrastive sets need at least 2 tasks with encoder transitions, got {len(eligible)}")
    anchors = rng.choice(eligible, size=n_anchors, replace=True)
    outside = np.setdiff1d(eligible, anchors)
    if len(outside) == 0:  # keep one task for the negatives
        keep = rng.choice(eligible)
        others = eligible[eligible != keep]
        hit = anchors == keep
        anchors[hit] = rng.choice(others, size=int(hit.sum()), replace=True)
        outside = np.setdiff1d(eligible, anchors)

    def draw(task: int, n: int) -> np.ndarray:
        return rng.integers(0, store[task].shape[0], size=n)  # type: ignore[union-attr]

    a_sets, p_sets = [], []
    for task in anchors:
        idx = draw(int(task), pool)
        a_sets.append(store[task][np.sort(idx[rng.integers(0, pool, size=size)])])  # type: ignore[index]
        p_sets.append(store[task][np.sort(idx[rng.integers(0, pool, size=size)])])  # type: ignore[index]
    negs = [store[t][np.sort(draw(int(t), size))] for t in rng.choice(outside, size=n_negatives, replace=True)]  # type: ignore[index]
    return torch.stack(a_sets), torch.stack(p_sets), torch.stack(negs), anchors


# ------------------------------------------------------------------------------------ the sampler
@dataclass(frozen=True)
class TripletIndices:
    """Where the anchors, positives and negatives of one batch of ``B`` triplets lie in the store.

    Every array is int64. ``store[anchor_task[b]][anchor_traj[b]][anchor[b]]`` is anchor ``b``'s set
    of ``n = subsample_size`` transitions (time indices increasing), likewise ``positive`` (same
    task, trajectory and segment) and ``negative`` (in ``negative_task[b]`` != ``anchor_task[b]``).

    Attributes:
        anchor_task, anchor_traj: ``(B,)`` the anchor's task and trajectory.
        segment_start, segment_length: ``(B,)`` the anchor's segment ``[start, start + length)``.
        anchor, positive: ``(B, n)`` sorted time indices inside that segment.
        negative_task, negative_traj: ``(B,)``.
        negative_segment_start, negative_segment_length: ``(B,)`` the negative's segment.
        negative: ``(B, n)`` sorted time indices inside the negative's segment.
    """

    anchor_task: np.ndarray
    anchor_traj: np.ndarray
    segment_start: np.ndarray
    segment_length: np.ndarray
    anchor: np.ndarray
    positive: np.ndarray
    negative_task: np.ndarray
    negative_traj: np.ndarray
    negative_segment_start: np.ndarray
    negative_segment_length: np.ndarray
    negative: np.ndarray

    def __len__(self) -> int:
        return int(self.anchor_task.shape[0])


def _as_lengths(lengths: Sequence[Sequence[int]] | Sequence[np.ndarray]) -> list[np.ndarray]:
    return [np.asarray(task_lengths, dtype=np.int64).reshape(-1) for task_lengths in lengths]


def _subsample(start: np.ndarray, length: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
    """``(B, size)`` sorted distinct time indices in ``[start, start + length)``, one row per segment."""
    max_length = int(length.max())
    keys = rng.random((start.shape[0], max_length))
    keys[np.arange(max_length)[None, :] >= length[:, None]] = np.inf  # outside the segment
    offsets = np.sort(np.argsort(keys, axis=1, kind="stable")[:, :size], axis=1)
    return start[:, None] + offsets


class _Segments:
    """Stage one for a batch of task ids: a trajectory each, and a segment in it."""

    def __init__(self, lengths: list[np.ndarray], subsample_size: int, segment_length: int) -> None:
        self.lengths = lengths
        self.eligible = [np.flatnonzero(t >= subsample_size) for t in lengths]
        self.segment_length = segment_length

    def draw(self, tasks: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(trajectory, segment start, segment length)``, each ``(B,)``, for the task ids ``tasks``."""
        counts = np.array([self.eligible[t].size for t in tasks.tolist()], dtype=np.int64)
        pick = rng.integers(0, counts)
        traj = np.array([self.eligible[t][k] for t, k in zip(tasks.tolist(), pick.tolist())], dtype=np.int64)
        total = np.array([self.lengths[t][j] for t, j in zip(tasks.tolist(), traj.tolist())], dtype=np.int64)
        seg_len = np.minimum(total, self.segment_length)
        start = rng.integers(0, total - seg_len + 1)
        return traj, start.astype(np.int64), seg_len


def sample_triplets(
    lengths: Sequence[Sequence[int]] | Sequence[np.ndarray],
    batch_size: int,
    segment_length: int,
    subsample_size: int,
    rng: np.random.Generator,
    anchor_tasks: Optional[Sequence[int] | np.ndarray] = None,
) -> TripletIndices:
    """Two-stage sampling of ``batch_size`` (anchor, positive, negative) index triplets.

    Args:
        lengths: ``lengths[task][trajectory]`` = number of transitions of that trajectory.
        batch_size: number of triplets ``B`` (ignored when ``anchor_tasks`` is given).
        segment_length: length of the stage-one segment (capped at the trajectory's length).
        subsample_size: transitions per anchor / positive / negative set (``<= segment_length``).
        rng: the only source of randomness.
        anchor_tasks: the anchors' tasks (e.g. the tasks of this update); default: ``B`` tasks drawn
            uniformly with replacement among the tasks that have an eligible trajectory.

    Raises:
        ValueError: bad sizes; fewer than two tasks with a trajectory of ``subsample_size``
            transitions; an anchor task without one.
    """
    if subsample_size < 1 or segment_length < subsample_size:
        raise ValueError(
            f"need 1 <= subsample_size <= segment_length, got subsample_size={subsample_size}, "
            f"segment_length={segment_length}"
        )
    lens = _as_lengths(lengths)
    segments = _Segments(lens, subsample_size, segment_length)
    eligible_tasks = np.array([i for i, e in enumerate(segments.eligible) if e.size > 0], dtype=np.int64)
    if eligible_tasks.size < 2:
        raise ValueError(
            f"contrastive sampling needs at least two tasks with a trajectory of >= {subsample_size} "
            f"transitions, found {eligible_tasks.size}"
        )
    if anchor_tasks is None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be positive, got {batch_size}")
        tasks = eligible_tasks[rng.integers(0, eligible_tasks.size, size=batch_size)]
    else:
        tasks = np.asarray(anchor_tasks, dtype=np.int64).reshape(-1)
        bad = [int(t) for t in tasks if t < 0 or t >= len(lens) or segments.eligible[t].size == 0]
        if bad:
            raise ValueError(f"anchor task(s) {sorted(set(bad))} have no trajectory of >= {subsample_size} transitions")

    if tasks.size == 0:
        raise ValueError("no anchor tasks given")
    traj, start, seg_len = segments.draw(tasks, rng)
    anchor = _subsample(start, seg_len, subsample_size, rng)
    positive = _subsample(start, seg_len, subsample_size, rng)

    # negatives: uniform over the other eligible tasks
    pos_in_eligible = np.searchsorted(eligible_tasks, tasks)
    r = rng.integers(0, eligible_tasks.size - 1, size=tasks.shape[0])
    neg_tasks = eligible_tasks[r + (r >= pos_in_eligible)]
    neg_traj, neg_start, neg_len = segments.draw(neg_tasks, rng)
    negative = _subsample(neg_start, neg_len, subsample_size, rng)
    return TripletIndices(
        anchor_task=tasks,
        anchor_traj=traj,
        segment_start=start,
        segment_length=seg_len,
        anchor=anchor,
        positive=positive,
        negative_task=neg_tasks,
        negative_traj=neg_traj,
        negative_segment_start=neg_start,
        negative_segment_length=neg_len,
        negative=negative,
    )


def gather_transitions(store: TrajectoryStore, tasks: np.ndarray, trajs: np.ndarray, times: np.ndarray) -> ArrayLike:
    """``(B, n, feat)`` = ``stack(store[tasks[b]][trajs[b]][times[b]])``, the store's array type kept."""
    rows: list[Any] = []
    for task, traj, t in zip(tasks.tolist(), trajs.tolist(), times):
        arr = store[task][traj]
        rows.append(arr[torch.as_tensor(t, device=arr.device)] if isinstance(arr, torch.Tensor) else arr[t])
    if rows and isinstance(rows[0], torch.Tensor):
        return torch.stack(rows)
    return np.stack(rows)


class TwoStageSampler:
    """Two-stage contrastive sampling from a per-task store of trajectories.

    Args:
        store: ``store[task][trajectory]`` = an array ``(T, feat)`` (numpy or torch) of transitions in
            time order (e.g. :func:`~dcmrl_agent.meta.encoder.transition_features` rows). The store is
            read, not copied: lengths are taken at construction, so build a new sampler when the
            store grows (construction only measures lengths).
        segment_length: stage-one segment length.
        subsample_size: transitions per anchor / positive / negative set.
    """

    def __init__(self, store: TrajectoryStore, segment_length: int, subsample_size: int) -> None:
        self.store = store
        self.lengths = [np.array([len(traj) for traj in task], dtype=np.int64) for task in store]
        self.segment_length, self.subsample_size = int(segment_length), int(subsample_size)

    def sample(
        self, batch_size: int, rng: np.random.Generator, anchor_tasks: Optional[Sequence[int] | np.ndarray] = None
    ) -> TripletIndices:
        """:func:`sample_triplets` on this store."""
        return sample_triplets(self.lengths, batch_size, self.segment_length, self.subsample_size, rng, anchor_tasks)

    def gather(
        self, idx: TripletIndices, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(anchor, positive, negative)`` transition sets ``(B, n, feat)`` as tensors, ready for the encoder."""

        def get(tasks: np.ndarray, trajs: np.ndarray, times: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(gather_transitions(self.store, tasks, trajs, times)).to(device=device, dtype=dtype)

        return (
            get(idx.anchor_task, idx.anchor_traj, idx.anchor),
            get(idx.anchor_task, idx.anchor_traj, idx.positive),
            get(idx.negative_task, idx.negative_traj, idx.negative),
        )

    def batch(
        self,
        batch_size: int,
        rng: np.random.Generator,
        anchor_tasks: Optional[Sequence[int] | np.ndarray] = None,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, TripletIndices]:
        """:meth:`sample` then :meth:`gather`: ``(anchor, positive, negative, indices)``."""
        idx = self.sample(batch_size, rng, anchor_tasks)
        return (*self.gather(idx, device, dtype), idx)
