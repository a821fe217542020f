"""Reading a mission study file (``study/data/mission.toml``) into a
:class:`runners.flight.missions.MissionStudy`.

A mission study is a study file whose ``[study]`` table says ``kind = "mission"``. Its
tables: ``[study]`` (name, problem, presets, configurations, description, flight_limit),
``[model]`` (model options, e.g. the objective), ``[presets.*]``, ``[flight]`` (the
closed loop, :class:`runners.flight.closed_loop.FlightSettings`), ``[missions]`` and
``[disturbance]`` (how the missions are drawn, :class:`runners.flight.missions.MissionSpec`),
``[baselines]`` (``include``: any of :data:`runners.flight.missions.BASELINES`, flown with
the preset ``planner``), ``[sweep]`` (``sensing_range``: ranges [m]; ``entries``: what flies
at each) and ``study.latency_model``: a TOML file of per-configuration latency quantiles
(``[NAME] quantiles = [...]`` [s], at evenly spaced probabilities from 0 to 1), needed
when ``flight.latency = "model"``.
Every table is checked before anything runs; an error names the file, the field and the
fix.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import fields
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

from idto_study.formulations.fields import ConfigError, Field, parse_table
from idto_study.formulations.problem import check_model, scenario_name
from idto_study.formulations.suggest import did_you_mean
from idto_study.preset_file import parse_presets, study_presets
from idto_study.problem_file import data_file, load_problem, read_toml, study_problem
from idto_study.runners.backends.base import get_backend
from idto_study.runners.flight.closed_loop import FLIGHT_FIELDS, FlightSettings
from idto_study.runners.flight.missions import (
    BASELINES,
    DISTURBANCE_FIELDS,
    FLIGHT_LIMIT,
    MISSION_FIELDS,
    MissionSpec,
    MissionStudy,
)
from idto_study.runners.studies.names import check_task_count
from idto_study.runners.studies.study import STUDY_FIELDS
from idto_study.study_file import import_plugins

_TABLES = {"study", "model", "presets", "flight", "missions", "disturbance", "baselines", "sweep"}
_STUDY_KEYS = {"name", "kind", "problem", "presets", "configurations", "description", "flight_limit",
               "plugins", "latency_model"}

def is_mission_study(path: Path) -> bool:
    """Whether a study file is a mission study (``kind = "mission"`` in ``[study]``)."""
    st = read_toml(path).get("study")
    return isinstance(st, dict) and st.get("kind") == "mission"


def load_mission_study(path: Path) -> MissionStudy:
    """Load and validate a mission study file."""
    data = read_toml(path)
    where = str(path)
    bad = sorted(set(data) - _TABLES)
    if bad:
        raise ConfigError(f"{where}: unknown table(s) {bad}; valid: {sorted(_TABLES)}")
    st = data.get("study", {})
    bad = sorted(set(st) - _STUDY_KEYS)
    if bad:
        raise ConfigError(f"{where}: study: unknown key(s) {bad}; valid: {sorted(_STUDY_KEYS)}")
    given = {k: st[k] for k in ("name", "problem", "description") if k in st}
    head = parse_table(given, {k: STUDY_FIELDS[k] for k in ("name", "problem", "description")},
                    where, "study", defaults=dict(problem="problem.toml", description=""))
    name = head["name"]
    base = path.parent
    plugins = import_plugins(st.get("plugins", []), where, base)
    problem_file = load_problem(study_problem(base, head["problem"] if "problem" in st else None, where))
    model = problem_file.model
    if data.get("model"):
        model = check_model(dc_replace(model, **_known(data["model"], model, where, "model")), where)
    spec = MissionSpec(**_parse(MissionSpec, data.get("missions", {}), MISSION_FIELDS, where,
                                "missions"),
                       **_parse(MissionSpec, data.get("disturbance", {}), DISTURBANCE_FIELDS,
                                where, "disturbance"))
    scen = scenario_name(spec.scenario)
    if scen not in problem_file.scenarios:
        raise ConfigError(f"{where}: missions.scenario: {spec.scenario!r} is not in "
                          f"{problem_file.path} -- fix: use one of {sorted(problem_file.scenarios)}")
    if len(problem_file.scenarios[scen].spheres) < 3 and (spec.hidden_mission or spec.random):
        raise ConfigError(f"{where}: missions.scenario: {scen} has fewer than 3 spheres -- fix: "
                          "use exp3 (two known spheres and a third to hide)")
    flight = FlightSettings(**_parse(FlightSettings, data.get("flight", {}), FLIGHT_FIELDS, where,
                                     "flight")).check(where)
    presets = study_presets(st.get("presets", "presets.toml"), base, where)
    presets.update(parse_presets(data.get("presets", {}), where))
    confs = st.get("configurations")
    if not isinstance(confs, list) or not confs or not all(isinstance(c, str) for c in confs):
        raise ConfigError(f"{where}: study.configurations: give a non-empty list of preset "
                          f"names -- fix: e.g. [\"realtime\", \"paper-hybrid\"]")
    for c in confs:
        if c not in presets:
            raise ConfigError(f"{where}: study.configurations: unknown preset {c!r}"
                              f"{did_you_mean(c, presets)} -- fix: use "
                              f"one of {sorted(presets)}")
    if len(set(confs)) != len(confs):
        raise ConfigError(f"{where}: study.configurations: a configuration is listed twice -- fix: "
                          "list each once")
    for c in confs:  # settings resolved against the backend's declared parameters, now
        try:
            get_backend(presets[c].backend).settings(presets[c].settings)
        except (KeyError, ValueError) as exc:
            raise ConfigError(f"{where}: presets.{c}: {exc} -- fix: correct the preset") from None
    baselines, planner = _baselines(data.get("baselines", {}), presets, where)
    entries = tuple(confs) + baselines
    ranges, swept = _sweep(data.get("sweep", {}), entries, where)
    latency = _latency_model(st.get("latency_model"), base, where)
    if flight.latency == "model":
        missing = [c for c in confs if c not in latency]
        if missing:
            raise ConfigError(f"{where}: flight.latency: \"model\" needs the latency quantiles of "
                              f"{missing[0]!r} (study.latency_model) -- fix: add [{missing[0]}] "
                              "to the latency model file, or use latency = \"measured\"")
    limit = parse_table({"flight_limit": st.get("flight_limit", 1800.0)},
                        {"flight_limit": FLIGHT_LIMIT}, where, "study")["flight_limit"]
    problem = problem_file.problem(scen)
    problem = dc_replace(problem, model=model)
    used = {c: presets[c] for c in confs + ([planner] if planner else [])}
    study = MissionStudy(name, path, problem, used, tuple(confs), flight, spec,
                         head["description"], float(limit),
                         hashlib.sha256(path.read_bytes()).hexdigest()[:16], plugins,
                         baselines, planner, ranges, swept, latency)
    # Counted before any mission is drawn: status and run list every flight.
    runs = len(entries) + len(swept) * len(ranges)
    check_task_count(
        study.n_flights, f"{study.n_missions:,} missions (missions.random + "
        f"missions.hidden_mission, each in missions.wind_seeds winds) x {runs:,} flights each "
        "(study.configurations + baselines.include + sweep.entries x sweep.sensing_range)",
        where, "missions",
        "lower missions.random or missions.wind_seeds, fly fewer entries or sweep ranges, or "
        "split the study into several files")
    return study


def _baselines(raw: Any, presets: dict, where: str) -> tuple[tuple[str, ...], str]:
    if not raw:
        return (), ""
    _known_keys(raw, {"include", "planner"}, where, "baselines")
    inc = raw.get("include", list(BASELINES))
    if not isinstance(inc, list) or not all(b in BASELINES for b in inc) or len(set(inc)) != len(inc):
        raise ConfigError(f"{where}: baselines.include: must list distinct baselines of "
                          f"{list(BASELINES)} -- fix: e.g. [\"omniscient\", \"oracle\", \"no-replan\"]")
    planner = raw.get("planner", "realtime")
    if planner not in presets:
        raise ConfigError(f"{where}: baselines.planner: unknown preset {planner!r} -- fix: use "
                          f"one of {sorted(presets)}")
    return tuple(inc), planner


def _sweep(raw: Any, entries: tuple[str, ...], where: str) -> tuple[tuple[float, ...], tuple[str, ...]]:
    if not raw:
        return (), ()
    _known_keys(raw, {"sensing_range", "entries"}, where, "sweep")
    ranges = raw.get("sensing_range", [])
    if (not isinstance(ranges, list) or not ranges or not all(
            isinstance(r, (int, float)) and not isinstance(r, bool) and 0 <= r <= 10_000 for r in ranges)):
        raise ConfigError(f"{where}: sweep.sensing_range: must be a list of ranges in [0, 10000] m "
                          "-- fix: e.g. [40.0, 100.0, 150.0, 200.0]")
    swept = raw.get("entries", [])
    if not isinstance(swept, list) or not all(e in entries for e in swept):
        raise ConfigError(f"{where}: sweep.entries: must list configurations or baselines of the "
                          f"study -- fix: use some of {list(entries)}")
    return tuple(float(r) for r in ranges), tuple(swept)


def _latency_model(name: Any, base: Path, where: str) -> dict[str, tuple[float, ...]]:
    if name is None:
        return {}
    path = data_file(base, str(name))
    data = read_toml(path)
    out = {}
    for conf, table in data.items():
        q = table.get("quantiles") if isinstance(table, dict) else None
        if (not isinstance(q, list) or len(q) < 2 or not all(
                isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 3600 for v in q)
                or any(b < a for a, b in zip(q, q[1:]))):
            raise ConfigError(f"{path}: {conf}.quantiles: must be a non-decreasing list of at least "
                              "2 latencies in [0, 3600] s -- fix: re-measure it with "
                              "benchmarks/latency_model.py")
        out[conf] = tuple(float(v) for v in q)
    return out


def _known_keys(raw: Any, keys: set[str], where: str, table: str) -> None:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: {table}: must be a table -- fix: write [{table}] with keys")
    bad = sorted(set(raw) - keys)
    if bad:
        raise ConfigError(f"{where}: {table}.{bad[0]}: unknown key -- fix: use one of {sorted(keys)}")


def _known(raw: Any, obj: Any, where: str, table: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: {table}: must be a table -- fix: write [{table}] with keys")
    names = {f.name for f in fields(obj)}
    bad = sorted(set(raw) - names)
    if bad:
        raise ConfigError(f"{where}: {table}.{bad[0]}: unknown key -- fix: use one of {sorted(names)}")
    return raw


def _parse(cls, raw: Any, spec: dict[str, Field], where: str, table: str) -> dict[str, Any]:
    """The keys of ``table`` that are given, checked (the others keep their defaults)."""
    _known(raw, cls(), where, table)
    bad = sorted(set(raw) - set(spec))
    if bad:
        raise ConfigError(f"{where}: {table}.{bad[0]}: unknown key -- fix: use one of {sorted(spec)}")
    return {k: tuple(v) if isinstance(v, list) else v
            for k, v in parse_table(raw, {k: spec[k] for k in raw}, where, table).items()}
