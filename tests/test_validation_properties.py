"""Property-based validation: random values thrown at every number a user can give.

For every field of the preset, study, mission and flight files, every backend setting and
the CLI's numeric flags, hypothesis draws finite, non-finite, huge, negative and
wrongly-typed values. Each must be refused with one line naming the file and field (exit
2 from the CLI), or accepted as a value that is finite, within its stated range, of its
declared type, and whose hard time limit is finite: never a traceback, never an
unbounded run.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from test_missions import small_study

from idto_study.cli import main
from idto_study.formulations.problem import MAX_NODES, ConfigError
from idto_study.mission_file import load_mission_study
from idto_study.preset_file import DEFAULT_PRESET_FILE, load_presets
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.backends.base import MAX_INT, backend_names, get_backend
from idto_study.runners.backends.preset import MAX_EVALUATIONS, MAX_TIME, PRESET_FIELDS
from idto_study.runners.engine.executors import MAX_RUN_LIMIT, hard_limit
from idto_study.runners.flight.closed_loop import FLIGHT_FIELDS, MAX_SAMPLES
from idto_study.runners.flight.missions import DISTURBANCE_FIELDS, MISSION_FIELDS
from idto_study.study_file import load_study

SETTINGS = settings(max_examples=30, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

#: Anything a user may type: numbers of every size and sign, non-finite, bools, text, lists.
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 1e20, 0.0, -0.0]),
    st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.sampled_from([0, -1, 2**31, 2**62]),
    st.booleans(),
    st.text(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=3),
)


def toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml(x) for x in v) + "]"


def one_line(exc: Exception, *needles: str) -> None:
    msg = str(exc)
    assert "\n" not in msg and "-- fix" in msg, msg
    for n in needles:
        assert n in msg, (n, msg)


def finite_numbers(obj) -> None:
    for name, v in vars(obj).items():
        if isinstance(v, float):
            assert math.isfinite(v), (name, v)
        if isinstance(v, tuple):
            assert all(math.isfinite(x) for x in v if isinstance(x, float)), (name, v)


# ------------------------------------------------------------------------- presets
@SETTINGS
@given(field=st.sampled_from(sorted(PRESET_FIELDS)), value=VALUES)
def test_preset_fields(tmp_path, field, value):
    path = tmp_path / "p.toml"
    path.write_text(f'[presets.p]\nbackend = "ipopt"\n{field} = {toml(value)}\n')
    try:
        p = load_presets(path)["p"]
    except ConfigError as exc:
        one_line(exc, str(path))
        return
    assert p.max_time is None or (math.isfinite(p.max_time) and 0 < p.max_time <= MAX_TIME)
    assert p.max_evaluations is None or (type(p.max_evaluations) is int
                                         and 1 <= p.max_evaluations <= MAX_EVALUATIONS)
    assert math.isfinite(hard_limit(p.max_time)) and hard_limit(p.max_time) <= MAX_RUN_LIMIT + 3600


# ---------------------------------------------------------------- backend settings
_PARAMS = [(b, k) for b in backend_names() for k in get_backend(b).parameters]


@SETTINGS
@given(param=st.sampled_from(_PARAMS), value=VALUES)
@example(param=("hybrid", "local"), value="")  # found by a CI run: the message named no setting
def test_backend_settings(param, value):
    name, key = param
    be = get_backend(name)
    try:
        got = be.settings({key: value})[key]
    except (ValueError, KeyError) as exc:
        assert "\n" not in str(exc) and key in str(exc)
        return
    p = be.parameters[key]
    if p.type is int:
        assert type(got) is int and got <= (p.high if p.high is not None else MAX_INT)
    if p.type is float:
        assert math.isfinite(got)
    if p.type in (int, float) and p.low is not None:
        assert got >= p.low


# ------------------------------------------------------------ mission study tables
_MISSION_TABLES = ([("flight", f) for f in FLIGHT_FIELDS] + [("missions", f) for f in MISSION_FIELDS]
                   + [("disturbance", f) for f in DISTURBANCE_FIELDS] + [("study", "flight_limit")])


@SETTINGS
@given(where=st.sampled_from(_MISSION_TABLES), value=VALUES)
def test_mission_study_fields(tmp_path, where, value):
    table, field = where
    text = small_study(tmp_path).read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{field} =")]
    i = lines.index(f"[{table}]")
    lines.insert(i + 1, f"{field} = {toml(value)}")
    path = tmp_path / "m.toml"
    path.write_text("\n".join(lines) + "\n")
    try:
        study = load_mission_study(path)
    except ConfigError as exc:
        one_line(exc, str(path))
        return
    finite_numbers(study.flight)
    finite_numbers(study.spec)
    assert study.flight.max_flight_time / study.flight.sample_dt <= MAX_SAMPLES
    assert study.spec.steady_max <= 30 and study.spec.gust_sigma <= 10
    assert math.isfinite(hard_limit(study.flight_limit))


# ------------------------------------------------------------------- study tables
_STUDY_FIELDS = [("study", "starts"), ("study", "lhs_seed"), ("study", "judge_nodes"),
                 ("model", "n_nodes"), ("model", "feasibility_tol"), ("model", "segments"),
                 ("model", "ks_rho")]


@SETTINGS
@given(where=st.sampled_from(_STUDY_FIELDS), value=VALUES)
def test_study_fields(tmp_path, where, value):
    table, field = where
    base = {"starts": "2", "lhs_seed": "1"}
    st_lines = [f"{k} = {v}" for k, v in base.items() if not (table == "study" and k == field)]
    if table == "study":
        st_lines.append(f"{field} = {toml(value)}")
    model = f"\n[model]\n{field} = {toml(value)}\n" if table == "model" else ""
    path = tmp_path / "s.toml"
    path.write_text(f'[study]\nname = "s"\nproblem = "{DEFAULT_PROBLEM_FILE}"\n'
                    f'presets = "{DEFAULT_PRESET_FILE}"\n' + "\n".join(st_lines) + model
                    + '\n[[experiments]]\nname = "exp1"\nconfigurations = ["fast-ip"]\n')
    try:
        study = load_study(path)
    except ConfigError as exc:
        one_line(exc, str(path))
        return
    assert 1 <= study.starts <= 100_000 and 0 <= study.lhs_seed < 2**63
    m = study.problem("exp1").model
    assert 8 <= m.n_nodes <= MAX_NODES and math.isfinite(m.feasibility_tol)
    assert study.judge_nodes is None or 8 <= study.judge_nodes <= MAX_NODES


# -------------------------------------------------------------------- CLI flags
@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("flags")
    path = d / "tiny.toml"
    path.write_text(f'[study]\nname = "tiny"\nproblem = "{DEFAULT_PROBLEM_FILE}"\n'
                    f'presets = "{DEFAULT_PRESET_FILE}"\nstarts = 2\nlhs_seed = 1\n'
                    '[[experiments]]\nname = "exp1"\nconfigurations = ["fast-ip"]\n')
    return path


FLAG_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                        st.integers(min_value=-2**70, max_value=2**70).map(str),
                        st.sampled_from(["nan", "inf", "-inf", "1e300", "-1", "0", "x", ""]))


@SETTINGS
@given(flag=st.sampled_from(["--starts", "--workers", "--grace"]), value=FLAG_VALUES)
def test_status_and_run_flags(tiny_study, capsys, flag, value):
    """``status`` takes the slice flags; ``run --starts 0``-style values must be refused
    before any store exists (``run`` is given a results folder that must stay empty)."""
    args = ["status", str(tiny_study)] if flag == "--starts" else [
        "run", str(tiny_study), "--results", str(tiny_study.parent / "never"), "--starts", "0"]
    try:
        rc = main([*args, f"{flag}={value}"])
    except SystemExit as exc:  # argparse's own refusal of a non-number: exit 2, one line
        rc = exc.code
    assert rc in (0, 2)
    err = capsys.readouterr().err.strip().splitlines()
    if rc == 2:
        assert err and "Traceback" not in "\n".join(err)
    assert not (tiny_study.parent / "never").exists()


@settings(SETTINGS, max_examples=15)
@given(flag=st.sampled_from(["--seed", "--max-time"]), value=FLAG_VALUES)
def test_plan_flags(capsys, flag, value):
    try:
        rc = main(["plan", "-e", "1", "--preset", "fast-ip", f"{flag}={value}"])
    except SystemExit as exc:
        rc = exc.code
    assert rc in (0, 1, 2)
    capsys.readouterr()
