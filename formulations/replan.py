"""The replanning problem: the planning problem started from a flown state (formulation,
"Replanning from a flown state").

A replan starts where the aircraft will be when the new plan takes over: position r_s,
velocity v_s (any speed and direction) and the acceleration a_s being flown there, so
the commanded lift and thrust are continuous across the switch. Its free design is
[a_xf, a_yf, a_zf, t_f]; the end state, nodes, model, objective, constraints and judge
are the scenario's.

It is the same :class:`~formulations.problem.Problem` and the same model, not a second
copy of the equations: the scenario's start becomes r_s, its ``start_velocity`` v_s, and
the three start accelerations of the 7-variable design are pinned to a_s by equal lower
and upper bounds. Every solver then sees the 7-vector of Exp 1-4 with three fixed
components (Ipopt makes them parameters, scipy's SLSQP removes them, a DE's mutation,
crossover and re-draws keep them exactly), and every judge applies unchanged: a design
is feasible only with a_0 = a_s exactly.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from idto_study.formulations.problem import Bounds, Problem, Sphere

#: Design indices of the start accelerations (pinned in a replan) and of the free design.
START_ACCELERATION = (0, 2, 4)
FREE = (1, 3, 5, 6)


def replanning_problem(problem: Problem, position: Sequence[float], velocity: Sequence[float],
                       acceleration: Sequence[float],
                       spheres: Sequence[Sphere] | None = None) -> Problem:
    """The problem of a plan that takes over at the state (r_s, v_s, a_s).

    Parameters
    ----------
    problem : Problem
        The mission's problem (end state, aircraft, limits, model options).
    position, velocity, acceleration : (3,) NED
        The state at the takeover: r_s [m], v_s [m/s], a_s [m/s^2].
    spheres : sequence of Sphere, optional
        The obstacles known at planning time (default: the problem's).

    Returns
    -------
    Problem
        Start r_s with velocity v_s, and bounds with a_x0, a_y0, a_z0 fixed to a_s (t_f and
        the end accelerations keep the problem's bounds).
    """
    r, v, a = (np.asarray(q, float).reshape(3) for q in (position, velocity, acceleration))
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
        raise ValueError(f"a replanning state must be finite; got r={r}, v={v}, a={a}")
    lower, upper = list(problem.bounds.lower), list(problem.bounds.upper)
    for axis, j in enumerate(START_ACCELERATION):
        lower[j] = upper[j] = float(a[axis])
    scen = problem.scenario
    scenario = replace(scen, start=tuple(map(float, r)), start_velocity=tuple(map(float, v)),
                       spheres=tuple(scen.spheres if spheres is None else spheres))
    return replace(problem, scenario=scenario, bounds=Bounds(tuple(lower), tuple(upper)))


def replan_guess(problem: Problem, design: Sequence[float], remaining: float) -> np.ndarray:
    """An initial guess for a replan: the plan in force's end accelerations and the time it
    has left (``remaining`` [s]), with the pinned start accelerations, inside the bounds."""
    x = np.asarray(design, float).copy()
    x[6] = remaining
    return np.clip(x, problem.bounds.lower, problem.bounds.upper)
