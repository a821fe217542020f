"""Inverse dynamics (formulation steps 1-5) checked by recomputation and by forward simulation.

1. Recomputation: V, T, L, M, C_L, C_D, D and s from the BPoly kinematics (scipy, not
   the model's Bezier code) with the formulation's constants, in numpy.
2. Forward simulation with Drake: a point mass, m rddot = (T - D) x_w - L z_w + m g e_z
   (NED, gravity +z), as a ``LeafSystem`` with 6 continuous states (r, v), integrated by
   Drake's default error-controlled RK3 at target accuracy 1e-10 with the step capped at
   the node spacing, from the planned r(0), v(0).

   Its inputs are the planned node values held piecewise-linearly in time (first-order
   hold, ``PiecewisePolynomial.FirstOrderHold`` fed through a ``TrajectorySource``):
   T(t), L(t), D(t) and the *planned attitude* x_w(t), z_w(t), each direction
   re-normalised after interpolation. The attitude is the plan's (not re-derived from
   the simulated velocity): the inverse-dynamics claim is that flying the planned
   thrust, lift and attitude reproduces the planned path. A second variant holds the
   planned NED force vector F = (T - D) x_w - L z_w itself (FOH of F), which separates
   the FOH error of the forces from that of interpolating directions.

   The only model error left is the hold between nodes: the simulated path error is
   second order in the node spacing (checked: N = 50 against N = 400 and N = 3200).
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest import END, FORMULATION, START, assert_close_rel, model, random_designs
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from scipy.interpolate import BPoly

E_Z = np.array([0.0, 0.0, 1.0])

#: Two feasible Exp 3 designs (found by random search; checked feasible below).
#: SMOOTH: a short, gentle flight (t_f = 11.6 s, M in [0.5, 1.25], T in [131, 397] N).
SMOOTH = np.array([2.14, 4.116, -4.063, -4.627, -2.81, 5.667, 11.591])
#: LOOPING: a long flight with a large detour (t_f = 31.8 s, path 853 m for 345 m of
#: straight line), so much faster attitude changes per metre flown.
LOOPING = np.array([5.1865, 2.8016, 1.4998, -6.0520, 3.3429, -5.2556, 31.8475])

CLAIM = 1e-5  # 0.001 % of the path length


# ------------------------------------------------------------------ recomputation
def numpy_inverse_dynamics(r, v, a):
    """Formulation steps 1-5 from node kinematics, with the page's constants."""
    F = FORMULATION
    V = np.linalg.norm(v, axis=1)
    x_w = v / V[:, None]
    f = a - F["g"] * E_Z
    f_t = np.sum(f * x_w, axis=1)
    f_perp = f - f_t[:, None] * x_w
    L = F["m"] * np.linalg.norm(f_perp, axis=1)
    qbar = 0.5 * F["rho"] * V**2
    CL = L / (qbar * F["S"])
    CD = F["cd1"] * CL**2 + F["cd2"] * CL + F["cd3"]
    D = qbar * F["S"] * CD
    T = F["m"] * f_t + D
    return dict(V=V, T=T, L=L, M=L / (F["m"] * F["g"]), CL=CL, CD=CD, D=D, s=-v[:, 2] / V)


@pytest.mark.parametrize("exp", [1, 3])
def test_inverse_dynamics_recomputed_from_bpoly(exp):
    m = model(exp)
    v_b = FORMULATION["V"] * np.array([np.cos(np.radians(FORMULATION["gamma_deg"]))
                                       * np.cos(np.radians(FORMULATION["psi_deg"])),
                                       np.cos(np.radians(FORMULATION["gamma_deg"]))
                                       * np.sin(np.radians(FORMULATION["psi_deg"])),
                                       -np.sin(np.radians(FORMULATION["gamma_deg"]))])
    for x in list(random_designs(40 + exp, 6)) + [SMOOTH, LOOPING]:
        t = x[6] * np.arange(m.n_nodes) / (m.n_nodes - 1)
        kin = np.zeros((3, m.n_nodes, 3))
        for i in range(3):
            bp = BPoly.from_derivatives([0.0, x[6]], [[START[i], v_b[i], x[2 * i], 0.0],
                                                      [END[exp][i], v_b[i], x[2 * i + 1], 0.0]])
            for k in range(3):
                kin[k, :, i] = bp(t, nu=k)
        ref = numpy_inverse_dynamics(*kin)
        tr = m.trajectory(x)
        for name, value in ref.items():
            # Forces scale with m |a| + m g; 1e-8 covers the 1e-9 kinematic agreement.
            assert_close_rel(tr.nodes[name], value, 1e-8, what=name)


def test_planned_forces_reproduce_planned_acceleration():
    """At the nodes: (T - D) x_w - L z_w + m g e_z = m a, to round-off."""
    mass, g = FORMULATION["m"], FORMULATION["g"]
    for x in list(random_designs(44, 5)) + [SMOOTH, LOOPING]:
        tr = model(3).trajectory(x)
        R = tr.attitude.R
        force = ((tr.T - tr.D)[:, None] * R[:, :, 0] - tr.L[:, None] * R[:, :, 2]
                 + mass * g * E_Z)
        assert_close_rel(force, mass * tr.a, 1e-12, scale=mass * (np.abs(tr.a).max() + g),
                         what="force balance")


def test_designs_are_feasible():
    m = model(3)
    ev = m.evaluate(np.array([SMOOTH, LOOPING]))
    assert m.feasible(np.array([SMOOTH, LOOPING]), ev.c_max).all()


# --------------------------------------------------------------- forward simulation
class PointMass(LeafSystem):
    """m rddot = (T - D) x_w - L z_w + m g e_z with held inputs.

    hold="attitude": input u = [T, L, D, x_w (3), z_w (3)] (directions re-normalised);
    hold="force": input u = F (3), the NED aerodynamic + thrust force.
    """

    def __init__(self, mass: float, g: float, hold: str):
        super().__init__()
        self._mass, self._g, self._hold = mass, g, hold
        self.DeclareContinuousState(6)
        self._u = self.DeclareVectorInputPort("u", 9 if hold == "attitude" else 3)

    def DoCalcTimeDerivatives(self, context, derivatives):
        state = context.get_continuous_state_vector().CopyToVector()
        u = self._u.Eval(context)
        if self._hold == "attitude":
            thrust, lift, drag = u[0], u[1], u[2]
            x_w = u[3:6] / np.linalg.norm(u[3:6])
            z_w = u[6:9] / np.linalg.norm(u[6:9])
            force = (thrust - drag) * x_w - lift * z_w
        else:
            force = u
        acc = force / self._mass + self._g * E_Z
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([state[3:], acc]))


def simulate(x: np.ndarray, n_nodes: int, hold: str) -> tuple[np.ndarray, object]:
    """Simulated positions at the plan's node times, and the plan."""
    tr = model(3, n_nodes=n_nodes).trajectory(x)
    R = tr.attitude.R
    if hold == "attitude":
        values = np.vstack([tr.T, tr.L, tr.D, R[:, :, 0].T, R[:, :, 2].T])
    else:
        values = ((tr.T - tr.D)[:, None] * R[:, :, 0] - tr.L[:, None] * R[:, :, 2]).T
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(tr.t, values)))
    plant = builder.AddSystem(PointMass(FORMULATION["m"], FORMULATION["g"], hold))
    builder.Connect(source.get_output_port(), plant.get_input_port())
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    context.SetContinuousState(np.concatenate([tr.r[0], tr.v[0]]))
    integrator = simulator.get_mutable_integrator()
    integrator.set_target_accuracy(1e-10)
    integrator.set_maximum_step_size(tr.t[1] - tr.t[0])
    simulator.Initialize()
    r_sim = [tr.r[0].copy()]
    for t in tr.t[1:]:
        simulator.AdvanceTo(t)
        r_sim.append(context.get_continuous_state_vector().CopyToVector()[:3])
    return np.array(r_sim), tr


def path_length(x: np.ndarray) -> float:
    r = model(3, n_nodes=4000).trajectory(x).r
    return float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum())


_CACHE: dict = {}


def relative_error(x: np.ndarray, n_nodes: int, hold: str) -> float:
    """max_n |r_sim(t_n) - r_plan(t_n)| / path length."""
    key = (tuple(x), n_nodes, hold)
    if key not in _CACHE:
        r_sim, tr = simulate(x, n_nodes, hold)
        _CACHE[key] = float(np.linalg.norm(r_sim - tr.r, axis=1).max()) / path_length(x)
    return _CACHE[key]


def test_simulation_follows_plan_N400_attitude_hold(record_property):
    err = relative_error(SMOOTH, 400, "attitude")
    record_property("error_pct_smooth_N400_attitude", float(100 * err))
    assert err < CLAIM, f"{100 * err:.2e} % of the path length"


def test_simulation_error_grows_at_N50_second_order(record_property):
    """The test can fail: at N = 50 the error exceeds the claim, by ~(399/49)^2."""
    e400 = relative_error(SMOOTH, 400, "attitude")
    e50 = relative_error(SMOOTH, 50, "attitude")
    e3200 = relative_error(SMOOTH, 3200, "attitude")
    record_property("error_pct_smooth_N50_attitude", float(100 * e50))
    record_property("error_pct_smooth_N3200_attitude", float(100 * e3200))
    assert e50 > CLAIM
    expected = ((400 - 1) / (50 - 1)) ** 2  # 66: first-order hold, O(h^2)
    assert 0.5 * expected < e50 / e400 < 2.0 * expected, (e50, e400)
    expected = ((3200 - 1) / (400 - 1)) ** 2  # 64
    assert 0.5 * expected < e400 / e3200 < 2.0 * expected, (e400, e3200)


@pytest.mark.parametrize("name,x", [("smooth", SMOOTH), ("looping", LOOPING)])
def test_simulation_follows_plan_N400_force_hold(name, x, record_property):
    err = relative_error(x, 400, "force")
    record_property(f"error_pct_{name}_N400_force", float(100 * err))
    assert err < CLAIM, f"{100 * err:.2e} % of the path length"


def test_simulation_looping_design_attitude_hold(record_property):
    """The looping design turns faster: with the attitude held the N = 400 error is
    about 0.0044 %, above the 0.001 % of the smooth design but still second order."""
    e400 = relative_error(LOOPING, 400, "attitude")
    e50 = relative_error(LOOPING, 50, "attitude")
    record_property("error_pct_looping_N400_attitude", float(100 * e400))
    record_property("error_pct_looping_N50_attitude", float(100 * e50))
    assert e400 < 1e-4
    expected = ((400 - 1) / (50 - 1)) ** 2
    assert 0.5 * expected < e50 / e400 < 2.0 * expected, (e50, e400)
