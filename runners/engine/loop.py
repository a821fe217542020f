"""The one task engine: every study kind's tasks claimed, executed and stored the same way.

A study (paper-like runs, ablation points, mission flights) is a list of plain-dict
tasks and a :class:`TaskKind`, which says how to execute one task in a worker, how to key
and describe it in the store, and what its hard time limit is. :func:`run_tasks` is the
only loop that hands tasks to an executor (:mod:`runners.engine.executors`,
:mod:`runners.engine.dask_cluster`) and puts their records into a
:class:`~runners.engine.store.ResultStore`, so every kind gets the same guarantees:

* **resume**: a task already stored (with the same inputs) is skipped, decided as each
  task is handed out, so a task another process stored meanwhile is not repeated;
* **shared work**: before a task starts it is *claimed* in the store
  (:meth:`~runners.engine.store.ResultStore.claim`, with this process's pid and a heartbeat
  beaten every :data:`HEARTBEAT` s); a second process on the same store skips claimed
  tasks and does the rest; the claim of a dead process is stale and taken over;
* **hard limits**: every task has a finite wall-clock limit
  (:func:`runners.engine.executors.hard_limit`), enforced from outside the task;
* **faults**: a task that crashes, hangs or loses its worker gives a failed record;
* **no duplicates**: a run both processes finished (a stale claim taken over) is stored
  once (the store's primary key), counted as ``raced``.
"""
from __future__ import annotations

import contextlib
import importlib.util
import os
import socket
import threading
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from tqdm import tqdm

from idto_study.formulations.extras import install_hint
from idto_study.formulations.problem import Problem
from idto_study.runners.engine.executors import (
    DEFAULT_GRACE,
    Executor,
    ExecutorError,
    InlineExecutor,
    Progress,
    RunFn,
    Supervision,
    WorkerPool,
    check_interrupt,
    hard_limit,
)
from idto_study.runners.engine.names import EXECUTORS
from idto_study.runners.engine.store import ResultStore, beat_claims

Task = dict[str, Any]
__all__ = ["EXECUTORS", "Claims", "ExecutorError", "InputsChanged", "RunSummary", "Session", "StudyStatus",
           "TaskKind", "check_executor", "make_executor", "run_tasks", "session", "start_executor"]

#: Seconds between two heartbeats of a process's claims.
HEARTBEAT = 5.0
#: A claim whose heartbeat is older than this is stale [s] (its process is hung or on
#: another host that is gone).
STALE_AFTER = 60.0


class InputsChanged(ValueError):
    """Stored tasks of the slice were made with other inputs (names what changed)."""


@dataclass(frozen=True)
class TaskKind:
    """How one kind of task runs and is stored.

    ``execute(task, progress=None)`` runs in a worker (a module-level function: it is
    pickled) and returns ``{key, task, record}``, never raising; ``limit(task)`` is the
    task's own time limit [s] (None: the default), to which the grace is added;
    ``timed_out`` and ``lost`` make the records of a killed task and of one whose worker
    died; ``meta(task)`` is the flat store meta (without the identity, which the engine
    adds); ``finish(out)`` completes a record in the parent (the gaps of a run, from the
    reference optima that never reach a worker).
    """

    noun: str
    execute: RunFn
    key: Callable[[Task], str]
    limit: Callable[[Task], float | None]
    timed_out: Callable[[Task, Progress | None, float], dict]
    lost: Callable[[Task, str], dict]
    meta: Callable[[Task], dict[str, Any]]
    finish: Callable[[dict[str, Any]], dict[str, Any]] | None = None

    def supervision(self, grace: float = DEFAULT_GRACE) -> Supervision:
        return Supervision(lambda t: hard_limit(self.limit(t), grace), self.timed_out, self.lost)


@dataclass
class StudyStatus:
    """What ``status`` reports of a study slice: one line per group (stored, missing,
    stale), then the stored records that cannot be read, the tasks other processes are
    running now and the claims of processes that are gone."""
    lines: list[str] = field(default_factory=list)

    def claimed(self, store: ResultStore | None) -> StudyStatus:
        """Add what the store says beyond the groups: its damaged records (which a
        read-only store does not count as stored), the tasks another ``run`` is executing
        now (claimed by a live process, not yet stored) and the stale claims (their
        process is gone, or silent for :data:`STALE_AFTER` s: the next run takes them
        over, so they are not running)."""
        if store is None:
            return self
        damaged = store.damaged_keys()
        if damaged:
            more = f" and {len(damaged) - 3} more" if len(damaged) > 3 else ""
            self.lines.append(
                f"damaged: {_count(len(damaged), 'stored record')} cannot be read, counted as "
                f"missing: {', '.join(damaged[:3])}{more} -- fix: delete the rows and re-run "
                "them (report and export leave them out with --skip-damaged)")
        claims = store.claims(stale_after=STALE_AFTER)
        live = [c for c in claims.values() if not c["stale"]]
        gone = [c for c in claims.values() if c["stale"]]
        if live:
            self.lines.append(f"running now: {_count(len(live), 'task')} claimed by "
                              f"{_holders(live)}")
        if gone:
            self.lines.append(f"stale claims: {_count(len(gone), 'task')} claimed by "
                              f"{_holders(gone)}, whose process is gone (or silent for over "
                              f"{STALE_AFTER:g} s): not running; the next run takes them over")
        return self

    def text(self) -> str:
        return "\n".join(self.lines)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' if n != 1 else ''}"


def _holders(claims: list[dict[str, Any]]) -> str:
    """The processes holding ``claims``, as ``host:pid``."""
    return ", ".join(sorted({f"{c['host']}:{c['pid']}" for c in claims}))


@dataclass
class RunSummary:
    done: int = 0
    skipped: int = 0
    successes: int = 0
    wall_time: float = 0.0
    #: Stored tasks re-run because their inputs had changed (``rerun_changed``).
    rerun: int = 0
    #: Tasks another process stored first (ours discarded, not duplicated).
    raced: int = 0
    #: Tasks killed by the hard time limit.
    killed: int = 0
    #: Worker processes used.
    workers: int = 1
    #: Tasks left to another live process that had claimed them.
    claimed: int = 0

    def plus(self, other: RunSummary) -> RunSummary:
        """Two summaries of one command as one (a study and its companion, run in turn)."""
        return RunSummary(self.done + other.done, self.skipped + other.skipped,
                          self.successes + other.successes, self.wall_time + other.wall_time,
                          self.rerun + other.rerun, self.raced + other.raced,
                          self.killed + other.killed, max(self.workers, other.workers),
                          self.claimed + other.claimed)

    def line(self, name: str, noun: str = "run") -> str:
        """The one-line account a ``run`` command prints."""
        extra = "".join(f", {n} {what}" for n, what in (
            (self.rerun, "re-run because their inputs changed"),
            (self.raced, "stored first by another run"),
            (self.claimed, "left to another run that is doing them"),
            (self.killed, "killed by the hard time limit")) if n)
        # "new" and "already stored" apart: the table printed below shows both together
        return (f"{name}: {self.done} new {noun}{'s' if self.done != 1 else ''}, "
                f"{self.skipped} already stored, "
                f"{self.successes} of the new {noun}s succeeded{extra}; {self.workers} "
                f"worker{'s' if self.workers != 1 else ''}, wall time {self.wall_time:.1f} s")


#: The modules each executor needs beyond the package's own dependencies (optional extras).
EXECUTOR_MODULES = {"dask": ("dask", "distributed", "threadpoolctl")}
#: What a missing extra says (:func:`check_executor`, and the Dask executor itself).
DASK_MISSING = "the dask executor needs dask.distributed -- fix: " + install_hint("dask")
#: Seconds to wait for a scheduler before giving up (a wrong address fails in this time).
CONNECT_TIMEOUT = 10.0
#: Dask's scheduler port when an address names none.
DASK_PORT = 8786


def dask_start_error(scheduler: str | None, exc: BaseException) -> ExecutorError:
    """The one line of a Dask executor that could not start (on ``scheduler``, or a
    local cluster when None)."""
    where = f"the scheduler at {scheduler}" if scheduler else "a local Dask cluster"
    first = str(exc).splitlines()[0] if str(exc) else ""
    return ExecutorError(f"dask: could not start on {where} ({type(exc).__name__}: {first}) -- "
                         "fix: " + ("check the address and that the scheduler runs" if scheduler
                                    else "run with --executor process"))


def check_executor(kind: str, scheduler: str | None = None) -> None:
    """Refuse, cheaply, an executor that cannot start: an optional module not installed
    (its spec, not an import), or a TCP scheduler that takes no connection (one
    connection, closed at once). Called before a store is opened, so that a run that
    cannot start leaves no empty store behind. (A local cluster that fails to start can
    only be found by starting it.)

    Raises
    ------
    ExecutorError
        ``kind`` needs a module that is not installed (the message names the extra), or
        ``scheduler`` is unreachable.
    """
    if any(importlib.util.find_spec(m) is None for m in EXECUTOR_MODULES.get(kind, ())):
        raise ExecutorError(DASK_MISSING)
    if kind != "dask" or not scheduler or not scheduler.startswith(("tcp://", "tls://")):
        return
    host, _, port = scheduler.split("://", 1)[1].rpartition(":")
    if not host or not port.isdigit():  # no port: the whole rest is the host
        host, port = scheduler.split("://", 1)[1], str(DASK_PORT)
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT).close()
    except OSError as exc:
        raise dask_start_error(scheduler, exc) from None


def make_executor(workers: int, warm_up_problem: Problem, kind: str = "process", *,
                  supervision: Supervision, plugins: Iterable[str] = (),
                  scheduler: str | None = None) -> Executor:
    """An executor by kind: ``process`` (worker processes under the watchdog; one worker
    is the serial mode), ``inline`` (this process, no hard limit) or ``dask`` (a
    ``LocalCluster`` of ``workers`` processes, or the cluster at ``scheduler``)."""
    if workers < 1:
        raise ValueError(f"--workers must be >= 1; got {workers}")
    if kind == "inline":
        return InlineExecutor(warm_up_problem, plugins)
    if kind == "process":
        return WorkerPool(workers, warm_up_problem, supervision, plugins)
    if kind == "dask":
        # imported on demand: dask is an optional extra, and heavy to import
        from idto_study.runners.engine.dask_cluster import DaskExecutor
        return DaskExecutor(workers, warm_up_problem, supervision, plugins, scheduler=scheduler)
    raise ValueError(f"unknown executor {kind!r}; valid: {list(EXECUTORS)}")


class Claims:
    """This process's claims on a store, kept alive by a heartbeat thread until closed."""

    def __init__(self, store: ResultStore, *, heartbeat: float = HEARTBEAT,
                 stale_after: float = STALE_AFTER) -> None:
        self.store, self.stale_after = store, stale_after
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, args=(heartbeat,), daemon=True,
                                        name="idto-study-claims")
        self._thread.start()

    def take(self, key: str) -> bool:
        return self.store.claim(key, self.owner, stale_after=self.stale_after)

    def _beat(self, period: float) -> None:
        try:
            beat_claims(self.store.path, self.owner, self._stop, period)
        except Exception:  # noqa: BLE001 - a lost heartbeat only makes the claims stale
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2 * HEARTBEAT)
        try:
            self.store.release(self.owner)
        except Exception:  # noqa: BLE001 - a claim left behind goes stale with this process
            pass


def run_tasks(kind: TaskKind, tasks: Iterable[Task], store: ResultStore, executor: Executor, *,
              identities: dict[str, tuple[str, str, dict[str, Any]]], rerun: set[str],
              summary: RunSummary, claims: Claims, bar: Any,
              postfix: Callable[[RunSummary], str] | None = None) -> None:
    """Execute the tasks not yet stored (or in ``rerun``) and store each as it ends.

    ``identities`` maps a key to ``(input_hash, config_hash, configuration document)``; ``rerun``
    holds stored keys to replace. The summary and the progress bar are updated in place.
    """
    pending = _pending(kind, tasks, store, rerun, summary, claims, bar, executor.workers)
    for out in executor.map_unordered(kind.execute, pending):
        _store(kind, out, store, identities, rerun, summary, batch=claims.owner)
        if postfix is not None:
            bar.set_postfix_str(postfix(summary))
        bar.update(1)


def _pending(kind: TaskKind, tasks: Iterable[Task], store: ResultStore, rerun: set[str],
             s: RunSummary, claims: Claims, bar: Any, workers: int) -> Iterator[Task]:
    """The tasks still to run, decided as each is handed out: one stored meanwhile by
    another process is skipped, one it has claimed is left to it."""
    for t in tasks:
        check_interrupt()
        key = kind.key(t)
        if key not in rerun and store.has(key):
            s.skipped += 1
        elif not claims.take(key):
            s.claimed += 1
        else:
            t["workers"] = workers  # recorded with the task: how contended its timing was
            yield t
            continue
        bar.update(1)


def _store(kind: TaskKind, out: dict[str, Any], store: ResultStore,
           identities: dict[str, tuple[str, str, dict[str, Any]]], rerun: set[str],
           s: RunSummary, *, batch: str) -> None:
    t, key = out["task"], out["key"]
    rec = kind.finish(out) if kind.finish is not None else out["record"]
    rec["runner_pid"] = os.getpid()  # the process that ran the study (its workers: "pid")
    # The batch that timed the run (one per session: host, pid and a random part): a
    # t_calc comparison uses only runs of one batch (docs/results.md#verdicts).
    rec["batch"] = batch
    input_hash, config_hash, doc = identities[key]
    meta = dict(kind.meta(t), input_hash=input_hash, config_hash=config_hash)
    try:
        store.put(key, rec, meta=meta, inputs=doc, replace=key in rerun)
    except KeyError:  # another process finished it first (a stale claim taken over)
        s.raced += 1
        return
    s.rerun += key in rerun
    rerun.discard(key)
    s.done += 1
    s.successes += bool(rec.get("success"))
    s.killed += rec.get("native_status") == "killed" or rec.get("status") == "killed"


@dataclass
class Session:
    """What a study slice runs with: its executor, summary, progress bar and claims."""

    executor: Executor
    summary: RunSummary
    bar: Any
    claims: Claims


@contextlib.contextmanager
def session(kind: TaskKind, store: ResultStore, executor: Executor | str, n_todo: int,
            workers: int, warm_up_problem: Problem, environment: Callable[[int], dict], *,
            total: int, progress: bool = True, grace: float = DEFAULT_GRACE,
            plugins: Iterable[str] = (), scheduler: str | None = None) -> Iterator[Session]:
    """Start the executor, record the environment (``environment(workers)``) and open the
    progress bar and the claims; close all of them however the slice ends."""
    ex = start_executor(kind, executor, n_todo, workers, warm_up_problem, grace=grace,
                        plugins=plugins, scheduler=scheduler)
    bar = claims = None
    try:
        store.record_environment(environment(ex.workers))
        bar = tqdm(total=total, disable=not progress, unit=kind.noun, dynamic_ncols=True)
        claims = Claims(store)
        yield Session(ex, RunSummary(workers=ex.workers), bar, claims)
    finally:
        if bar is not None:
            bar.close()
        if claims is not None:
            claims.close()
        ex.close()


def start_executor(kind: TaskKind, executor: Executor | str, n_todo: int, workers: int,
                   warm_up_problem: Problem, *, grace: float = DEFAULT_GRACE,
                   plugins: Iterable[str] = (), scheduler: str | None = None) -> Executor:
    """The executor a study slice runs on: an executor given, or one of ``workers``
    processes (no more than there are tasks to do)."""
    if not isinstance(executor, str):
        return executor
    n = max(1, min(workers, n_todo))  # no idle workers to spawn
    return make_executor(n, warm_up_problem, executor, supervision=kind.supervision(grace),
                         plugins=plugins, scheduler=scheduler)
