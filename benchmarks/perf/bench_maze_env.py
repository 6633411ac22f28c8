"""Steps/s of DCMRLMaze-train-v0 beside raw Gymnasium-Robotics PointMaze and raw ``mj_step``, in one run.

All three run the same pre-drawn actions on the paper's layout, interleaved over several rounds
(the machine is shared: the median of the rounds is reported, and the ratios are what matters).

    python benchmarks/perf/bench_maze_env.py --steps 20000 --rounds 5 --out runs/bench
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np
from _timing import interleaved_medians, print_table, time_env, write_result  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

import dcmrl_envs  # noqa: F401  (registers the ids)
from dcmrl_envs.maze.layout import paper_layout


def time_mj_step(model: mujoco.MjModel, data: mujoco.MjData, actions: np.ndarray) -> float:
    mujoco.mj_resetData(model, data)
    t0 = time.perf_counter()
    for a in actions:
        data.ctrl[:] = a
        mujoco.mj_step(model, data)
    return len(actions) / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000, help="steps per measurement (default 20000)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds; the median is reported (default 5)")
    parser.add_argument("--out", default="runs/bench", help="folder for bench_maze_env.json (default runs/bench)")
    args = parser.parse_args(argv)

    actions = np.random.default_rng(0).uniform(-1, 1, size=(args.steps, 2)).astype(np.float32)
    ours = gym.make("DCMRLMaze-train-v0")
    raw = gym.make("PointMaze_UMaze-v3", maze_map=paper_layout().tolist(), continuing_task=True)
    model, data = raw.unwrapped.model, raw.unwrapped.data
    cases: dict[str, Callable[[], float]] = {
        "DCMRLMaze-train-v0 (gym.make)": lambda: time_env(ours, actions),
        "PointMaze raw (gym.make, same map)": lambda: time_env(raw, actions),
        "mujoco.mj_step (same model)": lambda: time_mj_step(model, data, actions),
    }
    median, samples = interleaved_medians(cases, args.rounds, warm_up=list(cases))
    ref = median["PointMaze raw (gym.make, same map)"]
    print_table(median, "PointMaze raw (gym.make, same map)", "vs raw PointMaze")
    ratio = median["DCMRLMaze-train-v0 (gym.make)"] / ref
    print(f"\nDCMRLMaze / raw PointMaze = {ratio:.2f}x (goal >= 0.90x)")

    result = {
        "steps": args.steps,
        "rounds": args.rounds,
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "python": platform.python_version()},
        "median_steps_per_s": median,
        "samples_steps_per_s": samples,
        "ratio_ours_vs_raw_pointmaze": ratio,
        "ratio_ours_vs_mj_step": median["DCMRLMaze-train-v0 (gym.make)"] / median["mujoco.mj_step (same model)"],
    }
    write_result(args.out, "bench_maze_env.json", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
