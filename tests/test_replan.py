"""The replanning problem (formulations.replan) against independent oracles.

Oracle: scipy's BPoly.from_derivatives with the flown start state (r_s, v_s, a_s, zero
jerk) and Table 1's end state is the curve the replanning problem must plan; its node
kinematics, and the inverse dynamics recomputed from them in numpy, must match the
model's. Gradients of the replanning problem against central differences.
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest import END, FORMULATION, assert_close_rel, model
from scipy.interpolate import BPoly
from test_inverse_dynamics import numpy_inverse_dynamics

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.replan import FREE, START_ACCELERATION, replan_guess, replanning_problem

R_S = np.array([61.3, 48.2, -70.4])
V_S = np.array([14.1, 20.9, -13.7])  # not the boundary speed or direction
A_S = np.array([-1.7, 12.4, 3.3])  # one component outside the design bounds


def v_boundary() -> np.ndarray:
    g, p = np.radians(FORMULATION["gamma_deg"]), np.radians(FORMULATION["psi_deg"])
    return FORMULATION["V"] * np.array([np.cos(g) * np.cos(p), np.cos(g) * np.sin(p), -np.sin(g)])


def replan_problem():
    return replanning_problem(model(3).problem, R_S, V_S, A_S)


def test_start_state_is_the_flown_state_to_1e9():
    prob = replan_problem()
    m = TrajectoryModel(prob)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = rng.uniform(m.lower, m.upper)
        tr = m.trajectory(x)
        assert np.allclose(x[list(START_ACCELERATION)], A_S, rtol=0, atol=0)
        for got, want in ((tr.r[0], R_S), (tr.v[0], V_S), (tr.a[0], A_S)):
            assert np.max(np.abs(got - want)) <= 1e-9, (got, want)
        assert np.max(np.abs(tr.r[-1] - END[3])) <= 1e-9
        assert np.max(np.abs(tr.v[-1] - v_boundary())) <= 1e-9


def test_replan_curve_and_dynamics_match_bpoly():
    prob = replan_problem()
    m = TrajectoryModel(prob)
    x = replan_guess(prob, np.array([0.0, 2.0, 0.0, -3.0, 0.0, 1.5, 30.0]), 11.0)
    assert x[6] == 11.0 and np.array_equal(x[list(START_ACCELERATION)], A_S)
    tr = m.trajectory(x)
    vb = v_boundary()
    kin = np.zeros((3, m.n_nodes, 3))
    for i in range(3):
        bp = BPoly.from_derivatives([0.0, x[6]], [[R_S[i], V_S[i], A_S[i], 0.0],
                                                  [END[3][i], vb[i], x[2 * i + 1], 0.0]])
        for k in range(3):
            kin[k, :, i] = bp(tr.t, nu=k)
    for k, got in enumerate((tr.r, tr.v, tr.a)):
        assert_close_rel(got, kin[k], 1e-9, what=f"derivative {k}")
    for name, value in numpy_inverse_dynamics(*kin).items():
        assert_close_rel(tr.nodes[name], value, 1e-8, what=name)


def test_bounds_pin_the_start_acceleration_only():
    prob = replan_problem()
    base = model(3).problem
    lo, hi = np.array(prob.bounds.lower), np.array(prob.bounds.upper)
    assert np.array_equal(lo[list(START_ACCELERATION)], A_S)
    assert np.array_equal(hi[list(START_ACCELERATION)], A_S)
    assert np.array_equal(lo[list(FREE)], np.array(base.bounds.lower)[list(FREE)])
    assert np.array_equal(hi[list(FREE)], np.array(base.bounds.upper)[list(FREE)])
    m = TrajectoryModel(prob)
    x = (lo + hi) / 2
    assert m.in_bounds(x)
    x[0] += 1e-12  # any other start acceleration is out of the problem
    assert not m.in_bounds(x)


def test_replan_gradients_match_central_differences():
    m = TrajectoryModel(replan_problem())
    x = replan_guess(m.problem, np.array([0, 1.0, 0, -2.0, 0, 2.5, 0]), 9.0)
    ev = m.evaluate(x, grad=True)
    for j in FREE:
        h = 1e-6 * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        fd = (m.evaluate(xp).objective - m.evaluate(xm).objective) / (2 * h)
        assert abs(fd[0] - ev.d_objective[0, j]) <= 1e-6 * max(1.0, abs(fd[0]))


def test_bad_state_is_refused():
    with pytest.raises(ValueError, match="finite"):
        replanning_problem(model(3).problem, [np.nan, 0, 0], V_S, A_S)


def test_exp_identities_unchanged_by_the_new_field():
    """start_velocity = None (Exp 1-4) leaves the problem key as it was."""
    from dataclasses import replace

    from idto_study.formulations.problem import problem_key
    base = model(3).problem
    assert problem_key(base) != problem_key(replan_problem())
    moved = replace(base, scenario=replace(base.scenario, start_velocity=tuple(v_boundary())))
    assert problem_key(moved) != problem_key(base)  # set, it is part of the key
