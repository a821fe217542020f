"""Does a second worker inflate a run's own time? t_calc (wall) and t_cpu with 1 and 2 workers.

Runs a slice of the paper-fuel study (the first ``--starts`` LHS starts of every
experiment and configuration) into a fresh store with the process pool, once with one
worker and once with two, alternating the order over ``--repeat`` rounds. Every run is
in both stores (the same key), so each run gives a paired ratio: its t_calc with two
workers over its t_calc with one, and the same for t_cpu (the solving thread's CPU time).
The figures: the geometric mean of those ratios with a 95 % bootstrap interval (over the
runs), the total wall time of each pass (what a second worker buys) and whether the
designs are identical (they must be: one process per run either way).

Usage: python benchmarks/workers.py [--starts 5] [--repeat 2] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from guard import machine  # benchmarks/guard.py (scripts run from benchmarks/)
from scipy.stats import bootstrap

from idto_study.optima_file import packaged_optima
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.runs import make_executor, run_study
from idto_study.study_file import load_study


def one(study, workers: int, starts: int, path: Path) -> tuple[float, dict]:
    store = ResultStore(path)
    t0 = time.perf_counter()
    ex = make_executor(workers, study.problem(study.experiments[0].scenario), "process",
                       plugins=study.plugins)
    run_study(study, store, starts=starts, progress=False, executor=ex,
              optima=packaged_optima())
    total = time.perf_counter() - t0
    recs = {r["key"]: r for r in store.records()}
    store.close()
    return total, recs


def geo_ratio(a: np.ndarray, b: np.ndarray) -> dict:
    """Geometric mean of a / b over paired runs, with its 95 % BCa bootstrap interval."""
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    lr = np.log(a[ok] / b[ok])
    ci = bootstrap((lr,), np.mean, confidence_level=0.95, n_resamples=2000,
                   random_state=0).confidence_interval
    return dict(runs=int(ok.sum()), ratio=float(np.exp(lr.mean())),
                ci=[float(np.exp(ci.low)), float(np.exp(ci.high))],
                median_ratio=float(np.exp(np.median(lr))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args()
    if args.starts < 1 or args.repeat < 1:
        ap.error("--starts and --repeat must be >= 1")
    study = load_study("paper-fuel")
    rounds, ratios = [], {"t_calc": [], "t_cpu": []}
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            recs = {}
            for w in ((1, 2) if i % 2 == 0 else (2, 1)):
                total, recs[w] = one(study, w, args.starts, Path(tmp) / f"r{i}w{w}.sqlite")
                rounds.append(dict(round=i, workers=w, runs=len(recs[w]), total_s=total))
                print(f"round {i} workers {w}: {len(recs[w])} runs in {total:.1f} s", flush=True)
            keys = sorted(recs[1].keys() & recs[2].keys())
            same &= all(recs[1][k]["x"] == recs[2][k]["x"] for k in keys)
            for f in ratios:
                ratios[f].append(np.array([[recs[2][k].get(f, np.nan), recs[1][k].get(f, np.nan)]
                                           for k in keys], float))
    result = dict(machine=machine(), study="paper-fuel", starts=args.starts, repeat=args.repeat,
                  rounds=rounds, identical_designs=bool(same))
    for f, parts in ratios.items():
        pairs = np.vstack(parts)
        result[f"{f}_two_over_one"] = geo_ratio(pairs[:, 0], pairs[:, 1])
    totals = {w: np.median([r["total_s"] for r in rounds if r["workers"] == w]) for w in (1, 2)}
    result["total_s_median"] = {str(w): float(v) for w, v in totals.items()}
    result["wall_speedup_two_workers"] = float(totals[1] / totals[2])
    for f in ratios:
        r = result[f"{f}_two_over_one"]
        print(f"{f}: 2 workers / 1 worker, geometric mean over {r['runs']} paired runs "
              f"{r['ratio']:.3f} [{r['ci'][0]:.3f}, {r['ci'][1]:.3f}], median {r['median_ratio']:.3f}")
    print(f"total wall time 1 worker / 2 workers: {result['wall_speedup_two_workers']:.2f}; "
          f"identical designs: {same}")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(result, indent=2))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
