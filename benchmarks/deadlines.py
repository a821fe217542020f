"""The real-time planner under a deadline: quality at 2, 5, 10 and 20 ms beside the unbounded planner.

For each objective (``fuel``: the paper-fuel study; ``paper``: Eq. 2 as printed, the paper
study) and each group (Exp 1, 2 and 3 from the study's first ``--starts`` LHS starts; Exp 4,
replanning Exp 3, from the successful Exp 2 paper-hybrid designs of the committed reference
store, ``results/reference/<study>``), every start is solved by the ``realtime`` preset
unbounded and with ``deadline_ms`` set to each of :data:`DEADLINES`, one after another
(interleaved, so a machine whose speed drifts hits every column alike).

Per (objective, group, deadline): the share feasible (the problem's judge, zeta_C = 1e-3),
the share within 1 % of the packaged best known (judged after the solve; the planner never
sees it), each with a Wilson interval, the median and p95 t_calc, and the share of solves
whose t_calc passed the deadline (the clock is read once a DE generation or SQP iteration,
and the returned design is judged after it, so a solve ends a little past its deadline).

Usage: python benchmarks/deadlines.py [--starts 30] [--objectives fuel,paper]
       [--json benchmarks/deadlines-result.json]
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

#: The deadlines judged (ms); None is the unbounded planner.
DEADLINES: tuple[float | None, ...] = (None, 2.0, 5.0, 10.0, 20.0)
STUDIES = {"fuel": "paper-fuel", "paper": "paper"}
REFERENCE = Path(__file__).resolve().parent.parent / "results" / "reference"


def replan_starts(study_name: str, n: int) -> list[tuple[int, np.ndarray]]:
    """The successful Exp 2 paper-hybrid designs of the committed store, by start index."""
    store = ResultStore(REFERENCE / study_name / "runs.sqlite", readonly=True)
    df = store.to_dataframe()
    sel = df[(df.experiment == "exp2") & (df.configuration == "paper-hybrid") & df.success
             & (df.ablation_label.fillna("") == "")].sort_values("start_index")
    return [(int(r.start_index), np.asarray(r.x, float)) for r in sel.itertuples()][:n]


def _one(problem, preset, x0, seed, ref, deadline) -> dict:
    p = preset if deadline is None else dataclasses.replace(
        preset, settings={**preset.settings, "deadline_ms": deadline})
    r = solve_preset(problem, p, x0=x0, seed=seed)
    q = quality(r.objective, r.success, ref)
    return dict(success=bool(r.success), within=bool(q["quality"]["tau_1e-02"]),
                t_calc=float(r.t_calc), status=str(r.status))


def _share(flags: list[bool]) -> tuple[float, list[float]]:
    k, n = int(sum(flags)), len(flags)
    ci = binomtest(k, n).proportion_ci(method="wilson")
    return 100 * k / n, [100 * ci.low, 100 * ci.high]


def part(objective: str, n: int) -> list[dict]:
    study = load_study(STUDIES[objective])
    preset = study.presets["realtime"]
    optima = packaged_optima()
    warm_up(study.problem("exp3"))
    lhs = list(enumerate(study.lhs_starts()[:n]))
    groups = {e: (study.problem(e), lhs) for e in ("exp1", "exp2", "exp3")}
    groups["exp4"] = (study.problem("exp3"), replan_starts(study.name, n))
    rows = []
    for group, (prob, starts) in groups.items():
        ref = optima.get(prob)
        got: dict[float | None, list[dict]] = {d: [] for d in DEADLINES}
        for i, x0 in starts:
            seed = solver_seed(study.lhs_seed, group, i)
            for d in DEADLINES:
                got[d].append(_one(prob, preset, x0, seed, ref, d))
        for d, runs in got.items():
            t = 1e3 * np.array([r["t_calc"] for r in runs])
            feas, feas_ci = _share([r["success"] for r in runs])
            within, within_ci = _share([r["within"] for r in runs])
            rows.append(dict(
                objective=objective, group=group, deadline_ms=d, runs=len(runs),
                feasible_pct=feas, feasible_ci=feas_ci, within_1pct_pct=within,
                within_1pct_ci=within_ci, t_calc_median_ms=float(np.median(t)),
                t_calc_p95_ms=float(np.percentile(t, 95)),
                past_deadline_pct=None if d is None else 100 * float(np.mean(t > d)),
                statuses={s: sum(r["status"] == s for r in runs)
                          for s in sorted({r["status"] for r in runs})}))
    return rows


def markdown(rows: list[dict]) -> str:
    """The deadline table as docs/results.md prints it."""
    out = ["| objective | group | deadline | feasible % [95 % CI] | within 1 % [95 % CI] | "
           "median t_calc | p95 | past deadline |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        d = "none" if r["deadline_ms"] is None else f"{r['deadline_ms']:g} ms"
        past = "" if r["past_deadline_pct"] is None else f"{r['past_deadline_pct']:.0f} %"
        out.append(f"| {r['objective']} | {r['group']} | {d} | {r['feasible_pct']:.0f} "
                   f"[{r['feasible_ci'][0]:.0f}, {r['feasible_ci'][1]:.0f}] | "
                   f"{r['within_1pct_pct']:.0f} [{r['within_1pct_ci'][0]:.0f}, "
                   f"{r['within_1pct_ci'][1]:.0f}] | {r['t_calc_median_ms']:.2f} ms | "
                   f"{r['t_calc_p95_ms']:.2f} ms | {past} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=30)
    ap.add_argument("--objectives", default="fuel,paper", help="fuel, paper or fuel,paper")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    objectives = args.objectives.split(",")
    if args.starts < 1 or not set(objectives) <= set(STUDIES):
        ap.error("--starts must be >= 1, --objectives from fuel,paper")
    rows = [r for o in objectives for r in part(o, args.starts)]
    print(markdown(rows))
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(machine=machine(), starts=args.starts,
                                                deadlines_ms=DEADLINES[1:], rows=rows,
                                                markdown=markdown(rows)), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
