"""Our emulated first-order stop test against Ipopt's own, where both apply.

On the fuel objective ||grad F||_inf is about 1e-3, so the iterate-floored test,
opterror <= tol * max(1, ||grad F(x_k)||_inf), is the absolute test opterror <= tol: the
same threshold Ipopt's own ``dual_inf_tol`` applies. paper-ip's settings on Exp 2 and 3,
the study's LHS starts, run twice per start: ``absolute`` (Ipopt stops itself) and
``iterate-floored`` (our evaluator stops it). Reported: nFval of each (median, and the
median per-start ratio ours / Ipopt's), the share of starts where ours stops first, and
the gap to F* of each (median, and the largest per-start difference). No asserts.

Usage: python benchmarks/stop_test.py [--starts 20] [--json benchmarks/stop_test-result.json]
"""
from __future__ import annotations

import json
import platform
from dataclasses import replace

import numpy as np
from guard import starts_args  # benchmarks/guard.py (scripts run from benchmarks/)

from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            return next(ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "?"


def main() -> None:
    args = starts_args(__doc__, 20, "write the figures here")
    study = load_study("paper-fuel")
    warm_up(study.problem("exp3"))
    base = study.presets["paper-ip"]
    readings = {r: replace(base, settings={**base.settings, "tolerance_scaling": r})
                for r in ("absolute", "iterate-floored")}
    rows = []
    for exp in ("exp2", "exp3"):
        prob = study.problem(exp)
        ref = packaged_optima().get(prob)
        for i, x0 in enumerate(study.lhs_starts()[: args.starts]):
            seed = solver_seed(study.lhs_seed, exp, i)
            row = dict(experiment=exp, start=i)
            for name, preset in readings.items():
                r = solve_preset(prob, preset, x0=x0, seed=seed)
                row[name] = dict(nfval=r.nfval, success=r.success, native=r.native_status,
                                 gap=quality(r.objective, r.success, ref)["gap"])
            rows.append(row)
    nf_own = np.array([r["absolute"]["nfval"] for r in rows], float)
    nf_ours = np.array([r["iterate-floored"]["nfval"] for r in rows], float)
    gap_own = np.array([r["absolute"]["gap"] for r in rows], float)
    gap_ours = np.array([r["iterate-floored"]["gap"] for r in rows], float)
    ours_stopped = sum(r["iterate-floored"]["native"].startswith("stop test") for r in rows)
    out = dict(machine=_cpu(), starts=args.starts, runs=len(rows),
               nfval_median_ipopt=float(np.median(nf_own)),
               nfval_median_ours=float(np.median(nf_ours)),
               nfval_ratio_median=float(np.median(nf_ours / nf_own)),
               ours_stops_first_pct=100.0 * float(np.mean(nf_ours < nf_own)),
               our_test_ended_pct=100.0 * ours_stopped / len(rows),
               gap_median_ipopt_pct=100.0 * float(np.nanmedian(gap_own)),
               gap_median_ours_pct=100.0 * float(np.nanmedian(gap_ours)),
               gap_largest_difference_pp=100.0 * float(np.nanmax(np.abs(gap_ours - gap_own))),
               rows=rows)
    for k, v in out.items():
        if k != "rows":
            print(f"{k:32s} {v}")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(out, indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
