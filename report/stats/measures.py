"""The measures of a group of runs for Tables 2 and 3 (docs/formulation.md, "Experiments and
metrics"): success rate, means and CVs over successful runs, suitability, each with its
interval (:mod:`report.stats.intervals`), one row per group."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from idto_study.report.stats.intervals import (
    bool_flags,
    bootstrap_mean_ci,
    coefficient_of_variation,
    float_values,
    mean,
    success_rate_pct,
    suitability_pct,
    wilson_interval,
)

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
    success = bool_flags(runs["success"].to_numpy())
    n_runs = int(success.size)
    n_success = int(np.count_nonzero(success))
    ok = runs.loc[success]
    t_calc = float_values(ok["t_calc"].to_numpy())
    nfval = float_values(ok["nfval"].to_numpy())
    t_f = float_values(ok["t_f"].to_numpy())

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
