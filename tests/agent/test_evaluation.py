"""The installed evaluation protocol (:func:`dcmrl_agent.evaluation.evaluate`): an SB3 agent and a
dcmrl agent scored on the same benchmark the report's way, seeded, with the optional hooks."""

from __future__ import annotations

import numpy as np
import pytest

import dcmrl_agent
from dcmrl_agent.evaluation import evaluate

KW = {"max_episode_steps": 20}


def test_an_sb3_agent_and_a_dcmrl_agent_are_scored_on_the_same_benchmark(tmp_path, untrained_meta_run):
    import gymnasium as gym
    from stable_baselines3 import SAC

    sac = SAC("MlpPolicy", gym.make("DCMRLMaze-target-v0", **KW), seed=0, device="cpu")
    meta = dcmrl_agent.load(untrained_meta_run(tmp_path))
    a = evaluate(sac, "maze", tasks=[0, 1], seeds=[0, 1], episodes=3, env_kwargs=KW)
    b = evaluate(meta, "maze", tasks=[0, 1], seeds=[0, 1], episodes=3, condition_episodes=2, env_kwargs=KW)
    assert set(a.scores) == set(b.scores) == {(0, 0), (0, 1), (1, 0), (1, 1)}
    assert all(len(s) == 3 for s in b.scores.values())
    assert meta.context is not None  # conditioned on the last run's task
    assert list(a.summary(reps=200)) == ["final"] and set(b.summary(reps=200)) == {"final"}
    point, low, high = a.summary(reps=200)["final"]
    assert 0.0 <= low <= point <= high <= 1.0
    # seeded: the same call gives the same scores
    again = evaluate(meta, "maze", tasks=[0, 1], seeds=[0, 1], episodes=3, condition_episodes=2, env_kwargs=KW)
    assert all(np.array_equal(again.scores[k], b.scores[k]) for k in b.scores)


def test_scores_and_hooks(tmp_path, untrained_skills):
    agent = dcmrl_agent.load(untrained_skills(tmp_path / "skills"))
    seen = []
    agent.update = seen.append  # a learning hook: called after every scored episode
    result = evaluate(agent, "maze", tasks=[3], seeds=[0], episodes=12, condition_episodes=0, env_kwargs=KW)
    assert len(seen) == 12 and seen[0].task == 3 and seen[0].actions.shape == (20, 2) and seen[0].truncated
    result.scores[(3, 0)][:] = [0] * 9 + [1] * 3  # scored as the report: episode 10 = mean of episodes 1-10
    assert result.run_scores(10) == {(3, 0): pytest.approx(0.1)}
    assert result.run_scores(12) == {(3, 0): pytest.approx(0.3)}  # episodes 3-12
    with pytest.raises(ValueError, match="out of range"):
        evaluate(agent, "maze", tasks=[10], episodes=1, env_kwargs=KW)
    with pytest.raises(TypeError, match="needs a meta-trained agent"):  # a skills agent cannot condition
        evaluate(agent, "maze", tasks=[0], episodes=1, condition_episodes=2, env_kwargs=KW)
    with pytest.raises(ValueError, match="no condition"):
        evaluate(object(), "maze", tasks=[0], episodes=1, condition_episodes=2, env_kwargs=KW)
