"""The model on any path: constraints and objective from sampled kinematics (r, v, a).

The IDTO design fixes its path through a Bezier curve; a peer formulation (collocation,
a B-spline) has its own path. To judge every formulation by the same constraints and the
same fuel integral, and to let a peer's solver use them, this module feeds the one
compiled kernel (:mod:`formulations.kernel`) with a path's samples instead of the Bezier
tables: the kernel's kinematics r = P_0 + t_f V_0 + t_f^2 A_0 (and its derivatives) give
back the samples when P_k holds them, V_k = 0, t_f = 1 and the design is zero.

Derivatives with respect to the samples come from the kernel's own forward mode with its
design columns steered onto them: with H_k[:, a0] = 1 for k = 0 and H_k[:, af] = 1 for
k = 1, column 2i is d/dr_i and column 2i + 1 is d/dv_i; a second pass with H_2[:, a0] = 1
gives d/da_i. The inverse dynamics stay written once.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idto_study.formulations import kernel
from idto_study.formulations.model import TrajectoryModel, model_for
from idto_study.formulations.problem import Problem

__all__ = ["PathEvaluation", "evaluate_path", "sample_times"]


@dataclass(frozen=True)
class PathEvaluation:
    """The model at S samples of a path.

    Attributes
    ----------
    c : (S, J) per-sample constraints (c <= 0 satisfied), the model's order.
    integrand : (S,) the objective's integrand (fuel flow in kg/s for ``fuel``).
    nodes : (S, len(kernel.NODE_FIELDS)) per-sample quantities (T, CL, ...).
    dc : (S, J, 9) or None, d c / d(r, v, a) at the same sample.
    dintegrand : (S, 9) or None.
    """

    c: np.ndarray
    integrand: np.ndarray
    nodes: np.ndarray
    dc: np.ndarray | None = None
    dintegrand: np.ndarray | None = None


def sample_times(t_f: float, samples: int) -> np.ndarray:
    """The judge's sample times: ``samples`` equally spaced, both ends included."""
    return np.linspace(0.0, float(t_f), int(samples))


def _pass(model: TrajectoryModel, fixed: np.ndarray, h_acc: np.ndarray, grad: bool):
    s, j = fixed.shape[2], model.n_constraints
    x = np.zeros((1, 7))
    x[0, 6] = 1.0
    c = np.empty((1, s, j))
    integ = np.empty((1, s))
    dc = np.empty((1, s, j, 7)) if grad else np.zeros((1, 1, 1, 1))
    dinteg = np.empty((1, s, 7)) if grad else np.zeros((1, 1, 1))
    q = np.empty((1, s, len(kernel.NODE_FIELDS)))
    model.node_pass(x, fixed, h_acc, grad, c, dc, integ, dinteg, q)
    return c[0], dc[0], integ[0], dinteg[0], q[0]


def evaluate_path(problem: Problem, r: np.ndarray, v: np.ndarray, a: np.ndarray,
                  grad: bool = False) -> PathEvaluation:
    """The per-sample constraints and objective integrand of a path.

    Parameters
    ----------
    problem : Problem
        Aircraft, limits, spheres and objective (its node count is not used).
    r, v, a : (S, 3)
        Position, velocity and acceleration (NED) at the samples.
    grad : bool
        Also return exact derivatives with respect to each sample's (r, v, a).
    """
    r, v, a = (np.asarray(z, float).reshape(-1, 3) for z in (r, v, a))
    s = r.shape[0]
    model = model_for(problem.with_model(n_nodes=max(s, 8)))  # built once per size
    fixed = np.zeros((3, 2, s, 3))
    fixed[0, 0], fixed[1, 0], fixed[2, 0] = r, v, a
    h1 = np.zeros((3, 2, s))
    if grad:
        h1[0, 0], h1[1, 1] = 1.0, 1.0  # column 2i -> r_i, 2i + 1 -> v_i
    c, dc1, integ, di1, q = _pass(model, fixed, h1, grad)
    if not grad:
        return PathEvaluation(c, integ, q)
    h2 = np.zeros((3, 2, s))
    h2[2, 0] = 1.0  # column 2i -> a_i
    _, dc2, _, di2, _ = _pass(model, fixed, h2, True)
    dc = np.concatenate([dc1[..., 0:6:2], dc1[..., 1:6:2], dc2[..., 0:6:2]], axis=-1)
    di = np.concatenate([di1[..., 0:6:2], di1[..., 1:6:2], di2[..., 0:6:2]], axis=-1)
    return PathEvaluation(c, integ, q, dc, di)
