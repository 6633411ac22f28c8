"""The maze domain: layouts, task families, the point-mass env, and a grid planner with a waypoint controller."""

from dcmrl_envs.maze.env import DCMRLMazeEnv
from dcmrl_envs.maze.families import family_goals, family_names
from dcmrl_envs.maze.layout import paper_layout, parse_layout, sample_layout

__all__ = ["DCMRLMazeEnv", "family_goals", "family_names", "paper_layout", "parse_layout", "sample_layout"]
