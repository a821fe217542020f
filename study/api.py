"""The library API: everything the command line does, as functions that return data.

``study/cli.py`` parses arguments, calls one function of this module and prints what it
returns; a script or a notebook calls the same functions (docs/api.md). A user error
raises :class:`UsageError` (one line that names the field and the fix: the CLI exits 2)
before any run starts. Messages meant for the user while a long call runs go to ``say``
(progress, stdout) and ``warn`` (stderr); both are silent unless given.

This is the only module that reads study files *and* writes reports: it sits above both
(the layer rule in pyproject.toml), and below the CLI.
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from idto_study.formulations.audit import audit
from idto_study.formulations.fields import Field, check_value, integer, number
from idto_study.formulations.model import DesignError, TrajectoryModel
from idto_study.formulations.objectives import objective_names
from idto_study.formulations.problem import DESIGN_NAMES, MAX_NODES, ConfigError, Problem
from idto_study.formulations.quality import ReferenceOptima, quality
from idto_study.formulations.suggest import did_you_mean
from idto_study.optima_file import DEFAULT_OPTIMA_FILE, packaged_optima
from idto_study.preset_file import get_preset, load_presets
from idto_study.problem_file import load_problem
from idto_study.runners.backends.base import backend_names, get_backend
from idto_study.runners.backends.preset import PRESET_FIELDS, Preset
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.engine.codec import to_jsonable
from idto_study.runners.engine.executors import (
    DEFAULT_GRACE,
    MAX_GRACE,
    deferred_interrupt,
    hard_limit,
    in_process_limit,
)

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)
    import pandas as pd

    from idto_study.dry_run import DryRun, DryRuns
    from idto_study.report.pages.compare_stores import Comparison
    from idto_study.runners.engine.loop import RunSummary
    from idto_study.runners.engine.store import ResultStore
    from idto_study.runners.flight.missions import MissionStudy
    from idto_study.runners.studies.peers import PeersStudy
    from idto_study.runners.studies.runs import StudyStatus
    from idto_study.runners.studies.study import Study

Say = Callable[[str], None]


def _quiet(_: str) -> None:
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


def worker_count(requested: int | None, warn: Say = _quiet) -> int:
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

    def checked(self, warn: Say = _quiet) -> RunOptions:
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


def mission_study(name: str) -> MissionStudy | None:
    """The mission study a name or path gives, or None for an optimisation study."""
    from idto_study.mission_file import is_mission_study, load_mission_study
    from idto_study.study_file import resolve_study_path
    path = resolve_study_path(name)
    return load_mission_study(path) if path.exists() and is_mission_study(path) else None


def peers_study(name: str) -> PeersStudy | None:
    """The peers study a name or path gives, or None for another kind."""
    from idto_study.peers_file import is_peers_study, load_peers_study
    from idto_study.study_file import resolve_study_path
    path = resolve_study_path(name)
    return load_peers_study(path) if path.exists() and is_peers_study(path) else None


def load(name: str) -> Study | MissionStudy | PeersStudy:
    """A study by name or path: a mission study, a peers study or an optimisation study."""
    from idto_study import catalogue
    return catalogue.load_any(name)


# ------------------------------------------------------------------ one design, one solve
def problem(experiment: str, problem_file: str | None = None,
            objective: str | None = None) -> Problem:
    pf = load_problem(problem_file) if problem_file else load_problem()
    prob = pf.problem(experiment)
    if objective and objective not in objective_names():
        raise UsageError(f"--objective {objective!r}: unknown objective"
                         f"{did_you_mean(objective, objective_names())} -- fix: use one of "
                         f"{list(objective_names())} (idto-study list objectives)")
    return prob.with_model(objective=objective) if objective else prob


def evaluate(prob: Problem, x: np.ndarray) -> dict[str, Any]:
    """Objective, constraint margins, feasibility and end rolls of one design.

    Returns
    -------
    dict
        ``objective`` and ``objective_name``; ``margins``: each constraint's least margin
        over the problem's nodes, ``-C_j`` in its own unit (negative: violated; the judge
        accepts down to ``-tolerance``); ``max_violation`` (``max_j C_j`` floored at 0, the
        judge's number, in the unit of the constraint with the least margin) and
        ``feasible`` at ``tolerance`` (zeta_C, in each constraint's own unit); the rolls at
        the ends [deg]; ``units``, the unit of each field that has one.
    """
    from idto_study.formulations import units as u  # what a user reads (margins, units)
    model = TrajectoryModel(prob)
    try:
        model.check_design(x)
    except DesignError as exc:
        raise UsageError(f"--design: {exc}") from None
    ev = model.evaluate(x)
    c = dict(zip(model.constraint_names, map(float, ev.c_max[0])))
    margin = u.margins(c)
    worst = u.constraint_unit(u.least_margin(margin)[0])  # the max violation's constraint
    att = model.trajectory(x).attitude
    return dict(objective=float(ev.objective[0]), margins=margin,
                max_violation=max(0.0, max(c.values())),
                feasible=bool(model.feasible(x, ev.c_max)[0]),
                tolerance=prob.model.feasibility_tol,
                objective_name=prob.model.objective,
                roll_start_deg=math.degrees(att.roll[0]), roll_end_deg=math.degrees(att.roll[-1]),
                roll_table1_deg=prob.boundary.phi_deg,  # Table 1's roll: not imposed
                units=dict(objective=u.objective_unit(prob.model.objective),
                           margins=u.margin_units(margin), max_violation=worst,
                           roll_start_deg="deg", roll_end_deg="deg",
                           roll_table1_deg="deg"))


def evaluate_text(prob: Problem, ev: dict[str, Any]) -> str:
    """What ``evaluate`` prints: F with its unit, one margin line per constraint (ok or
    VIOLATED), the least margin and the verdict, the end rolls."""
    from idto_study.formulations import units as u
    tol = ev["tolerance"]
    name, least = u.least_margin(ev["margins"])
    lines = [f"experiment {prob.scenario.name}, objective {ev['objective_name']}: "
             f"F = {ev['objective']:.6g} {u.bracket(ev['units']['objective'])}",
             f"margins (-C_j; negative is violated, the judge accepts down to -{tol:g}):",
             *u.margin_lines(ev["margins"], tol),
             f"least margin {least:.5g} {u.bracket(u.constraint_unit(name))} ({name}) -> "
             f"{'feasible' if ev['feasible'] else 'infeasible'} (tolerance {tol:g})",
             f"roll at start {ev['roll_start_deg']:.3f} deg, at end {ev['roll_end_deg']:.3f} deg "
             f"(Table 1 states {ev['roll_table1_deg']:g} deg; the formulation does not impose it)"]
    return "\n".join(lines) + "\n"


def stored_design(name: str, key: str, results: str | Path | None = None) -> tuple[Problem, np.ndarray]:
    """The problem and returned design of a stored run, from the run's own record: the
    problem is rebuilt from the inputs the store kept with it, not from today's files."""
    st, path = _stored(name, results)
    with open_store(path, readonly=True) as store:
        key = stored_key(store, key, st)
        rec = store.get(key, with_meta=True)
        doc = store.inputs(rec.get("config_hash") or "")
    if "x" not in rec:  # a peers row or a flight: no 7-variable design of the model
        raise UsageError(f"--key {key!r}: the run of {path} is not an IDTO run (a peers "
                         "formulation or a flight keeps no 7-variable design) -- fix: give "
                         "the key of a run of a paper, backends or ablation study")
    x = rec["x"]
    if x is None or len(x) != 7 or not np.all(np.isfinite(np.asarray(x, float))):
        raise UsageError(f"--key {key!r}: the run of {path} stored no finite design (status "
                         f"{rec.get('status')!r}) -- fix: give the key of another run")
    if not doc or "problem" not in doc:
        raise UsageError(f"--key {key!r}: {path} keeps no inputs for this run (an older "
                         "store) -- fix: re-run it, or give the design with -e and --design")
    try:
        return Problem.from_document(doc["problem"], f"{path} [{key}]"), np.asarray(x, float)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def stored_key(store: ResultStore, text: str, study: Any = None) -> str:
    """The key of the stored run ``text`` names: a key, or a run name
    ``EXPERIMENT/CONFIGURATION/START`` such as ``exp3/paper-ip/17`` (the experiment,
    configuration and start_index columns of ``export``); a design point as a fourth part
    where the study has several, by label or by index (:mod:`runners.studies.run_names`)."""
    from idto_study import catalogue
    try:
        return catalogue.resolve_key(store, text, study)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def trajectory(prob: Problem, x: np.ndarray, samples: int) -> dict[str, Any]:
    """The audit table of one design at ``samples`` points (:func:`formulations.audit.audit`)."""
    check_flag("--samples", samples, Field(integer, lambda v: 8 <= v <= MAX_NODES,
                                           f"must be an integer in 8..{MAX_NODES}",
                                           "give a sample count, e.g. 2000"))
    try:
        info = audit(prob, x, samples)
    except DesignError as exc:
        raise UsageError(f"--design: {exc}") from None
    from idto_study.formulations import units as u  # what a user reads (units, tolerance)
    worst = u.constraint_unit(u.least_margin(info["least_margin"])[0])
    return {**info, "tolerance": prob.model.feasibility_tol,
            "units": dict(objective=u.objective_unit(prob.model.objective),
                          least_margin=u.margin_units(info["least_margin"]),
                          max_violation=worst,
                          columns={name: u.AUDIT_UNITS.get(name) or
                                   u.constraint_unit(name.removeprefix("margin_"))
                                   for name in info["columns"]})}


def trajectory_text(info: dict[str, Any], fmt: str = "summary") -> str:
    """The audit table of :func:`trajectory` as ``csv`` (a header, one row per sample),
    ``json`` (the summary, the columns and their ``units``) or a ``summary`` (the least
    margin of each constraint over the samples, negative: violated)."""
    from idto_study.formulations import units as u
    from idto_study.formulations.audit import ENGINEERING_TOL
    cols = info["columns"]
    if fmt == "csv":
        import pandas as pd  # only the CSV needs it (a summary starts without pandas)
        frame = pd.DataFrame(cols)
        return frame.to_csv(index=False, float_format="%.10g")
    head = {k: v for k, v in info.items() if k != "columns"}
    if fmt == "json":
        return json.dumps(to_jsonable({**head, "columns": cols})) + "\n"
    tol = info["tolerance"]
    name, least = u.least_margin(info["least_margin"])
    lines = [f"{info['samples']} samples: F = {info['objective']:.7g} "
             f"{u.bracket(info['units']['objective'])}; least margin {least:.5g} "
             f"{u.bracket(u.constraint_unit(name))} ({name}): "
             f"{'feasible' if info['feasible'] else 'INFEASIBLE'} (strict: every margin >= "
             f"-{tol:g}), {'feasible' if info['feasible_engineering'] else 'INFEASIBLE'} "
             f"(engineering: >= -{ENGINEERING_TOL:g})",
             *u.margin_lines(info["least_margin"], tol, "least margin")]
    return "\n".join(lines) + "\n"


def write_text_file(path: str | Path, text: str, force: bool = False) -> None:
    """Write an output file the user named, whole (:func:`report.atomic.write_file`:
    never over a file the tool did not write unless ``force``; a failure is one line)."""
    from idto_study.report.atomic import write_file
    write_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), force=force)


def settings_from_text(items: list[str] | None) -> dict[str, Any]:
    """``["tol=1e-6", "local=slsqp"]`` -> settings (JSON values, else strings)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set {item!r}: use key=value")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError:
            out[key] = val
    return out


def plan_preset(backend: str | None, preset: str | None,
                overrides: dict[str, Any] | None = None) -> Preset:
    """The preset of one solve: a named preset, or a backend's defaults, with overrides."""
    try:
        be = get_backend(backend) if backend else None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if preset:
        p = get_preset(preset, load_presets())
        if be is not None and be.name != p.backend:
            raise UsageError(f"--preset {p.name} is for backend {p.backend}, not {be.name}")
    elif be is None:
        raise UsageError("give --backend or --preset (see 'idto-study presets')")
    else:
        p = Preset("", be.name)
    p = p.with_settings(**(overrides or {}))
    try:
        get_backend(p.backend).settings(p.settings)  # bad settings: refused now
    except ValueError as exc:
        raise UsageError(f"--set / preset {p.name or p.backend}: {exc} -- fix: see "
                         f"'idto-study backends -v'") from None
    return p


def plan(prob: Problem, preset: Preset, *, x0: np.ndarray | None = None, seed: int | None = None,
         max_time: float | None = None) -> tuple[Any, dict[str, Any], Any]:
    """One solve under a hard limit: ``(SolveResult, quality, reference optimum or None)``.
    The reference optimum is looked up after the solve: the planner never sees it."""
    if max_time is not None:
        check_flag("--max-time", max_time, PRESET_FIELDS["max_time"])
    if seed is not None:
        check_flag("--seed", seed, SEED)
    if x0 is not None:
        lo, hi = np.asarray(prob.bounds.lower), np.asarray(prob.bounds.upper)
        if np.any(x0 < lo) or np.any(x0 > hi):
            j = int(np.argmax((x0 < lo) | (x0 > hi)))
            raise UsageError(f"--x0: component {j} = {x0[j]} is outside [{lo[j]}, {hi[j]}]")
    with deferred_interrupt():  # so that t_calc is the planning call, not the kernel's load
        warm_up(prob)
    limit = hard_limit(max_time or preset.max_time)
    with in_process_limit(limit, f"idto-study plan: error: the solve overran its hard limit of "
                                 f"{limit:g} s and was stopped -- fix: give --max-time or a "
                                 "preset with max_time"):
        res = solve_preset(prob, preset, x0=x0, seed=0 if seed is None else seed,
                           max_time=max_time)
    ref = packaged_optima().get(prob)
    return res, quality(res.objective, res.success, ref), ref


def plan_document(prob: Problem, res: Any, q: dict[str, Any]) -> dict[str, Any]:
    """The JSON of ``plan --json``: the problem it solved (experiment, objective, nodes),
    how (backend, preset, settings, seed, start ``x0``), the record's outcome with each
    constraint's margin (negative: violated), its gap to the reference, and ``units``."""
    from idto_study.formulations import units as u  # what a user reads (margins, units)
    margin = u.margins(res.constraints)
    unit = u.objective_unit(prob.model.objective)
    return to_jsonable(dict(
        experiment=prob.scenario.name, objective_name=prob.model.objective,
        n_nodes=prob.model.n_nodes, backend=res.backend, preset=res.preset,
        settings=res.settings, seed=res.seed, x0=res.x0,
        design=res.x, success=res.success, verdict=res.verdict, t_calc=res.t_calc,
        nfval=res.nfval, t_f=res.t_f, objective=res.objective, margins=margin,
        max_violation=res.max_violation, status=res.status,
        native_status=res.native_status,
        ngrad=res.ngrad, iterations=res.iterations, stages=res.to_dict()["stages"],
        gap=q["gap"], reference_objective=q["reference_objective"],
        units=dict(objective=unit, reference_objective=unit, t_calc="s", t_f="s",
                   design=list(u.DESIGN_UNITS), x0=list(u.DESIGN_UNITS),
                   margins=u.margin_units(margin),
                   max_violation=u.constraint_unit(u.least_margin(margin)[0]),
                   gap="-", stages=dict(time="s"))))


def plan_text(prob: Problem, res: Any, q: dict[str, Any], ref: Any) -> str:
    """What ``plan`` prints: the problem, the record's summary with units, and the gap to
    the reference optimum (when there is one)."""
    from idto_study.formulations import units as u
    unit = u.objective_unit(prob.model.objective)
    lines = [f"experiment {prob.scenario.name}, objective {prob.model.objective}, seed "
             f"{res.seed if res.seed is not None else '-'}", res.summary(unit)]
    if ref is not None:
        lines.append(f"  gap to the reference optimum F* = {ref.objective:.6g} {u.bracket(unit)} "
                     f"(t_f {ref.t_f:.4g} s): {100 * q['gap']:+.3g} %")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ studies
@dataclass(frozen=True)
class Slice:
    """Which part of a study: experiments, configurations, the first N starts (None: all)."""
    experiments: list[str] | None = None
    configurations: list[str] | None = None
    starts: int | None = None

    def of(self, study: Study) -> dict[str, Any]:
        """The slice as ``expand`` keywords, checked against the study."""
        from idto_study.runners.studies.study import expand
        sl = asdict(self)
        try:
            expand(study, None, **sl)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        return sl

    def of_missions(self, study: MissionStudy) -> tuple[list[str] | None, int | None]:
        if self.experiments is not None:
            raise UsageError("--experiments: a mission study has missions, not experiments -- "
                             "fix: use --starts N for its first N missions")
        for c in self.configurations or ():
            if c not in study.entries:
                raise UsageError(f"--configurations: {c!r} is not in {study.path}"
                                 f"{did_you_mean(c, study.entries)} -- fix: use "
                                 f"one of {list(study.entries)}")
        n_all = study.spec.random + study.spec.hidden_mission
        if self.starts is not None and not 1 <= self.starts <= n_all:
            raise UsageError(f"--starts: must be in 1..{n_all} (the study's missions); got "
                             f"{self.starts}")
        return self.configurations, self.starts


@dataclass
class RunDone:
    """What :func:`run` did: the summary, the store, and a table of what it holds."""
    study: Study | MissionStudy
    summary: RunSummary
    store: Path
    table: pd.DataFrame
    noun: str = "run"


def run(name: str, part: Slice = Slice(), options: RunOptions = RunOptions(), *,
        results: str | Path | None = None, fresh: bool = False, progress: bool = False,
        say: Say = _quiet, warn: Say = _quiet, plugins: Plugins = None) -> RunDone:
    """Run (or resume) a study or a mission study slice: every task kind on one engine.
    ``plugins`` (``--plugins``, :func:`use_plugins`) join the study's own, in every worker."""
    from idto_study.report.stores.runs import overview
    from idto_study.report.text.mission import flight_summary
    from idto_study.runners.engine.loop import InputsChanged
    from idto_study.runners.flight.missions import MissionStudy, run_missions
    from idto_study.runners.studies.peers import PeersStudy
    from idto_study.runners.studies.runs import run_study
    refs = use_plugins(plugins)  # before the study, whose presets may name its backends
    st = with_plugins(load(name), refs)
    if isinstance(st, PeersStudy):
        return _run_peers(st, part, options, results, progress, say, warn)
    if isinstance(st, MissionStudy):
        confs, n = part.of_missions(st)
        sl = None
    else:
        sl = part.of(st)  # before creating a store
        check_sources(st, name, sl, results, say)
    opts = options.checked(warn)
    store = open_store(store_path(st.name, results))
    what = "flights" if sl is None else "results"
    say(f"{st.name} ({st.path}): {what} in {store.path}")
    kw = dict(workers=opts.workers, rerun_changed=opts.rerun_changed, fresh=fresh,
              progress=progress, grace=opts.grace, executor=opts.executor,
              scheduler=opts.scheduler)
    try:
        if sl is None:
            summary = run_missions(st, store, configurations=confs, missions=n, **kw)
            return RunDone(st, summary, store.path, flight_summary(store.to_dataframe()), "flight")
        summary = run_study(st, store, **sl, **kw, stamp=opts.stamp, optima=packaged_optima(),
                            warn=warn)
    except InputsChanged as exc:
        raise UsageError(str(exc)) from None
    return RunDone(st, summary, store.path, overview(store.to_dataframe()))


def dry_run(name: str, part: Slice = Slice(), options: RunOptions = RunOptions(), *,
            results: str | Path | None = None, fresh: bool = False,
            warn: Say = _quiet, plugins: Plugins = None) -> DryRun:
    """What :func:`run` would do of a slice (``run --dry-run``): its tasks stored, stale and
    to do, and the time they should take, from stored run times
    (:mod:`idto_study.dry_run`). Runs nothing, writes nothing and creates no store; the
    slice, the options and the ``plugins`` are taken as :func:`run` takes them."""
    from idto_study.dry_run import dry_run as plan_dry_run
    from idto_study.runners.flight.missions import MissionStudy
    from idto_study.runners.studies.peers import PeersStudy
    refs = use_plugins(plugins)  # before the study, whose presets may name its backends
    st = with_plugins(load(name), refs)
    if isinstance(st, PeersStudy):
        sl: dict[str, Any] = dict(starts=_peers_starts(st, part))
    elif isinstance(st, MissionStudy):
        confs, n = part.of_missions(st)
        sl = dict(configurations=confs, missions=n)
    else:
        sl = part.of(st)
        check_sources(st, name, sl, results)  # what run would refuse, the dry run refuses
    opts = options.checked(warn)
    path = store_path(st.name, results)
    store = open_store(path, readonly=True) if path.exists() else None
    try:
        return plan_dry_run(st, store, path, sl, workers=opts.workers, fresh=fresh,
                            rerun_changed=opts.rerun_changed,
                            reference=REFERENCE_RESULTS / st.name / "runs.sqlite")
    finally:
        if store is not None:
            store.close()


def check_sources(st: Study, name: str, sl: dict[str, Any], results: str | Path | None,
                  say: Say = _quiet) -> None:
    """Refuse a slice whose replanning experiment (Exp 4) has neither stored nor planned
    source runs (:func:`catalogue.check_sources`: the refusal names them and the command
    that makes them); a stored source without a success is said, not refused."""
    from idto_study import catalogue
    from idto_study.runners.engine.store import StoreError
    try:
        catalogue.check_sources(st, name, sl, results, store_path(st.name, results), say)
    except (ConfigError, StoreError) as exc:
        raise UsageError(str(exc)) from None


def _peers_starts(st: PeersStudy, part: Slice) -> int | None:
    """The one slice flag a peers study takes (``run`` and ``status`` alike)."""
    if part.experiments is not None or part.configurations is not None:
        raise UsageError("--experiments / --configurations: a peers study runs its rows "
                         "whole -- fix: use --starts N for its first N starts")
    if part.starts is not None and not 1 <= part.starts <= st.starts:
        raise UsageError(f"--starts: must be in 1..{st.starts}; got {part.starts}")
    return part.starts


def _run_peers(st: PeersStudy, part: Slice, options: RunOptions, results: str | Path | None,
               progress: bool, say: Say, warn: Say) -> RunDone:
    from idto_study.report.stats.peers import peers_overview
    from idto_study.runners.engine.loop import InputsChanged
    from idto_study.runners.studies.peers import run_peers
    _peers_starts(st, part)
    opts = options.checked(warn)
    store = open_store(store_path(st.name, results))
    say(f"{st.name} ({st.path}): solves in {store.path}")
    try:
        summary = run_peers(st, store, starts=part.starts, workers=opts.workers,
                            executor=opts.executor, progress=progress,
                            rerun_changed=opts.rerun_changed, grace=opts.grace)
    except InputsChanged as exc:
        raise UsageError(str(exc)) from None
    return RunDone(st, summary, store.path, peers_overview(store.to_dataframe()), "solve")


def status(name: str, part: Slice = Slice(), *, results: str | Path | None = None,
           plugins: Plugins = None) -> StudyStatus:
    """What is stored, missing, stale and claimed of a study slice (read-only); ``plugins``
    as :func:`run`'s (a run's identity names its backend)."""
    from idto_study.runners.flight.missions import MissionStudy, mission_status
    from idto_study.runners.studies.peers import PeersStudy, peers_status
    from idto_study.runners.studies.runs import StudyStatus, study_status
    refs = use_plugins(plugins)  # before the study, whose presets may name its backends
    st = with_plugins(load(name), refs)
    path = store_path(st.name, results)
    if isinstance(st, PeersStudy):
        starts = _peers_starts(st, part)
        store = open_store(path, readonly=True) if path.exists() else None
        return StudyStatus(peers_status(st, store, starts)).claimed(store)
    if isinstance(st, MissionStudy):
        confs, n = part.of_missions(st)
        store = open_store(path, readonly=True) if path.exists() else None
        return mission_status(st, store, confs, n)
    sl = part.of(st)
    store = open_store(path, readonly=True) if path.exists() else None
    out = study_status(st, store, path, sl)
    from idto_study import catalogue  # the waiting replans' source runs, and their command
    out.lines = catalogue.source_status(st, name, store.keys() if store else set(), sl, results,
                                        out.lines)
    return out


def _stored(name: str, results: str | Path | None) -> tuple[Study | MissionStudy, Path]:
    """The study (loaded once) and the path of its store, which must exist."""
    from idto_study.runners.flight.missions import MissionStudy
    st = load(name)
    path = store_path(st.name, results)
    if not path.exists():
        what = "flights of" if isinstance(st, MissionStudy) else "results for study"
        raise UsageError(f"no {what} {st.name} at {path}; run 'idto-study run {name}' first")
    return st, path


def damaged_line(path: Path, keys: list[str]) -> str | None:
    """The warning that names the damaged records left out of a report or export."""
    if not keys:
        return None
    return (f"idto-study: {len(keys)} damaged record{'s' if len(keys) != 1 else ''} of {path} "
            f"left out (--skip-damaged): {', '.join(keys[:3])}"
            + (f" and {len(keys) - 3} more" if len(keys) > 3 else ""))


def report(name: str, *, results: str | Path | None = None, out: str | Path | None = None,
           skip_damaged: bool = False, force: bool = False) -> dict[str, Any]:
    """Write a study's report from its store (logged data only); returns what was written
    (``files``, ``markdown``, ``html``, ``damaged``, ``n_runs`` or ``n_flights``, ``out``)."""
    from idto_study.report.pages.mission import build_mission_report
    from idto_study.report.pages.peers import build_peers_report
    from idto_study.report.pages.study import build_report
    from idto_study.runners.flight.missions import MissionStudy
    from idto_study.runners.studies.peers import PeersStudy, peer_tasks
    st, path = _stored(name, results)
    if isinstance(st, PeersStudy):
        out = report_dir(st.name, out)
        info = build_peers_report(path, out, study_name=st.name, optima=packaged_optima(),
                                  skip_damaged=skip_damaged, force=force,
                                  planned=len(peer_tasks(st)))
        return {**info, "out": out, "store": path}
    if isinstance(st, MissionStudy):
        out = report_dir(st.name, out)
        info = build_mission_report(path, out, study_name=st.name, problem=st.problem,
                                    configurations=list(st.configurations),
                                    skip_damaged=skip_damaged, force=force)
        return {**info, "out": out, "store": path}
    out = report_dir(st.name, out)
    with open_store(path, readonly=True) as store:
        n_runs = len(store)
    if not n_runs:
        raise UsageError(f"{path} holds no runs: nothing to report; run "
                         f"'idto-study run {name}' first")
    info = build_report(path, out, study_name=st.name, problem_file=st.problem_file,
                        optima=packaged_optima(), skip_damaged=skip_damaged, force=force,
                        heldout_store=heldout_store(st, results))
    return {**info, "out": out, "store": path}


def export(name: str, fmt: str = "csv", *, results: str | Path | None = None,
           out: str | Path | None = None, skip_damaged: bool = False,
           force: bool = False) -> dict[str, Any]:
    """One flat row per run, as CSV or Parquet: ``{n, out, store, damaged}``."""
    from idto_study.report.stores.export import export_runs
    st, path = _stored(name, results)
    out = Path(out) if out else path.with_name(f"runs.{fmt}")
    with open_store(path, readonly=True) as store:
        store.skip_damaged = skip_damaged
        try:
            n = export_runs(store, out, fmt, study_name=st.name, force=force)
        except ImportError as exc:
            raise UsageError(str(exc)) from None
        return dict(n=n, out=out, store=path, damaged=list(store.damaged), study=st.name)


#: The studies of :func:`reproduce`: label -> study (Eq. 2 as printed, and the fuel
#: objective; both with the paper presets under the fingerprint's reading of fmincon).
REPRODUCE_STUDIES = {"Eq. 2": "paper", "fuel": "paper-fuel"}
#: The committed reference runs (present in a clone of the repository, which is what
#: ``pip install -e .`` installs from): what :func:`reproduce` checks its runs against.
REFERENCE_RESULTS = Path(__file__).resolve().parents[1] / "results" / "reference"


def reproduce_dry_run(starts: int | None = None, options: RunOptions = RunOptions(), *,
                      results: str | Path | None = None, out: str | Path | None = None,
                      force: bool = False, warn: Say = _quiet) -> DryRuns:
    """:func:`dry_run` of each study :func:`reproduce` runs, in its order (each study's
    held-out starts first; ``.plans``, ``.text()``); the report folders are checked as
    :func:`reproduce` checks them, so a dry run refuses what the run would refuse."""
    from idto_study.dry_run import DryRuns
    from idto_study.study_file import load_study
    _check_reproduce_folders(out, force)
    opts = options.checked(warn)  # warned once, not once a study
    names = [n for name in REPRODUCE_STUDIES.values()
             for n in (load_study(name).heldout, name) if n]
    return DryRuns([dry_run(n, Slice(starts=starts), opts, results=results) for n in names])


def _check_reproduce_folders(out: str | Path | None, force: bool) -> Path:
    """The report root of :func:`reproduce`; its folders refused before any run."""
    from idto_study.report.atomic import check_report_folder
    out_root = Path(out) if out else Path.cwd() / "report"
    for name in (*REPRODUCE_STUDIES.values(), "reproduce"):
        check_report_folder(out_root / name, force)
    return out_root


def reproduce(starts: int | None = None, options: RunOptions = RunOptions(), *,
              results: str | Path | None = None, out: str | Path | None = None,
              progress: bool = False, say: Say = _quiet, warn: Say = _quiet,
              done: Callable[[RunDone, dict[str, Any]], None] | None = None,
              force: bool = False) -> dict[str, Any]:
    """The main job: the paper study with both objectives, each reported, then side by
    side. ``done(run, report)`` is called after each study; ``force`` replaces report
    folders this tool did not build."""
    from idto_study.report.pages.comparison import build_comparison
    from idto_study.study_file import load_study
    out_root = _check_reproduce_folders(out, force)  # refused before any run
    stores, reports, objectives, heldouts, ref_heldouts = {}, {}, {}, {}, {}
    for label, name in REPRODUCE_STUDIES.items():
        st = load_study(name)
        if st.heldout:  # its held-out starts first: the study's verdicts are judged there too
            say(f"== {st.heldout} (held-out starts of {name}) ==")
            run(st.heldout, Slice(starts=starts), options, results=results, progress=progress,
                say=say, warn=warn)
            heldouts[label] = store_path(st.heldout, results)
            if (REFERENCE_RESULTS / st.heldout / "runs.sqlite").is_file():
                ref_heldouts[label] = REFERENCE_RESULTS / st.heldout / "runs.sqlite"
        say(f"== {name} ({label}) ==")
        r = run(name, Slice(starts=starts), options, results=results, progress=progress,
                say=say, warn=warn)
        info = report(name, results=results, out=out_root / name, force=force)
        if done is not None:
            done(r, info)
        stores[label], reports[label] = r.store, out_root / name
        objectives[label] = st.problem_file.model.objective
    references = {label: REFERENCE_RESULTS / name / "runs.sqlite"
                  for label, name in REPRODUCE_STUDIES.items()
                  if (REFERENCE_RESULTS / name / "runs.sqlite").is_file()}
    return build_comparison(stores, reports, out_root / "reproduce", objectives=objectives,
                            references=references, force=force, heldouts=heldouts,
                            reference_heldouts=ref_heldouts)


# ------------------------------------------------------------------ two stores
def compare(first: str, second: str | None = None, *, results: str | Path | None = None,
            against: str | Path | None = None, out: str | Path | None = None,
            force: bool = False) -> Comparison:
    """Two stores of one study judged by the agreement rule ``reproduce`` applies to its
    runs and the committed reference (:mod:`idto_study.report.pages.compare_stores`);
    ``.agrees`` says whether every cell agrees, ``.text()`` the table and the verdict.

    Two forms: ``compare(STUDY, results=, against=)`` sets ``RESULTS/STUDY`` (default
    ``./results``) against ``AGAINST/STUDY`` (default the committed ``results/reference``;
    ``against`` may also be a store or its study folder); ``compare(STORE, STORE)`` sets
    two stores by path (a ``runs.sqlite`` or the folder holding it). The first is the new
    one, the second the reference. ``out`` also writes the comparison page (the
    ``reproduce`` page's builder, :func:`report.pages.comparison.build_comparison`).
    Everything is checked before a run is read: a bad pair raises :class:`UsageError`.
    """
    from idto_study.report.atomic import check_report_folder
    from idto_study.report.pages.compare_stores import compare_stores
    from idto_study.report.pages.comparison import build_comparison
    from idto_study.report.stores.read import PairError, check_pair
    if out is not None:
        check_report_folder(Path(out), force)
    if second is None:
        new, reference = _study_pair(first, results, against)
    elif results is not None or against is not None:
        raise UsageError("--results / --against: only with one STUDY argument -- fix: give "
                         "'compare STUDY --results ROOT --against ROOT', or two stores")
    else:
        new, reference = _store_arg(first), _store_arg(second)
    try:
        pair = check_pair(new, reference)
        result = compare_stores(pair)
    except PairError as exc:
        raise UsageError(str(exc)) from None
    if out is not None:
        build_comparison({pair.study: new}, {}, Path(out), force=force,
                         objectives={pair.study: _objective_of(new)},
                         references={pair.study: reference})
    return result


def _store_arg(text: str | Path, study: str | None = None) -> Path:
    """A store given by path: a ``runs.sqlite`` file, the study folder holding one, or
    (with ``study``: ``--against``) a results root holding ``STUDY/runs.sqlite``."""
    path = Path(text)
    for candidate in (path, path / "runs.sqlite",
                      *((path / study / "runs.sqlite",) if study else ())):
        if candidate.is_file():
            return candidate
    if study:
        raise UsageError(f"--against {text}: no store of study {study} there (a runs.sqlite, "
                         f"its study folder, or a results root holding {study}/runs.sqlite) "
                         "-- fix: e.g. --against results/reference")
    raise UsageError(f"{text}: no such store (a runs.sqlite, or the study folder holding one) "
                     "-- fix: give two stores, e.g. results/paper results/reference/paper, or "
                     "a study alone: 'compare STUDY [--results ROOT] [--against ROOT]'")


def _study_pair(name: str, results: str | Path | None,
                against: str | Path | None) -> tuple[Path, Path]:
    """``RESULTS/STUDY`` and ``AGAINST/STUDY`` (default: the committed reference)."""
    from idto_study.runners.flight.missions import MissionStudy
    from idto_study.runners.studies.peers import PeersStudy
    st = load(name)
    if isinstance(st, MissionStudy | PeersStudy):
        raise UsageError(f"{name}: a {'mission' if isinstance(st, MissionStudy) else 'peers'} "
                         "study -- fix: compare judges optimisation runs (a paper or backends "
                         "study)")
    new = store_path(st.name, results)
    if not new.is_file():
        raise UsageError(f"no results for study {st.name} at {new} -- fix: run 'idto-study run "
                         f"{name}' first, or give --results ROOT")
    if against is None and not (REFERENCE_RESULTS / st.name / "runs.sqlite").is_file():
        raise UsageError(f"study {st.name}: no committed reference store at "
                         f"{REFERENCE_RESULTS / st.name} -- fix: give --against ROOT")
    return new, _store_arg(against or REFERENCE_RESULTS, st.name)


def _objective_of(path: Path) -> str | None:
    """The objective a store's runs were made with (one of them, should they differ:
    it only decides whether the page adds the note of Eq. 2 as printed)."""
    from idto_study.report.stores.export import run_objectives
    with open_store(path, readonly=True) as store:
        names = run_objectives(store)
    return next(iter(names.values()), None)


# ------------------------------------------------------------------ closed-loop flight
@dataclass(frozen=True)
class FlyOptions:
    """What ``fly`` may change of the mission study's flight (None: the study's)."""

    replan: bool | None = None
    wind: tuple[float, float, float] | None = None
    gust_sigma: float | None = None
    simulator: str | None = None
    latency: str | None = None


#: The strongest steady wind or gust a flight is asked to fly [m/s] (a strong gale).
MAX_WIND = 30.0


def parse_wind(text: str) -> tuple[float, float, float]:
    """``--wind WX,WY,WZ`` [m/s, NED]: three finite numbers, at most ``MAX_WIND`` in all."""
    try:
        w = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        w = ()
    if len(w) != 3 or not all(math.isfinite(v) for v in w):
        raise UsageError(f"--wind {text!r}: must be three numbers WX,WY,WZ in m/s (NED) -- fix: "
                         "e.g. --wind 1,0,0")
    if float(np.linalg.norm(w)) > MAX_WIND:
        raise UsageError(f"--wind {text!r}: {np.linalg.norm(w):.3g} m/s is over {MAX_WIND:g} m/s "
                         "-- fix: give a wind of at most a strong gale, e.g. --wind 3,0,0")
    return w  # type: ignore[return-value]


def _fly_settings(st: MissionStudy, m: Any, opts: FlyOptions, preset: str) -> tuple[Any, Any]:
    """The mission and flight settings with ``opts`` applied, checked (exit 2 on a bad one)."""
    from idto_study.runners.flight.closed_loop import FLIGHT_FIELDS
    flight = st.flight
    for name in ("replan", "simulator", "latency"):
        value = getattr(opts, name)
        if value is not None:
            try:
                check_value(FLIGHT_FIELDS[name], value, "command line", "--" + name)
            except ConfigError as exc:
                raise UsageError(str(exc)) from None
            flight = dc_replace(flight, **{name: value})
    if flight.latency == "model" and preset not in st.latency_model:
        raise UsageError(f"--preset {preset!r}: the study's latency model has no quantiles for it "
                         "-- fix: --latency measured (or fixed:SECONDS)")
    try:
        flight = flight.check(str(st.path))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    gusts = m.gusts
    if opts.wind is not None:
        gusts = dc_replace(gusts, steady=tuple(map(float, opts.wind)))
    if opts.gust_sigma is not None:
        sigma = opts.gust_sigma
        if not (math.isfinite(sigma) and 0.0 <= sigma <= 10.0):
            raise UsageError(f"--gust-sigma {sigma!r}: must be in [0, 10] m/s -- fix: e.g. "
                             "--gust-sigma 1")
        gusts = dc_replace(gusts, sigma=float(sigma))
    return dc_replace(m, gusts=gusts), flight


def fly_one(name: str = "mission", preset: str = "realtime", mission: str = "0",
            html: str | Path | None = None, options: FlyOptions = FlyOptions(),
            force: bool = False) -> tuple[Any, dict[str, Any]]:
    """One mission of a mission study flown with one configuration (or baseline):
    ``(mission, record)``. With ``html`` the flight keeps its whole history for a replay
    (written by :func:`write_fly_replay`, after the result is shown: a replay that
    cannot be written loses nothing); the target is checked before the flight."""
    from idto_study import catalogue
    from idto_study.report.atomic import check_output
    from idto_study.runners.flight.closed_loop import fly
    if html:
        check_output(html, force=force)
    st = mission_study(name)
    if st is None:
        raise UsageError(f"{name}: not a mission study (kind = \"mission\") -- fix: use "
                         "'mission' or a copy of study/mission.toml")
    try:
        _, m = catalogue.find_mission(st, str(mission))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if preset in st.baselines:
        chosen, base_flight = st.preset_of(preset), st.flight_of(preset)
    else:
        presets = st.presets if preset in st.presets else load_presets()
        if preset not in presets:
            valid = sorted(set(presets) | set(st.baselines))
            raise UsageError(f"--preset {preset!r}: unknown{did_you_mean(preset, valid)} -- "
                             f"fix: use one of {valid} (idto-study list presets --study "
                             f"{name})")
        chosen, base_flight = get_preset(preset, presets), st.flight
    m, flight = _fly_settings(dc_replace(st, flight=base_flight), m, options, preset)
    with deferred_interrupt():
        warm_up(st.problem)
    if html:  # a replay needs the whole flown history
        m = dc_replace(m, record=True)
    limit = hard_limit(st.flight_limit)
    with in_process_limit(limit, f"idto-study fly: error: the flight overran its hard limit "
                                 f"of {limit:g} s and was stopped -- fix: raise "
                                 "study.flight_limit in the mission study"):
        record = fly(st.problem, m, chosen, flight, latency_model=st.latency_model.get(preset))
    return m, record


def fly_document(record: dict[str, Any], name: str = "mission") -> dict[str, Any]:
    """The JSON of ``fly --json``: the flight record without its history, path and plans,
    its performance limits as ``limit_margins`` (``-C_j``, negative: violated, in place of
    the record's ``worst_limits``), and ``units``. ``name``: the mission study flown (its
    problem's objective is the planner's, that of ``preflight`` and each replan)."""
    from idto_study.formulations import units as u  # what a user reads (margins, units)
    st = mission_study(name)
    unit = u.objective_unit(st.problem.model.objective) if st is not None else ""
    doc = {k: v for k, v in record.items()
           if k not in ("history", "plans", "path", "worst_limits")}
    doc["limit_margins"] = u.margins(record["worst_limits"])
    doc["units"] = dict(
        limit_margins=u.margin_units(doc["limit_margins"]), goal_miss="m", min_clearance="m",
        min_clearance_known="m", min_clearance_hidden="m", fuel="kg", path_length="m",
        time_to_goal="s", flight_time="s",
        preflight=dict(t_calc="s", objective=unit, x=list(u.DESIGN_UNITS)),
        replans=dict(t="s", horizon="s", takeover="s", latency="s", measured="s", t_calc="s",
                     objective=unit, t_f="s", prediction_error="m",
                     start=dict(r="m", v="m/s", a="m/s^2")),
        revealed=["-", "s"])  # (sphere index, time it was sensed)
    return to_jsonable(doc)


def write_fly_replay(mission: Any, preset: str, record: dict[str, Any], html: str | Path,
                     name: str = "mission", force: bool = False) -> Path:
    """The 3D replay of one flight of :func:`fly_one` (``mission``, ``record``)."""
    from idto_study.report.figures.replay import write_replay
    st = mission_study(name)
    spheres = ([asdict(s) for s in mission.scenario.spheres], [asdict(s) for s in mission.hidden])
    return write_replay({preset: record}, st.problem, Path(html), spheres=spheres, force=force)


# ------------------------------------------------------------------ plugins
#: Plugin entries: a comma list (``--plugins a.py,pkg.mod``) or a list of entries.
Plugins = str | Sequence[str] | None


def use_plugins(entries: Plugins = None) -> tuple[str, ...]:
    """Import the plugins of ``--plugins`` and of ``IDTO_STUDY_PLUGINS``, each a module
    name importable from the current folder or the path of a ``.py`` file; returns their
    references (absolute paths or module names), which a study's workers import too.
    A plugin that cannot be found or imported is one :class:`UsageError` line."""
    from idto_study.runners.backends.base import load_plugins
    from idto_study.runners.backends.plugins import PluginError, env_plugins, resolve_all, split
    items = split(entries) if entries is None or isinstance(entries, str) else list(entries)
    try:
        refs = tuple(dict.fromkeys((*env_plugins(), *resolve_all(items, Path.cwd(), "--plugins"))))
        load_plugins(refs, "--plugins")
    except PluginError as exc:
        raise UsageError(str(exc)) from None
    return refs


def with_plugins(st: Any, refs: tuple[str, ...]) -> Any:
    """The study with ``refs`` before its own plugins (imported by each of its workers);
    a peers study, which runs no plugin, as it is."""
    if not refs or not hasattr(st, "plugins"):
        return st
    return dc_replace(st, plugins=tuple(dict.fromkeys((*refs, *st.plugins))))


#: The hard limit of ``check-backend``'s solves together: every solve has a budget of at
#: most 30 s, so only a backend that ignores its budget reaches it.
CHECK_LIMIT = 600.0


def check_backend(name: str, plugins: Plugins = None, experiment: str = "1",
                  say: Callable[[Any], None] | None = None) -> list[Any]:
    """The extension checks of backend ``name`` (:mod:`runners.backends.conformance`) on
    Exp ``experiment`` of the packaged problem: one ``Check`` each, told to ``say`` as it
    ends. An unknown backend or a plugin that cannot be imported is a :class:`UsageError`."""
    from idto_study.runners.backends import conformance
    use_plugins(plugins)
    try:
        get_backend(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    prob = problem(experiment)
    with deferred_interrupt():  # the kernel's load is no solve's time
        warm_up(prob)
    with in_process_limit(CHECK_LIMIT, f"idto-study check-backend: error: the checks of {name} "
                                       f"overran {CHECK_LIMIT:g} s and were stopped: a solve "
                                       "ignores its budget -- fix: evaluate through pp.evaluator, "
                                       "whose BudgetExceeded ends the solve"):
        return conformance.check_backend(name, prob, say)


# ------------------------------------------------------------------ registries
def backend_table(verbose: bool = False) -> list[str]:
    """One line per backend (available or why not), with its declared settings."""
    lines = []
    for name in backend_names():
        be = get_backend(name)
        ok, why = be.available()
        lines.append(f"{name:20s} {'available' if ok else 'UNAVAILABLE: ' + why:12s}  "
                     f"{be.description}")
        if verbose:  # the type and range (or choices) each setting takes, from its Param
            lines += [f"    {k:24s} = {p.default!r:12}  {p.describe():26s}  {p.doc}"
                      for k, p in be.parameters.items()]
    return lines


def preset_table(study: str | None = None, verbose: bool = False) -> list[str]:
    """One line per preset (backend, budgets), with every resolved setting; then the
    flight baselines (``oracle``, ``omniscient``, ``no-replan``) a mission study flies."""
    from idto_study import catalogue
    return catalogue.preset_lines(study, verbose)


def list_lines(what: str | None = None, study: str | None = None,
               verbose: bool = False) -> list[str]:
    """The lines of ``idto-study list [studies|presets|backends|objectives|missions|STUDY]``
    (:func:`catalogue.listing`; ``backends`` is :func:`backend_table`)."""
    if what == "backends":
        return backend_table(verbose)
    from idto_study import catalogue
    return catalogue.listing(what, study, verbose)


# ------------------------------------------------------------------ reference optima
def optima_problems(problem_file: str | None = None, experiments: str | None = None,
                    objectives: str | None = None, nodes: int | None = None) -> list[Problem]:
    """The problems an optima command covers (default Exp 1-3 x both objectives)."""
    pf = load_problem(problem_file) if problem_file else load_problem()
    scenarios = name_list(experiments, "--experiments", "exp") or ["exp1", "exp2", "exp3"]
    objs = name_list(objectives, "--objectives") or ["paper", "fuel"]
    for o in objs:
        if o not in objective_names():
            raise UsageError(f"--objectives: {o!r} is unknown{did_you_mean(o, objective_names())}; "
                             f"use one of {list(objective_names())}")
    kw = dict(n_nodes=nodes) if nodes else {}
    return [pf.problem(s).with_model(objective=o, **kw) for s in scenarios for o in objs]


def optima(problems: list[Problem], *, check: bool = False, adopt: str | None = None,
           starts: int | None = None, results: str | Path | None = None,
           out: str | Path | None = None, options: RunOptions = RunOptions(),
           say: Say = _quiet, warn: Say = _quiet) -> bool:
    """Check, adopt or search the reference optima of ``problems``; False if a check failed.
    A search keeps its multistart solves in ``RESULTS/optima/runs.sqlite`` (it resumes)."""
    from idto_study.report.atomic import write_failure
    if starts is not None and starts < 0:
        raise UsageError(f"--starts must be >= 0; got {starts}")
    path = Path(out) if out else DEFAULT_OPTIMA_FILE
    ref = packaged_optima(path)  # an --out that is not an optima file is refused here
    warm_up(problems[0])
    try:
        return _optima(problems, ref, path, check, adopt, starts, results, options, say, warn)
    except OSError as exc:  # the optima file could not be written
        raise UsageError(write_failure(path, exc)) from None


def _optima(problems: list[Problem], ref: ReferenceOptima, path: Path, check: bool,
            adopt: str | None, starts: int | None, results: str | Path | None,
            options: RunOptions, say: Say, warn: Say) -> bool:
    from idto_study.runners.studies import optimum_search
    if check:
        return optimum_search.check_all(problems, ref, say)
    if adopt:
        st, store = _stored(adopt, results)
        with open_store(store, readonly=True) as s:
            df = s.to_dataframe()
        if optimum_search.adopt(df, st.problem_file, st.name, ref, say):
            ref.save(path)
        return True
    opts = options.checked(warn)
    with open_store(store_path("optima", results)) as store:
        say(f"multistart solves in {store.path}")
        optimum_search.search_all(problems, ref, path, starts, say, store=store,
                                  workers=opts.workers, executor=opts.executor)
    say(f"reference optima in {path}")
    return True
