"""Small problems with known optima, built through the same program path as the IDTO model.

Used by the tests to check every backend on the very interface the study uses.
"""
from __future__ import annotations

import numpy as np

from idto_study.formulations.model import Evaluation


class ConstrainedRosenbrock:
    """min (1 - x)^2 + 100 (y - x^2)^2 s.t. x^2 + y^2 <= 2, box [-1.5, 1.5]^2.

    The optimum (1, 1) lies on the disk's boundary (objective 0); a second constraint
    ``x + y <= 2.5`` stays inactive. Feasibility uses the formulation's tolerance.
    """

    constraint_names = ("disk", "halfplane")
    program_constraint_names = constraint_names
    optimum = np.array([1.0, 1.0])

    def __init__(self, feasibility_tol: float = 1e-3) -> None:
        self.lower = np.array([-1.5, -1.5])
        self.upper = np.array([1.5, 1.5])
        self.feasibility_tol = feasibility_tol

    def evaluate(self, designs: np.ndarray, grad: bool = False) -> Evaluation:
        z = np.atleast_2d(np.asarray(designs, float))
        x, y = z[:, 0], z[:, 1]
        obj = (1 - x) ** 2 + 100 * (y - x**2) ** 2
        con = np.stack([x**2 + y**2 - 2.0, x + y - 2.5], axis=1)
        if not grad:
            return Evaluation(obj, con, con)
        d_obj = np.stack([-2 * (1 - x) - 400 * x * (y - x**2), 200 * (y - x**2)], axis=1)
        one = np.ones_like(x)
        d_con = np.stack([np.stack([2 * x, 2 * y], 1), np.stack([one, one], 1)], axis=1)
        return Evaluation(obj, con, con, d_obj, d_con)

    def penalty(self, c_max: np.ndarray) -> np.ndarray:
        return np.square(np.maximum(c_max, 0.0)).sum(axis=-1)

    def feasible(self, designs: np.ndarray, c_max: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(designs)
        inside = np.all((x >= self.lower) & (x <= self.upper), axis=-1)
        return inside & (np.atleast_2d(c_max).max(axis=-1) <= self.feasibility_tol)
