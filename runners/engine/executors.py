"""Executors: where a study's runs execute, under a watchdog that owns each run's time.

An executor takes run tasks and yields their results as they end. :class:`WorkerPool` is
the default (one worker process per ``--workers``, one run each at a time) and enforces
every run's hard wall-clock limit from outside the solver: a worker that overruns is
killed and replaced, and the run is recorded as ``time_limit`` with the best design it
reported. A worker that dies is replaced too; its run is retried once, then recorded as
``crashed``. Workers ignore Ctrl-C (the parent stops them: NLopt cannot swallow it),
die with the parent (Linux ``PR_SET_PDEATHSIG``), and keep their solver scratch files in
one folder per study run, removed when the run ends (or, if the parent was killed, by
the next run). :class:`InlineExecutor` runs in the calling process (for the library and
tests: no hard limit). The Dask executor (``runners.engine.dask_cluster``) has the same shape.
"""
from __future__ import annotations

import contextlib
import ctypes
import glob
import logging
import math
import multiprocessing as mp
import multiprocessing.spawn as mp_spawn
import os
import shlex
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Protocol

import numpy as np

from idto_study.formulations.problem import Problem
from idto_study.runners.backends.base import load_plugins
from idto_study.runners.backends.solve import warm_up
from idto_study.runners.engine.names import DEFAULT_GRACE
from idto_study.runners.engine.threads import THREAD_VARIABLES

#: The largest grace a user may give [s].
MAX_GRACE = 3600.0
#: The hard limit of a run whose preset sets no ``max_time`` [s].
DEFAULT_RUN_LIMIT = 600.0
#: No task's hard limit is longer than this [s] (one day), whatever its settings say.
MAX_RUN_LIMIT = 86400.0
#: Attempts of a run whose worker died under it (a killed or crashed process).
ATTEMPTS = 2
SCRATCH_PREFIX = "idto-study-"

RunFn = Callable[..., dict]

#: One unit of work of any task kind, as plain data (a run, a flight).
Task = dict[str, Any]


class ExecutorError(RuntimeError):
    """An executor could not start (a Dask scheduler unreachable, a cluster that failed,
    workers that die while starting); the message is one line."""


@dataclass(frozen=True)
class Supervision:
    """What an executor does about runs that overrun or lose their worker.

    ``limit(task)`` is the hard wall-clock limit [s]; ``timed_out(task, best, elapsed)``
    and ``lost(task, reason)`` make the records of a killed run and of a run whose
    worker died ``ATTEMPTS`` times.
    """

    limit: Callable[[Task], float]
    timed_out: Callable[[Task, Progress | None, float], dict]
    lost: Callable[[Task, str], dict]


@dataclass(frozen=True)
class Progress:
    """The best design a run has reported so far (its evaluator's best point)."""

    x: np.ndarray
    objective: float
    feasible: bool
    nfval: int


class Executor(Protocol):
    """Runs tasks, yielding results as they complete (any order)."""

    workers: int

    def map_unordered(self, fn: RunFn, tasks: Iterable[Task]) -> Iterator[dict]: ...
    def close(self) -> None: ...


def hard_limit(seconds: float | None, grace: float = DEFAULT_GRACE) -> float:
    """A task's hard wall-clock limit: its own limit ``seconds`` (None, NaN, infinite or
    not positive: :data:`DEFAULT_RUN_LIMIT`; at most :data:`MAX_RUN_LIMIT`) plus
    ``grace`` (clipped to [0, :data:`MAX_GRACE`]). Always finite: the validation of the
    files refuses such values first, and this is the watchdog's own guard."""
    ok = seconds is not None and math.isfinite(seconds) and seconds > 0
    base = min(float(seconds), MAX_RUN_LIMIT) if ok else DEFAULT_RUN_LIMIT
    g = grace if math.isfinite(grace) else DEFAULT_GRACE
    return base + min(max(g, 0.0), MAX_GRACE)


@contextlib.contextmanager
def in_process_limit(seconds: float, message: str, exit_code: int = 1) -> Iterator[None]:
    """A hard wall-clock limit for work done in this process (``plan``, ``fly``): past
    ``seconds`` a watchdog thread prints ``message`` (one line, to stderr) and ends the
    process with ``exit_code``, whatever the solver is doing (a C solver does not return
    to Python to be interrupted). Nothing is lost: such commands store nothing."""
    def expire() -> None:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.write(message + "\n")
            sys.stderr.flush()
        os._exit(exit_code)

    timer = threading.Timer(seconds, expire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


# ------------------------------------------------------------------- worker state
def setup_worker(problem: Problem, plugins: Iterable[str] = (), scratch_root: str | None = None,
                 parent_pid: int | None = None, own_scratch: bool = False) -> None:
    """A worker's one-off set-up: die with the parent (and then ignore Ctrl-C: the
    parent stops it), scratch files in the study run's folder (or, ``own_scratch``, a
    folder of this process that :func:`sweep_scratch` removes once it is gone), quiet
    drake, the study's backend plugins, the compiled model loaded (so t_calc is not a
    JIT load)."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
        with contextlib.suppress(ValueError):  # only the main thread may set handlers
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    if scratch_root is not None:
        os.makedirs(scratch_root, exist_ok=True)
        tempfile.tempdir = tempfile.mkdtemp(prefix=f"w{os.getpid()}-", dir=scratch_root)
    elif own_scratch:
        sweep_scratch()
        tempfile.tempdir = tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-")
    logging.getLogger("drake").setLevel(logging.CRITICAL)
    load_plugins(tuple(plugins))
    warm_up(problem)


def die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


class SharedBest:
    """Progress sink writing the best point into shared memory the parent can read after
    killing the worker: ``[seq, objective, feasible, nfval, x...]`` (seq odd = writing)."""

    def __init__(self, buf: Any) -> None:
        self.buf = buf

    def __call__(self, x: np.ndarray, objective: float, feasible: bool, nfval: int) -> None:
        b = self.buf
        b[0] += 1
        b[1], b[2], b[3] = objective, float(feasible), nfval
        b[4:4 + len(x)] = list(map(float, x))
        b[0] += 1

    @staticmethod
    def read(buf: Any) -> Progress | None:
        seq = buf[0]
        if seq == 0 or int(seq) % 2:
            return None
        x = np.array(buf[4:11], float)
        return Progress(x, float(buf[1]), bool(buf[2]), int(buf[3]))

    @staticmethod
    def reset(buf: Any) -> None:
        buf[0] = 0


# ------------------------------------------------------------------------ inline
class InlineExecutor:
    """In the calling process, one run at a time, no hard limit (library use, tests).

    Ctrl-C during a run is remembered even if the solver swallows it (NLopt turns it into
    a NaN design): the run's result is then discarded and the interrupt raised.
    """

    workers = 1

    def __init__(self, warm_up_problem: Problem, plugins: Iterable[str] = ()) -> None:
        logging.getLogger("drake").setLevel(logging.CRITICAL)
        load_plugins(tuple(plugins))
        with deferred_interrupt():  # numba loads its cache through ctypes callbacks
            warm_up(warm_up_problem)

    def map_unordered(self, fn, tasks):
        for t in tasks:
            check_interrupt()
            with _interrupt_guard() as hit:
                out = fn(t)
            if hit:
                raise KeyboardInterrupt
            yield out

    def close(self) -> None:
        pass


@contextlib.contextmanager
def _interrupt_guard() -> Iterator[list]:
    hit: list = []
    if threading.current_thread() is not threading.main_thread():
        yield hit
        return

    def handler(signum, frame):
        hit.append(signum)
        INTERRUPTED.set()
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield hit
    except KeyboardInterrupt:
        hit.append(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, old)


#: Set by a Ctrl-C (SIGINT) once seen, and never cleared: a library that catches the
#: KeyboardInterrupt (numba while loading its cache, NLopt in a callback) cannot make
#: the study go on, since the engine and the executors check it between tasks.
INTERRUPTED = threading.Event()


def note_interrupt(signum: int, frame: Any) -> None:
    """The SIGINT handler of a command: remember the interrupt, then raise it."""
    INTERRUPTED.set()
    raise KeyboardInterrupt


class Terminated(BaseException):
    """SIGTERM, raised so that the executors' clean-up (workers, scratch files) runs."""


def note_terminate(signum: int, frame: Any) -> None:
    """The SIGTERM handler of a command: ``kill PID`` cleans up as Ctrl-C does."""
    raise Terminated


@contextlib.contextmanager
def deferred_interrupt(check: bool = True) -> Iterator[None]:
    """Take a Ctrl-C only once the block ends: for code that calls back into Python from
    C, where a KeyboardInterrupt raised in the callback is swallowed with a traceback
    ("Exception ignored on calling ctypes callback", numba's JIT cache in llvmlite) and
    the study would go on. Inside, a Ctrl-C only sets :data:`INTERRUPTED`; with ``check``
    false the caller raises it later itself (:func:`check_interrupt`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, lambda signum, frame: INTERRUPTED.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if check:
        check_interrupt()


def check_interrupt() -> None:
    """Raise KeyboardInterrupt if a Ctrl-C has been seen (even one swallowed since)."""
    if INTERRUPTED.is_set():
        raise KeyboardInterrupt


#: The POSIX shell that starts a worker with SIGINT ignored (see :func:`deaf_python`).
SHELL = "/bin/sh"
#: Thread pools a worker's libraries would size to the machine, pinned to one thread
#: before Python loads them (unless already set; :mod:`runners.engine.threads`).
PIN_THREADS = "".join(f': "${{{v}:=1}}"; export {v}\n' for v in THREAD_VARIABLES)


def deaf_python(folder: str) -> str | None:
    """An executable, written into ``folder``, that starts this Python with SIGINT
    ignored: a shell that traps INT to nothing, pins the thread pools
    (:data:`THREAD_VARIABLES`), then execs ``sys.executable`` (an ignored signal stays
    ignored across exec, and Python then installs no KeyboardInterrupt handler). None
    without a POSIX shell.

    Workers start through it, so they never see a Ctrl-C, not even while they import
    (before, a Ctrl-C there printed the worker's traceback beside the parent's one line),
    and the parent never ignores SIGINT itself. It used to, for the length of each
    worker's start: on a busy machine that is seconds, and a Ctrl-C then was lost, twice
    in fresh-clone CI runs. Blocking SIGINT in the parent's main thread instead does not
    hold either: the kernel hands a process-directed signal to another thread (OpenBLAS's,
    the claims heartbeat), where the disposition is the ignore.
    """
    if sys.platform == "win32" or not os.path.exists(SHELL):
        return None
    with contextlib.suppress(OSError, AttributeError):
        if os.statvfs(folder).f_flag & os.ST_NOEXEC:  # nothing may run from there
            return None
    path = os.path.join(folder, "python-deaf-to-ctrl-c")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"#!{SHELL}\ntrap '' INT\n{PIN_THREADS}exec {shlex.quote(sys.executable)} \"$@\"\n")
    os.chmod(path, 0o700)
    return path


@contextlib.contextmanager
def started_through(ctx: Any, executable: str | None) -> Iterator[None]:
    """Processes of the spawn context ``ctx`` started in the block run ``executable``
    (:func:`deaf_python`) instead of ``sys.executable``."""
    if executable is None:
        yield
        return
    old = mp_spawn.get_executable()
    ctx.set_executable(executable)
    try:
        yield
    finally:
        ctx.set_executable(os.fsdecode(old))


# ------------------------------------------------------------------- worker pool
def _worker_main(conn, best, fn: RunFn, problem: Problem, plugins: tuple[str, ...],
                 scratch_root: str, parent_pid: int) -> None:
    setup_worker(problem, plugins, scratch_root, parent_pid)
    sink = SharedBest(best)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            break
        if task is None:
            break
        conn.send(("done", fn(task, progress=sink)))
    with contextlib.suppress(OSError):
        shutil.rmtree(tempfile.gettempdir(), ignore_errors=True)


class _Worker:
    def __init__(self, ctx, fn: RunFn, problem: Problem, plugins: tuple[str, ...],
                 scratch_root: str, executable: str | None) -> None:
        self.conn, child = ctx.Pipe()
        self.best = ctx.Array("d", 11, lock=False)
        self.proc = ctx.Process(target=_worker_main, daemon=True, args=(
            child, self.best, fn, problem, plugins, scratch_root, os.getpid()))
        with started_through(ctx, executable):  # the worker starts deaf to Ctrl-C
            self.proc.start()
        child.close()
        self.ready = False
        self.task: Task | None = None
        self.started = 0.0
        self.attempt = 0

    def send(self, task: Task, attempt: int) -> None:
        SharedBest.reset(self.best)
        self.task, self.attempt, self.started = task, attempt, time.monotonic()
        self.conn.send(task)

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


class WorkerPool:
    """``workers`` worker processes (spawned), a hard time limit per run, fault recovery."""

    def __init__(self, workers: int, warm_up_problem: Problem, supervision: Supervision,
                 plugins: Iterable[str] = (), poll: float = 0.2) -> None:
        self.workers = workers
        self.supervision = supervision
        self._ctx = mp.get_context("spawn")
        self._problem, self._plugins, self._poll = warm_up_problem, tuple(plugins), poll
        sweep_scratch()
        self.scratch_root = tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-")
        self._executable = deaf_python(self.scratch_root)
        self._fn: RunFn | None = None
        self._pool: list[_Worker] = []
        self._failed_starts = 0

    def _spawn(self) -> _Worker:
        assert self._fn is not None
        # A Ctrl-C while Process.start() writes the child's preparation data left a
        # half-fed child that printed multiprocessing's EOFError traceback and was in no
        # pool to be killed: the worker is made whole first, and the loop's own
        # check_interrupt() then stops the run with it in the pool.
        with deferred_interrupt(check=False):
            return _Worker(self._ctx, self._fn, self._problem, self._plugins,
                           self.scratch_root, self._executable)

    def map_unordered(self, fn, tasks):
        if self._fn is not fn:
            self._stop_workers()
            self._fn = fn
        while len(self._pool) < self.workers:
            self._pool.append(self._spawn())
        todo = iter(tasks)
        retry: deque[tuple[Task, int]] = deque()
        exhausted = False
        sup = self.supervision
        while True:
            check_interrupt()
            for w in self._pool:  # hand out work
                if w.ready and w.task is None and not exhausted:
                    if retry:
                        w.send(*retry.popleft())
                    else:
                        t = next(todo, None)
                        if t is None:
                            exhausted = True
                        else:
                            w.send(t, 1)
            busy = [w for w in self._pool if w.task is not None]
            if exhausted and not busy and not retry:
                return
            waitables = [w.conn for w in self._pool] + [w.proc.sentinel for w in self._pool]
            wait(waitables, timeout=self._poll)
            for i, w in enumerate(self._pool):
                out, dead = self._receive(w)
                if out is not None:
                    yield out
                if dead:
                    task, attempt = w.task, w.attempt
                    code = w.proc.exitcode
                    w.kill()
                    if not w.ready:  # died while starting: a broken set-up, not a run
                        self._failed_starts += 1
                        if self._failed_starts > 2 * self.workers:
                            raise ExecutorError(f"worker processes exit while starting (exit "
                                                f"code {code}) -- fix: run with --executor "
                                                "inline to see why")
                    self._pool[i] = self._spawn()
                    if task is not None:
                        if attempt < ATTEMPTS:
                            retry.append((task, attempt + 1))
                        else:
                            yield sup.lost(task, f"worker process died {attempt} times "
                                                 f"(last exit code {code})")
                elif w.task is not None:
                    elapsed = time.monotonic() - w.started
                    if elapsed > sup.limit(w.task):
                        task, best = w.task, SharedBest.read(w.best)
                        w.kill()
                        self._pool[i] = self._spawn()
                        yield sup.timed_out(task, best, elapsed)

    def _receive(self, w: _Worker) -> tuple[dict | None, bool]:
        """(a finished result or None, whether the worker died)."""
        try:
            while w.conn.poll():
                kind, payload = w.conn.recv()
                if kind == "ready":
                    w.ready = True
                elif kind == "done":
                    w.task = None
                    return payload, False
        except (EOFError, OSError):
            return None, True
        return None, not w.proc.is_alive()

    def _stop_workers(self) -> None:
        # Idle workers are asked to exit; busy ones, and ones still starting (which read
        # nothing before their warm-up ends: a Ctrl-C then waited 5 s), are killed at once.
        idle = [w for w in self._pool if w.ready and w.task is None and w.proc.is_alive()]
        for w in idle:
            with contextlib.suppress(OSError):
                w.conn.send(None)
        deadline = time.monotonic() + 5
        for w in self._pool:
            if w in idle:
                w.proc.join(max(deadline - time.monotonic(), 0))
            w.kill()
        self._pool = []

    def close(self) -> None:
        self._stop_workers()
        shutil.rmtree(self.scratch_root, ignore_errors=True)


def sweep_scratch(root: str | None = None) -> int:
    """Remove the scratch folders of study runs whose process is gone (killed parents)."""
    removed = 0
    for d in glob.glob(os.path.join(root or tempfile.gettempdir(), f"{SCRATCH_PREFIX}*-*")):
        try:
            pid = int(os.path.basename(d)[len(SCRATCH_PREFIX):].split("-")[0])
        except ValueError:
            continue
        if pid == os.getpid() or _alive(pid):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed += 1
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
