"""Reading a mission study file (``study/mission.toml``) into a :class:`runners.flight.missions.MissionStudy`.

A mission study is a study file whose ``[study]`` table says ``kind = "mission"``. Its
tables: ``[study]`` (name, problem, presets, configurations, description, flight_limit),
``[model]`` (model options, e.g. the objective), ``[presets.*]``, ``[flight]`` (the
closed loop, :class:`runners.flight.closed_loop.FlightSettings`), ``[missions]`` and
``[disturbance]`` (how the missions are drawn, :class:`runners.flight.missions.MissionSpec`).
Every table is checked before anything runs; an error names the file, the field and the
fix.
"""
from __future__ import annotations

import hashlib
from dataclasses import fields
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

from formulations.fields import ConfigError, Field, parse_table
from formulations.problem import check_model, scenario_name
from runners.backends.base import get_backend
from runners.flight.closed_loop import FLIGHT_FIELDS, FlightSettings
from runners.flight.missions import (
    DISTURBANCE_FIELDS,
    FLIGHT_LIMIT,
    MISSION_FIELDS,
    MissionSpec,
    MissionStudy,
)
from runners.studies.study import STUDY_FIELDS
from study.preset_file import parse_presets, study_presets
from study.problem_file import data_file, load_problem, read_toml
from study.study_file import import_plugins

_TABLES = {"study", "model", "presets", "flight", "missions", "disturbance"}
_STUDY_KEYS = {"name", "kind", "problem", "presets", "configurations", "description", "flight_limit",
               "plugins"}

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
    plugins = import_plugins(st.get("plugins", []), where)
    problem_file = load_problem(data_file(base, head["problem"]))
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
            raise ConfigError(f"{where}: study.configurations: unknown preset {c!r} -- fix: use "
                              f"one of {sorted(presets)}")
    if len(set(confs)) != len(confs):
        raise ConfigError(f"{where}: study.configurations: a configuration is listed twice -- fix: "
                          "list each once")
    for c in confs:  # settings resolved against the backend's declared parameters, now
        try:
            get_backend(presets[c].backend).settings(presets[c].settings)
        except (KeyError, ValueError) as exc:
            raise ConfigError(f"{where}: presets.{c}: {exc} -- fix: correct the preset") from None
    limit = parse_table({"flight_limit": st.get("flight_limit", 1800.0)},
                        {"flight_limit": FLIGHT_LIMIT}, where, "study")["flight_limit"]
    problem = problem_file.problem(scen)
    problem = dc_replace(problem, model=model)
    return MissionStudy(name, path, problem, {c: presets[c] for c in confs}, tuple(confs), flight,
                        spec, head["description"], float(limit),
                        hashlib.sha256(path.read_bytes()).hexdigest()[:16], plugins)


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
