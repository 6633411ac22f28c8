"""The kitchen domain: FrankaKitchen with ordered subtask credit, its task families, and a scripted expert."""

from dcmrl_envs.kitchen.env import DCMRLKitchenEnv, subtask_complete, subtask_distance
from dcmrl_envs.kitchen.families import family_names, family_tasks

__all__ = ["DCMRLKitchenEnv", "family_names", "family_tasks", "subtask_complete", "subtask_distance"]
