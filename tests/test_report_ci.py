"""The report's confidence intervals on cases with a known answer: for a large sample, the 95%
percentile-bootstrap interval of the mean is about ``mean +- 1.96 sigma / sqrt(n)`` (a 90% one would
be ``+- 1.645``, 16% narrower). Checked on :func:`benchmarks.stats.bootstrap_ci` itself and on the
report's table cells (whatever computes them), so a wrong level anywhere fails."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.report import load_runs, summarise
from benchmarks.stages import DONE, RUN, STAGE
from benchmarks.stats import bootstrap_ci

Z95, Z90 = 1.959964, 1.644854


def width_ratio(low: float, high: float, x: np.ndarray, z: float) -> float:
    """The interval's width over the normal approximation's ``2 z s / sqrt(n)``."""
    return (high - low) / (2 * z * x.std(ddof=1) / np.sqrt(x.size))


def test_bootstrap_interval_of_a_large_normal_sample_is_95_percent_by_default():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=2000)
    point, low, high = bootstrap_ci(x, seed=0)
    assert point == pytest.approx(x.mean())
    assert low < point < high
    assert width_ratio(low, high, x, Z95) == pytest.approx(1.0, abs=0.07)
    assert (low + high) / 2 == pytest.approx(x.mean(), abs=0.05 * (high - low))  # symmetric around the mean
    # the confidence argument means what it says
    _, low90, high90 = bootstrap_ci(x, confidence=0.90, seed=0)
    assert width_ratio(low90, high90, x, Z90) == pytest.approx(1.0, abs=0.07)


def _fake_trial(out: Path, task: int, seed: int, successes: list[int]) -> None:
    folder = out / "trial" / "m" / "DCMRLMaze-target-v0" / f"task{task}-seed{seed}-x"
    (folder / RUN).mkdir(parents=True)
    config = {"kind": "trial", "method": "m", "name": "m", "env": "DCMRLMaze-target-v0", "task": task, "seed": seed, "domain": "maze"}
    (folder / STAGE).write_text(json.dumps(config))
    (folder / DONE).write_text("{}")
    with (folder / RUN / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "env_steps", "return", "success"])
        for k, s in enumerate(successes):
            w.writerow([k, 100 * (k + 1), float(s), s])


def test_report_final_interval_is_95_percent(tmp_path):
    """100 runs of 10 episodes, each a success with probability 1/2: the final value of a run (its
    mean success over the last 10 episodes) has sd ~ 0.16; the report's interval of the mean over
    runs must be ~ +- 1.96 sd / sqrt(100)."""
    rng = np.random.default_rng(1)
    for task in range(10):
        for seed in range(10):
            _fake_trial(tmp_path, task, seed, rng.integers(0, 2, size=10).tolist())
    runs = load_runs(tmp_path)
    (row,) = summarise(runs, window=10)
    finals = np.array([r["score"][-10:].mean() for r in runs])
    point, low, high = row["final"]
    assert row["runs"] == 100 and point == pytest.approx(finals.mean())
    assert width_ratio(low, high, finals, Z95) == pytest.approx(1.0, abs=0.08)
