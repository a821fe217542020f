"""What ``run`` (and ``reproduce``) would do, without doing it: ``--dry-run``.

A study slice's tasks are planned exactly as the runner plans them (the engine's own
task lists and keys: :func:`runners.studies.study.expand`, the missions' and the peers'
task lists), set against what its store holds: stored, stored with other inputs
(stale), to do. A replanning experiment (``starts_from``, Exp 4) knows its tasks only
once its source runs are stored, so the runs it may add are counted apart, as an upper
bound (one per source run still to do).

The time is estimated from stored run times (each record's ``task_time``, the worker's
wall time of the task, else its ``t_calc``): first the store's own runs, then those of
the committed reference store of the same study. From each, a run to do takes the time
of the same run (the same key: the same start and point; a stale or ``--fresh`` run of
the store, or a run the reference holds), else the mean time of its experiment x
configuration (x ablation point). The *mean*, not the median: the total of a cell is its
count times its mean, and run times are right-skewed (on the committed paper-fuel store,
count x median gives 217 s of the 392 s its runs took). The wall time is that total
split evenly over the workers, plus their start-up (:data:`STARTUP`). It holds for a
machine as loaded as the one that made the history: the estimate says when this one is
busier (its load average above its cores).

Nothing is written: the store is opened read-only, and not at all when it does not
exist (a dry run creates no store and no folder).
"""
from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.runners.engine.loop import TaskKind
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.flight.missions import FLIGHTS, MissionStudy, flight_hash
from idto_study.runners.flight.missions import tasks as mission_tasks
from idto_study.runners.studies.identity import changes
from idto_study.runners.studies.peers import (
    PEERS,
    PeersStudy,
    SourcesMissing,
    peer_identity,
    peer_tasks,
    replan_sources,
)
from idto_study.runners.studies.runs import RUNS
from idto_study.runners.studies.study import Study, expand, task_key

__all__ = ["Cell", "DryRun", "DryRuns", "dry_run", "run_seconds"]

#: A cell of the plan and of the time history: (experiment, configuration, ablation label).
CellKey = tuple[str, str, str]
#: The last line of a dry run.
NOTHING_DONE = "dry run: nothing was run and nothing was written"
#: The workers' start-up [s] (spawned, Drake and the cached compiled model loaded), added
#: to a wall time: measured 2.2 s for `run paper -e 3 --starts 2` on the 2-core machine
#: (2.6 s wall, 0.45 s of runs); the first run after an install compiles the model, about
#: 8 s more.
STARTUP = 2.5
#: Where an estimate came from, in the order they are tried.
SOURCES = ("store", "reference")


@dataclass
class Cell:
    """One experiment x configuration (x ablation point) of a planned slice."""
    experiment: str
    configuration: str
    label: str = ""
    planned: int = 0
    stored: int = 0
    stale: int = 0
    todo: int = 0
    #: Replanning runs that wait for their source runs: at most this many more.
    waiting: int = 0
    #: Estimated run time [s] of the runs to do, and of one run that waits (NaN: none).
    seconds: float = 0.0
    mean: float = math.nan
    #: How many runs to do each estimate covered: (source, "same run" or "cell mean").
    basis: Counter = field(default_factory=Counter)
    #: Runs to do that no history covers (not in :attr:`seconds`).
    unknown: int = 0

    @property
    def name(self) -> str:
        return f"{self.configuration} {self.label}".strip()


@dataclass
class DryRun:
    """A slice's plan against its store, and the time its runs to do should take."""
    study: str
    study_file: str
    store: Path
    store_exists: bool
    workers: int
    noun: str = "run"
    rerun_changed: bool = False
    fresh: bool = False
    cells: list[Cell] = field(default_factory=list)
    #: The stores the estimate may read, by source (``store``, ``reference``).
    sources: dict[str, Path] = field(default_factory=dict)

    def count(self, what: str) -> int:
        return sum(getattr(c, what) for c in self.cells)

    def seconds(self, waiting: bool = False) -> float:
        """Estimated run time [s] of the runs to do (``waiting``: of the replanning runs
        that may follow instead); runs without history count nothing."""
        if waiting:
            return sum(c.mean * c.waiting for c in self.cells if math.isfinite(c.mean))
        return sum(c.seconds for c in self.cells)

    def wall(self, waiting: bool = False) -> float:
        """:meth:`seconds` split evenly over the workers that would start, plus their
        start-up (``waiting``: the replanning runs that may follow, which start none)."""
        n = self.count("waiting") if waiting else self.count("todo")
        if not n:
            return 0.0
        start = 0.0 if waiting else STARTUP
        return start + self.seconds(waiting) / max(1, min(self.workers, n))

    def lines(self) -> list[str]:
        """The plan as the CLI prints it: one line a cell, the totals, the estimate."""
        where = "" if self.store_exists else " (does not exist yet: a run creates it)"
        out = [f"dry run of {self.study} ({self.study_file}): store {self.store}{where}"]
        for c in self.cells:
            parts = [f"{c.todo:5d} to do", f"{c.stored:5d} stored"]
            parts += [f"{c.stale} made with other inputs"] if c.stale else []
            parts += [f"up to {c.waiting} more once their source runs"] if c.waiting else []
            sources = "+".join(dict.fromkeys(src for src, _ in c.basis))
            est = (f"est. {_duration(c.seconds)} ({sources})" if c.basis
                   else "no time history" if c.todo else "")
            out.append(f"  {c.experiment:10s} {c.name:28s} " + ", ".join(parts)
                       + (f"; {est}" if est else ""))
        out += self._totals()
        return out

    def text(self) -> str:
        """:meth:`lines`, then that nothing was done."""
        return "\n".join([*self.lines(), NOTHING_DONE])

    def _totals(self) -> list[str]:
        n_todo, n_stale = self.count("todo"), self.count("stale")
        out = [f"{self.noun}s: {n_todo} to do, {self.count('stored')} already stored"
               + (f", of them {n_stale} made with other inputs" if n_stale else "")
               + (" (--fresh deletes the slice's stored runs first)" if self.fresh else "")]
        if n_stale and not self.rerun_changed and not self.fresh:
            out.append(f"the run would stop before running anything: {n_stale} stored "
                       f"{self.noun}s were made with other inputs -- fix: add --rerun-changed")
        out.append(self._estimate())
        if self.count("waiting"):
            out.append(f"then up to {self.count('waiting')} replanning {self.noun}s once their "
                       f"source runs succeed: up to {_duration(self.wall(True))} more wall time")
        return out

    def _estimate(self) -> str:
        if not self.count("todo"):
            return f"estimate: nothing to run ({self.noun}s of the slice are all stored)"
        basis = sum((c.basis for c in self.cells), Counter())
        said = []
        for s in SOURCES:
            how = [f"{basis[(s, b)]} {BASES[b]}" for b in BASES if basis[(s, b)]]
            if how:
                name = "this store" if s == "store" else "the committed reference"
                said.append(f"{name} {self.sources[s]} ({', '.join(how)})")
        n = max(1, min(self.workers, self.count("todo")))
        text = (f"estimate: {_duration(self.seconds())} of {self.noun} time, about "
                f"{_duration(self.wall())} wall on {n} worker{'s' if n != 1 else ''} "
                f"(with {STARTUP:g} s of start-up)")
        if said:
            text += f"; {self.noun}s timed from " + "; ".join(said)
        if unknown := self.count("unknown"):
            text += f"; {unknown} {self.noun}s of cells never run before are not in it"
        return text + _busy()


def _busy() -> str:
    """A note when the machine is busier now than one core a worker: the history was
    made on a machine as loaded as it was then."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # not on this platform
        return ""
    cores = os.cpu_count() or 1
    return (f"; the machine is busy now (load average {load:.1f} on {cores} cores): expect "
            "longer" if load > cores else "")


def _duration(seconds: float) -> str:
    """``0.0123`` -> ``"12 ms"``, ``75`` -> ``"1.2 min"``, ``5400`` -> ``"1.5 h"``."""
    if seconds < 1:
        return f"{1000 * seconds:.3g} ms"
    if seconds < 120:
        return f"{seconds:.3g} s"
    return f"{seconds / 60:.3g} min" if seconds < 7200 else f"{seconds / 3600:.3g} h"


# ------------------------------------------------------------------ what is planned
@dataclass(frozen=True)
class _Task:
    key: str
    cell: CellKey
    stored: bool
    stale: bool


def _cell(kind: TaskKind, t: dict[str, Any]) -> CellKey:
    """A task's cell, from the meta the engine stores with it (one home for the names)."""
    meta = kind.meta(t)
    return (str(meta.get("experiment")), str(meta.get("configuration")),
            str(meta.get("ablation_label") or ""))


def _study_tasks(study: Study, store: ResultStore | None, sl: dict[str, Any]) -> list[_Task]:
    plan = expand(study, store, **sl)
    tasks = [t for ts in plan.values() for t in ts]
    have = store.keys() if store is not None else set()
    ch = changes(store, tasks) if store is not None else None
    stale = set(ch.changed) | set(ch.unrecorded) if ch is not None else set()
    return [_Task(k, _cell(RUNS, t), k in have, k in stale) for t in tasks
            if (k := task_key(t))]


def _waiting(study: Study, store: ResultStore | None, sl: dict[str, Any], cells: dict[CellKey, Cell],
             fresh: bool) -> None:
    """The replanning runs a slice may add once its source runs are stored: per
    configuration of a ``starts_from`` experiment of the slice, at most one per source
    run of the slice still to do (and no more than there are source runs)."""
    every = expand(study, None, **sl)  # the source tasks whatever is stored (no replans)
    have = store.keys() if store is not None and not fresh else set()
    wanted = sl.get("configurations")
    for exp in study.experiments:
        if exp.starts_from is None or exp.name not in every:
            continue
        src_exp, src_conf = exp.starts_from
        sources: dict[str, list[dict[str, Any]]] = {}  # by ablation label
        for t in every.get(src_exp, []):
            if t["configuration"] == src_conf:
                sources.setdefault(t["ablation_label"] or "", []).append(t)
        for conf in (c for c in exp.configurations if not wanted or c in wanted):
            for label, src in sources.items():
                c = cells.setdefault((exp.name, conf, label), Cell(exp.name, conf, label))
                missing = sum(task_key(t) not in have for t in src)
                c.waiting = max(0, min(missing, len(src) - c.planned))


def _identity_tasks(kind: TaskKind, tasks: Iterable[dict[str, Any]], store: ResultStore | None,
                    input_hash: Any) -> list[_Task]:
    """Tasks whose staleness is their stored input hash against ``input_hash(task)``
    (flights, peer solves)."""
    stored = store.identities() if store is not None else {}
    out = []
    for t in tasks:
        key = kind.key(t)
        have = key in stored
        out.append(_Task(key, _cell(kind, t), have, have and stored[key][0] != input_hash(t)))
    return out


def _planned(study: Any, store: ResultStore | None, sl: dict[str, Any]) -> tuple[list[_Task], str]:
    """The slice's tasks, each stored or not and stale or not, and the kind's noun."""
    if isinstance(study, MissionStudy):
        return _identity_tasks(FLIGHTS, mission_tasks(study, **sl), store, flight_hash), "flight"
    if isinstance(study, PeersStudy):
        sources: list = []
        if study.replan is not None and store is not None:  # Exp 4's starts, when stored
            try:
                sources = replan_sources(study, Path(store.path).parent.parent)
            except SourcesMissing:
                pass
        tasks = peer_tasks(study, sources=sources, **sl)
        return _identity_tasks(PEERS, tasks, store, lambda t: peer_identity(t)[0]), "solve"
    return _study_tasks(study, store, sl), "run"


# ------------------------------------------------------------------ time history
def run_seconds(store: ResultStore) -> pd.DataFrame:
    """The stored run times of a store: one row a timed run, columns ``key``,
    ``experiment``, ``configuration``, ``label`` and ``seconds`` (its ``task_time``, else
    its ``t_calc``)."""
    df = store.to_dataframe()
    cols = ["key", "experiment", "configuration", "label", "seconds"]
    if df.empty:
        return pd.DataFrame(columns=cols)
    nan = pd.Series(math.nan, index=df.index)
    seconds = pd.to_numeric(df.get("task_time", nan), errors="coerce")
    seconds = seconds.fillna(pd.to_numeric(df.get("t_calc", nan), errors="coerce"))
    label = df.get("ablation_label", pd.Series("", index=df.index)).fillna("").astype(str)
    out = pd.DataFrame({"key": df["key"], "experiment": df.get("experiment", nan).astype(str),
                        "configuration": df.get("configuration", nan).astype(str),
                        "label": label, "seconds": seconds})
    return out[out["seconds"].notna() & (out["seconds"] >= 0)].reset_index(drop=True)


@dataclass
class _History:
    """One source's run times: by key, by cell, by experiment x configuration."""
    runs: dict[str, float]
    cells: dict[CellKey, float]
    loose: dict[tuple[str, str], float]

    @classmethod
    def of(cls, times: pd.DataFrame) -> _History:
        exact = times.groupby(["experiment", "configuration", "label"])["seconds"].mean()
        loose = times.groupby(["experiment", "configuration"])["seconds"].mean()
        return cls(dict(zip(times["key"], times["seconds"].astype(float))),
                   {tuple(k): float(v) for k, v in exact.items()},
                   {tuple(k): float(v) for k, v in loose.items()})

    def mean(self, cell: CellKey) -> float | None:
        """The cell's mean, else that of its experiment and configuration."""
        return self.cells.get(cell, self.loose.get(cell[:2]))


#: What an estimate of a run rests on (and how the estimate line says it): the same run
#: stored there, or its cell's mean.
BASES = {"same run": "as stored there", "cell mean": "by their cell's mean"}


def _estimate(cells: dict[CellKey, Cell], todo: dict[CellKey, list[str]],
              histories: dict[str, _History]) -> None:
    """Give each cell the estimated time of its runs to do (each from the first source
    that has it: the same run, else the cell's mean) and the mean of a run that waits."""
    ordered = [(s, histories[s]) for s in SOURCES if s in histories]
    for cell_key, c in cells.items():
        c.mean = next((m for _, h in ordered if (m := h.mean(cell_key)) is not None), math.nan)
        for key in todo.get(cell_key, []):
            for source, h in ordered:
                same, mean = h.runs.get(key), h.mean(cell_key)
                if same is not None or mean is not None:
                    c.seconds += same if same is not None else mean
                    c.basis[(source, "same run" if same is not None else "cell mean")] += 1
                    break
            else:
                c.unknown += 1


# ------------------------------------------------------------------ the dry run
def dry_run(study: Any, store: ResultStore | None, store_path: Path, sl: dict[str, Any], *,
            workers: int, rerun_changed: bool = False, fresh: bool = False,
            reference: Path | None = None) -> DryRun:
    """What ``run`` would do of a slice, and how long it should take (read-only).

    Parameters
    ----------
    study : Study, MissionStudy or PeersStudy
        The loaded study.
    store : ResultStore or None
        Its store, opened read-only (None: it does not exist yet).
    store_path : Path
        Where the store is (or would be made).
    sl : dict
        The slice, as the kind's task list takes it: ``expand``'s keywords for a
        study, ``configurations`` and ``missions`` for a mission study, ``starts`` for
        a peers study.
    workers : int
        The workers a run would use (the wall time splits the run time over them).
    rerun_changed, fresh : bool
        As ``run`` takes them: stale runs are to do with ``rerun_changed``; every stored
        run of the slice is with ``fresh``.
    reference : Path, optional
        The committed reference store of the same study: the estimate's second source.
    """
    tasks, noun = _planned(study, store, sl)
    cells: dict[CellKey, Cell] = {}
    todo: dict[CellKey, list[str]] = {}
    for t in tasks:
        c = cells.setdefault(t.cell, Cell(*t.cell))
        c.planned += 1
        c.stored += t.stored
        c.stale += t.stale
        if fresh or not t.stored or (t.stale and rerun_changed):
            c.todo += 1
            todo.setdefault(t.cell, []).append(t.key)
    if isinstance(study, Study):
        _waiting(study, store, sl, cells, fresh)
    sources: dict[str, Path] = {}
    histories: dict[str, _History] = {}
    if store is not None and len(store):
        sources["store"], histories["store"] = store_path, _History.of(run_seconds(store))
    if reference is not None and reference.is_file() and (
            not store_path.exists() or reference.resolve() != store_path.resolve()):
        with ResultStore(reference, readonly=True) as ref:
            sources["reference"], histories["reference"] = reference, _History.of(run_seconds(ref))
    _estimate(cells, todo, histories)
    return DryRun(study.name, str(study.path), store_path, store is not None, workers, noun,
                  rerun_changed, fresh, list(cells.values()), sources)


@dataclass
class DryRuns:
    """Dry runs of studies run one after another (``reproduce --dry-run``)."""
    plans: list[DryRun]

    def lines(self) -> list[str]:
        """Each plan's lines, then one line over all: the runs to do and the sum of the
        wall-time estimates (the studies run one after another)."""
        todo = sum(p.count("todo") for p in self.plans)
        stored = sum(p.count("stored") for p in self.plans)
        wall = sum(p.wall() for p in self.plans)
        more = sum(p.wall(True) for p in self.plans)
        total = (f"in all: {todo} to do, {stored} already stored; about {_duration(wall)} wall"
                 + (f" (up to {_duration(wall + more)} with every replanning run)" if more
                    else "") + ", then the reports")
        return [line for p in self.plans for line in p.lines()] + [total]

    def text(self) -> str:
        return "\n".join([*self.lines(), NOTHING_DONE])
