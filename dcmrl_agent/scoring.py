"""The benchmark report's scoring of target-task runs, importable so that any project scores its runs the same way.

A **run** is one (method, target task, seed) trial: a mapping with at least ``method`` (the name shown,
a suite's variant name), ``base_method`` (the registered method it is, :mod:`dcmrl_agent.methods`;
it orders the rows), ``env``, ``task``, ``seed``, and the per-episode arrays ``score`` (maze:
success; kitchen: subtasks completed in order) and ``conditioning`` (1 for a conditioning episode),
episodes numbered from 1 in array order. :func:`make_run` builds one from your own agent's episodes;
``meta_seed`` (the seed of the meta-training a trial adapted) is optional::

    from dcmrl_agent import scoring

    runs = [scoring.make_run("mine", "DCMRLMaze-target-v0", task, seed, scores[task, seed]) for task, seed in ...]
    rows = scoring.summarise(runs, window=10)          # per (env, method): (mean, low, high) of each metric
    pairs = scoring.improvements(runs + theirs, 10)     # P(X > Y) with its interval for every pair

**Scoring** (the papers'): a run's score at episode K is its mean score over its *non-conditioning*
episodes among K-window+1..K (empty for a run with none there); the conditioning episodes are
scored apart, as ``conditioning``. **Statistics** (:mod:`dcmrl_agent.stats`, rliable): means,
medians and IQMs over runs with 95% *stratified* bootstrap intervals (target tasks are the strata),
and the probability of improvement P(X > Y) of each pair of methods. Every bootstrap is seeded.
A method is called better than another only when the interval of P(X > Y) lies on one side of 0.5
(:func:`verdict`). ``benchmarks.report`` writes its tables and plots from these functions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import combinations
from typing import Any, Optional

import numpy as np

from dcmrl_agent import methods as registry
from dcmrl_agent import stats

#: the checkpoints of the tables (those the budget reaches)
CHECKPOINTS = (30, 50, 100, 200, 500)
#: where the probability of improvement is given
POI_EPISODES = ("final", 30, 50)
#: the metrics of the per-meta-training-seed rows
PER_SEED_METRICS = ("conditioning", "ep30", "ep50", "final")

Run = Mapping[str, Any]
Cell = tuple[float, float, float]


def make_run(
    method: str, env: str, task: int, seed: int, score: Sequence[float], conditioning: Optional[Sequence[int]] = None,
    base_method: Optional[str] = None, meta_seed: Optional[int] = None,
) -> dict[str, Any]:
    """A run of your own agent, as the functions here take it (``conditioning`` default: none)."""
    y = np.asarray(score, dtype=np.float64)
    c = np.zeros(y.size, dtype=int) if conditioning is None else np.asarray(conditioning, dtype=int)
    if c.shape != y.shape:
        raise ValueError(f"score has {y.size} episodes but conditioning {c.size}")
    return {"method": method, "base_method": base_method or method, "env": env, "task": int(task), "seed": int(seed),
            "meta_seed": meta_seed, "episode": np.arange(1, y.size + 1), "score": y, "conditioning": c}  # fmt: skip


def _kw(seed: int, reps: Optional[int]) -> dict[str, int]:
    return {"seed": seed, **({"reps": reps} if reps else {})}


def order_methods(names: Sequence[str], base: Mapping[str, str]) -> list[str]:
    """``names`` by the registry's rank of their base method (dcmrl, simpl, spirl, sac, the others), then in the given order."""
    names = list(names)
    return sorted(names, key=lambda m: (registry.rank(base[m]), names.index(m)))


def methods_of(runs: Sequence[Run], env: Optional[str] = None) -> list[str]:
    """The methods of ``runs`` (of ``env``), in :func:`order_methods`' order (variants after their base, then by appearance)."""
    names = list(dict.fromkeys(r["method"] for r in runs if env is None or r["env"] == env))
    return order_methods(names, {r["method"]: r["base_method"] for r in runs})


def checkpoints(runs: Sequence[Run]) -> list[int]:
    """The table's episodes that the budget reaches (some run is that long)."""
    longest = max(len(r["score"]) for r in runs)
    return [k for k in CHECKPOINTS if k <= longest]


def run_values(group: Sequence[Run], metric: str, window: int) -> list[float]:
    """Each run's value of ``metric``: ``conditioning``, ``final`` or ``epK``."""
    if metric == "conditioning":
        return [stats.conditioning_score(r["score"], r["conditioning"]) for r in group]
    if metric == "final":
        return [stats.score_at(r["score"], r["conditioning"], len(r["score"]), window) for r in group]
    return [stats.score_at(r["score"], r["conditioning"], int(metric[2:]), window) for r in group]


def matrix_of(group: Sequence[Run], metric: str, window: int, pool_single: bool = True) -> Optional[stats.Matrix]:
    return stats.score_matrix([r["task"] for r in group], run_values(group, metric, window), pool_single=pool_single)



def summarise(runs: Sequence[Run], window: int, seed: int = 0, reps: Optional[int] = None) -> list[dict[str, Any]]:
    """One row per (env, method): each metric's ``(point, low, high)`` (``None`` where no run has a value)."""
    rows = []
    eps = checkpoints(runs)
    kw = _kw(seed, reps)
    for env in sorted({r["env"] for r in runs}):
        for method in methods_of(runs, env):
            group = [r for r in runs if r["env"] == env and r["method"] == method]
            lengths = {len(r["score"]) for r in group}
            row: dict[str, Any] = {"env": env, "method": method, "base_method": group[0]["base_method"], "runs": len(group),
                                   "episodes": min(lengths), "same_length": len(lengths) == 1, "counts": {}, "notes": []}
            for metric in ["conditioning", *(f"ep{e}" for e in eps), "final"]:
                m = matrix_of(group, metric, window)
                if m is None:
                    row[metric] = None
                    continue
                row["counts"][metric] = m.runs
                if m.stratified:
                    row["per_task"] = min(row.get("per_task", m.values.shape[0]), m.values.shape[0])
                if m.note and m.note not in row["notes"]:
                    row["notes"].append(m.note)
                aggregates = stats.AGGREGATES if metric == "final" else ("mean",)
                est = stats.aggregate_estimates(m, aggregates, **kw)
                row[metric] = est["mean"]
                if metric == "final":
                    row["median_final"], row["iqm_final"] = est["median"], est["iqm"]
                    row["counts"]["median_final"] = row["counts"]["iqm_final"] = m.runs
            rows.append(row)
    return rows



def method_pairs(methods: Sequence[str], base: Mapping[str, str]) -> list[tuple[str, str]]:
    """Every pair (X, Y) of ``methods``, X the more elaborate (dcmrl, simpl, spirl, sac; then the given order)."""
    return list(combinations(order_methods(methods, base), 2))


def improvements(runs: Sequence[Run], window: int, seed: int = 0, reps: Optional[int] = None) -> list[dict[str, Any]]:
    """P(X > Y) with its interval for every pair of methods per target env, at the final episode and at episodes 30 and 50."""
    out = []
    kw = _kw(seed, reps)
    longest = max(len(r["score"]) for r in runs)
    for env in sorted({r["env"] for r in runs}):
        methods = methods_of(runs, env)
        base = {m: next(r["base_method"] for r in runs if r["method"] == m) for m in methods}
        groups = {m: [r for r in runs if r["env"] == env and r["method"] == m] for m in methods}
        for at in POI_EPISODES:
            if at != "final" and at > longest:
                continue
            metric = "final" if at == "final" else f"ep{at}"
            # one run per task stays unpooled: P(X > Y) compares runs on the same task (then without an interval)
            matrices = {m: matrix_of(groups[m], metric, window, pool_single=False) for m in methods}
            for x, y in method_pairs(methods, base):
                if matrices[x] is None or matrices[y] is None:
                    continue
                mx, my = stats.aligned(matrices[x], matrices[y])  # type: ignore[arg-type]
                out.append({"env": env, "x": x, "y": y, "at": metric, "value": stats.probability_of_improvement(mx, my, **kw),
                            "runs_x": mx.runs, "runs_y": my.runs, "note": mx.note or my.note})
    return out



def per_meta_seed(runs: Sequence[Run], window: int, seed: int = 0, reps: Optional[int] = None) -> list[dict[str, Any]]:
    """One row per (env, meta-learner, meta-training seed): the mean of ``PER_SEED_METRICS`` with its interval.

    The spread between these rows is what one meta-training seed hides: the main table pools the
    seeds, these rows say whether one seed carries the mean.
    """
    out = []
    kw = _kw(seed, reps)
    longest = max(len(r["score"]) for r in runs)
    metrics = [m for m in PER_SEED_METRICS if not m.startswith("ep") or int(m[2:]) <= longest]
    for env in sorted({r["env"] for r in runs}):
        for method in methods_of(runs, env):
            seeds = sorted({r["meta_seed"] for r in runs if r["env"] == env and r["method"] == method and r.get("meta_seed") is not None})
            for meta_seed in seeds:
                group = [r for r in runs if r["env"] == env and r["method"] == method and r.get("meta_seed") == meta_seed]
                row: dict[str, Any] = {"env": env, "method": method, "meta_seed": meta_seed, "runs": len(group),
                                       "meta_key": group[0].get("meta_key")}
                for metric in metrics:
                    m = matrix_of(group, metric, window)
                    row[metric] = None if m is None else stats.aggregate_estimates(m, ("mean",), **kw)["mean"]
                out.append(row)
    return out



def meta_level_rows(
    runs: Sequence[Run], levels: Mapping[str, Mapping[str, float]], envs: Mapping[str, str], seed: int = 0,
    reps: Optional[int] = None,
) -> list[dict[str, Any]]:
    """Rows ``train_posterior`` / ``train_prior`` / ``train``: per meta-learner, the mean over its
    meta-training seeds of each meta-training's end level with a 95% bootstrap interval over the
    seeds (NaN bounds for one seed).

    ``levels`` maps a meta stage's key (a run's ``meta_key``) to its end levels (``train``,
    ``posterior``, ``prior``: the training-task score over its last epochs), ``envs`` to its
    meta-training env, which the rows' ``env`` holds.
    """
    found = []
    for method in methods_of(runs):
        keys = sorted({r["meta_key"] for r in runs if r["method"] == method and r.get("meta_key") in levels})
        if not keys:
            continue
        for mode, metric in (("posterior", "train_posterior"), ("prior", "train_prior"), ("train", "train")):
            values = [levels[k][mode] for k in keys if mode in levels[k]]
            if values:
                m = stats.score_matrix([0] * len(values), values)
                assert m is not None
                found.append({"method": method, "env": envs[keys[0]], "metric": metric,
                              "value": stats.aggregate_estimates(m, ("mean",), **_kw(seed, reps))["mean"], "runs": len(values)})  # fmt: skip
    return found


#: the verdicts' wording, full (the report's results.md) and short (the docs' tables)
VERDICTS = {
    False: {"none": "no interval (one run per task): no claim", "tie": "not distinguishable at this budget"},
    True: {"none": "no interval: no claim", "tie": "not distinguishable"},
}


def verdict(x: str, y: str, cell: Cell, short: bool = False) -> str:
    """The claim P(X > Y) supports: one only when its interval lies entirely on one side of 0.5."""
    _, low, high = cell
    if not (np.isfinite(low) and np.isfinite(high)):
        return VERDICTS[short]["none"]
    if low > 0.5:
        return f"{x} better"
    if high < 0.5:
        return f"{y} better"
    return VERDICTS[short]["tie"]
