"""Resumable state of a Stable-Baselines3 SAC run (``dcmrl baseline sac --resume``), as tensors and numbers.

SB3's own ``save`` writes a zip with cloudpickled objects and ``save_replay_buffer`` a pickle; a
checkpoint here is a plain dict (state dicts, arrays as tensors, counters, random states) written
with :func:`dcmrl_agent.common.checkpoint.save_checkpoint`, and it continues a run *exactly*. That needs
everything SB3 draws from: its networks and optimisers, the entropy coefficient, the replay buffer,
the counters, the observation it will act on next, the global ``torch`` / ``numpy`` / ``random``
generators (SB3 samples actions and minibatches from them), the action space's generator (the
warm-up actions) and the env's reset seeds (a :class:`~dcmrl_agent.common.envs.SeededResets` under
the vector env).

A state is taken *between* environment steps, at the start of a rollout (after the previous step's
transition is stored and its gradient steps are done); :func:`restore_sac_state` puts a freshly
built model and env back there.
"""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch

from dcmrl_agent.common.checkpoint import numpy_rng_state, set_numpy_rng_state
from dcmrl_agent.common.envs import SeededResets

#: the keys of a state
SAC_STATE_KEYS = ("policy", "optimizers", "log_ent_coef", "replay", "counters", "last_obs", "rng", "env_seeds", "callback")
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _global_rng_state() -> dict[str, Any]:
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, py_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "gauss": float(gauss)},  # fmt: skip
        "python": {"version": version, "internal": list(internal), "gauss": py_gauss},
    }


def _set_global_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["internal"]), p["gauss"]))


def sac_state(model: Any, seeded: SeededResets, callback_state: dict[str, Any]) -> dict[str, Any]:
    """The resumable state of ``model`` (an SB3 ``SAC``) between two env steps."""
    rb = model.replay_buffer
    filled = rb.buffer_size if rb.full else rb.pos
    optimizers = {"actor": model.actor.optimizer.state_dict(), "critic": model.critic.optimizer.state_dict()}
    if model.ent_coef_optimizer is not None:
        optimizers["ent_coef"] = model.ent_coef_optimizer.state_dict()
    return {
        "policy": model.policy.state_dict(),
        "optimizers": optimizers,
        "log_ent_coef": model.log_ent_coef.detach().clone() if model.ent_coef_optimizer is not None else torch.zeros(()),
        "replay": {
            **{name: torch.from_numpy(np.ascontiguousarray(getattr(rb, name)[:filled])) for name in _BUFFER_ARRAYS},
            "pos": int(rb.pos), "full": bool(rb.full),
        },  # fmt: skip
        "counters": {"num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates), "episode_num": int(model._episode_num)},
        "last_obs": torch.from_numpy(np.array(model._last_obs)),
        "rng": {**_global_rng_state(), "action_space": numpy_rng_state(model.action_space.np_random)},
        "env_seeds": {"rng": numpy_rng_state(seeded.seed_rng), "last_seed": int(seeded.last_seed if seeded.last_seed is not None else -1)},
        "callback": dict(callback_state),
    }


def restore_sac_state(model: Any, seeded: SeededResets, state: dict[str, Any]) -> None:
    """Put a freshly built ``model`` (same settings, same env) back where :func:`sac_state` took ``state``.

    Raises:
        ValueError: the env's reset does not reproduce the saved observation (another env or task).
    """
    model.policy.load_state_dict(state["policy"])
    model.actor.optimizer.load_state_dict(state["optimizers"]["actor"])
    model.critic.optimizer.load_state_dict(state["optimizers"]["critic"])
    if model.ent_coef_optimizer is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(state["log_ent_coef"])
        model.ent_coef_optimizer.load_state_dict(state["optimizers"]["ent_coef"])
    rb, replay = model.replay_buffer, state["replay"]
    for name in _BUFFER_ARRAYS:
        data = replay[name].numpy()
        getattr(rb, name)[: len(data)] = data
    rb.pos, rb.full = int(replay["pos"]), bool(replay["full"])
    counters = state["counters"]
    model.num_timesteps, model._n_updates, model._episode_num = (
        int(counters["num_timesteps"]), int(counters["n_updates"]), int(counters["episode_num"])
    )  # fmt: skip
    # the env just after its last reset: the same seed again, then the generator as it was after drawing it
    seeds = state["env_seeds"]
    obs, _ = model.env.envs[0].reset(seed=int(seeds["last_seed"]))
    set_numpy_rng_state(seeded.seed_rng, seeds["rng"])
    last_obs = state["last_obs"].numpy()
    if not np.allclose(np.asarray(obs, dtype=np.float64), last_obs[0].astype(np.float64), atol=1e-6):
        raise ValueError("the env does not reproduce the checkpoint's observation: is it the same env and task?")
    model._last_obs = last_obs
    model._last_episode_starts = np.ones((model.env.num_envs,), dtype=bool)
    set_numpy_rng_state(model.action_space.np_random, state["rng"]["action_space"])
    _set_global_rng_state(state["rng"])
