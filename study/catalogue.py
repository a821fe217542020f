"""What exists and what it is called: the lists of ``idto-study list`` and the names
a user types (studies, presets and baselines, missions, objectives, stored runs).

Every list is built from the same files the commands read, so a name it shows is a
name a command takes. An unknown name is a :class:`ConfigError` (exit 2, one line)
with the closest valid names (:func:`formulations.suggest.did_you_mean`). It reads
study files and stores, never the report (the layer rule in pyproject.toml).
"""
from __future__ import annotations

import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

from idto_study.data_files import packaged
from idto_study.formulations.objectives import get_objective, objective_names
from idto_study.formulations.problem import ConfigError
from idto_study.formulations.suggest import did_you_mean
from idto_study.mission_file import is_mission_study, load_mission_study
from idto_study.peers_file import is_peers_study, load_peers_study
from idto_study.preset_file import load_presets
from idto_study.problem_file import read_toml
from idto_study.runners.backends.base import get_backend
from idto_study.runners.backends.preset import Preset
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.flight.closed_loop import Mission
from idto_study.runners.flight.missions import BASELINES, MissionStudy, make_missions
from idto_study.runners.studies.peers import PeersStudy
from idto_study.runners.studies.run_names import RUN_NAME, RunNameError, resolve_run, run_name
from idto_study.runners.studies.sources import SourceGap, replanning_in, source_gaps, source_successes
from idto_study.runners.studies.study import Study, ablation_label
from idto_study.study_file import (
    load_study,
    local_studies,
    packaged_studies,
    resolve_study_path,
)

__all__ = ["BASELINE_TEXT", "LISTS", "find_mission", "listing", "load_any", "preset_lines",
           "check_sources", "resolve_key", "source_command", "source_refusal", "source_status",
           "study_lines", "success_of"]

#: What each flight baseline is (the glossary's words): ``fly --preset NAME`` flies one.
BASELINE_TEXT = {
    "omniscient": "every sphere known from take-off, no latency (the ceiling)",
    "oracle": "the spheres sensed so far, no latency (the sensing-limited oracle)",
    "no-replan": "the pre-flight plan only, tracked by the autopilot (the floor)",
}
#: The words ``list`` takes besides a study name (a study of one of these names is
#: listed by its path, e.g. ``list ./presets.toml``).
LISTS = ("studies", "presets", "backends", "objectives", "missions")
#: At most this many design points are listed by ``list STUDY``.
MAX_SHOWN = 12
#: The mission study ``list missions`` reads by default.
DEFAULT_MISSION_STUDY = "mission"


# ------------------------------------------------------------------ loading
def load_any(name: str | Path) -> Study | MissionStudy | PeersStudy:
    """A study by name or path, of any kind: a mission, a peers or an optimisation study."""
    path = resolve_study_path(name)
    if path.exists() and is_mission_study(path):
        return load_mission_study(path)
    if path.exists() and is_peers_study(path):
        return load_peers_study(path)
    return load_study(path)


def _kind(data: dict[str, Any]) -> str:
    return {"mission": "mission", "peers": "peers"}.get(data["study"].get("kind"), "study")


def _shape(data: dict[str, Any]) -> str:
    """A study file's size in words, from its raw tables (nothing is validated or built:
    ``list`` stays fast; ``list STUDY`` loads the study)."""
    st, kind = data["study"], _kind(data)
    if kind == "mission":
        return f"{_count(len(st.get('configurations', [])), 'configuration')} + baselines"
    if kind == "peers":
        rows = [r for r in data.get("rows", []) if isinstance(r, dict)]
        n = sum(len(r.get("sizes", [0])) * len(r.get("solvers", [])) for r in rows)
        return f"{_count(n, 'row')} (formulation x size x solver), {st.get('starts', '?')} starts"
    if isinstance(data.get("suite"), dict):  # experiments made from a scenarios file
        t = data["suite"]
        return (f"a scenario suite ({st.get('scenarios', '?')}): "
                f"{_count(len(t.get('configurations', [])), 'configuration')} + replan twins, "
                f"{st.get('starts', '?')} starts")
    exps = [e for e in data.get("experiments", []) if isinstance(e, dict)]
    confs = {c for e in exps for c in e.get("configurations", [])}
    return (f"{_count(len(exps), 'experiment')}, {_count(len(confs), 'configuration')}, "
            f"{st.get('starts', '?')} starts")


def _count(n: int, noun: str) -> str:
    return f"{n:,} {noun}{'s' if n != 1 else ''}"


# ------------------------------------------------------------------ the lists
def study_lines() -> list[str]:
    """One line per study a name reaches: the packaged ones, and the study files of the
    current folder (which win over a packaged study of the same name)."""
    local = set(local_studies())
    lines = []
    for name in sorted(set(packaged_studies()) | local):
        path = Path.cwd() / f"{name}.toml" if name in local else packaged(f"{name}.toml")
        data = read_toml(path)
        desc = str(data["study"].get("description", ""))
        where = f"  ({path})" if name in local else ""
        lines.append(f"{name:22s} {_kind(data):8s} {_shape(data)}"
                     + (f": {desc}" if desc else "") + where)
    return lines + ["", "idto-study list STUDY: its experiments, configurations and starts; "
                        "idto-study list presets | missions | backends | objectives"]


def preset_lines(study: str | None = None, verbose: bool = False) -> list[str]:
    """One line per preset a study sees (default: the packaged presets.toml), then the
    flight baselines (a mission study's, or every baseline with the default study)."""
    st = load_any(study) if study else None
    presets = load_presets() if st is None else st.presets
    lines = [_preset_line(name, p, verbose) for name, p in presets.items()]
    lines = [ln for group in lines for ln in group]
    if st is None:
        lines += _baseline_lines(tuple(BASELINES), "flown by a mission study's planner")
    elif isinstance(st, MissionStudy) and st.baselines:
        lines += _baseline_lines(st.baselines, f"planner {st.baseline_planner}")
    return lines


def _preset_line(name: str, p: Preset, verbose: bool) -> list[str]:
    """A preset's line (backend, budgets), with every resolved setting when verbose."""
    limits = ", ".join(f"{k} {v}" for k, v in (("max_evaluations", p.max_evaluations),
                                                  ("max_time", p.max_time)) if v is not None)
    limits += "" if p.returned == "best" else f", returned {p.returned}"
    limits += f", gradient {p.gradient}" if p.gradient else ""
    limits += f", padding {p.padding}" if p.padding else ""
    out = [f"{name:22s} backend {p.backend:14s} {limits}"]
    if verbose:
        out += [f"    {k:24s} = {v!r}{'' if k in p.settings else '  (default)'}"
                for k, v in get_backend(p.backend).settings(p.settings).items()]
    return out


def _baseline_lines(names: tuple[str, ...], planner: str) -> list[str]:
    """The flight baselines: flown by ``fly --preset NAME`` and by a mission study."""
    return [f"{name:22s} baseline (flight, {planner}): {BASELINE_TEXT.get(name, '')}".rstrip(": ")
            for name in names]


def objective_lines() -> list[str]:
    """One line per objective (``--objective``, a study's ``[model] objective``)."""
    return [f"{name:22s} {get_objective(name).description}" for name in objective_names()]


def mission_lines(study: str | None = None) -> list[str]:
    """The missions of a mission study, by index and name (what ``fly --mission`` takes)."""
    st = _mission_study(study or DEFAULT_MISSION_STUDY)
    missions = make_missions(st.problem, st.spec)
    n_base = st.spec.random + int(st.spec.hidden_mission)
    lines = [f"{st.name} ({st.path}): {len(missions)} missions ({n_base} drawn x "
             f"{st.spec.wind_seeds} winds); fly --mission NAME or INDEX; run --starts N flies "
             "the first N drawn, in all their winds"]
    return lines + [_mission_line(i, m) for i, m in enumerate(missions)]


def _mission_line(index: int, m: Mission) -> str:
    route = {"on": "on the route", "off": "off the route"}.get(m.threat, "")
    wind = sum(v * v for v in m.gusts.steady) ** 0.5
    return (f"{index:4d}  {m.name:18s} hidden sphere {route or 'none'}, steady wind "
            f"{wind:.2f} m/s, gusts {m.gusts.sigma:g} m/s")


def _mission_study(name: str) -> MissionStudy:
    st = load_any(name)
    if not isinstance(st, MissionStudy):
        raise ConfigError(f"{name}: not a mission study (kind = \"mission\") -- fix: use "
                          "'mission' or a copy of study/data/mission.toml")
    return st


def study_detail(name: str) -> list[str]:
    """A study's experiments (or missions, or rows), configurations and starts."""
    st = load_any(name)
    if isinstance(st, MissionStudy):
        return _mission_detail(st)
    if isinstance(st, PeersStudy):
        return _peers_detail(st)
    return _study_detail(st)


def _study_detail(st: Study) -> list[str]:
    model = st.problem_file.model
    lines = [f"{st.name} ({st.path}): {st.description}".rstrip(": "),
             f"objective {model.objective}, {st.starts} starts (LHS seed {st.lhs_seed}), "
             f"{st.n_points()} design point{'s' if st.n_points() != 1 else ''}, at most "
             f"{st.planned_tasks():,} runs" + (f"; held-out starts: {st.heldout}" if st.heldout else ""),
             "experiments (-e):"]
    for e in st.experiments:
        src = (f"; replans from the successful {e.starts_from[0]}/{e.starts_from[1]} designs"
               if e.starts_from else "")
        lines.append(f"  {e.name:6s} scenario {e.scenario}, {len(e.configurations)} "
                     f"configurations: {', '.join(e.configurations)}{src}")
    confs = list(dict.fromkeys(c for e in st.experiments for c in e.configurations))
    lines.append("configurations (-c):")
    lines += ["  " + ln for c in confs for ln in _preset_line(c, st.presets[c], False)]
    points = [ablation_label(p) for p in st.ablation_points()]
    if points != [""]:
        lines.append("design points (/POINT of a run's name: the index or the label, the "
                     "ablation_label column of export):")
        lines += [f"  {i:3d}  {p}" for i, p in enumerate(points[:MAX_SHOWN])]
        lines += [f"  ... and {len(points) - MAX_SHOWN} more"] if len(points) > MAX_SHOWN else []
    first = st.experiments[0]
    example = run_name(first.name, first.configurations[0], 0, "1" if points != [""] else "")
    lines.append(f"runs are named {RUN_NAME if points != [''] else RUN_NAME.removesuffix('[/POINT]')}"
                 f", e.g. {example} (trajectory --key)")
    return lines


def _mission_detail(st: MissionStudy) -> list[str]:
    n_base = st.spec.random + int(st.spec.hidden_mission)
    lines = [f"{st.name} ({st.path}): {st.description}".rstrip(": "),
             f"objective {st.problem.model.objective}, {n_base} missions x {st.spec.wind_seeds} "
             f"winds = {st.n_missions} (--starts N: the first N), {st.n_flights:,} flights "
             "(idto-study list missions)",
             f"configurations (-c): {', '.join(st.configurations)}"]
    if st.baselines:
        lines.append(f"baselines (-c): {', '.join(st.baselines)} (planner {st.baseline_planner})")
    if st.sweep_ranges:
        lines.append(f"sensing sweep: {', '.join(st.sweep_entries)} at "
                     f"{', '.join(f'{r:g}' for r in st.sweep_ranges)} m")
    return lines + [f"fly one: idto-study fly {st.name} --preset {st.entries[0]} --mission "
                    f"{make_missions(st.problem, st.spec)[0].name} (or --mission 0)"]


def _peers_detail(st: PeersStudy) -> list[str]:
    lines = [f"{st.name} ({st.path}): {st.description}".rstrip(": "),
             f"objective {st.objective}, experiments {', '.join(st.experiments)}, {st.starts} "
             f"starts (--starts N: the first N), {st.max_time:g} s per solve", "rows:"]
    return lines + [f"  {r.label}" for r in st.rows]


def listing(what: str | None = None, study: str | None = None,
            verbose: bool = False) -> list[str]:
    """The lines of ``idto-study list [WHAT] [--study S]``.

    Parameters
    ----------
    what : str, optional
        ``studies`` (the default), ``presets``, ``objectives``, ``missions`` or a study
        name or path (``backends`` is listed by the API, which holds the backends' table).
    study : str, optional
        With ``presets`` / ``missions``: the study whose presets or missions to list.
    verbose : bool
        With ``presets``: every resolved setting.

    Returns
    -------
    list of str
    """
    if what in (None, "studies"):
        return study_lines()
    if what == "presets":
        return preset_lines(study, verbose)
    if what == "objectives":
        return objective_lines()
    if what == "missions":
        return mission_lines(study)
    try:
        return study_detail(what)
    except ConfigError as exc:
        if not str(exc).startswith(f"study {what!r}"):
            raise  # a study that exists but does not load: its own message
        names = sorted(set(packaged_studies()) | set(local_studies()))
        raise ConfigError(f"{what!r}{did_you_mean(what, [*LISTS, *names])}: not a list nor a "
                          f"study -- fix: give one of {list(LISTS)} or a study name "
                          "('idto-study list' shows them)") from None


# ------------------------------------------------------------------ names a command takes
def find_mission(st: MissionStudy, text: str) -> tuple[int, Mission]:
    """A mission of a mission study by index (``5``) or name (``random-001/w2``)."""
    missions = make_missions(st.problem, st.spec)
    names = [m.name for m in missions]
    if text.strip().isdigit() and int(text) < len(missions):
        return int(text), missions[int(text)]
    if text in names:
        return names.index(text), missions[names.index(text)]
    raise ConfigError(f"--mission {text!r}: not a mission of {st.path}"
                      f"{did_you_mean(text, names)} -- fix: give an index 0.."
                      f"{len(missions) - 1} or a name such as {names[0]} (idto-study list "
                      "missions)")


def resolve_key(store: ResultStore, text: str, st: Study | None = None) -> str:
    """The stored key a run name (``exp3/paper-ip/17``) or a key names; with the study, a
    design point may be given by its index (``exp1/paper-ip/3/1``)."""
    def point(key: str) -> str:
        return str(store.get(key, with_meta=True).get("ablation_label") or "")

    def label(conf: str, index: int) -> str | None:
        points = st.ablation_points()
        if index >= len(points) or conf not in st.presets:
            return None
        return ablation_label(st.effective(conf, points[index]))
    try:
        return resolve_run(text, store.keys(), point, label if isinstance(st, Study) else None)
    except RunNameError as exc:
        raise ConfigError(f"--key {exc} (store {store.path})") from None


def source_command(name: str, gap: SourceGap, starts: int | None,
                   results: str | Path | None) -> str:
    """The command that makes a gap's source runs (the slice's starts and results root)."""
    cmd = ["idto-study", "run", name, "-e", gap.source_experiment, "-c", gap.source_configuration]
    cmd += ["--starts", str(starts)] if starts is not None else []
    cmd += ["--results", str(results)] if results else []
    return shlex.join(cmd)


def source_refusal(name: str, gaps: list[SourceGap], starts: int | None,
                   results: str | Path | None, store: Path) -> str:
    """The one line that refuses a slice whose replanning experiments lack source runs:
    which runs, how many, and the command that makes them."""
    return "; ".join(
        f"{g.experiment} replans from the successful {g.source} designs, and {g.missing} of the "
        f"{g.needed} {g.source} runs it needs are not in {store} -- fix: make them first with "
        f"'{source_command(name, g, starts, results)}', then run this again" for g in gaps)


def check_sources(st: Study, name: str, sl: dict[str, Any], results: str | Path | None,
                  path: Path, say: Callable[[str], None]) -> None:
    """Refuse (:class:`ConfigError`) a slice whose replanning experiments have neither
    stored nor planned source runs: they would plan nothing, silently. The source runs
    are not made here: they are another experiment's, and can take hours; the refusal
    names them and the command that makes them (docs/batch.md). A source stored whole
    without a success is said through ``say``: a replan of nothing is a result."""
    if not replanning_in(st, sl.get("experiments"), sl.get("configurations")):
        return  # nothing replans: the store is not even opened (its own errors are run's)
    stored = _keys(path)
    gaps = source_gaps(st, stored, **sl)
    if gaps:
        raise ConfigError(source_refusal(name, gaps, sl.get("starts"), results, path))
    if not stored:
        return
    with ResultStore(path, readonly=True) as store:
        counts = source_successes(st, stored, success_of(store), **sl)
    for exp_name, (ok, n) in counts.items():
        src = "/".join(st.experiment(exp_name).starts_from)
        say(f"{exp_name}: replans from the {ok} successful of the {n} stored {src} runs"
            + ("; nothing to replan" if not ok else ""))


def source_status(st: Study, name: str, stored: set[str], sl: dict[str, Any],
                  results: str | Path | None, lines: list[str]) -> list[str]:
    """``status``'s lines with each replanning experiment that waits for source runs
    saying which, how many and the command that makes them (in place of the runner's
    bare "waits for its source runs", else added at the end)."""
    out = list(lines)
    for g in source_gaps(st, stored, **sl):
        bare = f"  {g.experiment:5s} waits for its source runs"
        line = (f"{bare}: {g.missing} of the {g.needed} {g.source} runs it replans from are "
                f"not stored -- make them: {source_command(name, g, sl.get('starts'), results)}")
        if bare in out:
            out[out.index(bare)] = line
        else:
            out.append(line)
    return out


def _keys(path: Path) -> set[str]:
    """The keys of a store that may not exist yet (read-only: nothing is created)."""
    if not path.exists():
        return set()
    with ResultStore(path, readonly=True) as store:
        return store.keys()


def success_of(store: ResultStore) -> Callable[[str], bool]:
    """``key -> whether that stored run succeeded`` (for the source-run note)."""
    return lambda key: bool(store.get(key).get("success"))
