"""Statistics of learning curves: smoothing, bootstrap confidence intervals, interquartile mean.

An equivalent of the parts of rliable we need (Agarwal et al. 2021), small enough to test by hand:
``iqm`` is the mean of the middle 50% of the scores (``scipy.stats.trim_mean(x, 0.25)``), and
``bootstrap_ci`` is a percentile bootstrap over runs with an explicit seed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy.stats import trim_mean


def iqm(scores: Sequence[float]) -> float:
    """Interquartile mean: the mean of the scores between the 25th and the 75th percentile.

    With ``n`` scores, ``floor(n / 4)`` are cut from each end (``scipy.stats.trim_mean``).
    """
    x = np.asarray(scores, dtype=np.float64)
    if x.size == 0:
        return float("nan")
    return float(trim_mean(x, 0.25))


def bootstrap_ci(
    scores: Sequence[float],
    statistic: Callable[[np.ndarray], float] = np.mean,
    *,
    confidence: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(point, low, high)``: the statistic and its percentile-bootstrap confidence interval over runs.

    A single run gives a zero-width interval at its value; no runs give NaNs.
    """
    x = np.asarray(scores, dtype=np.float64)
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    point = float(statistic(x))
    if x.size == 1:
        return point, point, point
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(resamples, x.size))
    stats = np.array([statistic(x[row]) for row in idx])
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(stats, [alpha, 1.0 - alpha])
    return point, float(low), float(high)


def value_at(curve: Sequence[float], episode: int, window: int = 10) -> float:
    """A run's smoothed value at ``episode`` (1-based): the mean over the ``window`` episodes ending there.

    NaN when the run has fewer than ``episode`` episodes.
    """
    y = np.asarray(curve, dtype=np.float64)
    if episode < 1 or episode > y.size:
        return float("nan")
    return float(y[max(0, episode - window) : episode].mean())


def smooth(curve: Sequence[float], window: int = 10) -> np.ndarray:
    """Trailing moving average (shorter windows at the start), same length as ``curve``."""
    y = np.asarray(curve, dtype=np.float64)
    c = np.cumsum(np.insert(y, 0, 0.0))
    n = np.arange(1, y.size + 1)
    lo = np.maximum(0, n - window)
    return (c[n] - c[lo]) / (n - lo)
