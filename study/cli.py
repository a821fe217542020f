"""idto-study: optimiser comparison for IDTO trajectory planning (Theron et al., ICAS 2018).

Subcommands: evaluate (one design), plan (one solve), fly (one closed-loop mission),
run / status (a study or a mission study), report (tables and figures from a results
store), reproduce (the paper studies and their reports: the main job), optima
(reference optima), backends, presets.
Results and reports go under the current folder unless --results / --out say otherwise.
User errors (bad flags, files, designs) exit with code 2 and a one-line message; a plan
whose design is infeasible exits with 1. This module is the only one that imports every
layer (formulations, runners, report, study).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import asdict
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from formulations.fields import Field, check_value, integer, number
from formulations.model import DesignError, TrajectoryModel, warm_up
from formulations.problem import DESIGN_NAMES, ConfigError, Problem, problem_key
from formulations.quality import IMPROVEMENT_TOL, gap, quality
from report.atomic import ReportError
from report.build import build_report
from report.compare import build_comparison
from report.export import FORMATS, export_runs
from report.missions import build_mission_report, flight_summary
from report.replay import write_replay
from runners.backend import backend_names, get_backend
from runners.batch import EXECUTORS, InputsChanged, run_study
from runners.codec import to_jsonable
from runners.engine import ExecutorError
from runners.executors import (
    DEFAULT_GRACE,
    INTERRUPTED,
    MAX_GRACE,
    deferred_interrupt,
    hard_limit,
    in_process_limit,
    note_interrupt,
)
from runners.flight import fly
from runners.identity import changes
from runners.missions import flight_hash, make_missions, run_missions
from runners.missions import tasks as mission_tasks
from runners.optima import (
    Candidate,
    certify,
    find_optimum,
    improve,
    known_candidates,
    polish_and_certify,
)
from runners.plan import expand, task_key
from runners.preset import PRESET_FIELDS, Preset
from runners.solve import solve_preset
from runners.store import ResultStore, StoreError
from study.config import load_problem
from study.definition import load_study, resolve_study_path
from study.missions import is_mission_study, load_mission_study
from study.optima import DEFAULT_OPTIMA_FILE, packaged_optima
from study.presets import get_preset, load_presets


class UsageError(Exception):
    """A user error: printed as one line, exit status 2."""


def _floats(text: str, what: str, n: int = 7) -> np.ndarray:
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


def _flag(flag: str, value: Any, rule: Field) -> Any:
    """A flag's value checked by the rule of the field it sets (one home for each rule)."""
    try:
        return check_value(rule, value, "", flag)
    except ConfigError as exc:
        raise UsageError(str(exc).removeprefix(": ")) from None


#: The rules of the flags that are not a file field.
SEED = Field(integer, lambda v: 0 <= v < 2**32, "must be an integer in 0..2**32-1",
             "give a seed such as 0")
GRACE = Field(number, lambda v: 0 <= v <= MAX_GRACE, f"must be a number of seconds in [0, "
              f"{MAX_GRACE:g}]", f"e.g. {DEFAULT_GRACE:g}")


def _problem(args) -> Problem:
    pf = load_problem(args.problem) if args.problem else load_problem()
    prob = pf.problem(args.experiment)
    if getattr(args, "objective", None):
        prob = prob.with_model(objective=args.objective)
    return prob


# ----------------------------------------------------------------------- evaluate
def cmd_evaluate(args) -> int:
    prob = _problem(args)
    model = TrajectoryModel(prob)
    x = _floats(args.design, "--design")
    try:
        model.check_design(x)
    except DesignError as exc:
        raise UsageError(f"--design: {exc}") from None
    ev = model.evaluate(x)
    c = dict(zip(model.constraint_names, map(float, ev.c_max[0])))
    viol = max(0.0, max(c.values()))
    feasible = bool(model.feasible(x, ev.c_max)[0])
    att = model.trajectory(x).attitude
    roll0, rollf = math.degrees(att.roll[0]), math.degrees(att.roll[-1])
    phi_table = prob.boundary.phi_deg  # Table 1's roll: not imposed, compared here
    if args.json:
        print(json.dumps(dict(objective=float(ev.objective[0]), constraints=c,
                              max_violation=viol, feasible=feasible,
                              objective_name=prob.model.objective,
                              roll_start_deg=roll0, roll_end_deg=rollf,
                              roll_table1_deg=phi_table)))
        return 0
    print(f"experiment {prob.scenario.name}, objective {prob.model.objective}: "
          f"F = {ev.objective[0]:.6g}")
    for name, val in c.items():
        print(f"  C {name:<10s} {val:12.5g}  {'ok' if val <= prob.model.feasibility_tol else 'VIOLATED'}")
    print(f"max violation {viol:.4g} -> {'feasible' if feasible else 'infeasible'} "
          f"(tolerance {prob.model.feasibility_tol:g})")
    print(f"roll at start {roll0:.3f} deg, at end {rollf:.3f} deg (Table 1 states "
          f"{phi_table:g} deg; the formulation does not impose it)")
    return 0


# --------------------------------------------------------------------------- plan
def _overrides(items: list[str] | None) -> dict[str, Any]:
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


def cmd_plan(args) -> int:
    prob = _problem(args)
    try:
        be = get_backend(args.backend) if args.backend else None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.preset:
        preset = get_preset(args.preset, load_presets())
        if be is not None and be.name != preset.backend:
            raise UsageError(f"--preset {preset.name} is for backend {preset.backend}, "
                             f"not {be.name}")
    elif be is None:
        raise UsageError("give --backend or --preset (see 'idto-study presets')")
    else:
        preset = Preset("", be.name)
    preset = preset.with_settings(**_overrides(args.set))
    if args.max_time is not None:
        _flag("--max-time", args.max_time, PRESET_FIELDS["max_time"])
    if args.seed is not None:
        _flag("--seed", args.seed, SEED)
    x0 = None
    if args.x0 is not None:
        x0 = _floats(args.x0, "--x0")
        lo, hi = np.asarray(prob.bounds.lower), np.asarray(prob.bounds.upper)
        if np.any(x0 < lo) or np.any(x0 > hi):
            j = int(np.argmax((x0 < lo) | (x0 > hi)))
            raise UsageError(f"--x0: component {j} = {x0[j]} is outside [{lo[j]}, {hi[j]}]")
    try:
        get_backend(preset.backend).settings(preset.settings)  # bad settings: exit 2 now
    except ValueError as exc:
        raise UsageError(f"--set / preset {preset.name or preset.backend}: {exc} -- fix: see "
                         f"'idto-study backends -v'") from None
    with deferred_interrupt():  # so that t_calc is the planning call, not the kernel's load
        warm_up(prob)
    limit = hard_limit(args.max_time or preset.max_time)
    with in_process_limit(limit, f"idto-study plan: error: the solve overran its hard limit of "
                                 f"{limit:g} s and was stopped -- fix: give --max-time or a "
                                 "preset with max_time"):
        res = solve_preset(prob, preset, x0=x0, seed=0 if args.seed is None else args.seed,
                           max_time=args.max_time)
    ref = packaged_optima().get(prob)  # judged after the solve; the planner never sees it
    q = quality(res.objective, res.success, ref)
    if args.json:
        print(json.dumps(to_jsonable(dict(
            design=res.x, success=res.success, verdict=res.verdict, t_calc=res.t_calc,
            nfval=res.nfval, t_f=res.t_f, objective=res.objective,
            max_violation=res.max_violation, status=res.status,
            native_status=res.native_status, backend=res.backend, preset=res.preset,
            ngrad=res.ngrad, iterations=res.iterations, stages=res.to_dict()["stages"],
            gap=q["gap"], reference_objective=q["reference_objective"]))))
    else:
        print(res.summary())
        if ref is not None:
            print(f"  gap to the reference optimum F* = {ref.objective:.6g} "
                  f"(t_f {ref.t_f:.4g} s): {100 * q['gap']:+.3g} %")
    return 0 if res.success else 1


# ------------------------------------------------------------------- run / status
def _results_root(results: str | None) -> Path:
    """``--results``, else ``./results`` (the current folder, never the install)."""
    root = Path(results) if results else Path.cwd() / "results"
    if root.exists() and not root.is_dir():
        raise UsageError(f"--results {root}: is a file, not a folder -- fix: give a folder "
                         "(it is created if missing)")
    return root


def _store_path(study_name: str, results: str | None) -> Path:
    return _results_root(results) / study_name / "runs.sqlite"


def _report_dir(study_name: str, out: str | None) -> Path:
    return Path(out) if out else Path.cwd() / "report" / study_name


def _list(text: str | None, what: str, prefix: str = "") -> list[str] | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"{what}: empty list -- fix: name at least one, or leave the "
                         "option out for all")
    return [f"{prefix}{t}" if prefix and t.isdigit() else t for t in items]


def _slice(args) -> dict[str, Any]:
    return dict(experiments=_list(args.experiments, "--experiments", "exp"),
                configurations=_list(args.configurations, "--configurations"),
                starts=args.starts)


def _check_slice(study, sl: dict[str, Any]) -> None:
    try:
        expand(study, None, **sl)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _workers(requested: int) -> int:
    """``--workers``, capped at twice the cores (warned above the core count)."""
    if requested < 1:
        raise UsageError(f"--workers must be >= 1; got {requested}")
    cores = os.cpu_count() or 1
    if requested > 2 * cores:
        print(f"idto-study: --workers {requested} capped at {2 * cores} (twice the {cores} "
              "cores)", file=sys.stderr)
        return 2 * cores
    if requested > cores:
        print(f"idto-study: warning: --workers {requested} is above the {cores} cores; runs "
              "compete for them, so t_calc is inflated", file=sys.stderr)
    return requested


def _run_options(args) -> dict[str, Any]:
    """The executor options of run / reproduce, checked before any store is touched."""
    grace = _flag("--grace", getattr(args, "grace", DEFAULT_GRACE), GRACE)
    scheduler = getattr(args, "scheduler", None)
    executor = getattr(args, "executor", "process")
    if scheduler:
        if executor != "dask":
            raise UsageError("--scheduler needs --executor dask")
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise UsageError(f"--scheduler {scheduler!r}: give an address such as "
                             "tcp://HOST:8786")
    return dict(workers=_workers(args.workers), executor=executor, grace=grace,
                scheduler=scheduler, rerun_changed=getattr(args, "rerun_changed", False),
                stamp=getattr(args, "stamp_inputs", False))


def _open_store(path: Path, readonly: bool = False) -> ResultStore:
    try:
        return ResultStore(path, readonly=readonly)
    except StoreError as exc:
        raise UsageError(str(exc)) from None


def _mission_study(name: str):
    """The mission study a name or path gives, or None for an optimisation study."""
    path = resolve_study_path(name)
    return load_mission_study(path) if path.exists() and is_mission_study(path) else None


def cmd_run(args) -> int:
    ms = _mission_study(args.study)
    if ms is not None:
        return _run_missions(ms, args)
    study = load_study(args.study)
    sl = _slice(args)
    opts = _run_options(args)
    _check_slice(study, sl)  # before creating a store
    store = _open_store(_store_path(study.name, args.results))
    print(f"{study.name} ({study.path}): results in {store.path}", flush=True)
    try:
        summary = run_study(study, store, **sl, **opts, fresh=args.fresh,
                            progress=not args.quiet, optima=packaged_optima())
    except InputsChanged as exc:
        raise UsageError(str(exc)) from None
    print("\n" + summary.line(study.name))
    _print_overview(store)
    print(f"results: {store.path}")
    return 0


def _run_missions(study, args) -> int:
    """``run`` of a mission study: every configuration flies every mission."""
    if args.experiments is not None:
        raise UsageError("--experiments: a mission study has missions, not experiments -- fix: "
                         "use --starts N for its first N missions")
    confs, n = _mission_slice(study, args)
    opts = _run_options(args)
    store = _open_store(_store_path(study.name, args.results))
    print(f"{study.name} ({study.path}): flights in {store.path}", flush=True)
    try:
        s = run_missions(study, store, configurations=confs, missions=n,
                         workers=opts["workers"], rerun_changed=opts["rerun_changed"],
                         fresh=args.fresh, progress=not args.quiet, grace=opts["grace"],
                         executor=opts["executor"], scheduler=opts["scheduler"])
    except InputsChanged as exc:
        raise UsageError(str(exc)) from None
    print("\n" + s.line(study.name, "flight"))
    print(flight_summary(store.to_dataframe()).to_string(index=False))
    print(f"results: {store.path}")
    return 0


def _mission_slice(study, args) -> tuple[list[str] | None, int | None]:
    """``--configurations`` and ``--starts`` of a mission study, checked."""
    confs = _list(args.configurations, "--configurations")
    for c in confs or ():
        if c not in study.configurations:
            raise UsageError(f"--configurations: {c!r} is not in {study.path} -- fix: use one of "
                             f"{list(study.configurations)}")
    n_all = study.spec.random + study.spec.hidden_mission
    if args.starts is not None and not 1 <= args.starts <= n_all:
        raise UsageError(f"--starts: must be in 1..{n_all} (the study's missions); got "
                         f"{args.starts}")
    return confs, args.starts


def cmd_fly(args) -> int:
    """One mission of a mission study, flown with one configuration."""
    study = _mission_study(args.study)
    if study is None:
        raise UsageError(f"{args.study}: not a mission study (kind = \"mission\") -- fix: use "
                         "'mission' or a copy of study/mission.toml")
    missions = make_missions(study.problem, study.spec)
    names = [m.name for m in missions]
    pick = args.mission
    mission = (missions[int(pick)] if pick.isdigit() and int(pick) < len(missions)
               else missions[names.index(pick)] if pick in names else None)
    if mission is None:
        raise UsageError(f"--mission {pick!r}: not a mission of {study.path} -- fix: give an "
                         f"index 0..{len(missions) - 1} or a name such as {names[0]}")
    presets = study.presets if args.preset in study.presets else load_presets()
    preset = get_preset(args.preset, presets) if args.preset in presets else None
    if preset is None:
        raise UsageError(f"--preset {args.preset!r}: unknown -- fix: use one of {sorted(presets)}")
    with deferred_interrupt():
        warm_up(study.problem)
    if args.html:  # a replay needs the whole flown history
        mission = dc_replace(mission, record=True)
    limit = hard_limit(study.flight_limit)
    with in_process_limit(limit, f"idto-study fly: error: the flight overran its hard limit "
                                 f"of {limit:g} s and was stopped -- fix: raise "
                                 "study.flight_limit in the mission study"):
        record = fly(study.problem, mission, preset, study.flight)
    if args.html:
        spheres = ([asdict(s) for s in mission.scenario.spheres], [asdict(s) for s in mission.hidden])
        write_replay({args.preset: record}, study.problem, Path(args.html), spheres=spheres)
    if args.json:
        print(json.dumps(to_jsonable({k: v for k, v in record.items()
                                      if k not in ("history", "plans", "path")}), indent=1))
    else:
        r = record
        print(f"{mission.name} flown with {args.preset}: "
              f"{'SUCCESS' if r['success'] else 'FAILED'} (goal missed by {r['goal_miss']:.2f} m, "
              f"{'a sphere entered' if r['entered_sphere'] else 'no sphere entered'}, limits "
              f"{'held' if r['limits_held'] else 'not held'}); min clearance {r['min_clearance']:.2f} m; "
              f"replans on time {r['on_time']}/{r['n_replans']} (late {r['late']}, failed {r['failed']}); "
              f"fuel {1e3 * r['fuel']:.2f} g; path {r['path_length']:.1f} m; flight {r['flight_time']:.2f} s")
        if args.html:
            print(f"replay: {args.html}")
    return 0 if record["success"] else 1


def _print_overview(store) -> None:
    df = store.to_dataframe()
    if df.empty:
        print("(no runs stored)")
        return
    df["ablation_label"] = df.get("ablation_label", pd.Series("", index=df.index)).fillna("")
    g = df.groupby(["experiment", "configuration", "ablation_label"], sort=False)
    rows = []
    for (e, c, a), d in g:
        ok = d[d.success.astype(bool)]
        row = dict(experiment=e, configuration=c, ablation=a or "-", runs=len(d),
                   success_pct=round(100 * len(ok) / len(d), 1),
                   t_calc_median_ms=round(1e3 * ok.t_calc.median(), 1) if len(ok) else None,
                   nfval_median=ok.nfval.median() if len(ok) else None)
        if "quality.tau_1e-02" in d.columns and d["quality.tau_1e-02"].notna().all():
            row["within_1pct"] = round(100 * d["quality.tau_1e-02"].astype(bool).mean(), 1)
            row["gap_median_pct"] = round(100 * ok.gap.median(), 3) if len(ok) else None
        rows.append(row)
    print(pd.DataFrame(rows).to_string(index=False))


def cmd_status(args) -> int:
    ms = _mission_study(args.study)
    if ms is not None:  # flights stored and missing per configuration
        path = _store_path(ms.name, args.results)
        confs, n = _mission_slice(ms, args)
        store = _open_store(path, readonly=True) if path.exists() else None
        have = store.identities() if store is not None else {}
        todo = mission_tasks(ms, confs, n)
        for c in dict.fromkeys(t["configuration"] for t in todo):
            mine = [t for t in todo if t["configuration"] == c]
            stale = sum(t["key"] in have and have[t["key"]][0] != flight_hash(t) for t in mine)
            print(f"{ms.name} {c}: {sum(t['key'] in have for t in mine)} of {len(mine)} flights stored"
                  + (f", {stale} made with other inputs (run --rerun-changed)" if stale else ""))
        _print_claims(store)
        return 0
    study = load_study(args.study)
    sl = _slice(args)
    _check_slice(study, sl)
    path = _store_path(study.name, args.results)
    if not path.exists():
        print(f"{study.name}: nothing run yet ({path} does not exist)")
        return 0
    store = _open_store(path, readonly=True)
    have = store.keys()
    plan = expand(study, store, **sl)
    ch = changes(store, [t for ts in plan.values() for t in ts])
    stale = set(ch.changed) | set(ch.unrecorded)
    print(f"study {study.name} ({study.path}), store {path}: {len(store)} runs stored")
    for exp, tasks in plan.items():
        by_conf: dict[str, list[int]] = {}
        for t in tasks:
            d = by_conf.setdefault(f"{t['configuration']} {t['ablation_label']}".strip(), [0, 0, 0])
            d[0] += task_key(t) in have
            d[1] += 1
            d[2] += task_key(t) in stale
        for conf, (n_done, n_all, n_stale) in by_conf.items():
            state = "complete" if n_done == n_all else f"missing {n_all - n_done}"
            if n_stale:
                state += f", {n_stale} made with other inputs"
            print(f"  {exp:5s} {conf:28s} {n_done:4d}/{n_all:<4d} {state}")
        if not tasks:
            print(f"  {exp:5s} waits for its source runs")
    if ch:
        print(f"inputs changed: {ch.summary()} ('run --rerun-changed' re-runs them)")
    _print_claims(store)
    env = store.environment()
    if env:
        print(f"environment: python {env.get('python')}, drake {env.get('drake')}, "
              f"{env.get('cpu')} x{env.get('cores')}, commit {str(env.get('git_commit'))[:10]}")
    return 0


def _print_claims(store: ResultStore | None) -> None:
    """Tasks another ``run`` is executing now (claimed in the store, not yet stored)."""
    claims = store.claims() if store is not None else {}
    if claims:
        pids = sorted({f"{c['host']}:{c['pid']}" for c in claims.values()})
        print(f"running now: {len(claims)} task{'s' if len(claims) != 1 else ''} claimed by "
              f"{', '.join(pids)} (a claim whose process is gone is taken over by the next run)")


# ------------------------------------------------------------------ report / main
def _stored_study(args):
    """The study and the path of its store, which must exist (report, export)."""
    study = load_study(args.study)
    path = _store_path(study.name, args.results)
    if not path.exists():
        raise UsageError(f"no results for study {study.name} at {path}; run "
                         f"'idto-study run {args.study}' first")
    return study, path


def cmd_report(args) -> int:
    ms = _mission_study(args.study)
    if ms is not None:
        path = _store_path(ms.name, args.results)
        if not path.exists():
            raise UsageError(f"no flights of {ms.name} at {path}; run 'idto-study run "
                             f"{args.study}' first")
        out = _report_dir(ms.name, args.out)
        info = build_mission_report(path, out, study_name=ms.name, problem=ms.problem,
                                    configurations=list(ms.configurations),
                                    skip_damaged=args.skip_damaged)
        _say_damaged(path, info["damaged"])
        print(f"report of {info['n_flights']} flights written to {out}: {len(info['files'])} "
              f"files; read {info['markdown']}")
        return 0
    study, path = _stored_study(args)
    out = _report_dir(study.name, args.out)
    with _open_store(path, readonly=True) as store:
        n_runs = len(store)
    if not n_runs:
        raise UsageError(f"{path} holds no runs: nothing to report; run "
                         f"'idto-study run {args.study}' first")
    info = build_report(path, out, study_name=study.name, problem_file=study.problem_file,
                        optima=packaged_optima(), skip_damaged=getattr(args, "skip_damaged", False))
    _say_damaged(path, info["damaged"])
    print(f"report of {info['n_runs']} runs written to {out}: {len(info['files'])} files; "
          f"open {info['html']} or read {info['markdown']}")
    return 0


def _say_damaged(path: Path, keys: list[str]) -> None:
    if keys:
        print(f"idto-study: {len(keys)} damaged record{'s' if len(keys) != 1 else ''} of {path} "
              f"left out (--skip-damaged): {', '.join(keys[:3])}"
              + (f" and {len(keys) - 3} more" if len(keys) > 3 else ""), file=sys.stderr)


def cmd_export(args) -> int:
    study, path = _stored_study(args)
    out = Path(args.out) if args.out else path.with_name(f"runs.{args.format}")
    with _open_store(path, readonly=True) as store:
        store.skip_damaged = args.skip_damaged
        try:
            n = export_runs(store, out, args.format, study_name=study.name)
        except ImportError as exc:
            raise UsageError(str(exc)) from None
        _say_damaged(path, store.damaged)
    print(f"{n} runs of {study.name} written to {out}")
    return 0


#: The studies of ``reproduce``: label -> study (Eq. 2 as printed, and the fuel objective).
REPRODUCE_STUDIES = {"Eq. 2": "paper", "fuel": "paper-fuel"}


def cmd_reproduce(args) -> int:
    """Run the paper study with both objectives, report each, then both side by side."""
    out_root = Path(args.out) if args.out else Path.cwd() / "report"
    stores, reports = {}, {}
    for label, name in REPRODUCE_STUDIES.items():
        print(f"== {name} ({label}) ==", flush=True)
        run_args = argparse.Namespace(**{**vars(args), "study": name, "fresh": False,
                                         "experiments": None, "configurations": None})
        cmd_run(run_args)
        cmd_report(argparse.Namespace(**{**vars(run_args), "out": str(out_root / name)}))
        stores[label] = _store_path(load_study(name).name, args.results)
        reports[label] = out_root / name
    info = build_comparison(stores, reports, out_root / "reproduce")
    print(f"side-by-side report written to {info['html'].parent}: open {info['html']} or "
          f"read {info['markdown']}")
    return 0


def cmd_backends(args) -> int:
    for name in backend_names():
        be = get_backend(name)
        ok, why = be.available()
        print(f"{name:20s} {'available' if ok else 'UNAVAILABLE: ' + why:12s}  {be.description}")
        if args.verbose:
            for k, p in be.parameters.items():
                print(f"    {k:24s} = {p.default!r:12}  {p.doc}")
    return 0


def cmd_presets(args) -> int:
    presets = load_study(args.study).presets if args.study else load_presets()
    for name, p in presets.items():
        limits = ", ".join(f"{k} {v}" for k, v in (("max_evaluations", p.max_evaluations),
                                                      ("max_time", p.max_time)) if v is not None)
        limits += "" if p.returned == "best" else f", returned {p.returned}"
        print(f"{name:22s} backend {p.backend:14s} {limits}")
        if args.verbose:
            for k, v in get_backend(p.backend).settings(p.settings).items():
                mark = "" if k in p.settings else "  (default)"
                print(f"    {k:24s} = {v!r}{mark}")
    return 0


def cmd_optima(args) -> int:
    pf = load_problem(args.problem) if args.problem else load_problem()
    path = Path(args.out) if args.out else DEFAULT_OPTIMA_FILE
    ref = packaged_optima(path)
    scenarios = _list(args.experiments, "--experiments", "exp") or ["exp1", "exp2", "exp3"]
    objectives = _list(args.objectives, "--objectives") or ["paper", "fuel"]
    for o in objectives:
        if o not in ("paper", "fuel"):
            raise UsageError(f"--objectives: {o!r} is unknown; use paper and/or fuel")
    problems = []
    for scen in scenarios:
        for obj in objectives:
            kw = dict(objective=obj)
            if args.nodes:
                kw["n_nodes"] = args.nodes
            problems.append(pf.problem(scen).with_model(**kw))
    if args.starts is not None and args.starts < 0:
        raise UsageError(f"--starts must be >= 0; got {args.starts}")
    warm_up(problems[0])
    if args.check:
        bad = 0
        for prob in problems:
            opt = ref.get(prob)
            if opt is None:
                print(ref.describe(prob))
                bad += 1
                continue
            c = certify(prob, opt.design)
            ok = c["certified"] and abs(c["objective"] - opt.objective) <= 1e-12 * abs(opt.objective)
            bad += not ok
            print(f"{prob.scenario.name} {prob.model.objective:5s} N={prob.model.n_nodes}: "
                  f"F* = {opt.objective:.10g}, max C_j = {c['max_constraint']:.3g}, "
                  f"max improvement {c['max_improvement']:.2e} -> "
                  f"{'certified' if ok else 'NOT certified'}")
        return 1 if bad else 0
    if args.adopt:
        return _adopt(args, ref, path)

    def log(m: str) -> None:
        print(m, flush=True)

    def known(prob):
        return [o for o in ref.entries.values() if o.objective_name == prob.model.objective
                and o.n_nodes == prob.model.n_nodes]

    def keep_better(prob, opt) -> None:
        old = ref.get(prob)
        if old is not None:
            change = gap(opt.objective, old.objective)
            print(f"  previous reference {old.objective:.10g}: relative change {change:+.2e}"
                  + ("" if change < -IMPROVEMENT_TOL else " (kept the previous entry)"))
            if not change < -IMPROVEMENT_TOL:
                return
        ref.put(opt)
        ref.save(path)

    if args.starts != 0:  # --starts 0: only the cross-check below
        for prob in problems:
            log(f"{prob.scenario.name}, objective {prob.model.objective}, "
                f"N = {prob.model.n_nodes}:")
            keep_better(prob, find_optimum(prob, starts=args.starts or 100, known=known(prob),
                                           log=log))
    # Cross-check: a design of another scenario that the judge accepts here and that
    # beats this reference (e.g. Exp 3's on Exp 2, which lacks one sphere) is polished
    # and certified, so the result does not depend on the order of the search.
    for prob in problems:
        cur = ref.get(prob)
        if cur is None:
            continue
        better = [c for c in known_candidates(prob, known(prob))
                  if gap(c.objective, cur.objective) < -IMPROVEMENT_TOL]
        if better:
            log(f"{prob.scenario.name}, objective {prob.model.objective}: {better[0].source} "
                f"is better here ({better[0].objective:.10g}); polishing it")
            opt = improve(prob, known(prob), log=log)
            opt.found_by = f"{cur.found_by.split(';')[0]}; then {opt.found_by}"
            keep_better(prob, opt)
    print(f"reference optima in {path}")
    return 0


def _adopt(args, ref, path: Path) -> int:
    """Adopt better designs found by a study's runs (polished and certified first)."""
    study = load_study(args.adopt)
    store_path = _store_path(study.name, args.results)
    if not store_path.exists():
        raise UsageError(f"--adopt: no results for study {study.name} at {store_path}")
    with _open_store(store_path, readonly=True) as store:
        df = store.to_dataframe()
    if "gap" not in df.columns:
        print(f"{study.name}: no run records a gap; nothing to adopt")
        return 0
    better = df[df.success.astype(bool) & (df.gap < -IMPROVEMENT_TOL)]
    if better.empty:
        print(f"{study.name}: no run beats its reference optimum by more than "
              f"{IMPROVEMENT_TOL:g} (relative); nothing to adopt")
        return 0
    adopted = 0
    for key, grp in better.groupby("reference_key"):
        row = grp.sort_values("gap").iloc[0]
        old = ref.entries[key]
        prob = study.problem_file.problem(old.scenario).with_model(
            objective=old.objective_name, n_nodes=old.n_nodes)
        if problem_key(prob) != key:
            print(f"  {old.scenario} {old.objective_name}: the study's problem differs from "
                  "the reference's; skipped")
            continue
        cand = Candidate(np.asarray(row.x, float), float(row.objective),
                         f"study {study.name} run {row.key}")
        new = polish_and_certify(prob, [cand], f"adopted from study {study.name}; "
                                               f"previously: {old.found_by}")
        if new.certified and new.objective < old.objective:
            ref.put(new)
            adopted += 1
            print(f"  {old.scenario} {old.objective_name}: {old.objective:.10g} -> "
                  f"{new.objective:.10g} (adopted)")
    if adopted:
        ref.save(path)
        print(f"{adopted} reference optim{'um' if adopted == 1 else 'a'} updated in {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="idto-study", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    def problem_args(sp, objective=True):
        sp.add_argument("--experiment", "-e", required=True,
                        help="scenario: 1, 2, 3 or exp1..exp3")
        sp.add_argument("--problem", help="problem TOML (default: the packaged problem.toml)")
        if objective:
            sp.add_argument("--objective", choices=["paper", "fuel"],
                            help="override the problem file's objective")

    def slice_args(sp):
        sp.add_argument("study", help="study name (a NAME.toml here, else a packaged "
                                      "study: paper, paper-fuel, backends, ...) or a path")
        sp.add_argument("--experiments", "-e", help="comma list, e.g. 1,3 or exp1,exp3")
        sp.add_argument("--configurations", "-c", help="comma list of preset names")
        sp.add_argument("--starts", type=int, help="use the first N of the study's LHS starts")
        sp.add_argument("--results", help="results root (default: ./results)")

    def run_args(sp):
        sp.add_argument("--workers", type=int, default=1,
                        help="worker processes (default 1: faithful timings)")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")
        sp.add_argument("--executor", choices=EXECUTORS, default="process",
                        help="process: worker processes under a watchdog (default); inline: "
                             "this process, no hard time limit; dask: a Dask cluster")
        sp.add_argument("--scheduler", help="with --executor dask: the address of a running "
                                            "scheduler, tcp://HOST:PORT (default: a local "
                                            "cluster of --workers processes)")
        sp.add_argument("--grace", type=float, default=DEFAULT_GRACE,
                        help="seconds a run may overrun its preset's max_time before its "
                             f"worker is killed (default {DEFAULT_GRACE:g})")

    sp = sub.add_parser("evaluate", help="objective, constraints and feasibility of one design")
    problem_args(sp)
    sp.add_argument("--design", required=True, help="a_x0,a_xf,a_y0,a_yf,a_z0,a_zf,t_f")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_evaluate)

    sp = sub.add_parser("plan", help="one solve with one backend or preset (exit 1 if the "
                                     "design is infeasible)")
    problem_args(sp)
    sp.add_argument("--backend", "-b", help="backend name (see 'idto-study backends')")
    sp.add_argument("--preset", "-p", help="preset name (see 'idto-study presets')")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--x0", help="initial guess: 7 comma-separated values")
    g.add_argument("--seed", type=int, help="seed of the initial guess and of DE (default 0)")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a setting (repeatable; nested: local_settings.tol=1e-6)")
    sp.add_argument("--max-time", type=float, help="wall-clock budget [s]")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_plan)

    sp = sub.add_parser("fly", help="one mission of a mission study, flown in closed loop with "
                                    "one configuration (exit 1 if the mission fails)")
    sp.add_argument("study", nargs="?", default="mission", help="mission study (default: mission)")
    sp.add_argument("--preset", "-p", default="realtime", help="configuration (default: realtime)")
    sp.add_argument("--mission", "-m", default="0",
                    help="mission index or name (default 0: exp3-hidden)")
    sp.add_argument("--html", help="also write the interactive 3D replay (Meshcat) to this file")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_fly)

    sp = sub.add_parser("run", help="run (or resume) a study, or fly a mission study")
    slice_args(sp)
    run_args(sp)
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--resume", dest="fresh", action="store_false", default=False,
                   help="skip runs already stored (default)")
    g.add_argument("--fresh", dest="fresh", action="store_true",
                   help="delete the stored runs of the selected slice first")
    sp.add_argument("--rerun-changed", action="store_true",
                    help="re-run stored runs whose inputs changed (the rest are kept)")
    sp.add_argument("--stamp-inputs", action="store_true",
                    help="record today's inputs on runs stored without any (a store made "
                         "before runs recorded their inputs)")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("reproduce", help="run the paper studies (Eq. 2 and fuel) on their "
                                          "defaults, then write their reports")
    sp.add_argument("--starts", type=int, help="use the first N of the studies' LHS starts")
    sp.add_argument("--results", help="results root (default: ./results)")
    sp.add_argument("--out", help="report root (default: ./report); the reports go to "
                                  "OUT/paper, OUT/paper-fuel and OUT/reproduce")
    sp.add_argument("--rerun-changed", action="store_true",
                    help="re-run stored runs whose inputs changed (the rest are kept)")
    run_args(sp)
    sp.set_defaults(func=cmd_reproduce)

    sp = sub.add_parser("status", help="what is done and missing of a study (or a slice)")
    slice_args(sp)
    sp.set_defaults(func=cmd_status)

    sp = sub.add_parser("report", help="tables and figures of a study's results")
    sp.add_argument("study", help="study name or path")
    sp.add_argument("--results", help="results root (default: ./results)")
    sp.add_argument("--out", help="output folder (default: ./report/STUDY)")
    sp.add_argument("--skip-damaged", action="store_true",
                    help="leave out stored records that cannot be read (named on stderr)")
    sp.set_defaults(func=cmd_report)

    sp = sub.add_parser("export", help="one flat row per run, as CSV or Parquet")
    sp.add_argument("study", help="study name or path")
    sp.add_argument("--results", help="results root (default: ./results)")
    sp.add_argument("--format", choices=FORMATS, default="csv")
    sp.add_argument("--out", help="output file (default: RESULTS/STUDY/runs.FORMAT)")
    sp.add_argument("--skip-damaged", action="store_true",
                    help="leave out stored records that cannot be read (named on stderr)")
    sp.set_defaults(func=cmd_export)

    sp = sub.add_parser("optima", help="find, check or adopt the reference optima")
    sp.add_argument("--problem", help="problem TOML (default: the packaged problem.toml)")
    sp.add_argument("--experiments", "-e", help="comma list of scenarios (default 1,2,3)")
    sp.add_argument("--objectives", help="comma list: paper,fuel (default both)")
    sp.add_argument("--nodes", type=int, help="N (default: the problem file's)")
    sp.add_argument("--starts", type=int, help="multistart size (default 100; 0: only "
                                               "polish the designs already in the file)")
    sp.add_argument("--out", help="optima file (default: the packaged optima.json)")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--check", action="store_true",
                   help="re-certify the stored optima instead of searching (exit 1 if any fails)")
    g.add_argument("--adopt", metavar="STUDY",
                   help="adopt better designs found by a study's runs (polished, certified)")
    sp.add_argument("--results", help="results root of --adopt (default: ./results)")
    sp.set_defaults(func=cmd_optima)

    sp = sub.add_parser("backends", help="list the solver backends")
    sp.add_argument("--verbose", "-v", action="store_true", help="with their settings")
    sp.set_defaults(func=cmd_backends)

    sp = sub.add_parser("presets", help="list the presets (named solver configurations)")
    sp.add_argument("--study", help="the presets a study sees (default: the packaged "
                                    "presets.toml)")
    sp.add_argument("--verbose", "-v", action="store_true", help="with every setting")
    sp.set_defaults(func=cmd_presets)
    return p


#: Options whose value is a comma list that may start with a minus sign.
_VECTOR_OPTIONS = ("--design", "--x0")


def _join_vector_options(argv: list[str]) -> list[str]:
    """``--design -6.7,3`` -> ``--design=-6.7,3`` (argparse would take -6.7,3 for a flag)."""
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        if argv[i] in _VECTOR_OPTIONS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            next(it, None)
        else:
            out.append(argv[i])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(_join_vector_options(argv))
    logging.getLogger("drake").setLevel(logging.ERROR)
    with contextlib.suppress(ValueError):  # `kill PID` cleans up as Ctrl-C does
        signal.signal(signal.SIGTERM, _terminate)
        signal.signal(signal.SIGINT, note_interrupt)  # a swallowed Ctrl-C is remembered
    INTERRUPTED.clear()  # each command starts uninterrupted (main may be called again)
    try:
        status = args.func(args)
        sys.stdout.flush()  # inside the try: a closed pipe shows up at this flush
        return status
    except (UsageError, ConfigError, StoreError, ReportError, ExecutorError) as exc:
        print(f"idto-study {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `idto-study status paper | head`: not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes
        return 0
    except KeyboardInterrupt:
        print(f"idto-study {args.command}: interrupted; stored runs are kept, run the "
              "command again to resume", file=sys.stderr)
        return 130
    except Terminated:
        print(f"idto-study {args.command}: terminated; stored runs are kept, run the "
              "command again to resume", file=sys.stderr)
        return 143


class Terminated(BaseException):
    """SIGTERM, raised so that the executors' clean-up (workers, scratch files) runs."""


def _terminate(signum, frame) -> None:
    raise Terminated


if __name__ == "__main__":
    sys.exit(main())
