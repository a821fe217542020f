"""One uniform record for every solve, whatever the backend (cf. scipy's ``OptimizeResult``)."""
from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from idto_study.formulations.units import bracket, constraint_unit, least_margin, margins


class Status(enum.StrEnum):
    """How a solve ended, after our judgement of the returned design (cf. scipy's
    ``_status_message``). A str, so records store and compare it as plain text."""

    SOLVED = "solved"
    FEASIBLE_NOT_OPTIMAL = "feasible_not_optimal"
    ITERATION_LIMIT = "iteration_limit"
    EVALUATION_LIMIT = "evaluation_limit"
    TIME_LIMIT = "time_limit"
    INFEASIBLE = "infeasible"
    NUMERICAL_ERROR = "numerical_error"
    CRASHED = "crashed"
    UNSUPPORTED = "unsupported"

    @property
    def message(self) -> str:
        return STATUS_MESSAGES[self]

    @classmethod
    def for_budget(cls, kind: str) -> Status:
        """The status of a :class:`~formulations.program.BudgetExceeded` of this kind."""
        return cls.TIME_LIMIT if kind == "time" else cls.EVALUATION_LIMIT


#: One message per status, in the order a reader checks them.
STATUS_MESSAGES: dict[Status, str] = {
    Status.SOLVED: "converged to a feasible design",
    Status.FEASIBLE_NOT_OPTIMAL: "solver did not report convergence",
    Status.ITERATION_LIMIT: "solver's own iteration limit reached",
    Status.EVALUATION_LIMIT: "evaluation budget exhausted",
    Status.TIME_LIMIT: "time budget exhausted",
    Status.INFEASIBLE: "design violates a constraint (a margin below -zeta_C)",
    Status.NUMERICAL_ERROR: "numerical failure reported by the solver, or a non-finite or "
                            "out-of-bounds design",
    Status.CRASHED: "solver or model raised, or backend unavailable",
    Status.UNSUPPORTED: "the backend cannot serve this program (reason in the message)",
}
#: The status names (stored values), in the order of the table above.
STATUSES = tuple(s.value for s in Status)


@dataclass
class StageRecord:
    """Figures of one stage of a multi-stage solve (the hybrid's DE and local stages)."""

    name: str
    time: float
    nfval: int
    ngrad: int = 0
    generations: int | None = None
    iterations: int | None = None
    reached_feasible: bool | None = None
    status: str | None = None
    native_status: str | None = None


@dataclass
class SolveResult:
    """The record of one planning call.

    ``success`` is the formulation's feasibility test applied by us to the returned design
    (inside [L, U] and max_j C_j <= zeta_C), never the solver's own flag. ``t_calc`` is the
    wall-clock time from scenario and initial guess to the returned design, program
    construction included; ``t_cpu`` is the CPU time of the solving thread over the same
    span (it leaves out time spent waiting for a core, not the slow-down of sharing
    caches and memory: benchmarks/workers.py). ``nfval`` counts model evaluations (each
    finite-difference perturbation counts; a value-and-gradient evaluation counts once);
    ``ngrad`` counts gradient evaluations. ``trace`` is the anytime trace of the best feasible objective.
    """

    backend: str
    preset: str | None
    settings: dict[str, Any]
    x0: list[float]
    x: list[float]
    success: bool
    objective: float
    max_violation: float
    constraints: dict[str, float]
    t_calc: float
    nfval: int
    ngrad: int
    iterations: int | None
    native_status: str
    status: Status
    message: str = ""
    seed: int | None = None
    stages: list[StageRecord] = field(default_factory=list)
    #: Anytime trace: {"nfval": [...], "time": [...], "objective": [...]}, one entry per
    #: improvement of the best feasible objective (see formulations.program.Trace).
    trace: dict[str, list] | None = None
    t_cpu: float = math.nan

    @property
    def t_f(self) -> float:
        return float(self.x[6]) if len(self.x) >= 7 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict (``t_f`` included)."""
        d = asdict(self)
        d["t_f"] = self.t_f
        return d

    @property
    def verdict(self) -> str:
        """One phrase: "solved", "feasible, evaluation budget exhausted", "FAILED (...)"."""
        status = Status(self.status)
        if self.success and status == Status.SOLVED:
            return "solved"
        if self.success:
            return f"feasible, {status.message}"
        if status in (Status.INFEASIBLE, Status.NUMERICAL_ERROR, Status.CRASHED,
                      Status.UNSUPPORTED):
            return f"FAILED ({status.message})"
        return f"FAILED (infeasible design; {status.message})"  # a limit ended it

    def summary(self, objective_unit: str = "") -> str:
        """A few readable lines for the terminal; ``objective_unit`` is the objective's
        (:func:`~idto_study.formulations.units.objective_unit`; the record does not know
        which objective it minimised). Constraints show as the least margin (negative:
        violated), in its constraint's unit."""
        name, least = least_margin(margins(self.constraints))
        lines = [f"{self.backend}{f' [{self.preset}]' if self.preset else ''}: {self.verdict} "
                 f"(status {self.status}; solver said {self.native_status})",
                 f"  t_calc {self.t_calc * 1e3:.1f} ms, nFval {self.nfval}, gradients "
                 f"{self.ngrad}, iterations {self.iterations if self.iterations is not None else '-'}",
                 f"  objective {self.objective:.6g} {bracket(objective_unit)}, least margin "
                 f"{least:.3g} {bracket(constraint_unit(name))} ({name or 'none'}), "
                 f"t_f {self.t_f:.4g} s",
                 "  design " + np.array2string(np.asarray(self.x), precision=4, separator=", ")
                 + " [m/s^2 x 6, s]"]
        for s in self.stages:
            lines.append(f"  stage {s.name}: {s.time * 1e3:.1f} ms, nFval {s.nfval}"
                         + (f", generations {s.generations}" if s.generations is not None else "")
                         + (f", reached F_p = 0: {s.reached_feasible}"
                            if s.reached_feasible is not None else ""))
        if self.message:
            lines.append(f"  note: {self.message}")
        return "\n".join(lines)
