"""Every loss of one meta-training update (:func:`meta_losses`) on an :class:`UpdateBatch`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import torch

from dcmrl_agent.common.nets import (
    kl_to_standard_normal,
    rsample,
)
from dcmrl_agent.meta.actor_critic import actor_critic_losses
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.contrastive import averaged_triplet_loss, cosine_triplet_loss
from dcmrl_agent.meta.gqvae import gq_loss, reconstruction_target


# ------------------------------------------------------------------------------------------ losses
@dataclass
class UpdateBatch:
    """One update's data: ``T = Tp + Tq`` tasks, the first ``Tp`` in prior mode.

    ``prior_sets (Tp, n_p, feat)``, ``post_sets (Tq, n_q, feat)``; actor-critic tensors ``(T, B, .)``;
    optional contrastive ``triplets`` = (anchor, positive, negative) ``(M, n, feat)``.
    """

    prior_sets: torch.Tensor
    post_sets: torch.Tensor
    obs: torch.Tensor
    skills: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    triplets: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = None
    #: the skill prior's cached ``(mean, log_std, next_mean, next_log_std)``, each ``(T, B, latent)``
    prior: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = None


def meta_losses(agent: MetaAgent, batch: UpdateBatch, generator: torch.Generator) -> dict[str, Any]:
    """Every loss of one meta-training update; ``"total"`` is what one backward pass minimises."""
    c = agent.config
    n_prior = batch.prior_sets.shape[0]
    # ---- contexts: prior-mode and posterior-mode sets through the encoder (and the context GQ-VAE)
    enc_mean, enc_log_std, gq_losses, ctx_indices = [], [], [], []
    all_transitions = torch.cat([s.reshape(-1, s.shape[-1]) for s in (batch.prior_sets, batch.post_sets)])
    ctx_mean, ctx_log_std = [], []
    for sets in (batch.prior_sets, batch.post_sets):
        if sets.shape[0] == 0:
            continue
        m, ls = agent.encoder(sets)
        enc_mean.append(m)
        enc_log_std.append(ls)
        if agent.context_gq is not None:
            # the set's mean feature, standardised with the statistics of every transition in the update
            gq = agent.context_gq(m, ls, reconstruction_target(sets.mean(-2), all_transitions))
            ctx_mean.append(gq.mean if c.context_gq_execute else m)
            ctx_log_std.append(gq.log_std if c.context_gq_execute else ls)
            gq_losses.append((gq.losses, sets.shape[0]))
            ctx_indices.append(gq.indices)
        else:
            ctx_mean.append(m)
            ctx_log_std.append(ls)
    mean, log_std = torch.cat(enc_mean), torch.cat(enc_log_std)
    ctx_m, ctx_ls = torch.cat(ctx_mean), torch.cat(ctx_log_std)
    if c.context_sample == "transition":  # the code: one context sample per actor-critic transition
        B = batch.obs.shape[1]
        context = rsample(ctx_m[:, None].expand(-1, B, -1), ctx_ls[:, None].expand(-1, B, -1), generator)
    else:
        context = rsample(ctx_m, ctx_ls, generator)
    enc_kl = kl_to_standard_normal(mean, log_std)  # (T,)
    T = mean.shape[0]
    is_prior = torch.arange(T, device=mean.device) < n_prior

    coefs = agent.kl_coefs()
    alpha = torch.where(is_prior, coefs["policy_prior"], coefs["policy_post"])[:, None]
    beta = torch.where(is_prior, coefs["enc_prior"], coefs["enc_post"])

    ac = actor_critic_losses(
        agent, batch.obs, batch.skills, batch.rewards, batch.next_obs, batch.terminated, context, alpha, generator,
        prior=batch.prior,
    )
    enc_loss = (beta * enc_kl).mean()

    # ---- learnable KL coefficients: each grows while its mode's KL exceeds the target (and, unless
    #      they are increase-only as in the code, shrinks while it is below)
    def mode_mean(x: torch.Tensor, prior: bool) -> torch.Tensor:
        sel = is_prior if prior else ~is_prior
        return x.detach()[sel].mean() if bool(sel.any()) else x.new_tensor(float("nan"))

    kl_pol_prior, kl_pol_post = mode_mean(ac["kl"], True), mode_mean(ac["kl"], False)
    kl_enc_prior, kl_enc_post = mode_mean(enc_kl, True), mode_mean(enc_kl, False)
    coef_loss = mean.new_zeros(())
    for log_coef, target, kl in (
        (agent.log_policy_prior, c.policy_prior_target, kl_pol_prior),
        (agent.log_policy_post, c.policy_post_target, kl_pol_post),
        (agent.log_enc_prior, c.enc_prior_target, kl_enc_prior),
        (agent.log_enc_post, c.enc_post_target, kl_enc_post),
    ):
        if not torch.isnan(kl):
            gap = target - kl
            coef_loss = coef_loss + log_coef * (gap.clamp(max=0.0) if c.kl_coefs_increase_only else gap)

    total = ac["critic"] + ac["actor"] + enc_loss + coef_loss
    stats: dict[str, Any] = {
        "loss/critic": ac["critic"].detach(),
        "loss/actor": ac["actor"].detach(),
        "loss/encoder_kl": enc_loss.detach(),
        "loss/kl_coefs": coef_loss.detach(),
        "q": ac["q"],
        "kl/policy_prior": kl_pol_prior,
        "kl/policy_post": kl_pol_post,
        "kl/encoder_prior": kl_enc_prior,
        "kl/encoder_post": kl_enc_post,
        **{f"coef/{k}": v for k, v in coefs.items()},
    }

    # ---- DCMRL: contrastive task contexts (encoder means of anchor / positive / negative sets)
    if c.contrastive:
        if batch.triplets is not None:
            a, p, n = batch.triplets
            m_all, ls_all = agent.encoder(torch.cat([a, p, n]))
            n_a = a.shape[0]
            if c.contrastive_sampler == "code":  # cosine on [loc, scale]; negatives shared, similarities averaged
                emb = torch.cat([m_all, ls_all.exp()], -1)
                ctr = averaged_triplet_loss(emb[:n_a], emb[n_a : 2 * n_a], emb[2 * n_a :], margin=c.contrastive_margin)
            else:
                ctr = cosine_triplet_loss(m_all[:n_a], m_all[n_a : 2 * n_a], m_all[2 * n_a :], margin=c.contrastive_margin)
        else:
            ctr = mean.new_zeros(())
        total = total + c.contrastive_weight * ctr
        stats["loss/contrastive"] = ctr.detach()

    # ---- DCMRL: GQ-VAEs of the context and of the skill
    if agent.context_gq is not None:
        n_sets = sum(k for _, k in gq_losses)
        cgq = {key: sum(part[key] * k for part, k in gq_losses) / n_sets for key in gq_losses[0][0]}
        total = total + gq_loss(cgq, c.context_gq_weight, c.context_commitment_weight, c.gq_mu)
        stats.update({f"loss/context_gq_{key}": v.detach() for key, v in cgq.items()})
        stats["_context_indices"] = torch.cat(ctx_indices)
    if agent.skill_gq is not None:
        sgq = ac["skill_gq"]
        total = total + gq_loss(sgq, c.skill_gq_weight, c.skill_commitment_weight, c.gq_mu)
        stats.update({f"loss/skill_gq_{key}": v.detach() for key, v in sgq.items()})
        stats["_skill_indices"] = ac["skill_indices"]
    stats["total"] = total
    return stats
