"""A Dask executor: a study's runs on a ``dask.distributed`` cluster, same contract as the pool.

``DaskExecutor(workers, ...)`` starts a ``LocalCluster`` of ``workers`` single-threaded
worker processes on this machine; ``scheduler="tcp://HOST:PORT"`` connects to a cluster
that already runs (``dask scheduler`` + ``dask worker``, or dask-jobqueue on SLURM). The
client (this process) writes every finished run to the store, so resume, run identity and
the store's one-row-per-run guarantee are the pool's. Dask itself re-runs a task whose
worker was lost (and gives up after ``distributed.scheduler.allowed-failures``); only
the result that reaches the client is stored, so a retried run still makes one row.

The hard time limit is enforced from the client: each run reports its start and, at
most twice a second, its best design as worker events; a run past its limit is
cancelled and its worker restarted by its nanny (so the next runs are not stuck behind
it), and the run is recorded as ``time_limit`` with the best design it reported.
"""
from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
import uuid
from collections.abc import Iterable
from typing import Any

import numpy as np

from idto_study.formulations.problem import Problem
from idto_study.runners.engine.executors import (
    ATTEMPTS,
    ExecutorError,
    Progress,
    RunFn,
    Supervision,
    Task,
    setup_worker,
)
from idto_study.runners.engine.loop import CONNECT_TIMEOUT, DASK_MISSING, dask_start_error

try:  # optional: the dask extra (formulations.extras)
    import dask
    import distributed
    import threadpoolctl
    from distributed import Client, LocalCluster, WorkerPlugin, get_worker
except ImportError:  # pragma: no cover - exercised by the missing-extra test
    distributed = None
    WorkerPlugin = object

TOPIC = "idto-study"
#: What a nanny sets in its worker's environment. Dask's default pins OpenBLAS, MKL and
#: OpenMP to one thread (undone for the BLAS by the worker plugin, see _Setup) and trims
#: malloc after 64 KiB (measured slower here): the workers of our LocalCluster get this
#: process's environment unchanged instead.
WORKER_ENVIRON: dict[str, Any] = {}
#: Seconds between two progress events of one run.
PROGRESS_PERIOD = 0.5
log = logging.getLogger(__name__)


def blas_threads() -> int | None:
    """The BLAS thread count of this process (None if no BLAS library is loaded)."""
    counts = [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    return max(counts) if counts else None


class _Setup(WorkerPlugin):
    """Per-worker set-up, as the pool's: plugins, warm model, own scratch folder, and the
    client's BLAS thread count (scipy's SLSQP, in the realtime planner, changes in its
    last bits with it; a dask nanny pins it to 1 by default)."""

    name = "idto-study-setup"

    def __init__(self, problem: Problem, plugins: tuple[str, ...], local: bool,
                 blas: int | None) -> None:
        self.problem, self.plugins, self.local, self.blas = problem, plugins, local, blas

    def setup(self, worker: Any) -> None:
        # A LocalCluster's workers are children of this client: they die with it.
        setup_worker(self.problem, self.plugins, parent_pid=os.getppid() if self.local else None,
                     own_scratch=True)
        if self.blas is not None:
            self._limits = threadpoolctl.threadpool_limits(self.blas, user_api="blas")


def _run_on_worker(fn: RunFn, task: Task, token: str) -> dict:
    worker = get_worker()
    worker.log_event(TOPIC, {"kind": "start", "token": token, "worker": worker.address})
    last = [0.0]

    def progress(x: np.ndarray, objective: float, feasible: bool, nfval: int) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_PERIOD:
            last[0] = now
            worker.log_event(TOPIC, {"kind": "best", "token": token, "x": [float(v) for v in x],
                                     "objective": float(objective), "feasible": bool(feasible),
                                     "nfval": int(nfval)})

    return fn(task, progress=progress)


class DaskExecutor:
    """Runs on a Dask cluster (a local one by default); see the module docstring."""

    def __init__(self, workers: int, warm_up_problem: Problem, supervision: Supervision,
                 plugins: Iterable[str] = (), *, scheduler: str | None = None,
                 poll: float = 0.2) -> None:
        if distributed is None:
            raise ExecutorError(DASK_MISSING)
        self.supervision, self._poll = supervision, poll
        self._cluster = None
        self.client = None
        try:
            self._start(workers, warm_up_problem, tuple(plugins), scheduler)
        except Exception as exc:  # noqa: BLE001 - any failure to start is one line, exit 2
            self.close()
            raise dask_start_error(scheduler, exc) from None
        self._lock = threading.Lock()
        self._started: dict[str, tuple[float, str]] = {}
        self._best: dict[str, Progress] = {}
        self.client.subscribe_topic(TOPIC, self._event)

    def _start(self, workers: int, warm_up_problem: Problem, plugins: tuple[str, ...],
               scheduler: str | None) -> None:
        if scheduler:
            self.client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        else:
            # as the pool: a run whose worker dies is tried ATTEMPTS times in all
            with dask.config.set({"distributed.scheduler.allowed-failures": ATTEMPTS - 1,
                                  # one run per worker at a time, as in the pool
                                  "distributed.scheduler.worker-saturation": 1.0,
                                  "distributed.nanny.pre-spawn-environ": WORKER_ENVIRON}):
                self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                             processes=True, dashboard_address=None,
                                             silence_logs=logging.CRITICAL)
            self.client = Client(self._cluster, timeout=CONNECT_TIMEOUT)
        self.client.register_plugin(_Setup(warm_up_problem, plugins, scheduler is None,
                                           blas_threads()), name=_Setup.name)
        n = len(self.client.scheduler_info().get("workers", {}))
        if scheduler and not n:
            raise RuntimeError("the scheduler has no workers")
        self.workers = n if scheduler else workers

    def _event(self, event: Any) -> None:
        _, msg = event
        with self._lock:
            if msg["kind"] == "start":
                self._started[msg["token"]] = (time.monotonic(), msg["worker"])
            elif msg["kind"] == "best":
                self._best[msg["token"]] = Progress(np.asarray(msg["x"], float), msg["objective"],
                                                    msg["feasible"], msg["nfval"])

    def map_unordered(self, fn, tasks):
        sup = self.supervision
        todo = iter(tasks)
        running: dict[Any, tuple[Task, str, int]] = {}
        retry: list[tuple[Task, int]] = []
        exhausted = False
        try:
            while True:
                # A short queue: each run is decided (stored meanwhile?) just before it goes.
                while (retry or not exhausted) and len(running) < 2 * max(self.workers, 1):
                    if retry:
                        t, attempt = retry.pop()
                    else:
                        t, attempt = next(todo, None), 1
                        if t is None:
                            exhausted = True
                            break
                    token = uuid.uuid4().hex
                    fut = self.client.submit(_run_on_worker, fn, t, token, key=f"run-{token}",
                                             pure=False)
                    running[fut] = (t, token, attempt)
                if not running:
                    return
                with contextlib.suppress(distributed.TimeoutError, TimeoutError):
                    distributed.wait(list(running), timeout=self._poll,
                                     return_when="FIRST_COMPLETED")
                for fut in [f for f in running if f.done()]:
                    t, token, attempt = running.pop(fut)
                    self._forget(token)
                    if fut.status == "finished":
                        yield fut.result()
                    elif fut.status == "error" or attempt >= ATTEMPTS:
                        yield sup.lost(t, f"dask: {fut.exception()!r}")
                    else:  # cancelled under us (its worker was restarted): again
                        retry.append((t, attempt + 1))
                now = time.monotonic()
                for fut, (t, token, _) in list(running.items()):
                    with self._lock:
                        start = self._started.get(token)
                    if start is not None and now - start[0] > sup.limit(t):
                        running.pop(fut)
                        fut.cancel()
                        best = self._forget(token)
                        self._restart(start[1])
                        yield sup.timed_out(t, best, now - start[0])
        finally:
            for fut in running:
                fut.cancel()

    def _forget(self, token: str) -> Progress | None:
        with self._lock:
            self._started.pop(token, None)
            return self._best.pop(token, None)

    def _restart(self, address: str) -> None:
        """Restart the worker stuck in a killed run (its nanny starts a fresh process), in
        the background: the watchdog goes on watching the other runs meanwhile."""
        def restart() -> None:
            try:
                self.client.restart_workers([address], timeout=120)
            except Exception as exc:  # e.g. a worker without a nanny: say so, go on
                log.warning("could not restart dask worker %s (%s); its slot stays busy",
                            address, exc)
        threading.Thread(target=restart, daemon=True).start()

    def close(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
