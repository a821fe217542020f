"""Model and callback micro-benchmarks: medians and spreads, no asserts.

Figures: one value evaluation, one value+gradient evaluation, a batch of 70 designs (a DE
generation), their ratio, and the Drake callback overhead per call (binding ``Eval``
through the cached evaluator minus the bare model call). Then the cost of one counted
evaluation inside a solve (the solve's t_calc over its nFval, medians over ``--solves``
LHS starts of the paper-fuel study on Exp 3, fuel): paper-ip and converged-ip (Ipopt
through Drake, exact gradients), realtime's two SLSQP stages (a stage's time over its
evaluations) and paper-ip with Eq. 2 (3000 evaluations a run, so no fixed cost to speak
of), each over the bare value+gradient time of its own model (N = 400, padded or the
50-node copy) measured in the same run (:data:`IN_SOLVE`).

Usage: python benchmarks/model.py [--nodes 400] [--repeat 2000] [--solves 10] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.autodiffutils import InitializeAutoDiff

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.program import build_program
from idto_study.preset_file import get_preset
from idto_study.problem_file import load_problem
from idto_study.runners.backends.solve import solve_preset
from idto_study.study_file import load_study


def _times(fn, repeat: int) -> np.ndarray:
    fn()  # warm
    out = np.empty(repeat)
    for i in range(repeat):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out


#: In-solve figures: (name, study, preset, stage or None for the whole solve, the bare
#: model figure it is compared with). The planners' presets solve the padded model, the
#: realtime middle stage a 50-node copy: each is set against that model's own bare time.
#: paper-ip takes forward differences (the fingerprint's reading): each of its counted
#: evaluations is one value, so its figure is set against a bare value.
IN_SOLVE = (("paper-ip (Ipopt), fuel", "paper-fuel", "paper-ip", None, "value"),
            ("converged-ip (Ipopt, padded), fuel", "paper-fuel", "converged-ip", None,
             "value+gradient, padded"),
            ("realtime polish (SLSQP, padded), fuel", "paper-fuel", "realtime-slsqp", "slsqp",
             "value+gradient, padded"),
            ("realtime middle stage (SLSQP, 50 nodes), fuel", "paper-fuel", "realtime-slsqp",
             "mid-slsqp", "value+gradient, 50 nodes"),
            ("paper-ip (Ipopt), Eq. 2", "paper", "paper-ip", None, "value"))


def per_evaluation(solves: int) -> dict[str, dict]:
    """Median time per counted evaluation [us]: a solve's t_calc / nFval, or a stage's
    time over its evaluations, over the first ``solves`` LHS starts of Exp 3."""
    out = {}
    for name, study_name, preset, stage_name, bare in IN_SOLVE:
        study = load_study(study_name)
        prob = study.problem("exp3")
        per = []
        for i, x0 in enumerate(study.lhs_starts()[:solves]):
            # realtime-slsqp (the scipy path these rows name) is a packaged preset, not the study's
            r = solve_preset(prob, study.presets.get(preset) or get_preset(preset), x0=x0, seed=i)
            stage = next((s for s in r.stages if s.name == stage_name), None)
            t, n = (stage.time, stage.nfval) if stage is not None else (r.t_calc, r.nfval)
            per.append(1e6 * t / max(n, 1))
        out[name] = dict(solves=len(per), median_us=float(np.median(per)),
                         range_us=[float(min(per)), float(max(per))], bare=bare)
    return out


def run_bench(n_nodes: int = 400, repeat: int = 2000, solves: int = 10) -> dict:
    """Time the model at ``n_nodes`` on Exp 3 and print (or return) the figures in us."""
    prob = load_problem().problem(3).with_model(n_nodes=n_nodes)
    model = TrajectoryModel(prob)
    rng = np.random.default_rng(0)
    xs = rng.uniform(model.lower, model.upper, (repeat, 7))
    batch = xs[:70]
    it = iter(range(10**9))
    nxt = lambda: xs[next(it) % repeat]  # noqa: E731  fresh x each call: no cache effects
    pp = build_program(model)
    cost, con = pp.cost.evaluator(), pp.constraint.evaluator()
    padded = TrajectoryModel(prob.with_model(padding="spacing"))
    coarse = TrajectoryModel(prob.with_model(n_nodes=50))
    res = {
        "value": _times(lambda: model.evaluate(nxt()), repeat),
        "value+gradient": _times(lambda: model.evaluate(nxt(), grad=True), repeat),
        "value+gradient, padded": _times(lambda: padded.evaluate(nxt(), grad=True), repeat),
        "value+gradient, 50 nodes": _times(lambda: coarse.evaluate(nxt(), grad=True), repeat),
        "batch of 70 (values)": _times(lambda: model.evaluate(batch), max(repeat // 20, 20)),
        "drake cost+constraint Eval (float)": _times(
            lambda: (lambda x: (cost.Eval(x), con.Eval(x)))(nxt()), repeat),
        "drake cost+constraint Eval (AutoDiff)": _times(
            lambda: (lambda x: (cost.Eval(x), con.Eval(x)))(InitializeAutoDiff(nxt())), repeat),
    }
    med = {k: float(np.median(v) * 1e6) for k, v in res.items()}
    iqr = {k: float((np.percentile(v, 75) - np.percentile(v, 25)) * 1e6) for k, v in res.items()}
    derived = {
        "ratio value+gradient / value": med["value+gradient"] / med["value"],
        "callback overhead per call, values [us]":
            (med["drake cost+constraint Eval (float)"] - med["value"]) / 2,
        "callback overhead per call, AutoDiff [us]":
            (med["drake cost+constraint Eval (AutoDiff)"] - med["value+gradient"]) / 2,
        "batch of 70 per design [us]": med["batch of 70 (values)"] / 70,
    }
    solve = per_evaluation(solves) if solves else {}
    for v in solve.values():
        v["over_bare_value+gradient"] = v["median_us"] / med[v["bare"]]
    out = {"n_nodes": n_nodes, "median_us": med, "iqr_us": iqr, "derived": derived,
           "per_counted_evaluation": solve}
    print(f"IDTO model, Exp 3, N = {n_nodes}, {repeat} calls (medians, IQR), microseconds")
    for k in med:
        print(f"  {k:40s} {med[k]:10.1f}  (IQR {iqr[k]:.1f})")
    for k, v in derived.items():
        print(f"  {k:40s} {v:10.2f}")
    for k, v in solve.items():
        print(f"  per evaluation in {k:30s} {v['median_us']:8.1f} us = "
              f"{v['over_bare_value+gradient']:.2f} x the bare {v['bare']}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=400, help="N (>= 8)")
    ap.add_argument("--repeat", type=int, default=2000, help="calls per figure (>= 20)")
    ap.add_argument("--solves", type=int, default=10, help="solves per in-solver figure (0: none)")
    ap.add_argument("--json", help="write the figures here (with the machine)")
    args = ap.parse_args()
    if args.nodes < 8 or args.repeat < 20 or args.solves < 0:
        ap.error("--nodes must be >= 8, --repeat >= 20 and --solves >= 0")
    out = run_bench(n_nodes=args.nodes, repeat=args.repeat, solves=args.solves)
    if args.json:
        from guard import (
            machine,  # benchmarks/guard.py
            write_result,  # benchmarks/guard.py: outputs
        )
        write_result(args.json, json.dumps(dict(machine=machine(), repeat=args.repeat,
                                                solves=args.solves, **out), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
