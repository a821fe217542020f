"""The real-time planner against its targets, with paper-hybrid and paper-de in the same run.

Exp 1-3 from the paper study's LHS starts, and Exp 4 (replanning Exp 3) from the
successful Exp 2 paper-hybrid designs of this same run, for the fuel objective (the
targets) and Eq. 2 as printed (no target). Times are medians and 95th percentiles of
t_calc; the ratios (paper-hybrid or paper-de median t_calc over realtime's) survive a
noisy machine. Also the median time of the planner's two stages.

Usage: python benchmarks/realtime.py [--starts 100] [--json benchmarks/realtime-result.json]
"""
from __future__ import annotations

import json

import numpy as np
from guard import starts_args  # benchmarks/guard.py (scripts run from benchmarks/)
from scipy.stats import binomtest

from formulations.model import warm_up
from formulations.quality import quality
from runners.backends.solve import solve_preset
from runners.studies.study import solver_seed
from study.optima_file import packaged_optima
from study.study_file import load_study

TARGETS = {"exp1-3": dict(within_pct=99.0, median_ms=10.0, p95_ms=30.0),
           "exp4": dict(within_pct=99.0, median_ms=3.0, p95_ms=10.0)}
CONFIGS = ("realtime", "paper-hybrid", "paper-de")


def _runs(problem, preset, starts, experiment, lhs_seed, ref):
    out = []
    for i, x0 in starts:
        r = solve_preset(problem, preset, x0=x0, seed=solver_seed(lhs_seed, experiment, i))
        q = quality(r.objective, r.success, ref)
        out.append(dict(start=i, x=r.x, success=r.success, t_calc=r.t_calc, nfval=r.nfval,
                        gap=q["gap"], within=bool(q["quality"]["tau_1e-02"]),
                        stages={s.name: s.time for s in r.stages}))
    return out


def _row(objective, group, config, runs):
    t = 1e3 * np.array([r["t_calc"] for r in runs])
    k = sum(r["within"] for r in runs)
    ci = binomtest(k, len(runs)).proportion_ci(method="wilson")
    ok = [r["gap"] for r in runs if r["success"]]
    stages = {}
    for name in {n for r in runs for n in r["stages"]}:
        v = [1e3 * r["stages"][name] for r in runs if name in r["stages"]]
        stages[name] = dict(runs=len(v), median_ms=float(np.median(v)))
    return dict(objective=objective, group=group, configuration=config, runs=len(runs),
                success_pct=100 * float(np.mean([r["success"] for r in runs])),
                within_1pct_pct=100 * k / len(runs),
                within_1pct_ci=[100 * ci.low, 100 * ci.high],
                gap_median_pct=100 * float(np.median(ok)) if ok else None,
                t_calc_median_ms=float(np.median(t)), t_calc_p95_ms=float(np.percentile(t, 95)),
                nfval_median=float(np.median([r["nfval"] for r in runs])), stages_ms=stages)


def main() -> None:
    args = starts_args(__doc__, 100, "write the rows and the target table here")
    optima = packaged_optima()
    rows = []
    for objective, study_name in (("fuel", "paper-fuel"), ("paper", "paper")):
        study = load_study(study_name)
        warm_up(study.problem("exp3"))
        lhs = list(enumerate(study.lhs_starts()[: args.starts]))
        groups: dict[str, dict[str, list]] = {c: {} for c in CONFIGS}
        for exp in ("exp1", "exp2", "exp3"):
            prob = study.problem(exp)
            for c in CONFIGS:
                groups[c][exp] = _runs(prob, study.presets[c], lhs, exp, study.lhs_seed,
                                       optima.get(prob))
        replans = [(r["start"], np.asarray(r["x"])) for r in groups["paper-hybrid"]["exp2"]
                   if r["success"]]
        prob3 = study.problem("exp3")
        for c in ("realtime", "paper-hybrid"):
            groups[c]["exp4"] = _runs(prob3, study.presets[c], replans, "exp4",
                                      study.lhs_seed, optima.get(prob3))
        for c in CONFIGS:
            pooled = [r for e in ("exp1", "exp2", "exp3") for r in groups[c][e]]
            rows.append(_row(objective, "exp1-3", c, pooled))
            for e, runs in groups[c].items():
                rows.append(_row(objective, e, c, runs))
    table = []
    for objective in ("fuel", "paper"):
        for group in ("exp1-3", "exp4"):
            rt = next(r for r in rows if (r["objective"], r["group"], r["configuration"])
                      == (objective, group, "realtime"))
            ratios = {c: next(r for r in rows if (r["objective"], r["group"], r["configuration"])
                              == (objective, group, c))["t_calc_median_ms"] / rt["t_calc_median_ms"]
                      for c in CONFIGS[1:] if any(r["group"] == group and r["configuration"] == c
                                                  and r["objective"] == objective for r in rows)}
            entry = dict(objective=objective, group=group, within_1pct_pct=rt["within_1pct_pct"],
                         within_1pct_ci=rt["within_1pct_ci"], median_ms=rt["t_calc_median_ms"],
                         p95_ms=rt["t_calc_p95_ms"], speedup_median=ratios)
            if objective == "fuel":
                tgt = TARGETS[group]
                entry["target"] = tgt
                entry["met"] = dict(within=rt["within_1pct_pct"] >= tgt["within_pct"],
                                    median=rt["t_calc_median_ms"] <= tgt["median_ms"],
                                    p95=rt["t_calc_p95_ms"] <= tgt["p95_ms"])
            table.append(entry)
    for e in table:
        print(f"{e['objective']:5s} {e['group']:6s} realtime: within 1 % {e['within_1pct_pct']:5.1f} % "
              f"[{e['within_1pct_ci'][0]:.1f}, {e['within_1pct_ci'][1]:.1f}], t_calc median "
              f"{e['median_ms']:.2f} ms, p95 {e['p95_ms']:.2f} ms; paper / realtime median: "
              + ", ".join(f"{c} {v:.0f}x" for c, v in e["speedup_median"].items())
              + (f"; targets met: {e['met']}" if "met" in e else ""))
    for r in rows:
        print(f"  {r['objective']:5s} {r['group']:6s} {r['configuration']:13s} within 1 % "
              f"{r['within_1pct_pct']:5.1f} %  median {r['t_calc_median_ms']:8.2f} ms  p95 "
              f"{r['t_calc_p95_ms']:8.2f} ms  nFval {r['nfval_median']:6.0f}  stages "
              + ", ".join(f"{k} {v['median_ms']:.2f} ms" for k, v in r["stages_ms"].items()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(table=table, rows=rows, starts=args.starts), fh, indent=1)


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
