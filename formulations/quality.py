"""Solution quality: reference optima as data, the gap to them and success at a target tau.

An optima file (the packaged ``study/data/optima.json``, written by ``idto-study optima``,
see :mod:`runners.studies.optimum_search`) holds one entry per problem: its design, objective, max C_j,
how it was found and certified, and the commit. A problem is identified by
:func:`problem_key`, a hash of every field that changes the objective or the feasible
set under the judge (aircraft, limits, bounds, boundary state, scenario geometry, N,
objective, zeta_C); the aggregation, KS rho and gradient mode change only what the
solver sees, so they share the reference.

The reference is "best known", not proven global (formulation, "Solution quality").
Solvers never read this file: the runner's parent process and the report do, after
the solve.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import ConfigError, Problem, problem_key

#: Quality targets tau (formulation: success at tau = feasible and gap <= tau).
TAUS: tuple[float, ...] = (1e-1, 1e-2, 1e-3)
#: The headline target ("within 1 %").
HEADLINE_TAU = 1e-2
#: Relative improvement above which a certification solve, or a study run, counts as
#: having beaten the reference.
IMPROVEMENT_TOL = 1e-7


def tau_label(tau: float) -> str:
    """``0.01`` -> ``"tau_1e-02"`` (a record key)."""
    return f"tau_{tau:.0e}"


def gap(objective: float, reference: float) -> float:
    """Relative gap (F - F*) / |F*| (NaN when either is missing or F* = 0)."""
    if not (math.isfinite(objective) and math.isfinite(reference)) or reference == 0.0:
        return math.nan
    return (objective - reference) / abs(reference)


@dataclass
class Optimum:
    """One committed reference optimum."""

    key: str
    scenario: str
    objective_name: str
    n_nodes: int
    objective: float
    design: list[float]
    max_constraint: float
    constraints: dict[str, float]
    found_by: str
    certification: dict[str, Any] = field(default_factory=dict)
    certified: bool = False
    commit: str = ""
    date: str = ""

    @property
    def t_f(self) -> float:
        return float(self.design[6])


@dataclass
class ReferenceOptima:
    """The entries of an optima file, by problem key."""

    path: Path
    entries: dict[str, Optimum] = field(default_factory=dict)

    def get(self, problem: Problem) -> Optimum | None:
        return self.entries.get(problem_key(problem))

    def put(self, optimum: Optimum) -> None:
        self.entries[optimum.key] = optimum

    def save(self, path: str | Path | None = None) -> Path:
        out = Path(path or self.path)
        out.parent.mkdir(parents=True, exist_ok=True)
        items = sorted(self.entries.values(), key=lambda o: (o.objective_name, o.scenario,
                                                             o.n_nodes))
        data = {"about": "Reference optima (best known, not proven global) of the IDTO "
                         "problems; written by 'idto-study optima', read by the runner "
                         "and the report. See docs in runners/studies/optimum_search.py.",
                "optima": [asdict(o) for o in items]}
        # Whole or not at all: an interrupted or failed write leaves the previous file.
        tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
        try:
            tmp.write_text(json.dumps(data, indent=1) + "\n")
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
        return out

    def describe(self, problem: Problem) -> str:
        """Why there is no reference for ``problem`` (for messages)."""
        return (f"no reference optimum for {problem.scenario.name}, objective "
                f"{problem.model.objective}, N = {problem.model.n_nodes} in {self.path}; "
                "run 'idto-study optima' for it")


def load_optima(path: str | Path) -> ReferenceOptima:
    """Read an optima file (a missing file is an empty set of references)."""
    path = Path(path)
    if not path.exists():
        return ReferenceOptima(path)
    try:
        items = json.loads(path.read_text())["optima"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: optima: not a valid optima file ({exc}) -- fix: "
                          "re-create it with 'idto-study optima'") from None
    entries = {}
    for i, item in enumerate(items):
        try:
            o = Optimum(**item)
        except TypeError as exc:
            raise ConfigError(f"{path}: optima[{i}]: {exc} -- fix: re-create it with "
                              "'idto-study optima'") from None
        entries[o.key] = o
    return ReferenceOptima(path, entries)


def quality(objective: float, feasible: bool, reference: Optimum | None,
            key: str | None = None) -> dict[str, Any]:
    """The quality fields of a run record: gap, reference and success at every tau.

    Parameters
    ----------
    objective, feasible : the run's returned objective and feasibility (the judge's).
    reference : the problem's reference optimum, or None.
    key : the problem's :func:`problem_key` (stored even without a reference, so a
        reference added later can be matched to the run).

    Returns
    -------
    dict
        ``gap`` (NaN without a reference or objective), ``reference_objective``,
        ``reference_t_f``, ``reference_key`` and ``quality`` = {``tau_1e-01``: bool,
        ...}; flags are None without a reference.
    """
    if reference is None:
        return dict(gap=math.nan, reference_objective=math.nan, reference_t_f=math.nan,
                    reference_key=key, quality={tau_label(t): None for t in TAUS})
    g = gap(objective, reference.objective)
    flags = {tau_label(t): bool(feasible and math.isfinite(g) and g <= t) for t in TAUS}
    return dict(gap=g, reference_objective=reference.objective, reference_t_f=reference.t_f,
                reference_key=reference.key, quality=flags)


@lru_cache(maxsize=16)
def _grid_model(problem: Problem, n_nodes: int) -> TrajectoryModel:
    """The model of ``problem`` on ``n_nodes`` nodes, built once (a study re-judges every
    run of a problem on the same grid)."""
    return TrajectoryModel(problem.with_model(n_nodes=n_nodes))


def judge_on(problem: Problem, design: Any, n_nodes: int) -> dict[str, Any]:
    """A returned design judged on another grid: objective, max C_j and feasibility with
    ``n_nodes`` nodes (does a coarse grid pass designs that violate between its nodes?)."""
    if design is None or not np.all(np.isfinite(np.asarray(design, float))):
        return dict(objective=math.nan, max_violation=math.nan, success=False)
    model = _grid_model(problem, n_nodes)
    x = np.asarray(design, float)
    ev = model.evaluate(x)
    objective = float(ev.objective[0])
    return dict(objective=objective, max_violation=max(float(ev.c_max[0].max()), 0.0),
                success=bool(model.feasible(x, ev.c_max)[0]) and math.isfinite(objective))


#: Table 3's groups of a replanning (Exp 4) run.
EXP4_GROUPS: tuple[str, ...] = ("Crash", "Improved", "Same")


def exp4_group(
    start_constraint_max: float,
    start_design: Any,
    final_design: Any,
    tol: float = 1e-3,
) -> str:
    """Exp 4 (replanning) group of one run.

    Parameters
    ----------
    start_constraint_max : float
        Maximum constraint value ``C`` of the start design (the Exp 2 Hybrid
        design) evaluated in the new (Exp 3) scenario; ``C > 0`` is a violation.
    start_design : array_like
        Start design vector ``Xi_start``.
    final_design : array_like
        Final design vector ``Xi_final`` returned by the replanning run.
    tol : float, default 1e-3
        Threshold for both tests (strict inequalities).

    Returns
    -------
    str
        ``"Crash"`` if ``C > tol``; otherwise ``"Improved"`` if
        ``||Xi_final - Xi_start||_2 > tol``; otherwise ``"Same"``. Values exactly
        at ``tol`` therefore count as no crash / no move.

    Raises
    ------
    ValueError
        If the designs differ in shape or an input is NaN.
    """
    c = float(start_constraint_max)
    if math.isnan(c):
        raise ValueError("start_constraint_max is NaN")
    if c > tol:
        return "Crash"
    start = np.asarray(start_design, dtype=float).ravel()
    final = np.asarray(final_design, dtype=float).ravel()
    if start.shape != final.shape:
        raise ValueError(
            f"start and final designs differ in shape ({start.shape} vs {final.shape})"
        )
    step = float(np.linalg.norm(final - start))
    if math.isnan(step):
        raise ValueError("design vectors contain NaN")
    return "Improved" if step > tol else "Same"
