"""Load a trained dcmrl agent and act with it from Python, in Stable-Baselines3's convention.

::

    import gymnasium as gym
    import dcmrl_agent

    agent = dcmrl_agent.load("pretrained:maze-simpl")          # any run directory, or pretrained:NAME
    env = gym.make("DCMRLMaze-target-v0", goals=[(12, 7)])      # a goal of your own
    agent.condition(env, episodes=20, seed=0)                   # meta-learners: infer the task's context
    obs, info = env.reset(seed=1)
    agent.reset(seed=1)                                         # a new episode (and its skill noise)
    for _ in range(2000):
        action, _ = agent.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break

What acts, by the run's kind (the ``stage`` of its ``config.json``):

* ``meta-train`` (DCMRL, SiMPL): the high-level policy ``pi(z | s, c)`` over the frozen skills. Until
  :meth:`Agent.condition` (or :meth:`Agent.set_context`) the context is the prior mode's, a fresh
  ``c ~ N(0, I)`` per episode (its mean, 0, with ``deterministic=True``), as the conditioning
  episodes of meta-testing; after it, the inferred context, fixed.
* ``adapt``: the fine-tuned policy with the context its adaptation inferred.
* ``baseline-spirl``: the fine-tuned policy over skills; ``pretrain-skills``: the skill prior.
* ``baseline-sac``: SB3's SAC on primitive actions (``predict`` is SB3's own).

A skill-based agent draws a skill every ``horizon`` steps (10) and runs it closed loop, exactly as
the training code's collector (:func:`~dcmrl_agent.common.collect.collect_episodes`): with the same
seed (``agent.reset(seed=s)`` and ``env.reset(seed=s)``), the same actions.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch

from dcmrl_agent.common.checkpoint import CheckpointError, load_config_json
from dcmrl_agent.common.utils import resolve_device

KINDS = ("pretrain-skills", "meta-train", "adapt", "baseline-spirl", "baseline-sac")


@dataclass(frozen=True)
class SkillGaussian:
    """The high-level policy's Gaussian over skill latents: ``mean`` and ``std`` (not a log), each ``(n, latent)``."""

    mean: np.ndarray
    std: np.ndarray


@dataclass
class AgentState:
    """What a skill-based agent carries between calls of :meth:`Agent.predict`, per env: the current
    skill latent, the steps it has run, the prior-mode context (unconditioned meta-learners), and the
    generators of the skill noise and of those contexts."""

    skill: np.ndarray
    steps: np.ndarray
    context: Optional[np.ndarray]
    noise: list[np.random.Generator] = field(default_factory=list)
    context_noise: list[np.random.Generator] = field(default_factory=list)


class Agent:
    """A trained agent that acts on observations (see the module docstring). Made by :func:`load`.

    Attributes:
        kind: the run's stage (:data:`KINDS`).
        domain: ``"maze"`` or ``"kitchen"``.
        run: the run as given to :func:`load`.
        env_id, task: the env (and task) the run was trained on, when it records them.
        horizon: low-level steps per skill (1 for SAC).
        latent_bound: sampled skills are clipped to ``[-latent_bound, latent_bound]``.
    """

    def __init__(self, kind: str, domain: str, run: str, env_id: Optional[str], task: Optional[int], device: torch.device,
                 horizon: int = 1, latent_bound: float = 4.0, high: Any = None, skills: Any = None, meta: Any = None,
                 context: Optional[torch.Tensor] = None, sac: Any = None) -> None:  # fmt: skip
        self.kind, self.domain, self.run, self.env_id, self.task = kind, domain, run, env_id, task
        self.horizon, self.latent_bound, self.device = horizon, latent_bound, device
        self._high, self._skills, self._meta, self._sac = high, skills, meta, sac
        self._context = context  # (ctx,) or None
        self._state: Optional[AgentState] = None

    def __repr__(self) -> str:
        return f"Agent(kind={self.kind!r}, domain={self.domain!r}, run={self.run!r}, env_id={self.env_id!r})"

    # ------------------------------------------------------------------------------------- context
    @property
    def is_meta(self) -> bool:
        """Whether the agent infers a task context (a ``meta-train`` run)."""
        return self._meta is not None and self.kind == "meta-train"

    @property
    def context(self) -> Optional[np.ndarray]:
        """The fixed task context, or ``None`` (a meta-trained agent not yet conditioned; agents without one)."""
        return None if self._context is None else self._context.detach().cpu().numpy().copy()

    def set_context(self, context: Optional[Any]) -> None:
        """Fix the context (a vector of the encoder's dimension), or ``None`` for the prior mode again."""
        self._require_meta("set_context")
        if context is None:
            self._context = None
            return
        c = torch.as_tensor(np.asarray(context, dtype=np.float32).reshape(-1), device=self.device)
        dim = self._meta.config.context_dim
        if c.shape != (dim,):
            raise ValueError(f"context must have {dim} numbers, got shape {tuple(np.shape(context))}")
        self._context = c

    def condition(self, env: gym.Env, episodes: int = 20, seed: int = 0, max_transitions: int = 0) -> np.ndarray:
        """Meta-testing's conditioning: ``episodes`` prior-mode episodes on ``env`` (a fresh ``c ~ N(0, I)``
        each), then the context is the encoder's mean over all their transitions (at most
        ``max_transitions``, 0 = all), fixed from now on. Returns the context.

        Args:
            env: an env of the agent's domain, on the task to infer (e.g. ``set_task`` pinned, or a
                maze built with ``goals=[...]``).
            episodes: conditioning episodes (the papers: 20).
            seed: seeds the episodes' resets, contexts and skill noise (``seed + k`` for episode k).
        """
        from dcmrl_agent.adapt import infer_context
        from dcmrl_agent.common.collect import collect_episodes

        self._require_meta("condition")
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        agent, dim = self._meta, self._meta.config.context_dim
        gen = torch.Generator().manual_seed(seed)
        collected = []
        with torch.no_grad():
            for k in range(episodes):
                c = torch.randn((1, dim), generator=gen).to(self.device)
                collected += collect_episodes(
                    [env], lambda obs, _idx, c=c: agent.policy_dist(obs, c.expand(obs.shape[0], -1)), self._skills.act,
                    [seed + k], self.horizon, self.latent_bound, device=self.device,
                )  # fmt: skip
            if sum(e.high_level_steps for e in collected) == 0:
                raise ValueError("the conditioning episodes hold no high-level transition (every episode ended at once)")
            self._context = infer_context(agent, collected, max_transitions, gen).detach()
        return self.context  # type: ignore[return-value]

    def _require_meta(self, what: str) -> None:
        if not self.is_meta:
            raise TypeError(f"{what}() needs a meta-trained agent (a meta-train run); this is a {self.kind!r} run")

    # ------------------------------------------------------------------------------------- acting
    @torch.no_grad()
    def skill_distribution(self, observation: Any, context: Optional[Any] = None) -> SkillGaussian:
        """The high-level Gaussian over skills at ``observation`` ``(obs_dim,)`` or ``(n, obs_dim)``; a meta-trained
        agent uses ``context`` (default: its fixed context, else 0, the prior's mean)."""
        if self._sac is not None:
            raise TypeError("a baseline-sac agent acts on primitive actions; it has no skill distribution")
        obs = self._obs(observation)
        ctx = None
        if self.is_meta:
            c = self._context if context is None else torch.as_tensor(np.asarray(context, np.float32), device=self.device)
            c = torch.zeros(self._meta.config.context_dim, device=self.device) if c is None else c
            ctx = c.reshape(-1, c.shape[-1]).expand(obs.shape[0], -1)
        mean, log_std = self._dist(obs, ctx)
        return SkillGaussian(mean.cpu().numpy(), log_std.exp().cpu().numpy())

    def reset(self, seed: Optional[int] = None, n_envs: int = 1) -> None:
        """Start new episodes for :meth:`predict` without an explicit state: the skill noise of env ``i``
        is drawn from ``numpy.random.default_rng(seed + i)`` (the collector's, so ``seed`` equal to the
        env's reset seed gives the training code's actions); ``None`` = fresh entropy."""
        self._state = self.initial_state(n_envs, seed)

    def initial_state(self, n_envs: int = 1, seed: Optional[int] = None) -> AgentState:
        """A fresh :class:`AgentState` for ``n_envs`` envs (see :meth:`reset`)."""
        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        noise = [np.random.default_rng(None if seed is None else seed + i) for i in range(n_envs)]
        contexts = [np.random.default_rng(None if seed is None else [seed + i, 1]) for i in range(n_envs)]
        latent = 0 if self._sac is not None else self._skills.config.latent_dim
        return AgentState(np.zeros((n_envs, latent), np.float32), np.zeros(n_envs, np.int64), None, noise, contexts)

    @torch.no_grad()
    def predict(
        self, observation: Any, state: Optional[AgentState] = None, episode_start: Optional[Any] = None, deterministic: bool = False
    ) -> tuple[np.ndarray, Optional[AgentState]]:
        """The action for ``observation`` (``(obs_dim,)`` -> ``(action_dim,)``, or a batch ``(n, obs_dim)``).

        Args:
            state: what the last call returned (``None``: the agent's own, from :meth:`reset`).
            episode_start: ``(n,)`` booleans, True where an env's episode just began: its skill is
                redrawn now (and, for an unconditioned meta-learner, its prior-mode context).
            deterministic: the skill Gaussian's mean instead of a sample (SAC: its mean action).

        Returns:
            ``(action, state)``; ``state`` is ``None`` for SAC, as SB3's.
        """
        if self._sac is not None:
            action, _ = self._sac.predict(np.asarray(observation, np.float32), deterministic=deterministic)
            return np.asarray(action, np.float32), None
        single = np.ndim(observation) == 1
        obs = self._obs(observation)
        n = obs.shape[0]
        own = state is None
        if own:
            if self._state is None or self._state.skill.shape[0] != n:
                self._state = self.initial_state(n)
            state = self._state
        assert state is not None
        if state.skill.shape[0] != n:
            raise ValueError(f"the state is for {state.skill.shape[0]} envs, the observation for {n}")
        starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(n)
        state.steps[starts] = 0
        if self.is_meta and self._context is None:
            dim = self._meta.config.context_dim
            if state.context is None:
                state.context = np.zeros((n, dim), np.float32)
                starts = starts | (state.steps == 0)
            fresh = starts & (state.steps == 0)
            for i in np.flatnonzero(fresh):  # a prior-mode context per episode
                state.context[i] = 0.0 if deterministic else state.context_noise[i].standard_normal(dim, dtype=np.float32)
        boundary = np.flatnonzero(state.steps % self.horizon == 0)
        if len(boundary):
            ctx = None
            if self.is_meta:
                ctx = (self._context.expand(len(boundary), -1) if self._context is not None
                       else torch.as_tensor(state.context[boundary], device=self.device))  # fmt: skip
            mean, log_std = self._dist(obs[boundary], ctx)
            mean_np = mean.float().cpu().numpy()
            if deterministic:
                sample = mean_np
            else:
                std = log_std.float().exp().cpu().numpy()
                eps = np.stack([state.noise[i].standard_normal(mean_np.shape[-1], dtype=np.float32) for i in boundary])
                sample = mean_np + std * eps
            state.skill[boundary] = np.clip(sample, -self.latent_bound, self.latent_bound)
        action = self._skills.act(obs, torch.as_tensor(state.skill, device=self.device)).float().cpu().numpy()
        state.steps += 1
        return (action[0] if single else action), (None if own else state)

    # ------------------------------------------------------------------------------------- helpers
    def _obs(self, observation: Any) -> torch.Tensor:
        obs = torch.as_tensor(np.asarray(observation, dtype=np.float32), device=self.device)
        obs = obs.reshape(1, -1) if obs.dim() == 1 else obs
        want = self._skills.config.obs_dim
        if obs.dim() != 2 or obs.shape[1] != want:
            raise ValueError(f"observation must have shape ({want},) or (n, {want}), got {tuple(np.shape(observation))}")
        return obs

    def _dist(self, obs: torch.Tensor, ctx: Optional[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        if self.is_meta:
            return self._meta.policy_dist(obs, ctx)
        return self._high(obs, None)


def load(run: str | os.PathLike[str], device: str | torch.device = "cpu") -> Agent:
    """The trained agent of a run directory (or ``pretrained:NAME``), ready to :meth:`~Agent.predict`.

    Raises:
        CheckpointError: no run there, or a run of a kind without a policy here (PEARL, MTRL), or an
            unreadable checkpoint; the message names the run.
    """
    from dcmrl_agent.video.policies import load_video_policy

    run = os.fspath(run)
    try:
        record = load_config_json(run)
    except (CheckpointError, FileNotFoundError) as err:
        raise CheckpointError(f"load({run!r}): {err}") from None
    stage = record.get("stage")
    dev = resolve_device(device)
    if stage == "meta-train":
        from dcmrl_agent.meta.agent import load_meta_agent

        meta, skills, _ = load_meta_agent(run, dev)
        meta.eval()
        return Agent("meta-train", meta.config.domain, run, record.get("env"), None, dev, skills.config.horizon,
                     meta.config.latent_bound, skills=skills, meta=meta)  # fmt: skip
    if stage == "baseline-sac":
        from stable_baselines3 import SAC

        from dcmrl_agent.common.envs import domain_of_env
        from dcmrl_agent.pretrained import resolve_run_dir

        path = os.path.join(resolve_run_dir(run), "sb3_sac.zip")
        if not os.path.isfile(path):
            raise CheckpointError(f"load({run!r}): no sb3_sac.zip (SAC saves it when its run finishes)")
        return Agent("baseline-sac", domain_of_env(str(record.get("env"))), run, record.get("env"), record.get("task"), dev,
                     sac=SAC.load(path, device=dev))  # fmt: skip
    if stage not in KINDS:
        raise CheckpointError(f"load({run!r}): a {stage!r} run; agents load from {', '.join(KINDS)} runs")
    try:
        video = load_video_policy(run, device=dev)
    except CheckpointError as err:
        raise CheckpointError(str(err).replace("--policy", "load()")) from None
    high = video.high_policy(0)  # type: ignore[union-attr]
    with torch.no_grad():
        latent = int(high(torch.zeros((1, video.obs_dim), device=dev), None)[0].shape[-1])  # type: ignore[union-attr]
    skills = _SkillActor(video.skill_policy, _SkillConfigView(video.obs_dim, latent, video.horizon))  # type: ignore[union-attr]
    return Agent(stage, video.domain, run, video.env_id, video.task, dev, video.horizon, video.latent_bound,  # type: ignore[union-attr]
                 high=high, skills=skills)  # fmt: skip


@dataclass(frozen=True)
class _SkillConfigView:
    obs_dim: int
    latent_dim: int
    horizon: int


@dataclass(frozen=True)
class _SkillActor:
    """A loaded skill policy with the ``act`` / ``config`` of a skill model."""

    act: Any
    config: _SkillConfigView
