"""Meta-training's per-task buffers (:class:`~dcmrl_agent.meta.buffers.TaskBuffers`): what goes to the
encoder buffer in which mode, the ring of its last episodes, the ranges sets are drawn from; and,
through one smoke epoch of :func:`~dcmrl_agent.meta.train.meta_train`, that only prior-mode
episodes reach the encoder buffer."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
import torch

from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.meta.buffers import TaskBuffers
from dcmrl_agent.meta.config import meta_preset

OBS, LATENT = 2, 3
FEAT = 2 * OBS + LATENT + 2


def episode(tag: float, n: int) -> EpisodeResult:
    """``n`` transitions whose every number carries ``tag`` (and the step index), so rows can be traced."""
    t = np.arange(n, dtype=np.float32)
    obs = np.stack([tag + t, -tag - t], 1)
    skills = np.stack([tag + 0.1 * t] * LATENT, 1)
    rewards = tag * 10 + t
    term = (t == n - 1).astype(np.float32)
    next_obs = obs + 0.5
    return EpisodeResult(obs, skills.astype(np.float32), rewards.astype(np.float32), term, next_obs.astype(np.float32), float(rewards.sum()), False, n)


def features(ep: EpisodeResult) -> np.ndarray:
    """(s, z, r, done, s') per transition, written out."""
    return np.concatenate([ep.obs, ep.skills, ep.rewards[:, None], ep.terminated[:, None], ep.next_obs], 1)


def buffers(encoder_episodes=3, buffer_size=100, n_tasks=2) -> TaskBuffers:
    cfg = dataclasses.replace(meta_preset("smoke"), encoder_episodes=encoder_episodes, buffer_size=buffer_size)
    return TaskBuffers(n_tasks, OBS, LATENT, cfg, torch.device("cpu"))


def encoder_rows(b: TaskBuffers, task: int) -> np.ndarray:
    return np.concatenate([t.numpy() for t in b.enc[task]]) if b.enc[task] else np.zeros((0, FEAT))


def test_prior_mode_episodes_fill_both_buffers_posterior_mode_only_the_actor_critic():
    b = buffers()
    prior_ep, post_ep = episode(1.0, 4), episode(2.0, 5)
    b.add(0, post_ep, to_encoder=False)
    assert len(b.ac[0]) == 5 and b.enc[0] == []
    with pytest.raises(RuntimeError, match="empty encoder buffer"):
        b.encoder_set(0, 3, torch.Generator().manual_seed(0))
    b.add(0, prior_ep, to_encoder=True)
    assert len(b.ac[0]) == 9 and len(b.ac[1]) == 0 and b.enc[1] == []
    np.testing.assert_array_equal(encoder_rows(b, 0), features(prior_ep))
    # the actor-critic buffer holds both episodes' transitions, in the order they came
    ac = b.ac[0]
    np.testing.assert_array_equal(ac.rewards[:9, 0].numpy(), np.concatenate([post_ep.rewards, prior_ep.rewards]))
    np.testing.assert_array_equal(ac.terminated[:9, 0].numpy(), np.concatenate([post_ep.terminated, prior_ep.terminated]))
    # an empty episode is ignored
    b.add(0, episode(3.0, 0), to_encoder=True)
    assert len(b.ac[0]) == 9 and len(b.enc[0]) == 1


def test_encoder_buffer_keeps_the_last_episodes_in_time_order():
    b = buffers(encoder_episodes=2)
    eps = [episode(float(k), 3 + k) for k in range(4)]
    for ep in eps:
        b.add(1, ep, to_encoder=True)
    assert len(b.enc[1]) == 2
    np.testing.assert_array_equal(encoder_rows(b, 1), np.concatenate([features(eps[2]), features(eps[3])]))
    assert len(b.ac[1]) == sum(3 + k for k in range(4))  # the actor-critic buffer keeps them all (capacity 100)


def test_actor_critic_ring_overwrites_the_oldest_transitions():
    b = buffers(buffer_size=6)
    b.add(0, episode(1.0, 4), to_encoder=False)
    b.add(0, episode(2.0, 4), to_encoder=False)
    assert len(b.ac[0]) == 6
    assert sorted(b.ac[0].rewards[:, 0].tolist()) == sorted([12.0, 13.0, 20.0, 21.0, 22.0, 23.0])


def test_encoder_sets_are_drawn_uniformly_from_every_kept_transition():
    b = buffers(encoder_episodes=2)
    for k, n in ((0, 4), (1, 3), (2, 5)):  # episode 0 falls out of the ring
        b.add(0, episode(float(k), n), to_encoder=True)
    b.add(0, episode(9.0, 6), to_encoder=False)  # posterior mode: never in a set
    kept = encoder_rows(b, 0)
    assert kept.shape == (8, FEAT)
    draws = b.encoder_set(0, 8000, torch.Generator().manual_seed(0)).numpy()
    assert draws.shape == (8000, FEAT)
    match = (draws[:, None, :] == kept[None]).all(-1)
    assert match.any(1).all()  # every drawn row is a kept transition
    freq = match.sum(0) / len(draws)
    np.testing.assert_allclose(freq, np.full(8, 1 / 8), atol=0.02)  # every kept transition equally often
    # seeded
    a = b.encoder_set(0, 5, torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, b.encoder_set(0, 5, torch.Generator().manual_seed(3)))


def test_state_dict_round_trip():
    b = buffers(encoder_episodes=2)
    for k in range(3):
        b.add(k % 2, episode(float(k), 3), to_encoder=k != 1)
    c = buffers(encoder_episodes=2)
    c.load_state_dict(b.state_dict())
    for task in range(2):
        np.testing.assert_array_equal(encoder_rows(c, task), encoder_rows(b, task))
        assert len(c.ac[task]) == len(b.ac[task])
    torch.testing.assert_close(c.encoder_set(0, 7, torch.Generator().manual_seed(1)), b.encoder_set(0, 7, torch.Generator().manual_seed(1)))


def test_meta_training_writes_only_prior_mode_episodes_to_the_encoder_buffer(tmp_path, untrained_skills):
    """One smoke epoch: per task, a warm-up and a prior-mode episode reach the encoder buffer; the
    posterior-mode episode only the actor-critic buffer (whose rows are warm-up, prior, posterior)."""
    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, load_checkpoint
    from dcmrl_agent.meta.train import meta_train

    skills = untrained_skills(tmp_path / "skills")
    # a warm-up of exactly one prior-mode round (its transition targets met by one episode)
    cfg = dataclasses.replace(meta_preset("smoke"), encoder_episodes=10, epochs=1, warmup_encoder_transitions=1, warmup_ac_transitions=1)
    meta_train(cfg, "DCMRLMaze-train10-v0", skills, tmp_path / "run", device="cpu", progress_bar=False)
    state = load_checkpoint(os.path.join(tmp_path / "run", CHECKPOINT_NAME), ["buffers"])
    for task in range(2):
        enc = state["buffers"]["enc"][task]
        assert len(enc) == cfg.warmup_episodes + cfg.prior_episodes == 2
        ac = state["buffers"]["ac"][task]["data"]
        n_enc = sum(len(t) for t in enc)
        assert 0 < n_enc < len(ac)  # the posterior-mode episode's transitions are only in the actor-critic buffer
        o, z = OBS_MAZE, LATENT_MAZE
        rows = ac[:n_enc]
        want = torch.cat([rows[:, :o], rows[:, o : o + z], rows[:, o + z : o + z + 1], rows[:, 2 * o + z + 1 : 2 * o + z + 2],
                          rows[:, o + z + 1 : 2 * o + z + 1]], 1)  # fmt: skip
        torch.testing.assert_close(torch.cat(enc), want)


OBS_MAZE, LATENT_MAZE = 4, 10  # the smoke skills' dimensions
