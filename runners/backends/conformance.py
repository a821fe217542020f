"""The extension checks of one backend, run from outside: ``idto-study check-backend NAME``.

What the test suite asks of every built-in backend (tests/test_solve.py: faults, budgets,
determinism, caller errors) and of an added one (tests/test_extensions.py,
tests/test_plugins.py), as one library function a solver author can run on a backend of
their own before a study: its declaration, a tiny solve of a real problem, the budgets,
the seeds, the dense judge of its design and the records of a broken model. Each check
gives a :class:`Check` (pass, fail or skip, with a one-line reason and, on a failure,
the fix); none changes anything on disk.
"""
from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError
from typing import Any

import numpy as np

from idto_study.formulations.audit import dense_judge
from idto_study.formulations.model import Evaluation, model_for
from idto_study.formulations.problem import Problem
from idto_study.runners.backends.base import Backend, Param, get_backend
from idto_study.runners.backends.result import STATUSES, SolveResult, Status
from idto_study.runners.backends.solve import solve

__all__ = ["Check", "check_backend", "CHECKS"]

#: The tiny solve: an evaluation budget that takes a second or so, and a time budget
#: far above it (a backend that needs more has a slow path worth knowing about).
TINY_EVALUATIONS = 400
TINY_TIME = 30.0
#: The budget checks: a few evaluations; half a second on a model slowed to 50 ms a call.
FEW_EVALUATIONS = 25
SHORT_TIME = 0.5
SLOW_CALL = 0.05
#: What a run may overrun its time budget by (the evaluator stops it at its next call).
TIME_SLACK = 2.0
#: The ends of a run's seed range (``solver_seed``: 32-bit unsigned), and a second seed.
SEED_LOW, SEED_HIGH, SEED_OTHER = 0, 2**32 - 1, 1
#: The start of every solve of the checks (one start, so that only the seed differs).
START_SEED = 12345
#: How :func:`solve` begins the message of a returned design it refuses.
REFUSED_DESIGN = "solver returned a"
#: Where docs/contributing.md says what a backend receives and returns.
CONTRACT = "docs/contributing.md#the-backend-contract"


@dataclass(frozen=True)
class Check:
    """One check's outcome: ``"pass"``, ``"fail"`` or ``"skip"``, and why."""

    name: str
    outcome: str
    detail: str

    @property
    def failed(self) -> bool:
        return self.outcome == "fail"

    def line(self) -> str:
        return f"{self.outcome.upper():4s}  {self.name:<14s} {self.detail}"


class _Faulty:
    """A model with a fault in every evaluation: ``nan`` (NaN objective, constraints and
    derivatives), ``raise`` (a RuntimeError) or ``slow`` (:data:`SLOW_CALL` s a call); or
    ``spy``, no fault: every design asked for is hashed in order (:meth:`digest`), which
    tells two runs apart even when both return their start."""

    MESSAGE = "injected model fault (check-backend)"

    def __init__(self, model: Any, mode: str) -> None:
        self._model, self.mode = model, mode
        self._seen = hashlib.sha256()

    def __getattr__(self, name: str) -> Any:  # bounds, names, penalty, feasible, problem
        return getattr(self._model, name)

    def evaluate(self, designs: np.ndarray, grad: bool = False) -> Evaluation:
        if self.mode == "raise":
            raise RuntimeError(self.MESSAGE)
        if self.mode == "slow":
            time.sleep(SLOW_CALL)
        self._seen.update(np.ascontiguousarray(designs, float).tobytes() + bytes([grad]))
        ev = self._model.evaluate(designs, grad)
        if self.mode != "nan":
            return ev
        return Evaluation(*(None if a is None else np.full_like(a, np.nan)
                            for a in (ev.objective, ev.constraints, ev.c_max, ev.d_objective,
                                      ev.d_constraints)))

    def digest(self) -> str:
        return self._seen.hexdigest()


@dataclass
class _Subject:
    """The backend under check, the problem of its solves and their one start."""

    name: str
    backend: Backend
    problem: Problem
    x0: np.ndarray

    def solve(self, target: Any = None, *, seed: int = SEED_LOW, **budget: Any) -> SolveResult:
        """One solve of ``target`` (default: the problem) from the start, with ``seed``,
        within ``budget`` (default: the tiny solve's)."""
        budget = budget or dict(max_evaluations=TINY_EVALUATIONS, max_time=TINY_TIME)
        return solve(self.problem if target is None else target, self.name, x0=self.x0,
                     seed=seed, **budget)


Verdict = tuple[str, str]  # ("pass" | "fail" | "skip", the one-line reason)


def _pass(detail: str) -> Verdict:
    return "pass", detail


def _fail(detail: str) -> Verdict:
    return "fail", detail


def declared(s: _Subject) -> Verdict:
    """Name, description, version, seed flag and settings are declared, each setting's
    default within its own type and range, and the solver code's version is known."""
    be, cls = s.backend, type(s.backend)
    for attr, kind in (("name", str), ("description", str), ("version", str), ("stochastic", bool)):
        if not isinstance(getattr(cls, attr, None), kind):
            return _fail(f"{cls.__name__}.{attr} must be a {kind.__name__} -- fix: set it on "
                         f"the class ({CONTRACT})")
    bad = [k for k, p in be.parameters.items() if not (isinstance(k, str) and isinstance(p, Param))]
    if bad:
        return _fail(f"parameters {bad}: each must be a Param -- fix: declare "
                     "Param(default, doc, type, ...)")
    for k, p in be.parameters.items():
        try:
            p.coerce(k, p.default)
        except ValueError as exc:
            return _fail(f"the default of {k} is refused by its own declaration ({exc}) -- fix: "
                         "correct its type, range or choices")
    try:
        code = be.solver_version(be.settings())
    except PackageNotFoundError:
        return _fail(f"solver_library = {cls.solver_library!r} is not an installed distribution "
                     "-- fix: name the pip package whose code it runs")
    return _pass(f"{code}; {len(be.parameters)} setting(s), each default within its type and "
                 "range")


def available(s: _Subject) -> Verdict:
    """The backend can run here (:meth:`Backend.available`); the solves need it."""
    ok, why = s.backend.available()
    return _pass("available here") if ok else _fail(f"not available here: {why}")


def settings(s: _Subject) -> Verdict:
    """Unknown settings and values outside a declared range or choice list are refused."""
    be = s.backend
    probes: list[tuple[str, Any]] = [("__not_a_setting__", 1)]
    for k, p in be.parameters.items():
        if p.choices is not None:
            probes.append((k, object()))
        elif p.type in (int, float) and p.low is not None:
            probes.append((k, p.type(p.low) - 1))
    taken = [k for k, v in probes if not _refused(be, {k: v})]
    if taken:
        return _fail(f"{taken} took an invalid value -- fix: declare each setting as a Param "
                     "(its type, range or choices), and keep Backend.settings")
    return _pass(f"an unknown name and {len(probes) - 1} out-of-range value(s) refused")


def _refused(be: Backend, overrides: dict[str, Any]) -> bool:
    try:
        be.settings(overrides)
    except ValueError:
        return True
    return False


def tiny_solve(s: _Subject) -> Verdict:
    """A solve of the problem within a small budget gives a valid record: a status of its
    own, a finite design inside the bounds, the budget kept."""
    r = s.solve()
    where = f"{s.problem.scenario.name}: {r.status}"
    # A solver may fail (its own numerical_error is a result); a raise, a refusal or a
    # design the judge cannot take (non-finite, out of bounds) is the adapter's fault.
    refused = r.status == Status.NUMERICAL_ERROR and r.message.startswith(REFUSED_DESIGN)
    if r.status in (Status.CRASHED, Status.UNSUPPORTED) or refused:
        return _fail(f"{where}: {r.message or r.native_status} -- fix: see the message "
                     f"({CONTRACT})")
    if r.nfval > TINY_EVALUATIONS or r.t_calc > TINY_TIME + TIME_SLACK:
        return _fail(f"{where}: nfval {r.nfval}, {r.t_calc:.1f} s, over the budget of "
                     f"{TINY_EVALUATIONS} evaluations / {TINY_TIME:g} s")
    return _pass(f"{where}, F = {r.objective:.6g}, {'feasible' if r.success else 'infeasible'} "
                 f"at the nodes, nfval {r.nfval}/{TINY_EVALUATIONS}, {r.t_calc:.2f} s")


def budgets(s: _Subject) -> Verdict:
    """An evaluation budget and a time budget stop the solve (``BudgetExceeded``, raised by
    the evaluator, is not swallowed into more work)."""
    r = s.solve(max_evaluations=FEW_EVALUATIONS, max_time=TINY_TIME)
    if r.status == Status.CRASHED or r.nfval > FEW_EVALUATIONS:
        return _fail(f"max_evaluations {FEW_EVALUATIONS}: {r.status}, nfval {r.nfval} -- fix: let "
                     f"BudgetExceeded propagate, or catch it and return ({r.message})")
    slow = s.solve(_Faulty(model_for(s.problem), "slow"), max_time=SHORT_TIME)
    if slow.status == Status.CRASHED or slow.t_calc > SHORT_TIME + TIME_SLACK:
        return _fail(f"max_time {SHORT_TIME:g} s: {slow.status} after {slow.t_calc:.2f} s -- fix: "
                     "evaluate through pp.evaluator (it raises BudgetExceeded at the deadline) "
                     "and do no long work between evaluations")
    return _pass(f"max_evaluations {FEW_EVALUATIONS}: {r.status} at nfval {r.nfval}; max_time "
                 f"{SHORT_TIME:g} s on a slow model: {slow.status} after {slow.t_calc:.2f} s")


def _trail(s: _Subject, seed: int) -> tuple[str, SolveResult]:
    """A tiny solve from the check's start with ``seed``: the hash of every design it
    asked for, in order, and its record."""
    spy = _Faulty(model_for(s.problem), "spy")
    r = s.solve(spy, seed=seed)
    return spy.digest(), r


def seeds(s: _Subject) -> Verdict:
    """A stochastic backend: the same seed asks for the same designs at both ends of the
    seed range (0 is not "the clock", 2**32 - 1 is taken), another seed for others. A
    deterministic one: the same designs whatever the seed."""
    first, r = _trail(s, SEED_LOW)
    other, _ = _trail(s, SEED_OTHER)
    if not s.backend.stochastic:
        if first != other:
            return _fail("stochastic = False, but seeds 0 and 1 asked for different designs "
                         "from one start -- fix: declare stochastic = True and draw from the "
                         "run's seed")
        return _pass("deterministic: seeds 0 and 1 asked for the same designs from one start")
    for seed in (SEED_LOW, SEED_HIGH):
        a, ra = (first, r) if seed == SEED_LOW else _trail(s, seed)
        b, _ = _trail(s, seed)
        if ra.status == Status.CRASHED:
            return _fail(f"seed {seed}: crashed ({ra.message}) -- fix: map the run's seed "
                         "(0 .. 2**32 - 1) into what the library takes, e.g. "
                         f"seed % (2**32 - 1) + 1 ({CONTRACT})")
        if a != b:
            return _fail(f"seed {seed} gave two different runs (does the library read {seed} as "
                         "'seed from the clock'?) -- fix: pass the seed on, mapped e.g. "
                         f"seed % (2**32 - 1) + 1 ({CONTRACT})")
    if first == other:
        return _fail("seeds 0 and 1 asked for the same designs from one start -- fix: pass the "
                     "run's seed to the library (or declare stochastic = False)")
    return _pass(f"seeds {SEED_LOW} and {SEED_HIGH} each repeat their run; seed {SEED_OTHER} "
                 "asks for other designs")


def dense(s: _Subject) -> Verdict:
    """A tiny solve of the padded problem (``padding = "spacing"``, what a design that
    must hold between the nodes is solved with) returns a design that, feasible at the
    nodes, holds on the dense judge's points too (strict, at zeta_C): one that spends
    the node tolerance may not."""
    padded = s.problem.with_model(padding="spacing")
    r = s.solve(padded)
    if not r.success:
        return "skip", "the padded tiny solve's design is infeasible at the nodes: nothing to judge"
    d = dense_judge(s.problem, np.asarray(r.x))
    node = max(r.constraints.values()) if r.constraints else 0.0
    if not d["feasible"]:
        return _fail(f"padded, feasible at the nodes (max C_j {node:.3g}) but violated by "
                     f"{d['max_violation']:.3g} on {d['samples']} points of its path -- fix: "
                     "return your best strictly feasible design (max C_j <= 0), not one within "
                     f"the tolerance such as pp.evaluator.best.x ({CONTRACT})")
    return _pass(f"padded: feasible at the nodes (max C_j {node:.3g}) and on {d['samples']} "
                 "points of its path")


def faults(s: _Subject) -> Verdict:
    """A model that returns NaN, or raises, gives a failed record (no exception, no hang)."""
    model = model_for(s.problem)
    out = []
    for mode, expected in (("nan", None), ("raise", Status.CRASHED)):
        r = s.solve(_Faulty(model, mode))
        if r.success or (expected is not None and r.status != expected):
            return _fail(f"a {mode} model gave {r.status} (success {r.success}) -- fix: return "
                         "a design the evaluator gave you, and let its exceptions propagate")
        out.append(f"{mode}: {r.status}")
    return _pass("failed records, " + ", ".join(out))


#: The checks in the order they run, by the name each line shows; a solve check is
#: skipped when a gate (its declaration, its availability) failed.
CHECKS: dict[str, Callable[[_Subject], Verdict]] = {
    "declared": declared, "available": available, "settings": settings,
    "tiny solve": tiny_solve, "budgets": budgets, "seeds": seeds, "dense judge": dense,
    "faults": faults}
_GATES = ("declared", "available")


def check_backend(name: str, problem: Problem,
                  say: Callable[[Check], None] | None = None) -> list[Check]:
    """Run :data:`CHECKS` on the backend ``name``, solving ``problem`` (e.g. Exp 1).

    Parameters
    ----------
    name : str
        A registered backend (its plugin imported already).
    problem : Problem
        The problem of the solves.
    say : callable, optional
        Told each check as it ends (the CLI prints its line).

    Returns
    -------
    list of Check
        One per check; a check that raised is a failure naming the exception.

    Raises
    ------
    ValueError
        ``name`` is not a registered backend.
    """
    be = get_backend(name)
    lo, hi = np.asarray(problem.bounds.lower), np.asarray(problem.bounds.upper)
    subject = _Subject(name, be, problem, np.random.default_rng(START_SEED).uniform(lo, hi))
    out: list[Check] = []
    for label, check in CHECKS.items():
        gate = next((c for c in out if c.name in _GATES and c.failed), None)
        if gate is not None and label not in _GATES:
            c = Check(label, "skip", f"needs '{gate.name}'")
        else:
            c = Check(label, *_guarded(check, subject))
        out.append(c)
        if say is not None:
            say(c)
    return out


def _guarded(check: Callable[[_Subject], Verdict], subject: _Subject) -> Verdict:
    """The check's outcome; one that raised (e.g. an Outcome with an unknown hint, which
    :func:`solve` refuses) is a failure with the exception's first line."""
    try:
        return check(subject)
    except Exception as exc:  # a check reports, it does not raise
        text = (str(exc).splitlines() or [""])[0]
        fix = (f"Outcome.hint must be one of {list(STATUSES)}" if "is not a valid Status" in text
               else f"see {CONTRACT}")
        return _fail(f"raised {type(exc).__name__}: {text} -- fix: {fix}")
