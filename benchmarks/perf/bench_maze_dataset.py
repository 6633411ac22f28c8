"""Maze dataset generation steps/s beside the raw env's steps/s, measured in the same run.

"Raw env" is ``DCMRLMaze-train-v0`` stepped with pre-drawn random actions, and raw Gymnasium-Robotics
PointMaze on the same map; generation is the whole per-episode pipeline (sampling, planning,
controller, noise, recording) in one process, then with ``--workers`` processes (including the
process start-up). Goal: generation per worker >= 0.5x the raw env.

    python benchmarks/perf/bench_maze_dataset.py --steps 50000 --workers 2 --out runs/bench
"""

from __future__ import annotations

import argparse
import platform

import gymnasium as gym
import numpy as np
from _timing import interleaved_medians, print_table, time_env, write_result  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

import dcmrl_envs  # noqa: F401
from dcmrl_envs.datasets.maze import MazeDatasetConfig, generate_maze_episodes
from dcmrl_envs.maze.layout import paper_layout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50000, help="steps per measurement (default 50000)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds; the median is reported (default 3)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel measurement (default 2)")
    parser.add_argument("--out", default="runs/bench", help="folder for bench_maze_dataset.json")
    args = parser.parse_args(argv)

    actions = np.random.default_rng(0).uniform(-1, 1, size=(args.steps, 2)).astype(np.float32)
    ours = gym.make("DCMRLMaze-train-v0")
    raw = gym.make("PointMaze_UMaze-v3", maze_map=paper_layout().tolist(), continuing_task=True)
    cfg = MazeDatasetConfig(steps=args.steps, seed=0)

    def generate(workers: int) -> float:
        _, summary = generate_maze_episodes(cfg, workers=workers, progress=False)
        return summary.steps_per_second

    cases = {
        "DCMRLMaze-train-v0, random actions": lambda: time_env(ours, actions),
        "PointMaze raw, random actions": lambda: time_env(raw, actions),
        "generation, 1 worker": lambda: generate(1),
        f"generation, {args.workers} workers (total)": lambda: generate(args.workers),
    }
    median, samples = interleaved_medians(cases, args.rounds)
    env_rate = median["DCMRLMaze-train-v0, random actions"]
    print_table(median, "DCMRLMaze-train-v0, random actions", "vs our env")
    per_worker = median["generation, 1 worker"] / env_rate
    print(f"\ngeneration per worker / raw env = {per_worker:.2f}x (goal >= 0.5x)")
    result = {
        "steps": args.steps,
        "rounds": args.rounds,
        "workers": args.workers,
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "median_steps_per_s": median,
        "samples_steps_per_s": samples,
        "ratio_generation_1_worker_vs_env": per_worker,
    }
    write_result(args.out, "bench_maze_dataset.json", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
