"""A tool a newcomer can drive (issue 39): everything listable, everything by name,
nothing silent.

Every command runs as a user types it (``python -m idto_study.cli`` in a subprocess:
real exit status, stdout and stderr). Studies are tiny (``fast-ip``, 1-3 starts) and
write to ``tmp_path``; each test takes seconds.
"""
from __future__ import annotations

import csv
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TEST_PRESETS

from idto_study.catalogue import find_mission, load_any
from idto_study.data_files import DATA_DIR
from idto_study.formulations.suggest import close_names, did_you_mean
from idto_study.preset_file import DEFAULT_PRESET_FILE
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.flight.missions import BASELINES
from idto_study.study_file import packaged_studies

#: Packaged TOML files that are data the studies read, not studies.
NOT_STUDIES = ("latency", "presets", "presets-eq2", "presets-nodes", "presets-x0gradient",
               "problem", "backend-presets")


def cli(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


def user_error(p: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit 2 and one line on stderr (no traceback) holding every needle."""
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("idto-study ") and "error:" in lines[0], lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def write_study(folder: Path, name: str, body: str, starts: int = 3) -> Path:
    """A small study file: the packaged problem and presets, the fuel objective, fast-ip."""
    path = folder / f"{name}.toml"
    path.write_text(f'[study]\nname = "{name}"\nproblem = "{Path(DEFAULT_PROBLEM_FILE)}"\n'
                    f'presets = "{Path(DEFAULT_PRESET_FILE)}"\nstarts = {starts}\nlhs_seed = 7\n'
                    f'[model]\nobjective = "fuel"\n{TEST_PRESETS}\n{body}')
    return path


#: Exp 4 replans Exp 3 from exp1/fast-ip's successful designs (Exp 1 solves quickly).
REPLAN = """
[[experiments]]
name = "exp1"
configurations = ["fast-ip"]

[[experiments]]
name = "exp2"
configurations = ["fast-ip"]

[[experiments]]
name = "exp4"
scenario = "exp3"
configurations = ["fast-ip"]
starts_from = { experiment = "exp1", configuration = "fast-ip" }
"""
INLINE = ("--executor", "inline", "--quiet")


def new_and_stored(out: str) -> tuple[int, int]:
    m = re.search(r": (\d+) new runs?, (\d+) already stored,", out)
    assert m, out
    return int(m.group(1)), int(m.group(2))


# ---------------------------------------------------------------- the helper itself
def test_did_you_mean_offers_the_closest_name_or_nothing():
    assert close_names("paper-fuell", packaged_studies()) == ["paper-fuel"]
    assert close_names("PAPER-IP", ["paper-ip", "paper-de"]) == ["paper-ip"]  # case first
    assert did_you_mean("ipoopt", ["ipopt", "snopt"]) == " (did you mean 'ipopt'?)"
    assert did_you_mean("zzzz", ["ipopt", "snopt"]) == ""


# ---------------------------------------------------------------- everything listable
def test_list_shows_every_study_and_nothing_else(tmp_path):
    p = cli("list", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    listed = [ln.split()[0] for ln in p.stdout.splitlines() if ln and not ln.startswith("idto")]
    assert listed == packaged_studies()
    assert {"paper", "paper-fuel", "mission", "peers", "ablation"} <= set(listed)
    assert not set(listed) & set(NOT_STUDIES)
    assert all((DATA_DIR / f"{n}.toml").is_file() for n in NOT_STUDIES[:2])
    kinds = {ln.split()[0]: ln.split()[1] for ln in p.stdout.splitlines()[:len(listed)]}
    assert kinds["mission"] == "mission" and kinds["peers"] == "peers" and kinds["paper"] == "study"
    assert re.search(r"^paper-fuel +study +4 experiments, 8 configurations, 100 starts: ",
                     p.stdout, re.M), p.stdout
    # `list studies` is the same list, and a study file of the current folder is listed
    write_study(tmp_path, "mine", REPLAN)
    mine = cli("list", "studies", cwd=tmp_path)
    assert re.search(rf"^mine +study +3 experiments, 1 configuration, 3 starts +\({tmp_path}",
                     mine.stdout, re.M), mine.stdout


@pytest.mark.parametrize("name", packaged_studies())
def test_every_listed_study_loads_as_a_study(name):
    assert load_any(name).name == name


def test_a_data_file_is_not_a_study_name(tmp_path):
    line = user_error(cli("run", "latency", "--results", str(tmp_path)), "latency",
                      "not a study", "idto-study list")
    assert "'latency'" not in line.split("one of")[1]  # and not offered as one
    user_error(cli("status", "presets-eq2"), "not a study")


def test_list_study_shows_its_experiments_configurations_and_starts():
    p = cli("list", "paper-fuel")
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "objective fuel, 100 starts (LHS seed 20180909)" in out and "3,100 runs" in out
    for exp in ("exp1", "exp2", "exp3"):
        assert re.search(rf"^  {exp} +scenario {exp}, 8 configurations: paper-hybrid, ", out, re.M)
    assert re.search(r"^  exp4 +scenario exp3, 7 configurations: .*; replans from the successful "
                     r"exp2/paper-hybrid designs$", out, re.M), out
    assert re.search(r"^  paper-ip +backend ipopt +max_evaluations 3000", out, re.M)
    assert "e.g. exp1/paper-hybrid/0 (trajectory --key)" in out
    m = cli("list", "mission")
    assert "baselines (-c): omniscient, oracle, no-replan (planner realtime)" in m.stdout
    assert "2,091 flights" in m.stdout


def test_list_presets_and_presets_show_the_flight_baselines():
    for args in (("list", "presets"), ("presets",)):
        p = cli(*args)
        assert p.returncode == 0, p.stderr
        assert re.search(r"^paper-hybrid +backend hybrid", p.stdout, re.M)
        for b in BASELINES:
            assert re.search(rf"^{b} +baseline ", p.stdout, re.M), (b, p.stdout)


def test_presets_of_the_mission_study():
    p = cli("presets", "--study", "mission")
    assert p.returncode == 0, p.stderr
    names = [ln.split()[0] for ln in p.stdout.splitlines()]
    st = load_any("mission")
    assert names == [*st.presets, *st.baselines]
    assert "oracle                 baseline (flight, planner realtime): the spheres sensed" in p.stdout
    assert cli("list", "presets", "--study", "mission").stdout == p.stdout


def test_list_missions_by_index_and_name():
    p = cli("list", "missions")
    assert p.returncode == 0, p.stderr
    rows = re.findall(r"^ +(\d+)  (\S+) ", p.stdout, re.M)
    st = load_any("mission")
    assert len(rows) == st.n_missions == 123
    assert rows[0] == ("0", "exp3-hidden") and ("5", "random-001/w2") in rows
    for index, name in rows[:12]:
        assert find_mission(st, index) == find_mission(st, name)


def test_fly_takes_a_mission_by_name():
    p = cli("fly", "--mission", "random-001/w2", "--no-replan")
    assert p.returncode in (0, 1), p.stderr
    assert p.stdout.startswith("random-001/w2 flown with realtime: ")


def test_list_help_states_the_grammar_and_objectives_are_listed():
    p = cli("list", "--help")
    assert p.returncode == 0
    for word in ("list STUDY", "list presets", "list missions", "list backends",
                 "EXPERIMENT/CONFIGURATION/START", "omniscient"):
        assert word in p.stdout, word
    obj = cli("list", "objectives")
    assert re.search(r"^fuel +the fuel burnt", obj.stdout, re.M), obj.stdout
    assert re.search(r"^ipopt +available", cli("list", "backends").stdout, re.M)


# ---------------------------------------------------------------- did you mean
@pytest.mark.parametrize("args, wrong, right", [
    (("run", "paper-fuell"), "paper-fuell", "paper-fuel"),
    (("status", "paper", "-e", "exp33"), "exp33", "exp3"),
    (("status", "paper", "-c", "paper-pi"), "paper-pi", "paper-ip"),
    (("plan", "-e", "3", "--preset", "paper-hybird"), "paper-hybird", "paper-hybrid"),
    (("plan", "-e", "3", "--backend", "ipoopt"), "ipoopt", "ipopt"),
    (("plan", "-e", "exp33", "--preset", "paper-ip"), "exp33", "exp3"),
    (("evaluate", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14", "--objective", "fule"), "fule", "fuel"),
    (("fly", "--mission", "random-001/w9"), "random-001/w9", "random-001/w2"),
    (("fly", "--preset", "oracel"), "oracel", "oracle"),
    (("list", "papr"), "papr", "paper"),
    (("trajectory", "--study", "paper-fuel", "--results", "RESULTS", "--key", "exp3/paper-pi/17"),
     "paper-pi", "paper-ip"),
])
def test_an_unknown_name_gets_did_you_mean(args, wrong, right):
    reference = Path(__file__).resolve().parents[1] / "results" / "reference"
    args = tuple(str(reference) if a == "RESULTS" else a for a in args)
    user_error(cli(*args), wrong, f"did you mean {right!r}?")


def test_an_unknown_name_in_a_study_file_gets_did_you_mean(tmp_path):
    path = write_study(tmp_path, "typo", '[[experiments]]\nname = "exp1"\n'
                                         'configurations = ["fast-pi"]\n')
    user_error(cli("run", str(path), "--results", str(tmp_path)), str(path),
               "experiments[0].configurations", "did you mean 'fast-ip'?")


# ---------------------------------------------------------------- nothing silent
def test_exp4_without_its_source_runs_is_refused_with_the_command_that_makes_them(tmp_path):
    study = write_study(tmp_path, "replan", REPLAN)
    res = tmp_path / "results"
    line = user_error(cli("run", str(study), "-e", "4", "--starts", "2", "--results", str(res),
                          *INLINE), "exp4 replans from the successful exp1/fast-ip designs",
                      "2 of the 2 exp1/fast-ip runs it needs are not in")
    assert not res.exists(), "refused before any store or run"
    command = re.search(r"make them first with '([^']+)'", line).group(1)
    assert command == f"idto-study run {study} -e exp1 -c fast-ip --starts 2 --results {res}"
    # the dry run refuses it as the run does; so is a slice that leaves the source out
    user_error(cli("run", str(study), "-e", "4", "--starts", "2", "--results", str(res),
                   "--dry-run"), f"make them first with '{command}'")
    user_error(cli("run", str(study), "-c", "fast-ip", "-e", "2,4", "--starts", "2",
                   "--results", str(res)), "exp1/fast-ip")
    status = cli("status", str(study), "-e", "4", "--starts", "2", "--results", str(res))
    assert status.returncode == 0
    assert re.search(r"^  exp4 +waits for its source runs: 2 of the 2 exp1/fast-ip runs it "
                     r"replans from are not stored -- make them: ", status.stdout, re.M), status.stdout
    assert status.stdout.rstrip().endswith(f"make them: {command}")

    made = cli(*shlex.split(command)[1:], *INLINE)  # the command as printed
    assert made.returncode == 0, made.stderr
    assert new_and_stored(made.stdout) == (2, 0)
    again = cli("run", str(study), "-e", "4", "--starts", "2", "--results", str(res), *INLINE)
    assert again.returncode == 0, again.stderr
    n_ok = int(re.search(r"exp4: replans from the (\d) successful of the 2 stored exp1/fast-ip "
                         r"runs", again.stdout).group(1))
    assert n_ok >= 1 and new_and_stored(again.stdout) == (n_ok, 0)
    status = cli("status", str(study), "-e", "4", "--starts", "2", "--results", str(res))
    assert re.search(rf"^  exp4 +fast-ip +{n_ok}/{n_ok} +complete$", status.stdout, re.M), status.stdout
    assert "waits" not in status.stdout


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> tuple[Path, Path, str]:
    """(study file, results root, the first run's output): exp1 and exp2 x fast-ip, run
    with one start and then two."""
    folder = tmp_path_factory.mktemp("names")
    study, res = write_study(folder, "named", REPLAN), folder / "results"
    first = cli("run", str(study), "-e", "1,2", "--starts", "1", "--results", str(res), *INLINE)
    assert first.returncode == 0, first.stderr
    second = cli("run", str(study), "-e", "1,2", "--starts", "2", "--results", str(res), *INLINE)
    assert second.returncode == 0, second.stderr
    return study, res, first.stdout + "\n@@\n" + second.stdout


def test_run_counts_new_and_stored_runs_apart(store):
    first, second = store[2].split("\n@@\n")
    assert new_and_stored(first) == (2, 0)
    assert new_and_stored(second) == (2, 2)
    assert "2 new runs, 2 already stored" in second
    table = dict(re.findall(r"^ +(exp\d) +fast-ip +- +(\d+) ", second, re.M))
    assert table == {"exp1": "2", "exp2": "2"}  # the table shows the store: both together


def test_a_stored_run_is_selected_by_its_name_or_its_key(store, tmp_path):
    study, res, _ = store
    out = tmp_path / "runs.csv"
    assert cli("export", str(study), "--results", str(res), "--out", str(out)).returncode == 0
    rows = list(csv.DictReader(out.open()))
    row = next(r for r in rows if r["experiment"] == "exp2" and r["start_index"] == "1")
    name = f"{row['experiment']}/{row['configuration']}/{row['start_index']}"
    assert name == "exp2/fast-ip/1"
    by = {}
    for key in (name, row["key"], "2/fast-ip/1"):
        p = cli("trajectory", "--study", str(study), "--results", str(res), "--key", key,
                "--samples", "50", "--json")
        assert p.returncode == 0, p.stderr
        by[key] = p.stdout
    assert by[name] == by[row["key"]] == by["2/fast-ip/1"]
    other = cli("trajectory", "--study", str(study), "--results", str(res), "--key",
                "exp1/fast-ip/1", "--samples", "50", "--json")
    assert other.stdout != by[name]  # another run, another table
    user_error(cli("trajectory", "--study", str(study), "--results", str(res), "--key",
                   "exp2/fast-ip/7"), "start 7 of exp2/fast-ip is not stored", "0..1")
    user_error(cli("trajectory", "--study", str(study), "--results", str(res), "--key",
                   "exp3/fast-ip/1"), "no stored run has the experiment 'exp3'")
    user_error(cli("trajectory", "--study", str(study), "--results", str(res), "--key", "nonsense"),
               "not a stored key, nor a run name EXPERIMENT/CONFIGURATION/START")


def test_a_run_at_a_design_point_is_named_with_its_point(tmp_path):
    study = write_study(tmp_path, "points", '[[experiments]]\nname = "exp1"\n'
                        'configurations = ["fast-ip"]\n\n[ablation]\nobjective = ["paper", "fuel"]\n',
                        starts=1)
    res = tmp_path / "results"
    assert cli("run", str(study), "--results", str(res), *INLINE).returncode == 0
    listed = cli("list", str(study)).stdout
    assert re.search(r"^ +1  objective=fuel$", listed, re.M), listed

    def table(key: str) -> subprocess.CompletedProcess:
        return cli("trajectory", "--study", str(study), "--results", str(res), "--key", key,
                   "--samples", "50", "--json")
    user_error(table("exp1/fast-ip/0"), "names 2 runs, one per design point",
               "e.g. exp1/fast-ip/0/objective=fuel")
    by_index, by_label = table("exp1/fast-ip/0/1"), table("exp1/fast-ip/0/objective=fuel")
    assert by_index.returncode == 0, by_index.stderr
    assert by_index.stdout == by_label.stdout != table("exp1/fast-ip/0/0").stdout
    user_error(table("exp1/fast-ip/0/objective=fule"), "did you mean 'objective=fuel'?")
    user_error(table("exp1/fast-ip/0/5"), "no design point 5")
