"""The real-time planner against its targets, with paper-hybrid and paper-de in the same run.

Part 1, the study's problems: Exp 1-3 from the paper study's LHS starts, and Exp 4
(replanning Exp 3) from the successful Exp 2 paper-hybrid designs of this same run. For
each start the configurations run one after another (interleaved), so the speed-up
ratios (median t_calc of paper-hybrid or paper-de over realtime's) survive a machine
whose speed drifts. Quality: within 1 % of the packaged best known optimum.

Two planners: the ``realtime`` preset (the compiled planner: DE and SQP in numba) and
``realtime-slsqp`` (the planner before it: our Python DE and scipy's SLSQP), so the gain of
compiling is measured in the same run. Each planner's design is also judged on 2000
points of its path (the dense judge, :func:`formulations.audit.dense_judge`, after the
clock): the Exp 1-3 quality target asks for within 1 % *and* dense-feasible.

Part 2, held-out layouts the planners were never tuned on: ``--layouts`` obstacle fields
drawn from seed 20261218 (Exp 3's start and end; three spheres of radius 6-12 m placed
along the straight line with offsets of up to 15 m), each solved from ``--layout-starts``
LHS starts (seed 7) by both planners and, as the baseline, converged-ip. The best known of a
layout is the least feasible fuel any of those runs found; realtime's share within 1 % of
it is the figure (the baseline's own share beside it).

The result file records the machine (CPU model, cores), the commit and the versions.

Usage: python benchmarks/realtime.py [--starts 100] [--layouts 12] [--layout-starts 20]
       [--objectives fuel[,paper]] [--json benchmarks/realtime-result.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from guard import machine  # benchmarks/guard.py (scripts run from benchmarks/)
from scipy.stats import binomtest, qmc

from idto_study.formulations.audit import dense_judge
from idto_study.formulations.problem import Problem, Sphere
from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.preset_file import get_preset
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study

#: Issue 41's targets, written before the runs that judge them (fuel objective).
TARGETS = {"exp1-3": dict(within_dense_pct=99.0, median_ms=3.0, p95_ms=8.0, p99_ms=15.0,
                          speedup_vs_paper_de=60.0),
           "exp4": dict(within_pct=99.0, median_ms=1.0),
           "held-out": dict(within_pct=99.0)}
CONFIGS = ("realtime", "realtime-slsqp", "paper-hybrid", "paper-de")
PLANNERS = ("realtime", "realtime-slsqp")
LAYOUT_SEED, LAYOUT_LHS_SEED = 20261218, 7


def presets(study) -> dict:
    """The study's presets and the packaged ``realtime-slsqp`` (the planner before it)."""
    return {**study.presets, "realtime-slsqp": get_preset("realtime-slsqp")}


def _run(problem, preset, x0, seed, ref) -> dict:
    r = solve_preset(problem, preset, x0=x0, seed=seed)
    q = quality(r.objective, r.success, ref) if ref is not None else None
    # the dense judge after the clock, for the planners only (the paper's rows are baselines)
    dense = (bool(dense_judge(problem, r.x)["feasible"]) if preset.name in PLANNERS
             else None)
    return dict(x=r.x, success=r.success, objective=r.objective, t_calc=r.t_calc,
                nfval=r.nfval, gap=q["gap"] if q else None,
                within=bool(q["quality"]["tau_1e-02"]) if q else None, dense=dense,
                stages={s.name: s.time for s in r.stages})


def _interleaved(problem, presets, configs, starts, experiment, lhs_seed, ref):
    """{config: [run per start]}, the configurations alternating start by start."""
    out: dict[str, list] = {c: [] for c in configs}
    for i, x0 in starts:
        for c in configs:
            out[c].append(dict(start=i, **_run(problem, presets[c], x0,
                                                solver_seed(lhs_seed, experiment, i), ref)))
    return out


def _row(objective, group, config, runs):
    t = 1e3 * np.array([r["t_calc"] for r in runs])
    k = sum(r["within"] for r in runs)
    ci = binomtest(k, len(runs)).proportion_ci(method="wilson")
    kd = sum(bool(r["within"] and r["dense"]) for r in runs)
    ci_d = binomtest(kd, len(runs)).proportion_ci(method="wilson")
    ok = [r["gap"] for r in runs if r["success"]]
    stages = {}
    for name in {n for r in runs for n in r["stages"]}:
        v = [1e3 * r["stages"][name] for r in runs if name in r["stages"]]
        stages[name] = dict(runs=len(v), median_ms=float(np.median(v)))
    return dict(objective=objective, group=group, configuration=config, runs=len(runs),
                success_pct=100 * float(np.mean([r["success"] for r in runs])),
                within_1pct_pct=100 * k / len(runs),
                within_1pct_ci=[100 * ci.low, 100 * ci.high],
                within_dense_pct=(100 * kd / len(runs) if runs and runs[0]["dense"] is not None
                                  else None),
                within_dense_ci=[100 * ci_d.low, 100 * ci_d.high],
                gap_median_pct=100 * float(np.median(ok)) if ok else None,
                gap_max_pct=100 * float(np.max(ok)) if ok else None,
                t_calc_median_ms=float(np.median(t)), t_calc_p95_ms=float(np.percentile(t, 95)),
                t_calc_p99_ms=float(np.percentile(t, 99)),
                nfval_median=float(np.median([r["nfval"] for r in runs])), stages_ms=stages)


def study_part(objective: str, n_starts: int) -> list[dict]:
    study = load_study("paper-fuel" if objective == "fuel" else "paper")
    optima = packaged_optima()
    warm_up(study.problem("exp3"))
    lhs = list(enumerate(study.lhs_starts()[:n_starts]))
    groups: dict[str, dict[str, list]] = {c: {} for c in CONFIGS}
    for exp in ("exp1", "exp2", "exp3"):
        prob = study.problem(exp)
        runs = _interleaved(prob, presets(study), CONFIGS, lhs, exp, study.lhs_seed,
                            optima.get(prob))
        for c in CONFIGS:
            groups[c][exp] = runs[c]
    replans = [(r["start"], np.asarray(r["x"])) for r in groups["paper-hybrid"]["exp2"]
               if r["success"]]
    prob3 = study.problem("exp3")
    runs = _interleaved(prob3, presets(study), (*PLANNERS, "paper-hybrid"), replans, "exp4",
                        study.lhs_seed, optima.get(prob3))
    for c, v in runs.items():
        groups[c]["exp4"] = v
    rows = []
    for c in CONFIGS:
        rows.append(_row(objective, "exp1-3", c, [r for e in ("exp1", "exp2", "exp3")
                                                 for r in groups[c][e]]))
        rows.extend(_row(objective, e, c, runs) for e, runs in groups[c].items())
    return rows


def layouts(n: int, base: Problem) -> list[Problem]:
    """``n`` obstacle fields on Exp 3's start and end, from :data:`LAYOUT_SEED`."""
    rng = np.random.default_rng(LAYOUT_SEED)
    a, b = np.array(base.scenario.start), np.array(base.scenario.end)
    out = []
    while len(out) < n:
        spheres = []
        for f in np.sort(rng.uniform(0.15, 0.85, 3)):
            radius = float(rng.uniform(6.0, 12.0))
            centre = a + f * (b - a) + rng.uniform(-15.0, 15.0, 3)
            spheres.append(Sphere(tuple(map(float, centre)), radius))
        margin = base.limits.sphere_margin + 5.0  # start and end well clear of every sphere
        if all(min(np.linalg.norm(np.array(s.centre) - p) for p in (a, b)) > s.radius + margin
               for s in spheres):
            scen = dataclasses.replace(base.scenario, name=f"held-out-{len(out) + 1}",
                                       spheres=tuple(spheres))
            out.append(dataclasses.replace(base, scenario=scen))
    return out


def held_out_part(n_layouts: int, n_starts: int) -> dict:
    study = load_study("paper-fuel")
    base = study.problem("exp3")
    b = study.problem_file.bounds
    starts = list(enumerate(qmc.scale(qmc.LatinHypercube(d=7, seed=LAYOUT_LHS_SEED)
                                      .random(n_starts), b.lower, b.upper)))
    runs: dict[str, list] = {"realtime": [], "realtime-slsqp": [], "converged-ip": []}
    per_layout = []
    for k, prob in enumerate(layouts(n_layouts, base)):
        got = _interleaved(prob, presets(study), tuple(runs), starts, f"held-out-{k}", 7, None)
        best = min((r["objective"] for v in got.values() for r in v if r["success"]),
                   default=np.inf)
        for c, v in got.items():
            for r in v:
                r["gap"] = (r["objective"] - best) / abs(best) if r["success"] else None
                r["within"] = bool(r["success"] and r["gap"] <= 1e-2)
            runs[c].extend(v)
        per_layout.append(dict(layout=k + 1, spheres=[dataclasses.asdict(s) for s in
                                                      prob.scenario.spheres],
                               best_known=best, **{f"{c}_within_pct": 100 * float(np.mean(
                                   [r["within"] for r in v])) for c, v in got.items()}))
    return dict(rows=[_row("fuel", "held-out", c, v) for c, v in runs.items()],
                layouts=per_layout)


def _entry(pick: dict, objective: str, planner: str, group: str) -> dict:
    """A planner's figures in one group against the targets, with its speed-ups."""
    rt = pick[(objective, group, planner)]
    ratios = {c: pick[(objective, group, c)]["t_calc_median_ms"] / rt["t_calc_median_ms"]
              for c in ("paper-hybrid", "paper-de") if (objective, group, c) in pick}
    entry = dict(objective=objective, group=group, planner=planner,
                 success_pct=rt["success_pct"], within_1pct_pct=rt["within_1pct_pct"],
                 within_1pct_ci=rt["within_1pct_ci"], within_dense_pct=rt["within_dense_pct"],
                 within_dense_ci=rt["within_dense_ci"], median_ms=rt["t_calc_median_ms"],
                 p95_ms=rt["t_calc_p95_ms"], p99_ms=rt["t_calc_p99_ms"],
                 speedup_median=ratios)
    tgt = TARGETS.get(group) if objective == "fuel" else None
    if tgt is not None:
        got = dict(within_dense_pct=rt["within_dense_pct"], within_pct=rt["within_1pct_pct"],
                   median_ms=rt["t_calc_median_ms"], p95_ms=rt["t_calc_p95_ms"],
                   p99_ms=rt["t_calc_p99_ms"], speedup_vs_paper_de=ratios.get("paper-de"))
        entry["target"] = tgt
        entry["met"] = {k: (got[k] is not None and (got[k] >= v if k.startswith(("within", "speed"))
                                                    else got[k] <= v)) for k, v in tgt.items()}
    return entry


def linked_targets() -> dict:
    """The two targets other benchmarks measure, read from their committed results: the
    compiled planner's cost per counted evaluation over the bare kernel (``floor.py``,
    target <= 1.2x) and a one-shot ``idto-study plan`` over the in-process median
    (``one_shot.py``, target <= 1.3x). Missing files are said, not guessed."""
    here = Path(__file__).resolve().parent
    out = {}
    for name, file, key, target in (
            ("per_evaluation_over_kernel", "floor-result.json", "per_evaluation_over_kernel", 1.2),
            ("one_shot_over_in_process", "one_shot-result.json",
             ("ratios", "fresh / in-process", "t_calc"), 1.3)):
        path = here / file
        if not path.exists():
            out[name] = dict(target=target, met=None, why=f"{file} missing")
            continue
        value = json.loads(path.read_text())
        for k in (key,) if isinstance(key, str) else key:
            value = value.get(k) if isinstance(value, dict) else None
        out[name] = dict(target=target, value=value, source=file,
                         met=None if value is None else bool(value <= target))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=100)
    ap.add_argument("--layouts", type=int, default=12)
    ap.add_argument("--layout-starts", type=int, default=20)
    ap.add_argument("--objectives", default="fuel", help="fuel, paper or fuel,paper")
    ap.add_argument("--json", help="write the rows and the target table here")
    args = ap.parse_args()
    objectives = args.objectives.split(",")
    if min(args.starts, args.layout_starts) < 1 or args.layouts < 0 or not set(
            objectives) <= {"fuel", "paper"}:
        ap.error("--starts and --layout-starts must be >= 1, --layouts >= 0, "
                 "--objectives from fuel,paper")
    rows = [r for o in objectives for r in study_part(o, args.starts)]
    held = held_out_part(args.layouts, args.layout_starts) if args.layouts else None
    pick = {(r["objective"], r["group"], r["configuration"]): r
            for r in rows + (held["rows"] if held else [])}
    table = []
    for objective in objectives:
        for planner in PLANNERS:
            for group in ("exp1-3", "exp4", "exp3", "held-out"):
                if (objective, group, planner) in pick:
                    table.append(_entry(pick, objective, planner, group))
    for e in table:
        print(f"{e['objective']:5s} {e['group']:6s} {e['planner']}: within 1 % "
              f"{e['within_1pct_pct']:5.1f} % [{e['within_1pct_ci'][0]:.1f}, "
              f"{e['within_1pct_ci'][1]:.1f}], t_calc median {e['median_ms']:.2f} ms, p95 "
              f"{e['p95_ms']:.2f} ms, p99 {e['p99_ms']:.2f} ms; paper / planner median: "
              + ", ".join(f"{c} {v:.1f}x" for c, v in e["speedup_median"].items())
              + (f"; targets met: {e['met']}" if "met" in e else ""))
    for r in rows + (held["rows"] if held else []):
        print(f"  {r['objective']:5s} {r['group']:8s} {r['configuration']:13s} within 1 % "
              f"{r['within_1pct_pct']:5.1f} %  median {r['t_calc_median_ms']:8.2f} ms  p95 "
              f"{r['t_calc_p95_ms']:8.2f} ms  nFval {r['nfval_median']:6.0f}  stages "
              + ", ".join(f"{k} {v['median_ms']:.2f} ms" for k, v in r["stages_ms"].items()))
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(machine=machine(), starts=args.starts,
                                                table=table, linked=linked_targets(),
                                                rows=rows, held_out=held,
                                                layout_starts=args.layout_starts), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
