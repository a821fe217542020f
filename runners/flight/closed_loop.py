"""Closed-loop flight: a planner replanning in the loop of a simulated aircraft and autopilot.

One mission (:func:`fly`):

1. **Pre-flight plan.** The configuration plans the mission's scenario (the obstacles
   known at take-off; every obstacle for the ``omniscient`` baseline) from the mission's
   initial guess, before the clock starts (its t_calc is recorded, not flown).
2. **Flight.** The aircraft (:class:`formulations.plant.PointMass`) flies through the
   mission's wind and model mismatch under the controller (by default the tracking
   autopilot, :mod:`formulations.autopilot`), which follows the plan in force. The
   simulator is ``fast`` (compiled) or ``drake`` (the reference diagram);
   :mod:`runners.flight.simulators`.
3. **Sensing, every tick** (``sample_dt``, 50 Hz by default): a hidden sphere within
   ``sensing_range`` becomes known; a position error to the plan above ``track_limit``
   is an event too. Stall is tested at the same ticks: an airspeed below the stall speed,
   or a lift that needs more than C_L,max, is a departure: the flight stops and fails,
   judged up to that moment.
4. **Replanning** starts on an event (a sphere seen, the tracking error) or when
   ``period`` has passed since the last replan began; one replan at a time. At its start
   t_k the planner predicts the state at t_k + h (its own model: nominal aircraft, still
   air, :meth:`runners.flight.simulators.FastFlight.predict`) and solves the replanning problem from
   it (:mod:`formulations.replan`). The plan is ready at t_k + L, L the latency
   (prediction included), and takes over at once, following its curve from its origin
   t_k + h. ``latency``: ``measured`` (the wall clock; h the flight's median so far),
   ``fixed:<s>`` (L = h = s) or ``model`` (L = h drawn, seeded, from the configuration's
   measured latency quantiles, so a busy machine gives the same flights as an idle one).
   A plan ready after one period is *late* and dropped, one that is infeasible *failed*:
   either way the old plan flies on (counted). With ``model`` or ``fixed``, a latency over
   the period is known before solving: that solve is skipped (its plan would be dropped).
5. **End.** No replan starts whose plan would leave less than ``min_horizon`` of the plan
   in force; the flight ends when the plan in force ends (its planned arrival), at
   ``max_flight_time``, or at a departure.

The flown record, sampled every tick, gives the mission's measures (:func:`judge_flight`):
the goal reached within ``goal_radius`` at the planned arrival, no sphere entered (true
radii, without the planner's 1 m margin), every performance limit held within the
feasibility tolerance, the minimum clearance, the share of replans on time, fuel, path
length and time to goal.

A replan's solve is stopped at ``solve_cap`` periods: a plan not ready within one period
is dropped whatever it would have returned later, so the cap changes no outcome, only
bounds the study's cost.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from idto_study.formulations import fastsim
from idto_study.formulations.autopilot import reference_coefficients
from idto_study.formulations.dynamics import rotation_to_quaternion
from idto_study.formulations.fields import Field, boolean, choice, fail, number, text
from idto_study.formulations.kinematics import end_states
from idto_study.formulations.model import PERFORMANCE_NAMES, TrajectoryModel
from idto_study.formulations.plant import Gusts, Mismatch, plan_commands
from idto_study.formulations.problem import Problem, Scenario, Sphere
from idto_study.formulations.replan import replan_guess, replanning_problem
from idto_study.formulations.units import bracket, constraint_unit, least_margin, margins
from idto_study.runners.backends.preset import Preset
from idto_study.runners.backends.result import SolveResult
from idto_study.runners.backends.solve import solve_preset
from idto_study.runners.flight.controllers import COMPILED, controller_names
from idto_study.runners.flight.controllers import DEFAULT as DEFAULT_CONTROLLER
from idto_study.runners.flight.simulators import Sensors, make_flight

#: Version of what a flight computes: part of every mission record's identity.
FLIGHT_VERSION = "4"

Planner = Callable[[Problem, np.ndarray, int], SolveResult]


#: The most samples a flight may log (``max_flight_time / sample_dt``): each is a few
#: dozen floats, so this bounds a flight's memory to about 0.5 GiB.
MAX_SAMPLES = 1_000_000
#: What the aircraft knows of the obstacles: the sensed ones, or all from take-off.
KNOWLEDGE = ("sensed", "omniscient")
SIMULATORS = ("fast", "drake")


def _within(low: float, high: float, fix: str, *, open_low: bool = False) -> Field:
    ok = (lambda v: low < v <= high) if open_low else (lambda v: low <= v <= high)
    return Field(number, ok, f"must be in {'(' if open_low else '['}{low:g}, {high:g}]", fix)


def parse_latency(value: Any) -> tuple[str, float]:
    """``"measured"``, ``"model"`` or ``"fixed:<s>"`` (0 <= s <= 60) as (kind, s)."""
    v = str(value).strip()
    if v in ("measured", "model"):
        return v, 0.0
    if v.startswith("fixed:"):
        s = float(v[6:])
        if math.isfinite(s) and 0.0 <= s <= 60.0:
            return "fixed", s
    raise ValueError(v)


def _latency_ok(v: str) -> bool:
    try:
        parse_latency(v)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class FlightSettings:
    """The closed loop's settings (one home: a mission study's ``[flight]`` table; their
    rules in :data:`FLIGHT_FIELDS`)."""

    period: float = 1.0
    sensing_range: float = 60.0
    goal_radius: float = 5.0
    min_horizon: float = 2.0
    #: The sensor and judgement tick [s] (50 Hz).
    sample_dt: float = 0.02
    solve_cap: float = 1.5
    accuracy: float = 1e-8
    max_flight_time: float = 120.0
    #: What flies the plan in force (:mod:`runners.flight.controllers`).
    controller: str = DEFAULT_CONTROLLER
    simulator: str = "fast"
    latency: str = "measured"
    #: A position error to the plan above this [m] starts a replan (0: never).
    track_limit: float = 5.0
    replan: bool = True
    knowledge: str = "sensed"
    #: Wall-clock limit of one Drake integration [s].
    drake_wall_limit: float = 600.0

    def check(self, where: str) -> FlightSettings:
        """The cross-field rules: the flown record must fit in memory; the compiled
        simulator flies the autopilot only."""
        n = self.max_flight_time / self.sample_dt
        if n > MAX_SAMPLES:
            raise fail(where, "flight.max_flight_time", f"{self.max_flight_time:g} s at "
                       f"sample_dt {self.sample_dt:g} s would log {n:.3g} samples (at most "
                       f"{MAX_SAMPLES:g})", "shorten max_flight_time or coarsen sample_dt")
        if self.simulator == "fast" and self.controller != COMPILED:
            raise fail(where, "flight.simulator", f"the compiled simulator flies the "
                       f"{COMPILED!r} controller only, not {self.controller!r}",
                       'use simulator = "drake"')
        return self

    @property
    def latency_kind(self) -> tuple[str, float]:
        return parse_latency(self.latency)


#: The range of each flight setting [s, m]: finite, physical, and bounded so that no
#: flight can run or allocate without limit.
FLIGHT_FIELDS: dict[str, Field] = {
    "period": _within(0.0, 60.0, "use a replanning period of a few seconds, e.g. 1.0",
                      open_low=True),
    "sensing_range": _within(0.0, 10_000.0, "give a range in metres, e.g. 60.0"),
    "goal_radius": _within(0.0, 1000.0, "give a radius in metres, e.g. 5.0", open_low=True),
    "min_horizon": _within(1.0, 600.0, "use at least 1 s (the lower bound of t_f), e.g. 2.0"),
    "sample_dt": _within(0.001, 0.1, "use a tick of 0.1 s or finer (a sensor rate of 10 Hz "
                         "or more), e.g. 0.02"),
    "solve_cap": _within(1.0, 10.0, "use 1.5 (a cap of one period or less would change "
                         "which replans are on time)", open_low=True),
    "accuracy": _within(1e-12, 1e-4, "use 1e-8"),
    "max_flight_time": _within(0.0, 3600.0, "give a bound in seconds, e.g. 120.0",
                               open_low=True),
    "controller": Field(choice(controller_names)),
    "simulator": Field(choice(lambda: SIMULATORS)),
    "latency": Field(text, _latency_ok, 'must be "measured", "model" or "fixed:<s>" with '
                     "0 <= s <= 60", 'e.g. "model" or "fixed:0.05"'),
    "track_limit": _within(0.0, 1000.0, "give a distance in metres (0: off), e.g. 5.0"),
    "replan": Field(boolean),
    "knowledge": Field(choice(lambda: KNOWLEDGE)),
    "drake_wall_limit": _within(1.0, 86400.0, "give seconds, e.g. 600.0"),
}


@dataclass(frozen=True)
class Mission:
    """One mission: the take-off scenario, the hidden spheres, the disturbance, the guess."""

    name: str
    scenario: Scenario
    hidden: tuple[Sphere, ...] = ()
    gusts: Gusts = Gusts()
    gust_seed: int = 0
    mismatch: Mismatch = Mismatch()
    x0: tuple[float, ...] = ()
    seed: int = 0
    #: Keep the full flown time history and every plan flown (for figures and the replay).
    record: bool = False
    #: The hidden sphere's placement: "on" the straight route, "off" it, or "" (none).
    threat: str = ""
    #: The wind seed's index among the mission's paired winds.
    wind: int = 0

    def spheres(self) -> tuple[Sphere, ...]:
        return tuple(self.scenario.spheres) + tuple(self.hidden)


@dataclass
class Plan:
    """A plan in force: its problem and design, the mission time of its origin (tau = 0,
    the moment it was planned for) and of its takeover."""

    problem: Problem
    x: np.ndarray
    origin: float
    takeover: float

    @cached_property
    def coef(self) -> np.ndarray:
        return reference_coefficients(self.problem, self.x)

    @property
    def t_f(self) -> float:
        return float(self.x[6])

    @cached_property
    def commands(self):
        """The command trajectory of the plan's nodes (what ``feedforward`` flies)."""
        tr = TrajectoryModel(self.problem).trajectory(self.x)
        return plan_commands(tr.t, tr.T, tr.L, tr.attitude.R)

    @property
    def end(self) -> float:
        return self.origin + self.t_f

    def points(self, n: int = 50) -> dict[str, list]:
        """The planned path at n times from its takeover to its end (for the record)."""
        t = np.linspace(self.takeover, self.end, n)
        r = np.empty((n, 3))
        v, a = np.empty(3), np.empty(3)
        for j, tj in enumerate(t):
            fastsim.reference(self.coef, self.t_f, tj - self.origin, r[j], v, a)
        return dict(t=t.tolist(), r=r.tolist())


def preset_planner(preset: Preset, cap: float | None = None) -> Planner:
    """The planner of a preset: :func:`solve_preset` with its budgets (and ``cap`` [s])."""
    def plan(problem: Problem, x0: np.ndarray, seed: int) -> SolveResult:
        return solve_preset(problem, preset, x0=x0, seed=seed, trace=False,
                            max_time=None if cap is None else min(cap, preset.max_time or cap))
    return plan


class _Latency:
    """The latency of each replan and the prediction horizon it implies (module docstring)."""

    def __init__(self, settings: FlightSettings, quantiles: np.ndarray | None, seed: list[int]):
        self.kind, self.fixed = settings.latency_kind
        if self.kind == "model" and quantiles is None and settings.replan:
            raise ValueError("latency = \"model\" needs the configuration's latency quantiles "
                             "-- fix: add them to the study's latency model, or use "
                             "latency = \"measured\"")
        self.q = None if quantiles is None else np.asarray(quantiles, float)
        self.rng = np.random.default_rng(seed)
        self.measured: list[float] = []

    def draw(self) -> float | None:
        """The latency if known before solving (model, fixed), else None."""
        if self.kind == "fixed":
            return self.fixed
        if self.kind == "model":
            u = self.rng.uniform()
            return float(np.interp(u, np.linspace(0.0, 1.0, len(self.q)), self.q))
        return None

    def horizon(self, known: float | None) -> float:
        if known is not None:
            return known
        return float(np.median(self.measured)) if self.measured else 0.0


def fly(problem: Problem, mission: Mission, preset: Preset | None = None,
        settings: FlightSettings = FlightSettings(), *, planner: Planner | None = None,
        preflight: Planner | None = None,
        latency_model: np.ndarray | None = None) -> dict[str, Any]:
    """Fly one mission with a planner in the loop; returns the flight record (a dict).

    Parameters
    ----------
    problem : Problem
        The mission's problem (model options, aircraft, limits, end state); its scenario
        is replaced by the mission's.
    mission : Mission
    preset : Preset, optional
        The configuration (its planner); or pass ``planner`` (and ``preflight``).
    settings : FlightSettings
    planner, preflight : callable, optional
        ``(problem, x0, seed) -> SolveResult``: the in-flight planner and the pre-flight
        one (default: the preset, capped at ``solve_cap`` periods in flight, its own
        budget before it).
    latency_model : array, optional
        The configuration's latency quantiles [s] at evenly spaced probabilities 0..1
        (for ``latency = "model"``).
    """
    if planner is None:
        if preset is None:
            raise ValueError("fly needs a preset or a planner")
        planner = preset_planner(preset, settings.solve_cap * settings.period)
        preflight = preflight or preset_planner(preset)
    preflight = preflight or planner
    period, cap = settings.period, settings.solve_cap * settings.period
    latency = _Latency(settings, latency_model, [mission.seed, mission.gust_seed, 7])
    omniscient = settings.knowledge == "omniscient"
    known = list(mission.scenario.spheres) + (list(mission.hidden) if omniscient else [])
    base = replace(problem, scenario=mission.scenario)
    x0 = np.asarray(mission.x0, float) if mission.x0 else (base.bounds.lower + np.asarray(
        base.bounds.upper)) / 2
    first = preflight(replace(base, scenario=replace(base.scenario, spheres=tuple(known))),
                      x0, mission.seed)
    plan = Plan(base, np.asarray(first.x, float), 0.0, 0.0)
    duration = settings.max_flight_time + 2 * cap + settings.period
    sim = make_flight(settings.simulator, base, mission, settings, duration)
    p0, v0, _, _ = end_states(base)
    sim.start(plan, np.concatenate([p0, v0, [0.0]]))
    hidden = list(mission.hidden)
    sensors = Sensors(np.array([s.centre for s in hidden], float).reshape(-1, 3),
                      np.array([s.radius for s in hidden], float),
                      np.full(len(hidden), omniscient, dtype=np.bool_), settings.sensing_range,
                      settings.track_limit)
    revealed: list[tuple[int, float]] = []
    replans: list[dict[str, Any]] = []
    flown = [dict(takeover=0.0, x=plan.x.tolist(), nodes=plan.points())]
    departed = False

    def on_event(ev: int, idx: int) -> str | None:
        nonlocal departed
        if ev == fastsim.DEPARTED:
            departed = True
        elif ev == fastsim.SEEN:
            sensors.seen[idx] = True
            known.append(hidden[idx])
            revealed.append((idx, sim.t))
            return "seen"
        elif ev == fastsim.TRACKING:
            sensors.track_limit = 0.0  # re-armed by the next takeover
            return "tracking"
        return None

    next_periodic = period if settings.replan else math.inf
    pending: str | None = None
    while not departed:
        end = min(plan.end, settings.max_flight_time)
        if sim.t >= end - 1e-9:
            break
        reason, pending = pending, None
        if reason is None:
            reason = on_event(*sim.advance(min(next_periodic, end), sensors))
            if departed or sim.t >= end - 1e-9:
                break
            reason = reason or "period"
        if not settings.replan:
            continue
        t_k = sim.t
        drawn = latency.draw()
        h = latency.horizon(drawn)
        if plan.end - (t_k + h) < settings.min_horizon:
            next_periodic = math.inf  # too close to the end to replan: fly it out
            continue
        c0 = time.perf_counter()
        y = sim.state()
        entry: dict[str, Any] = dict(t=t_k, reason=reason, horizon=h, known=len(known))
        try:
            r_p, v_p, a_p = sim.predict(plan, y, t_k, h)
        except RuntimeError as exc:  # the nominal aircraft departs within the horizon: no plan
            entry.update(takeover=t_k, latency=0.0, t_calc=0.0, success=False, on_time=False,
                         outcome="failed", status="no_prediction", objective=float("nan"),
                         t_f=float("nan"), message=f"{type(exc).__name__}: {str(exc)[:200]}")
            replans.append(entry)
            next_periodic = t_k + period
            continue
        prob = replanning_problem(base, r_p, v_p, a_p, spheres=known)
        guess = replan_guess(prob, plan.x, plan.end - (t_k + h))
        skip = drawn is not None and drawn > period
        res = None if skip else planner(prob, guess, mission.seed * 1000 + len(replans) + 1)
        measured = time.perf_counter() - c0
        L = measured if drawn is None else drawn
        if drawn is None:
            latency.measured.append(measured)
        success = res is not None and bool(res.success)
        on_time = success and L <= period
        outcome = "on_time" if on_time else "late" if L > period else "failed"
        # the old plan flies on while the planner works (sensing goes on; an event waits)
        t_ready = t_k + min(L, cap)
        while not departed and sim.t < min(t_ready, plan.end) - 1e-12:
            pending = on_event(*sim.advance(min(t_ready, plan.end), sensors)) or pending
        entry.update(takeover=sim.t, latency=L, measured=measured,
                     t_calc=res.t_calc if res is not None else float("nan"), success=success,
                     on_time=on_time, outcome=outcome,
                     status="skipped_late" if res is None else str(res.status.value),
                     objective=res.objective if res is not None else float("nan"),
                     t_f=float(res.x[6]) if res is not None else float("nan"),
                     start=dict(r=r_p.tolist(), v=v_p.tolist(), a=a_p.tolist()))
        if not departed and abs(sim.t - (t_k + h)) < 1e-9:  # flown against predicted start
            entry["prediction_error"] = float(np.linalg.norm(sim.state()[:3] - r_p))
        replans.append(entry)
        if on_time and not departed and sim.t >= t_ready - 1e-9:
            plan = Plan(prob, np.asarray(res.x, float), t_k + h, sim.t)
            sim.switch(plan)
            sensors.track_limit = settings.track_limit
            if mission.record:
                flown.append(dict(takeover=plan.takeover, x=plan.x.tolist(), nodes=plan.points()))
        next_periodic = t_k + period if settings.replan else math.inf
    t_end = sim.t if departed else min(plan.end, settings.max_flight_time)
    t, ys, us, ws = sim.log()
    record = judge_flight(base, mission, settings, t, ys[:, :7], us, ws, sim.state()[:7], t_end)
    record["departed"] = departed
    if departed:
        record.update(success=False, message=f"departed controlled flight at t = {t_end:.2f} s "
                      "(airspeed below stall, or a lift beyond C_L,max)")
    record.update(
        status="flown", mission=mission.name,
        preflight=dict(success=bool(first.success), t_calc=first.t_calc,
                       objective=first.objective, status=first.status.value,
                       x=list(map(float, first.x))),
        replans=replans, revealed=revealed, n_replans=len(replans),
        on_time=sum(r["outcome"] == "on_time" for r in replans),
        late=sum(r["outcome"] == "late" for r in replans),
        failed=sum(r["outcome"] == "failed" for r in replans),
        capped=sum(r.get("measured", 0.0) >= 0.95 * cap for r in replans),
        plans=flown if mission.record else [flown[0]], threat=mission.threat, wind=mission.wind)
    return record


def judge_flight(problem: Problem, mission: Mission, settings: FlightSettings, t: np.ndarray,
                 state: np.ndarray, commands: np.ndarray, wind: np.ndarray, end: np.ndarray,
                 t_end: float) -> dict[str, Any]:
    """The mission's measures from the flown record (every sample up to ``t_end``) and
    the state ``end`` at ``t_end`` (the goal test)."""
    keep = t <= t_end + 1e-9
    t, state, commands, wind = t[keep], state[keep], commands[keep], wind[keep]
    r, v = state[:, 0:3], state[:, 3:6]
    lim, ac = problem.limits, problem.aircraft
    v_a = v - wind
    speed = np.linalg.norm(v_a, axis=1)
    x_a = v_a / speed[:, None]
    mass = ac.mass * mission.mismatch.mass
    thrust, lift = commands[:, 0], commands[:, 1]
    load = lift / (mass * ac.g)
    s = -x_a[:, 2]
    c = np.stack([lim.z_min - r[:, 2], r[:, 2] - lim.z_max, lim.thrust_min - thrust,
                  thrust - lim.thrust_max, ac.v_stall - speed, speed - lim.speed_max,
                  lim.load_min - load, load - lim.load_max, -lim.pitch_sin_max - s,
                  s - lim.pitch_sin_max], axis=1)
    worst = dict(zip(PERFORMANCE_NAMES, map(float, c.max(axis=0))))
    tol = problem.model.feasibility_tol
    limits_held = bool(c.max() <= tol)
    spheres = mission.spheres()
    clear = {}
    for name, group in (("known", mission.scenario.spheres), ("hidden", mission.hidden)):
        if group:
            centres = np.array([sp.centre for sp in group])
            radii = np.array([sp.radius for sp in group])
            clear[name] = float((np.linalg.norm(r[:, None, :] - centres[None], axis=2) - radii).min())
        else:
            clear[name] = float("inf")
    min_clearance = min(clear.values()) if spheres else float("inf")
    goal = np.asarray(problem.scenario.end, float)
    miss = float(np.linalg.norm(end[:3] - goal))
    reached = miss <= settings.goal_radius
    entered = min_clearance < 0.0
    path = float(np.linalg.norm(np.diff(np.vstack([r, end[:3]]), axis=0), axis=1).sum())
    out = dict(success=bool(reached and not entered and limits_held), reached_goal=bool(reached),
               entered_sphere=bool(entered), limits_held=limits_held, worst_limits=worst,
               min_clearance=min_clearance, min_clearance_known=clear["known"],
               min_clearance_hidden=clear["hidden"], goal_miss=miss, fuel=float(end[6]),
               path_length=path, time_to_goal=float(t_end) if reached else float("nan"),
               flight_time=float(t_end), samples=len(t))
    step = max(1, int(round(0.2 / settings.sample_dt)))
    out["path"] = dict(t=t[::step].tolist(), r=r[::step].tolist())
    if mission.record:
        lift_dir = -commands[:, 5:8] / np.linalg.norm(commands[:, 5:8], axis=1)[:, None]
        lift_dir -= np.sum(lift_dir * x_a, axis=1)[:, None] * x_a
        z_w = -lift_dir / np.linalg.norm(lift_dir, axis=1)[:, None]
        R = np.stack([x_a, np.cross(z_w, x_a), z_w], axis=-1)
        out["history"] = dict(t=t.tolist(), r=r.tolist(), T=thrust.tolist(), V=speed.tolist(),
                              M=load.tolist(), s=s.tolist(), fuel=state[:, 6].tolist(),
                              wind=wind.tolist(), quaternion=rotation_to_quaternion(R).tolist())
    return out


def mission_document(mission: Mission, settings: FlightSettings,
                     latency_model: Any = None) -> dict[str, Any]:
    """The mission, flight settings and latency model as data (a record's identity)."""
    doc = dict(mission=asdict(mission), flight=asdict(settings), flight_version=FLIGHT_VERSION)
    if settings.latency_kind[0] == "model":
        doc["latency_model"] = None if latency_model is None else list(map(float, latency_model))
    return doc


def flight_line(name: str, configuration: str, r: dict[str, Any]) -> str:
    """The one-line account of a flown mission (what ``fly`` prints): every figure with
    its unit, the performance limits as their least margin (negative: violated)."""
    limit, least = least_margin(margins(r["worst_limits"]))
    return (f"{name} flown with {configuration}: "
            f"{'SUCCESS' if r['success'] else 'FAILED'} (goal missed by {r['goal_miss']:.2f} m, "
            f"{'a sphere entered' if r['entered_sphere'] else 'no sphere entered'}, limits "
            f"{'held' if r['limits_held'] else 'not held'}: least margin {least:.3g} "
            f"{bracket(constraint_unit(limit))} ({limit})); min clearance "
            f"{r['min_clearance']:.2f} m; replans on time {r['on_time']}/{r['n_replans']} "
            f"(late {r['late']}, failed {r['failed']}); fuel {1e3 * r['fuel']:.2f} g; "
            f"path {r['path_length']:.1f} m; flight {r['flight_time']:.2f} s")
