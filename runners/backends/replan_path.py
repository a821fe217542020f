"""The real-time planner's replanning path ``replan = "basin"`` (issue 41, item 3).

Why (docs/results.md, "Replans that stay in the basin"): on Exp 4 (fuel) the four replans
of the preset that end
about 12 % above F* all start from a *feasible* previous plan, so the DE is skipped, and
those plans are the slowest Exp 2 designs (t_f of 22-41 s against F*'s 14.6 s). From
there the 50-node middle stage runs out of its 30 iterations (three of four) and is
thrown away, and the polish, from the old plan, ends at or near an 18.24 g local optimum
with t_f of about 22 s. No stage crosses the new sphere to the other side: the start's
basin is the wrong one, and a time reset leaves it.

The path: when the start is a previous plan (every constraint but the spheres' satisfied;
sphere violations allowed), skip the DE and run the middle stage from a few cheap
candidates, :func:`candidates`:

- ``start``: the previous plan itself (keeps its basin);
- ``direct``: its boundary accelerations with t_f reset to the straight-line time
  |end - start| / V (the plan's shape at the pace of a direct flight).

Each candidate's middle-stage result (converged or not: an unconverged one is still a
design) is judged on the middle model, and the best (feasible first, then the least
objective, else the least violation) goes to the one full-model polish; should that end
infeasible, the next candidate is polished. Cost: one middle stage per candidate plus
one polish, every evaluation counted by the program's evaluator (a middle-model judgement
counts one). A start that breaks any other constraint is not a replan: the hook returns
None and the planner runs its DE as before; so does a start whose every polish ends
infeasible (an infeasible start only: a feasible one is the evaluator's best already).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from idto_study.formulations.program import PlanningProgram
from idto_study.runners.backends.base import Outcome
from idto_study.runners.backends.result import StageRecord

#: The candidates :func:`candidates` offers, in order (``start`` first: ties keep it).
CANDIDATES = ("start", "direct")

Stage = Callable[..., Any]  # RealTime._slsqp_stage: a SlsqpResult, or an Outcome on a budget stop


def sphere_rows(pp: PlanningProgram) -> np.ndarray | None:
    """A boolean mask of the model's sphere constraints (None: a model without names)."""
    names = getattr(pp.model, "constraint_names", None)
    if names is None:
        return None
    return np.array([n.startswith("sphere_") for n in names], bool)


def is_replan(pp: PlanningProgram, start: np.ndarray) -> bool:
    """Whether ``start`` looks like a previous plan: in bounds, and every constraint but the
    spheres' within the feasibility tolerance (a plan that newly crosses a sphere)."""
    spheres = sphere_rows(pp)
    problem = getattr(pp.model, "problem", None)
    if spheres is None or problem is None:
        return False
    c = pp.evaluator.at(start).c_max[0]
    tol = problem.model.feasibility_tol
    inside = bool(pp.model.in_bounds(start)[0])
    return inside and bool(np.all(c[~spheres] <= tol))


def direct_time(pp: PlanningProgram) -> float:
    """The straight-line flight time |end - start| / V of the program's scenario."""
    p = pp.model.problem
    gap = np.subtract(p.scenario.end, p.scenario.start)
    return float(np.linalg.norm(gap) / p.boundary.speed)


def candidates(pp: PlanningProgram, start: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The named starts of the basin path (see the module doc), clipped to the bounds."""
    x = np.asarray(start, float)
    direct = x.copy()
    direct[-1] = direct_time(pp)
    out = [("start", x), ("direct", direct)]
    return [(n, np.clip(v, pp.lower, pp.upper)) for n, v in out]


def _rank(pp: PlanningProgram, model: Any, x: np.ndarray) -> tuple[bool, float]:
    """(not feasible, objective or violation) of ``x`` on ``model``: lower is better.
    Counted as one evaluation (:meth:`CountingEvaluator.screen`)."""
    e = pp.evaluator.screen(model, x)
    c = float(np.max(e.c_max[0]))
    if not np.all(np.isfinite(x)) or not np.isfinite(c):
        return True, np.inf
    feasible = c <= pp.model.problem.model.feasibility_tol
    return (not feasible, float(e.objective[0]) if feasible else c)


def basin_replan(pp: PlanningProgram, start: np.ndarray, settings: dict[str, Any],
                 stages: list[StageRecord], stage: Stage) -> Outcome | None:
    """The basin path from ``start`` (module doc), or None where it does not apply.

    Parameters
    ----------
    pp : PlanningProgram
        The solve's program (its evaluator counts every evaluation).
    start : ndarray
        The initial guess (a previous plan when replanning).
    settings : dict
        The realtime backend's settings (``mid_*``, ``ftol``, ``maxiter``, ``scaling``,
        ``polish``).
    stages : list of StageRecord
        Appended to: one ``mid-slsqp/<candidate>`` per candidate, then ``slsqp``.
    stage : callable
        :meth:`RealTime._slsqp_stage` (records a stage; an Outcome on a budget stop).

    Returns
    -------
    Outcome or None
        None when ``start`` is not a replan or no polish ended feasible from an
        infeasible start (the caller then runs its global stage).
    """
    # realtime imports this module lazily
    from idto_study.runners.backends.realtime import coarse_model, polished

    if not is_replan(pp, start):
        return None
    ev = pp.evaluator
    solver = settings["polish"]
    mid = coarse_model(pp, settings["mid_nodes"]) if settings["mid_nodes"] else None
    ranked = []
    for k, (name, x) in enumerate(candidates(pp, start)):
        if mid is None:  # no middle model: the polish itself is the screen
            ranked.append(((False, float(k)), k, x))
            continue
        r = stage(f"mid-slsqp/{name}", pp, x, stages, settings["mid_ftol"],
                  settings["mid_maxiter"], settings["mid_scaling"], model=mid, solver=solver)
        if isinstance(r, Outcome):
            return r
        y = r.x if np.all(np.isfinite(r.x)) else x
        ranked.append((_rank(pp, mid, y), k, y))
    ranked.sort(key=lambda t: (t[0], t[1]))
    res = None
    for _, _, x in ranked:
        res = stage("slsqp", pp, x, stages, settings["ftol"], settings["maxiter"],
                    settings["scaling"], solver=solver)
        if isinstance(res, Outcome):
            return res
        if ev.best.feasible:
            break
    if not ev.best.feasible:
        return None
    return polished(pp, res, solver, stages, start)
