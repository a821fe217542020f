"""The real-time planner: counted like every backend, judged by the same test, replanning
skips the global stage, seeded, and its coarse screen never becomes the answer."""
from __future__ import annotations

import numpy as np
import pytest
from conftest_solvers import exp3, exp3_model

from idto_study.formulations.program import build_program
from idto_study.runners.backends.realtime import coarse_model
from idto_study.runners.backends.solve import solve

#: A feasible Exp 3 design (fuel objective) away from the optimum: t_f 2 s too long.
FEASIBLE_START = np.array([-6.760507042734963, 3.066415522551358, 3.1621740686359514,
                           -3.4077894652817826, -1.5390095596532152, -1.796296682533951,
                           15.87262543391158])
INFEASIBLE_START = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0])


@pytest.fixture(scope="module")
def fuel():
    return exp3(objective="fuel")


def test_screen_is_counted_but_never_the_best_point(fuel):
    pp = build_program(exp3_model(objective="fuel"))
    coarse = coarse_model(pp, 8)
    assert coarse is not None and coarse.n_nodes == 8
    X = np.random.default_rng(0).uniform(pp.lower, pp.upper, (5, 7))
    e = pp.evaluator.screen(coarse, X)
    np.testing.assert_array_equal(e.objective, coarse.evaluate(X).objective)  # its own model
    assert pp.evaluator.counters.values == 5 and pp.evaluator.best.x is None
    assert coarse_model(pp, 400) is None  # not coarser: no second model


def test_from_an_infeasible_start_it_runs_both_stages_and_is_judged(fuel):
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3)
    assert r.success
    names = [s.name for s in r.stages]
    assert names == ["coarse-de", "slsqp"]
    de = r.stages[0]
    assert de.nfval == r.settings["population"] * (de.generations + 1)
    assert r.nfval == 1 + sum(s.nfval for s in r.stages)  # + the start's own check
    # the judge is the full model: the recorded objective is the full model's at r.x
    full = exp3_model(objective="fuel")
    assert r.objective == pytest.approx(float(full.evaluate(np.array(r.x)).objective[0]),
                                        rel=1e-12)


def test_the_mid_stage_runs_on_its_own_model_and_counts_each_design_once(fuel):
    """The preset's three stages: the 50-node SLSQP's evaluations are counted (one per
    design, value with gradient), its gradients too, and the answer is judged on the full
    model; a mid stage that does not converge hands the polish the DE's best."""
    settings = dict(mid_nodes=50, mid_scaling="bounds", mid_ftol=1e-5, mid_maxiter=30)
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3, settings=settings)
    assert [s.name for s in r.stages] == ["coarse-de", "mid-slsqp", "slsqp"]
    mid = r.stages[1]
    assert mid.native_status.startswith("0:") and 0 < mid.iterations <= 30
    assert mid.nfval >= mid.iterations  # one per distinct design SLSQP asked for
    assert r.nfval == 1 + sum(s.nfval for s in r.stages)
    assert r.success and r.ngrad >= mid.nfval
    # one iteration cannot converge: the polish starts from the DE's best, as without it
    cut = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3,
                settings={**settings, "mid_maxiter": 1})
    plain = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3)
    assert cut.stages[1].native_status.startswith("9:")
    assert cut.x == plain.x and cut.objective == plain.objective


def test_from_a_feasible_start_it_only_polishes(fuel):
    full = exp3_model(objective="fuel")
    assert full.feasible(FEASIBLE_START, full.evaluate(FEASIBLE_START).c_max)[0]
    for settings, names in (({}, ["slsqp"]), ({"mid_nodes": 50}, ["mid-slsqp", "slsqp"])):
        r = solve(fuel, "realtime", x0=FEASIBLE_START, seed=3, settings=settings)
        assert [s.name for s in r.stages] == names  # no global stage
        assert r.success and r.objective < float(full.evaluate(FEASIBLE_START).objective[0])


def test_the_same_seed_gives_the_same_plan(fuel):
    a = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=11)
    b = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=11)
    assert a.x == b.x and a.nfval == b.nfval


def test_the_solve_budget_reaches_both_stages(fuel):
    # the DE stage stops before a generation would pass the budget; SLSQP gets the rest
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3, max_evaluations=200)
    assert r.nfval <= 200 and r.stages[0].native_status == "max_evaluations"
    # a budget that the polish cannot finish in: an evaluation_limit stop, best design kept
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3, max_evaluations=80)
    assert r.nfval <= 80 and r.status == "evaluation_limit"
    assert [s.name for s in r.stages] == ["coarse-de", "slsqp"]  # the records survive it


def test_the_slsqp_driver_takes_scipys_iterates():
    """Oracle: ``scipy.optimize.minimize(method="SLSQP")`` on random smooth problems with
    inequality constraints and bounds gives the same x, iterations and status, bit for bit."""
    from scipy.optimize import Bounds, minimize

    from idto_study.runners.backends.slsqp_core import slsqp
    rng = np.random.default_rng(0)
    for _ in range(40):
        n, m = 7, int(rng.integers(1, 15))
        A, b = rng.normal(size=(m, n)), rng.random(m) + 0.1
        Q = rng.normal(size=(n, n))
        Q = Q @ Q.T + np.eye(n)
        c = rng.normal(size=n)

        def fun(x, Q=Q, c=c):
            return float(0.5 * x @ Q @ x + c @ x + np.sin(x).sum()), Q @ x + c + np.cos(x)

        def con(x, A=A, b=b):
            return b - A @ x - 0.1 * x @ x

        def jac(x, A=A):
            return -A - 0.2 * x[None, :]

        lo, hi = -3 * rng.random(n), 3 * rng.random(n)
        x0 = rng.uniform(lo - 1, hi + 1)  # outside the box too: both clip it
        ref = minimize(fun, x0, jac=True, method="SLSQP", bounds=Bounds(lo, hi),
                       constraints=[{"type": "ineq", "fun": con, "jac": jac}],
                       options={"ftol": 1e-8, "maxiter": 40})
        got = slsqp(fun, con, jac, x0, lo, hi, 1e-8, 40)
        np.testing.assert_array_equal(got.x, ref.x)
        assert (got.nit, got.status, got.message) == (ref.nit, ref.status, ref.message)


def test_bounds_scaling_keeps_a_fixed_component_fixed(fuel):
    """A replanning problem fixes the start accelerations (L = U): the unit-box scaling
    gives such a component width 1, so it stays at its value (a width of 0 made SLSQP's
    constraints NaN: 'Inequality constraints incompatible')."""
    import dataclasses

    from idto_study.formulations.problem import Bounds
    lo, hi = list(fuel.bounds.lower), list(fuel.bounds.upper)
    lo[0] = hi[0] = float(FEASIBLE_START[0])
    fixed = dataclasses.replace(fuel, bounds=Bounds(tuple(lo), tuple(hi)))
    r = solve(fixed, "realtime", x0=FEASIBLE_START, seed=3, settings={"scaling": "bounds"})
    assert r.success and r.x[0] == FEASIBLE_START[0] and r.status == "solved"
