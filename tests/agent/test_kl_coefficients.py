"""Direction of every learnable KL coefficient, and which coefficient each mode's loss uses.

The semantics, stated once: a learnable coefficient ``exp(log_coef)`` is trained by the loss
``log_coef * (target - KL)``, so **one optimiser step with its KL above its target raises it**.
Meta-training's and fine-tuning's coefficients are increase-only, as in the public SiMPL code
(``allow_decrease=False``, ``increasing_alpha=True``; their loss is ``log_coef * min(target - KL, 0)``):
a step below the target leaves them where they were (:data:`BELOW_TARGET_LOWERS` = ``False``).
KL-SAC's (the SPiRL baseline's learner) is two-way: below its target it falls
(:data:`KLSAC_BELOW_TARGET_LOWERS`).

Covered: the four meta-training coefficients (``policy_prior``, ``policy_post``, ``enc_prior``,
``enc_post``, each for its own mode: prior-mode KLs only move prior-mode coefficients), the
fine-tuning coefficient of adaptation, and KL-SAC's coefficient. In meta-training the KLs are
controlled exactly with two stand-ins: an encoder whose context Gaussian depends only on the
mode (the set's size), and a policy whose skill Gaussian is the prior shifted by the context's
mean, so every KL is a known number and the tests can put it above or below its target.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from torch import nn

from dcmrl_agent.common.checkpoint import CHECKPOINT_NAME, load_checkpoint
from dcmrl_agent.common.config import sac_preset, skill_preset
from dcmrl_agent.common.nets import init_params_
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.config import meta_preset
from dcmrl_agent.meta.losses import UpdateBatch, meta_losses
from dcmrl_agent.rl.replay import ReplayBuffer
from dcmrl_agent.rl.sac import KLSAC
from dcmrl_agent.skills.model import SkillModel

#: meta-training and fine-tuning: increase-only coefficients (the public code's default)
BELOW_TARGET_LOWERS = False
#: KL-SAC: a coefficient falls when its KL is below its target
KLSAC_BELOW_TARGET_LOWERS = True


def assert_moved(name: str, before: float, after: float, kl_above_target: bool, lowers: bool = BELOW_TARGET_LOWERS) -> None:
    """The one statement of the semantics above."""
    if kl_above_target:
        assert after > before, f"{name}: KL above its target, but the coefficient went {before:.6g} -> {after:.6g}"
    elif lowers:
        assert after < before, f"{name}: KL below its target, but the coefficient went {before:.6g} -> {after:.6g}"
    else:
        assert after == pytest.approx(before, rel=1e-6), f"{name}: increase-only, but it fell {before:.6g} -> {after:.6g}"


# --------------------------------------------------------------------------------- meta-training
OBS, LATENT, CTX = 4, 10, 5
N_PRIOR, N_POST = 4, 8  # transitions per set in prior / posterior mode
T_PRIOR, T_POST, B = 1, 2, 6  # tasks per mode, actor-critic transitions per task
LOG_STD = -10.0  # the stand-in encoder's log-std: contexts are their means to 5e-5


class ModeEncoder(nn.Module):
    """``q(c | X) = N(m, exp(LOG_STD)^2)``, ``m = prior_mean`` for prior-mode sets (``N_PRIOR``
    transitions) and ``post_mean`` for posterior-mode ones, in every dimension."""

    def __init__(self, prior_mean: float, post_mean: float) -> None:
        super().__init__()
        self.prior_mean, self.post_mean = prior_mean, post_mean
        self.anchor = nn.Parameter(torch.zeros(()))

    def forward(self, sets: torch.Tensor, mask=None):
        m = self.prior_mean if sets.shape[-2] == N_PRIOR else self.post_mean
        mean = sets.new_full((*sets.shape[:-2], CTX), m) + 0.0 * self.anchor
        return mean, torch.full_like(mean, LOG_STD)


class ShiftPolicy(nn.Module):
    """``pi(z | s, c) = N(prior_mean + mean(c) prior_std, prior_std^2)``: ``KL(pi || prior) = LATENT / 2 * mean(c)^2``."""

    def __init__(self) -> None:
        super().__init__()
        self.anchor = nn.Parameter(torch.zeros(()))

    def forward(self, obs, context, prior_mean, prior_log_std):
        shift = context.mean(-1, keepdim=True) * prior_log_std.exp()
        return prior_mean + shift + 0.0 * self.anchor, prior_log_std


def enc_kl(m: float) -> float:
    """KL(N(m, s^2 I) || N(0, I)) over CTX dimensions, s = exp(LOG_STD), written out."""
    s2 = math.exp(2 * LOG_STD)
    return CTX * (0.5 * (s2 + m * m - 1.0) - LOG_STD)


def policy_kl(m: float) -> float:
    """KL between two Gaussians of the same scale whose means differ by m in LATENT dimensions."""
    return LATENT * 0.5 * m * m


def meta_agent(**changes) -> MetaAgent:
    cfg = dataclasses.replace(meta_preset("smoke"), contrastive=False, gqvae=False, **changes)
    skill = init_params_(SkillModel(skill_preset("smoke")), torch.Generator().manual_seed(2))
    return MetaAgent(cfg, OBS, LATENT, skill.prior, torch.Generator().manual_seed(0))


def meta_batch(agent: MetaAgent, seed: int = 1) -> UpdateBatch:
    g = torch.Generator().manual_seed(seed)
    T, feat = T_PRIOR + T_POST, agent.feature_dim

    def r(*shape):
        return torch.randn(*shape, generator=g)

    return UpdateBatch(r(T_PRIOR, N_PRIOR, feat), r(T_POST, N_POST, feat), r(T, B, OBS), r(T, B, LATENT), r(T, B, 1),
                       r(T, B, OBS), torch.zeros(T, B, 1))  # fmt: skip


def with_stand_ins(agent: MetaAgent, prior_mean: float, post_mean: float) -> MetaAgent:
    agent.encoder = ModeEncoder(prior_mean, post_mean)
    agent.policy = ShiftPolicy()
    return agent


COEFS = ("policy_prior", "policy_post", "enc_prior", "enc_post")

# (context mean in prior mode, in posterior mode, targets, which coefficients' KLs are above target)
# KLs: encoder 47.5 (m = 0), 50 (m = 1), 57.5 (m = 2); policy 0 (m = 0), 5 (m = 1), 20 (m = 2)
CASES = {
    "prior-mode KLs high": (2.0, 0.0, dict(enc_prior_target=52.0, enc_post_target=52.0, policy_prior_target=10.0, policy_post_target=10.0),
                            {"policy_prior", "enc_prior"}),
    "posterior-mode KLs high": (0.0, 2.0, dict(enc_prior_target=52.0, enc_post_target=52.0, policy_prior_target=10.0, policy_post_target=10.0),
                                {"policy_post", "enc_post"}),
    "prior-mode targets low": (1.0, 1.0, dict(enc_prior_target=45.0, enc_post_target=55.0, policy_prior_target=1.0, policy_post_target=9.0),
                               {"policy_prior", "enc_prior"}),
    "posterior-mode targets low": (1.0, 1.0, dict(enc_prior_target=55.0, enc_post_target=45.0, policy_prior_target=9.0, policy_post_target=1.0),
                                   {"policy_post", "enc_post"}),
    "mixed": (2.0, 0.0, dict(enc_prior_target=60.0, enc_post_target=40.0, policy_prior_target=10.0, policy_post_target=1.0),
              {"policy_prior", "enc_post"}),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES))
def test_meta_coefficients_move_toward_their_own_modes_targets(case):
    prior_mean, post_mean, targets, above = CASES[case]
    agent = with_stand_ins(meta_agent(**targets), prior_mean, post_mean)
    before = {k: float(v) for k, v in agent.kl_coefs().items()}
    optimizer = torch.optim.Adam(agent.trainable(), lr=1e-2)
    stats = meta_losses(agent, meta_batch(agent), torch.Generator().manual_seed(0))
    # the stand-ins give the KLs they were built for, each in its own mode's column
    assert float(stats["kl/encoder_prior"]) == pytest.approx(enc_kl(prior_mean), rel=1e-4)
    assert float(stats["kl/encoder_post"]) == pytest.approx(enc_kl(post_mean), rel=1e-4)
    assert float(stats["kl/policy_prior"]) == pytest.approx(policy_kl(prior_mean), rel=1e-3, abs=1e-4)
    assert float(stats["kl/policy_post"]) == pytest.approx(policy_kl(post_mean), rel=1e-3, abs=1e-4)
    optimizer.zero_grad()
    stats["total"].backward()
    optimizer.step()
    after = {k: float(v) for k, v in agent.kl_coefs().items()}
    for name in COEFS:
        assert_moved(name, before[name], after[name], name in above)


def test_a_mode_without_tasks_leaves_its_coefficients_alone():
    agent = with_stand_ins(meta_agent(), 1.0, 1.0)
    batch = meta_batch(agent)
    batch = dataclasses.replace(batch, post_sets=batch.post_sets[:0], obs=batch.obs[:1], skills=batch.skills[:1], rewards=batch.rewards[:1],
                                next_obs=batch.next_obs[:1], terminated=batch.terminated[:1])  # fmt: skip
    before = {k: float(v) for k, v in agent.kl_coefs().items()}
    optimizer = torch.optim.Adam(agent.trainable(), lr=1e-2)
    meta_losses(agent, batch, torch.Generator().manual_seed(0))["total"].backward()
    optimizer.step()
    after = {k: float(v) for k, v in agent.kl_coefs().items()}
    assert after["policy_post"] == before["policy_post"] and after["enc_post"] == before["enc_post"]
    assert after["policy_prior"] != before["policy_prior"] and after["enc_prior"] != before["enc_prior"]


def test_each_mode_is_penalised_with_its_own_coefficients():
    """loss/actor and loss/encoder_kl re-derived: prior-mode tasks weigh their KLs by the prior-mode
    coefficients, posterior-mode tasks by the posterior-mode ones (Q = 0: the critic's weights are zeroed)."""
    coefs = dict(policy_prior_coef=2.0, policy_post_coef=0.5, enc_prior_coef=3.0, enc_post_coef=0.25)
    targets = dict(policy_prior_target=1.0, policy_post_target=2.0, enc_prior_target=40.0, enc_post_target=60.0)
    agent = with_stand_ins(meta_agent(**coefs, **targets), 1.0, 2.0)
    with torch.no_grad():
        for p in agent.critic.parameters():
            p.zero_()
    stats = meta_losses(agent, meta_batch(agent), torch.Generator().manual_seed(0))
    T = T_PRIOR + T_POST
    actor = (T_PRIOR * 2.0 * policy_kl(1.0) + T_POST * 0.5 * policy_kl(2.0)) / T
    encoder = (T_PRIOR * 3.0 * enc_kl(1.0) + T_POST * 0.25 * enc_kl(2.0)) / T
    assert float(stats["loss/actor"]) == pytest.approx(actor, rel=2e-3)
    assert float(stats["loss/encoder_kl"]) == pytest.approx(encoder, rel=1e-4)
    gap = (lambda g: min(g, 0.0)) if not BELOW_TARGET_LOWERS else (lambda g: g)  # increase-only: only KLs above target count
    coef_loss = (
        math.log(2.0) * gap(1.0 - policy_kl(1.0)) + math.log(0.5) * gap(2.0 - policy_kl(2.0))
        + math.log(3.0) * gap(40.0 - enc_kl(1.0)) + math.log(0.25) * gap(60.0 - enc_kl(2.0))
    )  # fmt: skip
    assert float(stats["loss/kl_coefs"]) == pytest.approx(coef_loss, rel=1e-3)
    for name, value in (("policy_prior", 2.0), ("policy_post", 0.5), ("enc_prior", 3.0), ("enc_post", 0.25)):
        assert float(stats[f"coef/{name}"]) == pytest.approx(value)


# ------------------------------------------------------------------------------------- adaptation
@pytest.mark.parametrize("above", [True, False])
def test_adaptation_coefficient_moves_toward_its_target(tmp_path, above, untrained_meta_run):
    from dcmrl_agent.adapt import AdaptConfig, adapt

    meta = untrained_meta_run(tmp_path)
    cfg = AdaptConfig(condition_episodes=1, episodes=1, max_episode_steps=20, batch_size=8, buffer_size=100,
                      target_kl=0.0 if above else 1e3, init_kl_coef=0.1, lr=1e-2, learning_starts=1)  # fmt: skip
    adapt(cfg, meta, "DCMRLMaze-target-v0", 0, tmp_path / "adapt", device="cpu", progress_bar=False)
    state = load_checkpoint(tmp_path / "adapt" / CHECKPOINT_NAME, ["log_kl_coef"])
    assert_moved("adaptation", 0.1, float(state["log_kl_coef"].exp()), above)


# ------------------------------------------------------------------------------------------ KL-SAC
@pytest.mark.parametrize("above", [True, False])
def test_klsac_coefficient_moves_toward_its_target_in_one_step(above):
    cfg = dataclasses.replace(sac_preset("smoke"), hidden_sizes=(16,), batch_size=32, target_kl=0.0 if above else 1e3, init_kl_coef=0.1)
    agent = KLSAC(3, 2, cfg, seed=0)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(3, 2, 64)
    buf.add_batch(rng.normal(size=(64, 3)), rng.normal(size=(64, 2)), rng.normal(size=64), rng.normal(size=(64, 3)), np.zeros(64))
    agent.update(buf.sample(32, agent.generator))
    assert_moved("KL-SAC", 0.1, agent.kl_coef, above, lowers=KLSAC_BELOW_TARGET_LOWERS)


def test_adaptation_starts_from_the_posterior_mode_coefficient(tmp_path, untrained_meta_run):
    """Fine-tuning continues the posterior mode (the context is inferred): its coefficient is the start."""
    from dcmrl_agent.adapt import AdaptConfig, adapt

    meta = untrained_meta_run(tmp_path, policy_prior_coef=0.02, policy_post_coef=0.005)
    cfg = AdaptConfig(condition_episodes=0, episodes=0, max_episode_steps=20, init_kl_coef=0.0)
    adapt(cfg, meta, "DCMRLMaze-target-v0", 0, tmp_path / "adapt", device="cpu", progress_bar=False)
    state = load_checkpoint(tmp_path / "adapt" / CHECKPOINT_NAME, ["log_kl_coef"])
    assert float(state["log_kl_coef"].exp()) == pytest.approx(0.005)
