"""How far another CPU may move a design's objective: a first-order rounding bound.

numba compiles the kernel for the host CPU and numpy and OpenBLAS pick SIMD kernels by
CPU, so the same design evaluated on two CPUs agrees only to within rounding. How much
rounding shows in the objective depends on the design's conditioning, not on the
machine: ``F = t_f * sum_n w_n g(p_n)`` with the fuel flow ``p_n = s T_n V_n`` and the
thrust ``T_n = m (f_n . x_w) + D_n``. Its largest error is cancellation in the thrust:
the operands ``m f . x_w`` and ``D`` are of the order of ``m (|a| + g)`` and ``|D|``
while ``T_n`` itself can be near zero (a glide), and on Eq. 2 the log turns the
thrust's absolute error into ``dT / T``. So, to first order (Higham, *Accuracy and
Stability of Numerical Algorithms*, 2002, ch. 3, with ``gamma_k ~ k u``):

    |dT_n| <= K u (m (max_n |a_n|_1 + g) + |D_n|)      (the Bezier acceleration, the
                                                          dot product, the drag)
    |dp_n| <= s V_n |dT_n| + K u |p_n|
    |dF|   <= t_f sum_n w_n (|g'(p_n)| |dp_n| + K u |g(p_n)|)

with ``u`` the unit roundoff and ``K`` = :data:`OPERATIONS`, a generous count of the
rounded operations on each path (the kernel's per-node chain is about 30). The path's
largest acceleration stands in for the Bezier terms that cancel into a node's
acceleration. A comparison of a stored objective with one re-evaluated on another CPU
holds within this bound; on the CPU that made it the two are bit-identical.
"""
from __future__ import annotations

import numpy as np

from idto_study.formulations.model import LOG_FLOOR, TrajectoryModel
from idto_study.formulations.objectives import get_objective

__all__ = ["UNIT_ROUNDOFF", "OPERATIONS", "objective_rounding_bound"]

UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2
#: Rounded operations a node's value passes through, with a margin of two.
OPERATIONS = 64


def objective_rounding_bound(model: TrajectoryModel, design: np.ndarray) -> float:
    """The first-order bound on ``|F(x)|``'s rounding error at ``design`` (module doc).

    Returns ``inf`` where the objective is not finite (a log of a non-positive flow).
    """
    x = np.asarray(design, float)
    tr = model.trajectory(x)
    q, ac = tr.nodes, model.problem.aircraft
    ku = OPERATIONS * UNIT_ROUNDOFF
    acc = np.abs(q["ax"]) + np.abs(q["ay"]) + np.abs(q["az"])
    d_thrust = ku * (ac.mass * (acc.max() + ac.g) + np.abs(q["D"]))
    scale = model.fuel_flow_scale
    p = scale * q["T"] * q["V"]
    d_p = scale * q["V"] * d_thrust + ku * np.abs(p)
    objective = model.problem.model.objective
    if objective == "fuel":
        g, dg = p, np.ones_like(p)
    elif objective == "paper":
        mode = model.problem.model.log_domain
        if mode == "floor":
            pf = np.maximum(p, LOG_FLOOR)
            g, dg = np.log(pf), np.where(p > LOG_FLOOR, 1.0 / pf, 0.0)
        else:
            if np.any(p <= 0) and mode == "nan":
                return float("inf")
            g, dg = np.log(np.abs(p)), 1.0 / np.abs(p)
    else:  # a registered objective: its own integrand and derivative
        obj = get_objective(objective)
        g, dg = obj.integrand(p), obj.derivative(p)
    w = x[6] * model.node_weights
    bound = float(w @ (np.abs(dg) * d_p + ku * np.abs(g)))
    return bound if np.isfinite(bound) else float("inf")
