"""Differential Evolution (DE/rand/1/exp), pure solver and stage 1 of the DE + IP hybrid.

Follows the study's formulation page (after Theron et al., ICAS 2018, who used
Buehren's MATLAB DE):

* mutant ``v = x_r1 + G (x_r2 - x_r3)`` with ``r1, r2, r3`` distinct and ``!= i``;
* exponential crossover: from a random start component, copy consecutive components
  (cyclically) from the mutant while a uniform draw is ``< CR`` -- at least one, at
  most ``D`` -- the rest from the target;
* out-of-bound trial components are re-drawn uniformly inside the bounds;
* greedy one-to-one selection: the trial replaces its target when it is not worse.

Each generation is evaluated with ONE call of the batch function
``evaluate(X) -> (F, Fp)`` (objective and non-negative penalty, ``Fp == 0`` meaning
feasible). NaN in ``F`` or ``Fp`` is treated as ``+inf`` (worst possible).

Modes
-----
``"penalty"`` (hybrid stage 1)
    Minimise ``Fp`` only; stop as soon as some member has ``Fp == 0``.
``"feasibility"`` (pure DE)
    Feasibility-first order: feasible beats infeasible, two infeasible compare by
    ``Fp``, two feasible by ``F``; stop on small objective or design spread.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from idto_study.formulations.program import Budget

# the compiled steps live with the compiled DE (one file: numba's cache checks only it)
from idto_study.runners.backends.de_kernel import (  # noqa: F401 (re-exported)
    best_worst_index,
    clean,
    exp_crossover_mask,
    not_worse_all,
    partners,
    select,
    trials,
)

__all__ = ["DEOptions", "DEResult", "differential_evolution", "MODES", "STOP_REASONS"]

MODES = ("penalty", "feasibility")
STOP_REASONS = ("feasible", "f_spread", "x_spread", "max_generations", "max_time",
                "max_evaluations", "deadline")
_FEASIBILITY_DEFAULT_GENERATIONS = 100

EvaluateFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
CallbackFn = Callable[[int, np.ndarray, np.ndarray, np.ndarray], object]


@dataclass(frozen=True)
class DEOptions:
    """Settings of :func:`differential_evolution`.

    Attributes
    ----------
    weight : float
        Differential weight ``G`` (> 0).
    crossover : float
        Crossover probability ``CR`` in ``[0, 1]``.
    population : int
        Population size ``H`` (>= 4, so that three distinct partners exist).
    mode : {"penalty", "feasibility"}
        ``"penalty"`` minimises ``Fp`` only and stops at the first feasible member;
        ``"feasibility"`` uses the feasibility-first order and spread criteria.
    max_generations : int or None
        Generation limit (not counting the initial population). ``None`` means
        unlimited in penalty mode and 100 in feasibility mode. Time and evaluation
        limits are not options: they come in the call's :class:`Budget`.
    f_tol : float
        Feasibility mode: stop when ``|F_best - F_worst| <= f_tol`` and both are feasible.
    x_tol : float
        Feasibility mode: stop when ``||X_best - X_worst||_2 <= x_tol``.
    """

    weight: float = 1.5
    crossover: float = 0.3
    population: int = 70
    mode: str = "penalty"
    max_generations: int | None = None
    f_tol: float = 1e-3
    x_tol: float = 1e-3
    #: Penalty mode: generations run after the first feasible member, with the
    #: feasibility-first order (feasible members then compete on F), before stopping.
    more_generations: int = 0


@dataclass
class DEResult:
    """Outcome of :func:`differential_evolution`.

    Attributes
    ----------
    x : ndarray, shape (D,)
        Best member (by the mode's order; in penalty mode ties in ``Fp`` go to lower ``F``).
    f, fp : float
        Objective and penalty of ``x`` (NaN reported as ``inf``).
    feasible : bool
        ``fp == 0``.
    generations : int
        Generations completed after the initial one (0 if stopped on the initial population).
    nfev : int
        Number of designs evaluated.
    stop_reason : str
        One of :data:`STOP_REASONS`.
    elapsed : float
        Wall-clock seconds spent in the call.
    population, population_f, population_fp : ndarray
        Final population ``(H, D)`` and its objective / penalty ``(H,)`` (NaN as ``inf``).
    """

    x: np.ndarray
    f: float
    fp: float
    feasible: bool
    generations: int
    nfev: int
    stop_reason: str
    elapsed: float
    population: np.ndarray
    population_f: np.ndarray
    population_fp: np.ndarray


# ----------------------------------------------------------------------------- helpers
def _validate(options: DEOptions, lower: np.ndarray, upper: np.ndarray,
              x0: np.ndarray | None, budget: Budget) -> None:
    o = options
    if o.mode not in MODES:
        raise ValueError(f"mode: unknown mode {o.mode!r}; valid: {MODES}")
    if not (isinstance(o.population, (int, np.integer)) and o.population >= 4):
        raise ValueError(f"population: must be an integer >= 4, got {o.population!r}")
    if not 0.0 <= o.crossover <= 1.0:
        raise ValueError(f"crossover: must be in [0, 1], got {o.crossover!r}")
    if not o.weight > 0.0:
        raise ValueError(f"weight: must be > 0, got {o.weight!r}")
    if o.max_generations is not None and o.max_generations < 0:
        raise ValueError(f"max_generations: must be >= 0 or None, got {o.max_generations!r}")
    if not o.f_tol >= 0.0:
        raise ValueError(f"f_tol: must be >= 0, got {o.f_tol!r}")
    if not o.x_tol >= 0.0:
        raise ValueError(f"x_tol: must be >= 0, got {o.x_tol!r}")
    if (o.mode == "penalty" and o.max_generations is None
            and budget.max_evaluations is None and budget.deadline is None):
        # Penalty mode only stops by itself on feasibility: refuse a possibly endless run.
        raise ValueError("budget: penalty mode needs max_generations or a budget with a "
                         "deadline or an evaluation limit")
    if lower.ndim != 1 or lower.size == 0 or lower.shape != upper.shape:
        raise ValueError(f"lower/upper: must be 1-D of equal non-zero length, got shapes "
                         f"{lower.shape} and {upper.shape}")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError("lower/upper: bounds must be finite")
    if not np.all(lower <= upper):  # equal bounds fix a component (a replan's start acceleration)
        bad = np.flatnonzero(~(lower <= upper)).tolist()
        raise ValueError(f"lower: must be <= upper component-wise; violated at indices {bad}")
    if x0 is not None:
        if x0.shape != lower.shape:
            raise ValueError(f"x0: must have length D={lower.size}, got shape {x0.shape}")
        if not np.all((x0 >= lower) & (x0 <= upper)):
            bad = np.flatnonzero(~((x0 >= lower) & (x0 <= upper))).tolist()
            raise ValueError(f"x0: must lie inside [lower, upper]; outside at indices {bad}")


def _evaluate(evaluate: EvaluateFn, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One batch call; NaN -> +inf, negative round-off in Fp -> 0."""
    F, Fp = evaluate(X)
    F = np.array(F, dtype=float).reshape(-1)
    Fp = np.array(Fp, dtype=float).reshape(-1)
    if F.shape != (X.shape[0],) or Fp.shape != (X.shape[0],):
        raise ValueError(f"evaluate: must return two arrays of shape ({X.shape[0]},), got "
                         f"{F.shape} and {Fp.shape}")
    clean(F, Fp)
    return F, Fp


def not_worse(f_new: np.ndarray, fp_new: np.ndarray, f_old: np.ndarray,
              fp_old: np.ndarray, mode: str) -> np.ndarray:
    """Element-wise ``new <= old`` under the mode's order (inputs already NaN-free)."""
    return not_worse_all(f_new, fp_new, f_old, fp_old, mode == "penalty")


def best_worst(F: np.ndarray, Fp: np.ndarray, mode: str) -> tuple[int, int]:
    """Indices of the best and worst member under the mode's order.

    Sort keys are (Fp, F restricted to feasible members); in penalty mode F only breaks
    ties in Fp (which matters when several members are feasible at once). Ties go to the
    first member for the best and to the last for the worst (a stable sort's ends).
    """
    return best_worst_index(F, Fp, mode == "penalty")


# ----------------------------------------------------------------------------- solver
def differential_evolution(evaluate: EvaluateFn, lower, upper, x0=None, *,
                           seed: int | np.random.SeedSequence | np.random.Generator | None = None,
                           options: DEOptions = DEOptions(),
                           callback: CallbackFn | None = None,
                           budget: Budget | None = None) -> DEResult:
    """Minimise with Differential Evolution DE/rand/1/exp.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(X) -> (F, Fp)`` for a batch ``X`` of shape ``(H, D)``; ``F`` is the
        objective and ``Fp >= 0`` the penalty (``0`` = feasible), both shape ``(H,)``.
        Called once for the initial population and once per generation.
    lower, upper : array_like, shape (D,)
        Finite box bounds, ``lower <= upper`` (a component with equal bounds stays fixed:
        mutation, crossover and re-draws all give it that value exactly).
    x0 : array_like, shape (D,), optional
        Initial guess, placed as the last member (index ``H-1``) of the first generation.
    seed : int, SeedSequence or Generator, optional
        Seed of ``numpy.random.Generator(PCG64(seed))`` (a Generator is used as is).
        The same seed reproduces a run exactly, time budgets aside.
    options : DEOptions
        Algorithm settings.
    callback : callable, optional
        ``callback(generation, population, F, Fp)`` after the initial population
        (generation 0) and after each generation's selection; receives copies.
    budget : Budget, optional
        Time and evaluation limits, checked before each generation: a generation that
        would pass the deadline or the evaluation limit (counted from this call's
        first evaluation) is not started. The initial population is always evaluated
        (an evaluator that refuses it raises its own budget error). The stop reason of the deadline is the
        budget's ``deadline_name`` (``"max_time"`` for a stage limit, ``"deadline"``
        for the solve's).

    Returns
    -------
    DEResult

    Raises
    ------
    ValueError
        On invalid options, bounds, initial guess, or a wrongly shaped ``evaluate`` result.
    """
    t0 = time.perf_counter()
    lower = np.atleast_1d(np.asarray(lower, dtype=float))
    upper = np.atleast_1d(np.asarray(upper, dtype=float))
    x0 = None if x0 is None else np.asarray(x0, dtype=float)
    budget = budget or Budget()
    _validate(options, lower, upper, x0, budget)

    o = options
    H, D, mode = int(o.population), lower.size, o.mode
    max_gen = o.max_generations
    if max_gen is None and mode == "feasibility":
        max_gen = _FEASIBILITY_DEFAULT_GENERATIONS
    stop_at = np.inf if budget.deadline is None else float(budget.deadline)

    rng = seed if isinstance(seed, np.random.Generator) else np.random.Generator(np.random.PCG64(seed))
    pop = lower + rng.random((H, D)) * (upper - lower)
    if x0 is not None:
        pop[-1] = x0                      # "member 70": the supplied initial guess
    F, Fp = _evaluate(evaluate, pop.copy())
    nfev, gen = H, 0

    def report_and_check() -> str | None:
        """Call the callback, then return a convergence stop reason or None."""
        if callback is not None:
            callback(gen, pop.copy(), F.copy(), Fp.copy())
        if o.mode == "penalty":
            return penalty_stop()
        b, w = best_worst_index(F, Fp, mode == "penalty")
        # Python floats: inf - inf gives nan (-> False) without a numpy warning.
        if Fp[b] == 0.0 and Fp[w] == 0.0 and abs(float(F[b]) - float(F[w])) <= o.f_tol:
            return "f_spread"
        gap = pop[b] - pop[w]
        if math.sqrt(float(gap @ gap)) <= o.x_tol:  # numpy's norm of a vector, without its checks
            return "x_spread"
        return None

    extra = int(o.more_generations)

    def penalty_stop() -> str | None:
        nonlocal extra, mode
        if Fp.min() != 0.0:
            return None
        if extra <= 0:
            return "feasible"
        extra -= 1
        mode = "feasibility"  # feasible members now compete on the objective
        return None

    reason = report_and_check()
    while reason is None:
        if max_gen is not None and gen >= max_gen:
            reason = "max_generations"
        elif time.perf_counter() >= stop_at:
            reason = budget.deadline_name
        elif budget.max_evaluations is not None and nfev + H > budget.max_evaluations:
            reason = "max_evaluations"
        else:
            trial = trials(rng, pop, lower, upper, o.weight, o.crossover)
            Ft, Fpt = _evaluate(evaluate, trial.copy())   # evaluate may edit X freely
            nfev += H
            gen += 1
            select(pop, F, Fp, trial, Ft, Fpt, mode == "penalty")
            reason = report_and_check()

    b, _ = best_worst_index(F, Fp, mode == "penalty")
    return DEResult(x=pop[b].copy(), f=float(F[b]), fp=float(Fp[b]), feasible=bool(Fp[b] == 0.0),
                    generations=gen, nfev=nfev, stop_reason=reason,
                    elapsed=time.perf_counter() - t0, population=pop, population_f=F,
                    population_fp=Fp)


def warm_up() -> None:
    """Load the compiled helpers (numba's on-disk cache) with a two-generation run: a
    first DE of a process otherwise pays about 30 ms of loading in its own time."""
    differential_evolution(lambda X: (np.square(X).sum(axis=1), np.zeros(len(X))),
                           [-1.0, -1.0], [1.0, 1.0], seed=0,
                           options=DEOptions(population=5, max_generations=2,
                                             mode="feasibility"))
