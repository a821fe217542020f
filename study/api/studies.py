"""The study commands (run, dry run, status, report, export) over the three study kinds
(optimisation, mission, peers), each dispatched by the study's kind."""
from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from idto_study.api.inputs import (
    REFERENCE_RESULTS,
    RunOptions,
    Say,
    UsageError,
    heldout_store,
    open_store,
    quiet,
    report_dir,
    store_path,
)
from idto_study.api.registries import Plugins, use_plugins, with_plugins
from idto_study.formulations.problem import ConfigError
from idto_study.formulations.suggest import did_you_mean
from idto_study.optima_file import packaged_optima, study_optima

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)
    import pandas as pd

    from idto_study.dry_run import DryRun
    from idto_study.runners.engine.loop import RunSummary
    from idto_study.runners.flight.missions import MissionStudy
    from idto_study.runners.studies.peers import PeersStudy
    from idto_study.runners.studies.runs import StudyStatus
    from idto_study.runners.studies.study import Study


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


# ------------------------------------------------------------------ one table of kinds
@dataclass(frozen=True)
class Kind:
    """What the study commands do for one kind of study: each command is one body over
    this table, not a ladder of ``isinstance`` tests.

    ``slice`` turns a :class:`Slice` into the kind's keywords (a user error first, before
    any store); ``check`` refuses what cannot run (Exp 4 without its source runs); ``run``
    executes on the one engine and returns the summary and a table of the store;
    ``status`` and ``report`` read the store."""
    noun: str  # one task: "run", "flight", "solve"
    holds: str  # what its store holds, as a command says it
    slice: Callable[[Any, Slice], dict[str, Any]]
    run: Callable[..., tuple[Any, Any]]
    status: Callable[..., Any]
    report: Callable[..., dict[str, Any]]
    check: Callable[..., None] = lambda *a, **k: None


def _peers_slice(st: PeersStudy, part: Slice) -> dict[str, Any]:
    """The one slice flag a peers study takes (``run`` and ``status`` alike)."""
    if part.experiments is not None or part.configurations is not None:
        raise UsageError("--experiments / --configurations: a peers study runs its rows "
                         "whole -- fix: use --starts N for its first N starts")
    if part.starts is not None and not 1 <= part.starts <= st.starts:
        raise UsageError(f"--starts: must be in 1..{st.starts}; got {part.starts}")
    return dict(starts=part.starts)


def _peers_check(st: PeersStudy, name: str, sl: dict[str, Any], results: Any,
                 say: Say = quiet) -> None:
    """A CasADi row without CasADi installed, or a replanning experiment without its
    stored source runs: one line and exit 2, before any store."""
    if any(r.formulation.startswith("casadi") for r in st.rows):
        from idto_study.formulations.peers.casadi_peers import casadi_version
        try:
            casadi_version()
        except ImportError as exc:
            raise UsageError(f"{st.path}: rows: {exc} (or remove the casadi-* rows)") from None
    if st.replan is not None:
        from idto_study.runners.studies.peers import SourcesMissing, replan_sources
        try:
            replan_sources(st, store_path(st.name, results).parent.parent)
        except SourcesMissing as exc:
            raise UsageError(str(exc)) from None


def _missions_slice(st: MissionStudy, part: Slice) -> dict[str, Any]:
    confs, n = part.of_missions(st)
    return dict(configurations=confs, missions=n)


def _run_study(st: Study, store: Any, sl: dict[str, Any], opts: RunOptions, *, fresh: bool,
               progress: bool, warn: Say) -> tuple[Any, Any]:
    from idto_study.report.stores.runs import overview
    from idto_study.runners.studies.runs import run_study
    summary = run_study(st, store, **sl, workers=opts.workers, rerun_changed=opts.rerun_changed,
                        fresh=fresh, progress=progress, grace=opts.grace, executor=opts.executor,
                        scheduler=opts.scheduler, stamp=opts.stamp, optima=study_optima(st),
                        warn=warn)
    if st.peers:
        summary = _run_companion(st, store, sl, opts, summary, fresh=fresh, progress=progress,
                                 warn=warn)
    return summary, overview(store.to_dataframe())


def companion_store(st: Study, store_file: Path) -> Path:
    """The store of a study's companion peers study (``study.peers``): beside its own,
    under the same results root."""
    return store_file.parent.parent / st.peers / "runs.sqlite"


def _run_companion(st: Study, store: Any, sl: dict[str, Any], opts: RunOptions,
                   summary: Any, *, fresh: bool, progress: bool, warn: Say) -> Any:
    """Run the study's peers companion into its own store; the two summaries as one. A
    slice of experiments or configurations runs the study's part alone (said)."""
    from idto_study.runners.studies.peers import run_peers
    if sl.get("experiments") is not None or sl.get("configurations") is not None:
        warn(f"idto-study: {st.peers} (the peer row) not run: a slice of experiments or "
             f"configurations runs {st.name}'s own part only")
        return summary
    peers = peers_study(st.peers)
    if peers is None:
        raise UsageError(f"{st.path}: study.peers: {st.peers!r} is not a peers study -- fix: "
                         "name a study file with kind = \"peers\"")
    with open_store(companion_store(st, store.path)) as pstore:
        part = run_peers(peers, pstore, starts=sl.get("starts"), workers=opts.workers,
                         executor=opts.executor, progress=progress,
                         rerun_changed=opts.rerun_changed, grace=opts.grace)
    return summary.plus(part)


def _run_missions(st: MissionStudy, store: Any, sl: dict[str, Any], opts: RunOptions, *,
                  fresh: bool, progress: bool, warn: Say) -> tuple[Any, Any]:
    from idto_study.report.text.mission import flight_summary
    from idto_study.runners.flight.missions import run_missions
    summary = run_missions(st, store, **sl, workers=opts.workers,
                           rerun_changed=opts.rerun_changed, fresh=fresh, progress=progress,
                           grace=opts.grace, executor=opts.executor, scheduler=opts.scheduler)
    return summary, flight_summary(store.to_dataframe())


def _run_peers(st: PeersStudy, store: Any, sl: dict[str, Any], opts: RunOptions, *,
               fresh: bool, progress: bool, warn: Say) -> tuple[Any, Any]:
    from idto_study.report.stats.peers import peers_overview
    from idto_study.runners.studies.peers import run_peers
    summary = run_peers(st, store, **sl, workers=opts.workers, executor=opts.executor,
                        progress=progress, rerun_changed=opts.rerun_changed, grace=opts.grace)
    return summary, peers_overview(store.to_dataframe())


def _study_status(st: Study, store: Any, path: Path, sl: dict[str, Any], name: str,
                  results: str | Path | None) -> StudyStatus:
    from idto_study import catalogue  # the waiting replans' source runs, and their command
    from idto_study.runners.studies.runs import study_status
    out = study_status(st, store, path, sl)
    out.lines = catalogue.source_status(st, name, store.keys() if store else set(), sl, results,
                                        out.lines)
    if st.peers and (peers := peers_study(st.peers)) is not None:  # its companion's solves
        from idto_study.runners.studies.peers import peers_status
        ppath = companion_store(st, path)
        pstore = open_store(ppath, readonly=True) if ppath.exists() else None
        try:
            out.lines += peers_status(peers, pstore, sl.get("starts"))
        finally:
            if pstore is not None:
                pstore.close()
    return out


def _missions_status(st: MissionStudy, store: Any, path: Path, sl: dict[str, Any], name: str,
                     results: str | Path | None) -> StudyStatus:
    from idto_study.runners.flight.missions import mission_status
    return mission_status(st, store, sl["configurations"], sl["missions"])


def _peers_status(st: PeersStudy, store: Any, path: Path, sl: dict[str, Any], name: str,
                  results: str | Path | None) -> StudyStatus:
    from idto_study.runners.studies.peers import peers_status
    from idto_study.runners.studies.runs import StudyStatus
    return StudyStatus(peers_status(st, store, sl["starts"])).claimed(store)


def _study_report(st: Study, path: Path, out: Path, name: str, results: str | Path | None,
                  **kw: Any) -> dict[str, Any]:
    from idto_study.report.pages.study import build_report
    with open_store(path, readonly=True) as store:
        n_runs = len(store)
    if not n_runs:
        raise UsageError(f"{path} holds no runs: nothing to report; run "
                         f"'idto-study run {name}' first")
    if st.suite is not None:  # the scenario suite's page (with its peer row's store)
        from idto_study.report.pages.suite import build_suite_report
        return build_suite_report(path, companion_store(st, path) if st.peers else None, out,
                                  study=st, optima=study_optima(st), **kw)
    return build_report(path, out, study_name=st.name, problem_file=st.problem_file,
                        optima=packaged_optima(), heldout_store=heldout_store(st, results), **kw)


def _missions_report(st: MissionStudy, path: Path, out: Path, name: str,
                     results: str | Path | None, **kw: Any) -> dict[str, Any]:
    from idto_study.report.pages.mission import build_mission_report
    return build_mission_report(path, out, study_name=st.name, problem=st.problem,
                                configurations=list(st.configurations), **kw)


def _peers_report(st: PeersStudy, path: Path, out: Path, name: str, results: str | Path | None,
                  **kw: Any) -> dict[str, Any]:
    from idto_study.report.pages.peers import build_peers_report
    from idto_study.runners.studies.peers import SourcesMissing, peer_tasks, replan_sources
    try:
        sources = replan_sources(st, path.parent.parent)
    except SourcesMissing:
        sources = []
    return build_peers_report(path, out, study_name=st.name, optima=packaged_optima(),
                              planned=len(peer_tasks(st, sources=sources)), **kw)


def check_sources(st: Study, name: str, sl: dict[str, Any], results: str | Path | None,
                  say: Say = quiet) -> None:
    """Refuse a slice whose replanning experiment (Exp 4) has neither stored nor planned
    source runs (:func:`catalogue.check_sources`: the refusal names them and the command
    that makes them); a stored source without a success is said, not refused."""
    from idto_study import catalogue
    from idto_study.runners.engine.store import StoreError
    try:
        catalogue.check_sources(st, name, sl, results, store_path(st.name, results), say)
    except (ConfigError, StoreError) as exc:
        raise UsageError(str(exc)) from None


@functools.cache
def _kinds() -> tuple[tuple[type, Kind], ...]:
    """The table, by study class (the classes load with the engine: on first use)."""
    from idto_study.runners.flight.missions import MissionStudy
    from idto_study.runners.studies.peers import PeersStudy
    from idto_study.runners.studies.study import Study
    return ((PeersStudy, Kind("solve", "solves", _peers_slice, _run_peers, _peers_status,
                              _peers_report, _peers_check)),
            (MissionStudy, Kind("flight", "flights", _missions_slice, _run_missions,
                                _missions_status, _missions_report)),
            (Study, Kind("run", "results", lambda st, part: part.of(st), _run_study,
                         _study_status, _study_report, check_sources)))


def kind_of(st: Any) -> Kind:
    """The :class:`Kind` of a loaded study."""
    for cls, kind in _kinds():
        if isinstance(st, cls):
            return kind
    raise TypeError(f"not a study: {type(st).__name__}")


# ------------------------------------------------------------------ the commands
def run(name: str, part: Slice = Slice(), options: RunOptions = RunOptions(), *,
        results: str | Path | None = None, fresh: bool = False, progress: bool = False,
        say: Say = quiet, warn: Say = quiet, plugins: Plugins = None) -> RunDone:
    """Run (or resume) a study, a mission study or a peers study slice: every task kind on
    one engine. ``plugins`` (``--plugins``, :func:`use_plugins`) join the study's own, in
    every worker."""
    from idto_study.runners.engine.loop import InputsChanged
    refs = use_plugins(plugins)  # before the study, whose presets may name its backends
    st = with_plugins(load(name), refs)
    kind = kind_of(st)
    sl = kind.slice(st, part)  # before creating a store
    kind.check(st, name, sl, results, say)
    opts = options.checked(warn)
    store = open_store(store_path(st.name, results))
    say(f"{st.name} ({st.path}): {kind.holds} in {store.path}")
    try:
        summary, table = kind.run(st, store, sl, opts, fresh=fresh, progress=progress, warn=warn)
    except InputsChanged as exc:
        raise UsageError(str(exc)) from None
    return RunDone(st, summary, store.path, table, kind.noun)


def dry_run(name: str, part: Slice = Slice(), options: RunOptions = RunOptions(), *,
            results: str | Path | None = None, fresh: bool = False,
            warn: Say = quiet, plugins: Plugins = None) -> DryRun:
    """What :func:`run` would do of a slice (``run --dry-run``): its tasks stored, stale and
    to do, and the time they should take, from stored run times
    (:mod:`idto_study.dry_run`). Runs nothing, writes nothing and creates no store; the
    slice, the options and the ``plugins`` are taken as :func:`run` takes them."""
    from idto_study.dry_run import dry_run as plan_dry_run
    refs = use_plugins(plugins)  # before the study, whose presets may name its backends
    st = with_plugins(load(name), refs)
    kind = kind_of(st)
    sl = kind.slice(st, part)
    kind.check(st, name, sl, results)  # what run would refuse, the dry run refuses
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


def status(name: str, part: Slice = Slice(), *, results: str | Path | None = None,
           plugins: Plugins = None) -> StudyStatus:
    """What is stored, missing, stale and claimed of a study slice (read-only); ``plugins``
    as :func:`run`'s (a run's identity names its backend)."""
    refs = use_plugins(plugins)  # before the study, whose presets may name its backends
    st = with_plugins(load(name), refs)
    kind = kind_of(st)
    sl = kind.slice(st, part)
    path = store_path(st.name, results)
    store = open_store(path, readonly=True) if path.exists() else None
    return kind.status(st, store, path, sl, name, results)


def stored_study(name: str, results: str | Path | None) -> tuple[Study | MissionStudy, Path]:
    """The study (loaded once) and the path of its store, which must exist."""
    st = load(name)
    path = store_path(st.name, results)
    if not path.exists():
        what = "flights of" if kind_of(st).noun == "flight" else "results for study"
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
    st, path = stored_study(name, results)
    out = report_dir(st.name, out)
    info = kind_of(st).report(st, path, out, name, results, skip_damaged=skip_damaged,
                              force=force)
    return {**info, "out": out, "store": path}


def export(name: str, fmt: str = "csv", *, results: str | Path | None = None,
           out: str | Path | None = None, skip_damaged: bool = False,
           force: bool = False) -> dict[str, Any]:
    """One flat row per run, as CSV or Parquet: ``{n, out, store, damaged}``."""
    from idto_study.report.stores.export import export_runs
    st, path = stored_study(name, results)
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
