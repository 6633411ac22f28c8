"""The Python agent API (:func:`dcmrl_agent.load`, :class:`dcmrl_agent.policy.Agent`): SB3-style
``predict`` that acts as the training code's collector does (same seed, same skills and
observations), conditioning a meta-learner on a task of your own, and one-line errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import dcmrl_agent
import dcmrl_envs  # noqa: F401  (registers the ids)
from dcmrl_agent.common.checkpoint import CheckpointError
from dcmrl_agent.common.collect import collect_episodes

STEPS = 60


def _env(**kwargs) -> gym.Env:
    return gym.make("DCMRLMaze-target-v0", max_episode_steps=STEPS, **kwargs)


def _rollout(agent, env, seed: int, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """One episode with predict: the observations and skills at each skill boundary."""
    obs, _ = env.reset(seed=seed)
    agent.reset(seed=seed)
    starts, skills = [], []
    for t in range(STEPS):
        if t % agent.horizon == 0:
            starts.append(obs.copy())
        action, _ = agent.predict(obs, deterministic=deterministic)
        if t % agent.horizon == 0:
            skills.append(agent._state.skill[0].copy())
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return np.stack(starts), np.stack(skills)


def _collector(agent, env, seed: int, high, deterministic: bool = False):
    (ep,) = collect_episodes([env], high, agent._skills.act, [seed], agent.horizon, agent.latent_bound,
                             max_steps=STEPS, deterministic=deterministic)  # fmt: skip
    return ep


def test_a_skills_run_acts_as_the_collector(tmp_path, untrained_skills):
    agent = dcmrl_agent.load(untrained_skills(tmp_path / "skills"))
    assert agent.kind == "pretrain-skills" and agent.horizon == 10 and not agent.is_meta
    for deterministic in (False, True):
        starts, skills = _rollout(agent, _env(), seed=3, deterministic=deterministic)
        ep = _collector(agent, _env(), 3, agent._high, deterministic)
        np.testing.assert_allclose(starts, ep.obs, atol=1e-5)
        np.testing.assert_allclose(skills, ep.skills, atol=1e-5)
    dist = agent.skill_distribution(np.zeros(4))
    assert dist.mean.shape == (1, 10) and (dist.std > 0).all()


def test_a_meta_learner_conditions_on_a_goal_of_your_own_and_acts_with_that_context(tmp_path, untrained_meta_run):
    agent = dcmrl_agent.load(untrained_meta_run(tmp_path))
    assert agent.is_meta and agent.context is None
    env = _env(goals=[(12, 7)])
    context = agent.condition(env, episodes=2, seed=0)
    assert context.shape == (agent._meta.config.context_dim,) and np.isfinite(context).all()
    np.testing.assert_array_equal(agent.condition(_env(goals=[(12, 7)]), episodes=2, seed=0), context)  # seeded
    c = torch.as_tensor(context)[None]
    starts, skills = _rollout(agent, env, seed=5)
    ep = _collector(agent, _env(goals=[(12, 7)]), 5, lambda o, _i: agent._meta.policy_dist(o, c.expand(o.shape[0], -1)))
    np.testing.assert_allclose(starts, ep.obs, atol=1e-5)
    np.testing.assert_allclose(skills, ep.skills, atol=1e-5)
    agent.set_context(None)
    assert agent.context is None
    with pytest.raises(ValueError, match="context must have"):
        agent.set_context([1.0, 2.0])


def test_batched_predict_with_episode_starts_and_an_explicit_state(tmp_path, untrained_skills):
    agent = dcmrl_agent.load(untrained_skills(tmp_path / "skills"))
    state = agent.initial_state(n_envs=3, seed=0)
    obs = np.zeros((3, 4), np.float32)
    actions, state = agent.predict(obs, state)
    assert actions.shape == (3, 2) and state is not None and state.steps.tolist() == [1, 1, 1]
    first = state.skill.copy()
    for _ in range(4):
        _, state = agent.predict(obs, state)
    _, state = agent.predict(obs, state, episode_start=[False, True, False])  # env 1 starts over: a new skill now
    assert state.steps.tolist() == [6, 1, 6]
    np.testing.assert_array_equal(state.skill[[0, 2]], first[[0, 2]])
    assert not np.allclose(state.skill[1], first[1])


def test_clear_errors(tmp_path, untrained_skills):
    agent = dcmrl_agent.load(untrained_skills(tmp_path / "skills"))
    with pytest.raises(TypeError, match="needs a meta-trained agent"):
        agent.condition(_env())
    with pytest.raises(ValueError, match=r"observation must have shape \(4,\)"):
        agent.predict(np.zeros(5))
    with pytest.raises(CheckpointError, match="load"):
        dcmrl_agent.load(tmp_path / "nothing")


def test_adapt_a_meta_learner_to_a_goal_of_your_own_from_the_cli(tmp_path, untrained_meta_run, capsys):
    import json

    from dcmrl_agent.cli import main
    from tests.cli_helpers import one_error_line

    meta = untrained_meta_run(tmp_path)
    common = ["adapt", "--meta", meta, "--env", "DCMRLMaze-target-v0", "--task", "0", "--preset", "smoke", "--device", "cpu",
              "--no-progress"]  # fmt: skip
    out = tmp_path / "adapt"
    assert main([*common, "--env-kwargs", '{"goals": [[12, 7]]}', "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["env_kwargs"] == {"goals": [[12, 7]]}
    capsys.readouterr()
    assert main([*common, "--env-kwargs", '{"no_such_kwarg": 1}', "--out", str(tmp_path / "bad")]) == 2
    one_error_line(capsys, "no_such_kwarg")
    assert not (tmp_path / "bad").exists()


def test_an_unconditioned_meta_learner_draws_a_seeded_prior_context_per_episode(tmp_path, untrained_meta_run):
    agent = dcmrl_agent.load(untrained_meta_run(tmp_path))
    obs = np.zeros(4, np.float32)

    def contexts(seed: int) -> list[np.ndarray]:
        agent.reset(seed=seed)
        agent.predict(obs)
        first = agent._state.context[0].copy()
        agent.predict(obs, episode_start=[True])  # a new episode: a new prior-mode context
        return [first, agent._state.context[0].copy()]

    a, b = contexts(3), contexts(3)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.allclose(a[0], a[1]) and not np.allclose(a[0], contexts(4)[0])
    agent.reset(seed=3)
    agent.predict(obs, deterministic=True)
    np.testing.assert_array_equal(agent._state.context[0], 0.0)  # the prior's mean
