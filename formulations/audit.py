"""A design sampled at any number of points along its path: the audit table.

Each row is one sample (equally spaced in time, the ends included) with the flight
state, the controls the inverse dynamics give (thrust, lift coefficient, bank) and every
constraint's margin, -C_j in the constraint's own units (positive: satisfied; the judge
accepts C_j <= zeta_C). At the problem's own node count the least margin of each
constraint is minus ``TrajectoryModel.evaluate``'s C_j; at more samples it shows what
happens between the nodes (a path can dip into a sphere between two nodes). The objective
is integrated over the same samples.
"""
from __future__ import annotations

import math

import numpy as np

from formulations.model import TrajectoryModel
from formulations.problem import Problem

__all__ = ["ENGINEERING_TOL", "STATE_COLUMNS", "audit"]

#: The columns before the margins, in order.
STATE_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "V", "T", "CL", "bank_deg",
                 "pitch_deg", "heading_deg", "load_factor")
#: The looser feasibility test reported beside the problem's (zeta_C, 1e-3 by default).
ENGINEERING_TOL = 1e-2


def audit(problem: Problem, design: np.ndarray, samples: int) -> dict:
    """The table (``columns``: name -> (samples,) array) and its summary.

    Returns
    -------
    dict
        ``columns``; ``samples``; ``objective`` over the samples; ``least_margin`` per
        constraint; ``max_violation`` (max C_j, floored at 0); ``feasible`` at the
        problem's zeta_C and ``feasible_engineering`` at :data:`ENGINEERING_TOL`.
    """
    model = TrajectoryModel(problem.with_model(n_nodes=samples))
    x = model.check_design(np.asarray(design, float))
    tr = model.trajectory(x)
    att = tr.attitude
    cols: dict[str, np.ndarray] = {"t": tr.t}
    for name in ("x", "y", "z", "vx", "vy", "vz", "V", "T", "CL"):
        cols[name] = tr.nodes[name]
    cols["bank_deg"] = np.degrees(att.roll)
    cols["pitch_deg"] = np.degrees(att.pitch)
    cols["heading_deg"] = np.degrees(att.heading)
    cols["load_factor"] = tr.nodes["M"]
    c = tr.node_constraints
    for j, name in enumerate(model.constraint_names):
        cols[f"margin_{name}"] = -c[:, j]
    worst = np.nanmax(c, axis=0)
    viol = max(0.0, float(np.nanmax(worst)))
    return dict(columns=cols, samples=samples,
                objective=float(model.evaluate(x).objective[0]),
                least_margin={n: float(-w) for n, w in zip(model.constraint_names, worst)},
                max_violation=viol if math.isfinite(viol) else math.inf,
                feasible=bool(viol <= problem.model.feasibility_tol),
                feasible_engineering=bool(viol <= ENGINEERING_TOL))
