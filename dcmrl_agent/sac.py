"""KL-regularised soft actor-critic over skills (the SPiRL / SiMPL high-level learner).

SAC with its entropy bonus replaced by a KL penalty towards a skill prior ``p(z | s)``:

* critic target: ``y = r + gamma (1 - terminated) (min_i Q'_i(s', z') - alpha KL(pi(.|s') || p(.|s')))``,
  ``z' ~ pi(.|s')``;
* critic loss: ``1/2 sum_i (Q_i(s, z) - y)^2`` (batch mean), the SB3 convention;
* actor loss: ``alpha KL(pi(.|s) || p(.|s)) - min_i Q_i(s, z~pi)`` (reparameterised, analytic KL);
* KL coefficient: ``alpha = exp(log_alpha)``, loss ``log_alpha (target_kl - KL)``, so alpha grows
  while the policy's KL exceeds ``target_kl`` and shrinks below it.

The policy is an unsquashed diagonal Gaussian (as in SPiRL: the KL to the Gaussian prior is
analytic). With no prior (:class:`StandardNormalPrior`) it is SAC regularised towards N(0, I).

Speed (see ``benchmarks/bench_sac.py``): the twin Q-functions are one :class:`~dcmrl_agent.nets.EnsembleMLP`
(batched matmuls), the three losses share one backward pass and one (fused / foreach) Adam step,
and the Polyak update is a single ``torch._foreach_lerp_``. Because of the single backward, the
actor's loss uses the critics *before* this step's critic update (SB3 uses them after); the actor's
gradient never reaches the critics (their weights are read through ``detach_params=True``).

Pluggable observation encoding: the actor and the critics read ``features = encoder(obs)``
(default: identity). Meta-training can pass an encoder that embeds a task context appended to the
observation; it is trained by the critic loss. The prior always sees the raw observation.

Logger keys (SB3 style): ``train/actor_loss``, ``train/critic_loss``, ``train/kl_coef``,
``train/kl``, ``train/kl_coef_loss``, ``train/q``, ``train/n_updates``; rollout:
``rollout/ep_rew_mean``, ``rollout/success_rate``, ``time/episodes``, ``time/env_steps``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional, Protocol

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from dcmrl_agent.config import SACConfig
from dcmrl_agent.nets import EnsembleMLP, GaussianMLP, init_params_, kl_diag_gaussians, rsample

#: ``obs (B, obs_dim) -> (mean, log_std)`` of the skill prior, evaluated without gradients
PriorFn = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class StandardNormalPrior(nn.Module):
    """The prior ``N(0, I)`` over ``action_dim`` dimensions, whatever the observation."""

    def __init__(self, action_dim: int) -> None:
        super().__init__()
        self.action_dim = action_dim

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        zeros = obs.new_zeros(obs.shape[:-1] + (self.action_dim,))
        return zeros, zeros


class FlattenEncoder(nn.Module):
    """The default observation encoder: the observation itself (``features_dim = obs_dim``)."""

    def __init__(self, obs_dim: int) -> None:
        super().__init__()
        self.features_dim = obs_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs


# ------------------------------------------------------------------------------------ replay buffer
@dataclass
class Batch:
    """A minibatch of transitions (tensors on the agent's device)."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor  # (B, 1)
    next_obs: torch.Tensor
    terminated: torch.Tensor  # (B, 1), 1.0 where the episode ended by termination (no bootstrap)
    #: the frozen prior's ``(mean, log_std, next_mean, next_log_std)`` of ``obs`` / ``next_obs``,
    #: when the buffer caches them (``ReplayBuffer(prior=...)``); ``None`` = compute on demand
    prior: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = None


class ReplayBuffer:
    """A ring buffer of transitions in one preallocated torch tensor on ``device``.

    Each row packs ``obs | action | reward | next_obs | terminated``, so a minibatch is a single
    gather; :attr:`obs`, :attr:`actions`, ... are column views of it. Truncated (time-limit)
    transitions are stored with ``terminated=0`` so the target bootstraps.

    With a frozen ``prior`` (``obs -> (mean, log_std)`` of dimension ``action_dim``), each row also
    caches the prior's Gaussians of ``obs`` and ``next_obs``, computed once when the transition is
    added: a transition is sampled many times, and the prior never changes, so updates skip its
    forward pass (:attr:`Batch.prior`).
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        capacity: int,
        device: str | torch.device = "cpu",
        prior: Optional[PriorFn] = None,
    ) -> None:
        self.capacity = int(capacity)
        self.device = torch.device(device)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.prior = prior
        o, a = obs_dim, action_dim
        self._cols = {
            "obs": slice(0, o),
            "actions": slice(o, o + a),
            "rewards": slice(o + a, o + a + 1),
            "next_obs": slice(o + a + 1, 2 * o + a + 1),
            "terminated": slice(2 * o + a + 1, 2 * o + a + 2),
        }
        width = 2 * o + a + 2
        if prior is not None:
            for name in ("prior_mean", "prior_log_std", "next_prior_mean", "next_prior_log_std"):
                self._cols[name] = slice(width, width + a)
                width += a
        self.data = torch.zeros(self.capacity, width, device=self.device)
        self.pos = 0
        self.size = 0

    @property
    def obs(self) -> torch.Tensor:
        return self.data[:, self._cols["obs"]]

    @property
    def actions(self) -> torch.Tensor:
        return self.data[:, self._cols["actions"]]

    @property
    def rewards(self) -> torch.Tensor:
        return self.data[:, self._cols["rewards"]]

    @property
    def next_obs(self) -> torch.Tensor:
        return self.data[:, self._cols["next_obs"]]

    @property
    def terminated(self) -> torch.Tensor:
        return self.data[:, self._cols["terminated"]]

    def __len__(self) -> int:
        return self.size

    def _rows(self, obs: Any, actions: Any, rewards: Any, next_obs: Any, terminated: Any, n: int) -> torch.Tensor:
        def col(x: Any, width: int) -> torch.Tensor:
            return torch.as_tensor(np.asarray(x, dtype=np.float32).reshape(n, width))

        parts = [col(obs, self.obs_dim), col(actions, self.action_dim), col(rewards, 1), col(next_obs, self.obs_dim), col(terminated, 1)]
        parts = [x.to(self.device) for x in parts]
        if self.prior is not None:
            with torch.no_grad():
                mean, log_std = self.prior(torch.cat([parts[0], parts[3]]))
            parts += [mean[:n], log_std[:n], mean[n:], log_std[n:]]
        return torch.cat(parts, dim=1)

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        """Store one transition."""
        self.data[self.pos] = self._rows(obs, action, reward, next_obs, float(terminated), 1)[0]
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(
        self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
    ) -> None:
        """Store ``n`` transitions at once (first dimension ``n``), e.g. from a vector env."""
        n = len(obs)
        idx = (self.pos + torch.arange(n, device=self.device)) % self.capacity
        self.data[idx] = self._rows(obs, actions, rewards, next_obs, np.asarray(terminated, dtype=np.float32), n)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: Optional[torch.Generator] = None) -> Batch:
        """``batch_size`` transitions uniformly with replacement (indices drawn from ``generator``)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        gen_device = generator.device if generator is not None else self.device
        idx = torch.randint(0, self.size, (batch_size,), generator=generator, device=gen_device).to(self.device)
        rows = self.data[idx]
        c = self._cols
        prior = None
        if self.prior is not None:
            prior = (rows[:, c["prior_mean"]], rows[:, c["prior_log_std"]], rows[:, c["next_prior_mean"]], rows[:, c["next_prior_log_std"]])
        return Batch(rows[:, c["obs"]], rows[:, c["actions"]], rows[:, c["rewards"]], rows[:, c["next_obs"]], rows[:, c["terminated"]], prior)

    def state_dict(self) -> dict[str, Any]:
        """The filled part of the buffer (for checkpoints)."""
        return {"data": self.data[: self.size].cpu(), "pos": self.pos, "size": self.size}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        if state["data"].shape[1:] != self.data.shape[1:]:
            raise ValueError(
                f"replay buffer state has rows of width {tuple(state['data'].shape[1:])}, this buffer "
                f"{tuple(self.data.shape[1:])} (different dimensions, or saved with/without a cached prior)"
            )
        self.data[:n] = state["data"].to(self.device)
        self.pos, self.size = int(state["pos"]), n


# ------------------------------------------------------------------------------------------- agent
class KLSAC(nn.Module):
    """KL-regularised SAC: Gaussian policy ``pi(z | s)``, ensemble of Q-functions, learnable KL coefficient.

    Args:
        obs_dim: observation dimension (what the replay buffer stores).
        action_dim: action (skill latent) dimension.
        config: hyperparameters (:class:`~dcmrl_agent.config.SACConfig`).
        prior: the frozen skill prior ``obs -> (mean, log_std)``; ``None`` = N(0, I).
        encoder: observation encoder with a ``features_dim`` attribute; ``None`` = identity.
        device: where networks and the replay buffer live.
        seed: seeds network initialisation, exploration noise and minibatch sampling.
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        config: SACConfig = SACConfig(),
        prior: Optional[PriorFn] = None,
        encoder: Optional[nn.Module] = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.config = config
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.encoder = encoder if encoder is not None else FlattenEncoder(obs_dim)
        features = int(self.encoder.features_dim)
        hidden = list(config.hidden_sizes)
        self.prior = prior if prior is not None else StandardNormalPrior(action_dim)
        if isinstance(self.prior, nn.Module):
            self.prior.requires_grad_(False)  # frozen: never in the optimiser
        self.actor = GaussianMLP(features, action_dim, hidden, config.log_std_min, config.log_std_max)
        self.critic = EnsembleMLP(config.n_critics, features + action_dim, hidden, 1)
        init_params_(self.actor, self.generator)
        init_params_(self.critic, self.generator)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        log_alpha = torch.tensor(math.log(config.init_kl_coef))
        if config.learn_kl_coef:
            self.log_kl_coef = nn.Parameter(log_alpha)
        else:
            self.register_buffer("log_kl_coef", log_alpha)
        self.to(self.device)
        params = [p for p in self.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(params, lr=config.lr, betas=(0.9, 0.999), **_fast_adam_kwargs(self.device))
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        self.n_updates = 0

    # ---------------------------------------------------------------------------------- acting
    def policy_dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, log_std)`` of ``pi(. | obs)``."""
        return self.actor(self.encoder(obs))

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """An action for one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)`` (numpy in, numpy out)."""
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        single = o.dim() == 1
        mean, log_std = self.policy_dist(o[None] if single else o)
        z = mean if deterministic else rsample(mean, log_std, self.generator)
        z = z.cpu().numpy()
        return z[0] if single else z

    @torch.no_grad()
    def act_prior(self, obs: np.ndarray) -> np.ndarray:
        """An action sampled from the prior (the warm-up policy before ``learning_starts``)."""
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        single = o.dim() == 1
        mean, log_std = self.prior(o[None] if single else o)
        z = rsample(mean, log_std, self.generator).cpu().numpy()
        return z[0] if single else z

    # ---------------------------------------------------------------------------------- learning
    def make_buffer(self, capacity: int) -> ReplayBuffer:
        """A replay buffer for this agent; it caches the prior's outputs unless the prior is N(0, I)."""
        prior = None if isinstance(self.prior, StandardNormalPrior) else self.prior
        return ReplayBuffer(self.obs_dim, self.action_dim, capacity, self.device, prior=prior)

    @property
    def kl_coef(self) -> float:
        """The current KL coefficient alpha."""
        return float(self.log_kl_coef.detach().exp())

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One gradient step on ``batch``; returns detached scalar tensors keyed like SB3's logger.

        No ``.item()`` here (it would synchronise CUDA); the caller converts when it logs.
        """
        c = self.config
        gen = self.generator
        if batch.prior is not None:
            prior_mean, prior_log_std, prior_mean_next, prior_log_std_next = batch.prior
        else:
            with torch.no_grad():
                prior_mean, prior_log_std = self.prior(torch.cat([batch.obs, batch.next_obs]))
            prior_mean_next, prior_log_std_next = prior_mean[len(batch.obs) :], prior_log_std[len(batch.obs) :]
            prior_mean, prior_log_std = prior_mean[: len(batch.obs)], prior_log_std[: len(batch.obs)]
        features = self.encoder(batch.obs)
        alpha = self.log_kl_coef.detach().exp()

        # ---- critic target from the next observation (no gradients)
        with torch.no_grad():
            next_features = self.encoder(batch.next_obs)
            next_mean, next_log_std = self.actor(next_features)
            next_z = rsample(next_mean, next_log_std, gen)
            next_kl = kl_diag_gaussians(next_mean, next_log_std, prior_mean_next, prior_log_std_next)[:, None]
            if c.kl_clip > 0:
                next_kl = next_kl.clamp(max=c.kl_clip)
            next_q = self.critic_target(torch.cat([next_features, next_z], -1)).amin(0)
            target = batch.rewards + c.gamma * (1.0 - batch.terminated) * (next_q - alpha * next_kl)

        # ---- critic loss: all Q-functions in one batched module
        q = self.critic(torch.cat([features, batch.actions], -1))  # (n, B, 1)
        critic_loss = 0.5 * (q - target).pow(2).mean(dim=(1, 2)).sum()

        # ---- actor loss: KL to the prior minus Q (critic weights read without gradient)
        actor_features = features.detach()
        mean, log_std = self.actor(actor_features)
        z = rsample(mean, log_std, gen)
        kl = kl_diag_gaussians(mean, log_std, prior_mean, prior_log_std)
        q_pi = self.critic(torch.cat([actor_features, z], -1), detach_params=True).amin(0).squeeze(-1)
        actor_loss = (alpha * kl - q_pi).mean()

        # ---- KL coefficient: grows while KL > target_kl
        kl_mean = kl.detach().mean()
        if c.learn_kl_coef:
            kl_coef_loss = self.log_kl_coef * (c.target_kl - kl_mean)
        else:
            kl_coef_loss = torch.zeros((), device=self.device)

        # ---- one backward, one optimiser step, one Polyak update
        self.optimizer.zero_grad(set_to_none=True)
        (critic_loss + actor_loss + kl_coef_loss).backward()
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, c.tau)
        self.n_updates += 1
        return {
            "train/actor_loss": actor_loss.detach(),
            "train/critic_loss": critic_loss.detach(),
            "train/kl_coef": alpha,
            "train/kl": kl_mean,
            "train/kl_coef_loss": kl_coef_loss.detach(),
            "train/q": q.detach().mean(),
        }

    def training_state(self) -> dict[str, Any]:
        """Everything needed to resume learning exactly (networks, optimiser, generator, update count)."""
        return {
            "model": {k: v for k, v in self.state_dict().items() if not k.startswith("prior.")},
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "n_updates": self.n_updates,
        }

    def load_training_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`training_state` returned."""
        missing, unexpected = self.load_state_dict(state["model"], strict=False)
        bad = [k for k in missing if not k.startswith("prior.")] + list(unexpected)
        if bad:
            raise KeyError(f"training state does not match this agent: {bad}")
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.n_updates = int(state["n_updates"])


def _fast_adam_kwargs(device: torch.device) -> dict[str, Any]:
    """Fused Adam where this torch supports it on ``device`` (CPU since 2.4, CUDA), else foreach."""
    major, minor = (int(x) for x in torch.__version__.split(".")[:2])
    if device.type == "cuda" or (device.type == "cpu" and (major, minor) >= (2, 4)):
        return {"fused": True}
    return {"foreach": True}


# ------------------------------------------------------------------------------------- callbacks
@dataclass(frozen=True)
class EpisodeRecord:
    """One finished training episode."""

    episode: int
    env_steps: int  # low-level env steps so far (all episodes)
    ret: float
    success: bool
    length: int  # high-level steps of this episode
    info: dict[str, Any] = field(default_factory=dict)  # the last step's info


class Callback:
    """The callback protocol of :func:`learn` (SB3 style; override what you need).

    ``on_step`` returning ``False`` stops training.
    """

    def on_training_start(self, agent: KLSAC) -> None:
        """Called once before the first step."""

    def on_step(self, agent: KLSAC, step: int) -> bool:
        """Called after every environment step (and its gradient steps)."""
        return True

    def on_episode_end(self, agent: KLSAC, record: EpisodeRecord) -> None:
        """Called when an episode finishes."""

    def on_training_end(self, agent: KLSAC) -> None:
        """Called once at the end."""


class CallbackList(Callback):
    """Several callbacks called in order."""

    def __init__(self, callbacks: Sequence[Callback]) -> None:
        self.callbacks = list(callbacks)

    def on_training_start(self, agent: KLSAC) -> None:
        for cb in self.callbacks:
            cb.on_training_start(agent)

    def on_step(self, agent: KLSAC, step: int) -> bool:
        return all([cb.on_step(agent, step) for cb in self.callbacks])

    def on_episode_end(self, agent: KLSAC, record: EpisodeRecord) -> None:
        for cb in self.callbacks:
            cb.on_episode_end(agent, record)

    def on_training_end(self, agent: KLSAC) -> None:
        for cb in self.callbacks:
            cb.on_training_end(agent)


class Logger(Protocol):
    """What :func:`learn` needs of a logger (``stable_baselines3.common.logger.Logger`` fits)."""

    def record(self, key: str, value: Any) -> None: ...

    def dump(self, step: int = 0) -> None: ...


# -------------------------------------------------------------------------------------- the loop
#: what :func:`learn`'s resumable state holds
LEARN_STATE_KEYS = ("agent", "buffer", "reset_rng", "step", "env_steps", "episodes")


def learn(
    agent: KLSAC,
    env: gym.Env,
    total_episodes: int,
    seed: int = 0,
    callback: Optional[Callback] = None,
    logger: Optional[Logger] = None,
    log_interval: int = 1,
    max_episode_steps: int = 0,
    state: Optional[dict[str, Any]] = None,
    checkpoint: Optional[Callable[[dict[str, Any]], None]] = None,
    checkpoint_every: int = 10,
) -> list[EpisodeRecord]:
    """Train ``agent`` on ``env`` until ``total_episodes`` episodes are done (CleanRL-style loop).

    Actions come from the prior for the first ``config.learning_starts`` steps, then from the
    policy; after that, every env step is followed by ``config.gradient_steps`` updates. Every
    episode resets the env with a seed drawn from ``np.random.default_rng(seed)``, so a run is a
    function of ``seed`` and the agent's own generator only. Low-level steps are counted through
    ``info["low_level_steps"]`` (1 per step if absent).

    Args:
        max_episode_steps: truncate episodes after this many env steps (0 = the env's own limit).
        log_interval: dump the logger every this many episodes.
        state: a state ``checkpoint`` received: continue that run exactly (the agent's networks,
            optimiser and generator, the replay buffer, the reset seeds and the counters are restored).
        checkpoint: called with the resumable state (tensors and numbers, keys
            :data:`LEARN_STATE_KEYS`) after every ``checkpoint_every``-th episode and after the last.
        checkpoint_every: episodes between ``checkpoint`` calls.

    Returns:
        the episodes finished in this call (numbered from the first episode of the run).
    """
    from dcmrl_agent.checkpoint import numpy_rng_state, set_numpy_rng_state

    c = agent.config
    callback = callback or Callback()
    buffer = agent.make_buffer(c.buffer_size)
    agent.replay_buffer = buffer
    reset_rng = np.random.default_rng(seed)
    step = env_steps = ep_len = done_before = 0
    if state is not None:
        missing = [k for k in LEARN_STATE_KEYS if k not in state]
        if missing:
            raise KeyError(f"learn state lacks {missing}")
        agent.load_training_state(state["agent"])
        buffer.load_state_dict(state["buffer"])
        set_numpy_rng_state(reset_rng, state["reset_rng"])
        step, env_steps, done_before = int(state["step"]), int(state["env_steps"]), int(state["episodes"])
    records: list[EpisodeRecord] = []

    def save() -> None:
        if checkpoint is not None:
            checkpoint(
                {
                    "agent": agent.training_state(), "buffer": buffer.state_dict(), "reset_rng": numpy_rng_state(reset_rng),
                    "step": step, "env_steps": env_steps, "episodes": done_before + len(records),
                }
            )  # fmt: skip

    callback.on_training_start(agent)
    if done_before >= total_episodes:
        callback.on_training_end(agent)
        return records
    obs, _ = env.reset(seed=int(reset_rng.integers(2**31 - 1)))
    ep_return = 0.0
    stats: dict[str, torch.Tensor] = {}
    while done_before + len(records) < total_episodes:
        # ---- act and store
        action = agent.act_prior(obs) if step < c.learning_starts else agent.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        ep_len += 1
        if max_episode_steps and ep_len >= max_episode_steps:
            truncated = True
        buffer.add(obs, action, float(reward), next_obs, bool(terminated))
        obs = next_obs
        step += 1
        env_steps += int(info.get("low_level_steps", 1))
        ep_return += float(reward)

        # ---- learn
        if step >= c.learning_starts and len(buffer) >= 1:
            for _ in range(c.gradient_steps):
                stats = agent.update(buffer.sample(c.batch_size, agent.generator))

        # ---- episode end
        if terminated or truncated:
            success = bool(info.get("is_success", info.get("success", False)))
            record = EpisodeRecord(done_before + len(records), env_steps, ep_return, success, ep_len, dict(info))
            records.append(record)
            callback.on_episode_end(agent, record)
            if logger is not None and len(records) % log_interval == 0:
                recent = records[-100:]
                logger.record("rollout/ep_rew_mean", float(np.mean([r.ret for r in recent])))
                logger.record("rollout/success_rate", float(np.mean([r.success for r in recent])))
                logger.record("time/episodes", done_before + len(records))
                logger.record("time/env_steps", env_steps)
                for key, value in stats.items():
                    logger.record(key, float(value))
                logger.dump(step)
            n_done = done_before + len(records)
            if n_done % max(checkpoint_every, 1) == 0 or n_done == total_episodes:
                save()  # before the next reset draws its seed: a resumed run draws the same one
            if n_done < total_episodes:
                obs, _ = env.reset(seed=int(reset_rng.integers(2**31 - 1)))
            ep_return, ep_len = 0.0, 0
        if not callback.on_step(agent, step):
            break
    callback.on_training_end(agent)
    return records
