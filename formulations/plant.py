"""The aircraft flown forwards: a Drake point-mass plant, the commands a plan gives it, and wind.

The plan's inverse dynamics (the model's, :meth:`TrajectoryModel.trajectory`) gives at its
nodes the thrust T, the lift L and the wind-axes attitude (x_w, z_w). :class:`PlanCommands`
holds them first-order between the nodes, in mission time from the moment the plan took
over. :class:`PointMass` flies them:

    m' rddot = (T - D) x_a + L l + m' g e_z,     fuel' = T V_a SFC / eta

with the air-relative velocity v_a = rdot - w (w the wind input, NED), x_a = v_a / V_a,
the lift direction l = -z_w made normal to x_a (lift is normal to the relative wind), and
the drag from the polar at the lift coefficient the commanded lift needs at the actual
dynamic pressure, D = k_D qbar S C_D(L / (qbar S)). The autopilot is taken to hold the
commanded thrust, lift and bank; m' = k_m m and k_D are the model-mismatch factors (1 for
the nominal aircraft). With no wind and no mismatch these are the model's equations run
forwards, and the plant flies the plan (the closed-loop tests check it).

:func:`gust_series` is the disturbance: a steady wind plus, on each axis, a first-order
Gauss-Markov process (the first-order filter of the Dryden form, correlation time
L_u / V, standard deviation sigma), sampled exactly on a grid from a seed and held
first-order by a ``TrajectorySource``: the same seed gives the same gusts.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from idto_study.formulations.problem import Aircraft

E_Z = np.array([0.0, 0.0, 1.0])
#: Layout of the command vector: T, L, x_w (3), z_w (3).
N_COMMAND = 8
#: Layout of the plant state: r (3), v (3), fuel used [kg].
N_STATE = 7


#: Below this fraction of the stall speed the aircraft has departed controlled flight: the
#: plant stops the simulation there (an integrator would otherwise grind through
#: ever-smaller steps as the forces blow up at zero airspeed).
DEPARTURE_SPEED = 0.5


class Departure(RuntimeError):
    """The airspeed fell below ``DEPARTURE_SPEED`` times the stall speed."""


@dataclass(frozen=True)
class Mismatch:
    """The flown aircraft against the planned one: mass and drag scale factors."""

    mass: float = 1.0
    drag: float = 1.0


def plan_commands(t: np.ndarray, thrust: np.ndarray, lift: np.ndarray, R: np.ndarray) -> PiecewisePolynomial:
    """The command trajectory of a plan from its node values (first-order hold)."""
    values = np.vstack([thrust, lift, R[:, :, 0].T, R[:, :, 2].T])
    return PiecewisePolynomial.FirstOrderHold(np.asarray(t, float), values)


class PlanCommands(LeafSystem):
    """Output: the commands of the plan in force at mission time t (feedforward).

    :meth:`switch` sets the plan (anything with ``commands``, its command trajectory, and
    ``origin``, the mission time of its tau = 0). It is called between ``AdvanceTo`` calls,
    and bumps a numeric parameter of the context so that Drake's caches of the old plan's
    commands are invalidated.
    """

    def __init__(self) -> None:
        super().__init__()
        self._plan: PiecewisePolynomial | None = None
        self._t0 = 0.0
        self._version = self.DeclareNumericParameter(BasicVector([0.0]))
        self.DeclareVectorOutputPort("command", N_COMMAND, self._calc)

    def switch(self, context, plan) -> None:
        self._plan, self._t0 = plan.commands, float(plan.origin)
        p = context.get_mutable_numeric_parameter(self._version)
        p.SetAtIndex(0, p.GetAtIndex(0) + 1.0)

    def _calc(self, context, output) -> None:
        plan = self._plan
        tau = min(max(context.get_time() - self._t0, plan.start_time()), plan.end_time())
        output.SetFromVector(plan.value(tau).ravel())


class PointMass(LeafSystem):
    """The point-mass aircraft. Inputs: ``command`` (8) and ``wind`` (3, NED); output:
    ``state`` = [r, v, fuel] (7)."""

    def __init__(self, aircraft: Aircraft, mismatch: Mismatch = Mismatch()) -> None:
        super().__init__()
        self._ac, self._mass = aircraft, aircraft.mass * mismatch.mass
        self._drag = mismatch.drag
        self.DeclareContinuousState(N_STATE)
        self.command = self.DeclareVectorInputPort("command", N_COMMAND)
        self.wind = self.DeclareVectorInputPort("wind", 3)
        # The state output depends on the state only (no feedthrough from the command), so
        # that a controller that reads it (a closed loop) makes no algebraic loop.
        self.DeclareVectorOutputPort("state", N_STATE, self._output,
                                     prerequisites_of_calc={self.all_state_ticket()})

    def _output(self, context, output) -> None:
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    def forces(self, v: np.ndarray, u: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(aerodynamic + thrust force [N], airspeed, fuel rate [kg/s]) at velocity v."""
        ac = self._ac
        v_a = v - w
        speed = float(np.linalg.norm(v_a))
        if speed < DEPARTURE_SPEED * ac.v_stall:
            raise Departure(f"airspeed {speed:.2f} m/s, below {DEPARTURE_SPEED} V_stall")
        x_a = v_a / speed
        thrust, lift = u[0], u[1]
        lift_dir = -u[5:8] / np.linalg.norm(u[5:8])
        lift_dir = lift_dir - lift_dir.dot(x_a) * x_a
        lift_dir /= np.linalg.norm(lift_dir)
        qs = 0.5 * ac.rho * speed * speed * ac.wing_area
        cl = lift / qs
        drag = self._drag * qs * ((ac.cd1 * cl + ac.cd2) * cl + ac.cd3)
        force = (thrust - drag) * x_a + lift * lift_dir
        return force, speed, thrust * speed * ac.sfc / ac.eta

    def acceleration(self, v: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        force, _, _ = self.forces(v, u, w)
        return force / self._mass + self._ac.g * E_Z

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        x = context.get_continuous_state_vector().CopyToVector()
        u, w = self.command.Eval(context), self.wind.Eval(context)
        force, _, fuel_rate = self.forces(x[3:6], u, w)
        acc = force / self._mass + self._ac.g * E_Z
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([x[3:6], acc, [fuel_rate]]))


@dataclass(frozen=True)
class Gusts:
    """Steady wind [m/s, NED] and gust intensity sigma [m/s] with length scale [m]."""

    steady: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma: float = 0.0
    length: float = 200.0


def gust_table(gusts: Gusts, duration: float, airspeed: float, seed: int,
               dt: float = 0.05) -> tuple[float, np.ndarray]:
    """The wind w(t) on [0, duration] as (dt, (n, 3) samples at k dt, NED): steady plus
    first-order Gauss-Markov gusts per axis, exact discretisation
    w_{k+1} = phi w_k + sigma sqrt(1 - phi^2) n_k, phi = exp(-dt V / L_u), started in its
    stationary distribution. Both simulators hold it first-order between samples."""
    n = int(np.ceil(duration / dt)) + 2
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, 3))
    phi = float(np.exp(-dt * airspeed / gusts.length))
    g = np.empty((n, 3))
    g[0] = gusts.sigma * noise[0]
    for k in range(1, n):
        g[k] = phi * g[k - 1] + gusts.sigma * np.sqrt(1.0 - phi * phi) * noise[k]
    return dt, g + np.asarray(gusts.steady, float)


def gust_series(gusts: Gusts, duration: float, airspeed: float, seed: int,
                dt: float = 0.05) -> PiecewisePolynomial:
    """:func:`gust_table` as a first-order-hold trajectory (3 rows) for Drake."""
    dt, w = gust_table(gusts, duration, airspeed, seed, dt)
    return PiecewisePolynomial.FirstOrderHold(dt * np.arange(len(w)), w.T)
