"""One design, one solve: evaluate, trajectory, plan, and the text the CLI prints of each."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from idto_study.api.inputs import SEED, UsageError, check_flag, open_store
from idto_study.api.studies import stored_study
from idto_study.formulations.audit import audit
from idto_study.formulations.fields import Field, integer
from idto_study.formulations.model import DesignError, TrajectoryModel
from idto_study.formulations.problem import MAX_NODES, ConfigError, Problem
from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.preset_file import get_preset, load_presets
from idto_study.runners.backends.base import get_backend, prepare_preset
from idto_study.runners.backends.preset import PRESET_FIELDS, Preset
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.engine.codec import to_jsonable
from idto_study.runners.engine.executors import (
    deferred_interrupt,
    hard_limit,
    in_process_limit,
)

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)

    from idto_study.runners.engine.store import ResultStore


# ------------------------------------------------------------------ one design, one solve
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
    st, path = stored_study(name, results)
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
    The reference optimum is looked up after the solve: the planner never sees it.

    Before the clock, the compiled kernel is loaded and the backend prepares this
    problem and preset (:func:`runners.backends.base.prepare_preset`: the realtime
    planner's stage models and a rehearsal), so that a one-shot plan's t_calc is a warm
    in-process solve's (benchmarks/one_shot.py); building the program stays inside it."""
    if max_time is not None:
        check_flag("--max-time", max_time, PRESET_FIELDS["max_time"])
    if seed is not None:
        check_flag("--seed", seed, SEED)
    if x0 is not None:
        lo, hi = np.asarray(prob.bounds.lower), np.asarray(prob.bounds.upper)
        if np.any(x0 < lo) or np.any(x0 > hi):
            j = int(np.argmax((x0 < lo) | (x0 > hi)))
            raise UsageError(f"--x0: component {j} = {x0[j]} is outside [{lo[j]}, {hi[j]}]")
    # before the clock, so that t_calc is the planning call and a one-shot plan's is a warm
    # solve's: the kernel's load, then the backend's models and first calls
    with deferred_interrupt():
        warm_up(prob)
        prepare_preset(prob, preset)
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
        t_cpu=res.t_cpu,
        nfval=res.nfval, t_f=res.t_f, objective=res.objective, margins=margin,
        max_violation=res.max_violation, status=res.status,
        native_status=res.native_status,
        ngrad=res.ngrad, iterations=res.iterations, stages=res.to_dict()["stages"],
        gap=q["gap"], reference_objective=q["reference_objective"],
        units=dict(objective=unit, reference_objective=unit, t_calc="s", t_cpu="s", t_f="s",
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


