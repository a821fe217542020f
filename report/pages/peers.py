"""The peers report: formulations x sizes x solvers of one mission, judged alike.

Reads the peers store only (logged data; COCO's rule). Every figure of a row is the dense
judge's (:func:`formulations.audit.judge_path` on 2000 points, in the record), never the
solver's own: *success* is a converged solve whose path is feasible at 1e-3 on the 2000
points; the *gap* of a run is its judged fuel against the best judged fuel any
formulation found (strictly dense-feasible) on that experiment, the *any-formulation
best*; the IDTO reference optimum (the quality layer's, packaged) is shown beside it.

Files: ``peers.csv`` (one row per experiment x formulation x size x solver), its
``.md`` / ``.tex``, ``best.csv`` (the any-formulation best per experiment, its row, start,
judged fuel and decision vector, with the judge's figures as its certificate),
``fig_pareto.png`` and ``index.html`` / ``report.md``.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from idto_study.report.atomic import NothingToReport, building, relocate
from idto_study.report.text.tables import TextTable
from idto_study.report.stats.intervals import bootstrap_mean_ci, wilson_interval
from idto_study.report.text.page import Figure, Page, Section, sibling_links
from idto_study.report.pages.provenance import report_provenance
from idto_study.report.text.sentences import sig3
from idto_study.report.text.writers import write_table
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.peers import FREE

__all__ = ["GAP_TARGETS", "build_peers_report", "peers_overview", "peers_table"]

#: Fuel gaps (fractions) for "which formulation gets there fastest".
GAP_TARGETS = (1e-2, 1e-3)
#: A fuel difference below this (relative) is within the judge's resolution. Measured on
#: Exp 3: the 2000-point trapezoid differs from an 8000-point one by 3e-7 (the best
#: B-spline) and 6e-8 (the IDTO reference), and from the IDTO's own 400-node figure by
#: 1.6e-6; 1e-5 keeps a margin over both.
RESOLUTION = 1e-5


def _frame(path: Path, skip_damaged: bool) -> tuple[pd.DataFrame, list[str], list[dict]]:
    with ResultStore(path, readonly=True) as store:
        store.skip_damaged = skip_damaged
        df = store.to_dataframe()
        envs = store.environment_history()
        damaged = list(getattr(store, "damaged", []))
    return df, damaged, envs


def _col(df: pd.DataFrame, name: str, default: Any = math.nan) -> pd.Series:
    return df[name] if name in df.columns else pd.Series(default, index=df.index)


def _prepare(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df["converged"] = _col(df, "converged", False).fillna(False).astype(bool)
    df["dense_ok"] = _col(df, "dense.feasible", False).fillna(False).astype(bool)
    df["dense_eng"] = _col(df, "dense.feasible_engineering", False).fillna(False).astype(bool)
    df["success"] = df["converged"] & df["dense_ok"]
    df["fuel"] = pd.to_numeric(_col(df, "dense.objective"), errors="coerce")
    df["viol"] = pd.to_numeric(_col(df, "dense.max_violation"), errors="coerce")
    best = df[df["success"]].groupby("experiment")["fuel"].min()
    df["best_fuel"] = df["experiment"].map(best)
    df["gap"] = (df["fuel"] - df["best_fuel"]) / df["best_fuel"]
    return df


def peers_overview(df: pd.DataFrame) -> pd.DataFrame:
    """What a ``run`` prints: per row, solves, successes and the median t_calc."""
    if df.empty:
        return pd.DataFrame()
    d = _prepare(df)
    g = d.groupby(["experiment", "row"], sort=False)
    return pd.DataFrame({"solves": g.size(), "successes": g["success"].sum(),
                         "median t_calc [s]": g["t_calc"].median()}).reset_index()


def peers_table(df: pd.DataFrame, reference: dict[str, float] | None = None,
                seed: int = 0) -> pd.DataFrame:
    """One row per experiment x row: success (Wilson 95 %), gaps, times, evaluations.

    Gaps are over the successful solves (a failed one has no judged fuel that counts).
    ``reference``: experiment -> the IDTO reference optimum's fuel, for its gap column.
    """
    d = _prepare(df)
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
        flown = _col(g, "dense_flown.feasible", math.nan)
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


def _text_table(t: pd.DataFrame) -> TextTable:
    header = ["Row", "Success [%] (95 % CI)", "Engineering 1e-2 [%]", "Median gap [%] (95 % CI)",
              "Best gap [%]", "t_f [s]", "t_calc median / p95 [s]", "nFval", "Max dense viol."]
    def ci(v: float, lo: float, hi: float) -> str:
        return "–" if not math.isfinite(v) else (
            f"{sig3(v)} ({sig3(lo)}–{sig3(hi)})" if math.isfinite(lo) else sig3(v))

    rows = [[f"{r['experiment']} {r['row']}",
             ci(r["success_pct"], r["success_lo_pct"], r["success_hi_pct"]),
             sig3(r["engineering_pct"]),
             ci(r["median_gap_pct"], r["gap_lo_pct"], r["gap_hi_pct"]),
             sig3(r["best_gap_pct"]), sig3(r["t_f_median_s"]),
             f"{sig3(r['t_calc_median_s'])} / {sig3(r['t_calc_p95_s'])}",
             sig3(r["nfval_median"]), sig3(r["max_dense_violation"])]
            for _, r in t.iterrows()]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption="Success: the solver converged and its path is feasible at 1e-3 "
                             "on 2000 points (the dense judge, the same for every row); "
                             "Engineering: the same at 1e-2. Gap: judged fuel against the best "
                             "any formulation found on the experiment, over the successful "
                             "solves (median with its bootstrap 95 % interval). nFval: model "
                             "evaluations (IDTO, Drake peers) or NLP function evaluations "
                             "(CasADi). Max dense viol.: the largest constraint violation on "
                             "the 2000 points over all solves (units of the constraint: m, N, "
                             "m/s, g). Rows: formulation/variant-size/solver, +pad: constraints "
                             "padded by their sample spacing.")


def _pareto(t: pd.DataFrame, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for exp, g in t.groupby("experiment", sort=False):
        fig, ax = plt.subplots(figsize=(8, 5))
        g = g[np.isfinite(g["median_gap_pct"]) & (g["success"] > 0)]
        forms = sorted(g["formulation"].unique())
        cmap = plt.get_cmap("tab10")
        for i, f in enumerate(forms):
            s = g[g["formulation"] == f]
            ax.scatter(s["t_calc_median_s"], np.maximum(s["median_gap_pct"], 1e-5),
                       s=20 + 80 * s["success_pct"] / 100, color=cmap(i), label=f, alpha=.85)
            for k, (_, r) in enumerate(s.iterrows()):
                ax.annotate(r["row"], (r["t_calc_median_s"], max(r["median_gap_pct"], 1e-5)),
                            fontsize=7, xytext=(4, 4 + 9 * (k % 3)), textcoords="offset points")
        front = g.sort_values("t_calc_median_s")
        best, pts = math.inf, []
        for _, r in front.iterrows():
            if r["median_gap_pct"] < best:
                best = r["median_gap_pct"]
                pts.append((r["t_calc_median_s"], max(best, 1e-5)))
        if pts:
            ax.step(*zip(*pts), where="post", color="#555", lw=1, ls="--", label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("median t_calc [s]")
        ax.set_ylabel("median fuel gap to the any-formulation best [%] (floored at 1e-5)")
        ax.set_title(f"{exp}: fuel gap against planning time (marker size: success rate)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        png = out / f"fig_pareto_{exp}.png"
        fig.savefig(png, dpi=130)
        fig.savefig(png.with_suffix(".pdf"))
        plt.close(fig)
        files += [png, png.with_suffix(".pdf")]
    return files


def _fastest(t: pd.DataFrame, exp: str, target: float) -> str:
    """The row with the least median t_calc whose median gap is within ``target`` and which
    succeeds on at least half of its starts."""
    g = t[(t["experiment"] == exp) & (t["success_pct"] >= 50)
          & (t["median_gap_pct"] <= 100 * target)]
    if g.empty:
        return f"no row reaches a median gap of {100 * target:g} % with half its starts"
    r = g.sort_values("t_calc_median_s").iloc[0]
    return (f"{r['row']} reaches a median gap of {100 * target:g} % fastest "
            f"({sig3(r['t_calc_median_s'])} s median, {sig3(r['success_pct'])} % success)")


def verdict(t: pd.DataFrame, d: pd.DataFrame) -> list[str]:
    """The answers: does the 7-variable curve cost fuel, how much, who gets there fastest."""
    lines = []
    for exp in [e for e in t["experiment"].unique() if not str(e).endswith(FREE)]:
        dd = d[(d["experiment"] == exp) & d["success"]]
        if dd.empty:
            lines.append(f"{exp}: no solve succeeded under the dense judge.")
            continue
        best = dd.loc[dd["fuel"].idxmin()]
        idto = dd[dd["formulation"].isin(["idto", "casadi-idto"])]
        if idto.empty:
            lines.append(f"{exp}: no 7-variable solve succeeded; the best is {best['row']}.")
            continue
        ib = float(idto["fuel"].min())
        cost = (ib - float(best["fuel"])) / float(best["fuel"])
        word = ("costs no fuel the judge can resolve" if cost <= RESOLUTION else
                f"costs {100 * cost:.3g} % fuel ({1e6 * (ib - best['fuel']):.3g} mg)")
        lines.append(
            f"{exp}: the best 7-variable design ({sig3(1e3 * ib)} g, judged on 2000 points) "
            f"against the best of any formulation ({best['row']}, start {int(best['start_index'])}: "
            f"{sig3(1e3 * float(best['fuel']))} g): the paper's curve {word} "
            f"(resolution {100 * RESOLUTION:g} %).")
        free = d[(d["experiment"] == f"{exp}{FREE}") & d["success"]]
        if len(free):
            lb = float(free["fuel"].min())
            lines.append(f"{exp}: without its spheres the least fuel found is {sig3(1e3 * lb)} g "
                         f"(the no-sphere relaxation, {len(free)} solves): the spheres cost "
                         f"{100 * (float(best['fuel']) - lb) / lb:.3g} % of fuel, against which "
                         f"the 7-variable curve's cost is {100 * cost:.3g} %.")
        lines += [f"{exp}: " + _fastest(t, exp, tau) + "." for tau in GAP_TARGETS]
    return lines


def build_peers_report(store_path: str | Path, out_dir: str | Path, *, study_name: str = "peers",
                       optima: Any = None, skip_damaged: bool = False,
                       force: bool = False, planned: int | None = None) -> dict[str, Any]:
    """Write the peers report from its store; returns the files written and counts.
    ``planned``: the solves the study plans; a store holding fewer says so first."""
    t0 = time.perf_counter()
    df, damaged, envs = _frame(Path(store_path), skip_damaged)
    if df.empty:
        raise NothingToReport(f"{store_path}: no solves stored: nothing to report; run the "
                              "peers study first")
    reference = {}
    if optima is not None:
        for o in optima.entries.values():
            if o.objective_name == "fuel" and o.n_nodes == 400:
                reference.setdefault(o.scenario, o.objective)
    d = _prepare(df)
    t = peers_table(df, reference)
    with building(out_dir, keep=[store_path], force=force) as tmp:
        files = write_table(t, [_text_table(t)], tmp, "peers", title="Peers: every row judged alike")
        best_rows = []
        for exp, g in d[d["success"]].groupby("experiment"):
            b = g.loc[g["fuel"].idxmin()]
            best_rows.append(dict(experiment=exp, row=b["row"], start_index=int(b["start_index"]),
                                  fuel_kg=float(b["fuel"]), t_f_s=float(b["t_f"]),
                                  dense_max_violation=float(b["viol"]),
                                  idto_reference_kg=reference.get(exp, math.nan),
                                  z=list(b["z"]) if isinstance(b.get("z"), list) else None))
        best = pd.DataFrame(best_rows)
        best.to_csv(tmp / "best.csv", index=False, float_format="%.17g")
        files.append(tmp / "best.csv")
        figs = _pareto(t, tmp)
        files += figs
        summary = verdict(t, d)
        if planned is not None and len(df) < planned:  # the answers rest on part of the study
            summary = [f"Partial store: {len(df)} of the study's {planned} solves are stored; "
                       "every row, figure and answer below covers only those (run the study "
                       "again to complete it)."] + summary
        page = Page("peers", f"Peers: {study_name}",
                    "The same mission (start and end states, aircraft, limits, spheres, fuel) "
                    "solved by the paper's 7-variable Bezier (IDTO), a B-spline with more "
                    "control points and Hermite-Simpson collocation, in Drake and in CasADi, "
                    "every path judged on 2000 points by the same constraints and fuel "
                    "integral.", summary,
                    [Section("Rows", tables=[_text_table(t)]),
                     Section("Fuel gap against planning time", role="figure",
                             figures=[Figure(p, "Each row's median fuel gap to the best any "
                                                "formulation found (over its successful "
                                                "solves), against its median t_calc; "
                                                "down-left is better; the dashed line is the "
                                                "Pareto front. A row with no successful solve "
                                                "has no gap and is not drawn (see the table).")
                                      for p in figs if p.suffix == ".png"]),
                     Section("Notes", role="notes", bullets=[
                         "Boundary conditions: IDTO pins position, velocity and zero jerk at "
                         "both ends (the paper's 7th-order curve, end accelerations free); the "
                         "B-spline and collocation pin position and velocity only.",
                         "Starts: IDTO and CasADi-IDTO rows from the study's Latin-hypercube "
                         "designs; the peers from their straight line (start 0) and seeded "
                         "perturbations of it.",
                         "A collocation is judged on its own interpolant; its controls flown "
                         "forward are judged too (flown_feasible_pct in peers.csv).",
                         "The IDTO reference optima (packaged, dense-feasible): "
                         + ", ".join(f"{k} {1e3 * v:.6g} g" for k, v in sorted(reference.items()))
                         + "."] + ([f"{len(damaged)} damaged records left out."] if damaged
                                   else []))],
                    sibling_links(tmp, [p.name for p in files]),
                    report_provenance(envs, df, t0, time_column="t_calc"))
        md, html = page.write(tmp)
        files += [md, html]
    files, md, html = relocate((files, md, html), tmp, out_dir)
    return dict(files=files, n_runs=len(df), damaged=damaged, markdown=md, html=html)
