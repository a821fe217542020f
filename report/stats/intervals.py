"""Run statistics for Tables 2 and 3 (pure functions, no plotting).

Definitions follow the study's formulation page (``docs/formulation.md``,
"Experiments and metrics"), which is definitive:

* a run **succeeds** when its final design is feasible (column ``success``,
  computed upstream);
* over successful runs only: mean ``mu`` and coefficient of variation
  ``CV = sigma / mu`` (``sigma`` with ``ddof = 1``) of ``t_calc`` and ``nfval``,
  and the mean of ``t_f``;
* **suitability**: percentage of successful runs with ``t_calc < t_f``;
* **success rate**: percentage of successful runs among all runs of the group;
* **relative difference** to a reference: ``100 (x - x_ref) / x_ref``;
* Exp 4 groups ("Crash" / "Improved" / "Same") are recorded by the runner, see
  :func:`formulations.quality.exp4_group`.

Degenerate inputs never raise: with no successful run every per-success
statistic is NaN, and with fewer than two successful runs the CV (and the
bootstrap interval) is NaN.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import stats
from scipy.stats import binomtest, bootstrap

__all__ = [


    "mean",
    "coefficient_of_variation",
    "success_rate_pct",
    "suitability_pct",
    "relative_difference_pct",
    "wilson_interval",
    "bootstrap_mean_ci",
    "bootstrap_ratio_ci",
    "rate_difference_ci",
    "cluster_ratio_interval",
    "LogTerm",
    "log_difference",
    "two_sample_difference_interval",
    "float_values",
    "bool_flags",
    "percentile_mean_interval",


]

ArrayLike = npt.ArrayLike


#: The Exp 4 (replanning) group labels, in the paper's order.


def float_values(values: ArrayLike) -> np.ndarray:
    """Return ``values`` as a flat float64 array."""
    return np.asarray(values, dtype=float).ravel()


def bool_flags(values: ArrayLike) -> np.ndarray:
    """Return ``values`` as a flat bool array, refusing missing values.

    Raises
    ------
    ValueError
        If ``values`` contains missing entries (NaN/None), which would otherwise
        silently be cast to ``True``.
    """
    series = pd.Series(np.asarray(values, dtype=object).ravel(), dtype=object)
    if series.isna().any():
        raise ValueError("success flags contain missing values")
    return series.astype(bool).to_numpy()


def mean(values: ArrayLike) -> float:
    """Arithmetic mean, NaN for an empty input.

    Parameters
    ----------
    values : array_like
        Sample values.

    Returns
    -------
    float
        ``mu``, or NaN if ``values`` is empty.
    """
    x = float_values(values)
    if x.size == 0:
        return math.nan
    return float(np.mean(x))


def coefficient_of_variation(values: ArrayLike) -> float:
    """Coefficient of variation ``CV = sigma / mu`` with ``sigma`` using ``ddof = 1``.

    Parameters
    ----------
    values : array_like
        Sample values (in the study: those of the successful runs only).

    Returns
    -------
    float
        The CV; NaN with fewer than two values. A zero mean gives ``inf`` (or NaN
        if the spread is zero too) rather than raising.
    """
    x = float_values(values)
    if x.size < 2:
        return math.nan
    mu = float(np.mean(x))
    sigma = float(np.std(x, ddof=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.float64(sigma) / np.float64(mu))


def success_rate_pct(success: ArrayLike) -> float:
    """Success rate in percent over all runs of a group.

    Parameters
    ----------
    success : array_like of bool
        One flag per run, ``True`` when the final design is feasible.

    Returns
    -------
    float
        ``100 * n_success / n_runs``; NaN if there are no runs.
    """
    s = bool_flags(success)
    if s.size == 0:
        return math.nan
    return 100.0 * float(np.count_nonzero(s)) / float(s.size)


def suitability_pct(t_calc: ArrayLike, t_f: ArrayLike, success: ArrayLike) -> float:
    """Suitability: percentage of the *successful* runs with ``t_calc < t_f``.

    Parameters
    ----------
    t_calc : array_like
        Wall-clock planning time of each run [s].
    t_f : array_like
        Flight time of each run's final design [s].
    success : array_like of bool
        Success flag of each run; failed runs are ignored entirely.

    Returns
    -------
    float
        The percentage, NaN if no run succeeded.

    Raises
    ------
    ValueError
        If the three inputs do not have the same length.
    """
    tc = float_values(t_calc)
    tf = float_values(t_f)
    s = bool_flags(success)
    if not (tc.size == tf.size == s.size):
        raise ValueError(
            f"t_calc, t_f and success differ in length ({tc.size}, {tf.size}, {s.size})"
        )
    n_success = int(np.count_nonzero(s))
    if n_success == 0:
        return math.nan
    return 100.0 * float(np.count_nonzero(s & (tc < tf))) / float(n_success)


def relative_difference_pct(x: Any, x_ref: Any) -> Any:
    """Relative difference to a reference in percent, ``100 (x - x_ref) / x_ref``.

    Parameters
    ----------
    x : float or array_like or pandas.Series
        Value(s) to compare.
    x_ref : float or array_like or pandas.Series
        Reference value(s) (broadcast against ``x``).

    Returns
    -------
    float or numpy.ndarray or pandas.Series
        A float for scalar inputs, otherwise the broadcast result (a Series
        keeps its index). A zero reference yields ``inf``/NaN, not an exception.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        if isinstance(x, pd.Series) or isinstance(x_ref, pd.Series):
            return 100.0 * (x - x_ref) / x_ref
        xa = np.asarray(x, dtype=float)
        ra = np.asarray(x_ref, dtype=float)
        out = 100.0 * (xa - ra) / ra
    if np.ndim(out) == 0:
        return float(out)
    return out


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (no continuity correction).

    Parameters
    ----------
    k : int
        Number of successes, ``0 <= k <= n``.
    n : int
        Number of trials.
    confidence : float, default 0.95
        Two-sided confidence level in (0, 1).

    Returns
    -------
    (float, float)
        Lower and upper bounds as fractions in [0, 1]; ``(nan, nan)`` when
        ``n == 0``. The bound is exactly 0 for ``k == 0`` and exactly 1 for
        ``k == n``.

    Raises
    ------
    ValueError
        If ``k`` is outside ``[0, n]``, ``n < 0`` or ``confidence`` not in (0, 1).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k!r}, n={n!r}")
    if n == 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    lo = 0.0 if k == 0 else max(0.0, float(ci.low))
    hi = 1.0 if k == n else min(1.0, float(ci.high))
    return (lo, hi)


def bootstrap_mean_ci(
    values: ArrayLike,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
    statistic: Any = np.mean,
) -> tuple[float, float]:
    """BCa bootstrap confidence interval of the mean (or another ``statistic``).

    :func:`scipy.stats.bootstrap` with ``method="BCa"`` and
    ``numpy.random.default_rng(seed)``, so the result is deterministic for a given seed.
    A constant sample gives the degenerate interval (value, value), where BCa is
    undefined.

    Parameters
    ----------
    values : array_like
        Sample values (in the study: those of the successful runs only).
    confidence : float, default 0.95
        Two-sided confidence level in (0, 1).
    n_resamples : int, default 2000
        Number of bootstrap resamples (>= 1).
    seed : int, default 0
        Seed of the random generator.
    statistic : callable, default numpy.mean
        Statistic with an ``axis`` argument (e.g. ``numpy.median``).

    Returns
    -------
    (float, float)
        Lower and upper bound; ``(nan, nan)`` with fewer than two values.

    Raises
    ------
    ValueError
        If ``confidence`` is not in (0, 1) or ``n_resamples < 1``.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples!r}")
    x = float_values(values)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return (math.nan, math.nan)
    if np.all(x == x[0]):
        return (float(x[0]), float(x[0]))
    with warnings.catch_warnings():
        # BCa warns (and returns NaN) on degenerate resamples; fall back to percentile.
        warnings.simplefilter("ignore")
        res = bootstrap((x,), statistic, confidence_level=confidence, n_resamples=n_resamples,
                        method="BCa", rng=np.random.default_rng(seed), vectorized=True)
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            res = bootstrap((x,), statistic, confidence_level=confidence,
                            n_resamples=n_resamples, method="percentile",
                            rng=np.random.default_rng(seed), vectorized=True)
            lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return (lo, hi)


def bootstrap_ratio_ci(a: ArrayLike, b: ArrayLike, confidence: float = 0.95,
                       n_resamples: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """mean(a) / mean(b) of two independent samples, with its BCa bootstrap interval.

    Each sample is resampled on its own (:func:`scipy.stats.bootstrap` with two samples,
    ``paired=False``); a degenerate BCa falls back to the percentile interval, and two
    constant samples give the degenerate interval (ratio, ratio).

    Returns
    -------
    (float, float, float)
        The ratio and its lower and upper bound; NaN where a sample has fewer than two
        finite values or ``mean(b)`` is 0.
    """
    x, y = float_values(a), float_values(b)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if x.size < 2 or y.size < 2 or y.mean() == 0:
        return (math.nan, math.nan, math.nan)
    ratio = float(x.mean() / y.mean())
    if np.all(x == x[0]) and np.all(y == y[0]):
        return (ratio, ratio, ratio)

    def stat(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(u, axis=axis) / np.mean(v, axis=axis)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BCa on degenerate resamples: NaN, then percentile
        for method in ("BCa", "percentile"):
            res = bootstrap((x, y), stat, confidence_level=confidence, n_resamples=n_resamples,
                            method=method, rng=np.random.default_rng(seed), vectorized=True,
                            paired=False)
            lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
            if np.isfinite(lo) and np.isfinite(hi):
                break
    return (ratio, lo, hi)


def rate_difference_ci(k1: int, n1: int, k2: int, n2: int,
                       confidence: float = 0.95) -> tuple[float, float, float]:
    """p1 - p2 of two binomial proportions with Newcombe's hybrid score interval.

    Built from the two Wilson intervals (Newcombe 1998, method 10), so it stays inside
    [-1, 1] and is sensible at 0 % and 100 %, where a Wald interval collapses.

    Returns
    -------
    (float, float, float)
        The difference and its bounds, as fractions; NaN when a sample is empty.
    """
    if n1 == 0 or n2 == 0:
        return (math.nan, math.nan, math.nan)
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1, confidence)
    l2, u2 = wilson_interval(k2, n2, confidence)
    d = p1 - p2
    return (d, d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
            d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def _ratio(k: np.ndarray, n: np.ndarray, axis: int = -1) -> np.ndarray:
    """Successes / trials of a resample of clusters (vectorised for scipy's bootstrap)."""
    return np.sum(k, axis=axis) / np.sum(n, axis=axis)


def cluster_ratio_interval(k: npt.ArrayLike, n: npt.ArrayLike, confidence: float,
                           n_resamples: int, seed: int) -> tuple[float, float]:
    """Percentile bootstrap interval of sum(k) / sum(n) over clusters (a mission's winds,
    which share its spheres): each resample draws whole clusters, ``k`` and ``n`` paired;
    (nan, nan) with fewer than two clusters (one has no spread to resample)."""
    k, n = np.asarray(k, float), np.asarray(n, float)
    if len(k) < 2:
        return math.nan, math.nan
    ci = bootstrap((k, n), _ratio, paired=True, vectorized=True, n_resamples=n_resamples,
                   confidence_level=confidence, method="percentile",
                   random_state=seed).confidence_interval
    return float(ci.low), float(ci.high)


def percentile_mean_interval(values: npt.ArrayLike, confidence: float, n_resamples: int,
                             seed: int) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one per cluster);
    (nan, nan) with fewer than two."""
    d = np.asarray(values, float)
    if len(d) < 2:
        return math.nan, math.nan
    ci = bootstrap((d,), np.mean, vectorized=True, n_resamples=n_resamples,
                   confidence_level=confidence, method="percentile",
                   random_state=seed).confidence_interval
    return float(ci.low), float(ci.high)


def two_sample_difference_interval(a: np.ndarray, b: np.ndarray, seed: int) -> tuple[float, float]:
    """Percentile bootstrap (scipy.stats.bootstrap) of mean(a) - mean(b), two
    independent samples."""
    res = bootstrap((a, b), lambda x, y, axis: x.mean(axis=axis) - y.mean(axis=axis),
                    confidence_level=0.95, n_resamples=2000, method="percentile",
                    paired=False, vectorized=True, rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


@dataclass(frozen=True)
class LogTerm:
    """ln of a mean, the variance of that log (delta method: CV^2 / n) and the count."""

    value: float
    var: float
    n: int


def log_difference(ours: Sequence[tuple[int, LogTerm]], paper: Sequence[tuple[int, LogTerm]],
                   confidence: float) -> tuple[float, float, float]:
    """sum(sign * ln mean) of ours minus the paper's, with its ``confidence`` interval
    (Welch-Satterthwaite's degrees of freedom over every term with a spread)."""
    terms = [(s, t) for s, t in ours] + [(-s, t) for s, t in paper]
    if not all(np.isfinite([t.value, t.var]).all() for _, t in terms):
        return (math.nan, math.nan, math.nan)
    d = float(sum(s * t.value for s, t in terms))
    var = float(sum(t.var for _, t in terms))
    if var == 0:
        return (d, d, d)
    den = sum(t.var ** 2 / (t.n - 1) for _, t in terms if t.var > 0 and t.n > 1)
    df = var ** 2 / den if den > 0 else math.inf
    q = float(stats.t.ppf(0.5 + confidence / 2, df))
    return (d, d - q * math.sqrt(var), d + q * math.sqrt(var))
