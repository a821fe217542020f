"""TrajectoryModel: exact gradients, batching, objectives, constraints and judgement.

Oracles: central finite differences of the model's own values (the values themselves
are checked against BPoly/numpy in test_bezier / test_inverse_dynamics), numpy
trapezoids of the formulation's integrands over the trajectory's node fields, per-node
constraints recomputed in numpy from the node fields with the formulation's limits
(written out in conftest), and hand-computed penalties.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DESIGN_NAMES, FORMULATION, SPHERES, model, problem, random_designs

from idto_study.formulations.model import DesignError, TrajectoryModel
from idto_study.optima_file import packaged_optima

EPS = np.finfo(float).eps
OBJECTIVES = ("paper", "fuel")
AGGREGATIONS = ("max", "ks", "nodes", "segments")
NAMES = ("z_min", "z_max", "T_min", "T_max", "V_min", "V_max", "M_min", "M_max",
         "pitch_min", "pitch_max")


# ------------------------------------------------------------------ gradients
def _central(m: TrajectoryModel, x: np.ndarray, step: float):
    """Central differences of objective (7,) and constraints (m, 7); h_j = step max(|x_j|, 1)."""
    h = step * np.maximum(np.abs(x), 1.0)
    ev = m.evaluate(np.vstack([x + np.diag(h), x - np.diag(h)]))
    d_obj = (ev.objective[:7] - ev.objective[7:]) / (2 * h)
    d_con = ((ev.constraints[:7] - ev.constraints[7:]) / (2 * h)[:, None]).T
    return d_obj, d_con, np.abs(ev.constraints).max(axis=0), np.abs(ev.objective).max(), h


def _kink_within_step(m: TrajectoryModel, x: np.ndarray, h: np.ndarray) -> bool:
    """Does a non-smooth switch happen between x - h_j and x + h_j for some j?

    max aggregation: the active (argmax) node of a constraint changes;
    paper objective: a node crosses the ln floor (T V SFC / (4.5 eta) = 1e-9).
    """
    agg, obj = m.problem.model.aggregation, m.problem.model.objective
    scale = FORMULATION["sfc"] / (4.5 * FORMULATION["eta"])
    base = m.trajectory(x)
    arg0 = base.node_constraints.argmax(axis=0)
    above0 = scale * base.T * base.V > FORMULATION["log_floor"]
    for j in range(7):
        for sign in (1.0, -1.0):
            xp = x.copy()
            xp[j] += sign * h[j]
            tr = m.trajectory(xp)
            if agg == "max" and np.any(tr.node_constraints.argmax(axis=0) != arg0):
                return True
            if obj == "paper" and np.any((scale * tr.T * tr.V > FORMULATION["log_floor"])
                                         != above0):
                return True
    return False


@pytest.mark.parametrize("aggregation", AGGREGATIONS)
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_exact_gradients_match_central_differences(objective, aggregation):
    """Relative error < 1e-6 on 10 random Exp 3 designs.

    FD oracle: central differences with h = 1e-6 max(|x|, 1), Richardson-extrapolated
    with h/2 ((4 D(h/2) - D(h)) / 3). The extrapolation removes the O(h^2) truncation
    error, which is not small for the paper objective: ln(T V ...) at a node where T is
    close to 0 has huge third derivatives (e.g. |T| = 0.07 N gives 4e-6 with plain
    differences and 7e-10 extrapolated).

    Error per output row (objective; each constraint): max_d |exact - fd| compared with
    1e-6 max(|exact|, |fd|) plus the round-off floor of the differences,
    100 eps (1 + |value|) / h_min (rows whose true gradient is 0, e.g. z_max active at the
    fixed start node, have FD noise only).
    """
    m = model(3, objective=objective, aggregation=aggregation)
    tested = 0
    for x in random_designs(2024, 10):
        ev = m.evaluate(x, grad=True)
        fo1, fc1, cabs, oabs, h = _central(m, x, 1e-6)
        if _kink_within_step(m, x, h):
            continue
        fo2, fc2, _, _, _ = _central(m, x, 5e-7)
        fo, fc = (4 * fo2 - fo1) / 3, (4 * fc2 - fc1) / 3
        go, gc = ev.d_objective[0], ev.d_constraints[0]
        assert gc.shape == (len(m.program_constraint_names), 7)
        o_err = np.abs(go - fo).max()
        o_tol = 1e-6 * max(np.abs(go).max(), np.abs(fo).max()) + 100 * EPS * (1 + oabs) / h.min()
        assert o_err <= o_tol, f"objective gradient at {x}: {o_err:.3e} > {o_tol:.3e}"
        c_err = np.abs(gc - fc).max(axis=1)
        c_tol = (1e-6 * np.maximum(np.abs(gc).max(axis=1), np.abs(fc).max(axis=1))
                 + 100 * EPS * (1 + cabs) / h.min())
        bad = np.flatnonzero(c_err > c_tol)
        assert bad.size == 0, (f"constraint gradients {[m.program_constraint_names[i] for i in bad[:5]]}"
                               f" at {x}: {c_err[bad[:5]]} > {c_tol[bad[:5]]}")
        tested += 1
    assert tested >= 7, f"only {tested} of 10 designs were smooth within the FD step"


def test_max_aggregation_gradient_is_active_node_gradient():
    """For max: d C_j = d c_j at the argmax node (compared with the nodes aggregation)."""
    m_max, m_nodes = model(3, aggregation="max"), model(3, aggregation="nodes")
    n = m_max.n_nodes
    for x in random_designs(77, 5):
        ev_max, ev_nodes = m_max.evaluate(x, grad=True), m_nodes.evaluate(x, grad=True)
        c = ev_nodes.constraints[0].reshape(-1, n)  # (J, N)
        dc = ev_nodes.d_constraints[0].reshape(-1, n, 7)
        arg = c.argmax(axis=1)
        np.testing.assert_array_equal(ev_max.d_constraints[0], dc[np.arange(len(arg)), arg])


# ------------------------------------------------------------------ batching
@pytest.mark.parametrize("aggregation", AGGREGATIONS)
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_batch_equals_single_evaluations(objective, aggregation):
    m = model(3, objective=objective, aggregation=aggregation)
    X = random_designs(5, 12)
    for grad in (False, True):
        batch = m.evaluate(X, grad=grad)
        singles = [m.evaluate(x, grad=grad) for x in X]
        for field in ("objective", "constraints", "c_max", "d_objective", "d_constraints"):
            got = getattr(batch, field)
            if not grad and field.startswith("d_"):
                assert got is None
                continue
            ref = np.concatenate([getattr(s, field) for s in singles])
            assert got.shape == ref.shape
            if field in ("constraints", "c_max", "d_constraints"):
                np.testing.assert_array_equal(got, ref)  # per-design kernel: bitwise
            else:  # the trapezoid is a BLAS product, whose summation order may differ
                np.testing.assert_allclose(got, ref, rtol=1e-14, atol=1e-14 * np.abs(ref).max())
    # a (7,) design and a (1, 7) batch are the same thing
    e1, e2 = m.evaluate(X[0]), m.evaluate(X[:1])
    np.testing.assert_array_equal(e1.objective, e2.objective)
    np.testing.assert_array_equal(e1.constraints, e2.constraints)


# ------------------------------------------------------------------ objectives
def _trapezoid_objectives(tr):
    F = FORMULATION
    power = tr.T * tr.V * F["sfc"]
    paper = np.trapezoid(np.log(np.maximum(power / (4.5 * F["eta"]), F["log_floor"])), tr.t)
    fuel = np.trapezoid(power / F["eta"], tr.t)
    return paper, fuel


@pytest.mark.parametrize("exp", [1, 2, 3])
def test_objectives_are_trapezoids_of_the_integrands(exp):
    designs = random_designs(900 + exp, 10)
    m_paper, m_fuel = model(exp, objective="paper"), model(exp, objective="fuel")
    paper, fuel = m_paper.evaluate(designs).objective, m_fuel.evaluate(designs).objective
    floor_hit = False
    for x, p, f in zip(designs, paper, fuel):
        tr = m_paper.trajectory(x)
        ref_p, ref_f = _trapezoid_objectives(tr)
        np.testing.assert_allclose(p, ref_p, rtol=1e-12)
        np.testing.assert_allclose(f, ref_f, rtol=1e-12)
        floor_hit |= bool(np.any(tr.T <= 0))
    assert floor_hit  # the ln floor is exercised by some of these designs


@pytest.mark.parametrize("exp", [1, 3])
def test_log_domain_emulates_matlab_log(exp):
    """Eq. 2 with MATLAB's log: ``nan`` fails (NaN) wherever some T V < 0 (-inf at 0),
    ``real`` takes the real part of the complex log, ln|T V ...|, checked against numpy's
    complex log; where every T V > 0 both equal the clamped ln (the floor is inactive)."""
    # Random designs (T < 0 somewhere on most) and the fuel optimum (T > 0 everywhere).
    fuel_optimum = packaged_optima().get(problem(exp, objective="fuel")).design
    designs = np.vstack([random_designs(950 + exp, 12), fuel_optimum])
    m_nan, m_real = model(exp, log_domain="nan"), model(exp, log_domain="real")
    m_floor = model(exp)
    nan, real = m_nan.evaluate(designs).objective, m_real.evaluate(designs).objective
    floor = m_floor.evaluate(designs).objective
    F = FORMULATION
    seen_negative = seen_positive = False
    for x, fn, fr, ff in zip(designs, nan, real, floor):
        tr = m_floor.trajectory(x)
        p = tr.T * tr.V * F["sfc"] / (4.5 * F["eta"])
        ref_real = np.trapezoid(np.log(p.astype(complex)).real, tr.t)
        np.testing.assert_allclose(fr, ref_real, rtol=1e-12)
        if np.any(p < 0):
            seen_negative = True
            assert np.isnan(fn)
        else:
            seen_positive = True
            np.testing.assert_allclose(fn, np.trapezoid(np.log(p), tr.t), rtol=1e-12)
            if p.min() >= 1e-9:  # the floor inactive: the clamped ln is the same
                np.testing.assert_allclose(fn, ff, rtol=1e-12)
    assert seen_negative and seen_positive
    # Gradients: NaN where the objective is not finite, else ln's derivative (central
    # differences through the model itself, as the gradient tests do).
    ev = m_nan.evaluate(designs, grad=True)
    bad = ~np.isfinite(ev.objective)
    assert np.all(np.isnan(ev.d_objective[bad]).any(axis=1))
    ok = np.flatnonzero(np.isfinite(ev.objective))
    for i in ok[:2]:
        np.testing.assert_allclose(ev.d_objective[i], m_floor.evaluate(designs[i], grad=True).d_objective[0],
                                   rtol=1e-10)


#: A paper-hybrid design of the committed ablation-fidelity store (Exp 1, start 2, Eq. 2
#: with log_domain = nan): one node has 0 < T V SFC / (4.5 eta) < 1e-9, where the nan mode
#: used to clamp at the 1e-9 floor (an independent re-evaluation found 62 such runs).
TINY_POWER_DESIGN = [4.083551795018215, 2.0768415973358003, -6.727044122294899,
                     -7.607739407234584, 4.18431311422553, -4.1159441778452575,
                     29.340827162538925]


def test_log_domain_nan_is_matlabs_log_below_the_floor_too():
    """``nan`` takes ln p for every p > 0, however small (MATLAB's log), checked against
    numpy's log integrated by the trapezoid rule; the floor mode differs there."""
    x = np.array(TINY_POWER_DESIGN)
    m_nan, m_floor = model(1, log_domain="nan"), model(1)
    tr = m_floor.trajectory(x)
    p = tr.T * tr.V * FORMULATION["sfc"] / (4.5 * FORMULATION["eta"])
    assert np.all(p > 0) and np.any(p < 1e-9)  # the case at issue, not a vacuous one
    f = m_nan.evaluate(x).objective[0]
    np.testing.assert_allclose(f, np.trapezoid(np.log(p), tr.t), rtol=1e-12)
    assert m_floor.evaluate(x).objective[0] > f + 1e-3  # ln(1e-9) > ln p at that node
    d = m_nan.evaluate(x, grad=True).d_objective[0]
    assert np.all(np.isfinite(d))


@pytest.mark.parametrize("n_nodes", [8, 50])
def test_objectives_at_other_node_counts(n_nodes):
    m_paper = model(3, n_nodes=n_nodes, objective="paper")
    m_fuel = model(3, n_nodes=n_nodes, objective="fuel")
    for x in random_designs(n_nodes, 4):
        tr = m_paper.trajectory(x)
        assert tr.t.size == n_nodes
        ref_p, ref_f = _trapezoid_objectives(tr)
        np.testing.assert_allclose(m_paper.evaluate(x).objective[0], ref_p, rtol=1e-12)
        np.testing.assert_allclose(m_fuel.evaluate(x).objective[0], ref_f, rtol=1e-12)


# ------------------------------------------------------------------ constraints
def numpy_node_constraints(tr, exp):
    """Per-node constraints (N, 10 + K), formulation order, from the node fields."""
    F = FORMULATION
    V = np.sqrt(tr.vx**2 + tr.vy**2 + tr.vz**2)
    s = -tr.vz / V
    cols = [F["z_min"] - tr.z, tr.z - F["z_max"], -tr.T, tr.T - F["T_max"],
            F["v_stall"] - tr.V, tr.V - F["V_max"], F["M_min"] - tr.M, tr.M - F["M_max"],
            -F["s_max"] - s, s - F["s_max"]]
    r = np.stack([tr.x, tr.y, tr.z], axis=1)
    for centre, radius in SPHERES[exp]:
        cols.append(radius + F["sphere_margin"] - np.linalg.norm(r - np.array(centre), axis=1))
    return np.stack(cols, axis=1)


def test_problem_limits_are_the_formulation():
    p = model(3).problem
    F = FORMULATION
    lim, ac = p.limits, p.aircraft
    assert (lim.z_min, lim.z_max, lim.thrust_min, lim.thrust_max, lim.speed_max,
            lim.load_min, lim.load_max, lim.pitch_sin_max, lim.sphere_margin) == (
        F["z_min"], F["z_max"], 0.0, F["T_max"], F["V_max"], F["M_min"], F["M_max"],
        F["s_max"], F["sphere_margin"])
    assert ac.v_stall == F["v_stall"] and p.model.feasibility_tol == F["feasibility_tol"]
    np.testing.assert_array_equal(p.bounds.lower, F["lower"])
    np.testing.assert_array_equal(p.bounds.upper, F["upper"])


@pytest.mark.parametrize("aggregation", AGGREGATIONS)
@pytest.mark.parametrize("exp", [1, 2, 3])
def test_constraints_recomputed_from_node_fields(exp, aggregation):
    m = model(exp, aggregation=aggregation)
    n = m.n_nodes
    designs = np.vstack([random_designs(300 + exp, 8),
                         [2.14, 4.116, -4.063, -4.627, -2.81, 5.667, 11.591]])
    ev = m.evaluate(designs)
    for b, x in enumerate(designs):
        tr = m.trajectory(x)
        c = numpy_node_constraints(tr, exp)
        assert c.shape == tr.node_constraints.shape == (n, 10 + len(SPHERES[exp]))
        scale = max(np.abs(c).max(), 1.0)
        np.testing.assert_allclose(tr.node_constraints, c, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(ev.c_max[b], c.max(axis=0), rtol=0, atol=1e-12 * scale)
        if aggregation == "max":
            np.testing.assert_array_equal(ev.constraints[b], ev.c_max[b])
        elif aggregation == "nodes":  # entry j N + n is constraint j at node n
            np.testing.assert_array_equal(ev.constraints[b], tr.node_constraints.T.ravel())
        elif aggregation == "segments":  # entry j G + g: max of constraint j over group g
            groups = np.array_split(np.arange(n), m.problem.model.segments)
            seg = np.stack([c[idx].max(axis=0) for idx in groups], axis=1)  # (J, G)
            np.testing.assert_allclose(ev.constraints[b], seg.ravel(), rtol=0, atol=1e-12 * scale)
        else:
            rho = m.problem.model.ks_rho
            cm = c.max(axis=0)
            ks = cm + np.log(np.exp(rho * (c - cm)).sum(axis=0)) / rho
            np.testing.assert_allclose(ev.constraints[b], ks, rtol=0, atol=1e-12 * scale)
            assert np.all(ev.constraints[b] >= ev.c_max[b])
            assert np.all(ev.constraints[b] <= ev.c_max[b] + math.log(n) / rho + 1e-12 * scale)


def test_constraint_names_order():
    for exp in (1, 2, 3):
        m = model(exp)
        k = len(SPHERES[exp])
        assert m.constraint_names == NAMES + tuple(f"sphere_{i + 1}" for i in range(k))
        assert m.n_constraints == 10 + k
        assert m.program_constraint_names == m.constraint_names
        assert model(exp, aggregation="ks").program_constraint_names == m.constraint_names
    m = model(3, aggregation="nodes", n_nodes=8)
    names = m.program_constraint_names
    assert len(names) == 13 * 8
    assert names[:9] == tuple(f"z_min@{i}" for i in range(8)) + ("z_max@0",)
    assert names[-1] == "sphere_3@7"
    x = random_designs(1, 1)[0]
    ev, tr = m.evaluate(x), m.trajectory(x)
    for idx, name in enumerate(names):
        cname, node = name.split("@")
        assert ev.constraints[0, idx] == tr.node_constraints[int(node), m.constraint_names.index(cname)]


# ------------------------------------------------------------------ judgement
def test_penalty_is_sum_of_squared_violations():
    m = model(3)
    c = np.array([[-1.0, 0.0, 0.5, 2.0], [-3.0, -1e-9, 0.0, -2.0], [1e-3, 1.0, -1.0, 3.0]])
    np.testing.assert_allclose(m.penalty(c), [4.25, 0.0, 1e-6 + 1.0 + 9.0], rtol=1e-15)
    assert m.penalty(c[0]) == pytest.approx(4.25, rel=1e-15)
    assert m.penalty(c[1]) == 0.0
    ev = m.evaluate(random_designs(12, 20))
    ref = np.array([sum(max(0.0, v) ** 2 for v in row) for row in ev.c_max])
    np.testing.assert_allclose(m.penalty(ev.c_max), ref, rtol=1e-14)
    assert np.all((m.penalty(ev.c_max) == 0) == (ev.c_max.max(axis=1) <= 0))


def test_feasible_respects_tolerance_and_bounds():
    m = model(3)
    tol = FORMULATION["feasibility_tol"]
    inside = np.array([0.0] * 6 + [20.0])
    c = np.full(13, -1.0)
    for value, ok in [(-1.0, True), (0.0, True), (tol, True), (np.nextafter(tol, 1.0), False),
                      (2 * tol, False)]:
        cc = c.copy()
        cc[5] = value
        assert bool(m.feasible(inside, cc)[0]) is ok, value
    # Bounds: on the bound is inside, just past it is not, whatever the constraints say.
    lo, up = FORMULATION["lower"], FORMULATION["upper"]
    assert m.feasible(lo, c)[0] and m.feasible(up, c)[0]
    for j in range(7):
        for edge, direction in ((lo, -1.0), (up, 1.0)):
            x = inside.copy()
            x[j] = np.nextafter(edge[j], edge[j] + direction)
            assert not m.feasible(x, c)[0], (DESIGN_NAMES[j], x[j])
    # Batches: row-wise, and on real evaluations.
    X = np.vstack([inside, inside, np.r_[inside[:6], 61.0]])
    C = np.vstack([c, np.r_[c[:-1], 0.01], c])
    np.testing.assert_array_equal(m.feasible(X, C), [True, False, False])
    designs = random_designs(3, 300)
    ev = m.evaluate(designs)
    np.testing.assert_array_equal(m.feasible(designs, ev.c_max), ev.c_max.max(axis=1) <= tol)


@pytest.mark.parametrize("j", range(7))
def test_check_design_names_out_of_bounds_component(j):
    m = model(3)
    x = np.array([0.0] * 6 + [20.0])
    assert np.array_equal(m.check_design(x), x)
    for bad in (FORMULATION["upper"][j] + 1e-9, FORMULATION["lower"][j] - 1e-9,
                np.nan, np.inf, -np.inf):
        y = x.copy()
        y[j] = bad
        with pytest.raises(DesignError, match=rf"\b{DESIGN_NAMES[j]}\b"):
            m.check_design(y)
    # batch: the offending row's component is named
    X = np.tile(x, (4, 1))
    X[2, j] = np.nan
    with pytest.raises(DesignError, match=rf"\b{DESIGN_NAMES[j]}\b"):
        m.check_design(X, batch=True)


def test_check_design_shapes():
    m = model(3)
    x = np.array([0.0] * 6 + [20.0])
    assert issubclass(DesignError, ValueError)
    for bad in (x[:6], np.r_[x, 1.0], np.zeros(0), np.tile(x, (2, 1)), x.reshape(1, 7, 1)):
        with pytest.raises(DesignError, match=r"7 values.*a_x0.*t_f"):
            m.check_design(bad)
    X = np.tile(x, (3, 1))
    assert m.check_design(X, batch=True).shape == (3, 7)
    with pytest.raises(DesignError, match=r"7 values"):
        m.check_design(np.zeros((3, 6)), batch=True)
    # bounds are inclusive
    m.check_design(FORMULATION["lower"])
    m.check_design(FORMULATION["upper"])


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_the_fused_max_is_numpys_max_and_argmax_of_the_node_table(objective):
    """The kernel keeps C_j = max_n c_jn and its tangent at the first node attaining it
    (a NaN wins from its node on) without the table: oracle, numpy's max and argmax of
    the full (B, N, J) table and its tangents."""
    m = model(objective=objective)
    X = np.ascontiguousarray(random_designs(8, 40))
    X[3] = np.nan  # every node NaN
    c, dc, *_ = m._node_pass(X, True, False)
    got = m.evaluate(X, grad=True)
    np.testing.assert_array_equal(got.c_max, c.max(axis=1))
    arg = c.argmax(axis=1)
    np.testing.assert_array_equal(
        got.d_constraints, np.take_along_axis(dc, arg[:, None, :, None], axis=1)[:, 0])
    np.testing.assert_array_equal(m.evaluate(X).c_max, got.c_max)  # the same without gradients
