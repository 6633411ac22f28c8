"""Steps/s of DCMRLKitchen-train-v0 beside raw Gymnasium-Robotics FrankaKitchen-v1, in one run.

Both run the same pre-drawn random actions through ``gym.make`` (same wrappers), interleaved over
several rounds (the machine is shared: the median of the rounds is reported; the ratio is what
matters). Goal: ours >= 0.9x raw. It also measures kitchen dataset generation (the scripted expert
plus recording, ``--dataset-episodes`` full episodes in one process) in the same run.

    python benchmarks/perf/bench_kitchen_env.py --steps 2000 --rounds 5 --out runs/bench
"""

from __future__ import annotations

import argparse
import itertools
import platform
from collections.abc import Callable

import gymnasium as gym
import gymnasium_robotics
import numpy as np
from _timing import interleaved_medians, print_table, time_env, write_result  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

import dcmrl_envs  # noqa: F401  (registers the ids)

OURS = "DCMRLKitchen-train-v0 (gym.make)"
RAW = "FrankaKitchen-v1 raw (gym.make)"
GEN = "dataset generation, 1 worker"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="steps per measurement (default 2000)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds; the median is reported (default 5)")
    parser.add_argument("--dataset-episodes", type=int, default=1, help="episodes per generation measurement (default 1; 0 skips)")
    parser.add_argument("--out", default="runs/bench", help="folder for bench_kitchen_env.json (default runs/bench)")
    args = parser.parse_args(argv)

    gym.register_envs(gymnasium_robotics)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(args.steps, 9)).astype(np.float32)
    ours = gym.make("DCMRLKitchen-train-v0")
    raw = gym.make("FrankaKitchen-v1")
    cases: dict[str, Callable[[], float]] = {
        OURS: lambda: time_env(ours, actions),
        RAW: lambda: time_env(raw, actions.astype(np.float64)),
    }
    if args.dataset_episodes > 0:
        from dcmrl_envs.datasets.kitchen import KitchenDatasetConfig, generate_kitchen_episodes

        rounds_done = itertools.count()  # another seed each round

        def generate() -> float:
            cfg = KitchenDatasetConfig(episodes=args.dataset_episodes, seed=next(rounds_done))
            return generate_kitchen_episodes(cfg, progress=False)[1].steps_per_second

        cases[GEN] = generate
    median, samples = interleaved_medians(cases, args.rounds, warm_up=[OURS, RAW])
    ratio = median[OURS] / median[RAW]
    per_round = [a / b for a, b in zip(samples[OURS], samples[RAW])]

    print_table(median, RAW, "vs raw")
    print(
        f"\nDCMRLKitchen / raw FrankaKitchen = {ratio:.3f}x (goal >= 0.90x); per round: "
        + ", ".join(f"{r:.3f}" for r in per_round)
    )

    result = {
        "steps": args.steps,
        "rounds": args.rounds,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
        "median_steps_per_s": median,
        "samples_steps_per_s": samples,
        "ratio_ours_vs_raw": ratio,
        "ratio_per_round": per_round,
    }
    write_result(args.out, "bench_kitchen_env.json", result)
    ours.close()
    raw.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
