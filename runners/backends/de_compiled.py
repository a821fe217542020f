"""The real-time planner's global stage in one compiled call: the feasibility-mode DE of
:mod:`runners.backends.differential_evolution` on a model's compiled program.

:func:`compiled_de` runs the whole DE inside :func:`runners.backends.de_kernel.compiled`
(no Python between generations), each generation evaluated by one call of
:func:`formulations.kernel.compiled_values` (the compiled program's values, without
derivatives, for a batch) through numba's first-class function protocol, as the
compiled SQP calls its program.

**The same algorithm.** The trial step (DE/rand/1/exp, out-of-bound components re-drawn),
the one-to-one selection and Deb's feasibility-first order are the very functions the
Python DE calls (they live in :mod:`runners.backends.de_kernel`); the start design is the
last member of the first population; the stopping tests are the feasibility mode's
(objective spread, design spread, generations, the deadline, the evaluations), in the
Python loop's order. **The random stream** is numpy's ``Generator(PCG64(seed))``, which
numba draws from exactly as numpy does: a seed gives the Python DE's draws. The runs are
still not bit-identical: the program sums the trapezoidal objective in node order where
the model's batch path takes a BLAS dot, so values differ in the last bits and a
selection on a near tie can go the other way, after which the two runs part
(tests/test_compiled_planner.py compares them statistically).

**The clock** is read once a generation through numba's object mode (``time.
perf_counter``), only when the deadline is finite.
"""
from __future__ import annotations

import math
import time

import numpy as np

from idto_study.formulations.kernel import VALUES_SIGNATURE, compiled_values
from idto_study.formulations.program import Budget
from idto_study.runners.backends.de_kernel import REASONS, best_worst_index, clock_reads, compiled
from idto_study.runners.backends.differential_evolution import DEOptions, DEResult
from idto_study.runners.backends.sqp_core import program_callback

__all__ = ["compiled_de", "run", "supported", "warm_up", "clock_cost"]


def supported(model) -> bool:
    """Whether ``model`` has a compiled program (an IDTO model with the max aggregation
    and a built-in objective)."""
    return getattr(model, "program_data", lambda scaling: None)("none") is not None


def compiled_de(model, lower: np.ndarray, upper: np.ndarray, x0: np.ndarray | None, *,
                seed: int | None, options: DEOptions, budget: Budget | None = None) -> DEResult:
    """:func:`differential_evolution` in feasibility mode with ``evaluate`` the model's
    values and penalty F_p = sum_j max(0, C_j)^2, as one compiled run.

    ``model`` has a compiled program (:func:`supported`); the rest as :func:`run`.
    """
    data, _ = model.program_data("none")
    return run(compiled_values(), data,
               len(model.constraint_names), lower, upper, x0, seed=seed, options=options,
               budget=budget)


def run(fun, data: np.ndarray, m: int, lower: np.ndarray, upper: np.ndarray,
        x0: np.ndarray | None, *, seed: int | None, options: DEOptions,
        budget: Budget | None = None) -> DEResult:
    """The compiled feasibility-mode DE on any compiled batch function.

    Parameters
    ----------
    fun : a numba function compiled to :data:`formulations.kernel.VALUES_SIGNATURE`
        (``fun(X, data, F, C)`` writes the objectives and the ``m`` constraints, feasible
        where C <= 0).
    data : its data.
    lower, upper, x0 : finite bounds and the start design (the last member), as there.
    seed : seed of ``numpy.random.Generator(PCG64(seed))``.
    options : its ``weight``, ``crossover``, ``population``, ``max_generations`` (None:
        100, as the Python DE), ``f_tol`` and ``x_tol``; ``mode`` must be "feasibility".
    budget : ``max_evaluations`` counted from this call's first evaluation, and the
        absolute ``deadline`` (``time.perf_counter()``) checked before each generation;
        the initial population is always evaluated.
    """
    if options.mode != "feasibility":
        raise ValueError("the compiled DE runs the feasibility mode only")
    if options.population < 4:
        raise ValueError(f"population: must be an integer >= 4, got {options.population!r}")
    t0 = time.perf_counter()
    budget = budget or Budget()
    lower, upper = (np.ascontiguousarray(v, float) for v in (lower, upper))
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper)):
        raise ValueError("lower/upper: finite, with lower <= upper")
    H, D = int(options.population), lower.size
    has_x0 = x0 is not None
    x0 = np.ascontiguousarray(x0 if has_x0 else lower, float)
    pop, F, Fp, info = np.empty((H, D)), np.empty(H), np.empty(H), np.zeros(3)
    max_gen = 100 if options.max_generations is None else int(options.max_generations)
    rng = np.random.Generator(np.random.PCG64(seed))
    deadline = math.inf if budget.deadline is None else float(budget.deadline)
    max_evals = 2 ** 62 if budget.max_evaluations is None else int(budget.max_evaluations)
    reason = compiled()(program_callback(fun, VALUES_SIGNATURE),
                        np.ascontiguousarray(data, float), int(m), rng, lower, upper, x0,
                        has_x0, float(options.weight), float(options.crossover), max_gen,
                        float(options.f_tol), float(options.x_tol), max_evals, deadline,
                        pop, F, Fp, info)
    b, _ = best_worst_index(F, Fp, False)
    word = REASONS[reason]
    return DEResult(x=pop[b].copy(), f=float(F[b]), fp=float(Fp[b]), feasible=bool(Fp[b] == 0.0),
                    generations=int(info[0]), nfev=int(info[1]),
                    stop_reason=budget.deadline_name if word == "deadline" else word,
                    elapsed=time.perf_counter() - t0, population=pop, population_f=F,
                    population_fp=Fp)


def clock_cost(reads: int = 20000) -> float:
    """Seconds per read of the compiled loops' clock (:func:`runners.backends.de_kernel.
    now`, read inside compiled code), the median of five runs of ``reads`` reads."""
    clock_reads(10)
    return float(np.median([clock_reads(reads) / reads for _ in range(5)]))


def warm_up(model) -> None:
    """Load the compiled DE (numba's on-disk cache) with a two-generation run on
    ``model``, so that no solve pays for it inside t_calc."""
    if supported(model):
        compiled_de(model, model.lower, model.upper, None, seed=0,
                    options=DEOptions(population=5, max_generations=2, mode="feasibility"),
                    budget=Budget(deadline=time.perf_counter() + 60.0))
