"""KL-regularised actor-critic losses over skills for a context-conditioned agent (meta-training and adaptation share them)."""

from __future__ import annotations

from typing import Any, Optional

import torch

from dcmrl_agent.common.nets import (
    kl_diag_gaussians,
    rsample,
)
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.gqvae import reconstruction_target


def actor_critic_losses(
    agent: MetaAgent,
    obs: torch.Tensor,
    skills: torch.Tensor,
    rewards: torch.Tensor,
    next_obs: torch.Tensor,
    terminated: torch.Tensor,
    context: torch.Tensor,
    alpha: torch.Tensor,
    generator: torch.Generator,
    prior: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = None,
    kl_clip: Optional[float] = None,
) -> dict[str, torch.Tensor]:
    """KL-regularised SAC losses over skills, for ``T`` tasks of ``B`` transitions each.

    Args:
        obs, skills, next_obs: ``(T, B, .)``; ``rewards``, ``terminated``: ``(T, B, 1)``.
        context: ``(T, ctx)`` one context per task, or ``(T, B, ctx)`` one per transition (the public
            code's per-transition samples); the critic sees it with gradient (it trains the
            encoder), the actor detached.
        alpha: ``(T, 1)`` the policy KL coefficient of each task (no gradient).
        prior: the skill prior's ``(mean, log_std)`` of ``obs`` and of ``next_obs`` when the replay
            buffer cached them (:attr:`~dcmrl_agent.rl.replay.Batch.prior`); ``None`` = evaluate the prior.
        kl_clip: clamp of the critic target's KL term; ``None`` = the agent config's ``kl_clip``.

    Returns:
        ``critic``, ``actor``, ``kl`` (``(T,)`` mean KL(pi || prior) per task, detached), ``q``, and,
        with a skill GQ-VAE, ``skill_gq`` (its :class:`~dcmrl_agent.meta.gqvae.GQOutput`'s losses) and
        ``skill_indices``.
    """
    c = agent.config
    T, B = obs.shape[:2]
    ctx = context[:, None, :].expand(T, B, context.shape[-1]) if context.dim() == 2 else context
    ctx_d = ctx.detach()
    if prior is not None:
        pm_now, pls_now, pm_next, pls_next = prior
    else:
        with torch.no_grad():
            prior_mean, prior_log_std = agent.prior(torch.cat([obs, next_obs], 1))
        pm_now, pls_now = prior_mean[:, :B], prior_log_std[:, :B]
        pm_next, pls_next = prior_mean[:, B:], prior_log_std[:, B:]

    # ---- critic target (no gradients)
    with torch.no_grad():
        nm, nls = agent.policy(next_obs, ctx_d, pm_next, pls_next)
        nm, nls = agent.quantize_skill(nm, nls, pm_next, pls_next)
        next_z = rsample(nm, nls, generator)
        if c.critic_clips_skills:
            next_z = next_z.clamp(-c.latent_bound, c.latent_bound)
        next_kl = kl_diag_gaussians(nm, nls, pm_next, pls_next)[..., None]
        clip = c.kl_clip if kl_clip is None else kl_clip
        if clip > 0:
            next_kl = next_kl.clamp(max=clip)
        next_q = agent.critic_target(torch.cat([next_obs, ctx_d, next_z], -1).reshape(T * B, -1)).amin(0).reshape(T, B, 1)
        target = rewards + c.gamma * (1.0 - terminated) * (next_q - alpha[:, :, None] * next_kl)

    # ---- critic loss (gradient reaches the encoder through the context)
    q = agent.critic(torch.cat([obs, ctx, skills], -1).reshape(T * B, -1))
    critic_loss = 0.5 * (q - target.reshape(1, T * B, 1)).pow(2).mean(dim=(1, 2)).sum()

    # ---- actor loss (context detached, critic weights read without gradient)
    mean, log_std = agent.policy(obs, ctx_d, pm_now, pls_now)
    out: dict[str, Any] = {}
    if agent.skill_gq is not None:
        gq_target = reconstruction_target(torch.cat([obs, ctx_d], -1))
        gq = agent.skill_gq(*agent.skill_to_code_frame(mean, log_std, pm_now, pls_now), gq_target)
        if c.skill_gq_execute:
            mean, log_std = agent.skill_from_code_frame(gq.mean, gq.log_std, pm_now, pls_now)
        out["skill_gq"] = gq.losses
        out["skill_indices"] = gq.indices
    z = rsample(mean, log_std, generator)
    kl = kl_diag_gaussians(mean, log_std, pm_now, pls_now)  # (T, B)
    if c.critic_clips_skills:  # zero Q gradient outside the box: only the KL acts there
        z = z.clamp(-c.latent_bound, c.latent_bound)
    q_pi = agent.critic(torch.cat([obs, ctx_d, z], -1).reshape(T * B, -1), detach_params=True).amin(0).reshape(T, B)
    actor_loss = (alpha * kl - q_pi).mean()
    out.update(critic=critic_loss, actor=actor_loss, kl=kl.detach().mean(1), q=q.detach().mean())
    return out
