"""The Dask executor with real processes: a LocalCluster, a killed worker, a killed
client, a ``dask scheduler`` / ``dask worker`` pair, and the hard time limit.

Each study is tiny; the designs must equal, bit for bit, those of the in-process
executor (the same code runs, only elsewhere).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from test_reliability import ENV, alive, n_rows, popen, rows, wait_for, write

from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.runs import make_executor, run_study
from idto_study.study_file import load_study

distributed = pytest.importorskip("distributed")

DASK = Path(sys.executable).parent / "dask"


def assert_same_designs(a: list[dict], b: list[dict]) -> None:
    ka, kb = {r["key"]: r for r in a}, {r["key"]: r for r in b}
    assert set(ka) == set(kb)
    for k in ka:
        np.testing.assert_array_equal(ka[k]["x"], kb[k]["x"], err_msg=k)
        assert (ka[k]["nfval"], ka[k]["status"], ka[k]["success"]) == \
            (kb[k]["nfval"], kb[k]["status"], kb[k]["success"]), k
        assert ka[k]["input_hash"] == kb[k]["input_hash"], k


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """exp1 x (fast-ip, fast-hybrid, realtime) x 3 starts, run in this process: the
    reference (realtime's SLSQP changes in its last bits with OpenBLAS's thread count,
    which a default dask nanny pins to 1)."""
    tmp = tmp_path_factory.mktemp("dask")
    path = write(tmp, ["fast-ip", "fast-hybrid", "realtime"], starts=3, name="dsk")
    store = ResultStore(tmp / "inline" / "runs.sqlite")
    run_study(load_study(path), store, progress=False, executor="inline")
    yield tmp, path, store.records()
    store.close()


def test_local_cluster_gives_the_same_designs(small, tmp_path):
    _, path, reference = small
    store = ResultStore(tmp_path / "runs.sqlite")
    s = run_study(load_study(path), store, workers=2, progress=False, executor="dask")
    assert (s.done, s.workers) == (9, 2)
    recs = store.records()
    assert len({r["pid"] for r in recs}) == 2  # both workers ran some
    assert_same_designs(recs, reference)


def test_a_worker_killed_mid_study_is_retried_once(small, tmp_path):
    _, path, reference = small
    study = load_study(path)
    store = ResultStore(tmp_path / "runs.sqlite")
    ex = make_executor(2, study.problem("exp1"), "dask")
    pids = ex.client.run(os.getpid)  # address -> pid
    killed: list[int] = []

    def killer() -> None:  # kill a worker while it is inside a run
        wait_for(lambda: n_rows(store.path) >= 1, what="a first row")
        addr = next(iter(pids))
        wait_for(lambda: bool(ex.client.processing().get(addr)), timeout=60,
                 what="a run on the worker")
        os.kill(pids[addr], signal.SIGKILL)
        killed.append(pids[addr])

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    s = run_study(study, store, progress=False, executor=ex)
    th.join(5)
    assert killed and s.done == 9
    recs = rows(store.path)
    assert len(recs) == 9 and all(r["native_status"] != "worker lost" for r in recs)
    assert_same_designs(recs, reference)


def test_resume_after_the_client_is_killed(small, tmp_path):
    tmp, path, reference = small
    db = tmp_path / "results" / "dsk" / "runs.sqlite"
    args = ("run", str(path), "--quiet", "--executor", "dask", "--workers", "2",
            "--results", str(tmp_path / "results"))
    proc = popen(tmp_path, *args)
    try:
        wait_for(lambda: n_rows(db) >= 1, what="a first row")
        workers = [int(p) for p in subprocess.run(
            ["ps", "-o", "pid=", "--ppid", str(proc.pid)], capture_output=True,
            text=True).stdout.split()]
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    n_killed = n_rows(db)
    assert 1 <= n_killed < 9
    # the cluster's worker processes went with their client
    wait_for(lambda: not any(alive(w) for w in workers), timeout=20, what="dask workers to die")
    again = subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=tmp_path, env=ENV,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert re.search(rf"\b{9 - n_killed} new runs?, {n_killed} already stored", again.stdout)
    assert_same_designs(rows(db), reference)


def test_scheduler_and_worker_processes(small, tmp_path):
    """A plain `dask scheduler` and `dask worker` pair, as on two machines."""
    _, path, reference = small
    sched_file = tmp_path / "scheduler.json"
    sched = subprocess.Popen([str(DASK), "scheduler", "--port", "0", "--no-dashboard",
                              "--scheduler-file", str(sched_file)], env=ENV, cwd=tmp_path,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        wait_for(sched_file.exists, timeout=60, what="the scheduler file")
        import json
        wait_for(lambda: "address" in json.loads(sched_file.read_text() or "{}"), timeout=30)
        address = json.loads(sched_file.read_text())["address"]
        # a default nanny: OpenBLAS pinned to one thread, which the worker plugin undoes
        worker = subprocess.Popen([str(DASK), "worker", address, "--nworkers", "2",
                                   "--nthreads", "1", "--no-dashboard"], env=ENV, cwd=tmp_path,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with distributed.Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        p = subprocess.run([sys.executable, "-m", "idto_study.cli", "run", str(path), "--quiet",
                            "--executor", "dask", "--scheduler", address, "--results",
                            str(tmp_path / "results")], cwd=tmp_path, env=ENV,
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        assert "2 workers" in p.stdout
        assert_same_designs(rows(tmp_path / "results" / "dsk" / "runs.sqlite"), reference)
    finally:
        for proc in (worker, sched):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()


def test_hung_solver_is_killed_on_dask_too(tmp_path):
    path = write(tmp_path, ["hang", "slow"], starts=2, name="dhang")
    s = run_study(load_study(path), ResultStore(tmp_path / "runs.sqlite"), workers=2,
                  progress=False, executor="dask", grace=1.0)
    assert (s.done, s.killed) == (4, 2)
    recs = rows(tmp_path / "runs.sqlite")
    hung = [r for r in recs if r["configuration"] == "hang"]
    assert all(r["status"] == "time_limit" and 2.0 <= r["t_calc"] < 60 for r in hung)
    assert all(r["status"] != "time_limit" for r in recs if r["configuration"] == "slow")
