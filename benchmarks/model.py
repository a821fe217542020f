"""Model and callback micro-benchmarks: medians and spreads, no asserts.

Figures: one value evaluation, one value+gradient evaluation, a batch of 70 designs (a DE
generation), their ratio, and the Drake callback overhead per call (binding ``Eval``
through the cached evaluator minus the bare model call).

Usage: python benchmarks/model.py [--nodes 400] [--repeat 2000] [--json]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.autodiffutils import InitializeAutoDiff

from formulations.model import TrajectoryModel
from formulations.program import build_program
from study.problem_file import load_problem


def _times(fn, repeat: int) -> np.ndarray:
    fn()  # warm
    out = np.empty(repeat)
    for i in range(repeat):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out


def run_bench(n_nodes: int = 400, repeat: int = 2000, json_out: bool = False) -> dict:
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
    res = {
        "value": _times(lambda: model.evaluate(nxt()), repeat),
        "value+gradient": _times(lambda: model.evaluate(nxt(), grad=True), repeat),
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
    out = {"n_nodes": n_nodes, "median_us": med, "iqr_us": iqr, "derived": derived}
    if json_out:
        print(json.dumps(out, indent=2))
    else:
        print(f"IDTO model, Exp 3, N = {n_nodes}, {repeat} calls (medians, IQR), microseconds")
        for k in med:
            print(f"  {k:40s} {med[k]:10.1f}  (IQR {iqr[k]:.1f})")
        for k, v in derived.items():
            print(f"  {k:40s} {v:10.2f}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=400, help="N (>= 8)")
    ap.add_argument("--repeat", type=int, default=2000, help="calls per figure (>= 20)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    if args.nodes < 8 or args.repeat < 20:
        ap.error("--nodes must be >= 8 and --repeat >= 20")
    run_bench(n_nodes=args.nodes, repeat=args.repeat, json_out=args.json)


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
