"""Solution-quality measures from logged run data only (as COCO's post-processing).

Every function reads the columns the runner stored (and :func:`refresh_quality` the
reference optima file, as COCO's post-processing reads f_opt): ``gap``, ``reference_objective``,
``quality.tau_*`` and the anytime trace ``trace.nfval`` / ``trace.time`` /
``trace.objective`` (best feasible objective at each improvement). Nothing here
evaluates the model or reads the optima file.

* time- and evaluations-to-target: the first trace entry within tau of F*
  (inf if never; a run without a trace never reaches a target);
* data profiles (Moré & Wild 2009): share of runs solved to tau within a budget of
  k simplex gradients (k (n + 1) evaluations, n = 7) or of t seconds; every run counts,
  so a curve tops out at the success-at-tau rate;
* performance profiles (Dolan & Moré 2002) of time-to-target over (experiment, start)
  pairs shared by the configurations compared.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from idto_study.report.stats.hypotheses import tied_ranks
from idto_study.report.stats.intervals import bootstrap_mean_ci, wilson_interval

__all__ = ["N_DESIGN", "TAUS", "HEADLINE_TAU", "tau_column", "has_quality", "to_target",

           "add_targets", "gap_curve", "data_profile", "performance_profile",
           "quality_ranking"]

N_DESIGN = 7
TAUS: tuple[float, ...] = (1e-1, 1e-2, 1e-3)
HEADLINE_TAU = 1e-2


def tau_column(tau: float) -> str:
    """The record column of success at ``tau`` (written by the runner)."""
    return f"quality.tau_{tau:.0e}"


def has_quality(runs: pd.DataFrame) -> bool:
    """Whether any run has a finite gap (i.e. the runner knew a reference optimum)."""
    return "gap" in runs.columns and bool(np.isfinite(
        pd.to_numeric(runs["gap"], errors="coerce").to_numpy(float)).any())


def _trace(row: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    get = row.get if hasattr(row, "get") else (lambda k, d=None: getattr(row, k, d))
    n, t, f = get("trace.nfval", None), get("trace.time", None), get("trace.objective", None)
    if not isinstance(f, (list, tuple, np.ndarray)) or len(f) == 0:
        return None
    return (np.asarray(n, float), np.asarray(t, float), np.asarray(f, float))


def to_target(trace: tuple[np.ndarray, np.ndarray, np.ndarray] | None, reference: float,
              tau: float) -> tuple[float, float]:
    """(seconds, evaluations) until the trace first reaches gap <= tau (inf, inf if never)."""
    if trace is None or not math.isfinite(reference) or reference == 0.0:
        return (math.inf, math.inf)
    n, t, f = trace
    hit = np.flatnonzero((f - reference) / abs(reference) <= tau)
    if not hit.size:
        return (math.inf, math.inf)
    i = int(hit[0])
    return (float(t[i]), float(n[i]))


def add_targets(runs: pd.DataFrame, taus: Sequence[float] = TAUS) -> pd.DataFrame:
    """A copy with ``ttt_<tau>`` (seconds) and ``ett_<tau>`` (evaluations) per tau.

    A run counts as reaching a target only if its returned design is feasible too
    (the record's ``success``): the anytime trace holds feasible points only, but a
    run whose solver later failed is not credited with them.
    """
    df = runs.copy()
    ref = pd.to_numeric(df.get("reference_objective", pd.Series(np.nan, index=df.index)),
                        errors="coerce").to_numpy(float)
    ok = df["success"].to_numpy(bool) if "success" in df.columns else np.zeros(len(df), bool)
    traces = [_trace(r) if ok[i] else None for i, (_, r) in enumerate(df.iterrows())]
    for tau in taus:
        tt, et = [], []
        for i, tr in enumerate(traces):
            s, e = to_target(tr, ref[i], tau)  # no trace (or a failed run): inf
            tt.append(s)
            et.append(e)
        df[f"ttt_{tau:.0e}"] = tt
        df[f"ett_{tau:.0e}"] = et
    return df


def gap_curve(runs: pd.DataFrame, grid: np.ndarray) -> np.ndarray:
    """Best-feasible gap of every run at each time of ``grid`` (inf before the first
    feasible point); shape (runs, len(grid))."""
    ref = pd.to_numeric(runs.get("reference_objective"), errors="coerce").to_numpy(float)
    out = np.full((len(runs), grid.size), np.inf)
    for i, (_, r) in enumerate(runs.iterrows()):
        tr = _trace(r)
        if tr is None or not math.isfinite(ref[i]) or ref[i] == 0.0:
            continue
        _, t, f = tr
        idx = np.searchsorted(t, grid, side="right") - 1
        have = idx >= 0
        out[i, have] = (f[idx[have]] - ref[i]) / abs(ref[i])
    return out


def data_profile(runs: pd.DataFrame, tau: float, by: str, grid: np.ndarray) -> np.ndarray:
    """Share of ``runs`` solved to ``tau`` within each budget of ``grid``.

    ``by = "nfval"`` measures budgets in simplex gradients (evaluations / (n + 1));
    ``by = "time"`` in seconds. Expects :func:`add_targets` columns.
    """
    col = f"ett_{tau:.0e}" if by == "nfval" else f"ttt_{tau:.0e}"
    v = runs[col].to_numpy(float)
    if by == "nfval":
        v = v / (N_DESIGN + 1)
    if not v.size:
        return np.zeros(grid.size)
    return (v[:, None] <= grid[None, :]).mean(axis=0)


def performance_profile(runs: pd.DataFrame, tau: float, configurations: Sequence[str],
                        alphas: np.ndarray) -> dict[str, np.ndarray]:
    """Dolan-Moré profile of time-to-``tau``: per configuration, the share of
    (experiment, start) pairs it solves within alpha times the fastest configuration's
    time on that pair. Pairs no configuration solves count as unsolved for all.
    """
    col = f"ttt_{tau:.0e}"
    piv = runs.pivot_table(index=["experiment", "start_index"], columns="configuration",
                           values=col, aggfunc="first")
    piv = piv[[c for c in configurations if c in piv.columns]].dropna()
    if piv.empty:
        return {c: np.zeros(alphas.size) for c in configurations}
    best = piv.min(axis=1).to_numpy(float)
    out = {}
    for c in piv.columns:
        with np.errstate(invalid="ignore", divide="ignore"):  # inf / inf: nobody solved
            ratio = piv[c].to_numpy(float) / best
        ratio[~np.isfinite(ratio)] = np.inf
        out[c] = (ratio[:, None] <= alphas[None, :]).mean(axis=0)
    return out


def _dense_pct(g: pd.DataFrame, column: str) -> float:
    """Percent of the runs whose recorded dense judge passes (NaN if any run lacks one)."""
    if column not in g or g[column].isna().any() or not len(g):
        return math.nan
    return 100.0 * float(g[column].astype(bool).mean())


def quality_ranking(runs: pd.DataFrame, *, tau: float = HEADLINE_TAU, confidence: float = 0.95,
                    n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Configurations ranked by time-to-quality over the given runs (one row each).

    Columns: runs, feasible rate (the formulation's judge, at the nodes), dense-feasible
    rates (the record's ``dense`` judge on 2000 points of the path, at zeta_C and at the
    engineering 1e-2; NaN where the runs were not judged so), within-tau rate with Wilson
    interval, gap median over
    feasible runs with BCa interval, median t_calc of feasible runs, median time-to-tau
    over *all* runs (inf when fewer than half reach it) and its 75th percentile; ranked
    by median time-to-tau, then by within-tau rate. ``rank`` counts the configurations whose
    median's 95 % interval (``ttt_lo_s``, ``ttt_hi_s``) lies wholly below one's own
    (:func:`report.text.sentences.tied_ranks`); the rows are in rank order.
    """
    df = runs if f"ttt_{tau:.0e}" in runs.columns else add_targets(runs, (tau,))
    rows = []
    for cfg, g in df.groupby("configuration", sort=False):
        n = len(g)
        ok = g["success"].to_numpy(bool)
        q = (g[tau_column(tau)].fillna(False).to_numpy(bool) if tau_column(tau) in g
             else np.zeros(n, bool))
        lo, hi = wilson_interval(int(q.sum()), n, confidence)
        gaps = pd.to_numeric(g["gap"], errors="coerce").to_numpy(float)[ok]
        gaps = gaps[np.isfinite(gaps)]
        glo, ghi = bootstrap_mean_ci(gaps, confidence, n_resamples, seed, statistic=np.median)
        ttt = g[f"ttt_{tau:.0e}"].to_numpy(float)
        # Distribution-free interval of the median (order statistics): it holds infinite
        # times (runs that never get there), which a bootstrap interval cannot.
        ttt_lo = ttt_hi = math.nan
        if n and np.isinf(ttt).all():  # none got there: a point at infinity, no tie
            ttt_lo = ttt_hi = math.inf
        elif n >= 2:
            ci = stats.quantile_test(ttt, q=0.0, p=0.5).confidence_interval(confidence)
            ttt_lo, ttt_hi = float(ci.low), float(ci.high)
        rows.append(dict(
            configuration=cfg, n_runs=n, feasible_pct=100.0 * ok.mean() if n else math.nan,
            dense_feasible_pct=_dense_pct(g, "dense.feasible"),
            dense_engineering_pct=_dense_pct(g, "dense.feasible_engineering"),
            within_pct=100.0 * q.mean() if n else math.nan, within_lo_pct=100.0 * lo,
            within_hi_pct=100.0 * hi,
            gap_median_pct=100.0 * float(np.median(gaps)) if gaps.size else math.nan,
            gap_lo_pct=100.0 * glo, gap_hi_pct=100.0 * ghi,
            t_calc_median_s=float(np.median(g["t_calc"].to_numpy(float)[ok])) if ok.any()
            else math.nan,
            ttt_median_s=float(np.quantile(ttt, 0.5, method="inverted_cdf")) if n else math.nan,
            ttt_lo_s=ttt_lo, ttt_hi_s=ttt_hi,
            ttt_p75_s=float(np.quantile(ttt, 0.75, method="inverted_cdf")) if n else math.nan))
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    out = out.sort_values(["ttt_median_s", "within_pct"], ascending=[True, False],
                          kind="stable").reset_index(drop=True)
    ranks = tied_ranks({c: (m, lo, hi) for c, m, lo, hi in zip(
        out["configuration"], out["ttt_median_s"], out["ttt_lo_s"], out["ttt_hi_s"])},
        lower_is_better=True)
    out.insert(0, "rank", out["configuration"].map(ranks).astype(int))
    return out.sort_values(["rank", "ttt_median_s", "within_pct"], ascending=[True, True, False],
                           kind="stable").reset_index(drop=True)
