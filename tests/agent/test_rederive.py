"""Independent re-derivations: each loss written again here from its definition (SAC with a KL
penalty, the GQ-VAE paper's loss, the reconstruction target's docstring), never by calling the
helper that computes it, and compared with what the code returns.

* KL-SAC's critic target ``y = r + gamma (1 - d) (min_i Q'_i(s', z') - alpha min(KL(pi(.|s') || p(.|s')), clip))``
  with a state-dependent prior (so the prior of ``s'`` differs from that of ``s``), its critic,
  actor and coefficient losses;
* the same for the meta-learner's context-conditioned actor-critic (per-task ``alpha``);
* the GQ-VAE loss ``||sg[m(O)] - O||^2 + mu ||m(O) - sg[O]||^2 + ||X~ - X||^2`` with brute-force
  nearest codes, and its weighting in the total;
* the reconstruction targets (standardised with the statistics of every transition in the update);
* meta-training's total loss as the sum of its parts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

from dcmrl_agent.common.config import sac_preset, skill_preset
from dcmrl_agent.common.nets import GaussianMLP, init_params_
from dcmrl_agent.meta.actor_critic import actor_critic_losses
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.config import meta_preset
from dcmrl_agent.meta.gqvae import GQVAE, gq_loss
from dcmrl_agent.meta.losses import UpdateBatch, meta_losses
from dcmrl_agent.rl.replay import ReplayBuffer
from dcmrl_agent.rl.sac import KLSAC
from dcmrl_agent.skills.model import SkillModel


def kl(mq, lsq, mp, lsp):
    """KL(q || p) of diagonal Gaussians by torch.distributions (not the code's analytic helper)."""
    return kl_divergence(Normal(mq, lsq.exp()), Normal(mp, lsp.exp())).sum(-1)


def cloned(generator: torch.Generator) -> torch.Generator:
    return torch.Generator().set_state(generator.get_state())


# ------------------------------------------------------------------------------------------ KL-SAC
@pytest.mark.parametrize("cached_prior", [False, True])
def test_klsac_losses_with_a_state_dependent_prior(cached_prior):
    obs_dim, act, B = 3, 2, 64
    prior = init_params_(GaussianMLP(obs_dim, act, [16]), torch.Generator().manual_seed(7))
    with torch.no_grad():
        prior.head.linear.weight.mul_(5.0)  # priors that differ a lot from state to state
    cfg = dataclasses.replace(sac_preset("smoke"), hidden_sizes=(16, 16), batch_size=B, gamma=0.9, init_kl_coef=0.7, target_kl=0.3)
    agent = KLSAC(obs_dim, act, cfg, prior=prior, seed=0)
    rng = np.random.default_rng(0)
    buf = agent.make_buffer(200) if cached_prior else ReplayBuffer(obs_dim, act, 200)
    buf.add_batch(rng.normal(size=(200, obs_dim)) * 2, rng.normal(size=(200, act)), rng.normal(size=200),
                  rng.normal(size=(200, obs_dim)) * 2, rng.random(200) < 0.3)  # fmt: skip
    batch = buf.sample(B, torch.Generator().manual_seed(1))
    s, a, r, s2, d = batch.obs, batch.actions, batch.rewards[:, 0], batch.next_obs, batch.terminated[:, 0]
    with torch.no_grad():
        pm, pls = prior(s)
        pm2, pls2 = prior(s2)
        nm, nls = agent.actor(s2)
        next_kl = kl(nm, nls, pm2, pls2)
        clip = float(next_kl.median())  # half the transitions clipped
        # the current observation's prior gives other (clipped) KLs: the test can tell them apart
        assert float((kl(nm, nls, pm, pls).clamp(max=clip) - next_kl.clamp(max=clip)).abs().mean()) > 0.05 * clip
    agent.config = dataclasses.replace(cfg, kl_clip=clip)

    g = cloned(agent.generator)
    eps_next, eps_now = torch.randn(B, act, generator=g), torch.randn(B, act, generator=g)
    alpha = 0.7
    with torch.no_grad():
        z2 = nm + nls.exp() * eps_next
        q_next = torch.stack([agent.critic_target(torch.cat([s2, z2], -1))[i, :, 0] for i in range(cfg.n_critics)]).min(0).values
        y = r + 0.9 * (1 - d) * (q_next - alpha * next_kl.clamp(max=clip))
        q = agent.critic(torch.cat([s, a], -1))[:, :, 0]
        critic = sum(0.5 * ((q[i] - y) ** 2).mean() for i in range(cfg.n_critics))
        m, ls = agent.actor(s)
        z = m + ls.exp() * eps_now
        kl_now = kl(m, ls, pm, pls)
        q_pi = agent.critic(torch.cat([s, z], -1))[:, :, 0].min(0).values
        actor = (alpha * kl_now - q_pi).mean()
        coef = np.log(alpha) * (0.3 - kl_now.mean())
    stats = agent.update(batch)
    torch.testing.assert_close(stats["train/critic_loss"], critic, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(stats["train/actor_loss"], actor, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(stats["train/kl"], kl_now.mean(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(stats["train/kl_coef_loss"], coef.float(), rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------------------ meta actor-critic
def _meta_agent(**changes) -> MetaAgent:
    cfg = dataclasses.replace(meta_preset("smoke"), **changes)
    skill = init_params_(SkillModel(skill_preset("smoke")), torch.Generator().manual_seed(2))
    with torch.no_grad():
        skill.prior.head.linear.weight.mul_(5.0)
    return MetaAgent(cfg, 4, 10, skill.prior, torch.Generator().manual_seed(0))


def test_the_skill_policy_is_a_residual_on_the_state_dependent_prior():
    """``pi(z | s, c) = N(prior_mean(s) + d_mean, exp(prior_log_std(s) + d_log_std))``: with the
    residual head zeroed it is exactly the prior, and it starts close to it."""
    agent = _meta_agent()
    obs = torch.randn(7, 4, generator=torch.Generator().manual_seed(0)) * 3
    ctx = torch.randn(7, agent.config.context_dim, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        pm, pls = agent.prior(obs)
        mean, log_std = agent.policy(obs, ctx, pm, pls)
        assert float((mean - pm).abs().max()) < 0.05 and float((log_std - pls).abs().max()) < 0.05  # starts at the prior
        agent.policy.head.linear.weight.zero_()
        agent.policy.head.linear.bias.zero_()
        mean, log_std = agent.policy(obs, ctx, pm, pls)
        torch.testing.assert_close(mean, pm)
        torch.testing.assert_close(log_std, pls.clamp(agent.config.log_std_min, agent.config.log_std_max))
        d = agent.policy.head.linear.bias
        d[:10] = 0.5  # a residual of +0.5 on every mean, +0.25 on every log-std
        d[10:] = 0.25
        mean, log_std = agent.policy(obs, ctx, pm, pls)
        torch.testing.assert_close(mean, pm + 0.5)
        torch.testing.assert_close(log_std, (pls + 0.25).clamp(agent.config.log_std_min, agent.config.log_std_max))


def test_meta_actor_critic_losses_per_task_alpha_and_next_state_prior():
    agent = _meta_agent(gamma=0.95)
    T, B, ctx_dim = 2, 32, agent.config.context_dim
    g = torch.Generator().manual_seed(3)
    obs, next_obs = torch.randn(T, B, 4, generator=g) * 2, torch.randn(T, B, 4, generator=g) * 2
    skills, rewards = torch.randn(T, B, 10, generator=g), torch.randn(T, B, 1, generator=g)
    terminated = (torch.rand(T, B, 1, generator=g) < 0.3).float()
    context = torch.randn(T, ctx_dim, generator=g)
    alpha = torch.tensor([[0.2], [1.5]])
    ctx = context[:, None].expand(T, B, ctx_dim)
    with torch.no_grad():
        agent.policy.head.linear.weight.mul_(100.0)  # undo the near-prior start: KLs of order one
        agent.policy.head.linear.bias.mul_(100.0)
        pm, pls = agent.prior(obs)
        pm2, pls2 = agent.prior(next_obs)
        # a skill GQ-VAE that is trained but not executed (the default): the policy's own Gaussian acts
        assert agent.skill_gq is not None and not agent.config.skill_gq_execute
        nm, nls = agent.policy(next_obs, ctx, pm2, pls2)
        next_kl = kl(nm, nls, pm2, pls2)
        clip = float(next_kl.median())
        # the current observation's prior gives other (clipped) KLs: the test can tell them apart
        assert float((kl(nm, nls, pm, pls).clamp(max=clip) - next_kl.clamp(max=clip)).abs().mean()) > 0.05 * clip
    agent.config = dataclasses.replace(agent.config, kl_clip=clip)
    gen = torch.Generator().manual_seed(4)
    g2 = cloned(gen)
    eps_next, eps_now = torch.randn(T, B, 10, generator=g2), torch.randn(T, B, 10, generator=g2)
    with torch.no_grad():
        bound = agent.config.latent_bound  # the critic values the executed skill, clipped to the box (the default)
        assert agent.config.critic_clips_skills
        z2 = (nm + nls.exp() * eps_next).clamp(-bound, bound)
        q_next = agent.critic_target(torch.cat([next_obs, ctx, z2], -1).reshape(T * B, -1)).min(0).values.reshape(T, B)
        y = rewards[..., 0] + 0.95 * (1 - terminated[..., 0]) * (q_next - alpha * next_kl.clamp(max=clip))
        q = agent.critic(torch.cat([obs, ctx, skills], -1).reshape(T * B, -1))[:, :, 0]
        critic = sum(0.5 * ((q[i] - y.reshape(-1)) ** 2).mean() for i in range(agent.config.n_critics))
        m, ls = agent.policy(obs, ctx, pm, pls)
        z = (m + ls.exp() * eps_now).clamp(-bound, bound)
        kl_now = kl(m, ls, pm, pls)
        q_pi = agent.critic(torch.cat([obs, ctx, z], -1).reshape(T * B, -1)).min(0).values.reshape(T, B)
        actor = (alpha * kl_now - q_pi).mean()
        # the skill GQ-VAE reconstructs (s, c), standardised over the batch and divided by sqrt(D)
        x = torch.cat([obs, ctx], -1)
        flat = x.reshape(-1, x.shape[-1])
        target = (x - flat.mean(0)) / (flat.std(0, unbiased=False) * np.sqrt(x.shape[-1]))
        u, lu = (m - pm) / pls.exp(), ls - pls  # the skill in the prior's standardised frame
        recon = agent.skill_gq(u, lu, target).losses["reconstruction"]
    out = actor_critic_losses(agent, obs, skills, rewards, next_obs, terminated, context, alpha, gen)
    torch.testing.assert_close(out["critic"], critic, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["actor"], actor, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["kl"], kl_now.mean(1), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["skill_gq"]["reconstruction"], recon, rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------------------------------ GQ-VAE
@pytest.mark.parametrize("quantizer", ["gq", "vq"])
def test_gq_vae_loss_written_out(quantizer):
    g = torch.Generator().manual_seed(0)
    gq = GQVAE(3, 4, num_codes=6, quantizer=quantizer, mu=0.3, decoder_hidden=(8,), generator=g)
    mean, log_std, target = torch.randn(9, 3, generator=g), 0.3 * torch.randn(9, 3, generator=g), torch.randn(9, 4, generator=g)
    out = gq(mean, log_std, target)
    means = gq.codebook.means.detach()
    if quantizer == "gq":
        scales = gq.codebook.log_scales.detach().exp()
        enc, codes = torch.cat([mean, log_std.exp()], -1), torch.cat([means, scales], -1)
    else:
        enc, codes = mean, means
    idx = [int(np.argmin([float(((e - c) ** 2).sum()) for c in codes])) for e in enc]  # brute-force nearest code
    assert out.indices.tolist() == idx
    sq = torch.stack([((codes[k] - e) ** 2).sum() for k, e in zip(idx, enc)]).mean()
    with torch.no_grad():
        recon = ((gq.decoder(means[idx]) - target) ** 2).sum(-1).mean()
    torch.testing.assert_close(out.losses["commitment"].detach(), sq)
    torch.testing.assert_close(out.losses["codebook"].detach(), sq)
    torch.testing.assert_close(out.losses["reconstruction"].detach(), recon)
    torch.testing.assert_close(out.losses["total"].detach(), sq + 0.3 * sq + recon)
    torch.testing.assert_close(out.mean.detach(), means[idx])
    want_log_std = gq.codebook.log_scales.detach()[idx] if quantizer == "gq" else log_std
    torch.testing.assert_close(out.log_std.detach(), want_log_std)
    # its share of meta-training's total: weight * (mu * codebook + reconstruction) + commitment_weight * commitment
    parts = {"commitment": torch.tensor(2.0), "codebook": torch.tensor(3.0), "reconstruction": torch.tensor(5.0)}
    assert float(gq_loss(parts, weight=0.1, commitment_weight=0.01, mu=0.25)) == pytest.approx(0.1 * (0.25 * 3 + 5) + 0.01 * 2)


# -------------------------------------------------------------------------------- meta total loss
def _update_batch(agent, T_prior=1, T_post=2, B=8, n_prior=4, n_post=6, seed=1, triplets=True):
    g = torch.Generator().manual_seed(seed)
    feat, T = agent.feature_dim, T_prior + T_post

    def r(*shape):
        return torch.randn(*shape, generator=g)

    trip = (r(4, 3, feat), r(4, 3, feat), r(4, 3, feat)) if triplets else None
    return UpdateBatch(r(T_prior, n_prior, feat) * 3 + 1, r(T_post, n_post, feat) * 3 + 1, r(T, B, 4), r(T, B, 10),
                       r(T, B, 1), r(T, B, 4), torch.zeros(T, B, 1), trip)  # fmt: skip


def test_meta_total_is_the_sum_of_its_weighted_parts():
    agent = _meta_agent(contrastive_weight=0.3, context_gq_weight=0.2, context_commitment_weight=0.05,
                        skill_gq_weight=0.4, skill_commitment_weight=0.07, gq_mu=0.25)  # fmt: skip
    stats = meta_losses(agent, _update_batch(agent), torch.Generator().manual_seed(0))
    f = {k: float(v.detach()) for k, v in stats.items() if not k.startswith("_")}
    assert f["loss/contrastive"] > 0 and f["loss/context_gq_reconstruction"] > 0 and f["loss/skill_gq_codebook"] > 0
    want = (
        f["loss/critic"] + f["loss/actor"] + f["loss/encoder_kl"] + f["loss/kl_coefs"] + 0.3 * f["loss/contrastive"]
        + 0.2 * (0.25 * f["loss/context_gq_codebook"] + f["loss/context_gq_reconstruction"]) + 0.05 * f["loss/context_gq_commitment"]
        + 0.4 * (0.25 * f["loss/skill_gq_codebook"] + f["loss/skill_gq_reconstruction"]) + 0.07 * f["loss/skill_gq_commitment"]
    )  # fmt: skip
    assert f["total"] == pytest.approx(want, rel=1e-5)


def test_context_gq_reconstructs_each_sets_mean_feature_standardised_over_the_update():
    agent = _meta_agent()
    batch = _update_batch(agent, triplets=False)
    stats = meta_losses(agent, batch, torch.Generator().manual_seed(0))
    every = np.concatenate([batch.prior_sets.reshape(-1, agent.feature_dim).numpy(), batch.post_sets.reshape(-1, agent.feature_dim).numpy()])
    mu, sd = every.mean(0), np.maximum(every.std(0), 1e-3)
    total, n = 0.0, 0
    with torch.no_grad():
        for sets in (batch.prior_sets, batch.post_sets):
            target = (sets.numpy().mean(1) - mu) / (sd * np.sqrt(agent.feature_dim))
            m, ls = agent.encoder(sets)
            total += float(agent.context_gq(m, ls, torch.as_tensor(target, dtype=torch.float32)).losses["reconstruction"]) * len(sets)
            n += len(sets)
    assert float(stats["loss/context_gq_reconstruction"]) == pytest.approx(total / n, rel=1e-4)
