"""A real-time planner (``realtime``): a coarse global stage, then SLSQP coarse to fine.

The landscape has several local optima (on Exp 3 with the fuel objective SQP often stops
at about 18.24 g where the best known is 16.31 g; on Exp 1 a basin 30 % above the optimum
holds every configuration of the paper study on 10-24 % of the starts), so one local
solve from a random start cannot be relied on; the paper's DE finds the basin but runs
70 designs a generation on the full model. This planner keeps the DE's job and makes it
cheap:

1. **Replanning.** A feasible start ``x0`` (a previous plan) skips the global stage.
2. **Global stage.** Otherwise our DE (feasibility-first, ``population`` members,
   ``generations`` generations, seeded by the solve's seed) runs on a coarse copy of the
   model (``coarse_nodes`` nodes instead of N: the kernel's cost is linear in N, and the
   basin, not the last digit, is what this stage decides). Every coarse evaluation is
   counted in nFval like a full one.
3. **Middle stage** (``mid_nodes`` > 0). SLSQP on an unpadded ``mid_nodes``-node copy
   from the DE's best, or from the replan's start (``mid_scaling``, ``mid_ftol``,
   ``mid_maxiter``): most of the polish's iterations at an eighth of the cost (on Exp 3,
   fuel, the fine polish then takes about 4 iterations instead of 27; a replan's polish,
   unscaled from the previous plan, often ran out of its 60). Each design it asks for
   counts one evaluation. A middle stage that does not converge (any exit but 0, or a
   non-finite design) hands the fine polish its own start, as if it had not run.
4. **Polish.** SLSQP (scipy's compiled core, :mod:`runners.backends.slsqp_core`) on the
   full model, through the program's counting evaluator (values and exact gradients,
   cached, so a value and a gradient at one x are one evaluation), the objective scaled
   by its start value (and, with ``scaling = "bounds"``, the design by its bounds). The
   evaluator is called directly rather than through Drake's AutoDiff bindings, whose
   wrapping costs about 0.3 ms per gradient call, twice the model's own 0.14 ms.

**The compiled path.** ``polish = "sqp"`` runs both SLSQP stages with the compiled SQP of
:mod:`runners.backends.sqp_core` (:func:`compiled_polish`: the same algorithm and problem,
no Python between its iterations; counted and judged as above, its best design offered
to the evaluator when the stage ends). ``engine = "compiled"`` runs the global stage as
one compiled call (:mod:`runners.backends.de_compiled`: the same DE, its trial and
selection steps the very functions the Python DE calls, the same seeded draws; each
generation one batch of the compiled program's values), counted as the Python stage is
(each coarse evaluation one nFval, each generation one batch). The packaged preset
``realtime`` runs both compiled: on the paper-fuel study's first 30 LHS starts of Exp
1-3 it reached the objectives of the Python path (``realtime-slsqp``: our Python DE,
scipy's SLSQP) from 89 of 90 (to 1e-9; the other to 1e-7), both 89 of 90 within 1 % of
the best known, with about 1.5 times less CPU a solve (median per-start ratio,
interleaved; study/data/presets.toml has the figures). The settings'
defaults (``"python"``, ``"slsqp"``) keep the run identities of the planner the
references were run with.

**Deadline.** ``deadline_ms`` > 0 bounds the planner from the start of the solve's clock
(t_calc's, program construction included) through the evaluator's budget:
the compiled DE reads the clock before each generation and the compiled SQP before each
iteration (numba's object mode, about a microsecond a read, only with a deadline); the
Python stages stop at their next evaluation. Past it the planner returns the best design
the full model has judged (feasible first) with a time status. A stage stopped by the
clock leaves its start unjudged (the DE's best member, handed to the middle stage; the
middle stage's result, handed to the polish): where no feasible design is judged yet,
:func:`judge_late` judges that start on the full model, one evaluation past the
deadline, so a 2 ms deadline that falls in the middle stage returns the DE's plan rather
than the initial guess. A design is always returned. Below the deadline the clock changes
nothing: results equal the unbounded planner's bit for bit.

**Budget and failure.** The packaged preset (``study/data/presets.toml``: 70 members, 30
generations; a 50-node middle stage of at most 30 iterations; ftol 1e-6 and at most 60
iterations on the full model) bounds the work to about 2,200 coarse and a few dozen
middle and full evaluations; the solve's own budget (``max_time``, ``max_evaluations``)
reaches every stage (the DE does not start a generation that would pass it; an SLSQP
stage is stopped at its next evaluation, the compiled SQP at its next iteration).
Whatever stops a stage, the design returned is the best the full-model evaluator has
seen (feasible with the least objective, else the least violation): a DE that finds no
feasible member hands on its least-violating one; an SLSQP that fails, or a budget stop,
leaves that best design.

The returned design is judged by :func:`runners.backends.solve.solve` like every other
backend's. Nothing of a solve is kept for the next (the model's tables are built once
per problem, :func:`formulations.model.model_for`), and the reference optima are never read.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from idto_study.formulations.model import TrajectoryModel, model_for
from idto_study.formulations.problem import MAX_NODES
from idto_study.formulations.program import Budget, BudgetExceeded, PlanningProgram
from idto_study.runners.backends.base import Backend, Outcome, Param, register
from idto_study.runners.backends.de_hybrid import DE_PARAMS
from idto_study.runners.backends.differential_evolution import DEOptions, differential_evolution
from idto_study.runners.backends.result import StageRecord, Status
from idto_study.runners.backends.slsqp_core import SlsqpResult, slsqp


def coarse_model(pp: PlanningProgram, nodes: int) -> TrajectoryModel | None:
    """The program's model on ``nodes`` nodes (None when not coarser, or not an IDTO model).

    Unpadded: padding by the spacing of 8 nodes (seconds apart) would be metres around a
    sphere; the coarse stage only picks the basin, and the polish is judged on the
    program's own (padded or not) model.
    """
    problem = getattr(pp.model, "problem", None)
    if problem is None or nodes >= problem.model.n_nodes:
        return None
    return model_for(problem.with_model(n_nodes=nodes, padding="none"))


def polish(pp: PlanningProgram, x: np.ndarray, ftol: float, maxiter: int,
           scaling: str = "none", model: TrajectoryModel | None = None) -> SlsqpResult:
    """SLSQP from ``x`` on the full model through the program's evaluator or, given
    ``model`` (a coarser copy), on that model through :meth:`CountingEvaluator.screen`.

    On the full model a value and its gradient at one x are one evaluation (the
    evaluator's cache); on ``model`` each distinct design SLSQP asks for counts one
    evaluation (value and gradient together) and is never a best point (the judge is the
    program's own model). The objective is scaled by its start value.

    ``scaling = "bounds"`` runs SLSQP on the design scaled to the unit box, u = (x - L) /
    (U - L) (a fixed component, L = U, keeps width 1): its quasi-Newton model starts from
    the identity, which suits unit-scaled variables better than accelerations in [-10, 10]
    beside t_f in [1, 60] (on Exp 3, fuel, from the DE's best: 29 iterations unscaled, 12
    scaled, the same optimum). With Eq. 2 it is worse: the scaled first steps run t_f to
    its 60 s bound and end infeasible (docs/results.md), so it is not the preset's.
    """
    ev = pp.evaluator
    if model is None:
        def at(z: np.ndarray, grad: bool = True):
            return ev.at(z, grad=grad)
    else:
        last: list = [b"", None]  # SLSQP asks for f, c and their gradients at one x

        def at(z: np.ndarray, grad: bool = True):
            key = z.tobytes()
            if key != last[0]:
                last[0], last[1] = key, ev.screen(model, z, grad=True)
            return last[1]
    lo = pp.lower
    width = (np.where(pp.upper > lo, pp.upper - lo, 1.0) if scaling == "bounds"
             else np.ones_like(lo))
    # with its gradient: SLSQP's first request (value and gradient at x) is then a cache hit
    scale = abs(float(at(x).objective[0])) or 1.0

    def design(u: np.ndarray) -> np.ndarray:
        # np.minimum/np.maximum: np.clip's figures at a third of its call cost
        return np.minimum(np.maximum(lo + u * width, lo), pp.upper) if scaling == "bounds" else u

    def fun(u: np.ndarray) -> tuple[float, np.ndarray]:
        e = at(design(u))
        return float(e.objective[0]) / scale, e.d_objective[0] * width / scale

    if scaling == "bounds":
        u0, u_lo, u_hi = (x - lo) / width, np.zeros_like(lo), (pp.upper - lo) / width
    else:
        u0, u_lo, u_hi = x, pp.lower, pp.upper
    res = slsqp(fun, lambda u: -at(design(u), grad=False).constraints[0],
                lambda u: -at(design(u)).d_constraints[0] * width,
                u0, u_lo, u_hi, ftol, maxiter)
    res.x = design(res.x)
    return res


def compiled_polish(pp: PlanningProgram, x: np.ndarray, ftol: float, maxiter: int,
                    scaling: str = "none", model: TrajectoryModel | None = None) -> SlsqpResult:
    """:func:`polish`'s problem by the compiled SQP (:func:`runners.backends.sqp_core.polish`).

    Counted as :func:`polish` counts: the start through the evaluator (its value scales
    the objective; a cache hit when already judged), then each further design the SQP
    evaluated, each with its gradient. On the full model the SQP's best design is offered
    to the evaluator's best point when it ends. The solve's evaluation budget bounds it;
    its deadline is checked before, inside (the compiled loop reads the clock before each
    iteration, only when there is a deadline) and after. Where the model has no compiled
    program (another aggregation, a registered objective), :func:`polish` runs. With
    ``scaling = "bounds"`` it counts one design fewer than :func:`polish`, which evaluates
    the start and then its round trip through the unit box (equal to rounding, not
    bitwise).
    """
    # imported here: its numba functions cost about 10 ms of every start-up otherwise
    from idto_study.runners.backends.sqp_core import EVALUATION_LIMIT, TIME_LIMIT
    from idto_study.runners.backends.sqp_core import polish as sqp_polish

    target = model if model is not None else pp.model
    if getattr(target, "program_data", lambda scaling: None)(scaling) is None:
        return polish(pp, x, ftol, maxiter, scaling, model)
    ev = pp.evaluator
    cap = ev.budget.max_evaluations

    def stop(kind: str | None) -> None:  # what the evaluator raises at a spent budget
        if kind is not None:
            ev.exceeded = BudgetExceeded(kind, "wall-clock budget exceeded" if kind == "time"
                                         else f"evaluation budget of {cap} exceeded")
            raise ev.exceeded

    stop(ev.budget.expired(ev.counters.values))
    x = np.clip(np.asarray(x, float), pp.lower, pp.upper)
    if model is None:
        ev.at(x, grad=True)  # as polish asks first: counted once, or cached
        extra = -1  # the SQP evaluates its start again
    else:
        extra = 0
    res = sqp_polish(target, x, ftol, maxiter, scaling,
                     max_evals=None if cap is None else max(cap - ev.counters.values - extra, 1),
                     deadline=ev.budget.deadline)
    n = res.nfev + extra
    ev.counters.values += n
    ev.counters.gradients += n if model is not None else res.ngev + extra  # as screen counts
    ev.counters.batches += n
    if model is None and res.best_f < np.inf:
        ev.offer(res.best_x, res.best_f, res.best_violation, res.best_feasible)
        ev.last_x = ev.last_iterate = np.array(res.x, float)
    stop("evaluations" if res.status == EVALUATION_LIMIT else "time"
         if res.status == TIME_LIMIT else ev.budget.expired(ev.counters.values))
    return SlsqpResult(res.x, res.nit, res.status, f"SQP: {res.message}")


def judge_late(pp: PlanningProgram, x: np.ndarray) -> None:
    """Judge ``x`` on the full model once, past the deadline, unless a feasible design is
    already judged: a stage stopped by the clock hands on its start (the DE's best member,
    or the middle stage's result), which the full model has not judged, and the planner's
    answer is the best design the full model judged. One counted evaluation (about 40 us
    at 400 padded nodes) past the deadline buys a plan instead of the start; the
    evaluation budget still holds."""
    ev = pp.evaluator
    if ev.best.feasible or not np.all(np.isfinite(x)):
        return
    exceeded, budget = ev.exceeded, ev.budget
    ev.exceeded, ev.budget = None, dataclasses.replace(budget, deadline=None)
    try:
        ev.at(np.clip(np.asarray(x, float), pp.lower, pp.upper), grad=False)
    except BudgetExceeded:  # the evaluation budget: then the start stays the answer
        pass
    finally:
        ev.exceeded, ev.budget = exceeded, budget


def polished(pp: PlanningProgram, res: SlsqpResult, solver: str,
             stages: list[StageRecord], x0: np.ndarray) -> Outcome:
    """The planner's outcome after its last polish ``res``: the best design the full model
    judged (else ``x0``), solved when the polish converged, else feasible-not-optimal or
    infeasible by that design; the polish's exit in the solver's words."""
    ev = pp.evaluator
    best = ev.best.x if ev.best.x is not None else x0
    if res.status == 0:
        hint = Status.SOLVED
    else:
        hint = Status.FEASIBLE_NOT_OPTIMAL if ev.best.feasible else Status.INFEASIBLE
    word = "" if solver == "sqp" else "SLSQP "  # the compiled SQP's message says "SQP: "
    return Outcome(np.asarray(best, float), f"{word}{res.status}: {res.message}", hint,
                   int(res.nit), stages=stages)


@register
class RealTime(Backend):
    """Coarse DE for the basin (skipped from a feasible start), then an SLSQP polish."""

    name = "realtime"
    solver_library = "scipy"
    description = "real-time planner: coarse-grid DE for the basin, then SLSQP on the full model"
    stochastic = True
    parameters = {
        "coarse_nodes": Param(8, "nodes of the global stage's model", int, low=8, high=MAX_NODES),
        **DE_PARAMS,
        "generations": Param(40, "DE generation limit", int, low=1),
        "ftol": Param(1e-6, "SLSQP ftol on the scaled objective"),
        "maxiter": Param(60, "SLSQP iteration limit", int, low=1),
        "mid_nodes": Param(0, "nodes of an SLSQP stage on an unpadded coarser model between "
                           "the DE and the polish (0: none)", int, low=0, high=MAX_NODES,
                           added=True),
        "mid_ftol": Param(1e-6, "that stage's ftol", added=True),
        "mid_maxiter": Param(60, "that stage's iteration limit", int, low=1, added=True),
        "mid_scaling": Param("none", "that stage's variables (as scaling)", str,
                             choices=("none", "bounds"), added=True),
        "scaling": Param("none", "SLSQP's variables: the design (none) or scaled to the "
                         "unit box (bounds)", str, choices=("none", "bounds"), added=True),
        "polish": Param("slsqp", "the solver of the SLSQP stages: scipy's SLSQP (slsqp) or "
                        "the compiled SQP, runners.backends.sqp_core (sqp)", str,
                        choices=("slsqp", "sqp"), added=True),
        "engine": Param("python", "the global stage's DE: our Python DE (python) or the "
                        "same DE as one compiled run, runners.backends.de_compiled (compiled)",
                        str, choices=("python", "compiled"), added=True),
        "deadline_ms": Param(0.0, "milliseconds from the solve's start (t_calc's clock) after which it "
                             "returns the best design the full model has judged (0: none)",
                             float, low=0.0, added=True),
        "replan": Param("de", "a replan's path: the DE unless the start is feasible (de), or "
                        "the middle stage from the start and a time-reset copy, the best "
                        "polished (basin: runners.backends.replan_path)", str,
                        choices=("de", "basin"), added=True),
    }

    @staticmethod
    def _slsqp_stage(name: str, pp: PlanningProgram, start: np.ndarray,
                     stages: list[StageRecord], *args: Any, solver: str = "slsqp",
                     **kw: Any) -> SlsqpResult | Outcome:
        """:func:`polish` (or, ``solver = "sqp"``, :func:`compiled_polish`) from ``start``
        recorded as stage ``name``: its result, or on a budget stop the solve's outcome
        (the best design judged so far; the stage records survive it)."""
        ev = pp.evaluator
        n1, t1 = ev.counters.values, time.perf_counter()
        try:
            res = (compiled_polish if solver == "sqp" else polish)(pp, start, *args, **kw)
        except BudgetExceeded as stop:
            stages.append(StageRecord(name, time.perf_counter() - t1, ev.counters.values - n1,
                                      native_status=str(stop)))
            if stop.kind == "time":
                judge_late(pp, start)
            return Outcome(ev.fallback(start), "budget exceeded", Status.for_budget(stop.kind),
                           message=str(stop), stages=stages)
        stages.append(StageRecord(name, time.perf_counter() - t1, ev.counters.values - n1,
                                  iterations=int(res.nit),
                                  native_status=f"{res.status}: {res.message}"))
        return res

    def run(self, pp: PlanningProgram, x0: np.ndarray, settings: dict[str, Any], *,
            seed: int | None, budget: Budget) -> Outcome:
        ev = pp.evaluator
        stages: list[StageRecord] = []
        ms = settings["deadline_ms"]
        # from the solve's clock (t_calc's start), so a deadline bounds what the caller waits
        limit = Budget.within(seconds=ms / 1e3, start=ev.started) if ms > 0 else Budget()
        with ev.limited(limit):
            try:
                return self._plan(pp, np.asarray(x0, float), settings, seed, stages)
            except BudgetExceeded as stop:  # the start's own check, or the global stage's
                return Outcome(ev.fallback(x0), "budget exceeded", Status.for_budget(stop.kind),
                               message=str(stop), stages=stages)

    def _plan(self, pp: PlanningProgram, x0: np.ndarray, settings: dict[str, Any],
              seed: int | None, stages: list[StageRecord]) -> Outcome:
        """The stages from ``x0`` (the budget, deadline included, is the evaluator's)."""
        ev = pp.evaluator
        start = x0
        if settings["replan"] == "basin":  # a previous plan: runners/backends/replan_path.py
            from idto_study.runners.backends.replan_path import basin_replan
            out = basin_replan(pp, start, settings, stages, self._slsqp_stage)
            if out is not None:
                return out
        if not bool(pp.model.feasible(start, ev.at(start).c_max)[0]):
            start = self._global_stage(pp, start, settings, seed, stages)
        mid = coarse_model(pp, settings["mid_nodes"]) if settings["mid_nodes"] else None
        if mid is not None:
            r = self._slsqp_stage("mid-slsqp", pp, start, stages, settings["mid_ftol"],
                                  settings["mid_maxiter"], settings["mid_scaling"],
                                  model=mid, solver=settings["polish"])
            if isinstance(r, Outcome):
                return r
            if r.status == 0 and np.all(np.isfinite(r.x)):  # else from its own start
                start = r.x
        res = self._slsqp_stage("slsqp", pp, start, stages, settings["ftol"],
                                settings["maxiter"], settings["scaling"],
                                solver=settings["polish"])
        if isinstance(res, Outcome):
            return res
        return polished(pp, res, settings["polish"], stages, x0)

    @staticmethod
    def _global_stage(pp: PlanningProgram, start: np.ndarray, settings: dict[str, Any],
                      seed: int | None, stages: list[StageRecord]) -> np.ndarray:
        """The DE on the coarse model from ``start`` (its last member): its best design,
        never judged here (the next stage's start). ``engine = "compiled"`` runs it as one
        compiled call where the coarse model has a compiled program, else the Python DE;
        either way each coarse evaluation counts one nFval, a generation one batch."""
        ev = pp.evaluator
        coarse = coarse_model(pp, settings["coarse_nodes"])
        n0 = ev.counters.values
        # the DE counts its own evaluations: its limit is what the solve has left
        left = (ev.budget if ev.budget.max_evaluations is None else dataclasses.replace(
            ev.budget, max_evaluations=ev.budget.max_evaluations - n0))
        options = DEOptions(weight=settings["weight"], crossover=settings["crossover"],
                            population=settings["population"], mode="feasibility",
                            max_generations=settings["generations"])
        if settings["engine"] == "compiled" and coarse is not None:
            # imported here: its numba functions cost start-up time otherwise
            from idto_study.runners.backends import de_compiled
            compiled = de_compiled.supported(coarse)
        else:
            compiled = False
        if compiled:
            # the first population charged as screen charges it (raising at a spent
            # budget), then each generation's H designs and one batch, as screen counts
            ev._charge(options.population)
            de = de_compiled.compiled_de(coarse, pp.lower, pp.upper, start, seed=seed,
                                         options=options, budget=left)
            ev.counters.values += de.nfev - options.population
            ev.counters.batches += de.generations
        else:
            def evaluate(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                e = ev.screen(coarse, X) if coarse is not None else ev.batch(X)
                return e.objective, pp.model.penalty(e.c_max)

            de = differential_evolution(evaluate, pp.lower, pp.upper, start, seed=seed,
                                        budget=left, options=options)
        stages.append(StageRecord("coarse-de", de.elapsed, ev.counters.values - n0,
                                  generations=de.generations, reached_feasible=de.feasible,
                                  native_status=de.stop_reason))
        return de.x

    def prepare(self, problem: Any, settings: dict[str, Any]) -> None:
        """Build this problem's stage models and rehearse one solve, before the clock.

        The full model and its coarse copies (``coarse_nodes``, ``mid_nodes``) are built
        through :func:`formulations.model.model_for`, whose per-process cache every solve
        reads; then one rehearsal run on a throwaway program, from the lower corner of the
        bounds (seed 0, at most 2 DE generations and 10 iterations a stage), takes each
        path a solve takes (the solver's first calls, the buffers of each model size):
        without it the first plan of a process costs about 2 ms more CPU than the
        hundredth (benchmarks/one_shot.py).
        Never reads a start or the reference optimum; a model keeps no state, so a solve
        after it returns the same design (tests/test_one_shot.py).
        """
        import contextlib  # here: this method is the only user

        from idto_study.formulations.program import build_program

        pp = build_program(model_for(problem), problem.model.gradient)
        for nodes in (settings["coarse_nodes"], settings["mid_nodes"]):
            if nodes:
                coarse_model(pp, nodes)
        rehearsal = {**settings, "generations": min(settings["generations"], 2),
                     "maxiter": min(settings["maxiter"], 10),
                     "mid_maxiter": min(settings["mid_maxiter"], 10)}
        pp.evaluator.reset(Budget())
        with contextlib.suppress(Exception):  # a failed rehearsal leaves a path cold, no more
            self.run(pp, pp.lower.copy(), rehearsal, seed=0, budget=Budget())
