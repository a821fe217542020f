"""The B-spline peer: its basis, its exact gradients, its start and one real solve."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.trajectories import BsplineTrajectory

from idto_study.formulations.audit import audit, judge_path
from idto_study.formulations.peers.bspline import DEGREE, IPOPT_OPTIONS, basis_matrices, build, clamped_knots
from idto_study.problem_file import load_problem

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def problem():
    return load_problem().problem(3).with_model(objective="fuel")


@pytest.mark.parametrize("n", [6, 10, 24])
def test_basis_matches_drake(n):
    """scipy's basis and its derivatives against Drake's B-spline (an independent oracle)."""
    knots = clamped_knots(n)
    drake_basis = BsplineBasis(DEGREE + 1, n, KnotVectorType.kClampedUniform, 0.0, 1.0)
    assert np.allclose(drake_basis.knots(), knots)
    rng = np.random.default_rng(n)
    coef = rng.normal(size=(3, n))
    traj = BsplineTrajectory(drake_basis, [coef[:, i:i + 1] for i in range(n)])
    tau = np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 30)])
    mats = basis_matrices(knots, tau)
    for k, b in enumerate(mats):
        want = traj.MakeDerivative(k) if k else traj
        got = b @ coef.T
        exp = np.array([want.value(t).ravel() for t in tau])
        assert np.allclose(got, exp, rtol=1e-9, atol=1e-8 * (1 + np.abs(exp).max())), k
    # Partition of unity and the clamped end derivative r'(0) = k / u_{k+1} (P_1 - P_0).
    assert np.allclose(mats[0].sum(axis=1), 1.0)
    assert np.isclose(mats[1][0, 1], DEGREE / knots[DEGREE + 1])


def _central(f, z, h):
    cols = []
    for i in range(len(z)):
        e = np.zeros_like(z)
        e[i] = h * max(1.0, abs(z[i]))
        cols.append((np.atleast_1d(f(z + e)) - np.atleast_1d(f(z - e))) / (2 * e[i]))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("boundary,aggregation", [("pv", "segments"), ("pv", "nodes"),
                                                  ("bezier", "max")])
def test_gradients_match_central_differences(problem, boundary, aggregation):
    b = build(problem, 10, boundary, n_samples=120, aggregation=aggregation)
    z = b.initial_guess(3)
    f, g = b.objective_and_gradient(z)
    assert np.isclose(f, b.objective(z))
    gn = _central(b.objective, z, 1e-6)[0]
    assert np.allclose(g, gn, rtol=1e-5, atol=1e-7 * np.abs(g).max())
    assert abs(g[-1]) > 0  # t_f enters the fuel
    c, jac = b.constraints_and_jacobian(z)
    assert np.allclose(c, b.constraints(z))
    assert jac.shape == (len(b.program_constraint_names), len(z))
    jn = _central(b.constraints, z, 1e-6)
    assert np.allclose(jac, jn, rtol=1e-5, atol=1e-6 * np.abs(jac).max())


@pytest.mark.parametrize("boundary", ["pv", "bezier"])
@pytest.mark.parametrize("start", [0, 2])
def test_initial_guess_meets_the_ends(problem, boundary, start):
    b = build(problem, 16, boundary)
    z = b.initial_guess(start)
    assert np.array_equal(z, b.initial_guess(start))  # the same for every solver
    assert z.shape == (len(b.variables),)
    lo, hi = problem.bounds.lower[6], problem.bounds.upper[6]
    assert lo <= z[-1] <= hi
    p = b.path(z, 101)
    assert np.allclose(p.r[0], b.p0) and np.allclose(p.r[-1], b.pf)
    assert np.allclose(p.v[0], b.v0) and np.allclose(p.v[-1], b.vf)
    if boundary == "bezier":  # zero end jerk: the acceleration is flat at both ends
        jerk = basis_matrices(b.knots, np.array([0.0, 1.0]), orders=4)[3] @ b.control_points(z)
        assert np.allclose(jerk, 0.0, atol=1e-9 * np.abs(b.control_points(z)).max())
    if start == 0:  # the straight line at the boundary speed
        d = (b.pf - b.p0) / np.linalg.norm(b.pf - b.p0)
        off = (p.r - b.p0) - np.outer((p.r - b.p0) @ d, d)
        assert np.abs(off).max() < 0.5
        assert np.isclose(z[-1] * problem.boundary.speed, np.linalg.norm(b.pf - b.p0))
    else:
        assert not np.allclose(z, b.initial_guess(0))


def test_ipopt_reaches_the_idto_optimum(problem):
    """Exp 3, fuel, 10 control points, the straight-line start, Drake's Ipopt."""
    from pydrake.solvers import IpoptSolver, SolverOptions

    entry = next(o for o in json.loads((ROOT / "study" / "data" / "optima.json").read_text())["optima"]
                 if o["scenario"] == "exp3" and o["objective_name"] == "fuel")
    reference = audit(problem, np.array(entry["design"]), 2000)["objective"]

    b = build(problem, 10)
    solver = IpoptSolver()
    options = SolverOptions()
    options.SetOption(solver.solver_id(), "max_cpu_time", 60.0)
    for key, value in IPOPT_OPTIONS.items():
        options.SetOption(solver.solver_id(), key, value)
    result = solver.Solve(b.prog, b.initial_guess(0), options)
    assert result.is_success(), result.get_solver_details().status
    assert b.evaluations > 0
    z = result.GetSolution(b.variables)
    assert np.isclose(result.get_optimal_cost(), b.objective_scale * b.objective(z))
    p = b.path(z, 2000)
    judged = judge_path(problem, p.t_f, p.r, p.v, p.a)
    assert judged["feasible_engineering"], judged["max_violation"]
    assert abs(judged["objective"] / reference - 1) < 0.03
    # A richer path is no worse than the 7-variable design (up to the 400-sample judge).
    assert judged["objective"] < reference * 1.001


def test_padding_holds_the_spline_between_its_samples(problem):
    """With ``padding = "spacing"`` the sampled constraints are padded by the IDTO model's
    rule (exact Jacobian, against central differences) and the solved path is feasible
    at 1e-3 on 2000 points, the strict dense judge."""
    from pydrake.solvers import IpoptSolver, SolverOptions

    padded = problem.with_model(padding="spacing")
    b = build(padded, 10, n_samples=120)
    z = b.initial_guess(3)
    c, jac = b.constraints_and_jacobian(z)
    plain = build(problem, 10, n_samples=120)
    assert np.all(c >= plain.constraints(z) - 1e-12) and np.any(c > plain.constraints(z))
    jn = _central(b.constraints, z, 1e-6)
    assert np.allclose(jac, jn, rtol=1e-5, atol=1e-6 * np.abs(jac).max())
    b = build(padded, 10)
    solver = IpoptSolver()
    options = SolverOptions()
    options.SetOption(solver.solver_id(), "max_cpu_time", 60.0)
    result = solver.Solve(b.prog, b.initial_guess(0), options)
    assert result.is_success()
    p = b.path(result.GetSolution(b.variables), 2000)
    judged = judge_path(problem, p.t_f, p.r, p.v, p.a)
    assert judged["feasible"], judged["max_violation"]
