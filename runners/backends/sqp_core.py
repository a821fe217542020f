"""A small dense SQP compiled with numba: no Python between its iterations.

**Why our own.** Issue 41 asks for the real-time planner's stages in compiled code with no
Python between iterations: a compiled library routine drivable that way if one exists,
else an SQP of our own. None of the installed packages has one:

* scipy's SLSQP core (``scipy.optimize._slsqplib.slsqp``, the one
  :mod:`runners.backends.slsqp_core` drives) is a CPython function taking a ``dict``
  state and NumPy arrays, and its C routine is static: the extension exports
  ``PyInit__slsqplib`` alone, so neither numba nor ctypes can reach it (numba calls no
  CPython API in nopython mode). The same holds for ``_lbfgsb`` and ``_moduleTNC``, which
  have no general constraints either. scipy's LAPACK (``scipy.linalg.cython_lapack``) is
  reachable, but is no optimiser.
* numba has no optimiser.
* Drake links SNOPT, Ipopt and NLopt into ``libdrake.so`` but exports only its C++
  classes (``MathematicalProgram``, whose costs call back into Python), not the
  solvers' C interfaces.
* Ipopt's C interface (``CreateIpoptProblem``, ``IpoptSolve``) is exported by CasADi's
  ``libipopt.so``, and numba ``cfunc`` callbacks could drive it; but CasADi is an
  optional extra (the peers study), not a dependency, and Ipopt is an interior-point
  method with its own sparse linear algebra, not an SQP one can compare iterate by
  iterate with SLSQP, nor one that warm-starts a replan.

**What it is.** Kraft's SLSQP algorithm (the outer loop of scipy's routine, DFVLR-FB
88-28), written again for n <= ~10 variables and m <= ~20 inequality constraints
``c(x) >= 0`` in finite bounds:

* a dense BFGS approximation of the Lagrangian's Hessian with Powell's damping (s'y >=
  0.2 s'Bs), kept as its Cholesky factor and updated in factored form (Dennis and
  Schnabel A9.4.2), so it stays positive definite where a dense update lost that to
  rounding on Eq. 2; from the identity, reset to it when a direction is not a descent
  one (at most 5 times, then SLSQP's relaxed test at 10 ftol);
* the QP subproblem solved exactly by the Goldfarb-Idnani dual active-set method
  (:func:`runners.backends.sqp_kernel.solve_qp`: the factor, Givens updates of the
  active set), the bounds as constraints of the QP, a fixed variable (L = U) left out;
  an inconsistent linearisation relaxed as SLSQP relaxes it (one more variable delta in
  [0, 1] scaling the violated constraints, weight 100);
* an L1 merit line search (Powell's penalty update, Armijo's 0.1, quadratic
  backtracking to at least 0.1 of the last step, at most 10 shortenings);
* SLSQP's stopping tests with its absolute ``ftol`` on the objective scaled by its start
  value: |g's| + sum |lambda_j c_j| < ftol and the violation < ftol before the line
  search, or after it (|f - f0| < ftol or |s| < ftol) and the violation < ftol; an
  iteration and an evaluation limit; the exit codes of :data:`STATUS`.

The same algorithm, so the same optimum and the same meaning of ``ftol``. Only the QP
solver differs (SLSQP's is a least-distance problem solved by NNLS); a strictly convex QP
has one minimiser, so the iterates agree to rounding until an ill-conditioned problem
amplifies it (tests/test_sqp_core.py: on the fuel objective the two reach one optimum, to
1e-11, mostly in the same iterations; on Eq. 2 their first designs agree, then they part).
A solve also returns the best design it evaluated (feasible first), the multipliers, and
a KKT residual with the multipliers of one more QP at the returned design.

**The callback** is a first-class function of :data:`formulations.kernel.PROGRAM_SIGNATURE`
(``f = fun(x, data, work, g, c, A)``), passed in as a pointer: the SQP's on-disk cache
does not embed the kernel's code (numba's cache knows only its own file), and any
compiled function of that signature can be solved, the test problems of
tests/test_sqp_core.py as well as :func:`formulations.kernel.compiled_program`, the
realtime polish's program (:func:`polish` solves it). The loop is compiled on first use
(about 10 s once, then numba's cache); its numba code is one file,
:mod:`runners.backends.sqp_kernel`, because numba's cache checks only the file of the
function it loads.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba.core import types

try:  # numba's own lookup when it unboxes a first-class function (not a public name)
    from numba.experimental.function_type import _get_wrapper_address
except ImportError:  # pragma: no cover - another numba: hand over the dispatcher itself
    _get_wrapper_address = None

from idto_study.formulations.kernel import PROGRAM_SIGNATURE, compiled_program
from idto_study.runners.backends.sqp_kernel import (
    CONVERGED,
    EVALUATION_LIMIT,
    INFO,
    ITERATION_LIMIT,
    LINE_SEARCH_FAILED,
    NON_FINITE,
    QP_FAILED,
    QP_INFEASIBLE,
    TIME_LIMIT,
    compiled,
)

__all__ = ["CONVERGED", "ITERATION_LIMIT", "LINE_SEARCH_FAILED", "QP_INFEASIBLE", "NON_FINITE",
           "EVALUATION_LIMIT", "QP_FAILED", "TIME_LIMIT", "STATUS", "SqpResult", "sqp", "polish"]

#: The words of each exit code.
STATUS = {CONVERGED: "Optimization terminated successfully",
          ITERATION_LIMIT: "Iteration limit reached",
          LINE_SEARCH_FAILED: "Positive directional derivative for linesearch",
          QP_INFEASIBLE: "QP subproblem infeasible, even relaxed",
          NON_FINITE: "Non-finite objective, constraint or derivative",
          EVALUATION_LIMIT: "Evaluation limit reached",
          QP_FAILED: "QP subproblem failed (not positive definite, or cycling)",
          TIME_LIMIT: "Deadline reached"}


@dataclass
class SqpResult:
    """What :func:`sqp` returns (``f`` and ``best_f`` unscaled)."""

    x: np.ndarray
    status: int
    message: str
    nit: int
    nfev: int  # designs evaluated (value with gradient)
    ngev: int  # of which gradients the iteration used (the start and each accepted step)
    f: float
    best_x: np.ndarray  # the best design seen: feasible with least f, else least violation
    best_f: float
    best_violation: float
    best_feasible: bool
    multipliers: np.ndarray  # the m constraints', then the n bounds' (lower - upper)
    kkt_stationarity: float  # |grad f / fscale - A' lambda - nu|_inf over free variables
    kkt_complementarity: float  # max_j |lambda_j c_j|
    violation: float  # max_j max(-c_j, 0) at x
    fscale: float
    resets: int  # of the Hessian approximation to the identity (the first included)
    trace: np.ndarray  # the first designs evaluated (``trace`` of :func:`sqp`)


class _Callback(types.WrapperAddressProtocol):
    """A compiled function of ``signature`` (:data:`PROGRAM_SIGNATURE` unless told) as
    numba's first-class function protocol sees it, its address and type looked up once:
    handed a dispatcher, numba looks both up at every call (about 45 us a solve; this way
    about 6)."""

    def __init__(self, fun, signature) -> None:
        self._fun = fun  # keeps the compiled code alive
        self._signature = signature
        self._address = _get_wrapper_address(fun, signature)
        self._numba_type_ = types.FunctionType(signature)

    def __wrapper_address__(self) -> int:
        return self._address

    def signature(self):
        return self._signature


@functools.lru_cache(maxsize=64)
def program_callback(fun, signature=PROGRAM_SIGNATURE):
    """``fun`` (a compiled function of ``signature``) as a compiled loop takes it: its
    address and type looked up once."""
    return fun if _get_wrapper_address is None else _Callback(fun, signature)


def sqp(fun, data: np.ndarray, work: np.ndarray, x0: np.ndarray, lower: np.ndarray,
        upper: np.ndarray, m: int, ftol: float = 1e-6, maxiter: int = 100, *,
        max_evals: int | None = None, fscale: float = 0.0, feasibility_tol: float = 0.0,
        trace: int = 0, deadline: float | None = None) -> SqpResult:
    """Minimise ``fun`` subject to its ``m`` constraints c(x) >= 0 in finite bounds.

    Parameters
    ----------
    fun : a numba function of :data:`formulations.kernel.PROGRAM_SIGNATURE`.
    data, work : its problem data and scratch (float64, contiguous).
    x0, lower, upper : the start (clipped into the bounds) and the finite bounds.
    m : the number of constraints ``fun`` writes.
    ftol, maxiter : SLSQP's ``ftol`` (absolute, on the scaled objective) and iteration limit.
    max_evals : at most this many evaluations (the start's included).
    fscale : the objective is divided by it; 0 divides by |f(x0)| (1 when that is 0), as
        the realtime polish scales SLSQP's.
    feasibility_tol : a design with max_j -c_j <= it is feasible (for ``best_x``).
    trace : keep the first ``trace`` designs evaluated, in order (``SqpResult.trace``).
    deadline : a ``time.perf_counter()`` value: the loop reads the clock before each
        iteration and ends with :data:`TIME_LIMIT` once it has passed (None: no clock).
    """
    lower, upper = (np.ascontiguousarray(v, float) for v in (lower, upper))
    if lower.shape != upper.shape or not (np.all(np.isfinite(lower)) and np.all(
            np.isfinite(upper)) and np.all(lower <= upper)):
        raise ValueError("the bounds must be finite, of one shape, with lower <= upper")
    x = np.array(x0, float).reshape(-1)
    n = x.size
    best, lam, info = np.full(n, np.nan), np.zeros(m + n), np.zeros(len(INFO))
    seen = np.full((max(int(trace), 0), n), np.nan)
    status = compiled()(program_callback(fun), np.ascontiguousarray(data, float), work, x, lower, upper,
                         int(m), float(ftol), int(maxiter),
                         int(max_evals) if max_evals is not None else 2 ** 62,
                         float(fscale), float(feasibility_tol),
                         math.inf if deadline is None else float(deadline), best, lam, info,
                         seen)
    got = dict(zip(INFO, info.tolist()))
    return SqpResult(x, int(status), STATUS[int(status)], int(got["nit"]), int(got["nfev"]),
                     int(got["ngev"]), got["f"], best, got["best_f"], got["best_violation"],
                     bool(got["best_feasible"]), lam, got["kkt_stationarity"],
                     got["kkt_complementarity"], got["violation"], got["fscale"],
                     int(got["resets"]), seen[:min(int(got["nfev"]), len(seen))])


def polish(model, x: np.ndarray, ftol: float, maxiter: int, scaling: str = "none",
           max_evals: int | None = None, trace: int = 0,
           deadline: float | None = None) -> SqpResult | None:
    """The realtime polish's problem on ``model`` solved by :func:`sqp`, no Python inside.

    The same problem as :func:`runners.backends.realtime.polish` gives SLSQP: the
    objective over |F(x)| (or 1), the max-aggregated C_j <= 0 (padded as the model
    is), the design or (``scaling = "bounds"``) the design scaled to the unit box. The
    result's ``x`` and ``best_x`` are designs. None when the model has no compiled
    program (:meth:`formulations.model.TrajectoryModel.program_data`).
    """
    packed = getattr(model, "program_data", lambda scaling: None)(scaling)
    if packed is None:
        return None
    data, work = packed
    lo, hi = model.lower, model.upper
    x = np.clip(np.asarray(x, float), lo, hi)
    if scaling == "bounds":
        width = np.where(hi > lo, hi - lo, 1.0)
        u0, u_lo, u_hi = (x - lo) / width, np.zeros_like(lo), (hi - lo) / width
    else:
        u0, u_lo, u_hi = x, lo, hi
    res = sqp(compiled_program(), data, work, u0, u_lo, u_hi, len(model.constraint_names),
              ftol, maxiter, max_evals=max_evals,
              feasibility_tol=model.problem.model.feasibility_tol, trace=trace,
              deadline=deadline)
    if scaling == "bounds":  # designs, as the compiled program computes them
        res.x, res.best_x, res.trace = (np.minimum(np.maximum(lo + u * width, lo), hi)
                                        for u in (res.x, res.best_x, res.trace))
    return res
