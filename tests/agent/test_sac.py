import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from dcmrl_agent.common.config import SACConfig, sac_preset
from dcmrl_agent.common.nets import GaussianMLP, init_params_
from dcmrl_agent.rl.replay import ReplayBuffer
from dcmrl_agent.rl.sac import KLSAC, Callback, learn

CFG = dataclasses.replace(sac_preset("smoke"), hidden_sizes=(32, 32), batch_size=32)


def _filled_buffer(obs_dim=4, act_dim=3, n=200, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(obs_dim, act_dim, n)
    buf.add_batch(rng.normal(size=(n, obs_dim)), rng.normal(size=(n, act_dim)), rng.normal(size=n),
                  rng.normal(size=(n, obs_dim)), rng.random(n) < 0.1)  # fmt: skip
    return buf


def test_replay_buffer_wraps_and_samples():
    buf = ReplayBuffer(2, 1, capacity=5)
    for i in range(7):
        buf.add(np.full(2, i), np.full(1, i), float(i), np.full(2, i + 1), i == 6)
    assert len(buf) == 5 and buf.pos == 2
    assert sorted(buf.rewards[:, 0].tolist()) == [2, 3, 4, 5, 6]
    batch = buf.sample(16, torch.Generator().manual_seed(0))
    assert batch.obs.shape == (16, 2) and batch.rewards.shape == (16, 1)
    assert torch.equal(batch.next_obs, batch.obs + 1)
    assert torch.equal(batch.terminated[:, 0], (batch.rewards[:, 0] == 6).float())


def test_update_runs_and_reports_sb3_keys():
    agent = KLSAC(4, 3, CFG, seed=0)
    stats = agent.update(_filled_buffer().sample(32, agent.generator))
    assert set(stats) >= {"train/actor_loss", "train/critic_loss", "train/kl_coef", "train/kl"}
    assert all(torch.isfinite(v) for v in stats.values())
    assert agent.n_updates == 1
    assert agent.act(np.zeros(4, np.float32)).shape == (3,)
    assert agent.act(np.zeros((5, 4), np.float32), deterministic=True).shape == (5, 3)


@pytest.mark.parametrize("target_kl, direction", [(1e-4, 1), (1e4, -1)])
def test_kl_coefficient_moves_toward_the_target(target_kl, direction):
    agent = KLSAC(4, 3, dataclasses.replace(CFG, target_kl=target_kl, lr=1e-2), seed=0)
    buf = _filled_buffer()
    before = agent.kl_coef
    for _ in range(20):
        agent.update(buf.sample(32, agent.generator))
    assert (agent.kl_coef - before) * direction > 0


def test_fixed_kl_coefficient():
    agent = KLSAC(4, 3, dataclasses.replace(CFG, learn_kl_coef=False, init_kl_coef=0.3), seed=0)
    agent.update(_filled_buffer().sample(32, agent.generator))
    assert agent.kl_coef == pytest.approx(0.3)


def test_one_backward_gives_each_network_only_its_own_gradient():
    """The critics' gradients equal those of the critic loss alone (the actor reads detached weights)."""
    agent = KLSAC(4, 3, CFG, seed=0)
    batch = _filled_buffer().sample(32, torch.Generator().manual_seed(1))
    agent.generator.manual_seed(2)
    agent.optimizer.step = lambda: None  # keep the weights; inspect the gradients
    agent.update(batch)
    fused = [p.grad.clone() for p in agent.critic.parameters()]
    # the critic loss alone, with the same noise
    agent.generator.manual_seed(2)
    c = agent.config
    with torch.no_grad():
        nm, nls = agent.actor(batch.next_obs)
        from dcmrl_agent.common.nets import kl_diag_gaussians, rsample

        nz = rsample(nm, nls, agent.generator)
        nkl = kl_diag_gaussians(nm, nls, torch.zeros_like(nm), torch.zeros_like(nm))[:, None].clamp(max=c.kl_clip)
        target = batch.rewards + c.gamma * (1 - batch.terminated) * (
            agent.critic_target(torch.cat([batch.next_obs, nz], -1)).amin(0) - agent.kl_coef * nkl
        )
    agent.critic.zero_grad()
    q = agent.critic(torch.cat([batch.obs, batch.actions], -1))
    (0.5 * (q - target).pow(2).mean(dim=(1, 2)).sum()).backward()
    for a, b in zip(fused, agent.critic.parameters()):
        assert torch.allclose(a, b.grad, atol=1e-6)


def test_prior_is_frozen_and_targets_track_slowly():
    prior = GaussianMLP(4, 3, [16])
    agent = KLSAC(4, 3, CFG, prior=prior, seed=0)
    before = [p.clone() for p in prior.parameters()]
    target_before = [p.clone() for p in agent.critic_target.parameters()]
    buf = _filled_buffer()
    for _ in range(3):
        agent.update(buf.sample(32, agent.generator))
    assert all(torch.equal(a, b) for a, b in zip(before, prior.parameters()))
    moved = [(a - b).abs().max() for a, b in zip(target_before, agent.critic_target.parameters())]
    live = [(a - b).abs().max() for a, b in zip(agent.critic.parameters(), agent.critic_target.parameters())]
    assert max(moved) > 0 and max(moved) < max(live)


def test_training_state_round_trip_is_exact():
    buf = _filled_buffer()
    a = KLSAC(4, 3, CFG, seed=0)
    for _ in range(3):
        a.update(buf.sample(32, a.generator))
    state = a.training_state()
    b = KLSAC(4, 3, CFG, seed=99)
    b.load_training_state(state)
    sa = a.update(buf.sample(32, a.generator))
    sb = b.update(buf.sample(32, b.generator))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


class _Line(gym.Env):
    """1-D: reward for pushing right; episodes of 8 steps."""

    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = spaces.Box(-4.0, 4.0, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([self.t / 8, float(action[0])], np.float32)
        return obs, float(np.clip(action[0], -1, 1)), False, self.t >= 8, {"is_success": action[0] > 0, "low_level_steps": 10}


def test_learn_calls_back_and_counts_low_level_steps():
    class Recorder(Callback):
        def __init__(self):
            self.episodes, self.steps, self.started, self.ended = [], 0, False, False

        def on_training_start(self, agent):
            self.started = True

        def on_step(self, agent, step):
            self.steps = step
            return True

        def on_episode_end(self, agent, record):
            self.episodes.append(record)

        def on_training_end(self, agent):
            self.ended = True

    cfg = dataclasses.replace(CFG, learning_starts=10, buffer_size=100)
    agent = KLSAC(2, 3, cfg, seed=0)
    rec = Recorder()
    records = learn(agent, _Line(), total_episodes=4, seed=0, callback=rec)
    assert rec.started and rec.ended and len(records) == 4 and rec.episodes == records
    assert [r.env_steps for r in records] == [80, 160, 240, 320] and rec.steps == 32
    assert agent.n_updates == 32 - 10 + 1
    assert isinstance(SACConfig().hidden_sizes, tuple)


def _prior(obs_dim=4, act_dim=3):
    return init_params_(GaussianMLP(obs_dim, act_dim, [16, 16]), torch.Generator().manual_seed(3)).requires_grad_(False)


def test_buffer_caches_the_prior_of_each_transition():
    prior = _prior()
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(4, 3, 50, prior=prior)
    buf.add_batch(rng.normal(size=(30, 4)), rng.normal(size=(30, 3)), rng.normal(size=30), rng.normal(size=(30, 4)), np.zeros(30))
    buf.add(rng.normal(size=4), rng.normal(size=3), 1.0, rng.normal(size=4), False)
    batch = buf.sample(64, torch.Generator().manual_seed(0))
    mean, log_std, next_mean, next_log_std = batch.prior
    with torch.no_grad():
        want_mean, want_log_std = prior(batch.obs)
        want_next_mean, want_next_log_std = prior(batch.next_obs)
    for got, want in ((mean, want_mean), (log_std, want_log_std), (next_mean, want_next_mean), (next_log_std, want_next_log_std)):
        assert got.shape == (64, 3)
        torch.testing.assert_close(got, want)
    with pytest.raises(ValueError, match="width"):
        ReplayBuffer(4, 3, 50).load_state_dict(buf.state_dict())


def test_update_with_cached_prior_matches_evaluating_it():
    prior = _prior()
    rng = np.random.default_rng(1)
    data = (rng.normal(size=(100, 4)), rng.normal(size=(100, 3)), rng.normal(size=100), rng.normal(size=(100, 4)), rng.random(100) < 0.1)
    stats = []
    for cached in (False, True):
        agent = KLSAC(4, 3, CFG, prior=prior, seed=0)
        buf = agent.make_buffer(100) if cached else ReplayBuffer(4, 3, 100)
        assert (buf.prior is not None) == cached
        buf.add_batch(*data)
        stats.append([agent.update(buf.sample(32, agent.generator)) for _ in range(3)])
    for a, b in zip(*stats):
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)
