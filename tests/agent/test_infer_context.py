"""Adaptation's task inference (:func:`~dcmrl_agent.adapt.infer_context`): the context is the mean of
the encoder's (quantised) Gaussian of *all* conditioning transitions (up to ``max_transitions``),
not a sample and not the last episode's; in :func:`~dcmrl_agent.adapt.adapt` it is inferred once
and stays fixed through fine-tuning."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import torch

from dcmrl_agent.adapt import infer_context
from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.common.config import skill_preset
from dcmrl_agent.common.nets import init_params_
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.config import meta_preset
from dcmrl_agent.skills.model import SkillModel


def agent(**changes) -> MetaAgent:
    cfg = dataclasses.replace(meta_preset("smoke"), **changes)
    skill = init_params_(SkillModel(skill_preset("smoke")), torch.Generator().manual_seed(2))
    return MetaAgent(cfg, 4, 10, skill.prior, torch.Generator().manual_seed(0)).eval()


def episode(seed: int, n: int) -> EpisodeResult:
    rng = np.random.default_rng(seed)
    f = np.float32
    obs, next_obs = rng.normal(size=(n, 4)).astype(f) * 3, rng.normal(size=(n, 4)).astype(f) * 3
    term = np.zeros(n, f)
    if n:
        term[-1] = 1.0
    return EpisodeResult(obs, rng.normal(size=(n, 10)).astype(f), rng.normal(size=n).astype(f), term, next_obs, 0.0, False, n)


def features(episodes) -> torch.Tensor:
    """(s, z, r, done, s') of every transition of every episode, written out, in time order."""
    rows = [np.concatenate([e.obs, e.skills, e.rewards[:, None], e.terminated[:, None], e.next_obs], 1) for e in episodes]
    return torch.as_tensor(np.concatenate(rows))


def test_context_is_the_encoder_mean_of_every_conditioning_transition():
    a = agent()
    eps = [episode(0, 3), episode(1, 0), episode(2, 5), episode(3, 4)]  # an empty episode is skipped
    ctx = infer_context(a, eps, max_transitions=64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        mean, _ = a.encoder(features(eps)[None])
        last_only, _ = a.encoder(features(eps[-1:])[None])
    assert ctx.shape == (a.config.context_dim,)
    torch.testing.assert_close(ctx, mean[0])
    assert float((ctx - last_only[0]).abs().max()) > 1e-3  # the test can tell "all" from "the last episode"
    # the mean, not a sample: another generator gives the same context
    torch.testing.assert_close(infer_context(a, eps, 64, torch.Generator().manual_seed(99)), ctx)


def test_more_transitions_than_the_cap_use_a_time_ordered_subset_of_exactly_the_cap():
    a = agent()
    eps = [episode(k, 6) for k in range(4)]  # 24 transitions, cap 10
    gen = torch.Generator().manual_seed(5)
    idx = torch.randperm(24, generator=torch.Generator().set_state(gen.get_state()))[:10].sort().values
    ctx = infer_context(a, eps, max_transitions=10, generator=gen)
    with torch.no_grad():
        want, _ = a.encoder(features(eps)[idx][None])
    torch.testing.assert_close(ctx, want[0])


def test_with_executed_context_codes_the_context_is_the_matched_codes_mean():
    a = agent(context_gq_execute=True)
    eps = [episode(0, 5), episode(1, 5)]
    with torch.no_grad():
        mean, log_std = a.encoder(features(eps)[None])
        a.context_gq.codebook.means.copy_(torch.randn(a.context_gq.codebook.means.shape, generator=torch.Generator().manual_seed(1)))
        a.context_gq.codebook.means[2] = mean[0] + 0.01  # code 2 is the nearest
        a.context_gq.codebook.log_scales[2] = log_std[0]
    ctx = infer_context(a, eps, 64, torch.Generator().manual_seed(0))
    torch.testing.assert_close(ctx, a.context_gq.codebook.means[2].detach())


def test_adaptation_infers_the_context_once_from_the_conditioning_transitions(tmp_path, untrained_meta_run):
    from dcmrl_agent.adapt import AdaptConfig, adapt
    from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, load_checkpoint
    from dcmrl_agent.meta.agent import load_meta_agent

    meta = untrained_meta_run(tmp_path)
    # the conditioning episodes kept in the buffer (not the default) so the test can read them back
    cfg = AdaptConfig(condition_episodes=2, episodes=2, max_episode_steps=30, batch_size=8, buffer_size=100, checkpoint_every=1,
                      buffer_includes_conditioning=True, learning_starts=1)  # fmt: skip
    result = adapt(cfg, meta, "DCMRLMaze-target-v0", 0, tmp_path / "adapt", device="cpu", progress_bar=False)
    ctx_file = json.loads((tmp_path / "adapt" / "context.json").read_text())["context"]
    state = load_checkpoint(os.path.join(tmp_path / "adapt", CHECKPOINT_NAME), ["context", "buffer"])
    np.testing.assert_allclose(result.context, ctx_file)
    np.testing.assert_allclose(state["context"].numpy(), ctx_file)  # unchanged after fine-tuning
    # recomputed from the conditioning transitions (the buffer's first rows: 2 episodes x 3 skills)
    rows = state["buffer"]["data"][:6]
    o, z = 4, 10
    feats = torch.cat([rows[:, : o + z + 1], rows[:, 2 * o + z + 1 : 2 * o + z + 2], rows[:, o + z + 1 : 2 * o + z + 1]], 1)
    agent, _, _ = load_meta_agent(meta)
    with torch.no_grad():
        mean, _ = agent.encoder(feats[None])
    np.testing.assert_allclose(ctx_file, mean[0].numpy(), rtol=1e-5, atol=1e-6)
