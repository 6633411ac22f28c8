"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np


def time_env(env: gym.Env, actions: np.ndarray) -> float:
    """Steps/s of ``env`` over ``actions`` (resetting on episode end, reset time included)."""
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)
