"""Our Differential Evolution as a backend (``de``) and the DE + local-solver hybrid (``hybrid``).

Both evaluate each DE generation as one batch call of the model through the program's
counting evaluator, so nFval and the budgets are shared with every other backend.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from idto_study.formulations.program import Budget, BudgetExceeded, PlanningProgram
from idto_study.runners.backends.base import MAX_POPULATION, Backend, Outcome, Param, get_backend, register
from idto_study.runners.backends.differential_evolution import DEOptions, differential_evolution
from idto_study.runners.backends.result import StageRecord, Status

DE_PARAMS = {  # shared by every DE-based backend
    "weight": Param(1.5, "differential weight G", high=2.0),
    "crossover": Param(0.3, "crossover probability CR", high=1.0),
    # DE/rand/1 draws three distinct partners besides the target
    # high: a generation's designs are evaluated as one batch of population x N nodes
    "population": Param(70, "population size H", int, low=4, high=MAX_POPULATION),
}


def _batch_fn(pp: PlanningProgram):
    model = pp.model

    def evaluate(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ev = pp.evaluator.batch(X)
        return ev.objective, model.penalty(ev.c_max)
    return evaluate


#: How a DE stop reads as a status (a convergence stop is judged by the feasibility test).
_DE_STOPS = {"max_generations": Status.ITERATION_LIMIT, "max_evaluations": Status.EVALUATION_LIMIT,
             "max_time": Status.TIME_LIMIT, "deadline": Status.TIME_LIMIT}


@register
class PureDE(Backend):
    """The paper's pure DE: minimise F, feasibility-first comparison, spread/generation stops."""

    name = "de"
    description = "DE/rand/1/exp on the objective, feasibility-first selection"
    stochastic = True
    parameters = {
        **DE_PARAMS,
        "max_generations": Param(100, "generation limit", int, low=1),
        "f_tol": Param(1e-3, "stop when |F_best - F_worst| <= f_tol (both feasible)"),
        "x_tol": Param(1e-3, "stop when ||Xi_best - Xi_worst||_2 <= x_tol"),
    }

    def run(self, pp, x0, settings, *, seed, budget) -> Outcome:
        opts = DEOptions(weight=settings["weight"], crossover=settings["crossover"],
                         population=settings["population"], mode="feasibility",
                         max_generations=settings["max_generations"],
                         f_tol=settings["f_tol"], x_tol=settings["x_tol"])
        res = differential_evolution(_batch_fn(pp), pp.lower, pp.upper, x0, seed=seed,
                                     options=opts, budget=budget)
        hint = _DE_STOPS.get(res.stop_reason, Status.FEASIBLE_NOT_OPTIMAL)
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
        **DE_PARAMS,
        "de_max_time": Param(30.0, "DE stage wall-clock limit [s]"),
        "local": Param("ipopt", "local-stage backend", str),
        "local_max_evaluations": Param(1000, "local-stage evaluation budget", int),
        "local_settings": Param({}, "settings of the local backend", dict),
        "de_more_generations": Param(0, "DE generations after the first feasible member "
                                        "(feasible members then compete on F); 0 is the "
                                        "paper's stop at the first", int, added=True),
    }

    def settings(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """As :meth:`Backend.settings`, also validating the local backend and its settings."""
        out = super().settings(overrides)
        try:
            local = get_backend(out["local"])
        except ValueError as exc:  # name the setting (the registry's message does not)
            raise ValueError(f"hybrid: setting local = {out['local']!r}: {exc}") from None
        if local.name == self.name:
            raise ValueError("hybrid: setting local cannot be the hybrid itself")
        out["local_settings"] = local.settings(out["local_settings"])
        return out

    def setting_path(self, name: str, settings: dict[str, Any]) -> str | None:
        """Its own setting, else its local backend's (``local_settings.<name>``)."""
        if name in self.parameters:
            return name
        local = get_backend(settings.get("local", self.parameters["local"].default))
        return f"local_settings.{name}" if name in local.parameters else None

    def evaluation_budget(self, settings: dict[str, Any], n: int) -> tuple[dict[str, Any], int | None]:
        """The budget of the local (gradient) stage, as the paper's 1000 evaluations."""
        local = get_backend(settings.get("local", self.parameters["local"].default))
        local_settings, _ = local.evaluation_budget(dict(settings.get("local_settings", {})), n)
        return {**settings, "local_max_evaluations": n, "local_settings": local_settings}, None

    def solver_version(self, settings: dict[str, Any]) -> str:
        local = get_backend(settings["local"])
        return f"{super().solver_version(settings)}; local {local.solver_version(settings['local_settings'])}"

    def run(self, pp, x0, settings, *, seed, budget) -> Outcome:
        local = get_backend(settings["local"])
        local_settings = local.settings(settings["local_settings"])
        opts = DEOptions(weight=settings["weight"], crossover=settings["crossover"],
                         population=settings["population"], mode="penalty",
                         more_generations=settings["de_more_generations"])
        ev = pp.evaluator
        t0 = time.perf_counter()
        de_budget = budget & Budget.within(seconds=settings["de_max_time"], start=t0,
                                           name="max_time")
        de = differential_evolution(_batch_fn(pp), pp.lower, pp.upper, x0, seed=seed,
                                    options=opts, budget=de_budget)
        de_stage = StageRecord("de", time.perf_counter() - t0, ev.counters.values,
                               generations=de.generations, reached_feasible=de.feasible,
                               native_status=de.stop_reason)
        # The local stage gets its own evaluation budget on top of what DE used.
        n0, g0 = ev.counters.values, ev.counters.gradients
        t1 = time.perf_counter()
        try:
            with ev.limited(Budget.within(settings["local_max_evaluations"], used=n0)) as b:
                out = local.run(pp, de.x, local_settings, seed=seed, budget=b)
        except BudgetExceeded as exc:  # the paper's stage limit: the best design seen
            # (or, with returned = "final", the last iterate)
            out = Outcome(ev.fallback(de.x), f"budget: {exc}", Status.for_budget(exc.kind))
        finally:
            local_stage = StageRecord(local.name, time.perf_counter() - t1,
                                      ev.counters.values - n0, ev.counters.gradients - g0)
        local_stage.iterations, local_stage.status = out.iterations, out.hint
        local_stage.native_status = out.native_status
        return Outcome(out.x, out.native_status, out.hint, out.iterations,
                       stages=[de_stage, local_stage])
