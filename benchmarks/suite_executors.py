"""The scenario suite on the process pool and on a Dask LocalCluster, 2 workers each.

Runs the whole packaged ``suite`` study (its IDTO runs, then its peer row) into a fresh
results root per executor, as ``idto-study run suite --executor KIND`` does (the same
engine calls with the same arguments), and reports per part and executor the wall
time, the tasks, and the per-task overhead

    overhead = (wall time x workers - sum of the tasks' own time) / tasks,

the time a worker slot spends on anything but a task (start-up, dispatch, result
transfer, the store). The designs of the two executors must agree (bit for bit on one
CPU). ``--keep DIR`` keeps the stores (DIR/process, DIR/dask).

``--executors`` and ``--parts`` run a subset (default: both executors, both parts).
``--pool-from DIR --pool-walls IDTO,PEERS`` takes the process pool's figures from the
kept stores of an earlier run of this script and the wall times it printed, instead of
running the pool again (the committed result was made so: the pool run, then the Dask
run of the IDTO part at another hour, nothing else running).

Usage: python benchmarks/suite_executors.py [--starts 20] [--keep DIR] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from idto_study.optima_file import study_optima
from idto_study.peers_file import load_peers_study
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.peers import run_peers
from idto_study.runners.studies.runs import run_study
from idto_study.study_file import load_study, resolve_study_path

KINDS = ("process", "dask")
PARTS = ("idto", "peers")


def _part(store: ResultStore, wall: float, workers: int, done: int) -> dict:
    recs = store.records()
    busy = sum(float(r.get("task_time", 0.0)) for r in recs)
    return dict(tasks=len(recs), new=done, wall_s=wall, busy_s=busy,
                overhead_ms_per_task=1e3 * (wall * workers - busy) / max(len(recs), 1))


def _path(root: Path, kind: str, part: str) -> Path:
    st = load_study("suite")
    return root / kind / (st.name if part == "idto" else st.peers) / "runs.sqlite"


def _designs(store: ResultStore) -> dict:
    return {r["key"]: r.get("x", r.get("z")) for r in store.records()}


def one(kind: str, starts: int | None, workers: int, root: Path,
        parts: tuple[str, ...] = PARTS) -> tuple[dict, dict]:
    st = load_study("suite")
    peers = load_peers_study(resolve_study_path(st.peers))
    out: dict = dict(executor=kind)
    designs: dict = {}
    go = {"idto": lambda s: run_study(st, s, starts=starts, workers=workers, executor=kind,
                                      progress=False, optima=study_optima(st)),
          "peers": lambda s: run_peers(peers, s, starts=starts, workers=workers,
                                       executor=kind, progress=False)}
    for name in parts:
        path = _path(root, kind, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        with ResultStore(path) as store:
            t0 = time.perf_counter()
            summary = go[name](store)
            out[name] = _part(store, time.perf_counter() - t0, workers, summary.done)
            designs.update(_designs(store))
        print(f"{kind:8s} {name:5s}: {out[name]['tasks']} tasks in {out[name]['wall_s']:.0f} s, "
              f"overhead {out[name]['overhead_ms_per_task']:.1f} ms/task", flush=True)
    return out, designs


def pool_from(root: Path, walls: list[float], workers: int) -> tuple[dict, dict]:
    """The process pool's round from the kept stores of an earlier run and its walls."""
    out: dict = dict(executor="process", from_kept_stores=str(root))
    designs: dict = {}
    for name, wall in zip(PARTS, walls):
        with ResultStore(_path(root, "process", name)) as store:
            recs = store.records()
            out[name] = _part(store, wall, workers, len(recs))
            designs.update(_designs(store))
    return out, designs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=None, help="the first N starts (default all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--executors", default="process,dask")
    ap.add_argument("--parts", default="idto,peers")
    ap.add_argument("--keep", type=Path, help="keep the stores in this (new) folder")
    ap.add_argument("--pool-from", type=Path, help="kept stores of an earlier pool run")
    ap.add_argument("--pool-walls", help="IDTO,PEERS wall times [s] that run printed")
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args()
    kinds = tuple(k for k in args.executors.split(",") if k)
    parts = tuple(p for p in args.parts.split(",") if p)
    if not set(kinds) <= set(KINDS) or not set(parts) <= set(PARTS) or not kinds or not parts:
        ap.error(f"--executors from {KINDS}, --parts from {PARTS}")
    if args.keep is not None and args.keep.exists():
        ap.error(f"--keep {args.keep}: exists; give a new folder")
    if (args.pool_from is None) != (args.pool_walls is None):
        ap.error("--pool-from and --pool-walls go together")
    rounds, designs = [], {}
    if args.pool_from is not None:
        res, designs["process"] = pool_from(args.pool_from,
                                            [float(w) for w in args.pool_walls.split(",")],
                                            args.workers)
        rounds.append(res)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for kind in kinds:
            res, designs[kind] = one(kind, args.starts, args.workers, root, parts)
            rounds.append(res)
    common = [p for p in parts if all(p in r for r in rounds)]
    same = None
    if {"process", "dask"} <= set(designs):
        keys = set(designs["process"]) & set(designs["dask"])
        same = bool(keys) and all(designs["process"][k] == designs["dask"][k] for k in keys)
    by = {r["executor"]: r for r in rounds}
    ratio = ({p: by["dask"][p]["wall_s"] / by["process"][p]["wall_s"] for p in common}
             if {"process", "dask"} <= set(by) else {})
    result = dict(study="suite", starts=args.starts or load_study("suite").starts,
                  workers=args.workers, rounds=rounds, wall_ratio_dask_over_pool=ratio,
                  identical_designs=same)
    print(f"dask / pool wall time by part: {ratio}; identical designs: {same}")
    if args.json:
        from guard import machine, write_result  # benchmarks/guard.py: outputs
        result["machine"] = machine()
        write_result(args.json, json.dumps(result, indent=2))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
