"""The Dask executor against the process pool: one study, 2 workers each, in the same run.

Runs a slice of the paper-fuel study (the first ``--starts`` LHS starts of every
experiment and configuration) into a fresh store with each executor, alternating the
order over ``--repeat`` rounds. Per round and executor: the total time from creating
the executor to the last stored run (the pool spawns and warms its workers inside it,
the LocalCluster before the first run, so only the total compares), the part of it
before the runs, and the per-run overhead

    overhead = (total time x workers - sum of the runs' own time) / runs,

the time a worker slot spends on anything but a run (start-up, dispatch, result
transfer, the store), spread over the runs. The designs of the two executors must be
identical; the ratio of total times is the figure to quote (timings are noisy, ratios
in one run less so).

Usage: python benchmarks/executors.py [--starts 10] [--repeat 2] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from idto_study.optima_file import packaged_optima
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.runs import make_executor, run_study
from idto_study.study_file import load_study

KINDS = ("process", "dask")


def one(study, kind: str, starts: int, workers: int, folder: Path) -> tuple[dict, dict]:
    store = ResultStore(folder / f"{kind}.sqlite")
    t0 = time.perf_counter()
    ex = make_executor(workers, study.problem(study.experiments[0].scenario), kind,
                       plugins=study.plugins)
    startup = time.perf_counter() - t0
    s = run_study(study, store, starts=starts, progress=False, executor=ex,
                  optima=packaged_optima())
    total = time.perf_counter() - t0
    recs = store.records()
    busy = sum(r["task_time"] for r in recs)
    out = dict(executor=kind, runs=s.done, startup_s=startup, total_s=total,
               overhead_ms_per_run=1e3 * (total * workers - busy) / max(s.done, 1),
               successes=s.successes)
    designs = {r["key"]: r["x"] for r in recs}
    store.close()
    return out, designs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args()
    if args.starts < 1 or args.repeat < 1 or args.workers < 1:
        ap.error("--starts, --repeat and --workers must be >= 1")
    study = load_study("paper-fuel")
    rounds, same = [], True
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            designs = {}
            for kind in (KINDS if i % 2 == 0 else KINDS[::-1]):
                folder = Path(tmp) / f"round{i}"
                folder.mkdir(exist_ok=True)
                res, designs[kind] = one(study, kind, args.starts, args.workers, folder)
                res["round"] = i
                rounds.append(res)
                print(f"round {i} {kind:8s} runs {res['runs']}, before the runs "
                      f"{res['startup_s']:.1f} s, total {res['total_s']:.1f} s, overhead "
                      f"{res['overhead_ms_per_run']:.1f} ms/run", flush=True)
            same &= designs["process"] == designs["dask"]
    summary = {}
    for kind in KINDS:
        rs = [r for r in rounds if r["executor"] == kind]
        summary[kind] = {k: float(np.median([r[k] for r in rs]))
                         for k in ("startup_s", "total_s", "overhead_ms_per_run")}
        summary[kind]["total_s_range"] = [min(r["total_s"] for r in rs),
                                          max(r["total_s"] for r in rs)]
    ratios = [d["total_s"] / p["total_s"] for d, p in zip(
        [r for r in rounds if r["executor"] == "dask"],
        [r for r in rounds if r["executor"] == "process"])]
    result = dict(study="paper-fuel", starts=args.starts, workers=args.workers,
                  repeat=args.repeat, runs_per_executor=rounds[0]["runs"], rounds=rounds,
                  median=summary, total_ratio_dask_over_pool=float(np.median(ratios)),
                  total_ratio_range=[min(ratios), max(ratios)], identical_designs=bool(same))
    print(f"dask / pool total time: median {result['total_ratio_dask_over_pool']:.3f} "
          f"(rounds {min(ratios):.3f}-{max(ratios):.3f}); identical designs: {same}")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(result, indent=2))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
