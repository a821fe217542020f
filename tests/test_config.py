"""Tests of the problem file loader (study.problem_file) and its validation (study.validation)."""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from idto_study import validation
from idto_study.formulations.problem import (
    MODEL,
    Aircraft,
    BoundaryState,
    Bounds,
    ConfigError,
    Limits,
    ModelOptions,
    Problem,
    ProblemFile,
    Scenario,
    Sphere,
)
from idto_study.problem_file import DEFAULT_PROBLEM_FILE, load_problem

DELETE = object()  # sentinel: remove the key instead of setting it


# ------------------------------------------------------------------ tiny TOML writer
def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def dumps(data: dict, prefix: tuple[str, ...] = ()) -> str:
    """Serialise nested dicts: scalars/arrays/inline tables first, then sub-tables."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            name = prefix + (k,)
            lines += ["", "[" + ".".join(_key(p) for p in name) + "]", dumps(v, name)]
    return "\n".join(lines)


def default_data() -> dict:
    return tomllib.loads(DEFAULT_PROBLEM_FILE.read_text())


def mutate(data: dict, keys: tuple, value: Any) -> dict:
    data = copy.deepcopy(data)
    target = data
    for k in keys[:-1]:
        target = target[k]
    if value is DELETE:
        del target[keys[-1]]
    else:
        target[keys[-1]] = value
    return data


def write(tmp_path: Path, data: dict, name: str = "bad_problem.toml") -> Path:
    path = tmp_path / name
    path.write_text(dumps(data) + "\n")
    return path


def load_modified(tmp_path: Path, keys: tuple, value: Any) -> ProblemFile:
    return load_problem(write(tmp_path, mutate(default_data(), keys, value)))


# ------------------------------------------------------------------- positive tests
def test_serializer_round_trips_default_file():
    data = default_data()
    assert tomllib.loads(dumps(data)) == data


def test_packaged_file_has_paper_values():
    pf = load_problem()
    assert pf.path == DEFAULT_PROBLEM_FILE
    assert pf.aircraft == Aircraft(mass=45.0, wing_area=2.7, rho=1.225, eta=0.7, sfc=1.1111e-7,
                                   v_stall=11.547, g=9.8, cd1=0.1754, cd2=-0.0168, cd3=0.0258)
    assert pf.limits == Limits(z_min=-1000.0, z_max=0.0, thrust_min=0.0, thrust_max=400.0,
                               speed_max=70.0, load_min=-1.0, load_max=2.5,
                               pitch_sin_max=0.8601, sphere_margin=1.0)
    assert pf.bounds == Bounds(lower=(-10.0,) * 6 + (1.0,), upper=(10.0,) * 6 + (60.0,))
    assert pf.model == ModelOptions(n_nodes=400, objective="paper", aggregation="max",
                                    ks_rho=50.0, gradient="exact", feasibility_tol=1e-3)
    assert pf.boundary == BoundaryState(speed=27.6026, gamma_deg=35.2656, psi_deg=45.0,
                                        phi_deg=0.0)
    assert list(pf.scenarios) == ["exp1", "exp2", "exp3"]
    assert [len(s.spheres) for s in pf.scenarios.values()] == [1, 2, 3]
    s1, s2, s3 = (Sphere((50.5, 50.5, -50.5), 10.0), Sphere((150.5, 150.5, -150.5), 10.0),
                  Sphere((110.0, 90.0, -100.0), 10.0))
    assert pf.scenarios["exp1"] == Scenario("exp1", (1.0, 1.0, -1.0), (100.0, 100.0, -100.0),
                                            (s1,))
    assert pf.scenarios["exp2"] == Scenario("exp2", (1.0, 1.0, -1.0), (200.0, 200.0, -200.0),
                                            (s1, s2))
    assert pf.scenarios["exp3"] == Scenario("exp3", (1.0, 1.0, -1.0), (200.0, 200.0, -200.0),
                                            (s1, s2, s3))
    assert isinstance(pf.model.n_nodes, int) and isinstance(pf.aircraft.mass, float)


def test_problem_by_number_and_name():
    pf = load_problem()
    assert pf.problem(3) == pf.problem("exp3") == pf.problem("3")
    p = pf.problem(3)
    assert isinstance(p, Problem) and p.scenario.name == "exp3" and p.aircraft == pf.aircraft
    with pytest.raises(ConfigError, match="unknown experiment"):
        pf.problem(9)


def test_with_model():
    p = load_problem().problem("exp1")
    fuel = p.with_model(objective="fuel", n_nodes=np.int64(50))
    assert fuel.model.objective == "fuel" and p.model.objective == "paper"
    assert fuel.model.n_nodes == 50 and type(fuel.model.n_nodes) is int
    assert fuel.scenario == p.scenario
    with pytest.raises(ConfigError, match=r"model\.objective.*bogus.*paper"):
        p.with_model(objective="bogus")
    with pytest.raises(ConfigError, match=r"model\.bogus.*unknown.*valid"):
        p.with_model(bogus=1)
    with pytest.raises(ConfigError, match=r"model\.n_nodes.*integer"):
        p.with_model(n_nodes=100.0)


def test_specs_cover_dataclass_fields():
    for spec, cls in [(validation.AIRCRAFT, Aircraft), (validation.LIMITS, Limits),
                      (validation.BOUNDS, Bounds), (MODEL, ModelOptions),
                      (validation.BOUNDARY, BoundaryState), (validation.SPHERE, Sphere)]:
        assert set(spec) == {f.name for f in dataclasses.fields(cls)}, cls.__name__
    # start_velocity is a replanning problem's (formulations.replan), not a problem file's
    assert set(validation.SCENARIO) | {"name", "start_velocity"} == {
        f.name for f in dataclasses.fields(Scenario)}


@pytest.mark.parametrize("keys, value, check", [
    (("aircraft", "mass"), 45, lambda pf: type(pf.aircraft.mass) is float),  # int for float
    (("aircraft", "eta"), 1.0, lambda pf: pf.aircraft.eta == 1.0),            # eta = 1 ok
    (("limits", "sphere_margin"), 0.0, lambda pf: pf.limits.sphere_margin == 0.0),
    (("scenarios", "exp1", "spheres"), [], lambda pf: pf.problem(1).scenario.spheres == ()),
], ids=["int-as-float", "eta-one", "margin-zero", "no-spheres"])
def test_accepted_variants(tmp_path, keys, value, check):
    assert check(load_modified(tmp_path, keys, value))


# ------------------------------------------------------------------- rejection cases
SC1, SC2, SC3 = ("scenarios", "exp1"), ("scenarios", "exp2"), ("scenarios", "exp3")
REJECT = [
    # id, keys to mutate, new value (DELETE removes), dotted field in message, reason word
    ("missing-table", ("limits",), DELETE, "limits", "missing"),
    ("missing-field", ("aircraft", "mass"), DELETE, "aircraft.mass", "missing"),
    ("missing-model-field", ("model", "gradient"), DELETE, "model.gradient", "missing"),
    ("missing-scenario-field", SC1 + ("end",), DELETE, "scenarios.exp1.end", "missing"),
    ("missing-spheres", SC1 + ("spheres",), DELETE, "scenarios.exp1.spheres", "missing"),
    ("missing-sphere-radius", SC2 + ("spheres", 0, "radius"), DELETE,
     "scenarios.exp2.spheres[0].radius", "missing"),
    ("unknown-table", ("solver",), {"x": 1}, "solver", "unknown"),
    ("unknown-key", ("aircraft", "masss"), 45.0, "aircraft.masss", "valid keys"),
    ("unknown-scenario-key", SC2 + ("via",), [0.0, 0.0, 0.0], "scenarios.exp2.via", "unknown"),
    ("unknown-sphere-key", SC2 + ("spheres", 1, "colour"), "red",
     "scenarios.exp2.spheres[1].colour", "unknown"),
    ("table-not-table", ("aircraft",), 3, "aircraft", "table"),
    ("string-for-number", ("aircraft", "mass"), "45", "aircraft.mass", "number"),
    ("bool-for-number", ("aircraft", "mass"), True, "aircraft.mass", "number"),
    ("bool-in-vector", SC1 + ("start", 1), False, "scenarios.exp1.start[1]", "number"),
    ("n_nodes-float", ("model", "n_nodes"), 400.0, "model.n_nodes", "integer"),
    ("n_nodes-bool", ("model", "n_nodes"), True, "model.n_nodes", "integer"),
    ("n_nodes-small", ("model", "n_nodes"), 7, "model.n_nodes", "8..20000"),
    ("n_nodes-large", ("model", "n_nodes"), 100_000_000, "model.n_nodes", "8..20000"),
    ("nan", ("aircraft", "rho"), math.nan, "aircraft.rho", "finite"),
    ("inf", ("limits", "speed_max"), math.inf, "limits.speed_max", "finite"),
    ("inf-in-bounds", ("bounds", "upper", 6), math.inf, "bounds.upper[6]", "finite"),
    ("nan-radius", SC3 + ("spheres", 2, "radius"), math.nan,
     "scenarios.exp3.spheres[2].radius", "finite"),
    ("mass-zero", ("aircraft", "mass"), 0.0, "aircraft.mass", "> 0"),
    ("wing_area-negative", ("aircraft", "wing_area"), -2.7, "aircraft.wing_area", "> 0"),
    ("rho-zero", ("aircraft", "rho"), 0, "aircraft.rho", "> 0"),
    ("sfc-negative", ("aircraft", "sfc"), -1e-7, "aircraft.sfc", "> 0"),
    ("g-zero", ("aircraft", "g"), 0.0, "aircraft.g", "> 0"),
    ("v_stall-negative", ("aircraft", "v_stall"), -11.5, "aircraft.v_stall", "> 0"),
    ("radius-zero", SC2 + ("spheres", 1, "radius"), 0.0,
     "scenarios.exp2.spheres[1].radius", "> 0"),
    ("eta-zero", ("aircraft", "eta"), 0.0, "aircraft.eta", "(0, 1]"),
    ("eta-above-one", ("aircraft", "eta"), 1.5, "aircraft.eta", "(0, 1]"),
    ("lower-length", ("bounds", "lower"), [-10.0] * 6, "bounds.lower", "length 7"),
    ("upper-length", ("bounds", "upper"), [10.0] * 8, "bounds.upper", "length 7"),
    ("bounds-not-list", ("bounds", "upper"), 10.0, "bounds.upper", "list"),
    ("bounds-equal", ("bounds", "lower", 0), 10.0, "bounds.lower[0]", "a_x0 bounds inverted"),
    ("t_f-inverted", ("bounds", "lower", 6), 70.0, "bounds.lower[6]", "t_f bounds inverted"),
    ("t_f-lower-zero", ("bounds", "lower", 6), 0.0, "bounds.lower[6]", "t_f lower bound"),
    ("z-inverted", ("limits", "z_min"), 0.0, "limits.z_min", "must be < z_max"),
    ("thrust-inverted", ("limits", "thrust_min"), 500.0, "limits.thrust_min",
     "must be < thrust_max"),
    ("load-inverted", ("limits", "load_min"), 3.0, "limits.load_min", "must be < load_max"),
    ("speed_max-below-stall", ("limits", "speed_max"), 11.547, "limits.speed_max", "v_stall"),
    ("pitch-zero", ("limits", "pitch_sin_max"), 0.0, "limits.pitch_sin_max", "(0, 1]"),
    ("pitch-above-one", ("limits", "pitch_sin_max"), 1.2, "limits.pitch_sin_max", "(0, 1]"),
    ("margin-negative", ("limits", "sphere_margin"), -1.0, "limits.sphere_margin", ">= 0"),
    ("objective-unknown", ("model", "objective"), "bogus", "model.objective", "['paper', 'fuel']"),
    ("objective-not-string", ("model", "objective"), 3, "model.objective", "string"),
    ("aggregation-unknown", ("model", "aggregation"), "sum", "model.aggregation",
     "['max', 'nodes', 'ks', 'segments']"),
    ("gradient-unknown", ("model", "gradient"), "cs", "model.gradient", "['exact', 'fd']"),
    ("ks_rho-zero", ("model", "ks_rho"), 0.0, "model.ks_rho", "must be in (0, 1e6]"),
    ("feasibility_tol-negative", ("model", "feasibility_tol"), -1e-3, "model.feasibility_tol",
     "must be in [0, 1]"),
    ("boundary-speed-zero", ("boundary", "speed"), 0.0, "boundary.speed", "> 0"),
    ("start-length", SC1 + ("start",), [1.0, 1.0], "scenarios.exp1.start", "length 3"),
    ("end-length", SC2 + ("end",), [1.0, 2.0, 3.0, 4.0], "scenarios.exp2.end", "length 3"),
    ("centre-length", SC3 + ("spheres", 2, "centre"), [110.0, 90.0],
     "scenarios.exp3.spheres[2].centre", "length 3"),
    ("start-not-list", SC1 + ("start",), 1.0, "scenarios.exp1.start", "list"),
    ("spheres-table", SC1 + ("spheres",), {"centre": [50.5, 50.5, -50.5], "radius": 10.0},
     "scenarios.exp1.spheres", "list of tables"),
    ("sphere-not-table", SC1 + ("spheres",), [10.0], "scenarios.exp1.spheres[0]", "table"),
    ("start-inside-sphere", SC1 + ("start",), [50.5, 50.5, -45.0], "scenarios.exp1.start",
     "inside scenarios.exp1.spheres[0]"),
    ("end-within-margin", SC3 + ("end",), [110.0, 90.0, -110.5], "scenarios.exp3.end",
     "inside scenarios.exp3.spheres[2]"),
    ("scenario-not-table", SC1, 3, "scenarios.exp1", "table"),
    ("scenario-bad-name", ("scenarios", "Exp4"), {"start": [1.0, 1.0, -1.0],
     "end": [2.0, 2.0, -2.0], "spheres": []}, "scenarios.Exp4", "rename"),
    ("scenarios-empty", ("scenarios",), {}, "scenarios", "at least one"),
]


@pytest.mark.parametrize("keys, value, field, reason",
                         [case[1:] for case in REJECT], ids=[case[0] for case in REJECT])
def test_rejected(tmp_path, keys, value, field, reason):
    with pytest.raises(ConfigError) as info:
        load_modified(tmp_path, keys, value)
    message = str(info.value)
    assert "bad_problem.toml" in message
    assert f": {field}:" in message, message
    assert reason in message, message
    assert "-- fix:" in message, message


def test_invalid_toml_syntax(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(DEFAULT_PROBLEM_FILE.read_text().replace("mass = 45.0", "mass = = 45"))
    with pytest.raises(ConfigError, match=r"broken\.toml.*not valid TOML"):
        load_problem(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nowhere\.toml.*not found"):
        load_problem(tmp_path / "nowhere.toml")
