"""Score any agent on a benchmark's tasks exactly as the project's report scores its own runs.

::

    import dcmrl_agent
    from dcmrl_agent.evaluation import evaluate

    agent = dcmrl_agent.load("pretrained:maze-simpl")
    result = evaluate(agent, "maze", episodes=30, condition_episodes=20, tasks=[0, 1, 2], seeds=[0])
    result.summary()        # {"ep30": (mean, low, high), "final": ...}: 95% stratified bootstrap intervals

An **agent** is anything with Stable-Baselines3's
``predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)``: an SB3
model, an agent of :func:`dcmrl_agent.load`, your own. Hooks it may have, used when present:

* ``reset(seed)``: called before each episode with the episode's seed (its env reset uses the same);
* ``condition(env, episodes, seed)``: called once per run before the scored episodes when
  ``condition_episodes > 0`` (meta-learners infer the task there). The conditioning episodes are
  not scored (the papers do not log them) but are counted: the first scored episode is number
  ``condition_episodes + 1``, so ``ep30`` means episodes 21-30 as in the report;
* ``update(episode)``: called after each scored episode with its :class:`Episode` (agents that
  fine-tune on the task, the papers' protocol after conditioning); without it the protocol is
  zero-shot.

Scoring (:mod:`dcmrl_agent.stats`): a run's score at episode K is its mean score (maze: success;
kitchen: subtasks completed in order) over its scored episodes among K-9..K; the aggregate over
runs is the mean with a 95% bootstrap interval, stratified over the tasks. Each run is one
(task, seed); episode ``k`` of run (task, seed) resets with seed ``SeedSequence([seed, task, k])``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Optional, Union

import numpy as np

#: checkpoints of :meth:`EvaluationResult.summary` (those the budget reaches), as the report's
CHECKPOINTS = (10, 20, 30, 50, 100, 200, 500)


@dataclass
class Episode:
    """One scored episode: what the agent saw and did, for an ``update`` hook."""

    task: int
    seed: int
    observations: np.ndarray  # (T + 1, obs_dim)
    actions: np.ndarray  # (T, action_dim)
    rewards: np.ndarray  # (T,)
    terminated: bool
    truncated: bool
    score: float
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class EvaluationResult:
    """Per-episode scores of every run: ``scores[(task, seed)]`` is an array over the scored episodes."""

    benchmark: str
    split: str
    condition_episodes: int
    scores: dict[tuple[int, int], np.ndarray]

    def run_scores(self, episode: int, window: int = 10) -> dict[tuple[int, int], float]:
        """Each run's score at ``episode`` (numbered from 1, conditioning episodes counted)."""
        from dcmrl_agent.stats import score_at

        return {key: score_at(*self._padded(s), episode, window) for key, s in self.scores.items()}

    def summary(self, window: int = 10, seed: int = 0, reps: Optional[int] = None) -> dict[str, tuple[float, float, float]]:
        """``{"epK": (mean, low, high), ..., "final": ...}`` over the runs (NaN bounds with one run)."""
        from dcmrl_agent import stats

        last = self.condition_episodes + max(len(s) for s in self.scores.values())
        points = [k for k in CHECKPOINTS if self.condition_episodes < k <= last]
        out = {}
        kw = {"seed": seed, **({"reps": reps} if reps else {})}
        for name, k in [*((f"ep{k}", k) for k in points), ("final", last)]:
            values = self.run_scores(k, window)
            m = stats.score_matrix([t for t, _ in values], list(values.values()))
            if m is not None:
                out[name] = stats.aggregate_estimates(m, ("mean",), **kw)["mean"]
        return out

    def _padded(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.condition_episodes
        score = np.concatenate([np.zeros(n), s])
        return score, np.concatenate([np.ones(n, int), np.zeros(len(s), int)])


def episode_seed(seed: int, task: int, k: int) -> int:
    """The reset seed of scored episode ``k`` of run (``task``, ``seed``)."""
    return int(np.random.SeedSequence([int(seed), int(task), int(k)]).generate_state(1)[0])


def _score(info: dict[str, Any], domain: str) -> float:
    if domain == "kitchen":
        return float(len(info.get("completed", ())))
    return float(bool(info.get("success", False)))


def evaluate(
    agent: Any,
    benchmark: Union[str, Any] = "maze",
    *,
    split: str = "test",
    tasks: Optional[Sequence[int]] = None,
    seeds: Sequence[int] = (0,),
    episodes: int = 10,
    condition_episodes: int = 0,
    deterministic: bool = False,
    env_kwargs: Optional[dict[str, Any]] = None,
    progress_bar: bool = False,
) -> EvaluationResult:
    """Run ``agent`` on every (task, seed) of ``benchmark``'s ``split`` and keep each episode's score.

    Args:
        agent: see the module docstring.
        benchmark: a name of :func:`dcmrl_envs.list_benchmarks` or a :class:`dcmrl_envs.Benchmark`.
        split: ``"test"`` (the default: the benchmark's first test split), ``"train"`` or a named test split
            (``maze-top``: ``aligned``, ``misaligned``).
        tasks: task indices of the split (default: all).
        seeds: one run per task and seed.
        episodes: scored episodes per run (after the conditioning ones).
        condition_episodes: episodes handed to the agent's ``condition`` hook first (0 = none).
        deterministic: passed to ``predict``.
        env_kwargs: ``gym.make`` keyword arguments (e.g. ``{"max_episode_steps": 500}``).

    Raises:
        ValueError: a bad count, an unknown split or task, or ``condition_episodes`` for an agent without ``condition``.
    """
    import dcmrl_envs

    bench = dcmrl_envs.benchmark(benchmark) if isinstance(benchmark, str) else benchmark
    if episodes < 1 or condition_episodes < 0:
        raise ValueError(f"episodes must be >= 1 and condition_episodes >= 0, got {episodes} and {condition_episodes}")
    if condition_episodes and not hasattr(agent, "condition"):
        raise ValueError("condition_episodes > 0, but the agent has no condition(env, episodes, seed) method")
    if not seeds:
        raise ValueError("seeds must name at least one seed")
    if split == "test":
        split = bench.tests[0].name
    probe = bench.make_env(split, **(env_kwargs or {}))
    n_tasks = len(probe.unwrapped.tasks)
    domain = bench.domain
    probe.close()
    task_ids = list(range(n_tasks)) if tasks is None else [int(t) for t in tasks]
    bad = [t for t in task_ids if not 0 <= t < n_tasks]
    if bad:
        raise ValueError(f"tasks {bad} out of range: {bench.name}'s {split!r} split has tasks 0..{n_tasks - 1}")
    from tqdm.auto import tqdm

    scores: dict[tuple[int, int], np.ndarray] = {}
    runs = [(t, int(s)) for t in task_ids for s in seeds]
    for task, seed in tqdm(runs, disable=not progress_bar, desc=f"evaluate {bench.name}", unit="run"):
        env = bench.make_env(split, **(env_kwargs or {}))
        env.unwrapped.set_task(task)
        if condition_episodes:
            agent.condition(env, episodes=condition_episodes, seed=int(np.random.SeedSequence([seed, task]).generate_state(1)[0]) % 2**31)
        run = []
        for k in range(episodes):
            s = episode_seed(seed, task, k)
            if hasattr(agent, "reset"):
                agent.reset(seed=s)
            obs, info = env.reset(seed=s)
            observations, actions, rewards = [obs], [], []
            state, start, terminated, truncated = None, np.ones(1, bool), False, False
            while not (terminated or truncated):
                action, state = agent.predict(obs, state=state, episode_start=start, deterministic=deterministic)
                start = np.zeros(1, bool)
                obs, reward, terminated, truncated, info = env.step(action)
                observations.append(obs)
                actions.append(np.asarray(action))
                rewards.append(float(reward))
            score = _score(info, domain)
            run.append(score)
            if hasattr(agent, "update"):
                agent.update(Episode(task, seed, np.stack(observations), np.stack(actions), np.asarray(rewards),
                                     bool(terminated), bool(truncated), score, dict(info)))  # fmt: skip
        env.close()
        scores[(task, seed)] = np.asarray(run, dtype=np.float64)
    return EvaluationResult(bench.name, split, condition_episodes, scores)
