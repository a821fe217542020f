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

__all__ = ["GAP_TARGETS", "IDTO_FORMULATIONS", "RESOLUTION", "best_designs", "column_or",
           "judged_solves", "lead_ratio", "peers_overview", "peers_table", "refinement_table",
           "target_table", "time_to_target"]

#: The formulations of the paper's 7-variable design (the others are its peers).
IDTO_FORMULATIONS = ("idto", "casadi-idto")
#: Bootstrap resamples of the target table's intervals.
RESAMPLES = 2000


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
            dense_feasible_pct=100.0 * g["dense_ok"].mean(),  # the path holds, converged or not
            knots_median=(float(pd.to_numeric(g["knots"], errors="coerce").median())
                          if "knots" in g.columns else math.nan),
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


def time_to_target(g: pd.DataFrame, target: float) -> np.ndarray:
    """Each solve's t_calc if it succeeded within ``target`` (a fraction) of the
    any-formulation best, else infinity: a miss never reaches the target."""
    hit = g["success"].to_numpy(bool) & (g["gap"].to_numpy(float) <= target)
    return np.where(hit, pd.to_numeric(g["t_calc"], errors="coerce").to_numpy(float), np.inf)


def _median_ci(x: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """Percentile bootstrap interval of the median of ``x``, which may hold infinities
    (misses): quantiles by the inverted CDF, never interpolated between inf and a time
    (which is why this is not :func:`scipy.stats.bootstrap`, whose percentiles are)."""
    med = np.median(x[rng.integers(0, len(x), (RESAMPLES, len(x)))], axis=1)
    return tuple(float(np.quantile(med, q, method="inverted_cdf")) for q in (0.025, 0.975))


def target_table(d: pd.DataFrame, targets: tuple[float, ...] = GAP_TARGETS,
                 seed: int = 0) -> pd.DataFrame:
    """Per experiment x row x target: how many starts reach the target (Wilson 95 %) and
    the median time to it over all starts (a miss counts as never: the median is finite
    only when at least half the starts reach it) with its bootstrap 95 % interval."""
    out = []
    for (exp, label), g in d.groupby(["experiment", "row"], sort=False):
        first = g.iloc[0]
        for target in targets:
            x = time_to_target(g, target)
            k = int(np.isfinite(x).sum())
            lo, hi = wilson_interval(k, len(x))
            tlo, thi = _median_ci(x, np.random.default_rng(seed))
            out.append(dict(experiment=exp, row=label, formulation=first["formulation"],
                            start=first.get("row", "").endswith("@warm") and "warm" or "cold",
                            target_pct=100 * target, n=len(x), reached=k,
                            reached_pct=100.0 * k / len(x), reached_lo_pct=100 * lo,
                            reached_hi_pct=100 * hi, median_time_s=float(np.median(x)),
                            time_lo_s=tlo, time_hi_s=thi))
    return pd.DataFrame(out)


def lead_ratio(d: pd.DataFrame, exp: str, fast: str, other: str, target: float,
               seed: int = 0) -> tuple[float, float, float]:
    """Median time to ``target`` of row ``fast`` over that of row ``other`` on ``exp``,
    with the percentile bootstrap 95 % interval (each row resampled on its own)."""
    a = time_to_target(d[(d["experiment"] == exp) & (d["row"] == fast)], target)
    b = time_to_target(d[(d["experiment"] == exp) & (d["row"] == other)], target)
    rng = np.random.default_rng(seed)
    ma = np.median(a[rng.integers(0, len(a), (RESAMPLES, len(a)))], axis=1)
    mb = np.median(b[rng.integers(0, len(b), (RESAMPLES, len(b)))], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = ma / mb
    r = np.where(np.isnan(r), np.inf, r)  # inf / inf: neither reached it in that resample
    return (float(np.median(a) / np.median(b)),
            *(float(np.quantile(r, q, method="inverted_cdf")) for q in (0.025, 0.975)))


def refinement_table(d: pd.DataFrame) -> pd.DataFrame:
    """Per experiment x refined-collocation row: the knots its solves ended at (how many
    at each), their success, and the median wall time of a step at each mesh."""
    if "steps" not in d.columns:
        return pd.DataFrame()
    out = []
    for (exp, label), g in d[d["steps"].apply(lambda s: isinstance(s, list))].groupby(
            ["experiment", "row"], sort=False):
        steps = [st for ss in g["steps"] for st in ss]
        for knots in sorted({st["knots"] for st in steps}):
            at = [st for st in steps if st["knots"] == knots]
            ended = g[g["knots"] == knots] if "knots" in g.columns else g.iloc[:0]
            out.append(dict(experiment=exp, row=label, knots=int(knots), steps=len(at),
                            ended_here=len(ended), ended_success=int(ended["success"].sum()),
                            median_step_s=float(np.median([st["t_calc"] for st in at])),
                            median_violation=float(np.median([st["max_violation"] for st in at]))))
    return pd.DataFrame(out)
