"""The mission study's missions flown with no replan on time: the paper's planning speed.

The paper's planners took 22-32 s per plan (its Table 2), so with a 1 s replanning period
none of their replans would ever take over: the aircraft would fly its pre-flight plan,
however the obstacle and the wind turn out. This flies every mission of the mission
study that way (the pre-flight plan of each configuration under the autopilot, then no
replan; the study's ``no-replan`` baseline does the same with the real-time planner's
plan) and sets each flight beside the same configuration's replanning flight of the same
mission in the committed reference store (paired).

Usage: python benchmarks/open_loop.py [--configurations paper-hybrid,paper-ip]
       [--missions N] [--json benchmarks/open-loop-result.json]
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from idto_study.mission_file import load_mission_study
from idto_study.report.stats.intervals import wilson_interval
from idto_study.runners.backends.solve import warm_up
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.flight.closed_loop import fly, preset_planner
from idto_study.runners.flight.missions import make_missions
from idto_study.study_file import resolve_study_path

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--configurations", default="paper-hybrid,paper-ip")
    ap.add_argument("--closed", default=str(REPO / "results/reference/mission/runs.sqlite"),
                    help="the mission store with the closed-loop flights")
    ap.add_argument("--missions", type=int, default=None, help="the first N (default: all)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    study = load_mission_study(resolve_study_path("mission"))
    warm_up(study.problem)
    missions = make_missions(study.problem, study.spec)[:args.missions]
    never = replace(study.flight, replan=False)
    out = {}
    for c in args.configurations.split(","):
        preset = study.presets.get(c)
        if preset is None:
            raise SystemExit(f"--configurations: {c!r} is not in {study.path}")
        flights = []
        for m in missions:
            pre = preset_planner(preset)
            flights.append(fly(study.problem, m, settings=never, planner=pre, preflight=pre))
        with ResultStore(args.closed, readonly=True) as store:  # read last: it may be growing
            closed = {(r["configuration"], r["mission"]): r for r in store.records()}
        rows = []
        for m, opened in zip(missions, flights):
            ref = closed[(c, m.name)]
            rows.append(dict(mission=m.name, closed=bool(ref["success"]),
                             open=bool(opened["success"]), open_entered=bool(opened["entered_sphere"]),
                             open_miss=opened["goal_miss"], closed_miss=ref.get("goal_miss", np.nan),
                             open_departed=bool(opened.get("departed"))))
        n = len(rows)
        summary = {}
        for mode in ("closed", "open"):
            k = sum(r[mode] for r in rows)
            lo, hi = wilson_interval(k, n)
            summary[mode] = dict(success_pct=100 * k / n, ci=[100 * lo, 100 * hi])
        summary["open_entered_pct"] = 100 * np.mean([r["open_entered"] for r in rows])
        summary["open_departed_pct"] = 100 * np.mean([r["open_departed"] for r in rows])
        summary["goal_miss_median"] = dict(closed=float(np.nanmedian([r["closed_miss"] for r in rows])),
                                           open=float(np.median([r["open_miss"] for r in rows])))
        b = sum(r["closed"] and not r["open"] for r in rows)
        d = sum(r["open"] and not r["closed"] for r in rows)
        summary["paired"] = dict(only_closed=b, only_open=d,
                                 mcnemar_p=binomtest(b, b + d, 0.5).pvalue if b + d else 1.0)
        out[c] = dict(summary=summary, flights=rows)
        print(c, json.dumps(summary))
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(missions=len(missions), closed_store=args.closed,
                                                configurations=out), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
