"""Tables 2 and 3 of Theron et al. (ICAS 2018) and the ablation summary: the statistics.

:func:`table2` and :func:`table3` give a **tidy long** DataFrame: one row per
(experiment or group) x configuration x metric with the columns ``ours``,
``lo``/``hi`` (95 % interval: Wilson for the rates, percentile bootstrap for
the means, NaN for CVs and relative differences), ``paper`` (the published
figure, NaN where the paper has none) and ``ratio`` (``paper / ours`` for the
cost metrics t_calc mu and nFval mu, i.e. the speed-up; NaN otherwise). This is
what the CSV writer saves, at full precision; :mod:`report.text.tables` lays it out as
text blocks "as in the paper" and :mod:`report.text.writers` writes those.

Statistics follow :mod:`report.stats.intervals` (successful runs only, except the
success rate; CV with ``ddof = 1``). Experiments or configurations without runs
are simply absent; a group without a successful run gives NaN cells, which the
text writers show as "–".
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from idto_study.formulations.quality import EXP4_GROUPS
from idto_study.report.stats.intervals import bootstrap_mean_ci, relative_difference_pct, wilson_interval
from idto_study.report.stats.measures import summarise_group
from idto_study.report.stats.quality import HEADLINE_TAU, tau_column
from idto_study.report.stores.paper import paper_table2, paper_table3
from idto_study.report.stores.runs import (
    REPLANNING_EXPERIMENT,
    baseline_runs,
    experiment_number,
    experiment_order,
    missing,
    order_configurations,
    paper_name,
    prepare_runs,
)

__all__ = [
    "TABLE2_METRICS",
    "TABLE3_METRICS",
    "QUALITY_METRICS",
    "RUN_RATE_METRICS",
    "MIN_INTERVAL_RUNS",
    "RATIO_METRICS",
    "LONG_COLUMNS",
    "REFERENCE_GROUP",
    "REFERENCE_EXPERIMENT",
    "REFERENCE_CONFIGURATION",
    "group_statistics",
    "table2_runs",
    "table2",
    "table3",
    "ablation_table",
]

#: Table 2 rows: (metric key, label). Keys match ``report.stores.paper`` columns.
TABLE2_METRICS: tuple[tuple[str, str], ...] = (
    ("success_rate_pct", "Success rate [%]"),
    ("t_calc_mean_s", "t_calc μ [s]"),
    ("t_calc_cv", "t_calc CV"),
    ("nfval_mean", "nFval μ"),
    ("nfval_cv", "nFval CV"),
    ("t_f_mean_s", "t_f μ [s]"),
    ("suitability_pct", "Suitability [%]"),
    ("gap_median_pct", "Gap to F*, median [%]"),
    ("within_1pct_pct", "Within 1 % of F* [%]"),
)

#: Table 3 rows, in the paper's order.
TABLE3_METRICS: tuple[tuple[str, str], ...] = (
    ("n_trajectories", "Number of trajectories"),
    ("success_rate_pct", "Success rate [%]"),
    ("t_calc_mean_s", "t_calc μ [s]"),
    ("t_calc_cv", "t_calc CV"),
    ("t_calc_rel_diff_pct", "Rel. diff. of t_calc μ to Exp 3 Hybrid [%]"),
    ("nfval_mean", "nFval μ"),
    ("nfval_cv", "nFval CV"),
    ("nfval_rel_diff_pct", "Rel. diff. of nFval μ to Exp 3 Hybrid [%]"),
    ("t_f_mean_s", "t_f μ [s]"),
    ("suitability_pct", "Suitability [%]"),
    ("gap_median_pct", "Gap to F*, median [%]"),
    ("within_1pct_pct", "Within 1 % of F* [%]"),
)

#: Solution-quality rows (beyond the paper: it has no figure for them).
QUALITY_METRICS: tuple[str, ...] = ("gap_median_pct", "within_1pct_pct")

#: Rates over all runs of a group (the others are over its successful runs).
RUN_RATE_METRICS: tuple[str, ...] = ("success_rate_pct", "within_1pct_pct")
#: Fewer runs than this: an interval is not printed (a 2-run bootstrap is just min and
#: max); the cell says how many runs there are instead.
MIN_INTERVAL_RUNS = 10

#: Metrics whose ``ratio`` column is filled (``paper / ours``).
RATIO_METRICS: tuple[str, ...] = ("t_calc_mean_s", "nfval_mean")

#: Columns of the long tables (Table 2 has ``experiment``, Table 3 ``group``).
LONG_COLUMNS: tuple[str, ...] = (
    "configuration", "paper_configuration", "metric", "label",
    "n_runs", "n_success", "ours", "lo", "hi", "paper", "ratio",
)

#: Name of the Exp 3 Hybrid reference "group" of Table 3 (as in ``paper_table3``).
REFERENCE_GROUP = "Exp3"
REFERENCE_EXPERIMENT = "exp3"
REFERENCE_CONFIGURATION = "paper-hybrid"

_NAN = math.nan


# --------------------------------------------------------------------------- statistics
def group_statistics(runs: pd.DataFrame, confidence: float = 0.95, n_resamples: int = 2000,
                     seed: int = 0) -> dict[str, float]:
    """:func:`report.stats.measures.summarise_group` plus the intervals of t_f mu and suitability.

    Returns
    -------
    dict
        The summary keys plus ``t_f_mean_lo``/``t_f_mean_hi`` (bootstrap) and
        ``suitability_lo_pct``/``suitability_hi_pct`` (Wilson over the successful runs).
    """
    stats = summarise_group(runs, confidence=confidence, n_resamples=n_resamples, seed=seed)
    ok = runs.loc[runs["success"].to_numpy(dtype=bool)]
    tf = ok["t_f"].to_numpy(dtype=float)
    stats["t_f_mean_lo"], stats["t_f_mean_hi"] = bootstrap_mean_ci(
        tf, confidence, n_resamples, seed)
    n_ok = len(ok)
    k = int(np.count_nonzero(ok["t_calc"].to_numpy(float) < tf))
    lo, hi = wilson_interval(k, n_ok, confidence)
    stats["suitability_lo_pct"], stats["suitability_hi_pct"] = 100.0 * lo, 100.0 * hi
    # Solution quality (stored by the runner): gap median over the successful runs,
    # "within 1 %" over all runs; NaN where the runs have no reference optimum.
    gaps = pd.to_numeric(ok.get("gap", pd.Series(dtype=float)), errors="coerce")
    gaps = gaps.to_numpy(float)
    gaps = gaps[np.isfinite(gaps)]
    stats["gap_median_pct"] = 100.0 * float(np.median(gaps)) if gaps.size else _NAN
    glo, ghi = bootstrap_mean_ci(gaps, confidence, n_resamples, seed, statistic=np.median)
    stats["gap_median_lo_pct"], stats["gap_median_hi_pct"] = 100.0 * glo, 100.0 * ghi
    col = tau_column(HEADLINE_TAU)
    known = runs[col].notna().to_numpy(bool) if col in runs.columns else np.zeros(len(runs), bool)
    if known.any() and known.all():
        k1 = int(runs[col].astype(bool).sum())
        stats["within_1pct_pct"] = 100.0 * k1 / len(runs)
        lo, hi = wilson_interval(k1, len(runs), confidence)
    else:
        stats["within_1pct_pct"], lo, hi = _NAN, _NAN, _NAN
    stats["within_1pct_lo_pct"], stats["within_1pct_hi_pct"] = 100.0 * lo, 100.0 * hi
    return stats


_INTERVALS: dict[str, tuple[str, str]] = {
    "success_rate_pct": ("success_lo_pct", "success_hi_pct"),
    "t_calc_mean_s": ("t_calc_mean_lo", "t_calc_mean_hi"),
    "nfval_mean": ("nfval_mean_lo", "nfval_mean_hi"),
    "t_f_mean_s": ("t_f_mean_lo", "t_f_mean_hi"),
    "suitability_pct": ("suitability_lo_pct", "suitability_hi_pct"),
    "gap_median_pct": ("gap_median_lo_pct", "gap_median_hi_pct"),
    "within_1pct_pct": ("within_1pct_lo_pct", "within_1pct_hi_pct"),
}


def _ratio(metric: str, ours: float, paper: float) -> float:
    if metric not in RATIO_METRICS:
        return _NAN
    if not (np.isfinite(ours) and np.isfinite(paper)) or ours == 0:
        return _NAN
    return float(paper) / float(ours)


def _metric_rows(keys: dict[str, Any], configuration: str, stats: dict[str, float],
                 metrics: Sequence[tuple[str, str]], paper: dict[str, float] | None,
                 extra: dict[str, float] | None = None) -> list[dict[str, Any]]:
    rows = []
    extra = extra or {}
    for metric, label in metrics:
        ours = float(extra[metric] if metric in extra else stats.get(metric, _NAN))
        lo_key, hi_key = _INTERVALS.get(metric, (None, None))
        lo = float(stats[lo_key]) if lo_key else _NAN
        hi = float(stats[hi_key]) if hi_key else _NAN
        pv = _NAN
        if paper is not None and metric in paper and not missing(paper[metric]):
            pv = float(paper[metric])
        rows.append({**keys, "configuration": configuration,
                     "paper_configuration": paper_name(configuration),
                     "metric": metric, "label": label,
                     "n_runs": int(stats["n_runs"]), "n_success": int(stats["n_success"]),
                     "ours": ours, "lo": lo, "hi": hi, "paper": pv,
                     "ratio": _ratio(metric, ours, pv)})
    return rows


def table2_runs(runs: pd.DataFrame, experiments: Sequence[str] | None = None) -> pd.DataFrame:
    """The baseline runs (no ablation) Table 2 and the quality ranking read: those of
    ``experiments``, or by default of every experiment but the replanning one (Table 3's
    ``exp4``), whatever their names."""
    df = baseline_runs(prepare_runs(runs))
    if experiments is None:
        return df[df["experiment"].notna() & (df["experiment"] != REPLANNING_EXPERIMENT)]
    return df[df["experiment"].isin(list(experiments))]


def table2(runs: pd.DataFrame, *, experiments: Sequence[str] | None = None,
           confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Table 2 (the paper's Exp 1-3, and any other experiment under its own name) in tidy
    long format, ours beside the paper's.

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs (raw or prepared); only baseline runs (no ablation) of ``experiments``
        are used.
    experiments : sequence of str, optional
        Experiments to tabulate (those without runs are omitted); default: every
        experiment but the replanning one (:func:`table2_runs`). Rows follow
        :func:`report.stores.runs.experiment_order` (study order, else sorted).
    confidence, n_resamples, seed
        Interval level and bootstrap settings (see :mod:`report.stats.intervals`).

    Returns
    -------
    pandas.DataFrame
        One row per experiment x configuration x metric (:data:`TABLE2_METRICS`)
        with columns ``experiment`` and :data:`LONG_COLUMNS`. ``paper`` is from
        :func:`report.stores.paper.paper_table2` for the paper's configurations on the paper's
        experiments (NaN elsewhere).
    """
    df = table2_runs(runs, experiments)
    paper = paper_table2()
    rows: list[dict[str, Any]] = []
    for exp in experiment_order(df):
        sub = df[df["experiment"] == exp]
        for cfg in order_configurations(sub["configuration"]):
            g = sub[sub["configuration"] == cfg]
            stats = group_statistics(g, confidence, n_resamples, seed)
            pname = paper_name(cfg)
            prow = None
            if pname is not None:
                hit = paper[(paper["experiment"] == experiment_number(exp))
                            & (paper["configuration"] == pname)]
                if len(hit):
                    prow = hit.iloc[0].to_dict()
            rows.extend(_metric_rows({"experiment": exp}, cfg, stats, TABLE2_METRICS, prow))
    return pd.DataFrame(rows, columns=["experiment", *LONG_COLUMNS])


def table3(runs: pd.DataFrame, *, confidence: float = 0.95,
           n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Table 3 (Exp 4, replanning) in tidy long format, ours beside the paper's.

    Groups Crash / Improved / Same per configuration of the ``exp4`` runs (the
    ``group`` the runner stored with each run; a run without one is not counted), then the
    reference ``group == "Exp3"``: the Exp 3 ``paper-hybrid`` runs. The relative
    differences are ``100 (mu - mu_ref) / mu_ref`` against that reference (NaN
    without it; 0 for the reference itself, as in the paper).

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs (raw or prepared); baseline runs only are used.
    confidence, n_resamples, seed
        Interval level and bootstrap settings.

    Returns
    -------
    pandas.DataFrame
        One row per group x configuration x metric (:data:`TABLE3_METRICS`) with
        columns ``group`` and :data:`LONG_COLUMNS`; ``n_trajectories`` is the number
        of runs in the group.
    """
    df = baseline_runs(prepare_runs(runs))
    exp4 = df[df["experiment"] == REPLANNING_EXPERIMENT]
    ref = df[(df["experiment"] == REFERENCE_EXPERIMENT)
             & (df["configuration"] == REFERENCE_CONFIGURATION)]
    kw = {"confidence": confidence, "n_resamples": n_resamples, "seed": seed}
    ref_stats = group_statistics(ref, **kw) if len(ref) else None
    ref_t = ref_stats["t_calc_mean_s"] if ref_stats else _NAN
    ref_n = ref_stats["nfval_mean"] if ref_stats else _NAN
    paper = paper_table3()

    def paper_row(group: str, cfg: str) -> dict[str, float] | None:
        pname = paper_name(cfg)
        if pname is None:
            return None
        hit = paper[(paper["group"] == group) & (paper["configuration"] == pname)]
        return hit.iloc[0].to_dict() if len(hit) else None

    rows: list[dict[str, Any]] = []
    groups = list(EXP4_GROUPS) + sorted(
        {g for g in exp4["group"].dropna().unique() if g not in EXP4_GROUPS})
    configs = order_configurations(exp4["configuration"])
    for group in groups:
        for cfg in configs:
            g = exp4[(exp4["group"] == group) & (exp4["configuration"] == cfg)]
            if not len(g) and paper_row(group, cfg) is None:
                continue  # an empty group is shown only where the paper has one to compare
            stats = group_statistics(g, **kw)
            extra = {
                "n_trajectories": float(len(g)),
                "t_calc_rel_diff_pct": relative_difference_pct(stats["t_calc_mean_s"], ref_t),
                "nfval_rel_diff_pct": relative_difference_pct(stats["nfval_mean"], ref_n),
            }
            rows.extend(_metric_rows({"group": group}, cfg, stats, TABLE3_METRICS,
                                     paper_row(group, cfg), extra))
    if ref_stats is not None:
        extra = {"n_trajectories": float(len(ref)),
                 "t_calc_rel_diff_pct": 0.0 if np.isfinite(ref_t) else _NAN,
                 "nfval_rel_diff_pct": 0.0 if np.isfinite(ref_n) else _NAN}
        rows.extend(_metric_rows({"group": REFERENCE_GROUP}, REFERENCE_CONFIGURATION,
                                 ref_stats, TABLE3_METRICS,
                                 paper_row(REFERENCE_GROUP, REFERENCE_CONFIGURATION), extra))
    return pd.DataFrame(rows, columns=["group", *LONG_COLUMNS])


def ablation_table(runs: pd.DataFrame, *, confidence: float = 0.95, n_resamples: int = 2000,
                   seed: int = 0) -> pd.DataFrame:
    """Summary of the ablation runs, one row per experiment x configuration x ablation point.

    Returns
    -------
    pandas.DataFrame
        Columns ``experiment``, ``configuration``, ``ablation`` and the statistics of
        :func:`group_statistics` (empty when there are no ablation runs).
    """
    df = prepare_runs(runs)
    df = df[df["ablation"] != ""]
    rows = []
    for exp in experiment_order(df):
        sub = df[df["experiment"] == exp]
        for cfg in order_configurations(sub["configuration"]):
            g = sub[sub["configuration"] == cfg]
            for point in sorted(g["ablation"].unique()):
                stats = group_statistics(g[g["ablation"] == point], confidence,
                                         n_resamples, seed)
                rows.append({"experiment": exp, "configuration": cfg, "ablation": point,
                             **stats})
    cols = ["experiment", "configuration", "ablation", "n_runs", "n_success",
            "success_rate_pct", "t_calc_mean_s", "t_calc_cv", "nfval_mean", "nfval_cv",
            "t_f_mean_s", "suitability_pct"]
    out = pd.DataFrame(rows)
    if out.empty:
        return pd.DataFrame(columns=cols)
    return out[cols + [c for c in out.columns if c not in cols]]

