"""A CMA-ES backend for idto-study in one file: the ``cma`` package (``pip install "cma>=4.0"``).

Written as a researcher outside the package would write it, from docs/contributing.md
alone; nothing of idto-study changes. Use it with ``--plugins cma_backend.py`` (or
``IDTO_STUDY_PLUGINS=cma_backend.py``), or name it in a study file's ``plugins``.

CMA-ES minimises the penalised objective ``F + w F_p`` (``F_p = pp.model.penalty``, paper
Eq. 9) over the design box scaled to [0, 1]^7, one ``pp.evaluator.batch`` per generation.
It returns the best design whose every constraint holds strictly (``max_j C_j <= 0``),
not ``pp.evaluator.best.x``: that one is judged with the tolerance zeta_C, and the
population converges onto it, spending the tolerance. A design that must hold between
the nodes too is solved with ``padding = "spacing"`` (docs/contributing.md).
"""
from __future__ import annotations

import cma
import numpy as np

from idto_study.formulations.program import BudgetExceeded
from idto_study.runners.backends.base import Backend, Outcome, Param, register
from idto_study.runners.backends.result import Status


def cma_seed(seed: int | None) -> int:
    """The run's seed (0 .. 2**32 - 1) as a seed cma takes: cma reads 0 (and None) as
    "seed from the clock" and numpy refuses 2**32 and more, so map into 1 .. 2**32 - 1."""
    return (0 if seed is None else int(seed)) % (2**32 - 1) + 1


@register
class CMAES(Backend):
    name = "cma-es"
    description = "CMA-ES (the cma package) on F + w F_p, best strictly feasible design"
    stochastic = True  # it takes the run's seed
    version = "1"  # bump when a change alters what it computes (the run identity)
    solver_library = "cma"  # its version joins the run identity too
    parameters = {
        "popsize": Param(12, "designs per generation (one model batch)", int, low=4, high=2000),
        "sigma0": Param(0.25, "initial step, a fraction of each variable's range", float,
                        low=1e-6, high=1.0),
        "penalty_weight": Param(1e4, "weight w of the penalty F_p in F + w F_p", float,
                                low=0.0, high=1e12),
        "max_generations": Param(100, "generations (cma's maxiter)", int, low=1),
        "tol_fun": Param(1e-9, "stop when the generation's F + w F_p spread is below this",
                         float, low=0.0),
    }

    def run(self, pp, x0, settings, *, seed, budget):
        lo, span = pp.lower, pp.upper - pp.lower
        es = cma.CMAEvolutionStrategy(
            (x0 - lo) / span, settings["sigma0"],
            {"popsize": settings["popsize"], "bounds": [0.0, 1.0], "seed": cma_seed(seed),
             "maxiter": settings["max_generations"], "tolfun": settings["tol_fun"],
             "tolflatfitness": 10, "verbose": -9, "verb_disp": 0, "verb_log": 0})
        best_x, best_f = None, np.inf  # best strictly feasible design
        generations = 0
        try:
            while not es.stop():
                z = np.clip(np.asarray(es.ask()), 0.0, 1.0)
                x = lo + z * span
                ev = pp.evaluator.batch(x)  # one model call; the budget is charged here
                f, c_max = ev.objective, ev.c_max
                # every constraint holds with no tolerance spent (NaN compares False)
                strict = np.isfinite(f) & np.all(c_max <= 0.0, axis=1)
                if strict.any():
                    i = int(np.argmin(np.where(strict, f, np.inf)))
                    if f[i] < best_f:
                        best_x, best_f = x[i].copy(), float(f[i])
                fitness = f + settings["penalty_weight"] * pp.model.penalty(c_max)
                # cma takes no NaN: a design the model cannot evaluate ranks last
                es.tell(list(z), np.where(np.isfinite(fitness), fitness, 1e30).tolist())
                generations += 1
        except BudgetExceeded:  # the solve's budget: solve() records the limit
            pass
        stop = ", ".join(es.stop()) or "budget"
        if best_x is None:  # nothing strictly feasible: the least violating design seen
            seen = pp.evaluator.best.x
            return Outcome(x0 if seen is None else seen, f"cma: {stop}", Status.INFEASIBLE,
                           iterations=generations)
        # cma's stops (tolfun, maxiter) are no optimality test: feasible, not "solved"
        return Outcome(best_x, f"cma: {stop}", Status.FEASIBLE_NOT_OPTIMAL, iterations=generations)
