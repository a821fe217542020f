"""The tracking autopilot and the compiled simulator: targets, departures, agreement, speed.

1. Targets (issue 23), on the exp3 path with no replanning: the goal miss in a 1 m/s
   steady wind, and in 3 m/s plus sigma = 1 m/s gusts, over ``--seeds`` gust seeds.
2. Departures in ``--nominal`` flights drawn from the mission generator (each in its own
   wind), no replanning.
3. The two simulators on the same missions (replans at a fixed latency): the largest gap
   between their flown paths, calm and in the same gusts.
4. Cost of the simulation per flight, the planning left out (the flight's wall time less
   its pre-flight plan and its replans' solves), fast against Drake, interleaved.

Usage: python benchmarks/autopilot.py [--nominal 1000] [--seeds 20] [--agree 5]
       [--json benchmarks/autopilot-result.json]
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np
from guard import machine  # benchmarks/guard.py (scripts run from benchmarks/)
from scipy.stats import beta

from idto_study.formulations.plant import Gusts
from idto_study.mission_file import load_mission_study
from idto_study.runners.backends.solve import warm_up
from idto_study.runners.flight.closed_loop import fly
from idto_study.runners.flight.missions import MissionSpec, make_missions
from idto_study.study_file import resolve_study_path


def _sim_ms(rec: dict, wall: float) -> float:
    solve = rec["preflight"]["t_calc"] + sum(e.get("measured", 0.0) for e in rec["replans"])
    return 1e3 * (wall - solve)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nominal", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--agree", type=int, default=5)
    ap.add_argument("--json")
    args = ap.parse_args()
    st = load_mission_study(resolve_study_path("mission"))
    warm_up(st.problem)
    pre = st.presets["realtime"]
    no = replace(st.flight, replan=False)
    m0 = make_missions(st.problem, st.spec)[0]
    out: dict = {"machine": machine()}

    targets = {}
    cases = (("1 m/s steady", (1.0, 0, 0), 0.0), ("1 m/s + the mission's 0.5 m/s gusts", (1.0, 0, 0), 0.5),
             ("3 m/s + 1 m/s gusts", (3.0, 0, 0), 1.0))
    for name, steady, sigma in cases:
        miss, dep = [], 0
        for k in range(args.seeds):
            m = replace(m0, gusts=Gusts(steady, sigma, m0.gusts.length), gust_seed=m0.gust_seed + k)
            r = fly(st.problem, m, pre, no)
            miss.append(r["goal_miss"])
            dep += r["departed"]
        targets[name] = dict(seeds=args.seeds, miss_median=float(np.median(miss)),
                             miss_max=float(np.max(miss)), departed=dep)
        print(f"target {name}: goal miss median {np.median(miss):.3f} m, max {np.max(miss):.3f} m "
              f"over {args.seeds} gust seeds; departed {dep}")
    out["targets"] = targets

    spec = MissionSpec(**{**st.spec.__dict__, "random": args.nominal, "wind_seeds": 1, "seed": 4242})
    ms = make_missions(st.problem, spec)[1:args.nominal + 1]
    dep, miss, ms_fast = 0, [], []
    for m in ms:
        t0 = time.perf_counter()
        r = fly(st.problem, m, pre, no)
        ms_fast.append(_sim_ms(r, time.perf_counter() - t0))
        dep += r["departed"]
        miss.append(r["goal_miss"])
    hi = float(beta.ppf(0.95, dep + 1, len(ms) - dep)) if dep < len(ms) else 1.0
    out["departures"] = dict(flights=len(ms), departed=dep, upper_95=hi,
                             miss_median=float(np.median(miss)), miss_p95=float(np.percentile(miss, 95)))
    print(f"departures: {dep} of {len(ms)} nominal flights (one-sided 95 % upper bound "
          f"{1000 * hi:.1f} per 1,000); goal miss median {np.median(miss):.3f} m, p95 "
          f"{np.percentile(miss, 95):.3f} m")

    fixed = replace(st.flight, latency="fixed:0.05")
    gaps, cost = {"calm": [], "gusts": []}, {"fast": [], "drake": []}
    for m in make_missions(st.problem, replace(st.spec, random=args.agree, wind_seeds=1))[:args.agree]:
        for kind, mm in (("calm", replace(m, gusts=Gusts())), ("gusts", m)):
            recs = {}
            for sim in ("fast", "drake"):  # interleaved: the same load for both
                t0 = time.perf_counter()
                recs[sim] = fly(st.problem, mm, pre, replace(fixed, simulator=sim))
                cost[sim].append(_sim_ms(recs[sim], time.perf_counter() - t0))
            a, b = (np.array(recs[s]["path"]["r"]) for s in ("fast", "drake"))
            gaps[kind].append(float(np.abs(a - b).max()) if a.shape == b.shape else float("inf"))
    out["agreement_m"] = {k: dict(max=float(np.max(v)), median=float(np.median(v))) for k, v in gaps.items()}
    out["simulation_ms_per_flight"] = {
        "fast_no_replan": dict(median=float(np.median(ms_fast)), p95=float(np.percentile(ms_fast, 95))),
        **{k: dict(median=float(np.median(v)), p95=float(np.percentile(v, 95))) for k, v in cost.items()}}
    ratio = np.array(cost["drake"]) / np.array(cost["fast"])
    out["drake_over_fast"] = dict(median=float(np.median(ratio)), min=float(ratio.min()))
    print(f"agreement fast/drake: calm max {max(gaps['calm']):.2e} m, gusts max "
          f"{max(gaps['gusts']):.2e} m ({args.agree} missions, replans at 0.05 s)")
    print(f"simulation per flight (planning left out): fast {np.median(ms_fast):.1f} ms median "
          f"(p95 {np.percentile(ms_fast, 95):.1f}) with no replan; with replans fast "
          f"{np.median(cost['fast']):.1f} ms, drake {np.median(cost['drake']):.0f} ms "
          f"(ratio {np.median(ratio):.0f}x)")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(out, indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
