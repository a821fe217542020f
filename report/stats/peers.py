"""The peers statistics (numbers only): every solve judged alike by the dense judge
(:func:`judged_solves`: success, judged fuel, the gap to the any-formulation best), one
row per experiment x formulation x size x solver (:func:`peers_table`), the best design per
experiment (:func:`best_designs`) and what a ``run`` prints (:func:`peers_overview`)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from idto_study.report.stats.intervals import bootstrap_mean_ci, wilson_interval

__all__ = ["GAP_TARGETS", "RESOLUTION", "column_or", "judged_solves", "peers_overview", "peers_table",
           "best_designs"]


#: Fuel gaps (fractions) for "which formulation gets there fastest".
GAP_TARGETS = (1e-2, 1e-3)


#: A fuel difference below this (relative) is within the judge's resolution. Measured on
#: Exp 3: the 2000-point trapezoid differs from an 8000-point one by 3e-7 (the best
#: B-spline) and 6e-8 (the IDTO reference), and from the IDTO's own 400-node figure by
#: 1.6e-6; 1e-5 keeps a margin over both.
RESOLUTION = 1e-5


def column_or(df: pd.DataFrame, name: str, default: Any = math.nan) -> pd.Series:
    return df[name] if name in df.columns else pd.Series(default, index=df.index)


def judged_solves(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df["converged"] = column_or(df, "converged", False).fillna(False).astype(bool)
    df["dense_ok"] = column_or(df, "dense.feasible", False).fillna(False).astype(bool)
    df["dense_eng"] = column_or(df, "dense.feasible_engineering", False).fillna(False).astype(bool)
    df["success"] = df["converged"] & df["dense_ok"]
    df["fuel"] = pd.to_numeric(column_or(df, "dense.objective"), errors="coerce")
    df["viol"] = pd.to_numeric(column_or(df, "dense.max_violation"), errors="coerce")
    best = df[df["success"]].groupby("experiment")["fuel"].min()
    df["best_fuel"] = df["experiment"].map(best)
    df["gap"] = (df["fuel"] - df["best_fuel"]) / df["best_fuel"]
    return df


def peers_overview(df: pd.DataFrame) -> pd.DataFrame:
    """What a ``run`` prints: per row, solves, successes and the median t_calc."""
    if df.empty:
        return pd.DataFrame()
    d = judged_solves(df)
    g = d.groupby(["experiment", "row"], sort=False)
    return pd.DataFrame({"solves": g.size(), "successes": g["success"].sum(),
                         "median t_calc [s]": g["t_calc"].median()}).reset_index()


def peers_table(df: pd.DataFrame, reference: dict[str, float] | None = None,
                seed: int = 0) -> pd.DataFrame:
    """One row per experiment x row: success (Wilson 95 %), gaps, times, evaluations.

    Gaps are over the successful solves (a failed one has no judged fuel that counts).
    ``reference``: experiment -> the IDTO reference optimum's fuel, for its gap column.
    """
    d = judged_solves(df)
    out = []
    for (exp, label), g in d.groupby(["experiment", "row"], sort=False):
        n, k = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        ok = g[g["success"]]
        gaps = ok["gap"].to_numpy(float)
        glo, ghi = bootstrap_mean_ci(gaps, 0.95, 2000, seed, statistic=np.median) \
            if len(gaps) >= 2 else (math.nan, math.nan)
        t = pd.to_numeric(g["t_calc"], errors="coerce").to_numpy(float)
        first = g.iloc[0]
        ref = (reference or {}).get(exp, math.nan)
        flown = column_or(g, "dense_flown.feasible", math.nan)
        out.append(dict(
            experiment=exp, row=label, formulation=first["formulation"], size=int(first["size"]),
            solver=first["solver"], variant=first.get("variant", "") or "",
            padding=first.get("padding", "none"), n=n, success=k,
            success_pct=100.0 * k / n, success_lo_pct=100.0 * lo, success_hi_pct=100.0 * hi,
            converged_pct=100.0 * g["converged"].mean(),
            engineering_pct=100.0 * (g["converged"] & g["dense_eng"]).mean(),
            flown_feasible_pct=(100.0 * flown.fillna(False).astype(bool).mean()
                                if flown.notna().any() else math.nan),
            median_gap_pct=100.0 * float(np.median(gaps)) if len(gaps) else math.nan,
            gap_lo_pct=100.0 * glo, gap_hi_pct=100.0 * ghi,
            best_gap_pct=100.0 * float(gaps.min()) if len(gaps) else math.nan,
            best_fuel_kg=float(ok["fuel"].min()) if len(ok) else math.nan,
            gap_to_idto_reference_pct=(100.0 * (float(ok["fuel"].min()) - ref) / ref
                                       if len(ok) and math.isfinite(ref) else math.nan),
            t_f_median_s=float(pd.to_numeric(ok["t_f"], errors="coerce").median())
            if len(ok) else math.nan,
            t_calc_median_s=float(np.nanmedian(t)) if len(t) else math.nan,
            t_calc_p95_s=float(np.nanpercentile(t, 95)) if len(t) else math.nan,
            nfval_median=float(pd.to_numeric(g["n_fval"], errors="coerce").median()),
            max_dense_violation=float(g["viol"].max()),
            median_dense_violation=float(g["viol"].median())))
    return pd.DataFrame(out)


def best_designs(d: pd.DataFrame, reference: dict[str, float]) -> pd.DataFrame:
    """The any-formulation best per experiment (of :func:`judged_solves`): its row, start,
    judged fuel, t_f, dense violation, the IDTO reference and its decision vector."""
    rows = []
    for exp, g in d[d["success"]].groupby("experiment"):
        b = g.loc[g["fuel"].idxmin()]
        rows.append(dict(experiment=exp, row=b["row"], start_index=int(b["start_index"]),
                         fuel_kg=float(b["fuel"]), t_f_s=float(b["t_f"]),
                         dense_max_violation=float(b["viol"]),
                         idto_reference_kg=reference.get(exp, math.nan),
                         z=list(b["z"]) if isinstance(b.get("z"), list) else None))
    return pd.DataFrame(rows)
