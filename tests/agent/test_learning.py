"""Learning checks, seconds each: the learners push the right way on one-dimensional toy tasks.

These are the tests that fail when a sign is wrong (the actor's Q, the KL coefficient's loss, the
KL penalty): a unit test of shapes and gradients passes with either sign, a learner that must
reach a goal does not.

* KL-regularised SAC (:mod:`dcmrl_agent.rl.sac`) on a bandit whose reward is the action itself
  (clipped): the policy's mean must move right, away from its N(0, 1) prior.
* SB3's SAC through the baseline wrapper (:func:`dcmrl_agent.baselines.sac.run_sac`) on a line
  whose reward is for moving right.
* The meta-learner (:class:`~dcmrl_agent.meta.agent.MetaAgent` + :func:`~dcmrl_agent.meta.losses.meta_losses`
  + :class:`~dcmrl_agent.meta.buffers.TaskBuffers`) on a two-task family: the goal is left or
  right, hidden; the reward reveals it. After a short meta-training, the policy conditioned in
  posterior mode on each task's transitions goes the right way in both tasks, and the two
  inferred contexts differ.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from dcmrl_agent.common.collect import EpisodeResult
from dcmrl_agent.common.config import sac_preset
from dcmrl_agent.meta.agent import MetaAgent
from dcmrl_agent.meta.buffers import TaskBuffers
from dcmrl_agent.meta.config import meta_preset
from dcmrl_agent.meta.losses import UpdateBatch, meta_losses
from dcmrl_agent.rl.sac import KLSAC, StandardNormalPrior, learn


# ------------------------------------------------------------------------------------------ KL-SAC
class RightBandit(gym.Env):
    """One step per episode; the reward is the action, clipped to [-1, 1]: the best action is >= 1."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-4.0, 4.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        a = float(np.asarray(action).reshape(-1)[0])
        return np.zeros(1, np.float32), float(np.clip(a, -1.0, 1.0)), True, False, {"is_success": a > 0.5}


def test_klsac_learns_to_push_right():
    """300 updates: the policy's mean moves from the prior's 0 to the right (a flipped Q sign moves it left)."""
    cfg = dataclasses.replace(
        sac_preset("smoke"), hidden_sizes=(32, 32), batch_size=64, buffer_size=1000, learning_starts=64,
        lr=3e-3, target_kl=1.0, init_kl_coef=0.1,
    )  # fmt: skip
    agent = KLSAC(1, 1, cfg, seed=0)
    records = learn(agent, RightBandit(), total_episodes=cfg.learning_starts + 300, seed=0)
    mean = float(agent.act(np.zeros(1, np.float32), deterministic=True)[0])
    assert mean > 0.5, f"the policy's mean went to {mean:.2f}, not right"
    assert np.mean([r.ret for r in records[-50:]]) > 0.3
    # the KL coefficient steered the KL toward its target: neither collapsed to 0 nor ran away
    assert 1e-3 < agent.kl_coef < 10.0


class _FarPrior(torch.nn.Module):
    """A prior whose samples (~100) cannot be mistaken for the fresh policy's (~0)."""

    def forward(self, obs):
        return torch.full((*obs.shape[:-1], 1), 100.0), torch.full((*obs.shape[:-1], 1), -5.0)


class _Recording(RightBandit):
    def __init__(self):
        self.actions = []

    def step(self, action):
        self.actions.append(float(np.asarray(action).reshape(-1)[0]))
        return super().step(action)


def test_learn_acts_from_the_prior_for_exactly_learning_starts_steps():
    cfg = dataclasses.replace(sac_preset("smoke"), hidden_sizes=(8,), batch_size=8, buffer_size=100, learning_starts=7)
    agent = KLSAC(1, 1, cfg, prior=_FarPrior(), seed=0)
    env = _Recording()
    learn(agent, env, total_episodes=12, seed=0)
    from_prior = [a > 50 for a in env.actions]
    assert from_prior == [True] * 7 + [False] * 5
    assert agent.n_updates == (12 - 7 + 1) * cfg.gradient_steps  # updates from step learning_starts on


# ------------------------------------------------------------------------------------- SB3 baseline
class RightLine(gym.Env):
    """A 1-D line, x in [-1, 1], start at 0; reward = how far right the step went; 10 steps.

    ``tasks`` and the ``task_id`` option make it look like a dcmrl family to the baseline's wrappers.
    """

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    tasks = ("right",)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = 0.0, 0
        return np.array([self.x], np.float32), {}

    def step(self, action):
        a = float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        self.t += 1
        self.x = float(np.clip(self.x + 0.1 * a, -1.0, 1.0))
        return np.array([self.x], np.float32), a, False, self.t >= 10, {"is_success": self.x > 0.5}


@pytest.fixture
def right_line_id():
    env_id = "TestRightLineMaze-v0"  # "maze" in the id: the baseline takes its maze preset
    gym.register(env_id, entry_point=RightLine, max_episode_steps=10)
    yield env_id
    gym.registry.pop(env_id, None)


def test_sb3_sac_baseline_learns_to_push_right(right_line_id, tmp_path, monkeypatch):
    import dcmrl_agent.baselines.common as baselines_common
    import dcmrl_agent.baselines.sac as sac_baseline
    from dcmrl_agent.common.config import BaselineConfig, SACConfig
    from dcmrl_agent.common.utils import read_csv

    sac = SACConfig(hidden_sizes=(32, 32), lr=3e-3, batch_size=64, buffer_size=2000, learning_starts=50, gamma=0.95, tau=0.01)
    monkeypatch.setattr(baselines_common, "baseline_preset", lambda name, domain: BaselineConfig(sac=sac, episodes=40))
    result = sac_baseline.run_sac(right_line_id, 0, str(tmp_path / "sac"), preset="smoke", seed=0, device="cpu")
    assert result.episodes == 40
    returns = [float(r["return"]) for r in read_csv(tmp_path / "sac" / "episodes.csv")]
    assert np.mean(returns[-10:]) > 5.0, returns  # 10 steps: the best return is 10, a random policy's 0
    # the wrapper handed SB3 the configured hyperparameters
    from stable_baselines3 import SAC

    model = SAC.load(tmp_path / "sac" / "sb3_sac.zip", device="cpu")
    assert (model.gamma, model.tau, model.batch_size, model.learning_starts, model.buffer_size) == (0.95, 0.01, 64, 50, 2000)
    assert model.learning_rate == 3e-3 and model.policy_kwargs["net_arch"] == [32, 32]


# --------------------------------------------------------------------------------- the meta-learner
LEFT, RIGHT = -1.0, 1.0


def _episode(direction: float, skills: np.ndarray) -> EpisodeResult:
    """Bandit transitions of the left/right family: s = 0, reward clip(direction * z), terminated."""
    n = len(skills)
    rewards = np.clip(direction * skills[:, 0], -1.0, 1.0).astype(np.float32)
    zeros = np.zeros((n, 1), np.float32)
    return EpisodeResult(zeros, skills.astype(np.float32), rewards, np.ones(n, np.float32), zeros, float(rewards.sum()), False, n)


def _toy_meta_config():
    return dataclasses.replace(
        meta_preset("smoke"), contrastive=False, gqvae=False, context_dim=2, hidden_sizes=(32, 32),
        encoder_hidden=16, encoder_heads=2, encoder_inducing=4, prior_transitions=4, posterior_transitions=32,
        prior_tasks_per_update=1, posterior_tasks_per_update=2, batch_per_task=64, buffer_size=1000,
        encoder_episodes=4, lr=3e-3, policy_prior_coef=0.01, policy_post_coef=0.01, policy_post_target=1.0,
    )  # fmt: skip


def test_meta_learner_reaches_both_goals_in_posterior_mode():
    """~2 s of meta-training on the two-task line: posterior-mode policies go left in the left task
    and right in the right task, from contexts inferred from each task's transitions."""
    cfg = _toy_meta_config()
    gen = torch.Generator().manual_seed(0)
    agent = MetaAgent(cfg, 1, 1, StandardNormalPrior(1), gen)
    optimizer = torch.optim.Adam(agent.trainable(), lr=cfg.lr)
    buffers = TaskBuffers(2, 1, 1, cfg, torch.device("cpu"), prior=agent.prior)
    rng = np.random.default_rng(0)
    directions = (LEFT, RIGHT)
    for task, d in enumerate(directions):  # exploration data: skills from the prior
        for _ in range(4):
            buffers.add(task, _episode(d, rng.normal(size=(64, 1))), to_encoder=True)

    for _ in range(250):
        prior_task, post_tasks = rng.integers(2, size=1), rng.permutation(2)
        tasks = np.concatenate([prior_task, post_tasks])
        rows = [buffers.ac[int(k)].sample(cfg.batch_per_task, gen) for k in tasks]
        batch = UpdateBatch(
            torch.stack([buffers.encoder_set(int(k), cfg.prior_transitions, gen) for k in prior_task]),
            torch.stack([buffers.encoder_set(int(k), cfg.posterior_transitions, gen) for k in post_tasks]),
            torch.stack([b.obs for b in rows]), torch.stack([b.actions for b in rows]), torch.stack([b.rewards for b in rows]),
            torch.stack([b.next_obs for b in rows]), torch.stack([b.terminated for b in rows]), None,
            tuple(torch.stack([b.prior[i] for b in rows]) for i in range(4)),
        )  # fmt: skip
        stats = meta_losses(agent, batch, gen)
        optimizer.zero_grad()
        stats["total"].backward()
        optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(agent.critic_target.parameters()), list(agent.critic.parameters()), cfg.tau)

    with torch.no_grad():
        sets = torch.stack([buffers.encoder_set(k, cfg.posterior_transitions, gen) for k in range(2)])
        _, _, ctx, _ = agent.context_dist(sets)
        means, _ = agent.policy_dist(torch.zeros(2, 1), ctx)
    left, right = float(means[0, 0]), float(means[1, 0])
    assert left < -0.3 and right > 0.3, f"posterior-mode skills: left task {left:.2f}, right task {right:.2f}"
    assert float((ctx[0] - ctx[1]).norm()) > 0.1, ctx
