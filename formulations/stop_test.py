"""fmincon's stop tests, emulated in the program's evaluator (where a solver cannot say them).

Drake's Ipopt has no intermediate callback and hands out no multipliers mid-solve, so
two readings of the paper's fmincon settings cannot be Ipopt options:

* **iterate-floored** first-order optimality: fmincon's interior-point algorithm comes
  from Knitro, whose documented test is opterror <= opttol * max(1, ||grad f(x_k)||_inf),
  the gradient at the *current* iterate, floored at 1;
* **StepTolerance**, which MathWorks lists as relative for interior-point: the run ends
  when ||x_k - x_{k-1}|| < StepTolerance * (1 + ||x_{k-1}||).

:class:`FminconStop` applies them at each design the evaluator computes with its
gradient, and :class:`StopTestMet` ends the solve there (the backend returns that design).
The approximation, stated once: Ipopt asks for gradients at its trial points too, so
"iterate" means "design evaluated with its gradient", and a step is between two such
designs; the multipliers are least-squares ones (non-negative least squares over the
constraints within ``active_tol`` of active and the bounds the design sits on), and
opterror is the larger of the stationarity residual and the complementarity
max_j lambda_j |c_j| over that set. ``benchmarks/stop_test.py`` measures the
approximation against Ipopt's own test where both apply (the fuel objective, whose
gradients are far below 1: the floored test is then absolute, as Ipopt's is).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import nnls

__all__ = ["StopTestMet", "FminconStop", "first_order_optimality"]


class StopTestMet(RuntimeError):
    """Raised from inside a model callback when an emulated stop test is met at ``x``."""

    def __init__(self, x: np.ndarray, reason: str) -> None:
        super().__init__(f"stop test met: {reason}")
        self.x, self.reason = np.array(x, float), reason


def first_order_optimality(g: np.ndarray, jac: np.ndarray, c: np.ndarray, x: np.ndarray,
                           lower: np.ndarray, upper: np.ndarray, active_tol: float) -> float:
    """opterror at ``x`` for min f s.t. c(x) <= 0, lower <= x <= upper, with least-squares
    multipliers: ``g`` the objective's gradient (n,), ``jac`` the constraints' (m, n),
    ``c`` their values (m,)."""
    near = c >= -active_tol
    cols = [jac[near].T]
    n = x.size
    eye = np.eye(n)
    at_upper = x >= upper - active_tol * np.maximum(1.0, np.abs(upper))
    at_lower = x <= lower + active_tol * np.maximum(1.0, np.abs(lower))
    cols += [eye[:, at_upper], -eye[:, at_lower]]
    a = np.hstack(cols)
    if a.shape[1] == 0:
        return float(np.max(np.abs(g)))
    lam, _ = nnls(a, -g)
    residual = g + a @ lam
    slack = np.concatenate([np.abs(c[near]), upper[at_upper] - x[at_upper],
                            x[at_lower] - lower[at_lower]])
    return float(max(np.max(np.abs(residual)), np.max(lam * np.abs(slack), initial=0.0)))


@dataclass
class FminconStop:
    """The emulated tests: ``optimality_tol`` (None: off) on the iterate-floored measure,
    feasibility within ``constraint_tol`` (absolute), and ``step_tol`` (0: off)."""

    optimality_tol: float | None
    constraint_tol: float
    step_tol: float = 0.0
    active_tol: float = 1e-3
    _last: np.ndarray | None = field(default=None, init=False, repr=False)

    def __call__(self, x: np.ndarray, g: np.ndarray, jac: np.ndarray, c: np.ndarray,
                 lower: np.ndarray, upper: np.ndarray) -> str | None:
        """The reason to stop at ``x``, or None."""
        last, self._last = self._last, np.array(x, float)
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(c))):
            return None
        feasible = float(np.max(c, initial=-np.inf)) <= self.constraint_tol
        if self.optimality_tol is not None and feasible:
            err = first_order_optimality(g, jac, c, x, lower, upper, self.active_tol)
            if err <= self.optimality_tol * max(1.0, float(np.max(np.abs(g)))):
                return f"first-order optimality {err:.3g} (iterate-floored)"
        if self.step_tol > 0 and last is not None:
            step = float(np.linalg.norm(x - last))
            size = float(np.linalg.norm(last))
            bound = self.step_tol * (1.0 + size)
            if step < bound:
                # say both sides: the step is absolute, the bound is StepTolerance scaled by
                # the design's size, so the tolerance alone would not explain the stop
                return (f"step ||x_k - x_k-1|| = {step:.3g} below StepTolerance x (1 + "
                        f"||x_k-1||) = {self.step_tol:g} x (1 + {size:.3g}) = {bound:.3g}")
        return None
