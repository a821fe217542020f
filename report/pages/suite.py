"""The suite page: does each conclusion hold beyond the paper's three scenarios?

Reads the suite's store and its peer row's store only (logged data; COCO's rule), plus
the scenarios and best-known optima the study names (its inputs). Files:

- ``generality.csv`` (and ``.md`` / ``.tex``): per claim, its verdict on Exp 1-3, the
  generated scenarios where it holds, the share and its Wilson 95 % interval, and the
  verdict by the rule of :mod:`report.stats.generality`;
- ``claims_by_scenario.csv``: every claim on every scenario (True / False / empty: n/a);
- ``scenarios.csv``: each scenario's features, best known, and how many runs found a
  better design than it (the certificate's own check);
- ``rates.csv``: each configuration's share of (scenario, start) pairs within 1 %,
  on Exp 1-3 and on the generated scenarios, with Wilson intervals;
- ``fig_ecdf`` (runtime distribution and data profile), ``fig_features``,
  ``fig_scenarios`` (PNG and PDF); ``readme.md``: the README's paragraph;
- ``index.html`` / ``report.md``.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.quality import IMPROVEMENT_TOL
from idto_study.formulations.scenario_suite import features
from idto_study.report.figures.suite import fig_ecdf, fig_features, fig_scenarios
from idto_study.report.pages.provenance import report_provenance
from idto_study.report.pages.publish import nothing_to_report, publish
from idto_study.report.stats.generality import (
    CLAIMS,
    SuiteData,
    generality_table,
    hits,
    scenario_table,
)
from idto_study.report.stats.intervals import wilson_interval
from idto_study.report.stats.peers import judged_solves
from idto_study.report.stores.read import load_runs, read_solves
from idto_study.report.text.page import Figure, Page, Section, sibling_links
from idto_study.report.text.tables import TextTable
from idto_study.report.text.writers import write_table

__all__ = ["build_suite_report", "readme_paragraph"]


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f}"


def _generality_text(g: pd.DataFrame) -> TextTable:
    rows = [[r.claim, r.source, r.held_exp123, f"{r.scenarios_holding} of {r.scenarios_judged}",
             f"{_pct(r.share)} [{_pct(r.ci_low)}, {_pct(r.ci_high)}]", r.verdict]
            for r in g.itertuples()]
    return TextTable("Does each claim generalise?",
                     ["claim", "source", "Exp 1-3", "generated scenarios", "share % [95 % CI]",
                      "verdict"], rows,
                     caption="Each claim's rule on each scenario (report/stats/generality.py); "
                             "the share over the generated scenarios with its Wilson interval; "
                             "generalises when the interval's lower end is at least 80 %.")


def _rates(runs: pd.DataFrame, peers: pd.DataFrame, paper: tuple[str, ...],
           generated: tuple[str, ...], best: dict[str, float], peer_label: str
           ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run-level hits of every configuration (and the peer) on the base scenarios: the
    ECDF's pairs and the rates table."""
    base = runs[runs["experiment"].isin(paper + generated)].copy()
    base["hit"] = hits(base)
    base["label"] = base["configuration"]
    pairs = [base[["experiment", "label", "hit", "t_calc", "nfval"]]]
    if len(peers):
        p = peers[peers["experiment"].isin(paper + generated)].copy()
        ref = p["experiment"].map(best)
        p["hit"] = p["success"] & ((p["fuel"] - ref) / ref <= 0.01)
        p["label"] = peer_label
        p["nfval"] = pd.to_numeric(p.get("n_fval"), errors="coerce")
        pairs.append(p[["experiment", "label", "hit", "t_calc", "nfval"]])
    allp = pd.concat(pairs, ignore_index=True)
    allp["hit"] = allp["hit"].fillna(False).astype(bool)
    rows = []
    for label, g in allp.groupby("label", sort=False):
        row: dict[str, Any] = dict(configuration=label)
        for part, names in (("exp123", paper), ("generated", generated)):
            h = g[g["experiment"].isin(names)]["hit"]
            k, n = int(h.sum()), len(h)
            lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
            row.update({f"{part}_hits": k, f"{part}_pairs": n,
                        f"{part}_share": k / n if n else math.nan,
                        f"{part}_ci_low": lo, f"{part}_ci_high": hi})
        row["median_t_calc_s"] = float(pd.to_numeric(g["t_calc"], errors="coerce").median())
        rows.append(row)
    return allp, pd.DataFrame(rows)


def _rates_text(r: pd.DataFrame) -> TextTable:
    def cell(row: Any, part: str) -> str:
        return (f"{getattr(row, part + '_hits')}/{getattr(row, part + '_pairs')}: "
                f"{_pct(getattr(row, part + '_share'))} [{_pct(getattr(row, part + '_ci_low'))}, "
                f"{_pct(getattr(row, part + '_ci_high'))}]")
    return TextTable("Within 1 % of the best known, over (scenario, start) pairs",
                     ["configuration", "Exp 1-3 %", "generated scenarios %", "median t_calc [s]"],
                     [[r.configuration, cell(r, "exp123"), cell(r, "generated"),
                       f"{r.median_t_calc_s:.3g}"] for r in r.itertuples()])


def readme_paragraph(g: pd.DataFrame, n_generated: int, starts: int, seed: int) -> str:
    """The README's "Beyond the paper's scenarios" paragraph, from ``generality.csv``."""
    def names(verdict: str) -> str:
        sel = g[g["verdict"] == verdict]
        return ", ".join(f"{r.claim} ({r.scenarios_holding}/{r.scenarios_judged})"
                         for r in sel.itertuples()) or "none"
    return (f"{n_generated} seeded scenarios (seed {seed}, chosen once; no preset tuned on "
            f"them) plus Exp 1-3, {starts} starts each, every conclusion judged scenario by "
            f"scenario (`report/reference/suite/generality.csv`, Wilson 95 % intervals, "
            f"general when the lower end is >= 80 %). Generalises: {names('generalises')}. "
            f"Does not: {names('does not generalise')}. Undecided: {names('undecided')}.")


def build_suite_report(store_path: str | Path, peers_path: str | Path | None,
                       out_dir: str | Path, *, study: Any, optima: Any,
                       skip_damaged: bool = False, force: bool = False) -> dict[str, Any]:
    """Write the suite page (module doc) from the suite's stores."""
    t0 = time.perf_counter()
    suite = study.suite
    runs, _env = load_runs(store_path, study.name, optima, skip_damaged=skip_damaged,
                           experiments=[e.name for e in study.experiments])
    if runs.empty:
        raise nothing_to_report(store_path, "runs", study.name)
    peers = pd.DataFrame()
    if peers_path is not None and Path(peers_path).exists():
        peers = judged_solves(read_solves(peers_path, skip_damaged)[0])
    pf = study.problem_file
    paper = tuple(e.name for e in study.experiments
                  if e.starts_from is None and e.scenario not in suite.base)
    generated = tuple(n for n in suite.base)
    twins = {e.starts_from[0]: e.name for e in study.experiments if e.starts_from}
    problems = {e.scenario: study.problem(e.scenario) for e in study.experiments}
    best_opt = {s: optima.get(p) for s, p in problems.items()}
    best = {s: o.objective for s, o in best_opt.items() if o is not None}
    data = SuiteData(runs, peers, paper, generated, twins,
                     {e.name: best[e.scenario] for e in study.experiments if e.scenario in best})
    table = scenario_table(data)
    g = generality_table(table)
    peer_label = str(peers["row"].iloc[0]) if len(peers) else "peer"
    pairs, rates = _rates(runs, peers, paper, generated, data.best, peer_label)
    margin = pf.limits.sphere_margin
    feats = pd.DataFrame([dict(scenario=n, **vars(features(pf.scenarios[n], pf.boundary, margin)))
                          for n in dict.fromkeys(e.scenario for e in study.experiments)])
    gap = pd.to_numeric(runs["gap"], errors="coerce")
    better = runs[hits(runs) & (gap < -IMPROVEMENT_TOL)]  # below the certified best known
    scen_rows = []
    for e in study.experiments:
        o = best_opt.get(e.scenario)
        mine = runs[runs["experiment"] == e.name]
        scen_rows.append(dict(experiment=e.name, scenario=e.scenario, replan=e.starts_from is not None,
                              best_known_g=1e3 * o.objective if o else math.nan,
                              best_t_f_s=o.t_f if o else math.nan,
                              certified=bool(o.certified) if o else False, runs=len(mine),
                              runs_better_than_best=int((better["experiment"] == e.name).sum())))
    scen = pd.DataFrame(scen_rows).merge(feats, on="scenario", how="left")
    failing = [c.name for c in CLAIMS if (table.loc[~table["paper"], c.name] == False).any()]  # noqa: E712
    panels = []
    for n in (*paper, *generated):
        twin_exp = twins.get(n)
        twin_scen = next((e.scenario for e in study.experiments if e.name == twin_exp), None)
        o = best_opt.get(n)
        path = None if o is None else TrajectoryModel(problems[n]).trajectory(np.asarray(o.design)).r
        scen_obj = pf.scenarios[twin_scen] if twin_scen else pf.scenarios[n]
        f = feats[feats["scenario"] == n].iloc[0]
        caption = (f"{f.spheres} sph, turn {f.turn_deg:.0f}°, "
                   f"{'blocked' if f.blocked else 'clear'}"
                   + (f", {1e3 * o.objective:.2f} g" if o else ""))
        panels.append((f"{n} (twin)" if twin_scen else n, scen_obj, path, caption))
    n_better = int(scen["runs_better_than_best"].sum())

    def write(tmp: Path) -> dict[str, Any]:
        gt = _generality_text(g)
        files = write_table(g, [gt], tmp, "generality", title="Generality of the claims")
        rt = _rates_text(rates)
        files += write_table(rates, [rt], tmp, "rates", title="Within 1 % over the suite")
        table.to_csv(tmp / "claims_by_scenario.csv", index=False)
        scen.to_csv(tmp / "scenarios.csv", index=False, float_format="%.10g")
        files += [tmp / "claims_by_scenario.csv", tmp / "scenarios.csv"]
        figs = {"ecdf": fig_ecdf(pairs, tmp), "features": fig_features(table, feats, failing, tmp),
                "scenarios": fig_scenarios(panels, tmp)}
        for v in figs.values():
            files += v
        para = readme_paragraph(g, len(generated), study.starts, suite.seed)
        (tmp / "readme.md").write_text(para + "\n", encoding="utf-8")
        files.append(tmp / "readme.md")
        summary = [para,
                   f"Best known: every scenario's is certified dense-feasible on 2000 points; "
                   f"{n_better} of {len(runs)} runs found a better design (by more than "
                   f"{IMPROVEMENT_TOL:g} relative).",
                   f"Drawn: {suite.draws} scenarios, {len(suite.rejected)} rejected (no "
                   f"certified dense-feasible design for the scenario or its twin)."]
        png = {k: [p for p in v if p.suffix == ".png"] for k, v in figs.items()}
        page = Page("suite", f"Suite: {study.name}",
                    "Every conclusion of the paper and every headline of ours, judged "
                    "scenario by scenario on seeded scenarios drawn around the paper's "
                    "(formulations/scenario_suite.py, docs/formulation.md) as on its Exp 1-3.",
                    summary,
                    [Section("Claims", tables=[gt]), Section("Rates", tables=[rt]),
                     Section("Runtime distributions", role="figure", figures=[Figure(
                         p, "Share of (scenario, start) pairs of the Exp 1-3 and generated "
                            "scenarios each configuration solved to 1 % of the best known "
                            "(dense-feasible) within a t_calc (left) or a number of "
                            "evaluations (right); the legend gives the final share. A run's "
                            "time is its whole t_calc (final designs only).")
                         for p in png["ecdf"]]),
                     Section("Where claims fail", role="figure", figures=[Figure(
                         p, "For each claim that fails on some generated scenario: the share "
                            "of scenarios where it holds, by number of spheres, whether the "
                            "straight route is blocked, the turn angle between the "
                            "boundary velocity and the route, and the route's length.")
                         for p in png["features"]]),
                     Section("The scenarios", role="figure", figures=[Figure(
                         p, "Each scenario from above with its best-known path; red: the "
                            "sphere its replan twin adds.") for p in png["scenarios"]]),
                     Section("Notes", role="notes", bullets=[
                         f"Held out by construction: the seed ({suite.seed}) was chosen once "
                         "before any run; no preset was tuned on the suite.",
                         "The rules were written before the runs (report/stats/generality.py, "
                         "docs/results.md).",
                         "nFval claims are machine-independent; realtime_fastest compares "
                         "t_calc of runs interleaved in one batch."])],
                    sibling_links(tmp, [p.name for p in files]),
                    report_provenance(runs.attrs.get("environments", []), runs, t0,
                                      time_column="t_calc"))
        md, html = page.write(tmp)
        files += [md, html]
        return dict(files=files, n_runs=len(runs), damaged=list(runs.attrs.get("damaged", [])),
                    markdown=md, html=html)

    keep = [store_path] + ([peers_path] if peers_path else [])
    return publish(out_dir, write, keep=keep, force=force)
