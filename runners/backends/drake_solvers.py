"""Drake solver backends: Ipopt, SNOPT and the NLopt family, on the one program.

Each adapter only translates declared settings into Drake ``SolverOptions`` (by an
explicit whitelist: SNOPT silently misreads unknown option names) and Drake's
``SolutionResult`` into a normalised hint. Ipopt does not report its iteration count
through Drake, so it writes a summary file that we parse.
"""
from __future__ import annotations

import os
import re
import tempfile
import time
from typing import Any

import numpy as np
from pydrake.solvers import IpoptSolver, NloptSolver, SnoptSolver, SolutionResult, SolverOptions

from idto_study.formulations.program import Budget, PlanningProgram
from idto_study.formulations.stop_test import FminconStop
from idto_study.runners.backends.base import Backend, Outcome, Param, register
from idto_study.runners.backends.result import Status

_HINTS = {
    SolutionResult.kSolutionFound: Status.SOLVED,
    SolutionResult.kIterationLimit: Status.ITERATION_LIMIT,  # the solver's own limit
    SolutionResult.kInfeasibleConstraints: Status.INFEASIBLE,
    SolutionResult.kInfeasibleOrUnbounded: Status.INFEASIBLE,
    SolutionResult.kUnbounded: Status.NUMERICAL_ERROR,
    SolutionResult.kDualInfeasible: Status.NUMERICAL_ERROR,
    SolutionResult.kInvalidInput: Status.NUMERICAL_ERROR,
    SolutionResult.kSolverSpecificError: Status.NUMERICAL_ERROR,
}


def _remaining(deadline: float | None) -> float | None:
    return None if deadline is None else max(deadline - time.perf_counter(), 1e-3)


class DrakeBackend(Backend):
    solver_library = "drake"
    solver_class: Any = None
    #: The solver's own name of its wall-clock limit, set from the solve's deadline.
    time_option: str = ""

    def available(self) -> tuple[bool, str]:
        s = self.solver_class()
        if not (s.available() and s.enabled()):
            return False, f"{s.solver_id().name()} is not available in this Drake build"
        return True, ""

    def unsupported(self, pp: PlanningProgram) -> str | None:
        """Drake's own capability check of the program (costs and constraint types)."""
        s = self.solver_class()
        if s.AreProgramAttributesSatisfied(pp.prog):
            return None
        return s.ExplainUnsatisfiedProgramAttributes(pp.prog)

    def native_options(self, settings: dict[str, Any], scratch: str) -> dict[str, Any]:
        """Solver options (native names) for these settings."""
        raise NotImplementedError

    def options(self, settings: dict[str, Any], deadline: float | None,
                scratch: str) -> dict[str, Any]:
        """:meth:`native_options` plus the time left before ``deadline``."""
        opts = self.native_options(settings, scratch)
        rem = _remaining(deadline)
        if rem is not None and self.time_option:
            opts[self.time_option] = rem
        return opts

    def native_status(self, result) -> str:
        return result.get_solution_result().name

    def iterations(self, scratch: str) -> int | None:
        return None

    def run(self, pp: PlanningProgram, x0: np.ndarray, settings: dict[str, Any], *,
            seed: int | None, budget: Budget) -> Outcome:
        solver = self.solver_class()
        opts = SolverOptions()
        fd, scratch = tempfile.mkstemp(prefix="idto-", suffix=".txt")
        os.close(fd)
        try:
            for k, v in self.options(settings, budget.deadline, scratch).items():
                opts.SetOption(solver.solver_id(), k, v)
            result = solver.Solve(pp.prog, np.asarray(x0, float), opts)
            iterations = self.iterations(scratch)
        finally:
            os.unlink(scratch)
        native = self.native_status(result)
        hint = _HINTS.get(result.get_solution_result(), Status.NUMERICAL_ERROR)
        if "time" in native.lower() and "exceeded" in native.lower():
            hint = Status.TIME_LIMIT
        return Outcome(np.asarray(result.GetSolution(pp.x), float), native, hint, iterations)


def relative_optimality(pp: PlanningProgram, x0: np.ndarray,
                        settings: dict[str, Any], floor: float = 0.0) -> dict[str, float]:
    """Ipopt's ``tol`` and ``dual_inf_tol`` scaled as fmincon's relative optimality test.

    fmincon's interior-point algorithm stops when the first-order optimality measure is
    below OptimalityTolerance times mu = ||grad f(x0)||_inf (MathWorks, "First-Order
    Optimality Measure"); Ipopt's tolerances are absolute. ``floor`` makes mu
    max(floor, ||grad f(x0)||_inf) (``x0-floored``: 1, as Knitro floors its scale). The
    gradient at x0 is one counted evaluation (the solver's own first request at x0 then
    hits the cache). A zero gradient without a floor leaves the tolerances unscaled.
    """
    grad = pp.evaluator.at(np.asarray(x0, float), grad=True).d_objective
    mu = float(np.max(np.abs(grad))) if grad is not None and grad.size else 0.0
    mu = max(mu, floor) if np.isfinite(mu) else mu
    if not np.isfinite(mu) or mu <= 0.0:
        return {}
    return {"tol": settings["tol"] * mu, "dual_inf_tol": settings["dual_inf_tol"] * mu}


#: The readings of fmincon's optimality tolerance (``tolerance_scaling``; docs/choices.md).
TOLERANCE_READINGS = ("absolute", "x0-gradient", "x0-floored", "iterate-floored")


def emulated_stop(settings: dict[str, Any]) -> FminconStop | None:
    """The stop test our evaluator applies for these Ipopt settings (None: Ipopt's own)."""
    optimality = settings["dual_inf_tol"] if settings["tolerance_scaling"] == "iterate-floored" \
        else None
    if optimality is None and not settings["step_tolerance"] > 0:
        return None
    return FminconStop(optimality, settings["constr_viol_tol"], settings["step_tolerance"])


@register
class Ipopt(DrakeBackend):
    """Interior point (Ipopt through Drake, limited-memory Hessian as Drake forces)."""

    name = "ipopt"
    description = "Ipopt interior point, exact gradients, L-BFGS Hessian"
    solver_class = IpoptSolver
    time_option = "max_wall_time"
    parameters = {
        "tol": Param(1e-8, "Ipopt tol: scaled NLP error for convergence"),
        "dual_inf_tol": Param(1.0, "absolute dual infeasibility (first-order optimality)"),
        "constr_viol_tol": Param(1e-4, "absolute constraint violation"),
        "compl_inf_tol": Param(1e-4, "absolute complementarity"),
        "acceptable_tol": Param(1e-6, "'acceptable' scaled NLP error"),
        "max_iter": Param(3000, "iteration limit", int, low=1),
        "mu_strategy": Param("monotone", "barrier update", str, ("monotone", "adaptive")),
        "acceptable_iter": Param(15, "stop after this many consecutive 'acceptable' "
                                     "iterates (0 disables the acceptable test)", int),
        "tolerance_scaling": Param(
            "absolute", "'x0-gradient' multiplies tol and dual_inf_tol by the infinity norm "
            "of the objective gradient at x0 (fmincon's relative optimality test), "
            "'x0-floored' by max(1, that norm); 'iterate-floored' adds our stop test, "
            "first-order optimality <= dual_inf_tol * max(1, ||grad f(x_k)||_inf) (Knitro's)",
            str, TOLERANCE_READINGS),
        "step_tolerance": Param(0.0, "fmincon's StepTolerance, emulated: stop when "
                                "||x_k - x_k-1|| < this * (1 + ||x_k-1||) (0: off)", low=0.0,
                                added=True),
        # SPRAL, the only linear solver of Drake's Ipopt. Its default matching-based
        # scaling and ordering redo the symbolic analysis at every factorisation, which
        # dominates a solve with thousands of per-node constraints (benchmarks/aggregation.py).
        "spral_scaling": Param("auto", "SPRAL scaling of the KKT matrix; 'auto': Ipopt's "
                               "'matching' up to 1000 constraint rows, 'none' above", str,
                               ("auto", "matching", "none", "mc64", "auction", "ruiz", "dynamic"),
                               added=True),
        "spral_order": Param("auto", "SPRAL elimination ordering; 'auto': Ipopt's 'matching' "
                             "up to 1000 constraint rows, 'metis' above", str,
                             ("auto", "matching", "metis"), added=True),
    }
    #: Our settings that are not Ipopt options.
    _OURS = ("tolerance_scaling", "step_tolerance")
    #: Above this many constraint rows "auto" analyses the KKT pattern once (no scaling,
    #: METIS order) instead of at every factorisation; at or below it Ipopt's defaults.
    MANY_ROWS = 1000

    def run(self, pp, x0, settings, *, seed, budget):
        scaling = settings["tolerance_scaling"]
        if scaling in ("x0-gradient", "x0-floored"):
            floor = 1.0 if scaling == "x0-floored" else 0.0
            settings = {**settings, **relative_optimality(pp, x0, settings, floor)}
        if pp.constraint.evaluator().num_outputs() > self.MANY_ROWS:
            auto = {"spral_scaling": "none", "spral_order": "metis"}
            settings = {**settings, **{k: v for k, v in auto.items() if settings[k] == "auto"}}
        ev = pp.evaluator
        ev.stop_test = emulated_stop(settings)
        try:
            return super().run(pp, x0, settings, seed=seed, budget=budget)
        except Exception:
            if ev.stopped is None:
                raise
            return Outcome(ev.stopped.x, f"stop test: {ev.stopped.reason}", Status.SOLVED)
        finally:
            ev.stop_test = ev.stopped = None

    def native_options(self, settings, scratch):
        # The summary written to `scratch` is the only place Ipopt reports iterations.
        # "auto" left at few rows: Ipopt's own defaults, not restated.
        opts = {k: v for k, v in settings.items() if k not in self._OURS and v != "auto"}
        return {**opts, "print_level": 0, "output_file": scratch, "file_print_level": 3}

    def native_status(self, result) -> str:
        details = result.get_solver_details()
        return details.ConvertStatusToString()

    def iterations(self, scratch: str) -> int | None:
        with open(scratch) as fh:
            m = re.search(r"Number of Iterations\.+:\s*(\d+)", fh.read())
        return int(m.group(1)) if m else None


@register
class Snopt(DrakeBackend):
    """SNOPT sequential quadratic programming (bundled in the Drake wheel)."""

    name = "snopt"
    description = "SNOPT SQP, exact gradients"
    solver_class = SnoptSolver
    time_option = "Time limit"
    parameters = {
        "major_optimality_tolerance": Param(1e-6, "SNOPT Major optimality tolerance"),
        "major_feasibility_tolerance": Param(1e-6, "SNOPT Major feasibility tolerance"),
        "major_iterations_limit": Param(1000, "SNOPT Major iterations limit", int, low=1),
        "iterations_limit": Param(100000, "SNOPT (minor) Iterations limit", int, low=1),
    }
    # Whitelist: our names -> SNOPT's own option names.
    _NATIVE = {"major_optimality_tolerance": "Major optimality tolerance",
               "major_feasibility_tolerance": "Major feasibility tolerance",
               "major_iterations_limit": "Major iterations limit",
               "iterations_limit": "Iterations limit"}

    def native_options(self, settings, scratch):
        return {self._NATIVE[k]: v for k, v in settings.items()}

    def native_status(self, result) -> str:
        info = result.get_solver_details().info
        return f"{result.get_solution_result().name} (SNOPT info {info})"


class _Nlopt(DrakeBackend):
    solver_class = NloptSolver
    time_option = NloptSolver.MaxTimeName()
    algorithm: str = ""
    parameters = {
        "max_eval": Param(3000, "NLopt maxeval (objective evaluations)", int, low=1),
        "constraint_tol": Param(1e-3, "NLopt constraint tolerance"),
        "xtol_abs": Param(1e-6, "NLopt absolute step tolerance on x"),
        # Drake sets xtol_rel = 1e-6 unless told otherwise; declared so it can be changed.
        "xtol_rel": Param(1e-6, "NLopt relative step tolerance on x (0 disables it)"),
    }

    def native_options(self, settings, scratch):
        return {NloptSolver.AlgorithmName(): self.algorithm,
                NloptSolver.MaxEvalName(): int(settings["max_eval"]),
                NloptSolver.ConstraintToleranceName(): settings["constraint_tol"],
                NloptSolver.XAbsoluteToleranceName(): settings["xtol_abs"],
                NloptSolver.XRelativeToleranceName(): settings["xtol_rel"]}

    def native_status(self, result) -> str:
        return f"{result.get_solution_result().name} (nlopt {result.get_solver_details().status})"


def _nlopt(name: str, algorithm: str, description: str) -> type[_Nlopt]:
    cls = type(f"Nlopt_{algorithm}", (_Nlopt,),
               {"name": name, "algorithm": algorithm, "description": description})
    return register(cls)


_nlopt("nlopt-slsqp", "LD_SLSQP", "NLopt SLSQP (Kraft), gradient-based")
_nlopt("nlopt-mma", "LD_MMA", "NLopt MMA (Svanberg), gradient-based")
_nlopt("nlopt-ccsaq", "LD_CCSAQ", "NLopt CCSA with quadratic approximations")
_nlopt("nlopt-cobyla", "LN_COBYLA", "NLopt COBYLA, derivative-free")
_nlopt("nlopt-auglag", "LD_AUGLAG", "NLopt augmented Lagrangian (gradient-based subsolver)")
# NLopt seeds ISRES from the clock and Drake passes no seed: runs are not reproducible.
_nlopt("nlopt-isres", "GN_ISRES", "NLopt ISRES evolution strategy, global (unseeded: "
       "not reproducible run to run)")
