"""Wind-axes attitude (formulation step 6) against Drake and against first principles.

Oracles: ``pydrake.math.RotationMatrix(R).ToQuaternion()`` for the quaternion,
``pydrake.math.RollPitchYaw(RotationMatrix(R))`` for roll/pitch/heading, and the
formulation's definitions recomputed with numpy from the node kinematics r, v, a
(x_w = v / V, f = a - g e_z, f_perp = f - (f . x_w) x_w, z_w = -f_perp / |f_perp|).
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest import FORMULATION, assert_close_rel, model, random_designs, steady_level_problem
from pydrake.math import RollPitchYaw, RotationMatrix

from idto_study.formulations.dynamics import rotation_to_quaternion, wind_attitude
from idto_study.formulations.kernel import LIFT_EPS
from idto_study.formulations.model import TrajectoryModel

E_Z = np.array([0.0, 0.0, 1.0])


def _designs():
    # Several random designs of Exp 3 and Exp 1 (some feasible-looking, most not).
    return [(3, x) for x in random_designs(31, 5)] + [(1, x) for x in random_designs(32, 3)]


@pytest.fixture(scope="module", params=range(8), ids=lambda i: f"design{i}")
def traj(request):
    exp, x = _designs()[request.param]
    return model(exp).trajectory(x)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_rotation_is_proper_orthonormal(traj):
    R = traj.attitude.R
    n = R.shape[0]
    np.testing.assert_allclose(np.einsum("nki,nkj->nij", R, R), np.broadcast_to(np.eye(3), (n, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    x_w, y_w, z_w = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    np.testing.assert_allclose(x_w, traj.v / np.linalg.norm(traj.v, axis=1, keepdims=True),
                               atol=1e-14)
    np.testing.assert_allclose(y_w, np.cross(z_w, x_w), atol=1e-14)


def test_lift_acts_along_minus_z_w(traj):
    """f_perp from numpy (a - g e_z projected normal to x_w) = -|f_perp| z_w; L = m |f_perp|."""
    g, m = FORMULATION["g"], FORMULATION["m"]
    V = np.linalg.norm(traj.v, axis=1)
    x_w = traj.v / V[:, None]
    f = traj.a - g * E_Z
    f_perp = f - np.sum(f * x_w, axis=1)[:, None] * x_w
    norm = np.linalg.norm(f_perp, axis=1)
    assert norm.min() > 1e-6  # generic designs: lift everywhere
    z_w = traj.attitude.R[:, :, 2]
    np.testing.assert_allclose(f_perp, -norm[:, None] * z_w, atol=1e-11 * max(norm.max(), 1))
    fp_model = np.stack([traj.nodes[k] for k in ("fpx", "fpy", "fpz")], axis=1)
    np.testing.assert_allclose(fp_model, f_perp, atol=1e-11 * max(norm.max(), 1))
    np.testing.assert_allclose(traj.L, m * norm, rtol=1e-11)
    np.testing.assert_allclose(traj.M, norm / g, rtol=1e-11)
    assert np.all(traj.L >= 0.0)


def test_quaternion_matches_drake(traj):
    q = traj.attitude.quaternion
    assert np.all(q[:, 0] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15 * 10)
    for n, R in enumerate(traj.attitude.R):
        qd = RotationMatrix(R).ToQuaternion().wxyz()
        if qd[0] < 0:
            qd = -qd
        err = min(np.abs(q[n] - qd).max(), np.abs(q[n] + qd).max())  # sign free at w = 0
        assert err < 1e-12, f"node {n}: {q[n]} vs Drake {qd}"


def test_roll_pitch_heading_match_drake(traj):
    att = traj.attitude
    rpy = np.array([RollPitchYaw(RotationMatrix(R)).vector() for R in att.R])
    np.testing.assert_allclose(_wrap(att.roll - rpy[:, 0]), 0.0, atol=1e-9)
    np.testing.assert_allclose(att.pitch - rpy[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(_wrap(att.heading - rpy[:, 2]), 0.0, atol=1e-9)
    # Heading is the direction of the horizontal velocity, pitch the flight-path angle.
    np.testing.assert_allclose(_wrap(att.heading - np.arctan2(traj.v[:, 1], traj.v[:, 0])),
                               0.0, atol=1e-9)


def test_pitch_term_identity(traj):
    """2 (q1 q3 - q2 q4) = -zdot / V = node field s, at every node, to 1e-12."""
    q = traj.attitude.quaternion
    s_q = 2.0 * (q[:, 0] * q[:, 2] - q[:, 1] * q[:, 3])
    s_kin = -traj.v[:, 2] / np.linalg.norm(traj.v, axis=1)
    np.testing.assert_allclose(s_q, s_kin, atol=1e-12)
    np.testing.assert_allclose(traj.nodes["s"], s_kin, atol=1e-12)
    np.testing.assert_allclose(traj.attitude.pitch_term, s_kin, atol=1e-12)
    # The same with Drake's quaternion.
    qd = np.array([RotationMatrix(R).ToQuaternion().wxyz() for R in traj.attitude.R])
    np.testing.assert_allclose(2.0 * (qd[:, 0] * qd[:, 2] - qd[:, 1] * qd[:, 3]), s_kin,
                               atol=1e-12)


def test_rotation_to_quaternion_all_branches():
    """Shepperd's four branches against Drake on random rotations and near-180 deg turns."""
    rng = np.random.default_rng(3)
    Rs = [RotationMatrix(RollPitchYaw(*rng.uniform(-np.pi, np.pi, 3))).matrix()
          for _ in range(200)]
    for axis in np.eye(3):  # 180 deg about each axis: trace = -1, the diagonal branches
        Rs.append(2.0 * np.outer(axis, axis) - np.eye(3))
    Rs = np.array(Rs)
    q = rotation_to_quaternion(Rs)
    for R, qn in zip(Rs, q):
        qd = RotationMatrix(R).ToQuaternion().wxyz()
        assert min(np.abs(qn - qd).max(), np.abs(qn + qd).max()) < 1e-12
    assert np.all(q[:, 0] >= 0.0)


@pytest.mark.parametrize("speed,psi", [(30.0, 0.0), (27.6026, 45.0), (45.0, -120.0)])
def test_steady_level_flight(speed, psi):
    """Straight level constant-speed flight: M = 1, roll 0, T = D, L = m g, wings level."""
    prob, x = steady_level_problem(speed, psi, distance=600.0)
    tr = TrajectoryModel(prob).trajectory(x)
    m, g, rho, S = FORMULATION["m"], FORMULATION["g"], FORMULATION["rho"], FORMULATION["S"]
    assert_close_rel(tr.a, 0.0, 1e-9, what="acceleration")
    np.testing.assert_allclose(tr.V, speed, rtol=1e-9)
    np.testing.assert_allclose(tr.M, 1.0, rtol=1e-9)
    np.testing.assert_allclose(tr.L, m * g, rtol=1e-9)
    np.testing.assert_allclose(tr.T, tr.D, rtol=1e-9)
    qbar_s = 0.5 * rho * speed**2 * S
    cl = m * g / qbar_s
    drag = qbar_s * (FORMULATION["cd1"] * cl**2 + FORMULATION["cd2"] * cl + FORMULATION["cd3"])
    np.testing.assert_allclose(tr.CL, cl, rtol=1e-9)
    np.testing.assert_allclose(tr.D, drag, rtol=1e-9)
    np.testing.assert_allclose(tr.T, drag, rtol=1e-9)
    att = tr.attitude
    np.testing.assert_allclose(att.roll, 0.0, atol=1e-9)
    np.testing.assert_allclose(att.pitch, 0.0, atol=1e-9)
    np.testing.assert_allclose(_wrap(att.heading - np.radians(psi)), 0.0, atol=1e-9)
    np.testing.assert_allclose(tr.s, 0.0, atol=1e-12)
    np.testing.assert_allclose(att.R[:, :, 2], np.broadcast_to(E_Z, att.R[:, :, 2].shape),
                               atol=1e-9)
    # Quaternion of a pure heading rotation: (cos psi/2, 0, 0, sin psi/2), w >= 0.
    h = np.radians(psi) / 2
    q_ref = np.array([np.cos(h), 0.0, 0.0, np.sin(h)])
    q_ref *= np.sign(q_ref[0])
    np.testing.assert_allclose(att.quaternion, np.broadcast_to(q_ref, att.quaternion.shape),
                               atol=1e-9)


def test_wings_level_fallback():
    """|f_perp| < 1e-9: z_w is the unit projection of NED +z normal to x_w."""
    rng = np.random.default_rng(9)
    x_w = rng.normal(size=(50, 3))
    x_w[:, 2] = np.clip(x_w[:, 2], -2.0, 2.0)
    x_w /= np.linalg.norm(x_w, axis=1, keepdims=True)
    att = wind_attitude(x_w, np.zeros_like(x_w))
    proj = E_Z - x_w[:, 2:3] * x_w
    z_ref = proj / np.linalg.norm(proj, axis=1, keepdims=True)
    np.testing.assert_allclose(att.R[:, :, 2], z_ref, atol=1e-14)
    np.testing.assert_allclose(att.R[:, :, 0], x_w, atol=0)
    np.testing.assert_allclose(att.R[:, :, 1], np.cross(z_ref, x_w), atol=1e-14)
    np.testing.assert_allclose(att.R[:, 2, 1], 0.0, atol=1e-14)  # y_w horizontal
    np.testing.assert_allclose(att.roll, 0.0, atol=1e-14)  # wings level
    np.testing.assert_allclose(att.pitch, np.arcsin(-x_w[:, 2]), atol=1e-12)
    for R, q in zip(att.R, att.quaternion):
        qd = RotationMatrix(R).ToQuaternion().wxyz()
        assert min(np.abs(q - qd).max(), np.abs(q + qd).max()) < 1e-12


def test_lift_threshold_switches_at_lift_eps():
    """Just below LIFT_EPS the wings-level fallback is used, just above -f_perp/|f_perp|."""
    assert LIFT_EPS == 1e-9
    x_w = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    side = np.array([0.0, 1.0, 0.0])  # a sideways f_perp: a 90 deg bank if used
    f_perp = np.array([0.5e-9 * side, 2e-9 * side])
    att = wind_attitude(x_w, f_perp)
    np.testing.assert_allclose(att.R[0, :, 2], E_Z, atol=1e-15)
    np.testing.assert_allclose(att.R[1, :, 2], -side, atol=1e-15)
    np.testing.assert_allclose(att.roll, [0.0, np.pi / 2], atol=1e-12)
