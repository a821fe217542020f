"""What every command reads: the user error, the flag rules, the run options, the problem a
command names, and where results and reports go."""
from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from idto_study.formulations.fields import Field, check_value, integer, number
from idto_study.formulations.objectives import objective_names
from idto_study.formulations.problem import DESIGN_NAMES, ConfigError, Problem
from idto_study.formulations.suggest import did_you_mean
from idto_study.problem_file import load_problem
from idto_study.runners.engine.executors import (
    DEFAULT_GRACE,
    MAX_GRACE,
)

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)

    from idto_study.runners.engine.store import ResultStore


Say = Callable[[str], None]


def quiet(_: str) -> None:
    pass


class UsageError(ValueError):
    """A user error: one line that names the field and the fix (the CLI exits 2)."""


# ------------------------------------------------------------------ input rules
def design_from_text(text: str, what: str, n: int = 7) -> np.ndarray:
    """``"1,2,-1,0.5,2,-3,14"`` -> a design (finite numbers, exactly ``n`` of them)."""
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise UsageError(f"{what}: give {n} comma-separated numbers; got {text!r}") from None
    if len(vals) != n:
        raise UsageError(f"{what}: give exactly {n} values "
                         "(a_x0,a_xf,a_y0,a_yf,a_z0,a_zf,t_f); got " f"{len(vals)}")
    bad = [i for i, v in enumerate(vals) if not math.isfinite(v)]
    if bad:
        raise UsageError(f"{what}: component {bad[0]} ({DESIGN_NAMES[bad[0]]}) is "
                         f"{vals[bad[0]]} -- fix: give finite numbers")
    return np.array(vals)


def check_flag(flag: str, value: Any, rule: Field) -> Any:
    """A flag's value checked by the rule of the field it sets (one home for each rule)."""
    try:
        return check_value(rule, value, "", flag)
    except ConfigError as exc:
        raise UsageError(str(exc).removeprefix(": ")) from None


#: The rules of the arguments that are not a file field.
SEED = Field(integer, lambda v: 0 <= v < 2**32, "must be an integer in 0..2**32-1",
             "give a seed such as 0")
GRACE = Field(number, lambda v: 0 <= v <= MAX_GRACE, f"must be a number of seconds in [0, "
              f"{MAX_GRACE:g}]", f"e.g. {DEFAULT_GRACE:g}")


def name_list(text: str | None, what: str, prefix: str = "") -> list[str] | None:
    """``"1,3"`` -> ``["exp1", "exp3"]`` (with ``prefix``); None stays None (= all)."""
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"{what}: empty list -- fix: name at least one, or leave the "
                         "option out for all")
    return [f"{prefix}{t}" if prefix and t.isdigit() else t for t in items]


def worker_count(requested: int | None, warn: Say = quiet) -> int:
    """Workers: one per core unless requested, capped at twice the cores (warned above
    the core count)."""
    if requested is None:
        return os.cpu_count() or 1
    if requested < 1:
        raise UsageError(f"--workers must be >= 1; got {requested}")
    cores = os.cpu_count() or 1
    if requested > 2 * cores:
        warn(f"idto-study: --workers {requested} capped at {2 * cores} (twice the {cores} cores)")
        return 2 * cores
    if requested > cores:
        warn(f"idto-study: warning: --workers {requested} is above the {cores} cores; runs "
             "compete for them, so t_calc is inflated")
    return requested


@dataclass(frozen=True)
class RunOptions:
    """How a study runs (not what it computes): checked before any store is touched.
    ``workers = None``: one per core (one for the inline executor, which runs here)."""
    workers: int | None = None
    executor: str = "process"
    grace: float = DEFAULT_GRACE
    scheduler: str | None = None
    rerun_changed: bool = False
    stamp: bool = False

    def checked(self, warn: Say = quiet) -> RunOptions:
        grace = check_flag("--grace", self.grace, GRACE)
        if self.scheduler:
            if self.executor != "dask":
                raise UsageError("--scheduler needs --executor dask")
            if not self.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
                raise UsageError(f"--scheduler {self.scheduler!r}: give an address such as "
                                 "tcp://HOST:8786")
        from idto_study.runners.engine.loop import check_executor
        # before any store exists: a run whose executor cannot start makes none
        check_executor(self.executor, self.scheduler)
        workers = (1 if self.executor == "inline" and self.workers is None
                   else worker_count(self.workers, warn))
        return dc_replace(self, grace=grace, workers=workers)


# ------------------------------------------------------------------ where things go
def results_root(results: str | Path | None) -> Path:
    """``results``, else ``./results`` (the current folder, never the install)."""
    root = Path(results) if results else Path.cwd() / "results"
    if root.exists() and not root.is_dir():
        raise UsageError(f"--results {root}: is a file, not a folder -- fix: give a folder "
                         "(it is created if missing)")
    return root


def store_path(study_name: str, results: str | Path | None) -> Path:
    return results_root(results) / study_name / "runs.sqlite"


def heldout_store(st: Any, results: str | Path | None) -> Path | None:
    """The store of a study's held-out starts (its ``heldout`` study, same results root),
    where it exists: the report judges each verdict there too."""
    name = getattr(st, "heldout", None)
    if not name:
        return None
    path = store_path(name, results)
    return path if path.is_file() else None


def report_dir(study_name: str, out: str | Path | None) -> Path:
    return Path(out) if out else Path.cwd() / "report" / study_name


def open_store(path: Path, readonly: bool = False) -> ResultStore:
    from idto_study.runners.engine.store import ResultStore, StoreError
    try:
        return ResultStore(path, readonly=readonly)
    except StoreError as exc:
        raise UsageError(str(exc)) from None


#: The committed reference runs (present in a clone of the repository, which is what
#: ``pip install -e .`` installs from): what :func:`reproduce` checks its runs against.
REFERENCE_RESULTS = Path(__file__).resolve().parents[2] / "results" / "reference"


def problem(experiment: str, problem_file: str | None = None,
            objective: str | None = None) -> Problem:
    pf = load_problem(problem_file) if problem_file else load_problem()
    prob = pf.problem(experiment)
    if objective and objective not in objective_names():
        raise UsageError(f"--objective {objective!r}: unknown objective"
                         f"{did_you_mean(objective, objective_names())} -- fix: use one of "
                         f"{list(objective_names())} (idto-study list objectives)")
    return prob.with_model(objective=objective) if objective else prob
