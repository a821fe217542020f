"""The compiled SQP (runners/backends/sqp_core.py) against the SLSQP path, stage by stage.

The two SLSQP stages of the ``realtime`` preset, each solved by both solvers from the
same designs: the full-model polish (400 nodes, padded; ftol 1e-6, 60 iterations) and
the middle stage (50 nodes, unpadded, the unit-box design; ftol 1e-5, 30 iterations).
Their starts are those the planner's stages get from the study's LHS starts (the first
``--starts`` of paper-fuel and paper, Exp 1-3, seeded as the study seeds them). The SLSQP
path is :func:`runners.backends.realtime.polish` (scipy's compiled core driven from
Python through the program's counting evaluator); the compiled one is
:func:`runners.backends.sqp_core.polish` (no Python between iterations).

For each start the two run ``--repeats`` times, alternating which goes first
(interleaved), with the bare kernel (``model.evaluate(x, grad=True)`` and the compiled
program called once from Python) timed in between. Figures: per-solve time (median,
p10-p90), the per-start ratio SLSQP / SQP (median, IQR), the time per evaluation (solve
time over evaluations) and over the bare kernel, the overhead per evaluation beyond it,
the evaluations, and whether the two reach one optimum (final objectives within 1e-8
relative where both converge). Run it on an otherwise idle machine: under load the
ratios are what to read.

A deadline (``--max-seconds``) ends the measurement early (the result says so), beside
the hard limit of benchmarks/guard.py.

Usage: python benchmarks/sqp_core.py [--starts 30] [--repeats 5] [--objectives fuel,paper]
       [--max-seconds 900] [--json benchmarks/sqp_core-result.json]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from guard import machine  # benchmarks/guard.py (scripts run from benchmarks/)

from idto_study.formulations.model import model_for
from idto_study.formulations.program import build_program
from idto_study.preset_file import get_preset
from idto_study.runners.backends import realtime, sqp_core
from idto_study.runners.backends.preset import fold_model_options
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study

STUDIES = {"fuel": "paper-fuel", "paper": "paper"}


def stage_starts(study, exp: str, k: int) -> dict:
    """{stage: (model, [start, ...], settings)} of the realtime preset on ``exp``: the
    designs its middle stage and its polish start from, for the first ``k`` LHS starts."""
    # the stage starts of the scipy path (realtime-slsqp): the spy sits on its polish
    prob, preset = study.problem(exp), get_preset("realtime-slsqp")
    got: dict[str, list] = {"polish": [], "mid": []}
    orig = realtime.polish

    def spy(pp, x, *args, model=None, **kw):
        got["mid" if model is not None else "polish"].append(np.array(x, float))
        return orig(pp, x, *args, model=model, **kw)

    realtime.polish = spy
    try:
        for i, x0 in enumerate(study.lhs_starts()[:k]):
            solve_preset(prob, preset, x0=x0, seed=solver_seed(study.lhs_seed, exp, i))
    finally:
        realtime.polish = orig
    folded = fold_model_options(prob, preset)[0]
    s = preset.settings
    full = model_for(folded)
    mid = realtime.coarse_model(build_program(full), s["mid_nodes"])
    return {"polish": (full, None, got["polish"], (s["ftol"], s["maxiter"], "none")),
            "mid": (full, mid, got["mid"], (s["mid_ftol"], s["mid_maxiter"], s["mid_scaling"]))}


def _slsqp(pp, model, x, ftol, maxiter, scaling):
    pp.evaluator.reset()
    t = time.perf_counter()
    r = realtime.polish(pp, x, ftol, maxiter, scaling, model=model)
    return time.perf_counter() - t, r, pp.evaluator.counters.values


def _sqp(model, x, ftol, maxiter, scaling):
    t = time.perf_counter()
    r = sqp_core.polish(model, x, ftol, maxiter, scaling)
    return time.perf_counter() - t, r, r.nfev


def _bare(model, x, k: int = 5) -> tuple[float, float]:
    """Median seconds of one value+gradient: the model's Python call, the compiled program."""
    data, work = model.program_data()
    n = model.n_constraints
    g, c, A = np.empty(7), np.empty(n), np.empty((n, 7))
    fn = sqp_core.compiled_program()
    py, nb = [], []
    for _ in range(k):
        t = time.perf_counter()
        model.evaluate(x, grad=True)
        py.append(time.perf_counter() - t)
        t = time.perf_counter()
        fn(x, data, work, g, c, A)
        nb.append(time.perf_counter() - t)
    return float(np.median(py)), float(np.median(nb))


def measure(objective: str, stage: str, cases: list, repeats: int, deadline: float) -> dict:
    """Interleaved solves of one stage over ``cases`` [(exp, full, model, x, settings)]."""
    rows = []
    for i, (exp, full, model, x, (ftol, maxiter, scaling)) in enumerate(cases):
        if time.perf_counter() > deadline:
            break
        judge = model if model is not None else full  # the model the stage solves on
        pp = build_program(full)
        times: dict[str, list] = {"slsqp": [], "sqp": []}
        bare_py, bare_nb = [], []
        for r in range(repeats):
            for who in (("slsqp", "sqp") if (i + r) % 2 == 0 else ("sqp", "slsqp")):
                if who == "slsqp":
                    dt, a, na = _slsqp(pp, model, x, ftol, maxiter, scaling)
                else:
                    dt, b, nb = _sqp(judge, x, ftol, maxiter, scaling)
                times[who].append(dt)
            p, q = _bare(judge, x)
            bare_py.append(p)
            bare_nb.append(q)
        fa, fb = (float(judge.evaluate(z).objective[0]) for z in (a.x, b.x))
        rows.append(dict(exp=exp, slsqp_s=float(np.median(times["slsqp"])),
                         sqp_s=float(np.median(times["sqp"])), slsqp_nfev=int(na),
                         sqp_nfev=int(nb), slsqp_status=int(a.status), sqp_status=int(b.status),
                         slsqp_nit=int(a.nit), sqp_nit=int(b.nit),
                         bare_model_s=float(np.median(bare_py)),
                         bare_compiled_s=float(np.median(bare_nb)),
                         rel_objective=abs(fa - fb) / abs(fa)))
    return summarise(objective, stage, rows, len(cases))


def _spread(v) -> dict:
    v = np.asarray(v, float)
    return dict(median=float(np.median(v)), p10=float(np.percentile(v, 10)),
                p90=float(np.percentile(v, 90)))


def summarise(objective: str, stage: str, rows: list[dict], planned: int) -> dict:
    if not rows:
        return dict(objective=objective, stage=stage, starts=0, planned=planned)
    out = dict(objective=objective, stage=stage, starts=len(rows), planned=planned)
    bare = np.array([r["bare_model_s"] for r in rows])
    bare_nb = np.array([r["bare_compiled_s"] for r in rows])
    for who in ("slsqp", "sqp"):
        t, n = np.array([r[f"{who}_s"] for r in rows]), np.array([r[f"{who}_nfev"] for r in rows])
        per = t / n
        out[who] = dict(solve_ms=_spread(1e3 * t), nfev=_spread(n),
                        per_evaluation_us=_spread(1e6 * per),
                        per_evaluation_over_bare_model=_spread(per / bare),
                        per_evaluation_over_bare_compiled=_spread(per / bare_nb),
                        overhead_per_evaluation_us=_spread(1e6 * (per - bare_nb)),
                        converged_pct=100.0 * float(np.mean(
                            [r[f"{who}_status"] == 0 for r in rows])))
    ratio = np.array([r["slsqp_s"] / r["sqp_s"] for r in rows])
    both = [r["rel_objective"] for r in rows if r["slsqp_status"] == 0 and r["sqp_status"] == 0]
    out.update(slsqp_over_sqp=dict(median=float(np.median(ratio)),
                                   q25=float(np.percentile(ratio, 25)),
                                   q75=float(np.percentile(ratio, 75))),
               bare_model_us=_spread(1e6 * bare), bare_compiled_us=_spread(1e6 * bare_nb),
               both_converged=len(both),
               both_converged_within_1e8=int(sum(r <= 1e-8 for r in both)),
               max_rel_objective_both_converged=max(both, default=None),
               same_objective_pct=100.0 * float(np.mean(
                   [r["rel_objective"] <= 1e-8 for r in rows])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--objectives", default="fuel,paper", help="fuel, paper or fuel,paper")
    ap.add_argument("--max-seconds", type=float, default=900.0,
                    help="stop measuring after this many seconds (the result says so)")
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args()
    objectives = args.objectives.split(",")
    if args.starts < 1 or args.repeats < 1 or not set(objectives) <= set(STUDIES) or not (
            args.max_seconds > 0):
        ap.error("--starts and --repeats must be >= 1, --max-seconds > 0, --objectives from "
                 "fuel,paper")
    deadline = time.perf_counter() + args.max_seconds
    out = []
    for objective in objectives:
        study = load_study(STUDIES[objective])
        warm_up(study.problem("exp3"))
        cases: dict[str, list] = {"polish": [], "mid": []}
        for exp in ("exp1", "exp2", "exp3"):
            for stage, (full, model, starts, settings) in stage_starts(
                    study, exp, args.starts).items():
                cases[stage] += [(exp, full, model, x, settings) for x in starts]
        for stage, c in cases.items():  # compile and warm both paths before the clock
            measure(objective, stage, c[:1], 1, float("inf"))
            res = measure(objective, stage, c, args.repeats, deadline)
            out.append(res)
            if "slsqp" in res:
                print(f"{objective:5s} {stage:6s} {res['starts']:3d} starts: SLSQP "
                      f"{res['slsqp']['solve_ms']['median']:.2f} ms, SQP "
                      f"{res['sqp']['solve_ms']['median']:.2f} ms, SLSQP/SQP "
                      f"{res['slsqp_over_sqp']['median']:.2f}x "
                      f"[{res['slsqp_over_sqp']['q25']:.2f}, {res['slsqp_over_sqp']['q75']:.2f}]; "
                      f"per evaluation over the bare compiled kernel: SLSQP "
                      f"{res['slsqp']['per_evaluation_over_bare_compiled']['median']:.2f}x, SQP "
                      f"{res['sqp']['per_evaluation_over_bare_compiled']['median']:.2f}x; both "
                      f"converged {res['both_converged']} (within 1e-8: "
                      f"{res['both_converged_within_1e8']})")
    truncated = time.perf_counter() > deadline
    if truncated:
        print(f"stopped at the {args.max_seconds:g} s deadline: the figures cover fewer starts")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(
            machine=machine(), starts=args.starts, repeats=args.repeats,
            max_seconds=args.max_seconds, truncated=truncated, results=out), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
