"""The kitchen domain: FrankaKitchen with ordered subtask credit, its task families, and a scripted expert."""

from dcmrl_envs.kitchen.env import DCMRLKitchenEnv, subtask_complete, subtask_distance
from dcmrl_envs.kitchen.expert import ExpertConfig, KitchenExpert, run_expert_episode
from dcmrl_envs.kitchen.families import family_names, family_tasks

__all__ = [
    "DCMRLKitchenEnv",
    "ExpertConfig",
    "KitchenExpert",
    "family_names",
    "family_tasks",
    "run_expert_episode",
    "subtask_complete",
    "subtask_distance",
]
