"""Tests of formulations.program: the Drake program, its counting/caching evaluator,
finite-difference mode and budgets.

The oracle of the binding tests is :meth:`TrajectoryModel.evaluate` itself: the program
must be a faithful (and counted) view of it, values and derivatives alike.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from conftest_solvers import SMOOTH_DESIGN, SpyModel, exp3_model
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from idto_study.formulations.model import Evaluation
from idto_study.formulations.program import FD_STEP, Budget, BudgetExceeded, CountingEvaluator, build_program
from idto_study.formulations.toy import ConstrainedRosenbrock

OBJECTIVES = ("paper", "fuel")
AGGREGATIONS = ("max", "ks", "nodes", "segments")


def designs(seed: int, n: int, model) -> np.ndarray:
    """n designs uniform in the bounds, t_f >= 5 s (physically sensible trajectories)."""
    lo = model.lower.copy()
    lo[6] = max(lo[6], 5.0)
    return np.random.default_rng(seed).uniform(lo, model.upper, size=(n, len(lo)))


def cost_value(pp, x) -> float:
    return float(np.asarray(pp.cost.evaluator().Eval(np.asarray(x, float)))[0])


def constraint_value(pp, x) -> np.ndarray:
    return np.asarray(pp.constraint.evaluator().Eval(np.asarray(x, float)), float)


# ---------------------------------------------------------------- bindings = model
@pytest.mark.parametrize("aggregation", AGGREGATIONS)
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_bindings_equal_model_values_and_gradients(objective, aggregation):
    model = exp3_model(objective=objective, aggregation=aggregation)
    pp = build_program(model)
    rows = program_rows(model)
    m = len(np.arange(len(model.program_constraint_names))[rows])
    assert pp.constraint.evaluator().num_outputs() == m
    assert len(pp.x) == 7
    for x in [SMOOTH_DESIGN, *designs(1, 3, model)]:
        full = model.evaluate(x, grad=True)
        ref = Evaluation(full.objective, full.constraints[:, rows], full.c_max,
                         full.d_objective, full.d_constraints[:, rows])
        # Values (double input).
        np.testing.assert_allclose(cost_value(pp, x), ref.objective[0], rtol=1e-14, atol=0)
        con = constraint_value(pp, x)
        assert con.shape == (m,)
        np.testing.assert_allclose(con, ref.constraints[0], rtol=1e-14, atol=0)
        # AutoDiff with the identity seed: the gradients are the model's derivatives.
        xa = InitializeAutoDiff(x)
        ca = pp.cost.evaluator().Eval(xa)
        ga = pp.constraint.evaluator().Eval(xa)
        np.testing.assert_allclose(ExtractValue(ca).ravel(), ref.objective, rtol=1e-14)
        np.testing.assert_allclose(ExtractValue(ga).ravel(), ref.constraints[0], rtol=1e-14)
        np.testing.assert_allclose(ExtractGradient(ca), ref.d_objective, rtol=1e-13, atol=0)
        np.testing.assert_allclose(ExtractGradient(ga), ref.d_constraints[0], rtol=1e-13,
                                   atol=0)


def program_rows(model):
    two = model.two_sided_rows()
    return slice(None) if two is None else two[0]


def test_two_sided_per_node_rows_are_the_same_constraints():
    """The per-node program keeps one row per limit pair with lb = -(hi - lo): on random
    designs, lb <= row <= 0 holds exactly where both one-sided rows of the model hold,
    and the dropped row is -row - (hi - lo)."""
    model = exp3_model(objective="fuel", aggregation="nodes")
    pp = build_program(model)
    rows, lb = model.two_sided_rows()
    n, lim, ac = model.n_nodes, model.problem.limits, model.problem.aircraft
    assert len(rows) == (5 + len(model.problem.scenario.spheres)) * n
    np.testing.assert_array_equal(pp.constraint.evaluator().lower_bound(), lb)
    widths = {1: lim.z_max - lim.z_min, 3: lim.thrust_max - lim.thrust_min,
              5: lim.speed_max - ac.v_stall, 7: lim.load_max - lim.load_min,
              9: 2 * lim.pitch_sin_max}
    for x in designs(7, 20, model):
        c = model.evaluate(x).constraints[0].reshape(-1, n)  # (J, N), c <= 0 feasible
        prog = constraint_value(pp, x)
        for upper, width in widths.items():
            np.testing.assert_allclose(c[upper - 1], -c[upper] - width, rtol=0, atol=1e-9)
        ok_model = np.all(c <= 0, axis=0)
        ok_prog = np.all(((prog >= lb) & (prog <= 0)).reshape(-1, n), axis=0)
        margin = np.min(np.abs(np.concatenate([prog, prog - lb])))
        if margin > 1e-9:  # away from round-off at a boundary the two must agree exactly
            np.testing.assert_array_equal(ok_model, ok_prog)


@pytest.mark.parametrize("aggregation", AGGREGATIONS)
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_bindings_apply_the_chain_rule_through_the_seed(objective, aggregation):
    """x = x(p) with dx/dp = S (7 x 3): the bindings must return J S, not J."""
    model = exp3_model(objective=objective, aggregation=aggregation)
    pp = build_program(model)
    rng = np.random.default_rng(42)
    for x in [SMOOTH_DESIGN, *designs(2, 2, model)]:
        S = rng.normal(size=(7, 3))
        full = model.evaluate(x, grad=True)
        rows = program_rows(model)
        ref = Evaluation(full.objective, full.constraints[:, rows], full.c_max,
                         full.d_objective, full.d_constraints[:, rows])
        xa = InitializeAutoDiff(x, S)
        gc = ExtractGradient(pp.cost.evaluator().Eval(xa))
        gg = ExtractGradient(pp.constraint.evaluator().Eval(xa))
        assert gc.shape == (1, 3) and gg.shape == (len(ref.constraints[0]), 3)
        scale_c = np.abs(ref.d_objective) @ np.abs(S)
        scale_g = np.abs(ref.d_constraints[0]) @ np.abs(S)
        assert np.all(np.abs(gc - ref.d_objective @ S) <= 1e-13 * scale_c + 1e-300)
        assert np.all(np.abs(gg - ref.d_constraints[0] @ S) <= 1e-13 * scale_g + 1e-300)


# ---------------------------------------------------------------------- cache
def test_cost_and_constraint_at_one_x_evaluate_the_model_once():
    spy = SpyModel(exp3_model(objective="fuel"))
    pp = build_program(spy)
    ev = pp.evaluator
    x = SMOOTH_DESIGN
    cost_value(pp, x)
    constraint_value(pp, x)
    cost_value(pp, x.copy())  # equal values, another array: still a hit
    assert ev.counters.values == 1 and ev.counters.gradients == 0
    assert spy.calls == 1
    # A gradient after a value at the same x: one gradient, no new value.
    pp.constraint.evaluator().Eval(InitializeAutoDiff(x))
    pp.cost.evaluator().Eval(InitializeAutoDiff(x))
    assert (ev.counters.values, ev.counters.gradients) == (1, 1)
    assert spy.calls == 2
    # Values at that x are now served by the gradient entry.
    cost_value(pp, x)
    assert (ev.counters.values, ev.counters.gradients, spy.calls) == (1, 1, 2)
    # A different x costs one more value.
    y = x.copy()
    y[6] += 1e-3
    constraint_value(pp, y)
    cost_value(pp, y)
    assert (ev.counters.values, ev.counters.gradients, spy.calls) == (2, 1, 3)
    # A gradient at a new x counts one value and one gradient (value+gradient = one).
    z = x.copy()
    z[0] += 1e-3
    pp.cost.evaluator().Eval(InitializeAutoDiff(z))
    assert (ev.counters.values, ev.counters.gradients, spy.calls) == (3, 2, 4)


def test_cache_evicts_the_oldest_design():
    spy = SpyModel(ConstrainedRosenbrock())
    ev = CountingEvaluator(spy, cache_size=2)
    a, b, c = np.array([0.1, 0.1]), np.array([0.2, 0.2]), np.array([0.3, 0.3])
    for x in (a, b, c):
        ev.at(x)
    ev.at(c)
    ev.at(b)
    assert ev.counters.values == 3
    ev.at(a)  # evicted: evaluated again
    assert ev.counters.values == 4 and spy.calls == 4


def test_reset_forgets_counts_cache_and_best():
    pp = build_program(ConstrainedRosenbrock())
    ev = pp.evaluator
    cost_value(pp, [0.0, 0.0])
    assert ev.counters.values == 1 and ev.best.x is not None
    ev.reset()
    assert ev.counters.values == 0 and ev.best.x is None and ev.exceeded is None
    cost_value(pp, [0.0, 0.0])
    assert ev.counters.values == 1


# ------------------------------------------------------------------- FD mode
@pytest.mark.parametrize("aggregation", ("max", "ks"))
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_fd_gradients_agree_with_exact_ones(objective, aggregation):
    model = exp3_model(objective=objective, aggregation=aggregation)
    pp = build_program(model, gradient="fd")
    x = SMOOTH_DESIGN
    ref = model.evaluate(x, grad=True)
    xa = InitializeAutoDiff(x)
    gc = ExtractGradient(pp.cost.evaluator().Eval(xa))
    gg = ExtractGradient(pp.constraint.evaluator().Eval(xa))
    # Relative agreement ~1e-5, with the forward-difference round-off floor
    # eps |f| / h (h = sqrt(eps) max(|x_j|, 1)) as an absolute floor: the fuel objective
    # is ~0.016 with derivatives ~1e-5, so its round-off alone is ~1e-5 relative.
    eps = np.finfo(float).eps
    floor_c = 10 * eps * abs(ref.objective[0]) / FD_STEP
    floor_g = 10 * eps * np.abs(ref.constraints[0])[:, None] / FD_STEP
    tol_c = 1e-5 * np.max(np.abs(ref.d_objective)) + floor_c
    tol_g = 1e-5 * np.max(np.abs(ref.d_constraints[0]), axis=1, keepdims=True) + floor_g
    assert np.all(np.abs(gc - ref.d_objective) <= tol_c), np.abs(gc - ref.d_objective)
    assert np.all(np.abs(gg - ref.d_constraints[0]) <= tol_g)
    # Relative to the whole Jacobian the constraints are far better than 1e-5.
    assert (np.max(np.abs(gg - ref.d_constraints[0]))
            <= 1e-5 * np.max(np.abs(ref.d_constraints[0])))


def test_fd_gradient_costs_seven_or_eight_values():
    spy = SpyModel(exp3_model(objective="fuel"))
    pp = build_program(spy, gradient="fd")
    ev = pp.evaluator
    x = SMOOTH_DESIGN
    # x not cached: the base point and 7 perturbations, in one model call.
    pp.cost.evaluator().Eval(InitializeAutoDiff(x))
    assert (ev.counters.values, ev.counters.gradients, spy.calls) == (8, 1, 1)
    # The constraint gradient at that x comes from the cache.
    pp.constraint.evaluator().Eval(InitializeAutoDiff(x))
    assert (ev.counters.values, ev.counters.gradients, spy.calls) == (8, 1, 1)
    # x cached by a value request first: 7 more.
    y = x.copy()
    y[3] += 1e-2
    cost_value(pp, y)
    assert ev.counters.values == 9
    pp.constraint.evaluator().Eval(InitializeAutoDiff(y))
    assert (ev.counters.values, ev.counters.gradients) == (16, 2)
    # Each perturbation is one component by fmincon's default forward step (MathWorks,
    # fmincon FiniteDifferenceStepSize): sqrt(eps) sign'(x_j) max(|x_j|, TypicalX = 1).
    pts = spy.designs[-1]
    assert pts.shape == (7, 7)
    steps = pts - y
    assert np.any(y < 0) and np.any(y > 0)
    sign_prime = np.array([-1.0 if v < 0 else 1.0 for v in y])
    np.testing.assert_allclose(np.diag(steps), np.sqrt(np.finfo(float).eps) * sign_prime
                               * np.maximum(np.abs(y), 1.0), rtol=1e-6)
    assert np.count_nonzero(steps - np.diag(np.diag(steps))) == 0


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_fd_steps_stay_inside_the_bounds(side):
    spy = SpyModel(exp3_model(objective="fuel"))
    pp = build_program(spy, gradient="fd")
    x = getattr(spy, side).copy()  # every component on that bound
    pp.cost.evaluator().Eval(InitializeAutoDiff(x))
    pts = spy.designs[-1]
    assert np.all(pts <= spy.upper) and np.all(pts >= spy.lower)
    assert np.all(np.diag(pts[1:] - x) != 0)


# -------------------------------------------------------------------- budgets
def test_evaluation_budget_raises_on_the_sixth_evaluation():
    pp = build_program(ConstrainedRosenbrock())
    ev = pp.evaluator
    ev.reset(Budget(max_evaluations=5))
    xs = [np.array([0.1 * k, 0.0]) for k in range(7)]
    for x in xs[:5]:
        cost_value(pp, x)
    assert ev.counters.values == 5
    cost_value(pp, xs[4])  # a cached design is free, even at the limit
    with pytest.raises(BudgetExceeded) as info:
        cost_value(pp, xs[5])  # the exception crosses the Drake binding unchanged
    assert info.value.kind == "evaluations"
    assert ev.exceeded is info.value and ev.counters.values == 5
    # Sticky: the next new design raises the same budget exception.
    with pytest.raises(BudgetExceeded) as again:
        ev.at(xs[6])
    assert again.value.kind == "evaluations"
    # A gradient at a new design counts one value: also over budget.
    with pytest.raises(BudgetExceeded):
        pp.cost.evaluator().Eval(InitializeAutoDiff(xs[6]))


def test_evaluation_budget_counts_fd_perturbations():
    pp = build_program(ConstrainedRosenbrock(), gradient="fd")
    pp.evaluator.reset(Budget(max_evaluations=2))
    with pytest.raises(BudgetExceeded) as info:  # 1 + 2 perturbations > 2
        pp.cost.evaluator().Eval(InitializeAutoDiff(np.array([0.0, 0.0])))
    assert info.value.kind == "evaluations"
    assert pp.evaluator.counters.values == 0


def test_batch_is_charged_by_its_size():
    ev = CountingEvaluator(ConstrainedRosenbrock())
    ev.reset(Budget(max_evaluations=10))
    ev.batch(np.zeros((6, 2)))
    assert (ev.counters.values, ev.counters.batches) == (6, 1)
    with pytest.raises(BudgetExceeded):
        ev.batch(np.zeros((5, 2)))
    assert ev.counters.values == 6


def test_past_deadline_raises_a_time_budget():
    pp = build_program(ConstrainedRosenbrock())
    ev = pp.evaluator
    ev.reset(Budget(deadline=time.perf_counter() - 1.0))
    with pytest.raises(BudgetExceeded) as info:
        cost_value(pp, [0.0, 0.0])
    assert info.value.kind == "time"
    assert ev.counters.values == 0
    # A future deadline does not fire.
    ev.reset(Budget(deadline=time.perf_counter() + 60.0))
    cost_value(pp, [0.0, 0.0])
    assert ev.counters.values == 1 and ev.exceeded is None


def test_best_point_feasible_beats_infeasible():
    pp = build_program(ConstrainedRosenbrock())
    ev = pp.evaluator
    bad_low = np.array([1.2, 1.44])  # infeasible (disk 1.51), objective 0.04
    bad_lower_violation = np.array([1.1, 1.21])  # infeasible (disk 0.67), objective 0.01
    good = np.array([0.0, 0.0])  # feasible, objective 1
    better = np.array([0.5, 0.25])  # feasible, objective 0.25
    worse_infeasible = np.array([1.0, 1.05])  # infeasible (0.1025), objective 0.25
    cost_value(pp, bad_low)
    assert np.array_equal(ev.best.x, bad_low) and not ev.best.feasible
    cost_value(pp, bad_lower_violation)  # smaller violation wins among infeasible
    assert np.array_equal(ev.best.x, bad_lower_violation)
    assert ev.best.violation == pytest.approx(1.1**2 + 1.21**2 - 2.0)
    cost_value(pp, good)  # feasible beats infeasible despite a larger objective
    assert np.array_equal(ev.best.x, good) and ev.best.feasible
    cost_value(pp, worse_infeasible)  # lower violation, but infeasible: ignored
    assert np.array_equal(ev.best.x, good)
    cost_value(pp, better)  # feasible with lower objective wins
    assert np.array_equal(ev.best.x, better) and ev.best.objective == pytest.approx(0.25)
    # A batch is offered member by member.
    ev.batch(np.array([[0.9, 0.81], [2.0, 2.0]]))
    assert np.array_equal(ev.best.x, [0.9, 0.81])
    assert ev.best.objective == pytest.approx(0.01)


def test_best_point_ignores_non_finite_values():
    from idto_study.formulations.program import BestPoint
    best = BestPoint()
    best.offer(np.array([0.0, 0.0]), np.nan, 0.0, True)
    best.offer(np.array([0.0, 0.0]), 1.0, np.inf, False)
    assert best.x is None
    best.offer(np.array([1.0, 1.0]), 0.5, 0.0, True)
    assert np.array_equal(best.x, [1.0, 1.0])


def test_unknown_gradient_mode_is_an_error():
    with pytest.raises(ValueError, match="exact.*fd"):
        build_program(ConstrainedRosenbrock(), gradient="central")


def test_after_a_first_gradient_values_come_with_their_gradients():
    """Gradient solvers ask for the gradient at almost every point they evaluate, so once a
    solve has asked for one, a value is computed with its gradient: the gradient asked for
    next is a cache hit, yet counted when asked (counts as before), and the values are the
    model's own, bit for bit."""
    spy = SpyModel(exp3_model(objective="fuel"))
    ev = CountingEvaluator(spy)
    x, y = SMOOTH_DESIGN, SMOOTH_DESIGN + 1e-3
    ev.at(x)
    ev.at(x, grad=True)  # no gradient asked before the value: a second model call
    assert (spy.calls, ev.counters.values, ev.counters.gradients) == (2, 1, 1)
    value = ev.at(y)
    assert (spy.calls, ev.counters.values, ev.counters.gradients) == (3, 2, 1)
    plain = spy._model.evaluate(y)
    np.testing.assert_array_equal(value.objective, plain.objective)
    np.testing.assert_array_equal(value.constraints, plain.constraints)
    ev.at(y, grad=True)  # computed with the value: no model call, one gradient counted
    ev.at(y, grad=True)
    assert (spy.calls, ev.counters.values, ev.counters.gradients) == (3, 2, 2)
    fd = CountingEvaluator(SpyModel(exp3_model(objective="fuel")), gradient="fd")
    fd.at(x, grad=True)
    fd.at(y)  # forward differences: a value stays a value
    assert fd.at(y).d_objective is None


def test_a_batch_keeps_what_offering_it_member_by_member_keeps():
    """Oracle: :meth:`BestPoint.offer` called on each design of the batch in turn."""
    from idto_study.formulations.program import BestPoint, batch_candidate
    rng = np.random.default_rng(4)
    for _ in range(300):
        n = int(rng.integers(1, 9))
        obj = rng.choice([0.0, 1.0, 2.0, np.inf, np.nan], n)
        viol = rng.choice([0.0, 0.5, 1.0, np.inf], n)
        feas = rng.random(n) < 0.5
        start = BestPoint()
        if rng.random() < 0.7:
            start.offer(np.array([9.0]), float(rng.choice([0.5, 1.5])),
                        float(rng.choice([0.0, 0.7])), bool(rng.random() < 0.5))
        one_by_one = BestPoint(start.x, start.objective, start.violation, start.feasible)
        for i in range(n):
            one_by_one.offer(np.array([float(i)]), obj[i], viol[i], bool(feas[i]))
        i = batch_candidate(obj, viol, feas)
        if i is not None:
            start.offer(np.array([float(i)]), obj[i], viol[i], bool(feas[i]))
        assert (start.x is None and one_by_one.x is None) or np.array_equal(start.x, one_by_one.x)
        assert (start.objective, start.violation, start.feasible) == (
            one_by_one.objective, one_by_one.violation, one_by_one.feasible)
