"""The compiled loop of :mod:`runners.backends.sqp_core` (what it is and why: there).

One file for every numba function of the SQP: numba's on-disk cache checks only the file
of the function it loads, so a helper in another file could change under a stale cache.
"""
from __future__ import annotations

import functools
import math
import time

import numpy as np
from numba import njit, objmode, types

from idto_study.formulations.kernel import PROGRAM_SIGNATURE

#: Exit codes of the SQP (:data:`runners.backends.sqp_core.STATUS` words them).
CONVERGED, ITERATION_LIMIT, LINE_SEARCH_FAILED, QP_INFEASIBLE, NON_FINITE, \
    EVALUATION_LIMIT, QP_FAILED, TIME_LIMIT = range(8)
#: Slots of ``info`` (:func:`runners.backends.sqp_core.sqp` reads them into :class:`SqpResult`).
INFO = ("f", "nit", "nfev", "ngev", "best_f", "best_violation", "best_feasible",
        "kkt_stationarity", "kkt_complementarity", "violation", "fscale", "resets")
_RELAX_WEIGHT = 100.0  # SLSQP's weight of the relaxation variable (hun)
_QP_INFEASIBLE, _QP_NOT_PD, _QP_CYCLING = 1, 2, 3


@njit(cache=True)
def _cholesky(G, L):
    """Lower ``L`` with L L' = G; False when G is not (numerically) positive definite."""
    n = G.shape[0]
    for j in range(n):
        s = G[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 1e-14 * max(1.0, abs(G[j, j])):
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = G[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def _rotate(J, R, i, k, a, b, r_from, r_to):
    """The Givens rotation taking (a, b) to (h, 0), applied to columns i, k of ``J`` and
    to rows i, k of ``R`` over columns r_from..r_to - 1; returns h."""
    h = math.hypot(a, b)
    cg, sg = a / h, b / h
    for row in range(J.shape[0]):
        t1, t2 = J[row, i], J[row, k]
        J[row, i] = cg * t1 + sg * t2
        J[row, k] = -sg * t1 + cg * t2
    for col in range(r_from, r_to):
        t1, t2 = R[i, col], R[k, col]
        R[i, col] = cg * t1 + sg * t2
        R[k, col] = -sg * t1 + cg * t2
    return h


@njit(cache=True)
def solve_qp(L, a, C, b, x, u):
    """Minimise 0.5 x'Gx + a'x subject to C x >= b (Goldfarb and Idnani 1983), G = L L'.

    The dual method: from the unconstrained minimum, add the most violated constraint
    (scaled by its row norm), stepping in the primal and the dual until it is active,
    dropping an active one whose multiplier would turn negative. J = L^-T with its
    first q columns spanning the active normals (J'N = [R; 0], R upper triangular).
    Writes ``x`` and the multipliers ``u`` (>= 0; 0 off the active set). Returns 0, or
    1 (infeasible), 2 (L singular), 3 (iteration cap: cycling).
    """
    n, mc = L.shape[0], C.shape[0]
    big = 0.0
    for i in range(n):
        big = max(big, abs(L[i, i]))
    for i in range(n):
        if not abs(L[i, i]) > 1e-10 * big:
            return _QP_NOT_PD
    J = np.zeros((n, n))
    for col in range(n):  # L' J = I by back substitution
        for i in range(n - 1, -1, -1):
            s = 1.0 if i == col else 0.0
            for k in range(i + 1, n):
                s -= L[k, i] * J[k, col]
            J[i, col] = s / L[i, i]
    ja = np.zeros(n)
    for k in range(n):
        for i in range(n):
            ja[k] += J[i, k] * a[i]
    for i in range(n):
        x[i] = 0.0
        for k in range(n):
            x[i] -= J[i, k] * ja[k]
    R = np.zeros((n, n))
    act = np.zeros(n, dtype=np.int64)
    uu = np.zeros(n + 1)
    on = np.zeros(mc, dtype=np.bool_)
    norm = np.empty(mc)
    for i in range(mc):
        norm[i] = max(math.sqrt(_dot(C[i], C[i])), 1e-300)
    d, z, r = np.empty(n), np.empty(n), np.empty(n)
    q = 0
    for _ in range(50 * (n + mc) + 50):
        p, worst = -1, 0.0
        for i in range(mc):
            if not on[i]:
                v = _dot(C[i], x) - b[i]
                if v < -1e-11 * (1.0 + abs(b[i])) and v / norm[i] < worst:
                    p, worst = i, v / norm[i]
        if p < 0:
            u[:] = 0.0
            for j in range(q):
                u[act[j]] = uu[j]
            return 0
        sp = _dot(C[p], x) - b[p]
        uu[q] = 0.0
        added = False
        for _inner in range(2 * n + 2):
            for k in range(n):
                d[k] = 0.0
                for i in range(n):
                    d[k] += J[i, k] * C[p, i]
            d2, dall = 0.0, 0.0
            for k in range(n):
                dall += d[k] * d[k]
                if k >= q:
                    d2 += d[k] * d[k]
            for i in range(n):
                z[i] = 0.0
                for k in range(q, n):
                    z[i] += J[i, k] * d[k]
            for j in range(q - 1, -1, -1):  # r = R^-1 d[:q]
                s = d[j]
                for k in range(j + 1, q):
                    s -= R[j, k] * r[k]
                r[j] = s / R[j, j]
            t1, drop = math.inf, -1
            for j in range(q):
                if r[j] > 0.0 and uu[j] / r[j] < t1:
                    t1, drop = uu[j] / r[j], j
            dependent = d2 <= 1e-24 * max(dall, 1e-300)  # C_p in the span of the active
            t2 = math.inf if dependent else -sp / d2  # z . C_p = |d[q:]|^2
            if drop < 0 and dependent:
                return _QP_INFEASIBLE
            t = min(t1, t2)
            if not dependent:
                for i in range(n):
                    x[i] += t * z[i]
            for j in range(q):
                uu[j] -= t * r[j]
            uu[q] += t
            if t2 <= t1:  # full step: C_p joins the active set
                for k in range(n - 1, q, -1):
                    if d[k] != 0.0:
                        d[k - 1] = _rotate(J, R, k - 1, k, d[k - 1], d[k], 0, 0)
                        d[k] = 0.0
                for k in range(q + 1):
                    R[k, q] = d[k]
                act[q], on[p] = p, True
                q += 1
                added = True
                break
            on[act[drop]] = False  # partial step: drop the blocking constraint
            for j in range(drop, q - 1):
                act[j] = act[j + 1]
                uu[j] = uu[j + 1]
                for k in range(q):
                    R[k, j] = R[k, j + 1]
            uu[q - 1] = uu[q]
            for k in range(q):
                R[k, q - 1] = 0.0
            for j in range(drop, q - 1):  # R is Hessenberg from column drop: restore it
                if R[j + 1, j] != 0.0:
                    _rotate(J, R, j, j + 1, R[j, j], R[j + 1, j], j, q - 1)
                    R[j + 1, j] = 0.0
            q -= 1
            sp = _dot(C[p], x) - b[p]
        if not added:
            return _QP_CYCLING
    return _QP_CYCLING


@njit(cache=True)
def _direction(Lb, g, c, A, x, lo, hi, free, s, lam, nu):
    """The SQP step ``s`` of SLSQP's QP (Hessian Lb Lb'), relaxed when inconsistent;
    returns (status of :func:`solve_qp`, 1 - delta). ``lam`` (m) are the constraints'
    multipliers, ``nu`` (n) the bounds' (lower minus upper)."""
    n, m, nf = x.size, c.size, free.size
    Lf = np.zeros((nf, nf))
    if nf == n:
        Lf[:, :] = Lb
    else:  # the free block of Lb Lb', factored again
        Bf = np.zeros((nf, nf))
        for i in range(nf):
            for k in range(nf):
                for j in range(n):
                    Bf[i, k] += Lb[free[i], j] * Lb[free[k], j]
        if not _cholesky(Bf, Lf):
            return _QP_NOT_PD, 1.0
    for relax in range(2):
        nq = nf + relax
        G = np.zeros((nq, nq))  # the QP's factor
        G[:nf, :nf] = Lf
        a = np.zeros(nq)
        for i in range(nf):
            a[i] = g[free[i]]
        rows = m + 2 * nq
        C = np.zeros((rows, nq))
        bb = np.empty(rows)
        for j in range(m):
            for i in range(nf):
                C[j, i] = A[j, free[i]]
            bb[j] = -c[j]
            if relax:
                C[j, nf] = max(-c[j], 0.0)  # A d >= -c (1 - delta) where violated
        for i in range(nf):
            C[m + 2 * i, i], bb[m + 2 * i] = 1.0, lo[free[i]] - x[free[i]]
            C[m + 2 * i + 1, i], bb[m + 2 * i + 1] = -1.0, x[free[i]] - hi[free[i]]
        if relax:
            G[nf, nf] = math.sqrt(_RELAX_WEIGHT)
            C[rows - 2, nf], bb[rows - 2] = 1.0, 0.0
            C[rows - 1, nf], bb[rows - 1] = -1.0, -1.0
        y = np.empty(nq)
        u = np.empty(rows)
        status = solve_qp(G, a, C, bb, y, u)
        if status == _QP_INFEASIBLE and not relax:
            continue
        s[:] = 0.0
        nu[:] = 0.0
        for i in range(nf):
            s[free[i]] = y[i]
            nu[free[i]] = u[m + 2 * i] - u[m + 2 * i + 1]
        for j in range(m):
            lam[j] = u[j]
        return status, 1.0 - y[nf] if relax else 1.0
    return _QP_INFEASIBLE, 0.0


@njit(cache=True)
def _bfgs(Lb, dx, y):
    """Powell's damped BFGS update of B = Lb Lb' in factored form (Dennis and Schnabel,
    A9.4.2): B+ = J J' with J = Lb + (y - Lb w) w' / w'w, w = (s'y / s'Bs)^1/2 Lb's, then
    Lb+ from the QR of J'. B+ stays positive definite, which the dense update loses to
    rounding on the Eq. 2 objective (eigenvalues 1e-13 and 4e4 within 20 iterations)."""
    n = dx.size
    v = np.zeros(n)  # Lb' s
    for i in range(n):
        for k in range(i, n):
            v[i] += Lb[k, i] * dx[k]
    bs = np.zeros(n)  # B s = Lb v
    for i in range(n):
        for k in range(i + 1):
            bs[i] += Lb[i, k] * v[k]
    sbs, sy = _dot(v, v), _dot(dx, y)
    if not sbs > 0.0:
        return
    if sy < 0.2 * sbs:  # Powell's damping: s'y = 0.2 s'Bs
        theta = 0.8 * sbs / (sbs - sy)
        y = theta * y + (1.0 - theta) * bs
        sy = _dot(dx, y)
    if not sy > 0.0:
        return
    beta = math.sqrt(sy / sbs)
    ww = beta * beta * sbs
    M = np.empty((n, n))  # J'
    for i in range(n):
        r = y[i] - beta * bs[i]  # (y - Lb w)_i
        for k in range(n):
            M[k, i] = Lb[i, k] + r * beta * v[k] / ww
    for k in range(n):  # Householder QR of J' = Q R; Lb+ = R'
        norm = 0.0
        for i in range(k, n):
            norm += M[i, k] * M[i, k]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if M[k, k] >= 0.0 else norm
        h = M[k:, k].copy()
        h[0] -= alpha
        hh = _dot(h, h)
        if hh == 0.0:
            continue
        for j in range(k, n):
            t = 0.0
            for i in range(k, n):
                t += h[i - k] * M[i, j]
            t *= 2.0 / hh
            for i in range(k, n):
                M[i, j] -= t * h[i - k]
    for i in range(n):
        sign = 1.0 if M[i, i] >= 0.0 else -1.0
        for k in range(n):
            Lb[k, i] = sign * M[i, k] if k >= i else 0.0


@njit(cache=True)
def _now():
    """``time.perf_counter()`` from compiled code (object mode: about a microsecond)."""
    with objmode(t="float64"):
        t = time.perf_counter()
    return t


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def _violation(c):
    """max_j max(-c_j, 0) (NaN when a c_j is)."""
    v = 0.0
    for j in range(c.size):
        if math.isnan(c[j]):
            return math.nan
        v = max(v, -c[j])
    return v


@njit(cache=True)
def _finite(f, g, c, A):
    return math.isfinite(f) and np.all(np.isfinite(g)) and np.all(np.isfinite(c)) \
        and np.all(np.isfinite(A))


def _sqp(fun, data, work, x, lo, hi, m, ftol, maxiter, max_evals, fscale, feas_tol,
         deadline, best, lam, info, trace):
    """The SQP loop (:mod:`runners.backends.sqp_core`), compiled by :func:`compiled`;
    the first ``trace.shape[0]`` designs evaluated are written to ``trace``. With a
    finite ``deadline`` (``time.perf_counter()``) the clock is read before each
    iteration, and the loop ends with TIME_LIMIT once it has passed."""
    n = x.size
    nf = 0
    for i in range(n):
        nf += hi[i] > lo[i]
    free = np.empty(nf, dtype=np.int64)
    k = 0
    for i in range(n):
        if hi[i] > lo[i]:
            free[k] = i
            k += 1
    x[:] = np.minimum(np.maximum(x, lo), hi)
    g, c, A = np.empty(n), np.empty(m), np.empty((m, n))
    gt, ct, At, xt = np.empty(n), np.empty(m), np.empty((m, n)), np.empty(n)
    s, nu, lam_c = np.empty(n), np.empty(n), np.zeros(m)
    mu = np.zeros(m)
    Lb = np.eye(n)  # the Hessian approximation as its Cholesky factor: B = Lb Lb'
    best_f, best_v, best_ok = math.inf, math.inf, False
    f = fun(x, data, work, g, c, A)
    if trace.shape[0] > 0:
        trace[0] = x
    nfev, ngev, nit, resets = 1, 1, 0, 0
    status = -1
    scale = fscale if fscale > 0.0 else (abs(f) if abs(f) > 0.0 else 1.0)
    fs = f / scale
    v = _violation(c)
    if math.isfinite(f) and math.isfinite(v):  # the start is the first best point
        best[:] = x
        best_f, best_v, best_ok = f, v, v <= feas_tol
    if not _finite(f, g, c, A):
        status = NON_FINITE
    reset, uphill = True, math.inf  # uphill: the last non-descent h3
    timed = deadline < math.inf
    while status < 0:
        if timed and _now() >= deadline:
            status = TIME_LIMIT
            break
        if reset:
            resets += 1
            if resets > 5:  # SLSQP's relaxed test (f0 = f there): a small uphill h3, feasible
                viol = 0.0
                for j in range(m):
                    viol += max(-c[j], 0.0)
                relaxed = uphill < 10.0 * ftol and viol < 10.0 * ftol
                status = CONVERGED if relaxed else LINE_SEARCH_FAILED
                break
            Lb[:, :] = np.eye(n)
            reset = False
        nit += 1
        if nit > maxiter:
            nit = maxiter
            status = ITERATION_LIMIT
            break
        qs, h4 = _direction(Lb, g / scale, c, A, x, lo, hi, free, s, lam_c, nu)
        if qs == _QP_INFEASIBLE:
            status = QP_INFEASIBLE
            break
        if qs == _QP_NOT_PD and nit > 1:  # a singular factor after an update: reset it
            reset, uphill = True, math.inf
            continue
        if qs != 0:
            status = QP_FAILED
            break
        gd = _dot(g, s) / scale
        h1, h2, pen = abs(gd), 0.0, 0.0
        for j in range(m):
            h2 += max(-c[j], 0.0)
            mu[j] = max(abs(lam_c[j]), 0.5 * (mu[j] + abs(lam_c[j])))  # Powell's penalty
            h1 += abs(lam_c[j]) * abs(c[j])
        if h1 < ftol and h2 < ftol:
            status = CONVERGED
            break
        for j in range(m):
            pen += mu[j] * max(-c[j], 0.0)
        t0 = fs + pen
        h3 = gd - pen * h4  # the merit's directional derivative
        if h3 >= 0.0:  # not a descent direction of the merit: from the identity again
            reset, uphill = True, h3
            continue
        alpha, line = 1.0, 0
        while True:  # L1 line search
            line += 1
            h3 *= alpha
            s *= alpha
            xt[:] = np.minimum(np.maximum(x + s, lo), hi)
            if nfev >= max_evals:
                status = EVALUATION_LIMIT
                break
            ft = fun(xt, data, work, gt, ct, At)
            if nfev < trace.shape[0]:
                trace[nfev] = xt
            nfev += 1
            vt = _violation(ct)
            if math.isfinite(ft) and math.isfinite(vt):  # the best point, feasible first
                ok = vt <= feas_tol
                if (ok and (not best_ok or ft < best_f)) or (not ok and not best_ok
                                                             and vt < best_v):
                    best[:] = xt
                    best_f, best_v, best_ok = ft, vt, ok
            merit = ft / scale
            for j in range(m):
                merit += mu[j] * max(-ct[j], 0.0)
            dm = merit - t0 if math.isfinite(merit) else math.inf
            if dm <= 0.1 * h3 or line > 10:
                break
            alpha = max(h3 / (2.0 * (h3 - dm)), 0.1)
        if status >= 0:
            break
        if not _finite(ft, gt, ct, At):
            status = NON_FINITE
            break
        ngev += 1
        viol = 0.0
        for j in range(m):
            viol += max(-ct[j], 0.0)
        step = math.sqrt(_dot(s, s))
        done = (abs(ft / scale - fs) < ftol or step < ftol) and viol < ftol
        # damped BFGS on the Lagrangian's gradient difference, Powell's 0.2
        y = (gt - g) / scale
        for j in range(m):
            for i in range(n):
                y[i] -= (At[j, i] - A[j, i]) * lam_c[j]
        _bfgs(Lb, xt - x, y)
        x[:], g[:], c[:], A[:, :] = xt, gt, ct, At
        f, fs = ft, ft / scale
        if done:
            status = CONVERGED
    # multipliers and the KKT residual at the returned x, from one more QP (no evaluation)
    stat, compl = math.nan, math.nan
    if _finite(f, g, c, A):
        if _direction(Lb, g / scale, c, A, x, lo, hi, free, s, lam_c, nu)[0] == 0:
            r = g / scale - nu
            for j in range(m):
                for i in range(n):
                    r[i] -= A[j, i] * lam_c[j]
            stat = 0.0
            for i in range(nf):
                stat = max(stat, abs(r[free[i]]))
            compl = 0.0
            for j in range(m):
                compl = max(compl, abs(lam_c[j] * c[j]))
    lam[:m] = lam_c
    lam[m:] = nu
    viol = _violation(c)
    info[:] = np.array([f, float(nit), float(nfev), float(ngev), best_f, best_v,
                        1.0 if best_ok else 0.0, stat, compl, viol, scale, float(resets)])
    return status


@functools.cache
def compiled():
    """:func:`_sqp` compiled on first use (the callback typed as a first-class function)."""
    f8, vec = types.float64, types.float64[::1]
    sig = types.int64(types.FunctionType(PROGRAM_SIGNATURE), vec, vec, vec, vec, vec,
                      types.int64, f8, types.int64, types.int64, f8, f8, f8, vec, vec, vec,
                      types.float64[:, ::1])
    return njit(sig, cache=True, error_model="numpy")(_sqp)
