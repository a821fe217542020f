"""Closed-loop flight: a planner replanning in the loop of a Drake simulation of the aircraft.

One mission (:func:`fly`):

1. **Pre-flight plan.** The configuration plans the mission's scenario (the obstacles
   known at take-off) from the mission's initial guess, before the clock starts (its
   t_calc is recorded, not flown).
2. **Flight.** The plant (:class:`formulations.plant.PointMass`) flies the plan's
   commands through the mission's wind and model mismatch.
3. **Replanning, every ``period`` seconds.** At t_k the planner measures the state, learns
   of any hidden sphere within ``sensing_range``, predicts the state at the takeover
   t_k + period (the nominal plant, no wind, under the plan in force) and solves the
   replanning problem from it (:mod:`formulations.replan`: that position and velocity,
   the start acceleration the plan in force commands there). Its latency is the wall
   clock of the planning call, measured here (a t_calc, everything included). The new
   plan takes over at t_k + period only if it is feasible and ready by then; otherwise
   the slot is missed, *late* (not ready within the period) or *failed* (ready, but
   infeasible), and the old plan flies on.
4. **End.** No replan is started whose takeover would leave less than ``min_horizon`` of
   the plan in force; the flight ends when that plan ends (its t_f), or at
   ``max_flight_time``, or when the aircraft departs controlled flight (its airspeed
   below half the stall speed, :data:`formulations.plant.DEPARTURE_SPEED`, or the
   integration failing): a failed mission, judged up to that moment.

The flown record, sampled every ``sample_dt`` (the simulator's resolution for the
judgement), gives the mission's measures (:func:`judge_flight`): the goal reached within
``goal_radius``, no sphere entered (true radii, without the planner's 1 m margin), every
performance limit held within the feasibility tolerance, the minimum clearance, the
share of replans on time, fuel, path length and time to goal.

A replan's solve is stopped at ``solve_cap`` periods: a plan not ready within one period
misses its slot whatever it would have returned later, so the cap changes no outcome,
only bounds the study's cost (such a replan's latency is then censored at the cap).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource

from formulations.dynamics import rotation_to_quaternion
from formulations.fields import Field, choice, fail, number
from formulations.model import PERFORMANCE_NAMES, TrajectoryModel
from formulations.plant import Gusts, Mismatch, PointMass, gust_series, plan_commands
from formulations.problem import Problem, Scenario, Sphere
from formulations.replan import replan_guess, replanning_problem
from runners.backends.preset import Preset
from runners.backends.result import SolveResult
from runners.backends.solve import solve_preset
from runners.flight.controllers import DEFAULT as DEFAULT_CONTROLLER
from runners.flight.controllers import controller_names, get_controller

#: Version of what a flight computes: part of every mission record's identity.
FLIGHT_VERSION = "3"

Planner = Callable[[Problem, np.ndarray, int], SolveResult]


#: The most samples a flight may log (``max_flight_time / sample_dt``): each is a few
#: dozen floats, so this bounds a flight's memory to about 0.5 GiB.
MAX_SAMPLES = 1_000_000


def _within(low: float, high: float, fix: str, *, open_low: bool = False) -> Field:
    ok = (lambda v: low < v <= high) if open_low else (lambda v: low <= v <= high)
    return Field(number, ok, f"must be in {'(' if open_low else '['}{low:g}, {high:g}]", fix)


@dataclass(frozen=True)
class FlightSettings:
    """The closed loop's settings (one home: a mission study's ``[flight]`` table; their
    rules in :data:`FLIGHT_FIELDS`)."""

    period: float = 1.0
    sensing_range: float = 60.0
    goal_radius: float = 5.0
    min_horizon: float = 2.0
    sample_dt: float = 0.02
    solve_cap: float = 1.5
    accuracy: float = 1e-8
    max_flight_time: float = 120.0
    #: What flies the plan in force (:mod:`runners.flight.controllers`).
    controller: str = DEFAULT_CONTROLLER

    def check(self, where: str) -> FlightSettings:
        """The cross-field rule: the flown record must fit in memory."""
        n = self.max_flight_time / self.sample_dt
        if n > MAX_SAMPLES:
            raise fail(where, "flight.max_flight_time", f"{self.max_flight_time:g} s at "
                       f"sample_dt {self.sample_dt:g} s would log {n:.3g} samples (at most "
                       f"{MAX_SAMPLES:g})", "shorten max_flight_time or coarsen sample_dt")
        return self


#: The range of each flight setting [s, m]: finite, physical, and bounded so that no
#: flight can run or allocate without limit.
FLIGHT_FIELDS: dict[str, Field] = {
    "period": _within(0.0, 60.0, "use a replanning period of a few seconds, e.g. 1.0",
                      open_low=True),
    "sensing_range": _within(0.0, 10_000.0, "give a range in metres, e.g. 60.0"),
    "goal_radius": _within(0.0, 1000.0, "give a radius in metres, e.g. 5.0", open_low=True),
    "min_horizon": _within(1.0, 600.0, "use at least 1 s (the lower bound of t_f), e.g. 2.0"),
    "sample_dt": _within(0.0, 0.1, "use a resolution of 0.1 s or finer, e.g. 0.02",
                         open_low=True),
    "solve_cap": _within(1.0, 10.0, "use 1.5 (a cap of one period or less would change "
                         "which replans are on time)", open_low=True),
    "accuracy": _within(1e-12, 1e-4, "use 1e-8"),
    "max_flight_time": _within(0.0, 3600.0, "give a bound in seconds, e.g. 120.0",
                               open_low=True),
    "controller": Field(choice(controller_names)),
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

    def spheres(self) -> tuple[Sphere, ...]:
        return tuple(self.scenario.spheres) + tuple(self.hidden)


@dataclass
class Plan:
    """A plan in force: its problem, design, takeover time and command trajectory."""

    problem: Problem
    x: np.ndarray
    takeover: float
    commands: Any = field(repr=False)
    nodes: np.ndarray = field(repr=False)  # (N, 3) planned positions
    t_nodes: np.ndarray = field(repr=False)  # mission times of the nodes
    v0: np.ndarray = field(repr=False)  # planned start velocity

    @classmethod
    def make(cls, problem: Problem, x: np.ndarray, takeover: float) -> Plan:
        tr = TrajectoryModel(problem).trajectory(x)
        return cls(problem, np.asarray(x, float), takeover,
                   plan_commands(tr.t, tr.T, tr.L, tr.attitude.R), tr.r, takeover + tr.t, tr.v[0])

    @property
    def end(self) -> float:
        return self.takeover + float(self.x[6])


class _Loop:
    """The flown diagram (wind, mismatch) and the planner's nominal copy (for predictions)."""

    def __init__(self, problem: Problem, mission: Mission, settings: FlightSettings) -> None:
        ac = problem.aircraft
        airspeed = problem.boundary.speed
        duration = settings.max_flight_time + settings.period
        controller = get_controller(settings.controller)
        self.plant, self.commands, self.sim, self.logs = self._build(
            ac, mission.mismatch, gust_series(mission.gusts, duration, airspeed, mission.gust_seed),
            settings, controller, log=True)
        self.nominal, self.nominal_commands, self.nominal_sim, _ = self._build(
            ac, Mismatch(), None, settings, controller, log=False)

    @staticmethod
    def _build(ac, mismatch, wind, settings, controller, log):
        b = DiagramBuilder()
        plant = b.AddSystem(PointMass(ac, mismatch))
        commands = b.AddSystem(controller.system(ac))
        b.Connect(commands.GetOutputPort("command"), plant.command)
        if commands.HasInputPort("state"):  # a controller that closes a loop
            b.Connect(plant.get_output_port(), commands.GetInputPort("state"))
        source = TrajectorySource(wind) if wind is not None else ConstantVectorSource(np.zeros(3))
        wind_src = b.AddSystem(source)
        b.Connect(wind_src.get_output_port(), plant.wind)
        logs = None
        if log:
            logs = tuple(LogVectorOutput(port, b, settings.sample_dt) for port in
                         (plant.get_output_port(), commands.GetOutputPort("command"),
                          wind_src.get_output_port()))
        diagram = b.Build()
        sim = Simulator(diagram)
        integrator = sim.get_mutable_integrator()
        integrator.set_target_accuracy(settings.accuracy)
        integrator.set_maximum_step_size(settings.sample_dt)
        return plant, commands, sim, logs

    def _sub(self, sim, system):
        return system.GetMyMutableContextFromRoot(sim.get_mutable_context())

    def start(self, plan: Plan, r0: np.ndarray, v0: np.ndarray) -> None:
        self._sub(self.sim, self.plant).SetContinuousState(np.concatenate([r0, v0, [0.0]]))
        self.switch(plan)
        self.sim.Initialize()

    def switch(self, plan: Plan) -> None:
        self.commands.switch(self._sub(self.sim, self.commands), plan.commands, plan.takeover)

    def state(self) -> np.ndarray:
        return self._sub(self.sim, self.plant).get_continuous_state_vector().CopyToVector()

    def advance(self, t: float) -> bool:
        """Fly on to mission time t; False if the aircraft departed controlled flight on
        the way (airspeed below half the stall speed, or the integration failed)."""
        try:
            self.sim.AdvanceTo(t)
        except RuntimeError as exc:
            self.departure = f"{type(exc).__name__}: {exc}"
            return False
        return True

    departure: str | None = None

    @property
    def time(self) -> float:
        return self.sim.get_context().get_time()

    def predict(self, plan: Plan, t: float, state: np.ndarray, horizon: float):
        """(r, v, a) at t + horizon from ``state`` at t: the nominal plant, no wind, under
        ``plan``'s commands (what the planner can know)."""
        ctx = self.nominal_sim.get_mutable_context()
        ctx.SetTime(t)
        self._sub(self.nominal_sim, self.nominal).SetContinuousState(state)
        self.nominal_commands.switch(self._sub(self.nominal_sim, self.nominal_commands),
                                     plan.commands, plan.takeover)
        self.nominal_sim.Initialize()
        self.nominal_sim.AdvanceTo(t + horizon)
        x = self._sub(self.nominal_sim, self.nominal).get_continuous_state_vector().CopyToVector()
        u = plan.commands.value(min(t + horizon - plan.takeover, plan.commands.end_time())).ravel()
        return x[0:3], x[3:6], self.nominal.acceleration(x[3:6], u, np.zeros(3))

    def log_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, state, commands, wind) sampled every sample_dt."""
        ctx = self.sim.get_context()
        logs = [lg.FindLog(ctx) for lg in self.logs]
        t = logs[0].sample_times()
        return t, logs[0].data().T, logs[1].data().T, logs[2].data().T


def preset_planner(preset: Preset, cap: float | None = None) -> Planner:
    """The planner of a preset: :func:`solve_preset` with its budgets (and ``cap`` [s])."""
    def plan(problem: Problem, x0: np.ndarray, seed: int) -> SolveResult:
        return solve_preset(problem, preset, x0=x0, seed=seed, trace=False,
                            max_time=None if cap is None else min(cap, preset.max_time or cap))
    return plan


def fly(problem: Problem, mission: Mission, preset: Preset | None = None,
        settings: FlightSettings = FlightSettings(), *, planner: Planner | None = None,
        preflight: Planner | None = None) -> dict[str, Any]:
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
    """
    if planner is None:
        if preset is None:
            raise ValueError("fly needs a preset or a planner")
        planner = preset_planner(preset, settings.solve_cap * settings.period)
        preflight = preflight or preset_planner(preset)
    preflight = preflight or planner
    base = replace(problem, scenario=mission.scenario)
    x0 = np.asarray(mission.x0, float) if mission.x0 else (base.bounds.lower + np.asarray(
        base.bounds.upper)) / 2
    first = preflight(base, x0, mission.seed)
    plan = Plan.make(base, np.asarray(first.x), 0.0)
    loop = _Loop(base, mission, settings)
    loop.start(plan, plan.nodes[0], plan.v0)
    known = list(mission.scenario.spheres)
    hidden = list(mission.hidden)
    revealed: list[tuple[int, float]] = []
    replans: list[dict[str, Any]] = []
    flown = [dict(takeover=0.0, x=plan.x.tolist(), nodes=_decimate(plan.t_nodes, plan.nodes))]
    period = settings.period
    k = 0
    while True:
        t_k = k * period
        takeover = t_k + period
        if takeover > plan.end - settings.min_horizon or takeover > settings.max_flight_time:
            break
        if not loop.advance(t_k):
            break
        state = loop.state()
        for s in list(hidden):  # sensing: a hidden sphere within range
            if np.linalg.norm(state[:3] - s.centre) - s.radius <= settings.sensing_range:
                known.append(s)
                hidden.remove(s)
                revealed.append((mission.hidden.index(s), t_k))
        try:
            r_p, v_p, a_p = loop.predict(plan, t_k, state, period)
        except RuntimeError as exc:  # the nominal aircraft departs within the period: no plan
            replans.append(dict(t=t_k, takeover=takeover, latency=0.0, t_calc=0.0, success=False,
                                on_time=False, outcome="failed", status="no_prediction",
                                objective=float("nan"), known=len(known), t_f=float("nan"),
                                message=f"{type(exc).__name__}: {str(exc)[:200]}"))
            if not loop.advance(takeover):
                break
            k += 1
            continue
        prob = replanning_problem(base, r_p, v_p, a_p, spheres=known)
        guess = replan_guess(prob, plan.x, plan.end - takeover)
        c0 = time.perf_counter()
        res = planner(prob, guess, mission.seed * 1000 + k + 1)
        latency = time.perf_counter() - c0
        on_time = bool(res.success) and latency <= period
        # a slot is missed late (not ready within the period, whatever the design) or
        # failed (ready in time, but infeasible)
        outcome = "on_time" if on_time else "late" if latency > period else "failed"
        entry = dict(t=t_k, takeover=takeover, latency=latency, t_calc=res.t_calc,
                     success=bool(res.success), on_time=on_time, outcome=outcome,
                     status=str(res.status.value),
                     objective=res.objective, known=len(known), t_f=float(res.x[6]))
        if not loop.advance(takeover):
            break
        flown_state = loop.state()
        entry["prediction_error"] = float(np.linalg.norm(flown_state[:3] - r_p))
        entry["start"] = dict(r=r_p.tolist(), v=v_p.tolist(), a=a_p.tolist())
        entry["flown"] = dict(r=flown_state[0:3].tolist(), v=flown_state[3:6].tolist())
        replans.append(entry)
        if on_time:
            plan = Plan.make(prob, np.asarray(res.x), takeover)
            loop.switch(plan)
            if mission.record:
                flown.append(dict(takeover=takeover, x=plan.x.tolist(),
                                  nodes=_decimate(plan.t_nodes, plan.nodes)))
        k += 1
    t_end = min(plan.end, settings.max_flight_time)
    if loop.departure is None:
        loop.advance(t_end)
    if loop.departure is not None:  # judged up to the departure, a failed mission
        t_end = loop.time
    record = judge_flight(base, mission, settings, *loop.log_data(), loop.state(), t_end)
    record["departed"] = loop.departure is not None
    if loop.departure is not None:
        record.update(success=False, message=f"departed controlled flight at t = {t_end:.2f} s: "
                      f"{loop.departure[:200]}")
    record.update(
        mission=mission.name, preflight=dict(success=bool(first.success), t_calc=first.t_calc,
                                             objective=first.objective, status=first.status.value,
                                             x=list(map(float, first.x))),
        replans=replans, revealed=revealed, n_replans=len(replans),
        on_time=sum(r["outcome"] == "on_time" for r in replans),
        late=sum(r["outcome"] == "late" for r in replans),
        failed=sum(r["outcome"] == "failed" for r in replans),
        plans=flown if mission.record else [flown[0]])
    return record


def _decimate(t: np.ndarray, r: np.ndarray, every: int = 8) -> dict[str, list]:
    idx = np.unique(np.r_[np.arange(0, len(t), every), len(t) - 1])
    return dict(t=t[idx].tolist(), r=r[idx].tolist())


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


def mission_document(mission: Mission, settings: FlightSettings) -> dict[str, Any]:
    """The mission and flight settings as data (for a record's identity)."""
    flight = asdict(settings)
    if flight["controller"] == DEFAULT_CONTROLLER:  # the flights made before controllers
        del flight["controller"]                    # existed keep their identity
    return dict(mission=asdict(mission), flight=flight, flight_version=FLIGHT_VERSION)


def flight_line(name: str, configuration: str, r: dict[str, Any]) -> str:
    """The one-line account of a flown mission (what ``fly`` prints)."""
    return (f"{name} flown with {configuration}: "
            f"{'SUCCESS' if r['success'] else 'FAILED'} (goal missed by {r['goal_miss']:.2f} m, "
            f"{'a sphere entered' if r['entered_sphere'] else 'no sphere entered'}, limits "
            f"{'held' if r['limits_held'] else 'not held'}); min clearance "
            f"{r['min_clearance']:.2f} m; replans on time {r['on_time']}/{r['n_replans']} "
            f"(late {r['late']}, failed {r['failed']}); fuel {1e3 * r['fuel']:.2f} g; "
            f"path {r['path_length']:.1f} m; flight {r['flight_time']:.2f} s")
