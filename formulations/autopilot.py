"""The tracking autopilot: nonlinear dynamic inversion of the point mass with a PID outer loop.

The plan in force gives, from its three Bezier curves, the reference position, velocity
and acceleration r*(tau), v*(tau), a*(tau) at any time tau since the plan's origin
(:func:`reference_coefficients`: the curves in the power basis of tau / t_f, so they are
also defined, as the same polynomials, a little before the origin: a plan that takes
over before the moment it was planned for is followed along its own curve). The law:

    a_cmd = a* + K_p e + K_d e' + K_i integral(e),   e = r* - r,
    F = m (a_cmd - g e_z)                              (the force the plant must produce)
    T = F . x_a + D(L),   L = |F - (F . x_a) x_a|,   z_w = -(F - (F . x_a) x_a) / L

with x_a = v / |v|: the autopilot has no air data, so it inverts the dynamics as if the
air were still and the wind is a disturbance the loop rejects. Because a point mass with
thrust along the velocity and lift normal to it can produce any force, the inversion is
exact in still air with the nominal aircraft, and the error then obeys the linear law
e''' + K_d e'' + K_p e' + K_i e = 0: the gains place its poles at
(s^2 + 2 zeta omega s + omega^2)(s + omega_i). TVLQR along the plan would need the
linearisation at every plan; after the inversion the system *is* linear and time
invariant, and a fixed gain is that LQR's answer for the matching weights.

Saturation: the lift is held below the lesser of C_L,max q S and the load limit
(n_max m g), the thrust within [T_min, T_max]; while any is saturated the integrator
stops (conditional integration, the anti-windup) and it is clamped at ``i_max``.
C_L,max = 2 m g / (rho S V_stall^2), the coefficient that holds 1 g at the stall speed.

The law is written once, compiled (:func:`command`); the Drake system
:class:`Autopilot` and the compiled simulator (:mod:`formulations.fastsim`) both call it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem

from idto_study.formulations.bezier import control_points
from idto_study.formulations.kinematics import end_states
from idto_study.formulations.problem import Aircraft, Limits, Problem

#: Layout of the aircraft vector the compiled law and plant take.
AC_MASS, AC_S, AC_RHO, AC_G, AC_CD1, AC_CD2, AC_CD3, AC_VSTALL, AC_SFC, AC_ETA, AC_CLMAX = range(11)
#: The Bernstein-to-power change of basis of a degree-7 curve: m = B2P @ P.
_B2P = np.array([[math.comb(7, j) * math.comb(j, i) * (-1) ** (j - i) if i <= j else 0.0
                  for i in range(8)] for j in range(8)])


def cl_max(ac: Aircraft) -> float:
    """The maximum lift coefficient: 1 g at the stall speed."""
    return 2.0 * ac.mass * ac.g / (ac.rho * ac.wing_area * ac.v_stall ** 2)


def aircraft_vector(ac: Aircraft) -> np.ndarray:
    return np.array([ac.mass, ac.wing_area, ac.rho, ac.g, ac.cd1, ac.cd2, ac.cd3, ac.v_stall,
                     ac.sfc, ac.eta, cl_max(ac)])


def limits_vector(lim: Limits) -> np.ndarray:
    return np.array([lim.thrust_min, lim.thrust_max, lim.load_min, lim.load_max])


@dataclass(frozen=True)
class Gains:
    """The outer loop's design: natural frequency omega [rad/s] and damping of the
    position loop, the integrator's pole omega_i [rad/s] and its clamp [m s]."""

    omega: float = 1.0
    zeta: float = 0.7
    omega_i: float = 0.2
    i_max: float = 10.0

    def vector(self) -> np.ndarray:
        w, z, wi = self.omega, self.zeta, self.omega_i
        return np.array([w * w + 2 * z * w * wi, 2 * z * w + wi, w * w * wi, self.i_max])


def reference_coefficients(problem: Problem, x: np.ndarray) -> np.ndarray:
    """The plan's curves as (3, 8) power-basis coefficients in s = tau / t_f.

    Each axis is the Bezier curve of the model (:mod:`formulations.kinematics`): start
    position and velocity, the design's start and end accelerations, zero jerk at both
    ends, the end state of Table 1.
    """
    x = np.asarray(x, float)
    t_f = float(x[6])
    p0, v0, pf, vf = end_states(problem)
    out = np.empty((3, 8))
    for i in range(3):
        bnd = np.array([p0[i], v0[i], x[2 * i], 0.0, pf[i], vf[i], x[2 * i + 1], 0.0])
        out[i] = _B2P @ control_points(bnd, t_f)
    return out


@njit(cache=True)
def reference(coef, t_f, tau, r, v, a):
    """r*, v*, a* at tau (Horner in s = tau / t_f; tau is clamped to at most t_f)."""
    s = min(tau, t_f) / t_f
    for i in range(3):
        p = 0.0
        dp = 0.0
        ddp = 0.0
        for j in range(7, -1, -1):  # Horner, with the first two derivatives alongside
            ddp = ddp * s + 2.0 * dp
            dp = dp * s + p
            p = p * s + coef[i, j]
        r[i] = p
        v[i] = dp / t_f
        a[i] = ddp / (t_f * t_f)


@njit(cache=True)
def command(r, v, integ, tau, coef, t_f, ac, lim, gains, u, dinteg):
    """The law: fill the 8 commands ``u`` [T, L, x_w, z_w] and the integrator's rate
    ``dinteg``; returns True if a limit saturated."""
    rr = np.empty(3)
    vr = np.empty(3)
    ar = np.empty(3)
    reference(coef, t_f, tau, rr, vr, ar)
    m, g = ac[AC_MASS], ac[AC_G]
    kp, kd, ki = gains[0], gains[1], gains[2]
    f = np.empty(3)
    for i in range(3):
        f[i] = m * (ar[i] + kp * (rr[i] - r[i]) + kd * (vr[i] - v[i]) + ki * integ[i])
    f[2] -= m * g
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    xa = v / speed
    fpar = f[0] * xa[0] + f[1] * xa[1] + f[2] * xa[2]
    perp = f - fpar * xa
    lift = math.sqrt(perp[0] * perp[0] + perp[1] * perp[1] + perp[2] * perp[2])
    if lift < 1e-9 * m * g:  # no lift asked: keep the lift direction up (normal to x_a)
        perp[:] = 0.0
        perp[2] = -1.0
        perp -= (-xa[2]) * xa
        lift = 0.0
    nrm = math.sqrt(perp[0] * perp[0] + perp[1] * perp[1] + perp[2] * perp[2])
    qs = 0.5 * ac[AC_RHO] * speed * speed * ac[AC_S]
    saturated = False
    l_max = min(ac[AC_CLMAX] * qs, lim[3] * m * g)
    if lift > l_max:
        lift = l_max
        saturated = True
    cl = lift / qs
    thrust = fpar + qs * ((ac[AC_CD1] * cl + ac[AC_CD2]) * cl + ac[AC_CD3])
    if thrust < lim[0]:
        thrust = lim[0]
        saturated = True
    elif thrust > lim[1]:
        thrust = lim[1]
        saturated = True
    u[0] = thrust
    u[1] = lift
    for i in range(3):
        u[2 + i] = xa[i]
        u[5 + i] = -perp[i] / nrm
        e = rr[i] - r[i]
        # conditional integration: hold the integrator while a limit is active, or at its clamp
        if saturated or (integ[i] >= gains[3] and e > 0) or (integ[i] <= -gains[3] and e < 0):
            dinteg[i] = 0.0
        else:
            dinteg[i] = e
    return saturated


class Autopilot(LeafSystem):
    """The autopilot as a Drake system. Input ``state`` (the plant's [r, v, fuel]);
    continuous state: the integrator (3); output ``command`` (8).

    :meth:`switch` sets the plan to follow: its reference coefficients, t_f and the
    mission time of its origin (tau = 0). It is called between ``AdvanceTo`` calls and
    bumps a numeric parameter so that Drake's caches of the old plan are invalidated.
    """

    def __init__(self, aircraft: Aircraft, limits: Limits, gains: Gains = Gains()) -> None:
        super().__init__()
        self._ac, self._lim, self._gains = aircraft_vector(aircraft), limits_vector(limits), gains.vector()
        self._coef, self._tf, self._origin = np.zeros((3, 8)), 1.0, 0.0
        self._version = self.DeclareNumericParameter(BasicVector([0.0]))
        self.state = self.DeclareVectorInputPort("state", 7)
        self.DeclareContinuousState(3)
        self.DeclareVectorOutputPort("command", 8, self._calc)

    def switch(self, context, plan) -> None:
        """Follow ``plan`` (its ``coef``, ``t_f`` and ``origin``) from now on."""
        self._coef, self._tf, self._origin = plan.coef, float(plan.t_f), float(plan.origin)
        p = context.get_mutable_numeric_parameter(self._version)
        p.SetAtIndex(0, p.GetAtIndex(0) + 1.0)

    def _law(self, context) -> tuple[np.ndarray, np.ndarray]:
        y = self.state.Eval(context)
        integ = context.get_continuous_state_vector().CopyToVector()
        u, di = np.empty(8), np.empty(3)
        command(y[0:3], y[3:6], integ, context.get_time() - self._origin, self._coef, self._tf,
                self._ac, self._lim, self._gains, u, di)
        return u, di

    def _calc(self, context, output) -> None:
        output.SetFromVector(self._law(context)[0])

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        derivatives.get_mutable_vector().SetFromVector(self._law(context)[1])
