"""Mission studies: configurations x missions, each mission flown in closed loop, stored.

:class:`MissionStudy` is what :mod:`study.mission_file` makes of a mission study file.
:func:`make_missions` draws its missions from a seed: first the Exp 3 mission with its
third sphere hidden until the aircraft is within sensing range (Exp 4 as the paper
intended it), then ``random`` missions whose obstacles, gusts and initial guesses come
from a seeded distribution (:class:`MissionSpec`); the same seed gives the same missions.
:func:`run_missions` flies each (configuration, mission) once with the study's executor
and writes each flight to a :class:`~runners.engine.store.ResultStore` as it ends, with the hash
of its inputs: a re-run skips the stored flights, and refuses (or, ``rerun_changed``,
re-flies) a flight whose inputs have changed.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from idto_study.formulations.fields import Field, boolean, integer, number, text, vector
from idto_study.formulations.plant import Gusts, Mismatch
from idto_study.formulations.problem import Problem, Sphere
from idto_study.runners.backends.preset import Preset
from idto_study.runners.engine.executors import DEFAULT_GRACE
from idto_study.runners.engine.loop import (
    Executor,
    InputsChanged,
    RunSummary,
    StudyStatus,
    TaskKind,
    run_tasks,
    session,
)
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.flight.closed_loop import FlightSettings, Mission, fly, mission_document
from idto_study.runners.studies.identity import config_document, digest
from idto_study.runners.studies.runs import environment

Task = dict[str, Any]
HIDDEN_MISSION = "exp3-hidden"
#: The baselines: the flight settings each overrides. ``omniscient`` knows every sphere
#: from take-off and plans with no latency; ``oracle`` (the sensing-limited oracle) knows
#: what was sensed and plans with no latency; ``no-replan`` flies its pre-flight plan.
BASELINES: dict[str, dict[str, Any]] = {
    "omniscient": dict(knowledge="omniscient", latency="fixed:0"),
    "oracle": dict(latency="fixed:0"),
    "no-replan": dict(replan=False, latency="fixed:0"),
}


@dataclass(frozen=True)
class MissionSpec:
    """How the missions are drawn (a mission study's ``[missions]`` and ``[disturbance]``).

    Known spheres: the scenario's first two, each centre moved by up to ``offset`` m per
    axis and its radius drawn in ``radius``; the hidden sphere: on the straight line from
    start to goal at a fraction drawn in ``along``, moved off it by up to
    ``hidden_offset`` m per axis, radius in ``radius``. Wind: a horizontal steady wind of
    speed up to ``steady_max`` m/s in a random direction plus gusts of intensity
    ``gust_sigma`` (length scale ``gust_length`` m); the model mismatch scales the flown
    mass and drag. The initial guess of the pre-flight plan is drawn uniformly in the
    design bounds (the same for every configuration).
    """

    scenario: str = "exp3"
    hidden_mission: bool = True
    random: int = 100
    seed: int = 2026
    #: Paired winds per mission: every configuration flies each mission in each of them.
    wind_seeds: int = 1
    #: The share of random missions whose hidden sphere is moved off the straight route
    #: (its surface ``off_gap`` m from the line, horizontally): the threat split.
    off_route: float = 0.0
    off_gap: tuple[float, float] = (2.0, 15.0)
    offset: float = 15.0
    hidden_offset: float = 10.0
    along: tuple[float, float] = (0.35, 0.75)
    radius: tuple[float, float] = (8.0, 12.0)
    gust_sigma: float = 0.5
    gust_length: float = 200.0
    steady_max: float = 1.0
    mass_factor: float = 1.0
    drag_factor: float = 1.0


def _range(parse: Any, low: float, high: float, fix: str) -> Field:
    return Field(parse, lambda v: low <= v <= high, f"must be in [{low:g}, {high:g}]", fix)


def _pair(high: float, rule: str, fix: str, *, low: float = 0.0, upper_open: bool = False) -> Field:
    def ok(v: tuple[float, float]) -> bool:
        return low < v[0] <= v[1] and (v[1] < high if upper_open else v[1] <= high)
    return Field(vector(2), ok, rule, fix)


#: The rules of a mission study's ``[missions]`` table (lengths in m).
MISSION_FIELDS: dict[str, Field] = {
    "scenario": Field(text),
    "hidden_mission": Field(boolean),
    "random": _range(integer, 0, 10_000, "use 100"),
    "seed": Field(integer, lambda v: 0 <= v < 2**63, "must be in 0..2**63-1",
                  "use a seed such as 2026"),
    "offset": _range(number, 0.0, 1000.0, "move the known spheres by tens of metres, e.g. 15.0"),
    "hidden_offset": _range(number, 0.0, 1000.0, "e.g. 10.0"),
    "along": _pair(1.0, "must be [low, high] inside (0, 1)", "give fractions of the way from "
                   "start to goal, e.g. [0.35, 0.75]", upper_open=True),
    "radius": _pair(1000.0, "must be [low, high] with 0 < low <= high <= 1000",
                    "give radii in metres, e.g. [8.0, 12.0]"),
    "wind_seeds": _range(integer, 1, 100, "use 3 (paired winds per mission)"),
    "off_route": _range(number, 0.0, 1.0, "give a share, e.g. 0.5"),
    "off_gap": _pair(1000.0, "must be [low, high] with 0 < low <= high <= 1000",
                     "give gaps in metres, e.g. [2.0, 15.0]"),
}
#: The rules of its ``[disturbance]`` table (wind in m/s, lengths in m): a wind or gust
#: beyond a strong gale is refused, as is a mismatch beyond a factor of two.
DISTURBANCE_FIELDS: dict[str, Field] = {
    "gust_sigma": _range(number, 0.0, 10.0, "give a gust intensity in m/s, e.g. 0.5"),
    "gust_length": _range(number, 1.0, 100_000.0, "give a length scale in metres, e.g. 200.0"),
    "steady_max": _range(number, 0.0, 30.0, "give a steady wind speed in m/s, e.g. 1.0"),
    "mass_factor": _range(number, 0.5, 2.0, "use 1.0 for none"),
    "drag_factor": _range(number, 0.5, 2.0, "use 1.0 for none"),
}
#: The rule of a mission study's ``flight_limit`` [s]: finite, at most one day.
FLIGHT_LIMIT = Field(number, lambda v: 0 < v <= 86400.0, "must be a number of seconds in (0, 86400]",
                     "give a finite limit, e.g. 1800.0")


@dataclass(frozen=True)
class MissionStudy:
    name: str
    path: Path
    problem: Problem
    presets: dict[str, Preset]
    configurations: tuple[str, ...]
    flight: FlightSettings
    spec: MissionSpec
    description: str = ""
    #: The wall-clock limit of one flight in a worker [s] (a hung planner ends it).
    flight_limit: float = 1800.0
    file_hash: str = field(default="", compare=False)
    #: Modules imported in the parent and every worker (backends, objectives, controllers).
    plugins: tuple[str, ...] = ()
    #: The baselines flown beside the configurations (:data:`BASELINES`) and their planner.
    baselines: tuple[str, ...] = ()
    baseline_planner: str = ""
    #: The sensing-range sweep: ranges [m] and the entries (configurations or baselines)
    #: flown at each.
    sweep_ranges: tuple[float, ...] = ()
    sweep_entries: tuple[str, ...] = ()
    #: Per configuration: latency quantiles [s] at evenly spaced probabilities 0..1.
    latency_model: dict[str, tuple[float, ...]] = field(default_factory=dict)

    @property
    def entries(self) -> tuple[str, ...]:
        """What flies: the configurations, then the baselines."""
        return self.configurations + self.baselines

    def flight_of(self, entry: str, sensing: float | None = None) -> FlightSettings:
        """The flight settings an entry flies with (a baseline's overrides; a sweep's range)."""
        f = replace(self.flight, **BASELINES.get(entry, {}))
        return f if sensing is None else replace(f, sensing_range=float(sensing))

    def preset_of(self, entry: str) -> Preset:
        return self.presets[self.baseline_planner if entry in BASELINES else entry]

    @property
    def n_missions(self) -> int:
        """How many missions :func:`make_missions` draws, winds counted, without drawing them."""
        return (int(self.spec.hidden_mission) + self.spec.random) * self.spec.wind_seeds

    @property
    def n_flights(self) -> int:
        """How many tasks :func:`tasks` makes of the whole study, counted from its fields:
        the missions x (the entries + the sweep's entries x ranges)."""
        runs = len(self.entries) + len(self.sweep_entries) * len(self.sweep_ranges)
        return self.n_missions * runs


def make_missions(problem: Problem, spec: MissionSpec) -> list[Mission]:
    """The study's missions, in order (mission-major: each mission's winds together), from
    ``spec.seed``; :func:`base_name` names the mission a wind belongs to."""
    scen = problem.scenario
    rng = np.random.default_rng(spec.seed)
    lower, upper = np.asarray(problem.bounds.lower), np.asarray(problem.bounds.upper)
    mismatch = Mismatch(spec.mass_factor, spec.drag_factor)
    out = []

    if spec.hidden_mission:
        r = np.random.default_rng([spec.seed, 0])
        gusts, gust_seed = _wind(spec, r), int(r.integers(2**31))
        out += _winds(spec, Mission(
            HIDDEN_MISSION, replace(scen, spheres=tuple(scen.spheres[:2])),
            hidden=tuple(scen.spheres[2:]), gusts=gusts, gust_seed=gust_seed, mismatch=mismatch,
            x0=tuple(map(float, r.uniform(lower, upper))), seed=0, record=True, threat="on"))
    start, end = np.asarray(scen.start, float), np.asarray(scen.end, float)
    route = (end - start) / np.linalg.norm(end - start)
    side = np.cross(route, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    off = np.random.default_rng([spec.seed, 2])
    for i in range(spec.random):
        known = tuple(Sphere(tuple(map(float, np.asarray(s.centre) + rng.uniform(
            -spec.offset, spec.offset, 3))), float(rng.uniform(*spec.radius)))
            for s in scen.spheres[:2])
        u = rng.uniform(*spec.along)
        centre = start + u * (end - start) + rng.uniform(-spec.hidden_offset, spec.hidden_offset, 3)
        radius = float(rng.uniform(*spec.radius))
        threat = "on"
        if off.uniform() < spec.off_route:  # moved sideways, clear of the straight route
            threat = "off"
            centre = start + u * (end - start) + side * np.sign(off.uniform(-1, 1)) * (
                radius + off.uniform(*spec.off_gap))
        hidden = (Sphere(tuple(map(float, centre)), radius),)
        gusts, gust_seed = _wind(spec, rng), int(rng.integers(2**31))
        out += _winds(spec, Mission(
            f"random-{i + 1:03d}", replace(scen, name=f"{scen.name}-random", spheres=known),
            hidden=hidden, gusts=gusts, gust_seed=gust_seed, mismatch=mismatch,
            x0=tuple(map(float, rng.uniform(lower, upper))), seed=i + 1, record=False,
            threat=threat))
    return out


def _winds(spec: MissionSpec, m: Mission) -> list[Mission]:
    """The mission in its paired winds: its own draw first (a one-wind study keeps its
    missions), the others drawn from the mission's seed."""
    r = np.random.default_rng([spec.seed, 1, m.seed])
    return [m] + [replace(m, name=f"{m.name}/w{j}", gusts=_wind(spec, r),
                          gust_seed=int(r.integers(2**31)), wind=j)
                  for j in range(1, spec.wind_seeds)]


def _wind(spec: MissionSpec, r: np.random.Generator) -> Gusts:
    speed, heading = r.uniform(0.0, spec.steady_max), r.uniform(0.0, 2 * np.pi)
    return Gusts((speed * np.cos(heading), speed * np.sin(heading), 0.0), spec.gust_sigma,
                 spec.gust_length)


def base_name(mission: Mission) -> str:
    """The mission a flight's mission is a wind of (``random-001/w2`` -> ``random-001``)."""
    return mission.name.split("/")[0]


def mission_key(entry: str, mission: Mission, sensing: float | None = None) -> str:
    """A flight's key: entry / mission (/ sensing-R for a sweep flight)."""
    return f"{entry}/{mission.name}" + ("" if sensing is None else f"/sensing-{sensing:g}")


def tasks(study: MissionStudy, configurations: list[str] | None = None,
          missions: int | None = None) -> list[Task]:
    """One task per (entry, mission, wind) at the study's sensing range, then the sweep's:
    per (sweep entry, range, mission, wind). ``missions`` keeps the first N missions (with
    all their winds); ``configurations`` selects entries (configurations or baselines)."""
    ms = make_missions(study.problem, study.spec)
    if missions is not None:
        keep = list(dict.fromkeys(base_name(m) for m in ms))[:missions]
        ms = [m for m in ms if base_name(m) in keep]
    wanted = configurations or list(study.entries)
    for c in wanted:
        if c not in study.entries:
            raise ValueError(f"{study.path}: unknown configuration {c!r}; the study has "
                             f"{list(study.entries)}")
    runs = [(c, None) for c in wanted]
    runs += [(c, r) for c in study.sweep_entries if c in wanted for r in study.sweep_ranges]
    out = []
    for c, sensing in runs:
        for i, m in enumerate(ms):
            out.append(dict(key=mission_key(c, m, sensing), configuration=c, index=i, mission=m,
                            problem=study.problem, preset=study.preset_of(c),
                            flight=study.flight_of(c, sensing), sensing=sensing,
                            latency_model=study.latency_model.get(c), study=study.name,
                            limit=study.flight_limit))
    return out


def inputs(task: Task) -> dict[str, Any]:
    """Everything that fixes a flight: the problem and preset (as for a run), the mission,
    the flight settings, the latency model (when used) and the flight code's version."""
    doc = config_document(dict(preset=task["preset"], problem=task["problem"],
                               configuration=task["configuration"], lhs_seed=None))
    doc.update(mission_document(task["mission"], task["flight"], task.get("latency_model")))
    return doc


def flight_hash(task: Task) -> str:
    """The hash of a flight's inputs (its identity in the store)."""
    return digest(inputs(task))


def fly_task(task: Task, progress: Callable | None = None) -> dict[str, Any]:
    """Fly one task in this process; always returns a record (a fault is a failed flight)."""
    t0 = time.perf_counter()
    try:
        rec = fly(task["problem"], task["mission"], task["preset"], task["flight"],
                  latency_model=task.get("latency_model"))
        rec["status"] = "flown"
    except Exception as exc:  # a planner or simulator fault: a failed mission, not a crash
        rec = failed_record(task, "crashed", f"{type(exc).__name__}: {exc}")
    rec.update(pid=os.getpid(), task_time=time.perf_counter() - t0)
    return dict(key=task["key"], task=task, record=rec)


def failed_record(task: Task, status: str, message: str) -> dict[str, Any]:
    return dict(mission=task["mission"].name, success=False, status=status, message=message,
                reached_goal=False, entered_sphere=False, limits_held=False, n_replans=0,
                on_time=0, late=0, failed=0, replans=[])


def _timed_out(task: Task, best: Any, elapsed: float) -> dict[str, Any]:
    rec = failed_record(task, "killed", f"flight killed after {elapsed:.0f} s (the study's "
                        "flight_limit plus grace)")
    return dict(key=task["key"], task=task, record=dict(rec, task_time=elapsed))


def _lost(task: Task, reason: str) -> dict[str, Any]:
    return dict(key=task["key"], task=task, record=failed_record(task, "crashed", reason))


def _flight_meta(t: Task) -> dict[str, Any]:
    return dict(study=t["study"], experiment=t["mission"].name.split("-")[0],
                configuration=t["configuration"], start_index=t["index"],
                mission=t["mission"].name)


def _flight_record(out: dict[str, Any]) -> dict[str, Any]:
    t = out["task"]
    m = t["mission"]
    # what the report groups by: the mission a wind belongs to, the threat, the sweep
    return dict(out["record"], workers=t.get("workers", 1), base=base_name(m), threat=m.threat,
                wind=m.wind, sensing_range=t["flight"].sensing_range,
                sweep=t.get("sensing") is not None, latency_mode=t["flight"].latency)


#: Closed-loop flights as the engine's tasks.
FLIGHTS = TaskKind("flight", fly_task, lambda t: t["key"], lambda t: t["limit"], _timed_out,
                   _lost, _flight_meta, _flight_record)


def run_missions(study: MissionStudy, store: ResultStore, *, configurations: list[str] | None = None,
                 missions: int | None = None, workers: int = 1, rerun_changed: bool = False,
                 fresh: bool = False, executor: Executor | str = "process", progress: bool = True,
                 grace: float = DEFAULT_GRACE, scheduler: str | None = None) -> RunSummary:
    """Fly (or resume) a mission study slice on the engine (:func:`runners.engine.loop.run_tasks`);
    see the module docstring."""
    t0 = time.perf_counter()
    todo_all = tasks(study, configurations, missions)
    if fresh:
        store.delete([t["key"] for t in todo_all])
    ids = {t["key"]: (h := flight_hash(t), h, inputs(t)) for t in todo_all}
    stored = store.identities()
    changed = {k for k in ids if k in stored and stored[k][0] != ids[k][0]}
    if changed and not rerun_changed:
        raise InputsChanged(f"{store.path}: {len(changed)} stored flights made with other inputs "
                            f"(e.g. {sorted(changed)[0]}) -- fix: --rerun-changed re-flies them, "
                            "or --results DIR starts a new store")
    n_todo = sum(t["key"] not in stored or t["key"] in changed for t in todo_all)
    if not n_todo and isinstance(executor, str):
        return RunSummary(skipped=len(todo_all), wall_time=time.perf_counter() - t0, workers=0)
    with session(FLIGHTS, store, executor, n_todo, workers, study.problem,
                 partial(environment, study), total=len(todo_all), progress=progress,
                 grace=grace, scheduler=scheduler, plugins=study.plugins) as run:
        s = run.summary
        run_tasks(FLIGHTS, todo_all, store, run.executor, identities=ids, rerun=changed,
                  summary=s, claims=run.claims, bar=run.bar,
                  postfix=lambda s: f"missions succeeded {s.successes}/{s.done}")
    s.wall_time = time.perf_counter() - t0
    return s


def mission_status(study: MissionStudy, store: ResultStore | None,
                   configurations: list[str] | None = None,
                   missions: int | None = None) -> StudyStatus:
    """Flights stored (and stored with other inputs) per configuration, and the flights
    being flown now (read-only)."""
    have = store.identities() if store is not None else {}
    todo = tasks(study, configurations, missions)
    out = StudyStatus()
    for c in dict.fromkeys(t["configuration"] for t in todo):
        mine = [t for t in todo if t["configuration"] == c]
        stale = sum(t["key"] in have and have[t["key"]][0] != flight_hash(t) for t in mine)
        out.lines.append(f"{study.name} {c}: {sum(t['key'] in have for t in mine)} of {len(mine)} "
                         "flights stored"
                         + (f", {stale} made with other inputs (run --rerun-changed)" if stale else ""))
    return out.claimed(store)
