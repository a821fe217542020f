"""The floor of a plan: the kernel's cost per evaluation times the evaluations each stage needs.

Part 1, the kernel's cost per call on Exp 1-3 (fuel) at 8, 50 and 400 nodes, unpadded
(as the coarse stages build them) and padded at 400 (as the preset's polish solves it):
a value, a value with its gradient, and a batch of ``population`` values at the coarse
stage's nodes (a DE generation; cost per member). Two levels: ``evaluate``, the model's
Python entry (:meth:`TrajectoryModel.evaluate`, what a stage's evaluator calls), and
``compiled``, the numba kernel alone (``node_pass``, and ``padded_max`` where padded)
called in a compiled loop, so no Python at all. Each figure is the median over
``--rounds`` rounds of a block of calls (the items interleaved round by round), with
p10-p90.

Part 2, the evaluations: the ``--preset`` planner (default ``realtime``; a realtime-backend
preset of the paper-fuel study, or ``realtime-slsqp``, the planner before it) from
the first ``--starts`` LHS starts of the paper-fuel study on Exp 1-3, seeded as the study
seeds them (benchmarks/realtime.py's starts). From each solve's stage records, each
stage's evaluations (the start's check, one full-model value, is the rest of nFval). For
the DE, also the evaluations after which its best member was already in the plan's basin:
the same solve re-run with a callback keeps the DE's best member after each generation;
the planner's later stages are run from each (the same solve with the DE replaced by that
member); the first generation from which every later best, so finished, ends feasible
within 1 % of the plan's own objective. Also the evaluations until the DE's best coarse
objective is within 1 % of its final value (the cheaper reading).

Part 3, the floor: sum over stages of evaluations x cost per evaluation at that stage's
nodes (DE: a batch member at coarse nodes; the SLSQP stages: a value+gradient; the start:
one value on the full model), from the minimum, median and largest evaluations, at both
cost levels, with the DE's evaluations as run and as needed for the basin. The measured
planner (median t_calc and t_cpu of the same solves) over the floor. And what would move
it: the cost's slope and intercept in N (compiled, from 8/50/400 unpadded nodes).

The reference optima are read after the solves only (the share within 1 % of F*).
A deadline (``--max-seconds``) ends the DE-basin part early (the result says so), beside
the hard limit of benchmarks/guard.py.

Usage: python benchmarks/floor.py [--preset realtime] [--starts 30] [--rounds 300]
       [--max-seconds 1800] [--json benchmarks/floor-result.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
from guard import machine  # benchmarks/guard.py (scripts run from benchmarks/)
from numba import njit
from realtime import presets as bench_presets  # benchmarks/realtime.py: its presets

from idto_study.formulations import kernel
from idto_study.formulations.model import LOG_FLOOR, model_for
from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.runners.backends import realtime
from idto_study.runners.backends.differential_evolution import DEResult, best_worst
from idto_study.runners.backends.preset import fold_model_options
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study

EXPERIMENTS = ("exp1", "exp2", "exp3")
BASIN = 1e-2  # "in the plan's basin": feasible, within 1 % of the plan's objective
BLOCK_S = 4e-4  # the target length of one timed block of calls [s]


# ------------------------------------------------------------------ part 1: the kernel
@njit
def _loop(reps, xs, x, fixed, h_acc, aircraft, limits, centres, radii, objective,
          log_floor, log_mode, grad, c, dc, integ, dinteg, q, reduce_max, c_max, dc_max,
          padded, pc, pdc):
    """``reps`` kernel calls on the designs of ``xs`` in turn, ``x.shape[0]`` a call."""
    k = 0
    for _ in range(reps):
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                x[i, j] = xs[k, j]
            k = (k + 1) % xs.shape[0]
        kernel.node_pass(x, fixed, h_acc, aircraft, limits, centres, radii, objective,
                         log_floor, log_mode, grad, c, dc, integ, dinteg, False, q,
                         reduce_max, c_max, dc_max)
        if padded:
            kernel.padded_max(c, dc, grad, pc, pdc)


def compiled_call(model, xs: np.ndarray, batch: int, grad: bool):
    """``f(reps)``: ``reps`` calls of the bare kernel as ``model.evaluate`` makes them
    (the fused max pass unpadded; the node table and its padded max when padded)."""
    b, n, j = batch, model.n_nodes, model.n_constraints
    padded = model.problem.model.padding == "spacing"
    dummy = np.zeros((1, 1, 1, 1))
    rows = n if padded else 1
    c = np.empty((b, rows, j))
    dc = np.empty((b, rows, j, 7)) if grad else dummy
    integ = np.empty((b, n))
    dinteg = np.empty((b, n, 7)) if grad else dummy[0]
    c_max = dummy[0, 0] if padded else np.empty((b, j))
    dc_max = dummy[0] if padded or not grad else np.empty((b, j, 7))
    pc = np.empty((b, j))
    pdc = np.empty((b, j, 7)) if grad else dummy[0]
    x = np.empty((b, 7))
    args = (xs, x, model.curves.fixed, model.curves.h_acc, model._aircraft, model._limits,
            model._centres, model._radii, model._objective_kind, LOG_FLOOR, model._log_mode,
            grad, c, dc, integ, dinteg, dummy[0], not padded, c_max, dc_max, padded, pc, pdc)
    return lambda reps: _loop(reps, *args)


def python_call(model, xs: np.ndarray, batch: int, grad: bool):
    designs = [np.ascontiguousarray(xs[i:i + batch]) for i in range(0, len(xs) - batch + 1,
                                                                      batch)]

    def f(reps: int) -> None:
        for r in range(reps):
            model.evaluate(designs[r % len(designs)], grad=grad)
    return f


def kernel_costs(study, preset, rounds: int) -> dict:
    """{exp: {item: {median_us, p10_us, p90_us}}} per call (per member for a batch)."""
    s = preset.settings
    pop, coarse_n, mid_n = s["population"], s["coarse_nodes"], s["mid_nodes"]
    rng = np.random.default_rng(0)
    items = []  # (exp, name, f, calls per rep)
    for exp in EXPERIMENTS:
        full = fold_model_options(study.problem(exp), preset)[0]
        nodes = sorted({8, 50, 400, coarse_n, *([mid_n] if mid_n else [])})
        models = {f"{n}": model_for(full.with_model(n_nodes=n, padding="none")) for n in nodes}
        models["400 padded"] = model_for(full.with_model(n_nodes=400, padding="spacing"))
        xs = rng.uniform(full.bounds.lower, full.bounds.upper, (4 * pop, 7))
        for name, m in models.items():
            for level, make in (("evaluate", python_call), ("compiled", compiled_call)):
                items.append((exp, f"{level}: value, {name}", make(m, xs, 1, False), 1))
                items.append((exp, f"{level}: value+gradient, {name}",
                              make(m, xs, 1, True), 1))
        cm = models[f"{coarse_n}"]
        for level, make in (("evaluate", python_call), ("compiled", compiled_call)):
            items.append((exp, f"{level}: batch of {pop} values per member, {coarse_n}",
                          make(cm, xs, pop, False), pop))
    reps = []
    for _, _, f, _ in items:  # compile, then a block of about BLOCK_S
        f(1)
        t = time.perf_counter()
        f(20)
        reps.append(max(1, int(BLOCK_S / max((time.perf_counter() - t) / 20, 1e-9))))
    times = np.empty((rounds, len(items)))
    for r in range(rounds):
        order = range(len(items)) if r % 2 else range(len(items) - 1, -1, -1)
        for i in order:
            f, k = items[i][2], reps[i]
            t = time.perf_counter()
            f(k)
            times[r, i] = (time.perf_counter() - t) / (k * items[i][3])
    out: dict[str, dict] = {e: {} for e in EXPERIMENTS}
    for i, (exp, name, _, _) in enumerate(items):
        v = 1e6 * times[:, i]
        out[exp][name] = dict(median_us=float(np.median(v)), p10_us=float(np.percentile(v, 10)),
                              p90_us=float(np.percentile(v, 90)), calls_per_block=reps[i])
    return out


# ------------------------------------------------------------ part 2: the evaluations
def _spied_de(best: list):
    """realtime's DE with a callback keeping its best member after each generation."""
    orig = realtime.differential_evolution

    def de(*args, callback=None, **kw):
        def keep(gen, pop, F, Fp):
            b, _ = best_worst(F, Fp, "feasibility")
            best.append((gen, pop[b].copy(), float(F[b]), float(Fp[b])))
        return orig(*args, callback=keep, **kw)
    return de


def _stub_de(x: np.ndarray, f: float, fp: float, gen: int):
    """A DE that returns ``x`` at once: the planner's later stages run from it."""
    def de(*args, **kw):
        return _result(x, f, fp, gen)
    return de


def _result(x, f, fp, gen) -> DEResult:
    return DEResult(x=x.copy(), f=f, fp=fp, feasible=fp == 0.0, generations=gen, nfev=0,
                    stop_reason="max_generations", elapsed=0.0, population=x[None, :],
                    population_f=np.array([f]), population_fp=np.array([fp]))


def _with_de(de, fn):
    orig = realtime.differential_evolution
    realtime.differential_evolution = de
    try:
        return fn()
    finally:
        realtime.differential_evolution = orig


def solves(study, preset, n_starts: int, deadline: float) -> tuple[list[dict], bool]:
    """One record per (experiment, start): t_calc, t_cpu, stages' evaluations, and the
    DE's evaluations to the plan's basin (None when not reached or past the deadline)."""
    optima = packaged_optima()
    pop = preset.settings["population"]
    rows, complete = [], True
    for i, x0 in enumerate(study.lhs_starts()[:n_starts]):
        for exp in EXPERIMENTS:  # interleaved: each start on the three experiments
            prob = study.problem(exp)
            seed = solver_seed(study.lhs_seed, exp, i)
            r = solve_preset(prob, preset, x0=x0, seed=seed)
            stages = {s.name: s.nfval for s in r.stages}
            stages["start"] = r.nfval - sum(stages.values())
            row = dict(experiment=exp, start=i, t_calc=r.t_calc, t_cpu=r.t_cpu, nfval=r.nfval,
                       success=r.success, objective=r.objective, stages=stages,
                       de_basin_evaluations=None, de_objective_evaluations=None)
            ref = optima.get(prob)
            if ref is not None:  # judged after the solve: the planner never saw it
                row["within_1pct_of_reference"] = bool(
                    quality(r.objective, r.success, ref)["quality"]["tau_1e-02"])
            if "coarse-de" in stages and r.success and time.perf_counter() < deadline:
                row.update(_basin(prob, preset, x0, seed, r, pop))
            elif "coarse-de" in stages and r.success:
                complete = False
            rows.append(row)
    return rows, complete


def _basin(prob, preset, x0, seed, r, pop: int) -> dict:
    # the Python DE has the generation callback; the compiled one is the same algorithm
    # and random stream (runners/backends/de_compiled.py), equal but for the last bits
    preset = dataclasses.replace(preset, settings={**preset.settings, "engine": "python"})
    best: list = []
    again = _with_de(_spied_de(best), lambda: solve_preset(prob, preset, x0=x0, seed=seed))
    assert abs(again.objective - r.objective) <= 1e-6 * abs(r.objective), \
        "the spied solve left the plan's path"
    tol = BASIN * abs(r.objective)
    inside = []
    for gen, x, f, fp in best:
        fin = _with_de(_stub_de(x, f, fp, gen),
                       lambda x=x: solve_preset(prob, preset, x0=x0, seed=seed))
        inside.append(bool(fin.success and abs(fin.objective - r.objective) <= tol))
    first = next((g for g in range(len(inside)) if all(inside[g:])), None)
    f_end = best[-1][2]
    near = [fp == 0.0 and abs(f - f_end) <= BASIN * abs(f_end) for _, _, f, fp in best]
    first_f = next(g for g in range(len(near)) if all(near[g:]))
    return dict(de_basin_evaluations=None if first is None else pop * (first + 1),
                de_objective_evaluations=pop * (first_f + 1),
                de_generations=len(best) - 1)


# ------------------------------------------------------------------ part 3: the floor
#: stage -> (the nodes setting of its model, the cost item): None is the full model.
STAGE_COST = {"start": (None, "value"), "coarse-de": ("coarse_nodes", "batch"),
              "mid-slsqp": ("mid_nodes", "value+gradient"), "slsqp": (None, "value+gradient")}


def stage_item(stage: str, settings: dict, level: str) -> str:
    nodes_key, kind = STAGE_COST[stage]
    nodes = "400 padded" if nodes_key is None else f"{settings[nodes_key]}"
    if kind == "batch":
        return f"{level}: batch of {settings['population']} values per member, {nodes}"
    return f"{level}: {kind}, {nodes}"


def floors(costs: dict, rows: list[dict], settings: dict) -> dict:
    """The floor [ms] per experiment and pooled, at both cost levels, from the minimum,
    the median and the largest evaluations, the DE's as run and as needed for the basin."""
    out = {}
    for group, exps in [(e, (e,)) for e in EXPERIMENTS] + [("exp1-3", EXPERIMENTS)]:
        rs = [r for r in rows if r["experiment"] in exps]
        stages = [s for s in STAGE_COST if any(s in r["stages"] for r in rs)]
        evals = {}
        for s in stages:
            v = [r["stages"][s] for r in rs if s in r["stages"]]
            evals[s] = dict(min=float(np.min(v)), median=float(np.median(v)),
                            max=float(np.max(v)))
        for key, name in (("de_basin_evaluations", "coarse-de to the basin"),
                          ("de_objective_evaluations", "coarse-de to 1 % of its final F")):
            v = [r[key] for r in rs if r.get(key) is not None]
            if v:
                evals[name] = dict(min=float(np.min(v)), median=float(np.median(v)),
                                   max=float(np.max(v)), solves=len(v))
        g: dict = dict(evaluations=evals, floor_ms={})
        for level in ("evaluate", "compiled"):
            cost = {s: float(np.mean([costs[e][stage_item(s, settings, level)]["median_us"]
                                      for e in exps])) for s in stages}
            g[f"cost_per_evaluation_us_{level}"] = cost
            for stat in ("min", "median", "max"):
                for de in ("as run", "to the basin"):
                    total = 0.0
                    for s in stages:
                        n = evals[s][stat]
                        if s == "coarse-de" and de == "to the basin":
                            n = evals.get("coarse-de to the basin", evals[s])[stat]
                        total += n * cost[s]
                    g["floor_ms"][f"{level}, {stat} evaluations, DE {de}"] = total / 1e3
        # each solve over its own floor: its stages' evaluations at the compiled costs
        own = [sum(n * g["cost_per_evaluation_us_compiled"][st] / 1e6
                   for st, n in r["stages"].items() if st in stages) for r in rs]
        g["per_evaluation_over_kernel"] = {
            clock: float(np.median([r[clock] / f for r, f in zip(rs, own) if f > 0]))
            for clock in ("t_calc", "t_cpu")}
        t = 1e3 * np.median([r["t_calc"] for r in rs])
        c = 1e3 * np.median([r["t_cpu"] for r in rs])
        g.update(t_calc_median_ms=float(t), t_cpu_median_ms=float(c), solves=len(rs),
                 ratio_t_calc_over_floor={k: float(t / v) for k, v in g["floor_ms"].items()},
                 ratio_t_cpu_over_floor={k: float(c / v) for k, v in g["floor_ms"].items()})
        out[group] = g
    return out


def node_slopes(costs: dict) -> dict:
    """cost = a + b N [us] per call (compiled, unpadded, the experiments' mean): the slope
    b from 50 to 400 nodes, the intercept a = cost(8) - 8 b (a least-squares line would be
    the 400-node point's alone); and the padding's factor at 400."""
    out = {}
    for kind in ("value", "value+gradient"):
        t = {n: float(np.mean([costs[e][f"compiled: {kind}, {n}"]["median_us"]
                               for e in EXPERIMENTS])) for n in (8, 50, 400)}
        b = (t[400] - t[50]) / 350.0
        pad = np.mean([costs[e][f"compiled: {kind}, 400 padded"]["median_us"] /
                       costs[e][f"compiled: {kind}, 400"]["median_us"] for e in EXPERIMENTS])
        out[kind] = dict(intercept_us=t[8] - 8 * b, per_node_us=b, at_us=t,
                         padded_over_unpadded_400=float(pad))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="realtime")
    ap.add_argument("--starts", type=int, default=30, help="LHS starts per experiment")
    ap.add_argument("--rounds", type=int, default=300, help="timed rounds per kernel figure")
    ap.add_argument("--max-seconds", type=float, default=1800.0,
                    help="stop the DE-basin analysis after this long")
    ap.add_argument("--json", help="write the figures here (with the machine)")
    args = ap.parse_args()
    if args.starts < 1 or args.rounds < 5:
        ap.error("--starts must be >= 1 and --rounds >= 5")
    t0 = time.perf_counter()
    study = load_study("paper-fuel")
    table = bench_presets(study)
    if args.preset not in table or table[args.preset].backend != "realtime":
        ap.error(f"--preset: a preset of the realtime backend, one of "
                 f"{sorted(k for k, p in table.items() if p.backend == 'realtime')}")
    preset = table[args.preset]
    warm_up(study.problem("exp3"))
    solve_preset(study.problem("exp3"), preset, seed=0)  # the stages' models and first calls
    costs = kernel_costs(study, preset, args.rounds)
    rows, complete = solves(study, preset, args.starts, t0 + args.max_seconds)
    settings = realtime.RealTime().settings(preset.settings)
    fl = floors(costs, rows, settings)
    slopes = node_slopes(costs)
    print(f"The floor of a plan: {args.preset}, paper-fuel LHS starts, {args.starts} a "
          f"experiment (Exp 1-3, fuel)")
    for e in EXPERIMENTS:
        for k, v in costs[e].items():
            print(f"  {e} {k:52s} {v['median_us']:9.2f} us (p10-p90 {v['p10_us']:.2f}-"
                  f"{v['p90_us']:.2f})")
    for k, v in slopes.items():
        print(f"  compiled {k}: {v['intercept_us']:.2f} us + {v['per_node_us']:.4f} us a node; "
              f"padded / unpadded at 400: {v['padded_over_unpadded_400']:.2f}")
    for g, v in fl.items():
        print(f"  {g}: {v['solves']} solves, t_calc median {v['t_calc_median_ms']:.2f} ms, "
              f"t_cpu {v['t_cpu_median_ms']:.2f} ms; per evaluation over the kernel "
              f"{v['per_evaluation_over_kernel']['t_calc']:.2f}x (t_cpu "
              f"{v['per_evaluation_over_kernel']['t_cpu']:.2f}x); evaluations "
              + ", ".join(f"{s} {e['min']:.0f}/{e['median']:.0f}/{e['max']:.0f}"
                          for s, e in v["evaluations"].items()))
        for k, f in v["floor_ms"].items():
            print(f"      floor ({k}) {f:7.3f} ms; t_calc / floor "
                  f"{v['ratio_t_calc_over_floor'][k]:6.1f}, t_cpu / floor "
                  f"{v['ratio_t_cpu_over_floor'][k]:6.1f}")
    if not complete:
        print(f"  the DE-basin analysis stopped at --max-seconds {args.max_seconds:g}")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(
            machine=machine(), preset=args.preset, settings=settings, starts=args.starts,
            rounds=args.rounds, basin_analysis_complete=complete, kernel_us=costs,
            # issue 41's target (<= 1.2x): a solve's t_calc over its own evaluations at the
            # bare compiled kernel's cost, the median over Exp 1-3 (t_cpu beside it)
            per_evaluation_over_kernel=fl["exp1-3"]["per_evaluation_over_kernel"]["t_calc"],
            per_evaluation_over_kernel_t_cpu=fl["exp1-3"]["per_evaluation_over_kernel"]["t_cpu"],
            node_slopes=slopes, floor=fl,
            solves=rows), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
