"""One rule for every user-given name, and every study's size bounded before work starts.

A name that would break a run key (``|``, ``=``), a path (``/``, ``\\``, ``..``, a
leading ``.``), a Markdown table or HTML, or is empty or too long, is refused when its
file is loaded: ``idto-study status`` and ``idto-study run`` (subprocesses of the CLI, as
a user types them) exit 2 with one line naming the file, the field, the name and the fix,
and no store is made. A study whose task count (a product of its fields) is past
:data:`runners.studies.study.MAX_TASKS` is refused the same way, from the count alone,
before any task list is built.
"""
from __future__ import annotations

import html
import os
import re
import subprocess
import sys
from pathlib import Path, PurePosixPath, PureWindowsPath

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_cli import assert_user_error

from idto_study.formulations.fields import ConfigError
from idto_study.mission_file import load_mission_study
from idto_study.preset_file import DEFAULT_PRESET_FILE
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.engine.keys import run_key
from idto_study.runners.flight.missions import tasks as mission_tasks
from idto_study.runners.studies.names import MAX_NAME, MAX_TASKS, check_name
from idto_study.runners.studies.study import expand
from idto_study.study_file import load_study

REPO = Path(__file__).resolve().parent.parent
ENV = dict(os.environ)
FIX = "use letters, digits, '.', '_' or '-'"


def cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """The CLI run in ``tmp_path`` (its default store is ``tmp_path/results``); a refusal
    must come from the file's fields, quickly: a hang fails on the timeout."""
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=tmp_path, env=ENV,
                          capture_output=True, text=True, timeout=120)


def study_text(*, name: str = "names", presets: str = "", experiment: str = "exp1",
               configurations: tuple[str, ...] = ("paper-ip",), starts: int = 1,
               problem: Path = DEFAULT_PROBLEM_FILE, preset_file: str = str(DEFAULT_PRESET_FILE),
               extra: str = "") -> str:
    confs = ", ".join(f'"{c}"' for c in configurations)
    return (f'[study]\nname = "{name}"\nproblem = "{problem}"\npresets = "{preset_file}"\n'
            f'starts = {starts}\nlhs_seed = 1\n{presets}\n{extra}\n'
            f'[[experiments]]\nname = "{experiment}"\nscenario = "exp1"\n'
            f'configurations = [{confs}]\n')


def assert_refused(tmp_path: Path, study: Path, *needles: str) -> list[str]:
    """``status`` and ``run`` both exit 2 with the one line, and no store is made."""
    lines = []
    for command in ("status", "run"):
        p = cli(tmp_path, command, str(study), *(["--quiet"] if command == "run" else []))
        lines.append(assert_user_error(p, *needles))
        assert not (tmp_path / "results").exists(), f"{command} made a store"
    assert lines[0].split("error: ", 1)[1] == lines[1].split("error: ", 1)[1]
    return lines


# ------------------------------------------------------------------------ A. names
def _problem_with_scenario(tmp_path: Path, name: str) -> Path:
    path = tmp_path / "problem.toml"
    text = Path(DEFAULT_PROBLEM_FILE).read_text()
    assert "[scenarios.exp2]" in text
    path.write_text(text.replace("[scenarios.exp2]", f"[scenarios.{name}]", 1))
    return path


def _preset(name: str) -> str:
    return f'[presets.{name}]\nbackend = "ipopt"\nmax_evaluations = 50\n'


#: (case: how the name is given, the file it is in, the field named, the name as shown).
BAD_NAMES = {
    "configuration a|b (the crash of the issue)": (
        lambda tmp: study_text(presets=_preset('"a|b"'), configurations=("a|b",)),
        "study", "presets", "'a|b'"),
    "experiment name with |": (
        lambda tmp: study_text(experiment="exp1|b"), "study", "experiments[0].name", "'exp1|b'"),
    "experiment name climbing up a path": (
        lambda tmp: study_text(experiment="../exp1"), "study", "experiments[0].name", "'../exp1'"),
    "experiment name with HTML": (
        lambda tmp: study_text(experiment="<b>exp1</b>"), "study", "experiments[0].name",
        "'<b>exp1</b>'"),
    "study name with |": (
        lambda tmp: study_text(name="a|b"), "study", "study.name", "'a|b'"),
    "a name in a presets file": (
        lambda tmp: study_text(preset_file=str(_write(tmp / "my-presets.toml",
                                                      _preset('"a&b"'))),
                               configurations=("a&b",)),
        "my-presets.toml", "presets", "'a&b'"),
    "a scenario name in a problem file": (
        lambda tmp: study_text(problem=_problem_with_scenario(tmp, '"exp2|x"')),
        "problem.toml", "scenarios", "'exp2|x'"),
}


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", sorted(BAD_NAMES))
def test_a_name_that_would_break_a_key_path_or_report_is_refused_at_load(tmp_path, case):
    make, file, field, shown = BAD_NAMES[case]
    study = _write(tmp_path / "study.toml", make(tmp_path))
    file = str(study) if file == "study" else file
    for line in assert_refused(tmp_path, study, file, f": {field}: ", shown, FIX):
        assert "not a folder name or run-key part" in line


#: Every other way a preset name breaks the rule (its TOML key, what the error shows).
BAD_PRESET_NAMES = {
    "=": ('"x=1"', "'x=1' is not a folder name or run-key part ('=' would split"),
    "empty": ('""', "'' is not a folder name or run-key part (it is empty)"),
    "hidden": ('".hidden"', "'.hidden' is not a folder name or run-key part (it starts with '.')"),
    "backslash": ('"a\\\\b"', "'a\\\\b' is not a folder name or run-key part ('\\' would make"),
    "space": ('"paper ip"', "'paper ip' is not a folder name or run-key part (' ' is not allowed)"),
    "quote": ("\"it's\"", "\"it's\" is not a folder name or run-key part (\"'\" would break"),
    "too long": ("x" * (MAX_NAME + 1), f"(it has {MAX_NAME + 1} characters, more than {MAX_NAME})"),
    "newline": ('"a\\nb"', "'a\\nb' is not a folder name or run-key part ('\\n' is not"),
}


@pytest.mark.parametrize("case", sorted(BAD_PRESET_NAMES))
def test_every_way_a_preset_name_breaks_the_rule_is_one_line(tmp_path, case):
    key, shown = BAD_PRESET_NAMES[case]
    study = _write(tmp_path / "study.toml", study_text(presets=_preset(key)))
    with pytest.raises(ConfigError) as exc:
        load_study(study)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{study}: presets: "), msg
    assert shown in msg, (shown, msg)
    assert msg.endswith(f"-- fix: {FIX}, starting with a letter or digit, at most {MAX_NAME} "
                        "characters (e.g. 'paper-ip', 'exp1')"), msg


def test_allowed_names_still_load_and_report_status(tmp_path):
    text = study_text(name="Study.v2_a-1", presets=_preset('"My.preset_v2-a"'),
                      experiment="Exp1.b_c-2", configurations=("My.preset_v2-a", "paper-ip"))
    study = _write(tmp_path / "ok.toml", text)
    p = cli(tmp_path, "status", str(study))
    assert p.returncode == 0, p.stderr
    assert "Study.v2_a-1: nothing run yet" in p.stdout


def _mission_text(**changes: str) -> str:
    """The packaged mission study with whole lines replaced (``key = value``), no sweep
    and no latency model, so only the change under test matters."""
    text = (REPO / "study" / "data" / "mission.toml").read_text()
    text = re.sub(r'(?m)^latency = .*$', 'latency = "fixed:0.05"', text)
    text = re.sub(r'(?m)^latency_model = .*\n', "", text)
    text = re.sub(r"(?ms)^\[sweep\].*?(?=^\[)", "", text)
    for key, value in changes.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text, count=1)
        assert n == 1, key
    return text


def test_a_bad_name_in_a_mission_study_is_refused(tmp_path):
    text = _mission_text(configurations='["realtime", "fast/ip"]') + _preset('"fast/ip"')
    study = _write(tmp_path / "mission-names.toml", text)
    assert_refused(tmp_path, study, str(study), ": presets: ", "'fast/ip'", FIX)


def test_a_bad_study_name_in_a_peers_study_is_refused(tmp_path):
    text = (REPO / "study" / "data" / "peers.toml").read_text().replace('name = "peers"', 'name = "p|q"')
    study = _write(tmp_path / "peers-names.toml", text)
    assert_refused(tmp_path, study, str(study), ": study.name: ", "'p|q'", FIX)


@settings(max_examples=300, deadline=None)
@given(name=st.one_of(st.text(max_size=12),
                      st.text(alphabet="ab.-_|=/\\<>&\"' ", max_size=6),
                      st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._-]{0,30}", fullmatch=True)))
def test_an_accepted_name_is_safe_everywhere_a_name_goes(name):
    """What the rule accepts is safe as a run-key part, one path part, a Markdown cell
    and HTML text; what it refuses gets the one-line error."""
    try:
        got = check_name(name, "f.toml", "presets")
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("f.toml: presets: ") and FIX in msg
        return
    assert got == name and 1 <= len(name) <= MAX_NAME
    key = run_key(configuration=name, start=0)
    assert dict(p.split("=", 1) for p in key.split("|"))["configuration"] == name
    assert PurePosixPath(name).parts == (name,) and PureWindowsPath(name).parts == (name,)
    assert name not in (".", "..") and not name.startswith(".")
    assert html.escape(name, quote=True) == name and "|" not in name


# ------------------------------------------------------------------------- B. sizes
def test_ten_thousand_configurations_by_100000_starts_are_refused_before_work(tmp_path):
    names = [f"c{i}" for i in range(10_000)]
    presets = "".join(_preset(n) for n in names)
    study = _write(tmp_path / "huge.toml", study_text(presets=presets, configurations=tuple(names),
                                                     starts=100_000))
    assert_refused(tmp_path, study, str(study), ": experiments: ", "10,000 configuration(s)",
                   "100,000 starts (study.starts)", "1,000,000,000 tasks",
                   f"bound of {MAX_TASKS:,} tasks", "fix: lower study.starts")


def test_an_ablation_grid_past_the_bound_is_refused_before_its_points_are_listed(tmp_path):
    grid = (f"[ablation]\n\"settings.tol\" = {[k * 1e-6 for k in range(1, 1002)]}\n"
            f"\"settings.max_iter\" = {list(range(10, 1010))}\n")
    study = _write(tmp_path / "grid.toml", study_text(extra=grid))
    assert_refused(tmp_path, study, str(study), ": experiments: ",
                   "1,001,000 design point(s) ([ablation])", "1,001,000 tasks",
                   f"bound of {MAX_TASKS:,}")


def test_starts_past_their_bound_are_refused(tmp_path):
    study = _write(tmp_path / "starts.toml", study_text(starts=10**9))
    assert_refused(tmp_path, study, str(study), ": study.starts: ", "1..100000")


def test_a_mission_study_past_the_bound_is_refused_before_missions_are_drawn(tmp_path):
    study = _write(tmp_path / "mission-huge.toml", _mission_text(random="10000", wind_seeds="100"))
    assert_refused(tmp_path, study, str(study), ": missions: ", "1,000,100 missions",
                   "missions.wind_seeds", f"bound of {MAX_TASKS:,}", "fix: lower missions.random")


def test_a_peers_study_past_the_bound_is_refused_before_its_tasks(tmp_path):
    text = (REPO / "study" / "data" / "peers.toml").read_text()
    text = text.replace("starts = 30", "starts = 100000", 1).replace(
        "sizes = [10, 16]", f"sizes = {list(range(4, 401))}", 1)
    study = _write(tmp_path / "peers-huge.toml", text)
    assert_refused(tmp_path, study, str(study), ": rows[1]: ", "study.starts",
                   f"bound of {MAX_TASKS:,}", "fix: lower study.starts")


def test_the_counts_are_the_task_lists_they_stand_for(tmp_path):
    """The arithmetic counts equal the tasks actually planned (so the bound is on them)."""
    grid = '[ablation]\n"settings.tol" = [1e-3, 1e-4, 1e-5]\n"settings.max_iter" = [50, 100]\n'
    study = load_study(_write(tmp_path / "count.toml", study_text(
        presets=_preset("other"), configurations=("paper-ip", "other"), starts=4, extra=grid)))
    assert study.planned_tasks() == 2 * 6 * 4 == sum(map(len, expand(study).values()))
    screen = load_study("ablation-modelling")
    assert screen.screen is not None and screen.n_points() == len(screen.design_points())
    text = _mission_text(random="2", wind_seeds="2") + (
        '\n[sweep]\nsensing_range = [40.0, 100.0]\nentries = ["realtime", "oracle"]\n')
    mission = load_mission_study(_write(tmp_path / "mission-count.toml", text))
    assert mission.n_missions == 3 * 2
    assert mission.n_flights == len(mission_tasks(mission)) == 6 * (6 + 3 + 2 * 2)
