"""The compiled SQP (runners/backends/sqp_core.py) against independent oracles.

(a) Textbook problems with known optima (Hock and Schittkowski 21, 35, 71; Rosenbrock on a
bound; a fixed variable), a convex QP whose optimum is solved in closed form on the active
set that trust-constr finds, random smooth problems against scipy's SLSQP; the QP solver
alone against the same closed form; the exit codes. (b) The realtime polish's problem on
Exp 1-3 (fuel and Eq. 2) from the starts the planner's polish gets from the study's LHS
starts, against SLSQP (slsqp_core, as the planner drives it): the same optimum to 1e-8
relative where both converge, their KKT residuals printed (``pytest -s``).
"""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy.optimize import nnls

from idto_study.formulations.kernel import PROGRAM_SIGNATURE, compiled_program
from idto_study.formulations.model import model_for
from idto_study.formulations.program import build_program
from idto_study.runners.backends import realtime, sqp_core
from idto_study.runners.backends.preset import fold_model_options
from idto_study.runners.backends.solve import solve_preset
from idto_study.runners.backends.sqp_kernel import solve_qp
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study

NONE = np.zeros(1)


@njit(PROGRAM_SIGNATURE, cache=True)
def hs21(x, data, work, g, c, A):
    g[0], g[1] = 0.02 * x[0], 2.0 * x[1]
    c[0] = 10.0 * x[0] - x[1] - 10.0
    A[0, 0], A[0, 1] = 10.0, -1.0
    return 0.01 * x[0] ** 2 + x[1] ** 2 - 100.0


@njit(PROGRAM_SIGNATURE, cache=True)
def hs35(x, data, work, g, c, A):
    x1, x2, x3 = x[0], x[1], x[2]
    g[0] = -8.0 + 4.0 * x1 + 2.0 * x2 + 2.0 * x3
    g[1] = -6.0 + 4.0 * x2 + 2.0 * x1
    g[2] = -4.0 + 2.0 * x3 + 2.0 * x1
    c[0] = 3.0 - x1 - x2 - 2.0 * x3
    A[0, 0], A[0, 1], A[0, 2] = -1.0, -1.0, -2.0
    return (9.0 - 8.0 * x1 - 6.0 * x2 - 4.0 * x3 + 2.0 * x1 ** 2 + 2.0 * x2 ** 2 + x3 ** 2
            + 2.0 * x1 * x2 + 2.0 * x1 * x3)


@njit(PROGRAM_SIGNATURE, cache=True)
def hs71(x, data, work, g, c, A):
    """HS 71 with its equality sum x_i^2 = 40 as two inequalities."""
    x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
    s = x1 + x2 + x3
    g[0], g[1], g[2], g[3] = x4 * s + x1 * x4, x1 * x4, x1 * x4 + 1.0, x1 * s
    c[0] = x1 * x2 * x3 * x4 - 25.0
    A[0, 0], A[0, 1], A[0, 2], A[0, 3] = x2 * x3 * x4, x1 * x3 * x4, x1 * x2 * x4, x1 * x2 * x3
    q = x1 * x1 + x2 * x2 + x3 * x3 + x4 * x4
    c[1], c[2] = q - 40.0, 40.0 - q
    for i in range(4):
        A[1, i], A[2, i] = 2.0 * x[i], -2.0 * x[i]
    return x1 * x4 * s + x3


@njit(PROGRAM_SIGNATURE, cache=True)
def rosenbrock(x, data, work, g, c, A):
    g[0] = -2.0 * (1.0 - x[0]) - 400.0 * x[0] * (x[1] - x[0] ** 2)
    g[1] = 200.0 * (x[1] - x[0] ** 2)
    return (1.0 - x[0]) ** 2 + 100.0 * (x[1] - x[0] ** 2) ** 2


@njit(PROGRAM_SIGNATURE, cache=True)
def dense(x, data, work, g, c, A):
    """0.5 x'Qx + p'x + w sum sin(x) s.t. b - E x - v x'x >= 0; data = [n, m, w, v, Q, p, E, b]."""
    n, m, w, v = int(data[0]), int(data[1]), data[2], data[3]
    Q = data[4:4 + n * n].reshape((n, n))
    p = data[4 + n * n:4 + n * n + n]
    E = data[4 + n * n + n:4 + n * n + n + m * n].reshape((m, n))
    b = data[4 + n * n + n + m * n:4 + n * n + n + m * n + m]
    f, xx = 0.0, 0.0
    for i in range(n):
        qi = 0.0
        for k in range(n):
            qi += Q[i, k] * x[k]
        g[i] = qi + p[i] + w * np.cos(x[i])
        f += 0.5 * x[i] * qi + p[i] * x[i] + w * np.sin(x[i])
        xx += x[i] * x[i]
    for j in range(m):
        c[j] = b[j] - v * xx
        for i in range(n):
            c[j] -= E[j, i] * x[i]
            A[j, i] = -E[j, i] - 2.0 * v * x[i]
    return f


@njit(PROGRAM_SIGNATURE, cache=True)
def not_finite(x, data, work, g, c, A):
    g[0] = 1.0
    c[0], A[0, 0] = 1.0, 0.0
    return np.nan


def _dense_data(Q, p, E, b, w=0.0, v=0.0):
    return np.concatenate([[Q.shape[0], E.shape[0], w, v], Q.ravel(), p, E.ravel(), b])


def _kkt_qp(Q, p, E, b, lo, hi, x):
    """The exact optimum of min 0.5 x'Qx + p'x, E x <= b, lo <= x <= hi on the active set
    at ``x`` (trust-constr's): the KKT linear system, and a check that it is optimal."""
    n = len(p)
    rows = [E[j] for j in range(len(b)) if E[j] @ x >= b[j] - 1e-6]
    rhs = [b[j] for j in range(len(b)) if E[j] @ x >= b[j] - 1e-6]
    for i in range(n):
        if x[i] <= lo[i] + 1e-6:
            rows.append(-np.eye(n)[i])
            rhs.append(-lo[i])
        elif x[i] >= hi[i] - 1e-6:
            rows.append(np.eye(n)[i])
            rhs.append(hi[i])
    N = np.array(rows).reshape(-1, n)
    k = len(N)
    K = np.block([[Q, N.T], [N, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.concatenate([-p, rhs]))
    xs, lam = sol[:n], sol[n:]
    assert np.all(lam >= -1e-10) and np.all(E @ xs <= b + 1e-10)  # optimal, not a guess
    assert np.all(xs >= lo - 1e-10) and np.all(xs <= hi + 1e-10)
    return xs


def _solve(fun, x0, lo, hi, m, data=NONE, **kw):
    kw = {"ftol": 1e-12, "maxiter": 200, "feasibility_tol": 1e-9, **kw}
    return sqp_core.sqp(fun, data, NONE, np.array(x0, float), np.array(lo, float),
                        np.array(hi, float), m, **kw)


@pytest.mark.parametrize("name, fun, x0, lo, hi, m, x_star, f_star", [
    ("HS21", hs21, [-1.0, -1.0], [2.0, -50.0], [50.0, 50.0], 1, [2.0, 0.0], -99.96),
    ("HS35", hs35, [0.5] * 3, [0.0] * 3, [3.0] * 3, 1, [4 / 3, 7 / 9, 4 / 9], 1 / 9),
    ("HS71", hs71, [1.0, 5.0, 5.0, 1.0], [1.0] * 4, [5.0] * 4, 3,
     [1.0, 4.7429994, 3.8211503, 1.3794082], 17.0140173),
    ("Rosenbrock, x1 <= 0.5", rosenbrock, [-1.2, 1.0], [-2.0, -2.0], [0.5, 2.0], 0,
     [0.5, 0.25], 0.25),
    ("HS35, x3 fixed at its optimum", hs35, [0.5] * 3, [0.0, 0.0, 4 / 9], [3.0, 3.0, 4 / 9],
     1, [4 / 3, 7 / 9, 4 / 9], 1 / 9),
])
def test_textbook_problems_reach_their_known_optima(name, fun, x0, lo, hi, m, x_star, f_star):
    r = _solve(fun, x0, lo, hi, m)
    print(f"{name}: status {r.status}, {r.nit} iterations, {r.nfev} evaluations, f {r.f!r}, "
          f"KKT stationarity {r.kkt_stationarity:.1e}, violation {r.violation:.1e}")
    assert r.status == sqp_core.CONVERGED
    # the printed optima have 8 digits; ftol = 1e-12 stops within ~sqrt(ftol) in x
    assert r.f == pytest.approx(f_star, rel=1e-8, abs=1e-11)
    np.testing.assert_allclose(r.x, x_star, rtol=1e-5, atol=1e-5)
    assert r.violation <= 1e-9 and r.best_feasible
    assert np.all(r.x >= lo) and np.all(r.x <= hi)
    if name.startswith("HS35, x3"):
        assert r.x[2] == 4 / 9  # a fixed variable never moves


def _random_qp(rng):
    n, m = 7, 8
    M = rng.normal(size=(n, n))
    Q = M @ M.T + 0.5 * np.eye(n)
    p = 3.0 * rng.normal(size=n)
    E, b = rng.normal(size=(m, n)), rng.random(m)
    lo, hi = -rng.random(n) - 0.5, rng.random(n) + 0.5
    return Q, p, E, b, lo, hi


def test_a_convex_qp_to_its_closed_form_optimum():
    """The SQP (its BFGS model learns Q) and, in one shot, the QP solver alone."""
    from scipy.optimize import Bounds, LinearConstraint, minimize
    rng = np.random.default_rng(4)
    for _ in range(5):
        Q, p, E, b, lo, hi = _random_qp(rng)
        tc = minimize(lambda x, Q=Q, p=p: 0.5 * x @ Q @ x + p @ x, np.zeros(7),
                      jac=lambda x, Q=Q, p=p: Q @ x + p, hess=lambda x, Q=Q: Q,
                      method="trust-constr", bounds=Bounds(lo, hi),
                      constraints=[LinearConstraint(E, -np.inf, b)],
                      options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
        x_star = _kkt_qp(Q, p, E, b, lo, hi, tc.x)
        f_star = 0.5 * x_star @ Q @ x_star + p @ x_star
        r = _solve(dense, np.zeros(7), lo, hi, len(b), _dense_data(Q, p, E, b))
        assert r.status == sqp_core.CONVERGED
        assert r.f == pytest.approx(f_star, rel=1e-9, abs=1e-12)
        # the QP solver: min 0.5 x'Qx + p'x, C x >= d with the bounds as rows, G = L L'
        C = np.vstack([-E, np.eye(7), -np.eye(7)])
        d = np.concatenate([-b, lo, -hi])
        x, u = np.empty(7), np.empty(len(d))
        assert solve_qp(np.linalg.cholesky(Q), p, C, d, x, u) == 0
        np.testing.assert_allclose(x, x_star, rtol=0, atol=1e-10)
        assert np.all(u >= 0) and np.abs(u * (C @ x - d)).max() < 1e-10
        np.testing.assert_allclose(Q @ x + p, C.T @ u, atol=1e-9)  # stationarity


def test_random_smooth_problems_reach_slsqps_optimum():
    """Oracle: scipy's SLSQP (``minimize``) on the random smooth problems that
    tests/test_realtime.py drives slsqp_core with: where both converge, one optimum."""
    from scipy.optimize import Bounds, minimize
    rng = np.random.default_rng(0)
    both = 0
    for _ in range(30):
        n, m = 7, int(rng.integers(1, 15))
        E, b = rng.normal(size=(m, n)), rng.random(m) + 0.1
        M = rng.normal(size=(n, n))
        Q, p = M @ M.T + np.eye(n), rng.normal(size=n)
        lo, hi = -3 * rng.random(n), 3 * rng.random(n)
        x0 = rng.uniform(lo, hi)
        def fun(x, Q=Q, p=p):
            return 0.5 * x @ Q @ x + p @ x + np.sin(x).sum(), Q @ x + p + np.cos(x)

        def con(x, E=E, b=b):
            return b - E @ x - 0.1 * x @ x

        def jac(x, E=E):
            return -E - 0.2 * x[None, :]

        ref = minimize(fun, x0, jac=True, method="SLSQP", bounds=Bounds(lo, hi),
                       constraints=[{"type": "ineq", "fun": con, "jac": jac}],
                       options={"ftol": 1e-12, "maxiter": 200})
        r = _solve(dense, x0, lo, hi, m, _dense_data(Q, p, E, b, w=1.0, v=0.1), fscale=1.0)
        if ref.status == 0 and r.status == sqp_core.CONVERGED:
            both += 1
            assert r.f == pytest.approx(ref.fun, rel=1e-8, abs=1e-10)
    assert both >= 25


def test_the_exit_codes():
    # x1 >= 2 (bound) against 10 x1 - x2 >= 10 is easy; x1 <= 0.5 makes it inconsistent
    r = _solve(hs21, [0.2, 0.0], [0.0, -1.0], [0.5, 1.0], 1)
    assert r.status != sqp_core.CONVERGED and not r.best_feasible
    assert r.best_violation > 0 and np.isfinite(r.best_f)
    r = _solve(not_finite, [0.0], [-1.0], [1.0], 1)
    assert (r.status, r.nfev, r.message) == (sqp_core.NON_FINITE, 1, sqp_core.STATUS[4])
    r = _solve(hs71, [1.0, 5.0, 5.0, 1.0], [1.0] * 4, [5.0] * 4, 3, max_evals=4)
    assert r.status == sqp_core.EVALUATION_LIMIT and r.nfev == 4
    r = _solve(hs71, [1.0, 5.0, 5.0, 1.0], [1.0] * 4, [5.0] * 4, 3, maxiter=2)
    assert r.status == sqp_core.ITERATION_LIMIT and r.nit == 2
    with pytest.raises(ValueError, match="finite"):
        _solve(hs21, [0.0, 0.0], [0.0, -np.inf], [1.0, 1.0], 1)


# ------------------------------------------------------------ the realtime polish's problem
def _polish_starts(study, exp: str, k: int):
    """The folded problem and the designs the realtime polish starts from, one per LHS
    start (the first ``k``, seeded as the study seeds them), on the realtime-slsqp
    preset (scipy's SLSQP, which the spy sees; the realtime preset's stages)."""
    prob, preset = study.problem(exp), study.presets["realtime-slsqp"]
    got, orig = [], realtime.polish

    def spy(pp, x, *args, model=None, **kw):
        if model is None:  # the full model's polish, not the middle stage
            got.append(np.array(x, float))
        return orig(pp, x, *args, model=model, **kw)

    realtime.polish = spy
    try:
        for i, x0 in enumerate(study.lhs_starts()[:k]):
            solve_preset(prob, preset, x0=x0, seed=solver_seed(study.lhs_seed, exp, i))
    finally:
        realtime.polish = orig
    return fold_model_options(prob, preset)[0], got


@pytest.fixture(scope="module", params=["paper-fuel", "paper"])
def polish_problems(request):
    study = load_study(request.param)
    return request.param, [(exp, *_polish_starts(study, exp, 4)) for exp in ("exp1", "exp2", "exp3")]


def kkt_residual(model, x, scale, active=1e-6):
    """The largest entry of grad F / scale - N lambda, lambda >= 0 by NNLS over the normals
    N of the constraints and bounds active at ``x`` (within ``active``), and the largest
    violation: a residual of neither solver's own multipliers. A max-aggregated C_j is a
    kink where its argmax node changes; its one-node gradient leaves ~1e-5 there."""
    e = model.evaluate(np.asarray(x, float), grad=True)
    g, c, A = e.d_objective[0] / scale, -e.constraints[0], -e.d_constraints[0]
    n, width = len(x), model.upper - model.lower
    rows = [A[j] for j in range(len(c)) if c[j] <= active * (1 + abs(c[j]))]
    rows += [np.eye(n)[i] for i in range(n) if x[i] - model.lower[i] <= active * width[i]]
    rows += [-np.eye(n)[i] for i in range(n) if model.upper[i] - x[i] <= active * width[i]]
    r = g - (np.array(rows).T @ nnls(np.array(rows).T, g)[0] if rows else 0.0)
    return float(np.abs(r).max()), float(max(-c.min(), 0.0))


def _compare(polish_problems, ftol: float, maxiter: int) -> list[tuple]:
    name, problems = polish_problems
    out = []
    for exp, prob, starts in problems:
        model = model_for(prob)
        for x in starts:
            scale = abs(float(model.evaluate(x).objective[0]))
            a = realtime.polish(build_program(model), x, ftol, maxiter)
            b = sqp_core.polish(model, x, ftol, maxiter, trace=8)
            fa, fb = (float(model.evaluate(z).objective[0]) for z in (a.x, b.x))
            ka, kb = kkt_residual(model, a.x, scale), kkt_residual(model, b.x, scale)
            rel = abs(fa - fb) / abs(fa)
            print(f"{name} {exp} ftol {ftol:g}: SLSQP {a.status} in {a.nit} F {fa:.12g} KKT "
                  f"{ka[0]:.1e} viol {ka[1]:.1e} | SQP {b.status} in {b.nit} F {fb:.12g} KKT "
                  f"{kb[0]:.1e} viol {kb[1]:.1e} | rel {rel:.1e}")
            out.append((a.status == 0 and b.status == sqp_core.CONVERGED, rel, x, b))
    return out


def test_the_polish_reaches_slsqps_optimum(polish_problems):
    """ftol 1e-10: where both converge, one optimum to 1e-8. On the fuel objective both
    converge from every start; on Eq. 2 neither does from most (its landscape is
    ill-conditioned: both end at the iteration limit or SLSQP's mode 8), and there the
    check is that their first iterates are SLSQP's, to 1e-8."""
    name, problems = polish_problems
    rows = _compare(polish_problems, 1e-10, 200)
    both = [rel for ok, rel, *_ in rows if ok]
    print(f"{name}: both converged on {len(both)} of {len(rows)} starts, largest relative "
          f"difference {max(both, default=0.0):.1e}")
    assert all(rel <= 1e-8 for rel in both)
    if name == "paper-fuel":
        assert len(both) >= 10
    problem_of = {id(x): prob for _, prob, starts in problems for x in starts}
    worst = 0.0
    for _, _, x, b in rows:  # the same algorithm: SLSQP's first designs, to rounding
        pp = build_program(model_for(problem_of[id(x)]))
        seen, at = [], pp.evaluator.at

        def spy(z, grad=False, seen=seen, at=at):
            z = np.asarray(z, float).ravel()
            if not seen or not np.array_equal(seen[-1], z):
                seen.append(z.copy())
            return at(z, grad=grad)

        pp.evaluator.at = spy
        realtime.polish(pp, x, 1e-10, 200)
        k = min(5, len(seen), len(b.trace))
        dev = np.abs(b.trace[:k] - np.array(seen[:k])) / (1e-2 + np.abs(np.array(seen[:k])))
        worst = max(worst, float(dev.max()))
        assert dev.max() <= 1e-8
    print(f"{name}: the first designs evaluated, largest relative difference {worst:.1e}")


def test_the_polish_at_the_presets_settings(polish_problems):
    """The realtime preset's ftol 1e-6 and 60 iterations: where both converge, within
    ftol of one optimum (in practice they take the same iterates to ~1e-12)."""
    rows = _compare(polish_problems, 1e-6, 60)
    assert all(rel <= 1e-6 for ok, rel, *_ in rows if ok)


def test_the_compiled_program_is_the_evaluators():
    """Objective, -C_j and their derivatives as the program's evaluator gives the polish,
    padded or not, on the design or the unit box, fuel and Eq. 2, to rounding."""
    rng = np.random.default_rng(1)
    fn = compiled_program()
    for study in ("paper-fuel", "paper"):
        base = load_study(study).problem("exp3")
        for padding in ("spacing", "none"):
            model = model_for(base.with_model(padding=padding))
            lo, width = model.lower, np.where(model.upper > model.lower,
                                              model.upper - model.lower, 1.0)
            for scaling in ("none", "bounds"):
                data, work = model.program_data(scaling)
                for x in rng.uniform(model.lower, model.upper, (4, 7)):
                    e = build_program(model).evaluator.at(x, grad=True)
                    u, w = ((x - lo) / width, width) if scaling == "bounds" else (x, 1.0)
                    g, c, A = np.empty(7), np.empty(model.n_constraints), np.empty(
                        (model.n_constraints, 7))
                    f = fn(u, data, work, g, c, A)
                    for got, ref in ((f, e.objective[0]), (g, e.d_objective[0] * w),
                                     (c, -e.constraints[0]), (A, -e.d_constraints[0] * w)):
                        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    # an aggregation the compiled program does not compute: no program, no compiled polish
    ks = model_for(load_study("paper-fuel").problem("exp3").with_model(aggregation="ks"))
    assert ks.program_data() is None and sqp_core.polish(ks, ks.lower, 1e-6, 10) is None


# ------------------------------------------------------- the realtime planner, polish = "sqp"
def _with_sqp(preset):
    import dataclasses
    return dataclasses.replace(preset, settings={**preset.settings, "polish": "sqp"})


def test_the_realtime_planner_with_the_compiled_stages_plans_the_same():
    """``polish = "sqp"``: on the fuel objective, Exp 1-3, the same plan as the preset's
    SLSQP stages (to 1e-8), counted as every backend is (the start's check and the
    stages' evaluations make nFval)."""
    study = load_study("paper-fuel")
    preset = study.presets["realtime"]
    for exp in ("exp1", "exp2", "exp3"):
        prob = study.problem(exp)
        for i, x0 in enumerate(study.lhs_starts()[:3]):
            seed = solver_seed(study.lhs_seed, exp, i)
            a = solve_preset(prob, preset, x0=x0, seed=seed)
            b = solve_preset(prob, _with_sqp(preset), x0=x0, seed=seed)
            assert [s.name for s in b.stages] == ["coarse-de", "mid-slsqp", "slsqp"]
            assert b.nfval == 1 + sum(s.nfval for s in b.stages)
            assert b.stages[2].native_status.split(":")[1].strip() == "SQP"
            assert (a.status, a.success) == (b.status, b.success)
            assert b.objective == pytest.approx(a.objective, rel=1e-8)
            assert abs(a.nfval - b.nfval) <= 2  # the unit box's round trip (compiled_polish)


def test_the_compiled_stages_keep_the_solves_evaluation_budget():
    from idto_study.runners.backends.solve import solve
    study = load_study("paper-fuel")
    preset = _with_sqp(study.presets["realtime"])
    prob, x0 = fold_model_options(study.problem("exp3"), preset)[0], study.lhs_starts()[0]
    free = solve(prob, "realtime", x0=x0, seed=3, settings=preset.settings)
    de, mid = free.stages[0].nfval, free.stages[1].nfval
    cap = 1 + de + mid + 2  # the polish runs out: its start and one design more
    r = solve(prob, "realtime", x0=x0, seed=3, settings=preset.settings, max_evaluations=cap)
    assert r.status == "evaluation_limit" and r.nfval <= cap
    assert [s.name for s in r.stages] == ["coarse-de", "mid-slsqp", "slsqp"]
    assert r.x is not None and r.objective == pytest.approx(
        float(model_for(prob).evaluate(np.array(r.x)).objective[0]), rel=1e-12)
