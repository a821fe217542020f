"""Our Differential Evolution as a backend (``de``) and the DE + local-solver hybrid (``hybrid``).

Both evaluate each DE generation as one batch call of the model through the program's
counting evaluator, so nFval and the budgets are shared with every other backend.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from formulations.program import BudgetExceeded, PlanningProgram
from runners.backend import Backend, Outcome, Param, get_backend, register
from runners.de import DEOptions, differential_evolution
from runners.result import StageRecord

_DE_PARAMS = {
    "weight": Param(1.5, "differential weight G"),
    "crossover": Param(0.3, "crossover probability CR"),
    "population": Param(70, "population size H", int),
}


def _batch_fn(pp: PlanningProgram):
    model = pp.model

    def evaluate(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ev = pp.evaluator.batch(X)
        return ev.objective, model.penalty(ev.c_max)
    return evaluate


@register
class PureDE(Backend):
    """The paper's pure DE: minimise F, feasibility-first comparison, spread/generation stops."""

    name = "de"
    description = "DE/rand/1/exp on the objective, feasibility-first selection"
    stochastic = True
    parameters = {
        **_DE_PARAMS,
        "max_generations": Param(100, "generation limit", int),
        "f_tol": Param(1e-3, "stop when |F_best - F_worst| <= f_tol (both feasible)"),
        "x_tol": Param(1e-3, "stop when ||Xi_best - Xi_worst||_2 <= x_tol"),
    }

    def run(self, pp, x0, settings, *, seed, deadline) -> Outcome:
        opts = DEOptions(weight=settings["weight"], crossover=settings["crossover"],
                         population=settings["population"], mode="feasibility",
                         max_time=None, max_generations=settings["max_generations"],
                         f_tol=settings["f_tol"], x_tol=settings["x_tol"])
        res = differential_evolution(_batch_fn(pp), pp.lower, pp.upper, x0, seed=seed,
                                     options=opts, deadline=deadline)
        hint = {"max_generations": "iteration_limit", "max_evaluations": "iteration_limit",
                "max_time": "time_limit", "deadline": "time_limit"}.get(
                    res.stop_reason, "feasible_not_optimal")
        stage = StageRecord("de", res.elapsed, res.nfev, generations=res.generations,
                            reached_feasible=res.feasible, status=hint,
                            native_status=res.stop_reason)
        return Outcome(res.x, res.stop_reason, hint, res.generations, stages=[stage])


@register
class Hybrid(Backend):
    """The paper's hybrid: DE on the penalty F_p until F_p = 0 (or its time), then a local solve."""

    name = "hybrid"
    description = "DE stage on F_p (stop at F_p = 0 or de_max_time), then a local NLP solve"
    stochastic = True
    parameters = {
        **_DE_PARAMS,
        "de_max_time": Param(30.0, "DE stage wall-clock limit [s]"),
        "local": Param("ipopt", "local-stage backend", str),
        "local_max_evaluations": Param(1000, "local-stage evaluation budget", int),
        "local_settings": Param({}, "settings of the local backend", dict),
    }

    def settings(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """As :meth:`Backend.settings`, also validating the local backend and its settings."""
        out = super().settings(overrides)
        local = get_backend(out["local"])
        if local.name == self.name:
            raise ValueError("hybrid: setting local cannot be the hybrid itself")
        out["local_settings"] = local.settings(out["local_settings"])
        return out

    def run(self, pp, x0, settings, *, seed, deadline) -> Outcome:
        local = get_backend(settings["local"])
        local_settings = local.settings(settings["local_settings"])
        opts = DEOptions(weight=settings["weight"], crossover=settings["crossover"],
                         population=settings["population"], mode="penalty",
                         max_time=settings["de_max_time"])
        ev = pp.evaluator
        t0 = time.perf_counter()
        de = differential_evolution(_batch_fn(pp), pp.lower, pp.upper, x0, seed=seed,
                                    options=opts, deadline=deadline)
        de_stage = StageRecord("de", time.perf_counter() - t0, ev.counters.values,
                               generations=de.generations, reached_feasible=de.feasible,
                               native_status=de.stop_reason)
        # The local stage gets its own evaluation budget on top of what DE used.
        n0, g0 = ev.counters.values, ev.counters.gradients
        outer = ev.budget.max_evaluations
        stage_cap = n0 + settings["local_max_evaluations"]
        ev.budget.max_evaluations = stage_cap if outer is None else min(outer, stage_cap)
        t1 = time.perf_counter()
        try:
            out = local.run(pp, de.x, local_settings, seed=seed, deadline=deadline)
        except BudgetExceeded as exc:  # the paper's stage limit: keep the best design seen
            best = ev.best.x if ev.best.x is not None else de.x
            out = Outcome(best, f"budget: {exc}",
                          "iteration_limit" if exc.kind == "evaluations" else "time_limit")
        finally:
            local_stage = StageRecord(local.name, time.perf_counter() - t1,
                                      ev.counters.values - n0, ev.counters.gradients - g0)
            ev.budget.max_evaluations = outer
        local_stage.iterations, local_stage.status = out.iterations, out.hint
        local_stage.native_status = out.native_status
        return Outcome(out.x, out.native_status, out.hint, out.iterations,
                       stages=[de_stage, local_stage])
