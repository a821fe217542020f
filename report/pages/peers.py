"""The peers page: formulations x sizes x solvers of one mission, judged alike.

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

import time
from pathlib import Path
from typing import Any

from idto_study.report.figures.peers import fig_pareto
from idto_study.report.pages.provenance import report_provenance
from idto_study.report.pages.publish import nothing_to_report, publish
from idto_study.report.stats.numbers import sig3
from idto_study.report.stats.peers import (
    best_designs,
    judged_solves,
    peers_table,
    refinement_table,
    target_table,
)
from idto_study.report.stores.read import read_solves
from idto_study.report.text.page import Figure, Page, Section, sibling_links
from idto_study.report.text.peers import peers_answers, peers_text_table, targets_text_table
from idto_study.report.text.tables import TextTable
from idto_study.report.text.writers import write_table

__all__ = ["build_peers_report"]


def _refinement_text(rt: Any) -> TextTable:
    header = ["Row", "Knots", "Steps at this mesh", "Solves ending here (successes)",
              "Median step time [s]", "Median dense viol. after the step"]
    rows = [[f"{r['experiment']} {r['row']}", str(int(r["knots"])), str(int(r["steps"])),
             f"{int(r['ended_here'])} ({int(r['ended_success'])})", sig3(r["median_step_s"]),
             sig3(r["median_violation"])] for _, r in rt.iterrows()]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption="The refined collocation: each solve starts at its row's knots "
                             "and doubles its intervals (K -> 2K - 1) while the dense judge "
                             "fails, up to the knots cap or the solve's budget.")


def build_peers_report(store_path: str | Path, out_dir: str | Path, *, study_name: str = "peers",
                       optima: Any = None, skip_damaged: bool = False,
                       force: bool = False, planned: int | None = None) -> dict[str, Any]:
    """Write the peers report from its store; returns the files written and counts.
    ``planned``: the solves the study plans; a store holding fewer says so first."""
    t0 = time.perf_counter()
    df, damaged, envs = read_solves(Path(store_path), skip_damaged)
    if df.empty:
        raise nothing_to_report(store_path, "solves", study_name)
    reference = {}
    if optima is not None:
        for o in optima.entries.values():
            if o.objective_name == "fuel" and o.n_nodes == 400:
                reference.setdefault(o.scenario, o.objective)
    d = judged_solves(df)
    t = peers_table(df, reference)
    tt = target_table(d)
    rt = refinement_table(d)

    def write(tmp: Path) -> dict[str, Any]:
        files = write_table(t, [peers_text_table(t)], tmp, "peers", title="Peers: every row judged alike")
        best = best_designs(d, reference)
        best.to_csv(tmp / "best.csv", index=False, float_format="%.17g")
        files.append(tmp / "best.csv")
        tt.to_csv(tmp / "targets.csv", index=False)
        files.append(tmp / "targets.csv")
        sections = [Section("Time to 1 % and 0.1 %", tables=[targets_text_table(tt)])]
        if not rt.empty:
            rt.to_csv(tmp / "refinement.csv", index=False)
            files.append(tmp / "refinement.csv")
            sections.append(Section("Mesh refinement", tables=[_refinement_text(rt)]))
        figs = fig_pareto(t, tmp)
        files += figs
        summary = peers_answers(t, d, tt)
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
                    [Section("Rows", tables=[peers_text_table(t)]), *sections,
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
                         "designs; the peers cold from their straight line (start 0) and seeded "
                         "perturbations of it; @warm rows from the real-time planner's plan "
                         "from the same design, converted to the row's variables, the plan's "
                         "time and the conversion's counted in t_calc; a replanning experiment "
                         "(Exp 4) every row from the source study's designs, converted.",
                         "Budget: one wall-clock limit per solve for every row (the study's "
                         "max_time; a refined collocation's steps share it); the same dense "
                         "judge at 1e-3 (success) and 1e-2 (engineering).",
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
        return dict(files=files, n_runs=len(df), damaged=damaged, markdown=md, html=html)

    return publish(out_dir, write, keep=[store_path], force=force)
