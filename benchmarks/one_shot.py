"""A one-shot ``idto-study plan`` (a fresh process) against the same solve warm, in-process.

For each seed K of ``--runs``, interleaved: ``idto-study plan -e 3 --objective fuel
--preset PRESET --seed K --json`` in a fresh process (``fresh``); the same command in a
fresh process with :func:`runners.backends.base.prepare_preset` switched off (``fresh,
no prepare``: the planner's stage models and first calls inside the clock, as before
issue 41's item 5; ``--no-baseline`` skips it); and ``study.api.plan`` of the same
problem, preset and seed in this process, after a warm-up plan (``in-process``). The
seed draws the start and seeds the DE, so the three arms solve the same problem from the
same start and return the same design (checked). Figures: each arm's median t_calc and
t_cpu (the solving thread's CPU time, which a loaded machine disturbs less) with p10-p90,
and the ratios fresh / in-process of the medians (target: t_calc within 1.3).

Each fresh process has a timeout; the whole script has the hard limit of
benchmarks/guard.py.

Usage: python benchmarks/one_shot.py [--runs 16] [--preset realtime] [--no-baseline]
       [--json benchmarks/one_shot-result.json]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from idto_study.runners.engine.threads import pin_threads

pin_threads()  # before numpy loads, as the idto-study entry point does: the same iterates

import numpy as np  # noqa: E402
from guard import machine  # noqa: E402  benchmarks/guard.py (scripts run from benchmarks/)

from idto_study import api  # noqa: E402

TARGET = 1.3  # fresh / in-process, median t_calc
TIMEOUT = 300.0  # one fresh process [s] (a cold numba cache compiles for minutes)
#: A fresh process with prepare_preset switched off (the plan command as it was).
NO_PREPARE = ("import sys; from idto_study.runners.engine.threads import pin_threads; "
              "pin_threads(); import idto_study.api.solve as s; "
              "s.prepare_preset = lambda *a, **k: None; from idto_study.entry import main; "
              "sys.exit(main())")
ARMS = ("fresh", "fresh, no prepare", "in-process")


def command(preset: str, seed: int) -> list[str]:
    return ["plan", "-e", "3", "--objective", "fuel", "--preset", preset, "--seed",
            str(seed), "--json"]


def fresh(preset: str, seed: int, prepare: bool = True) -> dict:
    """One ``idto-study plan`` in a new process: its JSON and the process's wall time."""
    head = ([sys.executable, "-m", "idto_study"] if prepare
            else [sys.executable, "-c", NO_PREPARE])
    t = time.perf_counter()
    p = subprocess.run(head + command(preset, seed), capture_output=True, text=True,
                       timeout=TIMEOUT)
    wall = time.perf_counter() - t
    if p.returncode not in (0, 1):  # 1: an infeasible plan, still a plan
        raise RuntimeError(f"plan --seed {seed} exited {p.returncode}: {p.stderr.strip()}")
    doc = json.loads(p.stdout)
    return dict(t_calc=doc["t_calc"], t_cpu=doc["t_cpu"], x=doc["design"], process_s=wall)


def in_process(prob, preset, seed: int) -> dict:
    res, _, _ = api.plan(prob, preset, seed=seed)
    return dict(t_calc=res.t_calc, t_cpu=res.t_cpu, x=res.x)


def summary(runs: list[dict]) -> dict:
    out = {}
    for k in ("t_calc", "t_cpu"):
        v = 1e3 * np.array([r[k] for r in runs])
        out[f"{k}_median_ms"] = float(np.median(v))
        out[f"{k}_p10_p90_ms"] = [float(np.percentile(v, 10)), float(np.percentile(v, 90))]
    if "process_s" in runs[0]:
        out["process_median_s"] = float(np.median([r["process_s"] for r in runs]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16, help="seeds 1..RUNS, one of each arm")
    ap.add_argument("--preset", default="realtime")
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the fresh processes without prepare")
    ap.add_argument("--json", help="write the figures here (with the machine)")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    prob = api.problem("3", None, "fuel")
    preset = api.plan_preset(None, args.preset, {})
    in_process(prob, preset, 0)  # the warm-up: kernel, models, first calls
    arms = ARMS[::2] if args.no_baseline else ARMS
    runs: dict[str, list[dict]] = {a: [] for a in arms}
    for k in range(1, args.runs + 1):
        order = arms if k % 2 else arms[::-1]  # alternate which goes first
        for arm in order:
            r = (in_process(prob, preset, k) if arm == "in-process"
                 else fresh(args.preset, k, prepare=arm == "fresh"))
            runs[arm].append(dict(seed=k, **r))
    same = all(runs[a][i]["x"] == runs["in-process"][i]["x"] for a in arms
               for i in range(args.runs))
    table = {a: summary(v) for a, v in runs.items()}
    base = table["in-process"]
    ratios = {f"{a} / in-process": {k: table[a][f"{k}_median_ms"] / base[f"{k}_median_ms"]
                                    for k in ("t_calc", "t_cpu")}
              for a in arms if a != "in-process"}
    paired = {f"{a} / in-process": float(np.median(
        [r["t_cpu"] / b["t_cpu"] for r, b in zip(runs[a], runs["in-process"])]))
        for a in arms if a != "in-process"}
    met = ratios["fresh / in-process"]["t_calc"] <= TARGET
    print(f"idto-study plan -e 3 --objective fuel --preset {args.preset}, seeds 1..{args.runs}")
    for a, s in table.items():
        print(f"  {a:18s} t_calc median {s['t_calc_median_ms']:6.2f} ms (p10-p90 "
              f"{s['t_calc_p10_p90_ms'][0]:.2f}-{s['t_calc_p10_p90_ms'][1]:.2f}), t_cpu "
              f"median {s['t_cpu_median_ms']:6.2f} ms (p10-p90 {s['t_cpu_p10_p90_ms'][0]:.2f}"
              f"-{s['t_cpu_p10_p90_ms'][1]:.2f})")
    for name, r in ratios.items():
        print(f"  {name}: t_calc {r['t_calc']:.2f}, t_cpu {r['t_cpu']:.2f} (paired t_cpu "
              f"median {paired[name]:.2f})")
    print(f"  the same designs in every arm: {same}; target t_calc ratio <= {TARGET}: "
          f"{'met' if met else 'NOT met'}")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(dict(
            machine=machine(), preset=args.preset, runs=args.runs, command=command(
                args.preset, 0)[:-2] + ["--seed", "K", "--json"], arms=table, ratios=ratios,
            paired_t_cpu_ratio_median=paired, same_designs=same, target=TARGET, met=met,
            per_run={a: [{k: v for k, v in r.items() if k != "x"} for r in rs]
                     for a, rs in runs.items()}), indent=1))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
