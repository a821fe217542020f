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

from idto_study.formulations.model import TrajectoryModel, model_for
from idto_study.formulations.path import evaluate_path
from idto_study.formulations.problem import Problem

__all__ = ["DENSE_SAMPLES", "ENGINEERING_TOL", "STATE_COLUMNS", "audit", "dense_judge", "judge_path"]

#: The columns before the margins, in order.
STATE_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "V", "T", "CL", "bank_deg",
                 "pitch_deg", "heading_deg", "load_factor")
#: The looser feasibility test reported beside the problem's (zeta_C, 1e-3 by default).
ENGINEERING_TOL = 1e-2
#: Points of the dense judge (every run's ``dense`` record, the references' certificate).
DENSE_SAMPLES = 2000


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
    return dict(columns=cols, samples=samples,
                **_summary(problem, model.constraint_names, c,
                           float(model.evaluate(x).objective[0])))


def dense_judge(problem: Problem, design: np.ndarray | None,
                samples: int = DENSE_SAMPLES) -> dict:
    """A design judged on ``samples`` points of its path, on the problem's plain
    constraints (never padded: the judge is what the aircraft flies): the summary of
    :func:`audit` without its table. A missing or non-finite design is not feasible."""
    x = None if design is None else np.asarray(design, float)
    if x is None or x.shape != (7,) or not np.all(np.isfinite(x)):
        return dict(samples=samples, objective=math.nan, max_violation=math.inf,
                    feasible=False, feasible_engineering=False)
    model = model_for(problem.with_model(n_nodes=samples, padding="none"))
    c = model.trajectory(x).node_constraints
    out = _summary(problem, model.constraint_names, c, float(model.evaluate(x).objective[0]))
    del out["least_margin"]
    return dict(samples=samples, **out)


def judge_path(problem: Problem, t_f: float, r: np.ndarray, v: np.ndarray,
               a: np.ndarray) -> dict:
    """Any formulation's path, sampled at equally spaced times over [0, t_f] (both ends
    included), judged as :func:`audit` judges a design: the same per-sample constraints
    and the same trapezoidal objective (kg of fuel for ``fuel``), from the same kernel.

    Returns the summary keys of :func:`audit` (no ``columns``) and ``t_f``.
    """
    ev = evaluate_path(problem, r, v, a)
    s = ev.c.shape[0]
    w = np.ones(s)
    w[[0, -1]] = 0.5
    objective = float(t_f) * float(ev.integrand @ w) / (s - 1)
    names = model_for(problem.with_model(n_nodes=max(s, 8))).constraint_names
    return dict(samples=s, t_f=float(t_f), **_summary(problem, names, ev.c, objective))


def _summary(problem: Problem, names: tuple[str, ...], c: np.ndarray, objective: float) -> dict:
    worst = np.nanmax(c, axis=0)
    viol = max(0.0, float(np.nanmax(worst)))
    if not math.isfinite(viol) or np.isnan(c).any():
        viol = math.inf
    return dict(objective=objective,
                least_margin={n: float(-w) for n, w in zip(names, worst)},
                max_violation=viol,
                feasible=bool(viol <= problem.model.feasibility_tol),
                feasible_engineering=bool(viol <= ENGINEERING_TOL))
