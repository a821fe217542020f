"""One solve interface over every backend: :func:`solve` returns a :class:`SolveResult`, always.

The caller never sees an exception from a solver: a backend that raises, returns NaN,
overruns its budget or returns a design outside the bounds gives a failed record with
the reason. Budgets are enforced inside the model callbacks (see
:class:`~formulations.program.CountingEvaluator`), so a runaway solver is stopped at
its next evaluation and the best design seen so far is returned.
"""
from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from idto_study.formulations.model import model_for
from idto_study.formulations.model import warm_up as warm_up_model
from idto_study.formulations.problem import Problem
from idto_study.formulations.program import (
    Budget,
    BudgetExceeded,
    CountingEvaluator,
    ModelLike,
    PlanningProgram,
    Trace,
    build_program,
)
from idto_study.runners.backends import differential_evolution as de
from idto_study.runners.backends.base import Outcome, get_backend
from idto_study.runners.backends.preset import FOLDED, Preset, fold_model_options
from idto_study.runners.backends.result import SolveResult, Status


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Silence solver chatter on the C-level stdout/stderr and the ``drake`` logger."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
        logger.setLevel(level)


def program_for(target: Problem | ModelLike | PlanningProgram) -> PlanningProgram:
    """The program :func:`solve` runs for ``target`` (a built one is itself)."""
    if isinstance(target, PlanningProgram):
        return target
    if isinstance(target, Problem):  # the gradient mode is a model option (one home)
        return build_program(model_for(target), target.model.gradient)
    return build_program(target)


def solve(target: Problem | ModelLike | PlanningProgram, backend: str, *,
          x0: np.ndarray | None = None, seed: int | None = None,
          settings: dict[str, Any] | None = None, preset: str | None = None,
          max_evaluations: int | None = None, max_time: float | None = None,
          silence: bool = True, trace: bool = True, returned: str = "best",
          progress: Callable[[np.ndarray, float, bool, int], None] | None = None) -> SolveResult:
    """Solve one planning problem with one backend.

    Parameters
    ----------
    target : Problem, model or PlanningProgram
        A :class:`~formulations.problem.Problem` (the program is then built inside the
        timed region, as t_calc requires), any :class:`ModelLike`, or a built program
        (reused; its evaluator is reset).
    backend : str
        Registered backend name (see :func:`runners.backends.base.backend_names`).
    x0 : ndarray, optional
        Initial guess; when None it is drawn uniformly in the bounds from ``seed``.
    seed : int, optional
        Seed of stochastic backends (and of ``x0`` when drawn).
    settings : dict, optional
        Backend settings, validated against its declared parameters.
    preset : str, optional
        Name recorded with the result (see :func:`solve_preset` to solve a preset).
    max_evaluations, max_time : optional
        Budget of model evaluations and of wall-clock seconds for the whole solve.
    silence : bool
        Keep solver output off the terminal.
    trace : bool
        Record the anytime trace (best feasible objective at each improvement, with
        nFval and elapsed time) in ``SolveResult.trace``.
    returned : {"best", "final"}
        The design a budget stop (or a solver fault) returns: the best seen, or the
        final iterate (fmincon's behaviour at exitflag 0).
    progress : callable, optional
        Told ``(x, objective, feasible, nfval)`` each time the best design changes (the
        batch runner's watchdog keeps it, for a run it has to kill).

    Returns
    -------
    SolveResult
        ``success`` is our feasibility test of the returned design.

    Raises
    ------
    ValueError
        Only for caller errors (unknown backend or setting, malformed x0), before solving.
    """
    be = get_backend(backend)  # first call imports the plugins: not part of t_calc
    t0, c0 = time.perf_counter(), time.thread_time()
    cfg = be.settings(settings)
    ok, why = be.available()
    pp = program_for(target)
    x0 = _start(pp.model, x0, seed)
    budget = Budget.within(max_evaluations, max_time, start=t0)
    ev = pp.evaluator
    ev.reset(budget, Trace(t0) if trace else None, returned, started=t0)
    ev.on_best = progress
    refused = be.unsupported(pp) if ok else None
    if not ok:
        out = Outcome(x0, "unavailable", Status.CRASHED, message=why)
    elif refused:
        out = Outcome(x0, "unsupported", Status.UNSUPPORTED, message=refused)
    else:
        ctx = quiet() if silence else contextlib.nullcontext()
        try:
            with ctx:
                out = be.run(pp, x0, cfg, seed=seed, budget=budget)
        except Exception as exc:  # any solver fault becomes a failed record
            out = _failure(ev, x0, exc)
    t_calc, t_cpu = time.perf_counter() - t0, time.thread_time() - c0
    return _judge(_Solve(backend, preset, cfg, seed, x0, t_calc, t_cpu, ev, out))


def warm_up(problem: Problem) -> None:
    """Load every compiled path a solve runs (the model's kernel, the DE's helpers, the
    real-time planner's compiled DE and SQP) once per process, before anything is timed
    (see :func:`formulations.model.warm_up`)."""
    warm_up_model(problem)
    de.warm_up()
    # imported here: loading their numba code is a cost only a warm-up should pay
    from idto_study.runners.backends import de_compiled, sqp_core
    coarse = model_for(problem.with_model(n_nodes=8, padding="none"))
    de_compiled.warm_up(coarse)
    x = (coarse.lower + coarse.upper) / 2
    sqp_core.polish(coarse, x, 1e-6, 2, deadline=time.perf_counter() + 60.0)  # with its clock


def solve_preset(problem: Problem | ModelLike | PlanningProgram, preset: Preset, *,
                 x0: np.ndarray | None = None, seed: int | None = None,
                 max_time: float | None = None, **kwargs: Any) -> SolveResult:
    """:func:`solve` with a preset's backend, settings and budgets.

    The one place a preset becomes a solve call (the runner, the CLI and the
    benchmarks use it); ``max_time`` overrides the preset's. A preset's ``gradient`` or
    ``padding`` needs a :class:`~formulations.problem.Problem` (a bare model or a built
    program has its model options already).
    """
    folded = [k for k in FOLDED if getattr(preset, k) is not None]
    if folded:
        if not isinstance(problem, Problem):
            raise ValueError(f"preset {preset.name!r} sets {folded[0]} = "
                             f"{getattr(preset, folded[0])!r}: solve it on a Problem, whose "
                             "model options take it")
        problem, preset = fold_model_options(problem, preset)
    return solve(problem, preset.backend, x0=x0, seed=seed, settings=preset.settings,
                 preset=preset.name or None, max_evaluations=preset.max_evaluations,
                 max_time=max_time if max_time is not None else preset.max_time,
                 returned=preset.returned, **kwargs)


def _start(model: ModelLike, x0: np.ndarray | None, seed: int | None) -> np.ndarray:
    """The initial guess: given (checked, clipped into the bounds) or drawn from ``seed``."""
    if x0 is None:
        x0 = np.random.default_rng(seed).uniform(model.lower, model.upper)
    x0 = np.asarray(x0, float)
    if x0.shape != model.lower.shape or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be {model.lower.size} finite values; got {x0!r}")
    return np.clip(x0, model.lower, model.upper)


@dataclass
class _Solve:
    """What one solve produced, before the judgement."""

    backend: str
    preset: str | None
    settings: dict[str, Any]
    seed: int | None
    x0: np.ndarray
    t_calc: float
    t_cpu: float
    ev: CountingEvaluator
    out: Outcome


def _returned(s: _Solve) -> tuple[np.ndarray, Status, str]:
    """The design to judge, the status hint and the message, after the evaluator's flags
    (a swallowed model fault or budget stop) and a non-finite or out-of-bounds design."""
    ev, model = s.ev, s.ev.model
    hint, message = Status(s.out.hint), s.out.message
    x = np.asarray(s.out.x, float).ravel()
    if ev.fault is not None and ev.exceeded is None:
        # The model raised; a solver that swallowed it (NLopt) returned NaN instead.
        hint, x = Status.CRASHED, ev.fallback(s.x0)
        message = message or _exception_text(ev.fault)
    if ev.exceeded is not None and hint not in (Status.CRASHED, Status.UNSUPPORTED):
        # The budget fired inside the solver, which may have swallowed it (NLopt).
        hint = Status.for_budget(ev.exceeded.kind)
        message = message or str(ev.exceeded)
        if x.shape != model.lower.shape or not np.all(np.isfinite(x)):
            x = ev.fallback(s.x0)
    if x.shape != model.lower.shape or not np.all(np.isfinite(x)):
        message = f"solver returned a non-finite design {x.tolist()}; " + message
        hint, x = Status.NUMERICAL_ERROR, ev.fallback(s.x0)
    elif np.any(x < model.lower) or np.any(x > model.upper):
        j = int(np.argmax((x < model.lower) | (x > model.upper)))
        message = (f"solver returned a design outside the bounds (component {j} = {x[j]:.6g}, "
                   f"bounds [{model.lower[j]}, {model.upper[j]}])")
        hint = Status.NUMERICAL_ERROR
    return x, hint, message


def _judge(s: _Solve) -> SolveResult:
    """Our feasibility test of the returned design, and the record."""
    model = s.ev.model
    x, hint, message = _returned(s)
    try:
        final = model.evaluate(x)  # the judgement, not counted in nFval or t_calc
    except Exception as exc:
        return _record(s, x, None, Status.CRASHED,
                       f"the model failed on the returned design: {_exception_text(exc)}")
    # A crash or a numerical fault is a failed record even if the best design seen is fine.
    feasible = (bool(model.feasible(x, final.c_max)[0])
                and hint not in (Status.NUMERICAL_ERROR, Status.CRASHED, Status.UNSUPPORTED))
    if not np.isfinite(final.objective[0]) or not np.all(np.isfinite(final.c_max[0])):
        feasible, hint = False, Status.NUMERICAL_ERROR
    status = hint
    if hint in (Status.SOLVED, Status.FEASIBLE_NOT_OPTIMAL) and not feasible:
        status = Status.INFEASIBLE  # "feasible, not optimal" must not name an infeasible design
    elif hint == Status.INFEASIBLE and feasible:
        status = Status.FEASIBLE_NOT_OPTIMAL
    return _record(s, x, (final, feasible), status, message)


def _record(s: _Solve, x: np.ndarray, judged: tuple[Any, bool] | None, status: Status,
            message: str) -> SolveResult:
    model, ev = s.ev.model, s.ev
    if judged is None:
        objective, viol, feasible = float("nan"), float("nan"), False
        constraints = {n: float("nan") for n in model.constraint_names}
    else:
        final, feasible = judged
        c_max = final.c_max[0]
        objective = float(final.objective[0])
        viol = max(float(np.max(c_max)) if c_max.size else 0.0, 0.0)
        constraints = dict(zip(model.constraint_names, map(float, c_max)))
    return SolveResult(
        backend=s.backend, preset=s.preset, settings=s.settings, x0=s.x0.tolist(),
        x=list(map(float, x)), success=feasible, objective=objective, max_violation=viol,
        constraints=constraints, t_calc=s.t_calc, nfval=ev.counters.values,
        ngrad=ev.counters.gradients, iterations=s.out.iterations,
        native_status=s.out.native_status, status=status, message=message, seed=s.seed,
        stages=s.out.stages, trace=ev.trace.to_dict() if ev.trace is not None else None,
        t_cpu=s.t_cpu)


def _exception_text(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(exc)).strip()


def _failure(ev: CountingEvaluator, x0: np.ndarray, exc: Exception) -> Outcome:
    """The outcome of a solver that raised: a budget stop (possibly re-raised by Drake
    as another type, e.g. SNOPT's RuntimeError) or a crash."""
    if ev.exceeded is not None or isinstance(exc, BudgetExceeded):
        kind = ev.exceeded.kind if ev.exceeded is not None else exc.kind
        return Outcome(ev.fallback(x0), "budget exceeded", Status.for_budget(kind),
                       message=str(ev.exceeded or exc))
    return Outcome(ev.fallback(x0), f"exception: {type(exc).__name__}", Status.CRASHED,
                   message=_exception_text(exc))
