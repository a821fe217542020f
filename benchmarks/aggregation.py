"""Per-node against max aggregation, Ipopt on Exp 3, in one run.

The same LHS starts (the paper study's first ``--starts``), the same preset, the two
aggregations alternating start by start (so drift in the machine's speed hits both);
for each: success, the share within 1 % of the reference optimum, median and 95th
percentile t_calc, nFval and time per evaluation, and the ratio of the median t_calc
(per node over max), with a bootstrap interval over the paired starts. The per-node
program is run as the project builds it now (two-sided rows, SPRAL analysed once:
``spral = "auto"``) and, for the cheap presets, as it was built before (one-sided rows,
``spral_scaling = spral_order = "matching"``), which shows what the change bought (for
fast-ip only: a per-node solve that runs to a 20000-evaluation budget takes minutes).

Usage: python benchmarks/aggregation.py [--starts 10] [--json benchmarks/aggregation-result.json]
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from unittest import mock

import numpy as np

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.report.stats.intervals import bootstrap_mean_ci
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.study_file import load_study

#: (preset, objective, also the program as built before?)
CASES = (("paper-ip", "paper", False), ("paper-ip", "fuel", False),
         ("fast-ip", "fuel", True), ("converged-ip", "fuel", False))


def _before(preset):
    """The per-node program as it was: one-sided rows and Ipopt's SPRAL defaults."""
    settings = {**preset.settings, "spral_scaling": "matching", "spral_order": "matching"}
    return replace(preset, settings=settings)


def _solve(problem, preset, x0, ref, one_sided: bool = False):
    if one_sided:
        with mock.patch.object(TrajectoryModel, "two_sided_rows", lambda self: None):
            r = solve_preset(problem, preset, x0=x0, seed=1)
    else:
        r = solve_preset(problem, preset, x0=x0, seed=1)
    q = quality(r.objective, r.success, ref)
    return dict(t_calc=r.t_calc, nfval=r.nfval, success=r.success,
                within=bool(q["quality"]["tau_1e-02"]), gap=q["gap"])


def _summary(runs):
    t = np.array([r["t_calc"] for r in runs])
    n = np.array([r["nfval"] for r in runs], float)
    return dict(runs=len(runs), success_pct=100 * float(np.mean([r["success"] for r in runs])),
                within_1pct_pct=100 * float(np.mean([r["within"] for r in runs])),
                t_calc_median_s=float(np.median(t)), t_calc_p95_s=float(np.percentile(t, 95)),
                nfval_median=float(np.median(n)), ms_per_evaluation_median=float(np.median(1e3 * t / n)))


def _ratio(a, b):
    """Median t_calc ratio a/b and a BCa interval of the geometric mean of paired ratios."""
    ta, tb = np.array([r["t_calc"] for r in a]), np.array([r["t_calc"] for r in b])
    lr = np.log(ta / tb)
    lo, hi = bootstrap_mean_ci(lr)
    return dict(median_ratio=float(np.median(ta) / np.median(tb)),
                geometric_mean_ratio=float(np.exp(lr.mean())), ci=[float(np.exp(lo)), float(np.exp(hi))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    study = load_study("paper")
    optima = packaged_optima()
    starts = study.lhs_starts()[:args.starts]
    out = []
    for preset_name, objective, before in CASES:
        preset = study.presets[preset_name]
        problem = study.problem("exp3").with_model(objective=objective)
        warm_up(problem)
        ref = optima.get(problem)
        runs = {"max": [], "nodes": [], "nodes-before": []}
        for x0 in starts:
            runs["max"].append(_solve(problem, preset, x0, ref))
            nodes = problem.with_model(aggregation="nodes")
            runs["nodes"].append(_solve(nodes, preset, x0, ref))
            if before:
                runs["nodes-before"].append(_solve(nodes, _before(preset), x0, ref, one_sided=True))
        row = dict(preset=preset_name, objective=objective,
                   **{k: _summary(v) for k, v in runs.items() if v},
                   nodes_over_max=_ratio(runs["nodes"], runs["max"]))
        if before:
            row["before_over_now"] = _ratio(runs["nodes-before"], runs["nodes"])
        out.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps({"starts": args.starts, "experiment": "exp3",
                                            "cases": out}, indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
