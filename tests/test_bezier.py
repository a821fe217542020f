"""The space curve (formulation: 7th-order Bezier per axis) against scipy's BPoly.

Oracle: ``scipy.interpolate.BPoly.from_derivatives([0, t_f], [[x0, v0, a0, 0],
[xf, vf, af, 0]])`` is, by construction, the unique degree-7 polynomial with those
boundary derivatives, written in the Bernstein basis of [0, t_f]; its coefficients are
therefore the Bezier control points. Boundary data come from the formulation page
(Table 1 by hand in conftest), never from the model.
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest import END, FORMULATION, START, assert_close_rel, model, random_designs
from scipy.interpolate import BPoly

from idto_study.formulations import bezier
from idto_study.formulations.kinematics import boundary_velocity

RTOL = 1e-9


def v_boundary(speed=FORMULATION["V"], gamma_deg=FORMULATION["gamma_deg"],
               psi_deg=FORMULATION["psi_deg"]) -> np.ndarray:
    """V [cos g cos p, cos g sin p, -sin g] (formulation), written out again."""
    g, p = np.radians(gamma_deg), np.radians(psi_deg)
    return speed * np.array([np.cos(g) * np.cos(p), np.cos(g) * np.sin(p), -np.sin(g)])


def oracle(exp: int, x: np.ndarray) -> list[BPoly]:
    """One BPoly per axis from the formulation's boundary data and design x."""
    p0, pf, v = np.array(START), np.array(END[exp]), v_boundary()
    t_f = x[6]
    return [BPoly.from_derivatives([0.0, t_f], [[p0[i], v[i], x[2 * i], 0.0],
                                                [pf[i], v[i], x[2 * i + 1], 0.0]])
            for i in range(3)]


def test_boundary_velocity_formula():
    v = v_boundary()
    # gamma = 35.2656 deg is close to atan(1/sqrt 2) = 35.2644 deg and psi = 45 deg, so
    # the boundary velocity points (almost) along the start-to-end diagonal (1, 1, -1).
    np.testing.assert_allclose(v, FORMULATION["V"] / np.sqrt(3) * np.array([1, 1, -1]),
                               rtol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(v), FORMULATION["V"], rtol=1e-15)
    np.testing.assert_allclose(boundary_velocity(27.6026, 35.2656, 45.0), v, rtol=1e-15)
    for speed, g, p in [(30.0, 0.0, 0.0), (20.0, 90.0, 10.0), (15.0, -30.0, 200.0)]:
        gr, pr = np.radians(g), np.radians(p)
        expect = speed * np.array([np.cos(gr) * np.cos(pr), np.cos(gr) * np.sin(pr),
                                   -np.sin(gr)])
        np.testing.assert_allclose(boundary_velocity(speed, g, p), expect, atol=1e-13)


@pytest.mark.parametrize("exp", [1, 2, 3])
def test_boundary_values_reproduced(exp):
    """Position, velocity (Table 1), acceleration (= design) at both end nodes, jerk 0."""
    m = model(exp)
    v = v_boundary()
    for x in random_designs(100 + exp, 8):
        tr = m.trajectory(x)
        a0, af = x[[0, 2, 4]], x[[1, 3, 5]]
        assert_close_rel(tr.r[0], START, RTOL, what="r(0)")
        assert_close_rel(tr.r[-1], END[exp], RTOL, what="r(t_f)")
        assert_close_rel(tr.v[0], v, RTOL, what="v(0)")
        assert_close_rel(tr.v[-1], v, RTOL, what="v(t_f)")
        assert_close_rel(tr.a[0], a0, RTOL, scale=max(np.abs(a0).max(), 1), what="a(0)")
        assert_close_rel(tr.a[-1], af, RTOL, scale=max(np.abs(af).max(), 1), what="a(t_f)")
        assert tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(x[6], rel=1e-15)
        # Jerk from the module's own curve evaluation (the kernel stores no jerk).
        for i in range(3):
            bnd = [START[i], v[i], x[2 * i], 0.0, END[exp][i], v[i], x[2 * i + 1], 0.0]
            pts = bezier.control_points(np.array(bnd), x[6])
            ends = np.array([0.0, x[6]])
            vals = [bezier.evaluate_curve(pts, ends, x[6], k) for k in range(4)]
            jerk_scale = np.abs(oracle(exp, x)[i].derivative(3)(tr.t)).max()
            for k, expect in enumerate(([START[i], END[exp][i]], [v[i], v[i]],
                                        [x[2 * i], x[2 * i + 1]])):
                assert_close_rel(vals[k], expect, RTOL, what=f"axis {i} deriv {k}")
            assert_close_rel(vals[3], [0.0, 0.0], RTOL, scale=max(jerk_scale, 1.0),
                             what=f"axis {i} jerk")


@pytest.mark.parametrize("n_nodes", [400, 50, 8])
@pytest.mark.parametrize("exp", [1, 3])
def test_node_kinematics_equal_bpoly(exp, n_nodes):
    """r, v, a at all nodes t_n = t_f (n-1)/(N-1) equal BPoly and its derivatives."""
    m = model(exp, n_nodes=n_nodes)
    for x in random_designs(7 * n_nodes + exp, 6):
        tr = m.trajectory(x)
        t = x[6] * np.arange(n_nodes) / (n_nodes - 1)
        np.testing.assert_allclose(tr.t, t, rtol=1e-14, atol=1e-14)
        for i, bp in enumerate(oracle(exp, x)):
            for k, got in enumerate((tr.r[:, i], tr.v[:, i], tr.a[:, i])):
                ref = bp(t, nu=k)
                assert_close_rel(got, ref, RTOL, what=f"axis {i} derivative {k}")
                np.testing.assert_allclose(got, ref, rtol=RTOL,
                                           atol=RTOL * np.abs(ref).max())
        # The node table carries the same kinematics as r, v, a.
        for j, name in enumerate(("x", "y", "z")):
            np.testing.assert_array_equal(tr.nodes[name], tr.r[:, j])
            np.testing.assert_array_equal(tr.nodes["v" + name], tr.v[:, j])
            np.testing.assert_array_equal(tr.nodes["a" + name], tr.a[:, j])


def test_control_points_are_bpoly_bernstein_coefficients():
    """BPoly's coefficients on [0, t_f] are the Bezier control points."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        t_f = rng.uniform(1, 60)
        bnd = np.r_[rng.uniform(-300, 300), rng.uniform(-40, 40), rng.uniform(-10, 10), 0.0,
                    rng.uniform(-300, 300), rng.uniform(-40, 40), rng.uniform(-10, 10), 0.0]
        bp = BPoly.from_derivatives([0.0, t_f], [bnd[:4], bnd[4:]])
        assert bp.c.shape == (8, 1)
        pts = bezier.control_points(bnd, t_f)
        assert_close_rel(pts, bp.c[:, 0], RTOL, what="control points")
        t = np.r_[0.0, np.sort(rng.uniform(0, t_f, 50)), t_f]
        for k in range(4):
            ref = bp(t, nu=k)
            assert_close_rel(bezier.evaluate_curve(pts, t, t_f, k), ref, RTOL,
                             what=f"evaluate_curve deriv {k}")
        # Nonzero end jerks too: the operator is the general Hermite problem.
        bnd[[3, 7]] = rng.uniform(-5, 5, 2)
        bp = BPoly.from_derivatives([0.0, t_f], [bnd[:4], bnd[4:]])
        assert_close_rel(bezier.control_points(bnd, t_f), bp.c[:, 0], RTOL, what="jerk≠0")


def test_bernstein_basis_against_bpoly():
    """bernstein(tau, k) column i equals the k-th derivative of BPoly(e_i) on [0, 1]."""
    tau = np.linspace(0.0, 1.0, 33)
    for k in range(9):
        basis = bezier.bernstein(tau, k)
        assert basis.shape == (33, 8)
        for i in range(8):
            c = np.zeros((8, 1))
            c[i] = 1.0
            ref = BPoly(c, [0.0, 1.0])(tau, nu=k) if k <= 7 else np.zeros_like(tau)
            assert_close_rel(basis[:, i], ref, 1e-11, what=f"b_{i},7 deriv {k}")
    np.testing.assert_allclose(bezier.bernstein(tau).sum(axis=1), 1.0, rtol=1e-14)


def test_node_operators_are_read_only_and_consistent():
    h = bezier.node_operators(50)
    assert all(not op.flags.writeable for op in h)
    assert bezier.node_operators(50) is h  # cached
    tau = np.linspace(0, 1, 50)
    rng = np.random.default_rng(0)
    bnd = rng.normal(size=8)
    bp = BPoly.from_derivatives([0.0, 1.0], [bnd[:4], bnd[4:]])
    for k in range(3):
        assert_close_rel(h[k] @ bnd, bp(tau, nu=k), RTOL, what=f"H_{k}")
