"""SLSQP (scipy's compiled core) without ``scipy.optimize.minimize``'s per-call set-up.

``minimize(method="SLSQP")`` spends about 1.3 ms a call on this project's 2-core machine
setting up (array-API checks, ``ScalarFunction``, bound conversion) and about 0.15 ms an
iteration in its wrappers: more than the 400-node model's own gradient when a polish
takes a dozen iterations. :func:`slsqp` drives the same compiled routine
(``scipy.optimize._slsqplib.slsqp``, reverse communication) with the same state and
buffers as scipy's ``_minimize_slsqp`` for inequality constraints and finite bounds, so
it returns what ``minimize`` returns (tests/test_realtime.py checks it against
``minimize`` bit for bit). Where the private core is missing or its interface differs
(a scipy before 1.17, whose interface was not checked), :func:`slsqp` calls ``minimize``
instead: slower, the same iterates.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy
from scipy.optimize import Bounds, minimize

try:  # the C port with a dict state (scipy/optimize/_slsqp_py.py), as of scipy 1.17
    from scipy.optimize._slsqplib import slsqp as _core
except ImportError:  # pragma: no cover - another scipy
    _core = None
if tuple(int(p) for p in scipy.__version__.split(".")[:2]) < (1, 17):
    _core = None  # pragma: no cover - an interface this driver was not checked against

#: scipy's exit modes (``_minimize_slsqp``), for messages.
EXIT_MODES = {-1: "Gradient evaluation required (g & a)",
              0: "Optimization terminated successfully",
              1: "Function evaluation required (f & c)",
              2: "More equality constraints than independent variables",
              3: "More than 3*n iterations in LSQ subproblem",
              4: "Inequality constraints incompatible",
              5: "Singular matrix E in LSQ subproblem",
              6: "Singular matrix C in LSQ subproblem",
              7: "Rank-deficient equality constraint subproblem HFTI",
              8: "Positive directional derivative for linesearch",
              9: "Iteration limit reached"}


@dataclass
class SlsqpResult:
    """What a polish needs of scipy's ``OptimizeResult``."""

    x: np.ndarray
    nit: int
    status: int
    message: str


def slsqp(fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
          cons: Callable[[np.ndarray], np.ndarray], cons_jac: Callable[[np.ndarray], np.ndarray],
          x0: np.ndarray, lower: np.ndarray, upper: np.ndarray, ftol: float,
          maxiter: int) -> SlsqpResult:
    """Minimise ``fun`` (value and gradient) subject to ``cons(x) >= 0`` in finite bounds.

    The same iterates as ``minimize(fun, x0, jac=True, method="SLSQP", bounds=...,
    constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}], options={"ftol": ftol,
    "maxiter": maxiter})``.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    x = np.clip(np.asarray(x0, float).reshape(-1), lower, upper)
    if _core is None:  # pragma: no cover - another scipy
        return _with_minimize(fun, cons, cons_jac, x, lower, upper, ftol, maxiter)
    n = x.size
    fx, g = fun(x.copy())  # copies: the core updates x in place
    fx, g = float(fx), np.asarray(g, float)
    d = np.asarray(cons(x.copy()), float).ravel().copy()
    m = d.size
    C = np.zeros((max(1, m), n), order="F")
    C[:m] = cons_jac(x.copy())
    state = {"acc": ftol, "alpha": 0.0, "f0": 0.0, "gs": 0.0, "h1": 0.0, "h2": 0.0, "h3": 0.0,
             "h4": 0.0, "t": 0.0, "t0": 0.0, "tol": 10.0 * ftol, "exact": 0, "inconsistent": 0,
             "reset": 0, "iter": 0, "itermax": int(maxiter), "line": 0, "m": m, "meq": 0,
             "mode": 0, "n": n}
    indices = np.zeros(max(m + 2 * n + 2, 1), dtype=np.int32)
    # scipy's workspace size with no equality constraints
    buffer = np.zeros(max(n * (n + 1) // 2 + 3 * m * n + 9 * m + 8 * n * n + 35 * n + 28, 1))
    mult = np.zeros(max(1, m + 2 * n + 2))
    pending = g
    while True:
        _core(state, fx, g, C, d, x, mult, lower, upper, buffer, indices)
        if state["mode"] == 1:  # objective and constraints at the new x
            fx, pending = fun(x.copy())
            fx = float(fx)
            d[:] = cons(x.copy())
        if state["mode"] == -1:  # gradients at x (computed with its value)
            g = np.asarray(pending, float)
            C[:m] = cons_jac(x.copy())
        if abs(state["mode"]) != 1:
            break
    mode = int(state["mode"])
    return SlsqpResult(x, int(state["iter"]), mode, EXIT_MODES.get(mode, str(mode)))


def _with_minimize(fun, cons, cons_jac, x, lower, upper, ftol, maxiter) -> SlsqpResult:
    r = minimize(fun, x, jac=True, method="SLSQP", bounds=Bounds(lower, upper),
                 constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                 options={"ftol": ftol, "maxiter": maxiter})
    return SlsqpResult(np.asarray(r.x, float), int(r.nit), int(r.status), str(r.message))
