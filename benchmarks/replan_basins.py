"""Exp 4 replans of the realtime preset: ``replan = "de"`` (the DE path) against ``"basin"``.

The starts are the successful Exp 2 designs of the committed reference store
(``results/reference/<study>/runs.sqlite``): paper-hybrid's, the ones the study's Exp 4
and benchmarks/realtime.py replan from (the basin path's candidates were chosen on them,
docs/results.md, "Replans that stay in the basin"), and, held out, those of paper-de and
fast-ip (designs already in an earlier source left out). For each start the two settings
run one after the other, the order alternating start by start, ``--repeats`` times; a
start's t_calc is the median of its repeats, its design that of the first (both settings
are deterministic given the seed). Quality: within 1 % of the packaged best known optimum,
compared after each solve (the planner never reads it), with a Wilson interval.

Usage: python benchmarks/replan_basins.py [--objectives fuel[,paper]] [--repeats 3]
       [--json benchmarks/replan_basins-result.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from guard import machine  # benchmarks/guard.py (scripts run from benchmarks/)
from scipy.stats import binomtest

from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("paper-hybrid", "paper-de", "fast-ip")  # the first is the benchmark's set
SETTINGS = ("de", "basin")
STUDIES = {"fuel": "paper-fuel", "paper": "paper"}


def exp2_designs(study_name: str) -> dict[str, list[tuple[int, np.ndarray]]]:
    """{source configuration: [(start index, design)]}: successful Exp 2 designs of the
    reference store, a design equal (1e-9) to one of an earlier source left out."""
    df = ResultStore(ROOT / "results" / "reference" / study_name / "runs.sqlite",
                     readonly=True).to_dataframe()
    seen: list[np.ndarray] = []
    out: dict[str, list] = {}
    for conf in SOURCES:
        sel = df[(df.experiment == "exp2") & (df.configuration == conf) & df.success]
        rows = []
        for r in sel.sort_values("start_index").itertuples():
            x = np.asarray(r.x, float)
            if conf != SOURCES[0] and any(np.allclose(x, y, rtol=0, atol=1e-9) for y in seen):
                continue
            rows.append((int(r.start_index), x))
        seen.extend(x for _, x in rows)
        out[conf] = rows
    return out


def _summary(runs: list[dict]) -> dict:
    k = sum(r["within"] for r in runs)
    ci = binomtest(k, len(runs)).proportion_ci(method="wilson")
    return dict(runs=len(runs), success_pct=100 * float(np.mean([r["success"] for r in runs])),
                within_1pct=k, within_1pct_pct=100 * k / len(runs),
                within_1pct_ci=[100 * ci.low, 100 * ci.high],
                gap_max_pct=100 * max(r["gap"] for r in runs if r["success"]),
                t_calc_median_ms=float(np.median([r["t_calc_ms"] for r in runs])),
                t_calc_p95_ms=float(np.percentile([r["t_calc_ms"] for r in runs], 95)),
                nfval_median=float(np.median([r["nfval"] for r in runs])),
                nfval_max=int(max(r["nfval"] for r in runs)))


def run_objective(objective: str, repeats: int) -> dict:
    study = load_study(STUDIES[objective])
    prob = study.problem("exp3")
    ref = packaged_optima().get(prob)
    base = study.presets["realtime"]
    presets = {s: dataclasses.replace(base, settings={**base.settings, "replan": s})
               for s in SETTINGS}
    warm_up(prob)
    out: dict = {}
    for source, starts in exp2_designs(study.name).items():
        if not starts:  # e.g. no successful Exp 2 run of that configuration
            out[source] = dict(summary=None)
            continue
        runs: dict[str, list] = {s: [] for s in SETTINGS}
        for j, (i, x0) in enumerate(starts):
            seed = solver_seed(study.lhs_seed, "exp4", i)
            order = SETTINGS if j % 2 == 0 else SETTINGS[::-1]  # interleaved, alternating
            times: dict[str, list] = {s: [] for s in SETTINGS}
            first: dict = {}
            for _ in range(repeats):
                for s in order:
                    r = solve_preset(prob, presets[s], x0=x0, seed=seed)
                    times[s].append(r.t_calc)
                    first.setdefault(s, r)
            for s in SETTINGS:
                r = first[s]
                q = quality(r.objective, r.success, ref)
                runs[s].append(dict(start=i, success=bool(r.success), objective=r.objective,
                                    gap=q["gap"], within=bool(q["quality"]["tau_1e-02"]),
                                    t_calc_ms=1e3 * float(np.median(times[s])),
                                    nfval=int(r.nfval),
                                    stages=[(g.name, g.nfval, g.native_status)
                                            for g in r.stages]))
        out[source] = dict(summary={s: _summary(v) for s, v in runs.items()},
                           misses={s: [dict(start=r["start"], gap_pct=100 * r["gap"],
                                            stages=r["stages"])
                                       for r in v if not r["within"]]
                                   for s, v in runs.items()},
                           # per start, basin over de (the pair ran back to back)
                           t_calc_ratio_median=float(np.median(
                               [b["t_calc_ms"] / a["t_calc_ms"]
                                for a, b in zip(runs["de"], runs["basin"])])),
                           changed=[a["start"] for a, b in zip(runs["de"], runs["basin"])
                                    if abs(a["gap"] - b["gap"]) > 1e-3])
        for s in SETTINGS:
            m = out[source]["summary"][s]
            print(f"{objective:5s} {source:12s} {s:5s}: within 1 % {m['within_1pct']}/"
                  f"{m['runs']} = {m['within_1pct_pct']:.1f} % [{m['within_1pct_ci'][0]:.1f}, "
                  f"{m['within_1pct_ci'][1]:.1f}], gap max {m['gap_max_pct']:.2f} %, t_calc "
                  f"median {m['t_calc_median_ms']:.2f} ms (p95 {m['t_calc_p95_ms']:.2f}), "
                  f"nFval median {m['nfval_median']:.0f} (max {m['nfval_max']})", flush=True)
        print(f"      basin / de t_calc, median over starts: "
              f"{out[source]['t_calc_ratio_median']:.2f}", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objectives", default="fuel", help="fuel, paper or fuel,paper")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args()
    objectives = args.objectives.split(",")
    if args.repeats < 1 or not set(objectives) <= set(STUDIES):
        ap.error("--repeats must be >= 1, --objectives from fuel,paper")
    result = {o: run_objective(o, args.repeats) for o in objectives}
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(machine=machine(), repeats=args.repeats,
                                                sources=SOURCES, result=result), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
