"""Every ``gymnasium.register`` call of dcmrl_envs: string entry points, JSON-serialisable kwargs."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

MAZE_ENTRY_POINT = "dcmrl_envs.maze.env:DCMRLMazeEnv"
MAZE_MAX_EPISODE_STEPS = 2000

#: env id -> maze family
MAZE_IDS: dict[str, str] = {
    "DCMRLMaze-train-v0": "train",
    "DCMRLMaze-train20-v0": "train20",
    "DCMRLMaze-train10-v0": "train10",
    "DCMRLMaze-target-v0": "target",
    "DCMRLMaze-top-train-v0": "top-train",
    "DCMRLMaze-top-target-v0": "top-target",
    "DCMRLMaze-bottom-target-v0": "bottom-target",
}

KITCHEN_ENTRY_POINT = "dcmrl_envs.kitchen.env:DCMRLKitchenEnv"
KITCHEN_MAX_EPISODE_STEPS = 280

#: env id -> kitchen family
KITCHEN_IDS: dict[str, str] = {
    "DCMRLKitchen-train-v0": "train",
    "DCMRLKitchen-target-v0": "target",
}


def register_envs() -> None:
    """Register every dcmrl env id with Gymnasium (idempotent)."""
    domains = (
        (MAZE_IDS, MAZE_ENTRY_POINT, MAZE_MAX_EPISODE_STEPS),
        (KITCHEN_IDS, KITCHEN_ENTRY_POINT, KITCHEN_MAX_EPISODE_STEPS),
    )
    for ids, entry_point, max_episode_steps in domains:
        for env_id, family in ids.items():
            if env_id not in registry:
                register(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps, kwargs={"family": family})
