"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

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


def interleaved_medians(
    cases: dict[str, Callable[[], float]], rounds: int, warm_up: Sequence[str] = ()
) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Run every case once per round, interleaved (so machine noise hits all alike).

    Returns the median rate of each case and every round's sample; ``warm_up`` cases run once first.
    """
    for name in warm_up:
        cases[name]()
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            samples[name].append(fn())
    return {name: statistics.median(v) for name, v in samples.items()}, samples


def print_table(median: dict[str, float], reference: str, ref_label: str) -> None:
    """A steps/s table with every case's ratio to ``reference``."""
    width = max(len(n) for n in median) + 2
    print(f"{'case':<{width}} {'steps/s':>10} {ref_label:>18}")
    for name, v in median.items():
        print(f"{name:<{width}} {v:>10.0f} {v / median[reference]:>17.2f}x")


def write_result(out_dir: str, name: str, result: Mapping[str, Any]) -> Path:
    """Write a benchmark's ``result`` as ``out_dir/name`` (JSON, the folder made) and say so; returns the file."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / name).write_text(json.dumps(result, indent=2))
    print(f"wrote {out / name}")
    return out / name
