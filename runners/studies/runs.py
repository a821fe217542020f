"""The study runner: every (experiment, configuration, ablation point, start) is one run.

Runs are plain-dict tasks executed by an executor (:mod:`runners.engine.executors`: worker
processes under a watchdog, or in-process; :mod:`runners.engine.dask_cluster`: a Dask
cluster) and written to a :class:`~runners.engine.store.ResultStore` by the parent as each one
ends, so a killed study loses only the runs in flight and a re-run skips what is
already stored (resume). Every run is stored with the hash of its resolved inputs
(:mod:`runners.studies.identity`): a stored run whose inputs have changed since is never reused
silently (:class:`InputsChanged`; ``rerun_changed`` re-runs it). A run another process
stores meanwhile (two ``run`` commands on one store) is skipped, not repeated.
"""
from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from functools import partial
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numba
import numpy as np
import scipy

from idto_study.formulations.audit import dense_judge
from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import Problem, problem_key
from idto_study.formulations.quality import ReferenceOptima, exp4_group, judge_on, quality
from idto_study.runners.backends.base import load_plugins, prepare_preset
from idto_study.runners.backends.result import Status
from idto_study.runners.backends.solve import solve_preset
from idto_study.runners.engine.executors import DEFAULT_GRACE, Progress
from idto_study.runners.engine.keys import ablation_hash
from idto_study.runners.engine.loop import (
    EXECUTORS,
    Executor,
    InputsChanged,
    RunSummary,
    StudyStatus,
    TaskKind,
    run_tasks,
    session,
)
from idto_study.runners.engine.loop import make_executor as _make_executor
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.identity import Identity, changes, identity
from idto_study.runners.studies.plugin_source import edited, record_source
from idto_study.runners.studies.study import Study, Task, expand, task_key, withdrawn

__all__ = ["EXECUTORS", "InputsChanged", "RunSummary", "StudyStatus", "make_executor", "run_study",
           "run_task", "study_status"]


def make_executor(workers: int, warm_up_problem: Problem, kind: str = "process", *,
                  grace: float = DEFAULT_GRACE, plugins: Iterable[str] = (),
                  scheduler: str | None = None) -> Executor:
    """An executor for a study's runs (see :func:`runners.engine.loop.make_executor`)."""
    return _make_executor(workers, warm_up_problem, kind, supervision=RUNS.supervision(grace),
                          plugins=plugins, scheduler=scheduler)


# -------------------------------------------------------------------------- worker
def run_task(task: Task, progress: Callable | None = None) -> dict[str, Any]:
    """Execute one run in this process; always returns a record (never raises).

    The task holds the resolved problem and preset; nothing is read from files here,
    and the reference optima never reach the worker (the parent adds the gaps).
    ``progress`` is told each new best design (see :func:`runners.backends.solve.solve`).
    """
    t0 = time.perf_counter()
    problem, preset = task["problem"], task["preset"]
    load_plugins(task.get("plugins", ()))  # a spawned worker imports the study's plugins
    try:
        # before the clock (solve_preset's t_calc): the configuration's models and first
        # calls, once per worker for each problem and settings (set-up knows no settings)
        prepare_preset(problem, preset)
        record = record_source(solve_preset(problem, preset, x0=np.asarray(task["x0"]),
                                            seed=task["seed"], progress=progress).to_dict(),
                               preset.backend)
    except Exception as exc:  # a caller-side error (bad setting in an ablation): record it
        record = _failed(task, Status.CRASHED, "runner error", repr(exc), x=task["x0"])
    record.update(group=_exp4_group(task, record["x"]), workers=task["workers"],
                  pid=os.getpid(), task_time=time.perf_counter() - t0)
    return dict(key=task_key(task), task=task, record=record)


def _failed(task: Task, status: Status, native: str, message: str, x: Any = None,
            **fields: Any) -> dict[str, Any]:
    """The record of a run that produced no solver result."""
    preset = task["preset"]
    rec = dict(backend=preset.backend, preset=preset.name, success=False, status=status.value,
               native_status=native, message=message, x0=task["x0"], x=x,
               t_calc=float("nan"), nfval=0, ngrad=0, seed=task["seed"],
               t_f=float(x[6]) if x is not None else float("nan"),
               objective=float("nan"), max_violation=float("nan"))
    rec.update(fields)
    return rec


def _exp4_group(task: Task, x: Any) -> str | None:
    """Exp 4: Table 3's group of the run, from its start and its returned design."""
    if not task.get("group_from_start") or x is None:
        return None
    model = TrajectoryModel(task["problem"])
    start_c = float(model.evaluate(np.asarray(task["x0"])).c_max.max())
    return exp4_group(start_c, np.asarray(task["x0"]), np.asarray(x),
                      tol=task["problem"].model.feasibility_tol)


def timed_out_record(task: Task, best: Progress | None, elapsed: float) -> dict[str, Any]:
    """A run killed by the hard time limit: ``time_limit``, with the best design it
    reported (judged here, as any returned design) or none."""
    message = (f"killed by the hard time limit after {elapsed:.1f} s (the preset's max_time "
               "plus grace): the solver did not stop by itself")
    if best is None:
        rec = _failed(task, Status.TIME_LIMIT, "killed", message + "; no design reported",
                      t_calc=elapsed)
    else:
        model = TrajectoryModel(task["problem"])
        ev = model.evaluate(best.x)
        c_max = ev.c_max[0]
        rec = _failed(task, Status.TIME_LIMIT, "killed", message + "; x is the best design "
                      "it reported (nfval counted up to that report)", x=best.x.tolist(),
                      t_calc=elapsed, nfval=best.nfval, objective=float(ev.objective[0]),
                      max_violation=max(float(c_max.max()), 0.0),
                      success=bool(model.feasible(best.x, ev.c_max)[0]),
                      constraints=dict(zip(model.constraint_names, map(float, c_max))))
    rec.update(group=_exp4_group(task, rec["x"]), workers=task["workers"], pid=None,
               task_time=elapsed)
    return dict(key=task_key(task), task=task, record=rec)


def lost_record(task: Task, reason: str) -> dict[str, Any]:
    """A run whose worker process died under it (every attempt)."""
    rec = _failed(task, Status.CRASHED, "worker lost", reason)
    rec.update(group=None, workers=task["workers"], pid=None, task_time=float("nan"))
    return dict(key=task_key(task), task=task, record=rec)


def with_quality(record: dict[str, Any], problem: Problem,
                 optima: ReferenceOptima | None, *, reference_nodes: int | None = None,
                 judge_nodes: int | None = None) -> dict[str, Any]:
    """The record with its quality fields (gap etc.; formulations.quality), in the parent.

    A run on another grid than the problem file's (``reference_nodes``, an N ablation)
    is judged for quality on that grid: its design re-evaluated there (``judged``), since
    the reference optimum is the formulation's problem's. ``judge_nodes`` adds the
    design's judgement on a fine grid (``fine``). Every record gets ``dense``: its design
    judged on :data:`~formulations.audit.DENSE_SAMPLES` points of its path (does it hold
    between the nodes?), beside the solver's own ``success``.
    """
    objective = float(record.get("objective", float("nan")))
    feasible = bool(record.get("success"))
    if reference_nodes is not None and reference_nodes != problem.model.n_nodes:
        judged = judge_on(problem, record.get("x"), reference_nodes)
        record["judged"] = dict(judged, n_nodes=reference_nodes)
        problem = problem.with_model(n_nodes=reference_nodes)
        objective, feasible = judged["objective"], judged["success"]
    ref = optima.get(problem) if optima is not None else None
    record.update(quality(objective, feasible, ref, problem_key(problem)))
    if judge_nodes is not None:
        record["fine"] = dict(judge_on(problem, record.get("x"), judge_nodes), n_nodes=judge_nodes)
    record["dense"] = dense_judge(problem, record.get("x"))
    return record


# -------------------------------------------------------------------------- runner
#: Generated outputs: tracked, rewritten by runs and reports, so not "the code" of a stamp.
GENERATED_PATHS = ("results", "report/reference")


def git_state(where: Path = Path(__file__).parent) -> tuple[str, bool]:
    """(commit, dirty) of the checkout holding ``where``; dirty means a tracked source
    file differs from the commit (the generated outputs, :data:`GENERATED_PATHS`, do not
    count). ``("", False)`` outside a git checkout."""
    excludes = [f":(exclude,top){p}" for p in GENERATED_PATHS]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=where, timeout=5).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no",
                                     "--", ":/", *excludes], capture_output=True, text=True,
                                    cwd=where, timeout=5).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return "", False
    return commit, dirty if commit else False


def numba_target() -> str:
    """What numba compiles for: the LLVM CPU name and a hash of its feature string (the
    same CPU model name can hide another target, e.g. ``NUMBA_CPU_NAME=generic``)."""
    import llvmlite.binding as ll
    from numba.core import config
    from numba.core.codegen import get_host_cpu_features
    name = config.CPU_NAME or ll.get_host_cpu_name()
    features = config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
    return f"{name} {hashlib.sha256(str(features).encode()).hexdigest()[:12]}"


def numpy_simd() -> str:
    """The SIMD targets numpy dispatches its loops to here (``NPY_DISABLE_CPU_FEATURES``
    removes some): they move the last bits of numpy's sums and transcendental functions."""
    try:
        from numpy._core import _multiarray_umath as um
        return "+".join(d for d in um.__cpu_dispatch__ if um.__cpu_features__.get(d)) or "baseline"
    except (ImportError, AttributeError):  # another numpy layout: unknown, never "the same"
        return ""


def machine() -> dict[str, Any]:
    """Versions, CPU model, cores and the code's commit: what a timing depends on."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    commit, dirty = git_state()
    return dict(python=sys.version.split()[0], drake=version("drake"), numpy=np.__version__,
                scipy=scipy.__version__, numba=numba.__version__, numba_target=numba_target(),
                numpy_simd=numpy_simd(),
                cpu=cpu,
                cores=os.cpu_count(), platform=platform.platform(), git_commit=commit,
                git_dirty=dirty)


def environment(study: Any, workers: int) -> dict[str, Any]:
    """:func:`machine`, with the study's identity (a study or a mission study: its name,
    path and file hash), recorded once per store."""
    return dict(machine(), study=study.name, study_file=str(study.path),
                study_hash=study.file_hash, lhs_seed=getattr(study, "lhs_seed", None),
                workers=workers)


def slice_keys(study: Study, store: ResultStore, **sl: Any) -> list[str]:
    """Keys of the stored runs of a slice (what ``--fresh`` deletes)."""
    have = store.keys()
    return [k for tasks in expand(study, store, **sl).values() for t in tasks
            if (k := task_key(t)) in have]


def check_inputs(study: Study, store: ResultStore, plan: dict[str, list[Task]], *,
                 rerun_changed: bool, stamp: bool, **sl: Any) -> tuple[dict[str, Identity], set[str]]:
    """Identities of the plan's tasks and the stored keys to re-run; with ``rerun_changed``
    the replanning runs whose start is gone (:func:`withdrawn`) are deleted.

    Raises
    ------
    InputsChanged
        Stored runs were made with other inputs and ``rerun_changed`` is false.
    """
    tasks = [t for ts in plan.values() for t in ts]
    ids = {task_key(t): identity(t) for t in tasks}
    ch = changes(store, tasks, ids)
    gone = withdrawn(study, store, plan, **sl)
    if gone and not rerun_changed:
        raise InputsChanged(
            f"{store.path}: {len(gone)} stored replanning run(s) start from a design that is "
            "no longer a successful source run -- fix: --rerun-changed removes them")
    store.delete(gone)
    if ch.unrecorded and stamp:
        store.stamp({k: (ids[k].input_hash, ids[k].config_hash, ids[k].config)
                     for k in ch.unrecorded})
        ch.unrecorded = []
    if ch and not rerun_changed:
        raise InputsChanged(
            f"{store.path}: {ch.summary()} -- fix: --rerun-changed re-runs them (the other "
            "runs are kept), or --results DIR starts a new store"
            + ("; --stamp-inputs records today's inputs on runs stored without any"
               if ch.unrecorded else ""))
    return ids, set(ch.changed) | set(ch.unrecorded)


def run_study(study: Study, store: ResultStore, *, experiments: list[str] | None = None,
              configurations: list[str] | None = None, starts: int | None = None,
              workers: int = 1, fresh: bool = False, rerun_changed: bool = False,
              stamp: bool = False, progress: bool = True, executor: Executor | str = "process",
              grace: float = DEFAULT_GRACE, scheduler: str | None = None,
              optima: ReferenceOptima | None = None,
              warn: Callable[[str], None] | None = None) -> RunSummary:
    """Run (or resume) a study slice; runs already in ``store`` with the same inputs are
    skipped.

    Parameters
    ----------
    fresh : bool
        Delete the slice's stored runs first (only the slice's).
    rerun_changed : bool
        Re-run the stored runs whose inputs changed (the new row replaces the old one
        when it is made), instead of raising :class:`InputsChanged`.
    stamp : bool
        Record today's inputs on runs stored without any (an older store), trusting
        that they were made with them.
    executor : str or Executor
        ``process``, ``inline`` or ``dask`` (see :func:`make_executor`), or an executor.
    grace : float
        Seconds a run may overrun its preset's ``max_time`` before it is killed.
    optima : ReferenceOptima, optional
        The reference optima the gaps are computed against (here, in the parent, after
        each run); without them the gaps are NaN and the report fills them in later.
        Every run, new or stored, gets its ``dense`` judge (:func:`judge_stored`).
    warn : callable, optional
        Told of stored runs of a plugin backend whose source was edited without a version
        bump (:mod:`runners.studies.plugin_source`); ``rerun_changed`` re-runs them.
    """
    t0 = time.perf_counter()
    sl = dict(experiments=experiments, configurations=configurations, starts=starts)
    expand(study, None, **sl)  # validate the slice before anything is written or started
    if fresh:
        store.delete(slice_keys(study, store, **sl))
    plan = expand(study, store, **sl)
    ids, rerun = check_inputs(study, store, plan, rerun_changed=rerun_changed, stamp=stamp,
                              configurations=configurations, starts=starts)
    have = store.keys()
    for e in edited(store, plan, have - rerun):  # an edit under the same version
        if rerun_changed:
            rerun |= set(e.keys)
        elif warn is not None:
            warn(e.line())
    judge_stored(store, plan, have - rerun)
    n_todo = sum(task_key(t) not in have or task_key(t) in rerun
                 for ts in plan.values() for t in ts)
    if not n_todo and isinstance(executor, str):  # nothing to run: start no workers
        n_stored = sum(len(ts) for ts in plan.values())
        return RunSummary(0, n_stored, 0, time.perf_counter() - t0, workers=0)
    kind = _with_optima(optima)  # quality (NaN without optima) and the dense judge
    identities = _triples(ids)
    with session(kind, store, executor, n_todo, workers,
                 study.problem(study.experiments[0].scenario), partial(environment, study),
                 total=sum(len(v) for v in plan.values()), progress=progress, grace=grace,
                 plugins=study.plugins, scheduler=scheduler) as run:
        s, bar = run.summary, run.bar
        for phase in execution_phases(study.experiments):
            phase_tasks: list[list[Task]] = []  # one list an experiment, interleaved below
            for exp in phase:
                if exp.name not in plan:
                    continue
                tasks = plan[exp.name]
                if exp.starts_from is not None:  # its starts are runs just made
                    sub = expand(study, store, **{**sl, "experiments": [exp.name]})
                    more_ids, more = check_inputs(study, store, sub, rerun_changed=rerun_changed,
                                                  stamp=stamp, configurations=configurations,
                                                  starts=starts)
                    identities.update(_triples(more_ids))
                    rerun |= more
                    tasks = sub[exp.name]
                    bar.total = bar.total - len(plan[exp.name]) + len(tasks)
                    if not tasks:
                        # `run` refuses a missing source before it starts (api.check_sources):
                        # here the source is stored, but none of its runs succeeded
                        bar.write(f"{exp.name}: no successful {'/'.join(exp.starts_from)} "
                                  "design in the store to replan from: nothing to replan")
                phase_tasks.append(tasks)
            names = "+".join(e.name for e in phase if e.name in plan)
            run_tasks(kind, interleaved(phase_tasks), store, run.executor, identities=identities,
                      rerun=rerun, summary=s, claims=run.claims, bar=bar,
                      postfix=lambda s, e=names: f"{e} successes {s.successes}/{s.done}")
    s.wall_time = time.perf_counter() - t0
    return s


def execution_phases(experiments: Sequence[Any]) -> list[list[Any]]:
    """The experiments in the order they run, as phases: an experiment another starts
    from (``starts_from``) runs in a phase before its dependants; every other one runs in
    the last phase, beside the replanning experiments, so that Exp 3 and Exp 4 are timed
    together (docs/results.md#verdicts)."""
    by_name = {e.name: e for e in experiments}
    sources = {e.starts_from[0] for e in experiments if e.starts_from is not None}

    def level(e: Any, seen: frozenset[str] = frozenset()) -> int:
        src = e.starts_from[0] if e.starts_from is not None else None
        if src is None or src not in by_name or e.name in seen:
            return 0
        return level(by_name[src], seen | {e.name}) + 1

    levels = {e.name: level(e) for e in experiments}
    last = max(levels.values(), default=0)  # a source always has a deeper dependant
    phase = {e.name: levels[e.name] if e.name in sources else last for e in experiments}
    return [[e for e in experiments if phase[e.name] == k] for k in sorted(set(phase.values()))]


def interleaved(task_lists: Sequence[Sequence[Task]]) -> list[Task]:
    """The tasks of one phase start by start: every configuration (and experiment) of
    start 0, then of start 1, ...: rivals run side by side, so that load on the machine
    falls on all of them alike (stable: the study's order within a start)."""
    return sorted((t for ts in task_lists for t in ts), key=lambda t: t["start_index"])


def judge_stored(store: ResultStore, plan: dict[str, list[Task]], keys: set[str]) -> int:
    """Give the stored runs of ``plan`` (among ``keys``) that lack it their ``dense``
    judgement, from their stored design; the number judged.

    The judge reads only the record's design and the task's problem, which the run's
    identity fixes, so the run itself is kept (its identity, result and timings): only the
    judge's figures are added, as :func:`with_quality` adds them to a new run.
    """
    n = 0
    for tasks in plan.values():
        for t in tasks:
            key = task_key(t)
            if key not in keys:
                continue
            record = store.get(key)
            if "dense" not in record:
                store.amend(key, {"dense": dense_judge(t["problem"], record.get("x"))})
                n += 1
    return n


def _triples(ids: dict[str, Identity]) -> dict[str, tuple[str, str, dict[str, Any]]]:
    return {k: (i.input_hash, i.config_hash, i.config) for k, i in ids.items()}


def _run_meta(t: Task) -> dict[str, Any]:
    """The store meta of a run (its identity is added by the engine)."""
    meta = dict(study=t["study"], experiment=t["experiment"], configuration=t["configuration"],
                start_index=t["start_index"], ablation_hash=ablation_hash(t["ablation"]),
                scenario=t["scenario"], ablation_label=t["ablation_label"])
    for name in ("ablation_factor", "ablation_level", "ablation_context"):  # a screen's point
        if name in t:
            meta[name] = t[name]
    return meta


def _max_time(t: Task) -> float | None:
    return t["preset"].max_time


#: Optimisation runs as the engine's tasks.
RUNS = TaskKind("run", run_task, task_key, _max_time, timed_out_record, lost_record, _run_meta)


def _with_optima(optima: ReferenceOptima | None) -> TaskKind:
    """The run kind whose records get their quality fields and dense judge in the parent."""
    def finish(out: dict[str, Any]) -> dict[str, Any]:
        t = out["task"]
        return with_quality(out["record"], t["problem"], optima,
                            reference_nodes=t.get("reference_nodes"),
                            judge_nodes=t.get("judge_nodes"))
    return replace(RUNS, finish=finish)


def study_status(study: Study, store: ResultStore | None, path: Path,
                 sl: dict[str, Any]) -> StudyStatus:
    """Stored, missing and stale runs of a study slice per experiment and configuration,
    the tasks being run now, and the environment the runs were made in (read-only)."""
    if store is None:
        return StudyStatus([f"{study.name}: nothing run yet ({path} does not exist)"])
    have = store.keys()
    tasks = expand(study, store, **sl)
    ch = changes(store, [t for ts in tasks.values() for t in ts])
    stale = set(ch.changed) | set(ch.unrecorded)
    out = StudyStatus([f"study {study.name} ({study.path}), store {path}: {len(store)} runs stored"])
    for exp, exp_tasks in tasks.items():
        by_conf: dict[str, list[int]] = {}
        for t in exp_tasks:
            d = by_conf.setdefault(f"{t['configuration']} {t['ablation_label']}".strip(), [0, 0, 0])
            d[0] += task_key(t) in have
            d[1] += 1
            d[2] += task_key(t) in stale
        for conf, (n_done, n_all, n_stale) in by_conf.items():
            state = "complete" if n_done == n_all else f"missing {n_all - n_done}"
            if n_stale:
                state += f", {n_stale} made with other inputs"
            out.lines.append(f"  {exp:5s} {conf:28s} {n_done:4d}/{n_all:<4d} {state}")
        if not exp_tasks:
            out.lines.append(f"  {exp:5s} waits for its source runs")
    if ch:
        out.lines.append(f"inputs changed: {ch.summary()} ('run --rerun-changed' re-runs them)")
    gone = withdrawn(study, store, tasks, configurations=sl.get("configurations"),
                     starts=sl.get("starts"))
    if gone:
        out.lines.append(f"{len(gone)} stored replanning run(s) start from a design that is no "
                         "longer a successful source run ('run --rerun-changed' removes them)")
    out.claimed(store)
    env = store.environment()
    if env:
        out.lines.append(f"environment: python {env.get('python')}, drake {env.get('drake')}, "
                         f"{env.get('cpu')} x{env.get('cores')}, commit "
                         f"{str(env.get('git_commit'))[:10]}")
    return out
