"""Reading a mission study file (``study/mission.toml``) into a :class:`runners.missions.MissionStudy`.

A mission study is a study file whose ``[study]`` table says ``kind = "mission"``. Its
tables: ``[study]`` (name, problem, presets, configurations, description, flight_limit),
``[model]`` (model options, e.g. the objective), ``[presets.*]``, ``[flight]`` (the
closed loop, :class:`runners.flight.FlightSettings`), ``[missions]`` and
``[disturbance]`` (how the missions are drawn, :class:`runners.missions.MissionSpec`).
Every table is checked before anything runs; an error names the file, the field and the
fix.
"""
from __future__ import annotations

import hashlib
from dataclasses import fields
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

from formulations.fields import NONNEGATIVE, POSITIVE, ConfigError, Field, integer, parse_table, vector
from formulations.problem import check_model, scenario_name
from runners.backend import get_backend
from runners.flight import FlightSettings
from runners.missions import MissionSpec, MissionStudy
from study.config import load_problem, read_toml
from study.presets import load_presets, parse_presets

_TABLES = {"study", "model", "presets", "flight", "missions", "disturbance"}
_STUDY_KEYS = {"name", "kind", "problem", "presets", "configurations", "description", "flight_limit"}

FLIGHT: dict[str, Field] = {
    "period": POSITIVE, "sensing_range": NONNEGATIVE, "goal_radius": POSITIVE,
    "min_horizon": Field(ok=lambda v: v >= 1.0, rule="must be >= 1 (the lower bound of t_f)",
                         fix="use at least 1 s"),
    "sample_dt": Field(ok=lambda v: 0 < v <= 0.1, rule="must be in (0, 0.1]",
                       fix="use a resolution of 0.1 s or finer"),
    "solve_cap": Field(ok=lambda v: v > 1.0, rule="must be > 1 (a cap of one period or less "
                       "would change which replans are on time)", fix="use 1.5"),
    "accuracy": Field(ok=lambda v: 0 < v <= 1e-4, rule="must be in (0, 1e-4]", fix="use 1e-8"),
    "max_flight_time": POSITIVE,
}
MISSIONS: dict[str, Field] = {
    "scenario": Field(lambda v, w, f: v if isinstance(v, str) else _not_str(w, f, v)),
    "hidden_mission": Field(lambda v, w, f: v if isinstance(v, bool) else _not_bool(w, f, v)),
    "random": Field(integer, lambda v: 0 <= v <= 10_000, "must be in 0..10000", "use 100"),
    "seed": Field(integer, lambda v: 0 <= v < 2**63, "must be in 0..2**63-1", "use a seed such as 2026"),
    "offset": NONNEGATIVE, "hidden_offset": NONNEGATIVE,
    "along": Field(vector(2), lambda v: 0 < v[0] <= v[1] < 1, "must be [low, high] inside (0, 1)",
                   "give fractions of the way from start to goal, e.g. [0.35, 0.75]"),
    "radius": Field(vector(2), lambda v: 0 < v[0] <= v[1], "must be [low, high] with 0 < low <= high",
                    "give radii in metres, e.g. [8.0, 12.0]"),
}
DISTURBANCE: dict[str, Field] = {
    "gust_sigma": NONNEGATIVE, "gust_length": POSITIVE, "steady_max": NONNEGATIVE,
    "mass_factor": Field(ok=lambda v: 0.5 <= v <= 2.0, rule="must be in [0.5, 2]", fix="use 1.0 for none"),
    "drag_factor": Field(ok=lambda v: 0.5 <= v <= 2.0, rule="must be in [0.5, 2]", fix="use 1.0 for none"),
}


def _not_str(where: str, field: str, v: Any):
    raise ConfigError(f"{where}: {field}: must be a string, got {v!r} -- fix: quote it")


def _not_bool(where: str, field: str, v: Any):
    raise ConfigError(f"{where}: {field}: must be true or false, got {v!r} -- fix: write true or false")


def is_mission_study(path: Path) -> bool:
    """Whether a study file is a mission study (``kind = "mission"`` in ``[study]``)."""
    st = read_toml(path).get("study")
    return isinstance(st, dict) and st.get("kind") == "mission"


def load_mission_study(path: Path) -> MissionStudy:
    """Load and validate a mission study file."""
    from study.definition import _NAME, _data_file  # one home for names and paths
    data = read_toml(path)
    where = str(path)
    bad = sorted(set(data) - _TABLES)
    if bad:
        raise ConfigError(f"{where}: unknown table(s) {bad}; valid: {sorted(_TABLES)}")
    st = data.get("study", {})
    bad = sorted(set(st) - _STUDY_KEYS)
    if bad:
        raise ConfigError(f"{where}: study: unknown key(s) {bad}; valid: {sorted(_STUDY_KEYS)}")
    name = st.get("name")
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name:
        raise ConfigError(f"{where}: study.name: {name!r} is not a folder name -- fix: use "
                          "letters, digits, '.', '_' and '-'")
    base = path.parent
    problem_file = load_problem(_data_file(base, st.get("problem", "problem.toml")))
    model = problem_file.model
    if data.get("model"):
        model = check_model(dc_replace(model, **_known(data["model"], model, where, "model")), where)
    spec = MissionSpec(**_parse(MissionSpec, data.get("missions", {}), MISSIONS, where, "missions"),
                       **_parse(MissionSpec, data.get("disturbance", {}), DISTURBANCE, where,
                                "disturbance"))
    scen = scenario_name(spec.scenario)
    if scen not in problem_file.scenarios:
        raise ConfigError(f"{where}: missions.scenario: {spec.scenario!r} is not in "
                          f"{problem_file.path} -- fix: use one of {sorted(problem_file.scenarios)}")
    if len(problem_file.scenarios[scen].spheres) < 3 and (spec.hidden_mission or spec.random):
        raise ConfigError(f"{where}: missions.scenario: {scen} has fewer than 3 spheres -- fix: "
                          "use exp3 (two known spheres and a third to hide)")
    flight = FlightSettings(**_parse(FlightSettings, data.get("flight", {}), FLIGHT, where, "flight"))
    preset_files = st.get("presets", "presets.toml")
    presets = {}
    for f in [preset_files] if isinstance(preset_files, str) else list(preset_files):
        presets.update(load_presets(_data_file(base, f)))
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
    limit = st.get("flight_limit", 1800.0)
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or limit <= 0:
        raise ConfigError(f"{where}: study.flight_limit: must be a positive number of seconds")
    problem = problem_file.problem(scen)
    problem = dc_replace(problem, model=model)
    return MissionStudy(name, path, problem, {c: presets[c] for c in confs}, tuple(confs), flight,
                        spec, st.get("description", ""), float(limit),
                        hashlib.sha256(path.read_bytes()).hexdigest()[:16])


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
