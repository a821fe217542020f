"""The two simulators of a flight: the Drake diagram (the reference) and the compiled one.

Both fly the same plant under the same controller through the same wind and stop at the
same sensor ticks (every ``sample_dt``: :func:`formulations.fastsim.tick` decides the
events for both), logging each tick. ``drake``: :class:`formulations.plant.PointMass`, the
controller's Drake system and the wind as a ``TrajectorySource`` in one ``Diagram``,
integrated by Drake's error-controlled RK3 at the flight's ``accuracy``. ``fast``:
:mod:`formulations.fastsim`, RK4 at a fixed step (the autopilot only). tests/test_autopilot.py
checks that they agree.

The planner's prediction (``predict``, the same for both) is the planner's own model, not
the simulated world: the nominal aircraft, still air, the autopilot, compiled, from the
measured state.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from idto_study.formulations import fastsim
from idto_study.formulations.autopilot import Gains, aircraft_vector, limits_vector
from idto_study.formulations.plant import Mismatch, PointMass, gust_table
from idto_study.formulations.problem import Problem
from idto_study.runners.flight.controllers import get_controller

#: RK4 steps per sensor tick of the compiled simulator (0.01 s at the default tick).
SUBSTEPS = 2


class FlightOverrun(RuntimeError):
    """A Drake integration ran past its wall-clock limit."""


@dataclass
class Sensors:
    """What a sensor tick tests: hidden spheres (``seen`` marks those already known), the
    sensing range [m] and the tracking-error trigger [m] (0: off)."""

    centres: np.ndarray
    radii: np.ndarray
    seen: np.ndarray
    sensing: float
    track_limit: float = 0.0


#: Still air and no sensors: the prediction's world.
_STILL = (1.0, np.zeros((2, 3)))
_NO_SENSORS = (np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.bool_))


class _Base:
    def __init__(self, problem: Problem, wind: tuple[float, np.ndarray], mismatch: Mismatch,
                 tick: float, capacity: int) -> None:
        self.ac = aircraft_vector(problem.aircraft)
        self.lim = limits_vector(problem.limits)
        self.gains = Gains().vector()
        self.w_dt, self.w_table = wind
        self.mismatch = mismatch
        self.tick = tick
        self.log_t = np.empty(capacity)
        self.log_y = np.empty((capacity, fastsim.N_Y))
        self.log_u = np.empty((capacity, 8))
        self.log_w = np.empty((capacity, 3))
        self.n_log = 0
        self.t = 0.0
        self.plan = None

    def predict(self, plan, y: np.ndarray, t: float, horizon: float):
        """(r, v, a) at t + horizon from state y at t: the nominal aircraft in still air
        under the autopilot following ``plan`` (what the planner can know), compiled."""
        z = np.array(y, float)
        t_end, ev, _, _ = fastsim.advance(
            z, t, t + horizon, self.tick, SUBSTEPS, plan.coef, plan.t_f, plan.origin, self.ac,
            self.lim, self.gains, 1.0, 1.0, *_STILL, *_NO_SENSORS, 0.0, 0.0, np.empty(0),
            np.empty((0, fastsim.N_Y)), np.empty((0, 8)), np.empty((0, 3)), 0)
        if ev == fastsim.DEPARTED:
            raise RuntimeError(f"the nominal aircraft departs within the prediction at t = "
                               f"{t_end:.2f} s")
        a = fastsim.acceleration(z, t + horizon, plan.coef, plan.t_f, plan.origin, self.ac,
                                 self.lim, self.gains, 1.0, 1.0, *_STILL)
        return z[0:3].copy(), z[3:6].copy(), a

    def log(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, state [r, v, fuel, integrator], commands, wind) at every tick so far."""
        n = self.n_log
        return self.log_t[:n], self.log_y[:n], self.log_u[:n], self.log_w[:n]


class FastFlight(_Base):
    """The compiled simulator."""

    def start(self, plan, y0: np.ndarray) -> None:
        self.y = np.zeros(fastsim.N_Y)
        self.y[:7] = y0
        self.switch(plan)

    def switch(self, plan) -> None:
        self.plan = plan

    def state(self) -> np.ndarray:
        return self.y.copy()

    def advance(self, t_stop: float, s: Sensors) -> tuple[int, int]:
        p = self.plan
        t, ev, idx, self.n_log = fastsim.advance(
            self.y, self.t, t_stop, self.tick, SUBSTEPS, p.coef, p.t_f, p.origin, self.ac,
            self.lim, self.gains, self.mismatch.mass, self.mismatch.drag, self.w_dt,
            self.w_table, s.centres, s.radii, s.seen, s.sensing, s.track_limit, self.log_t,
            self.log_y, self.log_u, self.log_w, self.n_log)
        self.t = t
        return ev, idx


class DrakeFlight(_Base):
    """The Drake diagram: plant, controller and wind source."""

    def __init__(self, problem: Problem, wind: tuple[float, np.ndarray], mismatch: Mismatch,
                 tick: float, capacity: int, controller: str, accuracy: float,
                 wall_limit: float) -> None:
        super().__init__(problem, wind, mismatch, tick, capacity)
        b = DiagramBuilder()
        self.plant = b.AddSystem(PointMass(problem.aircraft, mismatch))
        self.ctrl = b.AddSystem(get_controller(controller).system(problem.aircraft, problem.limits))
        b.Connect(self.ctrl.GetOutputPort("command"), self.plant.command)
        if self.ctrl.HasInputPort("state"):  # a controller that closes a loop
            b.Connect(self.plant.get_output_port(), self.ctrl.GetInputPort("state"))
        w = self.w_dt * np.arange(len(self.w_table))
        self.wind_src = b.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(w, self.w_table.T)))
        b.Connect(self.wind_src.get_output_port(), self.plant.wind)
        self.sim = Simulator(b.Build())
        integrator = self.sim.get_mutable_integrator()
        integrator.set_target_accuracy(accuracy)
        integrator.set_maximum_step_size(tick)
        self.wall_limit = wall_limit
        self._t0 = time.perf_counter()

    def _ctx(self, system):
        return system.GetMyMutableContextFromRoot(self.sim.get_mutable_context())

    def start(self, plan, y0: np.ndarray) -> None:
        self._ctx(self.plant).SetContinuousState(np.asarray(y0, float)[:7])
        self.switch(plan)
        self.sim.Initialize()

    def switch(self, plan) -> None:
        self.plan = plan
        self.ctrl.switch(self._ctx(self.ctrl), plan)

    def state(self) -> np.ndarray:
        y = np.zeros(fastsim.N_Y)
        y[:7] = self._ctx(self.plant).get_continuous_state_vector().CopyToVector()
        own = self._ctx(self.ctrl).get_continuous_state_vector().CopyToVector()
        y[7:7 + len(own)] = own
        return y

    def advance(self, t_stop: float, s: Sensors) -> tuple[int, int]:
        p, tick = self.plan, self.tick
        while self.t < t_stop - 1e-12:
            if time.perf_counter() - self._t0 > self.wall_limit:
                raise FlightOverrun(f"the Drake simulation ran past its {self.wall_limit:g} s limit")
            t_tick = (np.floor(self.t / tick + 1e-9) + 1) * tick
            t_to = min(t_tick, t_stop)
            try:
                self.sim.AdvanceTo(t_to)
            except RuntimeError:  # the plant's guard (half the stall speed) or the integrator
                self.t = self.sim.get_context().get_time()
                return fastsim.DEPARTED, -1
            self.t = t_to
            if abs(t_to - t_tick) < 1e-9:
                y = self.state()
                u = self.ctrl.GetOutputPort("command").Eval(self._ctx(self.ctrl))
                w = self.wind_src.get_output_port().Eval(self._ctx(self.wind_src))
                if self.n_log < len(self.log_t):
                    k = self.n_log
                    self.log_t[k], self.log_y[k], self.log_u[k], self.log_w[k] = t_to, y, u, w
                    self.n_log += 1
                ev, idx = fastsim.tick(y, u, w, t_to, p.coef, p.t_f, p.origin, self.ac, s.centres,
                                       s.radii, s.seen, s.sensing, s.track_limit)
                if ev != fastsim.NONE:
                    return ev, idx
        return fastsim.NONE, -1


def make_flight(kind: str, problem: Problem, mission, settings, duration: float):
    """The simulator ``kind`` ("fast" or "drake") of one mission."""
    wind = gust_table(mission.gusts, duration, problem.boundary.speed, mission.gust_seed)
    capacity = int(np.ceil(duration / settings.sample_dt)) + 4
    settings.check("flight settings")  # e.g. the compiled simulator flies the autopilot only
    if kind == "fast":
        return FastFlight(problem, wind, mission.mismatch, settings.sample_dt, capacity)
    return DrakeFlight(problem, wind, mission.mismatch, settings.sample_dt, capacity,
                       settings.controller, settings.accuracy, settings.drake_wall_limit)

