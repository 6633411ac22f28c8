"""dcmrl_envs: meta-RL task families (maze, kitchen) as Gymnasium environments, and their offline datasets.

Importing the package registers every env id::

    import gymnasium as gym
    import dcmrl_envs  # noqa: F401
    env = gym.make("DCMRLMaze-train-v0")

``gym.make("dcmrl_envs:DCMRLMaze-train-v0")`` imports it for you. The task families as benchmarks
(Meta-World style): ``dcmrl_envs.benchmark("maze")``, ``dcmrl_envs.list_benchmarks()``. Vector envs
whose copies run their own tasks: ``dcmrl_envs.make_vec(id, n, task_seed=7)`` or ``tasks=[...]``.
"""

from dcmrl_envs.benchmarks import Benchmark, Split, benchmark, list_benchmarks
from dcmrl_envs.registration import KITCHEN_IDS, MAZE_IDS, register_envs
from dcmrl_envs.tasks import KitchenTask, MazeTask
from dcmrl_envs.vector import make_vec

__version__ = "0.1.0"

register_envs()

__all__ = [
    "KITCHEN_IDS",
    "MAZE_IDS",
    "Benchmark",
    "KitchenTask",
    "MazeTask",
    "Split",
    "benchmark",
    "list_benchmarks",
    "make_vec",
    "register_envs",
    "__version__",
]
