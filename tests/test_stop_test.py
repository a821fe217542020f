"""The emulated fmincon stop tests: opterror against hand-derived KKT points, the step
test, and Ipopt ending its solve where the test is met."""
from __future__ import annotations

import numpy as np
import pytest

from idto_study.formulations.program import build_program
from idto_study.formulations.stop_test import FminconStop, first_order_optimality
from idto_study.formulations.toy import ConstrainedRosenbrock
from idto_study.runners.backends.solve import solve

BOX = (np.full(2, -5.0), np.full(2, 5.0))


def _disk(x):
    """min x + y s.t. x^2 + y^2 - 2 <= 0: the KKT point (-1, -1) with lambda = 1/2."""
    g = np.array([1.0, 1.0])
    return g, np.array([[2 * x[0], 2 * x[1]]]), np.array([x @ x - 2.0])


def test_opterror_vanishes_at_a_kkt_point_and_not_elsewhere():
    x = np.array([-1.0, -1.0])
    assert first_order_optimality(*_disk(x), x, *BOX, active_tol=1e-3) == pytest.approx(0, abs=1e-12)
    on_circle = np.array([-np.sqrt(2.0), 0.0])  # feasible, active, not optimal
    err = first_order_optimality(*_disk(on_circle), on_circle, *BOX, active_tol=1e-3)
    # the best lambda >= 0 leaves |1 - lambda 2 sqrt(2)| at (best) lambda = 1/(2 sqrt 2): 1
    assert err == pytest.approx(1.0, rel=1e-9)
    inside = np.array([0.0, 0.0])  # no active constraint: opterror = ||g||_inf
    assert first_order_optimality(*_disk(inside), inside, *BOX, active_tol=1e-3) == 1.0


def test_a_bound_is_an_active_constraint_with_its_sign():
    g = np.array([-1.0, 0.0])  # min -x: the optimum is at the upper bound x = 5
    jac, c = np.zeros((0, 2)), np.zeros(0)
    at_bound, below = np.array([5.0, 0.0]), np.array([4.0, 0.0])
    assert first_order_optimality(g, jac, c, at_bound, *BOX, active_tol=1e-3) == 0.0
    assert first_order_optimality(g, jac, c, below, *BOX, active_tol=1e-3) == 1.0
    at_lower = np.array([-5.0, 0.0])  # the lower bound's multiplier cannot push it up
    assert first_order_optimality(g, jac, c, at_lower, *BOX, active_tol=1e-3) == 1.0


def test_the_floor_and_the_step_test():
    stop = FminconStop(optimality_tol=1e-3, constraint_tol=1e-3)
    x = np.array([-1.0, -1.0 + 1e-4])
    g, jac, c = _disk(x)
    assert stop(x, 1e4 * g, 1e4 * jac, c, *BOX) is not None  # relative to ||g||: met
    assert FminconStop(1e-6, 1e-3)(x, g, jac, c, *BOX) is None  # absolute 1e-6: not met
    step = FminconStop(None, 1e-3, step_tol=1e-3)
    assert step(np.array([1.0, 1.0]), g, jac, c, *BOX) is None  # no previous design
    assert step(np.array([1.5, 1.0]), g, jac, c, *BOX) is None  # a long step
    said = step(np.array([1.5005, 1.0]), g, jac, c, *BOX)
    # the message says what was compared: the absolute step against StepTolerance scaled
    # by 1 + the previous design's norm (||(1.5, 1)|| = 1.80), not against 0.001 itself
    assert said == ("step ||x_k - x_k-1|| = 0.0005 below StepTolerance x (1 + ||x_k-1||) = "
                    "0.001 x (1 + 1.8) = 0.0028"), said
    # a step twice StepTolerance still stops: it is compared with 0.001 x (1 + 1.80)
    assert "= 0.002 below" in step(np.array([1.5025, 1.0]), g, jac, c, *BOX)


def test_ipopt_ends_where_the_emulated_test_is_met():
    """On the toy problem the floored test (gradients reach 0 at (1, 1)) stops Ipopt at
    a design within the test's reach of the optimum, sooner than Ipopt's own 1e-8."""
    pp = build_program(ConstrainedRosenbrock())
    own = solve(pp, "ipopt", x0=np.array([-1.2, 1.0]), settings=dict(tol=1e-8))
    ours = solve(pp, "ipopt", x0=np.array([-1.2, 1.0]),
                 settings=dict(tol=1e-8, dual_inf_tol=1e-3, tolerance_scaling="iterate-floored"))
    assert ours.native_status.startswith("stop test: first-order optimality")
    assert ours.success and ours.status == "solved"
    assert np.linalg.norm(ours.x - ConstrainedRosenbrock.optimum) < 1e-2
    assert ours.nfval < own.nfval
    assert own.native_status == "Success"
