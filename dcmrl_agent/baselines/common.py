"""What the single-task baselines share: the task env, the run summary."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from dcmrl_agent.common.envs import FixedTask, make_env


@dataclass(frozen=True)
class BaselineResult:
    """What a baseline run returns: episodes written, low-level env steps, successes, its ``episodes.csv``."""

    episodes: int
    env_steps: int
    successes: int
    csv_path: str
    #: the run in the directory had already finished its episodes: nothing was run
    already_done: bool = False


def make_task_env(env_id: str, task: int, max_episode_steps: int = 0) -> gym.Env:
    """``env_id`` pinned to task ``task`` of its family (every reset)."""
    return FixedTask(make_env(env_id, max_episode_steps), task)
