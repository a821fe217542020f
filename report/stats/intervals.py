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
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.stats import binomtest, bootstrap

__all__ = [
    "REQUIRED_COLUMNS",
    "SUMMARY_COLUMNS",
    "mean",
    "coefficient_of_variation",
    "success_rate_pct",
    "suitability_pct",
    "relative_difference_pct",
    "wilson_interval",
    "bootstrap_mean_ci",
    "bootstrap_ratio_ci",
    "rate_difference_ci",
    "summarise_group",
    "summarise",
]

ArrayLike = npt.ArrayLike

#: Columns :func:`summarise` needs in its ``runs`` argument (besides ``by``).
REQUIRED_COLUMNS: tuple[str, ...] = ("success", "t_calc", "nfval", "t_f")

#: Statistic columns of :func:`summarise` / :func:`summarise_group`, in order.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "n_runs",
    "n_success",
    "success_rate_pct",
    "success_lo_pct",
    "success_hi_pct",
    "t_calc_mean_s",
    "t_calc_mean_lo",
    "t_calc_mean_hi",
    "t_calc_cv",
    "nfval_mean",
    "nfval_mean_lo",
    "nfval_mean_hi",
    "nfval_cv",
    "t_f_mean_s",
    "suitability_pct",
)

#: The Exp 4 (replanning) group labels, in the paper's order.


def _as_float_array(values: ArrayLike) -> np.ndarray:
    """Return ``values`` as a flat float64 array."""
    return np.asarray(values, dtype=float).ravel()


def _as_bool_array(values: ArrayLike) -> np.ndarray:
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
    x = _as_float_array(values)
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
    x = _as_float_array(values)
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
    s = _as_bool_array(success)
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
    tc = _as_float_array(t_calc)
    tf = _as_float_array(t_f)
    s = _as_bool_array(success)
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
    x = _as_float_array(values)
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
    x, y = _as_float_array(a), _as_float_array(b)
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


def _check_columns(runs: pd.DataFrame, extra: Sequence[str] = ()) -> None:
    """Raise ``KeyError`` naming any required column missing from ``runs``."""
    missing = [c for c in (*REQUIRED_COLUMNS, *extra) if c not in runs.columns]
    if missing:
        raise KeyError(f"runs is missing column(s): {', '.join(missing)}")


def summarise_group(
    runs: pd.DataFrame,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, float]:
    """Statistics of one group of runs (one Table 2/3 column).

    Parameters
    ----------
    runs : pandas.DataFrame
        The group's runs, with columns ``success`` (bool), ``t_calc`` [s],
        ``nfval`` and ``t_f`` [s]. May be empty.
    confidence : float, default 0.95
        Level of the Wilson (success rate) and bootstrap (means) intervals.
    n_resamples : int, default 2000
        Bootstrap resamples.
    seed : int, default 0
        Bootstrap seed.

    Returns
    -------
    dict of str to float
        Keys :data:`SUMMARY_COLUMNS`. ``n_runs``/``n_success`` are ints, the
        success rate and its Wilson bounds are percentages over all runs, and the
        remaining statistics are over successful runs only (NaN where undefined).
    """
    _check_columns(runs)
    success = _as_bool_array(runs["success"].to_numpy())
    n_runs = int(success.size)
    n_success = int(np.count_nonzero(success))
    ok = runs.loc[success]
    t_calc = _as_float_array(ok["t_calc"].to_numpy())
    nfval = _as_float_array(ok["nfval"].to_numpy())
    t_f = _as_float_array(ok["t_f"].to_numpy())

    s_lo, s_hi = wilson_interval(n_success, n_runs, confidence)
    tc_lo, tc_hi = bootstrap_mean_ci(t_calc, confidence, n_resamples, seed)
    nf_lo, nf_hi = bootstrap_mean_ci(nfval, confidence, n_resamples, seed)
    return {
        "n_runs": n_runs,
        "n_success": n_success,
        "success_rate_pct": success_rate_pct(success),
        "success_lo_pct": 100.0 * s_lo,
        "success_hi_pct": 100.0 * s_hi,
        "t_calc_mean_s": mean(t_calc),
        "t_calc_mean_lo": tc_lo,
        "t_calc_mean_hi": tc_hi,
        "t_calc_cv": coefficient_of_variation(t_calc),
        "nfval_mean": mean(nfval),
        "nfval_mean_lo": nf_lo,
        "nfval_mean_hi": nf_hi,
        "nfval_cv": coefficient_of_variation(nfval),
        "t_f_mean_s": mean(t_f),
        "suitability_pct": suitability_pct(
            runs["t_calc"].to_numpy(), runs["t_f"].to_numpy(), success
        ),
    }


def summarise(
    runs: pd.DataFrame,
    by: list[str],
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """Summarise runs per group, one row per group (Tables 2 and 3 layout).

    Parameters
    ----------
    runs : pandas.DataFrame
        One row per run with columns ``success`` (bool), ``t_calc`` [s],
        ``nfval`` (int), ``t_f`` [s] and the grouping columns ``by``.
    by : list of str
        Grouping columns (e.g. ``["experiment", "configuration"]``). Groups keep
        their order of first appearance (``sort=False``); missing keys form their
        own group. An empty list summarises all runs as one group.
    confidence : float, default 0.95
        Level of the Wilson and bootstrap intervals.
    n_resamples : int, default 2000
        Bootstrap resamples per group.
    seed : int, default 0
        Bootstrap seed (the same seed is used for every group).

    Returns
    -------
    pandas.DataFrame
        Columns ``by`` followed by :data:`SUMMARY_COLUMNS`, with a default
        RangeIndex. An empty ``runs`` gives an empty frame with these columns.
        The column names shared with the paper tables (``success_rate_pct``,
        ``t_calc_mean_s``, ``t_calc_cv``, ``nfval_mean``, ``nfval_cv``,
        ``t_f_mean_s``, ``suitability_pct``) match ``report.stores.paper``.

    Raises
    ------
    KeyError
        If a required or grouping column is missing.
    """
    by = list(by)
    _check_columns(runs, by)
    columns = [*by, *SUMMARY_COLUMNS]
    kwargs = {"confidence": confidence, "n_resamples": n_resamples, "seed": seed}
    if not by:
        row = summarise_group(runs, **kwargs)
        return pd.DataFrame([row], columns=columns)
    rows: list[dict[str, Any]] = []
    for key, group in runs.groupby(by, sort=False, dropna=False):
        keys = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(by, keys)), **summarise_group(group, **kwargs)})
    out = pd.DataFrame(rows, columns=columns)
    if not rows:
        out = out.astype({"n_runs": int, "n_success": int})
    return out
