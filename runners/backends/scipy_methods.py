"""scipy.optimize backends driven by the Drake program's own cost and constraint evaluators.

:class:`ProgramFunctions` evaluates the program's bindings (through AutoDiffXd for
derivatives), so scipy solves exactly the program every other backend solves.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from scipy.optimize import BFGS, Bounds, NonlinearConstraint, minimize

from idto_study.formulations.program import PlanningProgram
from idto_study.runners.backends.base import Backend, Outcome, Param, register
from idto_study.runners.backends.result import Status


class ProgramFunctions:
    """Objective, gradient, constraint values and Jacobian of a program's bindings."""

    def __init__(self, pp: PlanningProgram) -> None:
        self.cost = pp.cost.evaluator()
        self.con = pp.constraint.evaluator()

    def fun(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        y = self.cost.Eval(InitializeAutoDiff(np.asarray(x, float)))
        return float(ExtractValue(y)[0, 0]), ExtractGradient(y)[0]

    def c(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.con.Eval(np.asarray(x, float)), float)

    def jac(self, x: np.ndarray) -> np.ndarray:
        return ExtractGradient(self.con.Eval(InitializeAutoDiff(np.asarray(x, float))))


def _hint(res: Any) -> str:
    if res.success:
        return Status.SOLVED
    text = str(res.message).lower()  # scipy's own maxiter (not our evaluation budget)
    return (Status.ITERATION_LIMIT if "iteration" in text or "evaluation" in text
            else Status.NUMERICAL_ERROR)


@register
class ScipySLSQP(Backend):
    name = "scipy-slsqp"
    solver_library = "scipy"
    description = "scipy.optimize.minimize(method='SLSQP'), exact gradients"
    parameters = {
        "ftol": Param(1e-6, "SLSQP ftol: precision goal for the objective"),
        "maxiter": Param(1000, "iteration limit", int, low=1),
    }

    def run(self, pp, x0, settings, *, seed, budget) -> Outcome:
        f = ProgramFunctions(pp)
        # SLSQP wants g(x) >= 0.
        cons = {"type": "ineq", "fun": lambda x: -f.c(x), "jac": lambda x: -f.jac(x)}
        res = minimize(f.fun, x0, jac=True, method="SLSQP", bounds=Bounds(pp.lower, pp.upper),
                       constraints=[cons], options={"ftol": settings["ftol"],
                                                    "maxiter": settings["maxiter"]})
        return Outcome(np.asarray(res.x, float), f"{res.status}: {res.message}", _hint(res),
                       int(res.nit))


@register
class ScipyTrustConstr(Backend):
    name = "scipy-trust-constr"
    solver_library = "scipy"
    description = "scipy.optimize.minimize(method='trust-constr'), exact gradients, BFGS Hessian"
    parameters = {
        "gtol": Param(1e-3, "tolerance on the Lagrangian gradient"),
        "xtol": Param(1e-3, "tolerance on the trust-region radius"),
        "maxiter": Param(1000, "iteration limit", int, low=1),
    }

    def run(self, pp, x0, settings, *, seed, budget) -> Outcome:
        f = ProgramFunctions(pp)
        m = len(f.c(x0))
        nlc = NonlinearConstraint(f.c, -np.inf * np.ones(m), np.zeros(m), jac=f.jac,
                                  hess=BFGS())
        res = minimize(f.fun, x0, jac=True, hess=BFGS(), method="trust-constr",
                       bounds=Bounds(pp.lower, pp.upper), constraints=[nlc],
                       options={"gtol": settings["gtol"], "xtol": settings["xtol"],
                                "maxiter": settings["maxiter"], "verbose": 0})
        return Outcome(np.asarray(res.x, float), f"{res.status}: {res.message}", _hint(res),
                       int(res.nit))
