"""Statistics of target-task runs: the papers' per-episode score, and rliable's aggregates.

Two parts:

- our own code, where rliable has nothing: a run's **score at episode K** (1-based, conditioning
  episodes counted) is its mean score over the *non-conditioning* episodes among ``K-window+1..K``,
  NaN when there is none (:func:`window_scores`, :func:`score_at`); its **conditioning** score is
  the mean over its conditioning episodes (:func:`conditioning_score`); and the grouping of runs
  into a runs x tasks matrix (:func:`score_matrix`), the input rliable expects;
- thin wrappers of rliable (Agarwal et al. 2021, ``rliable.library`` / ``rliable.metrics``): the
  mean, median and interquartile mean with **stratified** bootstrap confidence intervals (target
  tasks are the strata, runs are resampled within each task: ``task_bootstrap=False``), the
  probability of improvement P(X > Y), performance profiles and per-episode curves.

rliable's bootstrap draws its indices from NumPy's global generator (``np.random.choice``), so
every wrapper seeds it for the call (:func:`seeded`) and restores it afterwards: the same inputs and
seed give the same intervals.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

#: bootstrap replications of the table's intervals (mean, median, IQM)
REPS = 5000
#: bootstrap replications of the probability of improvement (a Mann-Whitney U per task and replication)
POI_REPS = 2000
#: bootstrap replications of the per-episode curves and the performance profiles (many points each)
CURVE_REPS = 2000
AGGREGATES = ("mean", "median", "iqm")


# ---------------------------------------------------------------------------------------------- per-run scores
def window_scores(score: Sequence[float], conditioning: Optional[Sequence[int]] = None, window: int = 10) -> np.ndarray:
    """The run's score at every episode ``K = 1..N`` (index ``K - 1``).

    The mean of ``score`` over the non-conditioning episodes among ``K-window+1..K``; NaN where the
    window holds only conditioning episodes. ``conditioning`` is 0/1 per episode (none: all 0).
    """
    y = np.asarray(score, dtype=np.float64)
    c = np.zeros(y.size, bool) if conditioning is None else np.asarray(conditioning).astype(bool)
    if c.shape != y.shape:
        raise ValueError(f"score and conditioning differ in length: {y.size} and {c.size}")
    keep = ~c
    sums = np.cumsum(np.insert(np.where(keep, y, 0.0), 0, 0.0))
    counts = np.cumsum(np.insert(keep.astype(np.int64), 0, 0))
    hi = np.arange(1, y.size + 1)
    lo = np.maximum(0, hi - window)
    n = counts[hi] - counts[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (sums[hi] - sums[lo]) / np.maximum(n, 1), np.nan)


def score_at(score: Sequence[float], conditioning: Optional[Sequence[int]], episode: int, window: int = 10) -> float:
    """A run's score at ``episode`` (1-based; see :func:`window_scores`); NaN beyond the run's last episode."""
    y = np.asarray(score, dtype=np.float64)
    if episode < 1 or episode > y.size:
        return float("nan")
    return float(window_scores(y, conditioning, window)[episode - 1])


def conditioning_score(score: Sequence[float], conditioning: Sequence[int]) -> float:
    """A run's mean score over its conditioning episodes; NaN when it has none."""
    y = np.asarray(score, dtype=np.float64)
    c = np.asarray(conditioning).astype(bool)
    return float(y[c].mean()) if c.any() else float("nan")


def first_finetuning_episode(conditioning: Sequence[int]) -> int:
    """The 1-based number of the run's first non-conditioning episode (``len + 1`` when there is none)."""
    c = np.asarray(conditioning).astype(bool)
    free = np.flatnonzero(~c)
    return int(free[0]) + 1 if free.size else c.size + 1


# ---------------------------------------------------------------------------------------------- score matrices
@dataclass
class Matrix:
    """Scores arranged as rliable expects: ``values[run, task]`` (curves: ``values[run, task, episode]``).

    ``stratified`` is False when the runs were pooled into one column (unequal numbers of runs per
    task): the bootstrap then resamples runs across tasks; ``note`` says why.
    """

    values: np.ndarray
    tasks: tuple[Any, ...]
    stratified: bool = True
    note: str = ""

    @property
    def runs(self) -> int:
        return int(self.values.shape[0] * self.values.shape[1])

    def pooled(self, why: str = "") -> Matrix:
        """Every run in one column (the bootstrap is then not stratified)."""
        if not self.stratified:
            return self
        v = self.values
        flat = np.swapaxes(v, 0, 1).reshape(v.shape[0] * v.shape[1], 1, *v.shape[2:])
        return Matrix(flat, self.tasks, False, why or "runs pooled, bootstrap not stratified")


SINGLE_NOTE = "one run per target task, nothing to resample within a task: runs pooled, the interval is over tasks"


def score_matrix(tasks: Sequence[Any], values: Sequence[Any], drop_nan: bool = True, pool_single: bool = True) -> Optional[Matrix]:
    """Group per-run ``values`` (scalars, or equal-length arrays for curves) by ``tasks``.

    A runs x tasks (x episodes) matrix. With ``drop_nan`` a run whose scalar value is NaN is left
    out. ``None`` when no run is left. With unequal run counts per task the runs are pooled into one
    column (an ordinary bootstrap over runs), and the note says so; so are they, with
    ``pool_single``, when every task has one run (a stratified bootstrap would have nothing to
    resample and give zero-width intervals).
    """
    by_task: dict[Any, list[np.ndarray]] = {}
    for t, x in zip(tasks, values):
        a = np.asarray(x, dtype=np.float64)
        if drop_nan and a.ndim == 0 and not np.isfinite(a):
            continue
        by_task.setdefault(t, []).append(a)
    if not by_task:
        return None
    order = tuple(sorted(by_task))
    counts = {t: len(by_task[t]) for t in order}
    if len(set(counts.values())) == 1:
        matrix = Matrix(np.stack([np.stack(by_task[t]) for t in order], axis=1), order, True)
        if pool_single and matrix.values.shape[0] == 1 and len(order) > 1:
            return matrix.pooled(SINGLE_NOTE)
        return matrix
    pooled = np.stack([x for t in order for x in by_task[t]])[:, None]
    note = "unequal runs per task (" + ", ".join(f"task {t}: {n}" for t, n in counts.items()) + "): runs pooled, bootstrap not stratified"
    return Matrix(pooled, order, False, note)


def aligned(x: Matrix, y: Matrix) -> tuple[Matrix, Matrix]:
    """Two methods' matrices over the same task columns (for P(X > Y)): pooled both when they are not."""
    if x.stratified and y.stratified and x.tasks == y.tasks:
        return x, y
    why = "tasks or run counts differ between the two methods: runs pooled, bootstrap not stratified"
    return x.pooled(x.note or why), y.pooled(y.note or why)


# ---------------------------------------------------------------------------------------------- rliable wrappers
@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator (the one rliable's bootstrap draws from) for the block, then restore it."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _rly() -> Any:
    try:
        from rliable import library
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("the benchmark report needs rliable: pip install 'dcmrl[agent]'") from err
    return library


def _metrics() -> Any:
    from rliable import metrics

    return metrics


def aggregate_functions() -> dict[str, Callable[[np.ndarray], float]]:
    """rliable's aggregates over a runs x tasks matrix: mean and median of the per-task means, IQM (25% trimmed mean) of all runs."""
    m = _metrics()
    return {"mean": m.aggregate_mean, "median": m.aggregate_median, "iqm": m.aggregate_iqm}


def iqm(scores: Sequence[float]) -> float:
    """Interquartile mean (rliable's ``aggregate_iqm``: ``floor(n / 4)`` cut from each end of ``n`` scores)."""
    x = np.asarray(scores, dtype=np.float64)
    return float(_metrics().aggregate_iqm(x)) if x.size else float("nan")


def _interval(matrix: np.ndarray | list[np.ndarray], func: Callable[..., np.ndarray], confidence: float, reps: int, seed: int):
    with seeded(seed), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a constant resample: percentiles of equal values
        point, interval = _rly().get_interval_estimates(
            {"x": matrix}, func, method="percentile", task_bootstrap=False, reps=reps, confidence_interval_size=confidence
        )
    return np.asarray(point["x"], dtype=np.float64), np.asarray(interval["x"], dtype=np.float64)


def aggregate_estimates(
    matrix: Matrix | np.ndarray,
    aggregates: Sequence[str] = AGGREGATES,
    *,
    confidence: float = 0.95,
    reps: int = REPS,
    seed: int = 0,
) -> dict[str, tuple[float, float, float]]:
    """``{aggregate: (point, low, high)}``: rliable's stratified-bootstrap percentile intervals.

    ``matrix`` is runs x tasks (rows: runs, columns: target tasks, the strata). rliable's median is
    the median of the per-task means (of the runs, for a pooled matrix); its mean the mean of the
    per-task means; its IQM the interquartile mean of all runs. With one run per task there is
    nothing to resample: the bounds are NaN (see :func:`score_matrix`'s pooling).
    """
    values = matrix.values if isinstance(matrix, Matrix) else np.asarray(matrix, dtype=np.float64)
    funcs = aggregate_functions()
    if isinstance(matrix, Matrix) and not matrix.stratified:
        funcs["median"] = np.median  # pooled runs are one column: rliable's median of task means would be their mean
    chosen = [funcs[a] for a in aggregates]
    if values.shape[0] == 1:
        return {a: (float(f(values)), float("nan"), float("nan")) for a, f in zip(aggregates, chosen)}
    point, interval = _interval(values, lambda x: np.array([f(x) for f in chosen]), confidence, reps, seed)
    return {a: (float(point[k]), float(interval[0, k]), float(interval[1, k])) for k, a in enumerate(aggregates)}


def probability_of_improvement(
    x: Matrix | np.ndarray,
    y: Matrix | np.ndarray,
    *,
    confidence: float = 0.95,
    reps: int = POI_REPS,
    seed: int = 0,
) -> tuple[float, float, float]:
    """P(X > Y) averaged over tasks (ties count one half) and its interval (rliable: each method's runs
    resampled independently within each task). Both matrices need the same tasks (columns). With one
    run per task for either method the bounds are NaN: resampling it would only show the other's spread."""
    a = x.values if isinstance(x, Matrix) else np.asarray(x, dtype=np.float64)
    b = y.values if isinstance(y, Matrix) else np.asarray(y, dtype=np.float64)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"probability of improvement needs the same tasks: {a.shape[1]} and {b.shape[1]} columns")
    poi = _metrics().probability_of_improvement
    if a.shape[0] == 1 or b.shape[0] == 1:
        return float(poi(a, b)), float("nan"), float("nan")
    point, interval = _interval([a, b], lambda s, t: np.array([poi(s, t)]), confidence, reps, seed)
    return float(point[0]), float(interval[0, 0]), float(interval[1, 0])


def curve_estimates(
    curves: np.ndarray, *, confidence: float = 0.95, reps: int = CURVE_REPS, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs and tasks at every episode of ``curves[run, task, episode]``, with stratified intervals.

    NaN entries (a run with no score there) are left out of the mean. One run per task: NaN bounds.
    """
    def func(s: np.ndarray) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(s, axis=(0, 1))

    if curves.shape[0] == 1:
        m = func(curves)
        return m, np.full_like(m, np.nan), np.full_like(m, np.nan)
    point, interval = _interval(curves, func, confidence, reps, seed)
    return point, interval[0], interval[1]


def performance_profiles(
    matrices: Mapping[str, np.ndarray], taus: np.ndarray, *, confidence: float = 0.95, reps: int = CURVE_REPS, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's score distributions: the fraction of runs with score > tau, with stratified intervals."""
    with seeded(seed):
        return _rly().create_performance_profile(dict(matrices), taus, reps=reps, confidence_interval_size=confidence)
