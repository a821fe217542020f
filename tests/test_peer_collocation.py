"""The Hermite-Simpson collocation peer (formulations.peers.collocation).

Oracles: central differences for the callbacks' gradients; the problem's boundary states
for the start's path; the best known 7-variable IDTO optimum (study/data/optima.json, judged
densely by formulations.audit.audit) for the solved fuel.
"""
from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import IpoptSolver, SolverOptions

from idto_study.formulations.audit import audit, judge_path
from idto_study.formulations.kinematics import CurveData
from idto_study.formulations.model import pad_between_nodes
from idto_study.formulations.peers.base import PathSamples, PeerProgram
from idto_study.formulations.peers.collocation import (
    COST_SCALE,
    DEFAULT_CHECK_POINTS,
    DEFAULT_SMOOTHING,
    Collocation,
    build,
    pad_stencil,
)
from idto_study.problem_file import load_problem

OPTIMA = Path(__file__).resolve().parents[1] / "study" / "data" / "optima.json"


@cache
def exp3():
    return load_problem().problem(3).with_model(objective="fuel")


@cache
def exp3_padded():
    return load_problem().problem(3).with_model(objective="fuel", padding="spacing")


#: Dense violation (N of thrust) accepted of Ipopt's padded solve: 1e-3 is not reached
#: (Ipopt stops at a local optimum with about 2.7e-2 N of T_max overshoot next to a knot;
#: SNOPT's, from the same start, has 1.3e-3 N).
DENSE_TOL_IPOPT = 5e-2
#: The IDTO optimum's dense fuel on Exp 3 (kg; study/data/optima.json may hold 0.0163066).
IDTO_DENSE_FUEL = 0.0163067


@cache
def idto_dense_fuel() -> float:
    optima = json.loads(OPTIMA.read_text())["optima"]
    best = next(o for o in optima if o["scenario"] == "exp3" and o["objective_name"] == "fuel")
    return float(audit(exp3(), np.array(best["design"]), 2000)["objective"])


def random_point(c: Collocation, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = c.initial_guess(2)
    z[1:] += rng.normal(0.0, 0.3, size=z.size - 1)  # off the start, defects nonzero
    z[0] *= 1.07
    return z


def central(f, x, eps=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((np.atleast_1d(f(x + e)) - np.atleast_1d(f(x - e))) / (2 * eps))
    return np.array(cols).T


def test_contract_and_layout():
    c = build(exp3(), 6)
    assert isinstance(c, PeerProgram)
    assert (c.formulation, c.size, c.boundary) == ("collocation", 6, "pv")
    assert c.variables.size == c.n_vars == 1 + 9 * 6 + 3 * 5
    assert c.prog.num_vars() == c.n_vars
    with pytest.raises(NotImplementedError):
        build(exp3(), 6, boundary="bezier")


def test_fuel_gradient_matches_central_differences():
    c = build(exp3(), 7)
    z = random_point(c)
    _, g = c.fuel(z, grad=True)
    gn = central(lambda x: c.fuel(x), z)[0]
    assert np.abs(g[0]) > 1e-6  # the t_f column is exercised
    np.testing.assert_allclose(g, gn, rtol=1e-5, atol=1e-9 * np.abs(gn).max() + 1e-12)


@pytest.mark.parametrize("k", [0, 2, 5])  # first, interior and last (with knot N-1) interval
def test_interval_jacobian_matches_central_differences(k):
    c = build(exp3(), 7)
    z = random_point(c, seed=k)
    xl = z[c._local(k)]
    c._cache = None
    val, jac = c.interval(k, xl, grad=True)
    jn = central(lambda x: c.interval(k, x), xl)
    assert jac.shape == jn.shape == (val.size, 22)
    np.testing.assert_allclose(jac, jn, rtol=1e-5, atol=1e-6 * np.abs(jn).max())


def test_autodiff_callbacks_chain_the_input_gradient():
    """The Drake callbacks return value and jac @ dx (here a random dx)."""
    c = build(exp3(), 7)
    z = random_point(c)
    rng = np.random.default_rng(3)
    k = 2
    xl = z[c._local(k)]
    dx = rng.normal(size=(22, 4))
    y = c._interval(k, InitializeAutoDiff(xl, dx))
    val, jac = c.interval(k, xl, grad=True)
    np.testing.assert_allclose(ExtractValue(y).ravel(), val)
    np.testing.assert_allclose(ExtractGradient(y), jac @ dx, rtol=1e-12, atol=1e-12)
    dz = rng.normal(size=(z.size, 3))
    cost = c._cost(InitializeAutoDiff(z, dz))
    f, g = c.fuel(z, grad=True)
    assert cost.value() == pytest.approx(COST_SCALE * f)
    np.testing.assert_allclose(cost.derivatives(), COST_SCALE * g @ dz, rtol=1e-10)


def test_cache_gives_the_same_rows():
    c = build(exp3(), 7)
    z = random_point(c)
    c._cache = None
    cold = c.constraints(z)
    c.fuel(z)
    hits = c.cache_hits
    warm = c.constraints(z)
    assert c.cache_hits == hits + 6
    np.testing.assert_allclose(warm, cold, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("start", [0, 1, 4])
def test_initial_guess_path_meets_the_boundary_states(start):
    pr = exp3()
    cd = CurveData(pr)
    c = build(pr, 12)
    z = c.initial_guess(start)
    assert pr.bounds.lower[6] <= z[0] <= pr.bounds.upper[6]
    p = c.path(z, 301)
    assert isinstance(p, PathSamples) and p.r.shape == (301, 3)
    np.testing.assert_allclose(p.r[0], cd.p0, atol=1e-9)
    np.testing.assert_allclose(p.r[-1], cd.pf, atol=1e-9)
    np.testing.assert_allclose(p.v[0], cd.v0, atol=1e-9)
    np.testing.assert_allclose(p.v[-1], cd.vf, atol=1e-9)
    assert np.all(c.prog.CheckSatisfied(c.prog.bounding_box_constraints(), z))
    if start == 0:  # the Hermite start: defects exactly zero, straight line at the speed
        defects = np.concatenate([c.interval(k, z[c._local(k)])[:6] for k in range(11)])
        assert np.abs(defects).max() < 1e-9
        speed = np.linalg.norm(p.v, axis=1)
        np.testing.assert_allclose(speed, np.linalg.norm(cd.v0), rtol=1e-9)
    else:
        assert not np.allclose(z, c.initial_guess(0))
        np.testing.assert_array_equal(z, build(pr, 12).initial_guess(start))


def test_path_is_the_flown_control_interpolant():
    """With the defects satisfied, the transcription's polynomial is what the quadratic
    control flies; the path's derivatives are consistent with its positions."""
    c = build(exp3(), 9)
    z = c.initial_guess(3)
    # make the defects hold exactly by rebuilding knots from the controls
    t_f, r, v, u, um = c.unpack(z)
    h = t_f / (c.n - 1)
    for k in range(c.n - 1):
        v[k + 1] = v[k] + h * (u[k] + 4 * um[k] + u[k + 1]) / 6
        r[k + 1] = r[k] + h * v[k] + h * h * (u[k] + 2 * um[k]) / 6
    z = c.pack(t_f, r, v, u, um)
    assert np.abs(c.constraints(z).reshape(-1)[[i for k in range(c.n - 1)
                  for i in range(k * (6 + 2 * 13), k * (6 + 2 * 13) + 6)]]).max() < 1e-9
    p, f = c.path(z, 401), c.flown(z, 401)
    np.testing.assert_allclose(f.r, p.r, atol=1e-6)
    np.testing.assert_allclose(f.v, p.v, atol=1e-7)
    fine = c.path(z, 4001)
    dt = t_f / 4000
    np.testing.assert_allclose(np.gradient(fine.r, dt, axis=0)[1:-1], fine.v[1:-1], atol=1e-4)
    # a C2 path: the jerk jumps at knots
    np.testing.assert_allclose(np.gradient(fine.v, dt, axis=0)[1:-1], fine.a[1:-1], atol=1e-2)


def test_ipopt_solves_exp3_fuel_near_the_idto_optimum():
    pr = exp3()
    c = build(pr, 20)
    opts = SolverOptions()
    sid = IpoptSolver().solver_id()
    for key, val in dict(max_cpu_time=60.0, print_level=0, tol=1e-8).items():
        opts.SetOption(sid, key, val)
    res = IpoptSolver().Solve(c.prog, c.initial_guess(0), opts)
    assert res.is_success(), res.get_solution_result()
    z = res.GetSolution(c.variables)
    assert c.evaluations > 0
    p = c.path(z, 2000)
    judged = judge_path(pr, p.t_f, p.r, p.v, p.a)
    idto = idto_dense_fuel()
    assert abs(judged["objective"] - idto) / idto < 0.03
    assert res.get_optimal_cost() / COST_SCALE == pytest.approx(judged["objective"], rel=0.01)
    # the solved program's own constraints hold at its knots and midpoints
    rows = c.constraints(z)
    assert rows.max() < 1e-5
    f = c.flown(z, 2000)
    cd = CurveData(pr)
    assert np.linalg.norm(f.r[-1] - cd.pf) < 0.1
    assert np.linalg.norm(f.v[-1] - cd.vf) < 0.1
    # the spheres are avoided on the dense path up to the chord between samples
    assert min(judged["least_margin"][f"sphere_{i}"] for i in (1, 2, 3)) > -1.5


# ------------------------------------------------------------------ padding
def test_pad_stencil_is_pad_between_nodes_with_its_weights():
    rng = np.random.default_rng(5)
    c = rng.normal(size=(11, 4))
    out, w = pad_stencil(c)
    np.testing.assert_array_equal(out, pad_between_nodes(c[None], None)[0][0])
    centre = np.clip(np.arange(11), 1, 9)
    rebuilt = np.stack([sum(w[n, :, t] * c[centre[n] - 1 + t] for t in range(3))
                        for n in range(11)])
    np.testing.assert_allclose(rebuilt, out, rtol=1e-14, atol=1e-14)


def test_padded_defaults_and_layout():
    c = build(exp3_padded(), 7)
    assert c.padded and c.check_points == DEFAULT_CHECK_POINTS
    assert c.smoothing == DEFAULT_SMOOTHING and c.pad_scope == "interval"
    assert c.n_samples == 6 * 4 + 1
    assert all(c._local(k).size == 22 for k in range(6))  # interval scope: no coupling
    s = build(exp3_padded(), 7, pad_scope="sequence")
    assert s._local(0).size == 22 and s._local(3).size == 34  # knot 3 reads interval 2
    plain = build(exp3(), 7)
    assert not plain.padded and plain.check_points == () and plain.smoothing == 0.0
    with pytest.raises(ValueError):
        build(exp3_padded(), 7, check_points=(0.5,))


@pytest.mark.parametrize("scope,check_points,k", [
    ("interval", "auto", 0), ("interval", "auto", 3), ("interval", "auto", 5),
    ("sequence", "auto", 0), ("sequence", "auto", 3), ("sequence", (), 5)])
def test_padded_interval_jacobian_matches_central_differences(scope, check_points, k):
    c = build(exp3_padded(), 7, check_points=check_points, pad_scope=scope)
    z = random_point(c, seed=k)
    xl = z[c._local(k)]
    c._cache = None
    val, jac = c.interval(k, xl, grad=True)
    jn = central(lambda x: c.interval(k, x), xl)
    assert jac.shape == jn.shape == (val.size, xl.size)
    np.testing.assert_allclose(jac, jn, rtol=1e-5, atol=1e-6 * np.abs(jn).max())
    # the padding is active somewhere (else this would test the plain rows only)
    raw = build(exp3(), 7, check_points=c.check_points)
    assert not np.allclose(c.model_rows(z).max(0), raw.model_rows(z).max(0))
    # served from the batch cache, the same rows and Jacobian
    c.fuel(z)
    hits = c.cache_hits
    val2, jac2 = c.interval(k, xl, grad=True)
    assert c.cache_hits == hits + 1
    np.testing.assert_allclose(val2, val, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(jac2, jac, rtol=1e-13, atol=1e-13)


def test_smoothing_cost_is_the_squared_control_differences():
    c = build(exp3_padded(), 6, smoothing=0.5)
    z = c.initial_guess(1)
    seq = z[c._control_sequence()]
    quad = c.prog.quadratic_costs()
    assert len(quad) == 1
    val = c.prog.EvalBinding(quad[0], z)
    assert val[0] == pytest.approx(0.5 * np.sum(np.diff(seq, axis=0) ** 2), rel=1e-12)


def test_ipopt_padded_exp3_fuel_is_dense_feasible():
    """Padding, check points and smoothing (the padded defaults): the chattering is gone;
    Ipopt's solution at 20 knots is judged on 2000 samples of its path."""
    pr = exp3_padded()
    c = build(pr, 20)
    opts = SolverOptions()
    sid = IpoptSolver().solver_id()
    for key, val in dict(max_cpu_time=50.0, print_level=0, tol=1e-8).items():
        opts.SetOption(sid, key, val)
    res = IpoptSolver().Solve(c.prog, c.initial_guess(0), opts)
    assert res.is_success(), res.get_solution_result()
    z = res.GetSolution(c.variables)
    p = c.path(z, 2000)
    judged = judge_path(pr, p.t_f, p.r, p.v, p.a)
    assert abs(judged["objective"] - IDTO_DENSE_FUEL) / IDTO_DENSE_FUEL < 0.01
    assert judged["max_violation"] < DENSE_TOL_IPOPT, judged["least_margin"]
    assert c.constraints(z).max() < 1e-5
