"""The planning problem as one Drake ``MathematicalProgram``.

:func:`build_program` wraps any model with the :class:`ModelLike` interface (the IDTO
:class:`~formulations.model.TrajectoryModel`, or a small test problem) into a program
with 7 (in general n) variables, their bounding box, one cost and one vector
constraint ``-inf <= c(x) <= 0``. Both callbacks go through one :class:`CountingEvaluator`
that caches by x (a solver asks for cost and constraints at the same x: the model runs
once), counts model evaluations (values and gradients separately, for nFval), records
the best point seen, and enforces the solve's evaluation and wall-clock budgets.
"""
from __future__ import annotations

import contextlib
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import Binding, Constraint, Cost, MathematicalProgram

from idto_study.formulations.model import Evaluation
from idto_study.formulations.problem import GRADIENT_MODES
from idto_study.formulations.stop_test import FminconStop, StopTestMet

FD_STEP = float(np.sqrt(np.finfo(float).eps))  # fmincon's FiniteDifferenceStepSize default
#: The forward-difference step rule, named in the identity of every run that uses it.
FD_STEP_RULE = "fmincon: sqrt(eps) sign'(x) max(|x|, 1), reversed at a bound"
#: What a budget stop returns: the best design seen (ours) or the last iterate (fmincon's
#: exitflag 0: its current point, which may be infeasible).
RETURNED = ("best", "final")


class ModelLike(Protocol):
    """What the program builder and the solvers need of a model."""

    lower: np.ndarray
    upper: np.ndarray
    constraint_names: tuple[str, ...]  # the max-aggregated C_j (the feasibility judge)
    program_constraint_names: tuple[str, ...]  # the program's constraint vector

    def evaluate(self, designs: np.ndarray, grad: bool = False) -> Evaluation: ...
    def penalty(self, c_max: np.ndarray) -> np.ndarray: ...
    def feasible(self, designs: np.ndarray, c_max: np.ndarray) -> np.ndarray: ...


class BudgetExceeded(RuntimeError):
    """Raised from inside a model callback when a solve's budget is spent.

    ``kind`` is ``"evaluations"`` or ``"time"``. Solvers that swallow callback exceptions
    (NLopt) are caught by the evaluator's ``exceeded`` flag instead.
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass
class Counters:
    """Model-evaluation counts of one solve (nFval = ``values``)."""

    values: int = 0  # designs evaluated (each FD perturbation counts)
    gradients: int = 0  # gradient evaluations (exact, or one FD sweep)
    batches: int = 0  # model calls (a DE generation is one)


@dataclass(frozen=True)
class Budget:
    """Limits of a solve, or of one stage of it: model evaluations and a deadline.

    The one route by which every limit reaches a solver (cf. pymoo's terminations):
    the solve's budget, a stage's own limit (the hybrid's DE time, its local-stage
    evaluations) and a backend's native time option are all read from a Budget, and
    budgets compose with ``&`` into the tighter of each limit. ``max_evaluations`` caps
    the evaluator's count (absolute, so a stage budget is made with ``used=``), and
    ``deadline`` is an absolute ``time.perf_counter()`` value; ``deadline_name`` says
    which limit the deadline is, for stop reasons.
    """

    max_evaluations: int | None = None
    deadline: float | None = None
    deadline_name: str = "deadline"

    @classmethod
    def within(cls, evaluations: int | None = None, seconds: float | None = None, *,
               used: int = 0, start: float | None = None, name: str = "deadline") -> Budget:
        """At most ``evaluations`` more than ``used`` and ``seconds`` from ``start`` (now)."""
        if seconds is not None:
            start = time.perf_counter() if start is None else start
        return cls(None if evaluations is None else used + evaluations,
                   None if seconds is None else start + seconds, name)

    def __and__(self, other: Budget) -> Budget:
        evals = [b for b in (self.max_evaluations, other.max_evaluations) if b is not None]
        deadlines = [b for b in (self, other) if b.deadline is not None]
        first = min(deadlines, key=lambda b: b.deadline) if deadlines else None
        return Budget(min(evals) if evals else None,
                      first.deadline if first else None,
                      first.deadline_name if first else "deadline")

    def expired(self, used: int, more: int = 0, now: float | None = None) -> str | None:
        """``"time"`` or ``"evaluations"`` if ``more`` evaluations after ``used`` would
        break a limit, else None."""
        if self.deadline is not None and (time.perf_counter() if now is None else now) > self.deadline:
            return "time"
        if self.max_evaluations is not None and used + more > self.max_evaluations:
            return "evaluations"
        return None


@dataclass
class BestPoint:
    """Best design seen: feasible with lowest objective, else lowest max violation."""

    x: np.ndarray | None = None
    objective: float = np.inf
    violation: float = np.inf
    feasible: bool = False

    def offer(self, x: np.ndarray, objective: float, violation: float, feasible: bool) -> bool:
        """Keep ``x`` if it is better; True when it is a new best *feasible* objective."""
        if not np.isfinite(objective) or not np.isfinite(violation):
            return False
        improves = feasible and (not self.feasible or objective < self.objective)
        better = improves or (not feasible and not self.feasible and violation < self.violation)
        if better:
            self.x, self.objective, self.violation, self.feasible = (
                np.array(x, float), float(objective), float(violation), bool(feasible))
        return improves


class Trace:
    """Anytime trace of one solve: the best feasible objective each time it improves.

    Entries are (nFval, seconds since ``origin``, objective), nFval being the count
    after the evaluation that found the point (a DE generation is counted whole).
    An improvement smaller than ``rel_step`` (relative) of the last entry is not a new
    entry, which keeps a trace to a few dozen entries; the last entry is always the
    final best (see :meth:`close`), so time-to-target is exact for any target that is
    not within ``rel_step`` of an entry's value.
    """

    def __init__(self, origin: float | None = None, rel_step: float = 1e-6) -> None:
        self.origin = time.perf_counter() if origin is None else origin
        self.rel_step = rel_step
        self.nfval: list[int] = []
        self.time: list[float] = []
        self.objective: list[float] = []
        self._pending: tuple[int, float, float] | None = None

    def add(self, nfval: int, objective: float) -> None:
        t = time.perf_counter() - self.origin
        last = self.objective[-1] if self.objective else None
        if last is not None and last - objective <= self.rel_step * abs(last):
            self._pending = (nfval, t, objective)  # too small a step: keep as final only
            return
        self._pending = None
        self.nfval.append(nfval)
        self.time.append(t)
        self.objective.append(float(objective))

    def close(self) -> None:
        """Append a pending final best so the last entry is the best objective found."""
        if self._pending is not None:
            n, t, f = self._pending
            self.nfval.append(n)
            self.time.append(t)
            self.objective.append(float(f))
            self._pending = None

    def to_dict(self) -> dict[str, list]:
        """Compact plain form for the store (times in seconds, rounded to 1 us)."""
        self.close()
        return {"nfval": list(self.nfval), "time": [round(t, 6) for t in self.time],
                "objective": list(self.objective)}


class CountingEvaluator:
    """Cached, counted, budgeted access to a model at single designs and batches.

    Parameters
    ----------
    model : ModelLike
    gradient : {"exact", "fd"}
        ``fd`` mimics the paper's fmincon setup: forward differences with fmincon's
        default step sqrt(eps) sign'(x_j) max(|x_j|, 1) (sign'(0) = 1; the step is
        reversed where it would leave the bounds), every perturbed evaluation counted.
    cache_size : int
        Designs kept (by exact bytes of x).
    """

    def __init__(self, model: ModelLike, gradient: str = "exact", cache_size: int = 4) -> None:
        if gradient not in GRADIENT_MODES:
            raise ValueError(f"gradient = {gradient!r}: use one of {list(GRADIENT_MODES)}")
        self.model = model
        self.gradient = gradient
        self.counters = Counters()
        self.budget = Budget()
        self.best = BestPoint()
        self.trace: Trace | None = None  # set per solve by reset(trace=...)
        self.exceeded: BudgetExceeded | None = None
        self.fault: Exception | None = None  # first exception raised by the model
        #: Called as ``on_best(x, objective, feasible, nfval)`` when the best point changes
        #: (a watchdog outside the process reads it if the solve has to be killed).
        self.on_best: Callable[[np.ndarray, float, bool, int], None] | None = None
        self._cache: OrderedDict[bytes, list] = OrderedDict()  # [evaluation, gradient asked]
        self._cache_size = cache_size
        self.returned = "best"
        self.started = time.perf_counter()  # when the solve's clock started (reset sets it)
        #: An emulated stop test (set by a backend for its solve): at each design computed
        #: with its gradient; :class:`StopTestMet` ends the solve, ``stopped`` keeps it.
        self.stop_test: FminconStop | None = None
        self.stopped: StopTestMet | None = None
        self.last_x: np.ndarray | None = None  # the last design evaluated
        self.last_iterate: np.ndarray | None = None  # the last one a gradient was asked at

    def reset(self, budget: Budget | None = None, trace: Trace | None = None,
              returned: str = "best", started: float | None = None) -> None:
        """Start a new solve: zero the counters, forget the cache and best point.

        ``trace``, when given, records every improvement of the best feasible objective;
        ``returned`` is what :meth:`fallback` gives when a budget stops the solve;
        ``started`` is the ``time.perf_counter()`` at which the solve's clock (t_calc)
        started (now, when not given), from which a backend's own deadline is counted.
        """
        if returned not in RETURNED:
            raise ValueError(f"returned = {returned!r}: use one of {list(RETURNED)}")
        self.started = time.perf_counter() if started is None else float(started)
        self.returned = returned
        self.last_x = self.last_iterate = None
        self.counters = Counters()
        self.budget = budget or Budget()
        self.best = BestPoint()
        self.trace = trace
        self.exceeded = None
        self.fault = None
        self.stop_test = self.stopped = None
        self._cache.clear()

    def fallback(self, x0: np.ndarray) -> np.ndarray:
        """The design a solve stopped from outside returns: the best seen (``returned =
        "best"``) or the final iterate (``"final"``: the last design a gradient was asked
        at, else the last evaluated, as fmincon returns its current point), else ``x0``."""
        if self.returned == "final":
            last = self.last_iterate if self.last_iterate is not None else self.last_x
        else:
            last = self.best.x
        return np.array(last if last is not None else x0, float)

    # -- budget ---------------------------------------------------------------------
    @contextlib.contextmanager
    def limited(self, stage: Budget) -> Iterator[Budget]:
        """Within the block, the budget is the current one ``&`` ``stage`` (a stage's limit)."""
        outer = self.budget
        self.budget = outer & stage
        try:
            yield self.budget
        finally:
            self.budget = outer

    def _charge(self, n_designs: int) -> None:
        if self.exceeded is not None:
            raise self.exceeded
        kind = self.budget.expired(self.counters.values, n_designs)
        if kind == "time":
            self.exceeded = BudgetExceeded("time", "wall-clock budget exceeded")
        elif kind == "evaluations":
            self.exceeded = BudgetExceeded(
                "evaluations", f"evaluation budget of {self.budget.max_evaluations} exceeded")
        if self.exceeded is not None:
            raise self.exceeded
        self.counters.values += n_designs
        self.counters.batches += n_designs > 0

    def _model(self, x: np.ndarray, grad: bool = False) -> Evaluation:
        # Remember a model fault: some solvers (NLopt) swallow callback exceptions.
        try:
            return self.model.evaluate(x, grad=grad)
        except Exception as exc:
            if self.fault is None:
                self.fault = exc
            raise

    def _record(self, x: np.ndarray, ev: Evaluation) -> None:
        self.last_x = x[-1]
        feas = self.model.feasible(x, ev.c_max)
        viol = np.maximum(ev.c_max.max(axis=-1), 0.0)
        # one design: it is the candidate (BestPoint.offer refuses a non-finite one itself)
        i = 0 if x.shape[0] == 1 else batch_candidate(ev.objective, viol, feas)
        if i is None:
            return
        # A batch offered one design at a time ends where its best candidate is offered.
        self.offer(x[i], ev.objective[i], viol[i], bool(feas[i]))

    def offer(self, x: np.ndarray, objective: float, violation: float, feasible: bool) -> None:
        """Offer a design judged on this model as the best point (with its trace entry and
        ``on_best`` call): each evaluated design is, and so is the best design of a
        compiled solver that evaluated the model outside the evaluator
        (:func:`runners.backends.realtime.compiled_polish`)."""
        before = self.best.x
        improved = self.best.offer(x, objective, violation, feasible)
        if improved and self.trace is not None:
            self.trace.add(self.counters.values, self.best.objective)
        if self.on_best is not None and self.best.x is not before:
            b = self.best
            self.on_best(b.x, b.objective, b.feasible, self.counters.values)

    # -- evaluation -----------------------------------------------------------------
    def batch(self, designs: np.ndarray) -> Evaluation:
        """Values for a batch (B, n) in one model call; each design counts once."""
        x = np.atleast_2d(np.asarray(designs, float))
        self._charge(x.shape[0])
        ev = self._model(x)
        self._record(x, ev)
        return ev

    def screen(self, model: ModelLike, designs: np.ndarray, grad: bool = False) -> Evaluation:
        """Values (with ``grad``, and exact gradients) for a batch on another model of the
        same problem (e.g. a coarse grid): counted and budgeted like :meth:`batch` (a
        value with its gradient is one evaluation), but never a best point or a trace
        entry (the judge is the full model)."""
        x = np.atleast_2d(np.asarray(designs, float))
        self._charge(x.shape[0])
        self.counters.gradients += x.shape[0] if grad else 0
        try:
            return model.evaluate(x, grad=grad)
        except Exception as exc:
            if self.fault is None:
                self.fault = exc
            raise

    def at(self, design: np.ndarray, grad: bool = False) -> Evaluation:
        """Values (and gradients) at one design, from the cache when possible.

        Once a solve has asked for a gradient, a value at a new design is computed with
        its exact gradient (the kernel's pass costs less than a value pass and a gradient
        pass: gradient solvers ask for the gradient at almost every point they evaluate).
        The gradient is counted when it is asked for, so counts and results are the same.
        """
        if self.stopped is not None:  # the solver called again after the test was met
            raise self.stopped
        x = np.asarray(design, float).reshape(1, -1)
        if grad:
            self.last_iterate = x[0].copy()
        key = x.tobytes()
        entry = self._cache.get(key)
        hit = entry[0] if entry is not None else None
        if hit is not None and (not grad or hit.d_objective is not None):
            self._cache.move_to_end(key)
            if grad and not entry[1]:  # computed with the value: asked for only now
                entry[1] = True
                self.counters.gradients += 1
                if self.stop_test is not None:
                    self._check_stop(x[0], hit)
            return hit
        if grad and self.gradient == "fd":
            ev = self._forward_differences(x, hit)
        elif grad:
            # Value+gradient counts as one evaluation (formulation); a value already
            # computed at this x costs nothing more than the gradient.
            self._charge(0 if hit is not None else 1)
            ev = self._model(x, grad=True)
            self.counters.gradients += 1
        else:
            self._charge(1)
            eager = self.gradient == "exact" and self.counters.gradients > 0
            ev = self._model(x, grad=eager)
        if hit is None:
            self._record(x, ev)
        self._cache[key] = [ev, grad]
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        if grad and self.stop_test is not None:
            self._check_stop(x[0], ev)
        return ev

    def _check_stop(self, x: np.ndarray, ev: Evaluation) -> None:
        reason = self.stop_test(x, ev.d_objective[0], ev.d_constraints[0], ev.constraints[0],
                                self.model.lower, self.model.upper)
        if reason is not None:
            self.stopped = StopTestMet(x, reason)
            raise self.stopped

    def _forward_differences(self, x: np.ndarray, hit: Evaluation | None) -> Evaluation:
        step = fd_steps(x[0], self.model.lower, self.model.upper)
        pts = x + np.diag(step)
        if hit is None:
            pts = np.vstack([x, pts])
        self._charge(pts.shape[0])
        ev = self._model(pts)
        base = hit or Evaluation(ev.objective[:1], ev.constraints[:1], ev.c_max[:1])
        off = 0 if hit is not None else 1
        d_obj = ((ev.objective[off:] - base.objective[0]) / step)[None, :]
        d_con = ((ev.constraints[off:] - base.constraints[0]) / step[:, None]).T[None]
        self.counters.gradients += 1
        return Evaluation(base.objective, base.constraints, base.c_max, d_obj, d_con)


def batch_candidate(objective: np.ndarray, violation: np.ndarray, feasible: np.ndarray) -> int | None:
    """The design of a batch that :meth:`BestPoint.offer` keeps if offered in order: the
    first finite feasible one of least objective, else (none feasible) the first of least
    violation; None when no design is finite."""
    finite = np.isfinite(objective) & np.isfinite(violation)
    feas = finite & feasible
    if feas.any():
        return int(np.argmin(np.where(feas, objective, np.inf)))
    if finite.any():
        return int(np.argmin(np.where(finite, violation, np.inf)))
    return None


def fd_steps(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """fmincon's forward-difference steps: sqrt(eps) sign'(x) max(|x|, TypicalX = 1), with
    sign'(0) = 1, reversed where x + step would leave [lower, upper] (fmincon keeps its
    interior-point iterates within bounds, finite-difference points included)."""
    sign = np.where(x < 0.0, -1.0, 1.0)
    step = FD_STEP * sign * np.maximum(np.abs(x), 1.0)
    out = (x + step > upper) | (x + step < lower)
    return np.where(out, -step, step)


@dataclass
class PlanningProgram:
    """A built program with its model, evaluator and bindings."""

    prog: MathematicalProgram
    x: np.ndarray  # decision variables
    model: ModelLike
    evaluator: CountingEvaluator
    cost: Binding[Cost]
    constraint: Binding[Constraint]

    @property
    def lower(self) -> np.ndarray:
        return self.model.lower

    @property
    def upper(self) -> np.ndarray:
        return self.model.upper


def build_program(model: ModelLike, gradient: str = "exact") -> PlanningProgram:
    """Wrap a model into a Drake ``MathematicalProgram``.

    Parameters
    ----------
    model : ModelLike
        Provides bounds, ``evaluate`` (batched, optional exact gradients) and the names.
    gradient : {"exact", "fd"}
        How the callbacks obtain derivatives when a solver asks for them.

    Returns
    -------
    PlanningProgram
    """
    ev = CountingEvaluator(model, gradient)
    prog = MathematicalProgram()
    n = len(model.lower)
    x = prog.NewContinuousVariables(n, "xi")
    prog.AddBoundingBoxConstraint(model.lower, model.upper, x)

    def cost(z: np.ndarray):
        if z.dtype == object:  # AutoDiffXd: keep the chain rule through the solver's seed
            e = ev.at(ExtractValue(z).ravel(), grad=True)
            return AutoDiffXd(float(e.objective[0]), e.d_objective[0] @ ExtractGradient(z))
        return float(ev.at(z).objective[0])

    rows_of = getattr(model, "two_sided_rows", None)
    two_sided = rows_of() if rows_of is not None else None
    if two_sided is None:
        rows: slice | np.ndarray = slice(None)
        lb = np.full(len(model.program_constraint_names), -np.inf)
    else:  # per-node limits as two-sided rows (the same constraints, fewer rows)
        rows, lb = two_sided

    def constraint(z: np.ndarray):
        if z.dtype == object:
            e = ev.at(ExtractValue(z).ravel(), grad=True)
            return InitializeAutoDiff(e.constraints[0][rows],
                                      e.d_constraints[0][rows] @ ExtractGradient(z))
        return ev.at(z).constraints[0][rows]

    cost_b = prog.AddCost(cost, vars=x, description="objective")
    con_b = prog.AddConstraint(constraint, lb=lb, ub=np.zeros(len(lb)), vars=x,
                               description="constraints")
    return PlanningProgram(prog, x, model, ev, cost_b, con_b)
