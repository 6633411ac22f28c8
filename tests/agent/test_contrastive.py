"""Contrastive task contexts: triplet loss values, the two-stage sampler, and a training step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dcmrl_agent.meta.contrastive import TwoStageSampler, cosine_triplet_loss, gather_transitions, sample_triplets
from dcmrl_agent.meta.encoder import TaskEncoder


# ------------------------------------------------------------------------------------ triplet loss
def _t(*rows):
    return torch.tensor(rows, dtype=torch.float32)


def test_triplet_loss_hand_made_values():
    a = _t([1.0, 0.0])
    # positive identical, negative opposite: 1 - 1 + (-1) < 0 -> 0
    assert cosine_triplet_loss(a, _t([2.0, 0.0]), _t([-1.0, 0.0])).item() == 0.0
    # both orthogonal to the anchor: margin - 0 + 0
    assert cosine_triplet_loss(a, _t([0.0, 1.0]), _t([0.0, -3.0])).item() == pytest.approx(1.0)
    assert cosine_triplet_loss(a, _t([0.0, 1.0]), _t([0.0, 1.0]), margin=0.3).item() == pytest.approx(0.3)
    # positive orthogonal, negative identical: 1 - 0 + 1
    assert cosine_triplet_loss(a, _t([0.0, 1.0]), _t([5.0, 0.0])).item() == pytest.approx(2.0)
    # positive identical, negative orthogonal: exactly at the margin -> 0
    assert cosine_triplet_loss(a, a, _t([0.0, 1.0])).item() == pytest.approx(0.0, abs=1e-7)
    # 45 degrees: 1 - cos45 + cos45 = 1 for positive and negative on either side
    s = 2**-0.5
    loss = cosine_triplet_loss(a, _t([s, s]), _t([s, -s])).item()
    assert loss == pytest.approx(1.0, abs=1e-6)


def test_triplet_loss_reductions_and_scale_invariance():
    a = _t([1.0, 0.0], [1.0, 0.0], [0.0, 1.0])
    p = _t([1.0, 0.0], [0.0, 1.0], [0.0, 2.0])
    n = _t([-1.0, 0.0], [1.0, 0.0], [1.0, 0.0])
    per_row = cosine_triplet_loss(a, p, n, reduction="none")
    assert per_row.tolist() == pytest.approx([0.0, 2.0, 0.0])
    assert cosine_triplet_loss(a, p, n).item() == pytest.approx(2.0 / 3)
    assert cosine_triplet_loss(a, p, n, reduction="sum").item() == pytest.approx(2.0)
    assert cosine_triplet_loss(3 * a, 0.5 * p, 7 * n, reduction="none").tolist() == pytest.approx(per_row.tolist())
    with pytest.raises(ValueError):
        cosine_triplet_loss(a, p, n, reduction="max")  # type: ignore[arg-type]


def test_triplet_loss_gradient_is_zero_when_satisfied():
    a = _t([1.0, 0.1]).requires_grad_(True)
    cosine_triplet_loss(a, _t([1.0, 0.0]), _t([-1.0, 0.0])).backward()
    assert a.grad.abs().sum() == 0
    a.grad = None
    p = _t([0.0, 1.0]).requires_grad_(True)
    cosine_triplet_loss(a, p, _t([1.0, 0.0])).backward()
    assert p.grad.abs().sum() > 0 and a.grad.abs().sum() > 0


# ------------------------------------------------------------------------------------- the sampler
def _store(lengths: list[list[int]]) -> list[list[np.ndarray]]:
    """Trajectories whose rows are ``(task, trajectory, time)``, so gathered data shows where it came from."""
    return [
        [
            np.stack([np.full(n, task), np.full(n, traj), np.arange(n)], axis=1).astype(np.float32)
            for traj, n in enumerate(t)
        ]
        for task, t in enumerate(lengths)
    ]


LENGTHS = [[30, 3, 50], [12, 40], [100], [2, 2], [25, 25, 25]]  # task 3: every trajectory too short


def test_two_stage_sampler_keeps_time_order_and_one_segment():
    idx = sample_triplets(LENGTHS, 400, segment_length=16, subsample_size=5, rng=np.random.default_rng(0))
    assert len(idx) == 400 and idx.anchor.shape == idx.positive.shape == idx.negative.shape == (400, 5)
    for times in (idx.anchor, idx.positive):
        assert (np.diff(times, axis=1) > 0).all()  # strictly increasing: time order, no repeats
        assert (times >= idx.segment_start[:, None]).all()
        assert (times < (idx.segment_start + idx.segment_length)[:, None]).all()
    assert (np.diff(idx.negative, axis=1) > 0).all()
    assert (idx.negative >= idx.negative_segment_start[:, None]).all()
    assert (idx.negative < (idx.negative_segment_start + idx.negative_segment_length)[:, None]).all()
    traj_len = np.array([LENGTHS[t][j] for t, j in zip(idx.anchor_task, idx.anchor_traj)])
    assert (idx.segment_length == np.minimum(16, traj_len)).all()
    assert (idx.segment_start + idx.segment_length <= traj_len).all()
    # anchor and positive are independent draws from the segment, usually different
    assert (idx.anchor != idx.positive).any(axis=1).mean() > 0.5
    # the segment is shorter than the trajectory, so sets are local in time
    assert (idx.anchor.max(1) - idx.anchor.min(1) < 16).all()


def test_negatives_never_from_the_anchor_task_and_short_trajectories_skipped():
    idx = sample_triplets(LENGTHS, 2000, segment_length=8, subsample_size=5, rng=np.random.default_rng(1))
    assert (idx.negative_task != idx.anchor_task).all()
    eligible = {0, 1, 2, 4}
    assert set(idx.anchor_task.tolist()) == eligible and set(idx.negative_task.tolist()) == eligible
    for tasks, trajs in ((idx.anchor_task, idx.anchor_traj), (idx.negative_task, idx.negative_traj)):
        assert all(LENGTHS[t][j] >= 5 for t, j in zip(tasks, trajs))
    assert not ((idx.anchor_task == 0) & (idx.anchor_traj == 1)).any()
    # every other eligible task is a negative of task 0
    assert set(idx.negative_task[idx.anchor_task == 0].tolist()) == {1, 2, 4}


def test_explicit_anchor_tasks_and_errors():
    rng = np.random.default_rng(2)
    idx = sample_triplets(LENGTHS, 0, 10, 4, rng, anchor_tasks=[2, 2, 0, 4])
    assert idx.anchor_task.tolist() == [2, 2, 0, 4] and (idx.negative_task != idx.anchor_task).all()
    with pytest.raises(ValueError):
        sample_triplets(LENGTHS, 0, 10, 4, rng, anchor_tasks=[3])  # only short trajectories
    with pytest.raises(ValueError):
        sample_triplets(LENGTHS, 0, 10, 4, rng, anchor_tasks=[7])
    with pytest.raises(ValueError):
        sample_triplets([[50], [3]], 4, 10, 4, rng)  # one eligible task: no negatives
    with pytest.raises(ValueError):
        sample_triplets(LENGTHS, 4, 3, 4, rng)  # subsample larger than the segment
    with pytest.raises(ValueError):
        sample_triplets(LENGTHS, 0, 10, 4, rng)


def test_sampler_randomness_is_explicit():
    a = sample_triplets(LENGTHS, 50, 16, 5, np.random.default_rng(3))
    b = sample_triplets(LENGTHS, 50, 16, 5, np.random.default_rng(3))
    c = sample_triplets(LENGTHS, 50, 16, 5, np.random.default_rng(4))
    for name in ("anchor_task", "anchor_traj", "anchor", "positive", "negative_task", "negative"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.anchor, c.anchor)


@pytest.mark.parametrize("kind", ["numpy", "torch"])
def test_gather_returns_the_sampled_transitions(kind):
    store = _store(LENGTHS)
    if kind == "torch":
        store = [[torch.as_tensor(traj) for traj in task] for task in store]
    sampler = TwoStageSampler(store, segment_length=12, subsample_size=4)
    anchor, positive, negative, idx = sampler.batch(20, np.random.default_rng(5))
    assert anchor.shape == positive.shape == negative.shape == (20, 4, 3) and anchor.dtype == torch.float32
    for sets, tasks, trajs, times in (
        (anchor, idx.anchor_task, idx.anchor_traj, idx.anchor),
        (positive, idx.anchor_task, idx.anchor_traj, idx.positive),
        (negative, idx.negative_task, idx.negative_traj, idx.negative),
    ):
        assert (sets[..., 0].numpy() == tasks[:, None]).all()
        assert (sets[..., 1].numpy() == trajs[:, None]).all()
        assert (sets[..., 2].numpy() == times).all()
        assert (np.diff(sets[..., 2].numpy(), axis=1) > 0).all()
    raw = gather_transitions(store, idx.anchor_task, idx.anchor_traj, idx.anchor)
    assert isinstance(raw, torch.Tensor if kind == "torch" else np.ndarray)


# ------------------------------------------------------------------------------------------ training
def test_training_step_decreases_the_triplet_loss():
    """Three tasks whose transitions come from different distributions; the encoder learns to tell them apart."""
    data_rng = np.random.default_rng(0)
    centres = np.array([[2.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 2.0, 0.0]])
    store = [[(c + data_rng.normal(size=(40, 4))).astype(np.float32) for _ in range(3)] for c in centres]
    sampler = TwoStageSampler(store, segment_length=16, subsample_size=6)
    anchor, positive, negative, _ = sampler.batch(24, np.random.default_rng(1))
    enc = TaskEncoder(4, 5, hidden=16, num_heads=2, num_inducing=4, generator=torch.Generator().manual_seed(0))
    opt = torch.optim.Adam(enc.parameters(), lr=3e-3)

    def loss() -> torch.Tensor:
        return cosine_triplet_loss(enc(anchor)[0], enc(positive)[0], enc(negative)[0])

    with torch.no_grad():
        before = loss().item()
    for _ in range(15):
        opt.zero_grad()
        loss().backward()
        opt.step()
    with torch.no_grad():
        after = loss().item()
    assert before > 0.1 and after < 0.5 * before, (before, after)
