"""Tests of the ``idto-study`` command line (:mod:`study.cli`).

Commands run as ``python -m study.cli`` subprocesses (real exit status and stderr) or,
where interpreter start-up would dominate, through ``main(argv)`` with capsys. User errors must exit
with status 2 and one line on stderr, never a traceback. Study
runs go to ``tmp_path`` (``--results``), never to the repository's results/.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TEST_PRESETS

from idto_study.cli import main
from idto_study.preset_file import DEFAULT_PRESET_FILE
from idto_study.problem_file import DEFAULT_PROBLEM_FILE

REPO = Path(__file__).resolve().parent.parent
CONSTRAINTS = ["z_min", "z_max", "T_min", "T_max", "V_min", "V_max", "M_min", "M_max",
               "pitch_min", "pitch_max", "sphere_1", "sphere_2", "sphere_3"]
BACKENDS = ["de", "hybrid", "ipopt", "nlopt-auglag", "nlopt-ccsaq", "nlopt-cobyla",
            "nlopt-isres", "nlopt-mma", "nlopt-slsqp", "realtime", "scipy-slsqp", "scipy-trust-constr",
            "snopt"]
#: A fuel-objective optimum of Exp 3: feasible in Exp 3.
FEASIBLE_EXP3 = "-6.760507042734963,3.066415522551358,3.1621740686359514," \
                "-3.4077894652817826,-1.5390095596532152,-1.796296682533951,13.87262543391158"
#: Zero accelerations over 20 s: violates thrust, stall speed and two spheres.
INFEASIBLE = "0,0,0,0,0,0,20"


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def cli_inproc(capsys, *args: str) -> subprocess.CompletedProcess:
    """``main(argv)`` in this process (no interpreter start-up), captured like ``cli``."""
    capsys.readouterr()
    rc = main(list(args))
    out = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), rc, out.out, out.err)


def assert_user_error(p: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit 2, a single line on stderr naming the problem, no traceback."""
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("idto-study ") and "error:" in lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def study_file(tmp_path) -> Path:
    path = tmp_path / "clistudy.toml"
    path.write_text(f"""
[study]
name = "clistudy"
problem = "{Path(DEFAULT_PROBLEM_FILE)}"
presets = "{Path(DEFAULT_PRESET_FILE)}"
starts = 3
lhs_seed = 7
{TEST_PRESETS}
[[experiments]]
name = "exp1"
configurations = ["fast-ip", "fast-hybrid"]

[[experiments]]
name = "exp3"
configurations = ["fast-ip", "fast-hybrid"]

[ablation]
objective = ["fuel"]
""")
    return path


# ------------------------------------------------------------------------ evaluate
@pytest.mark.parametrize("design, feasible, subproc", [(FEASIBLE_EXP3, True, True),
                                                       (INFEASIBLE, False, False)])
def test_evaluate_json(capsys, design, feasible, subproc):
    args = ("evaluate", "-e", "3", f"--design={design}", "--json")
    p = cli(*args) if subproc else cli_inproc(capsys, *args)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert {"objective", "margins", "max_violation", "feasible", "units"} <= set(out)
    assert "constraints" not in out  # renamed with the sign: an old reader fails, not flips
    assert list(out["margins"]) == CONSTRAINTS
    m = out["margins"]  # -C_j: negative is violated
    assert math.isfinite(out["objective"])
    assert out["max_violation"] == pytest.approx(max(0.0, -min(m.values())))
    assert out["feasible"] is feasible
    assert (out["max_violation"] <= 1e-3) is feasible
    if not feasible:
        assert m["T_max"] < 0 and m["V_min"] < 0 and m["sphere_1"] < 0 and m["sphere_2"] < 0


def test_evaluate_objective_override(capsys):
    paper = json.loads(cli_inproc(capsys, "evaluate", "-e", "3", f"--design={FEASIBLE_EXP3}",
                                  "--json").stdout)
    fuel = json.loads(cli_inproc(capsys, "evaluate", "-e", "3", f"--design={FEASIBLE_EXP3}",
                                 "--json", "--objective", "fuel").stdout)
    assert fuel["objective_name"] == "fuel" and paper["objective_name"] == "paper"
    assert fuel["objective"] != paper["objective"]
    assert fuel["margins"] == paper["margins"]


@pytest.mark.parametrize("design, verdict", [(INFEASIBLE, "infeasible"),
                                             (FEASIBLE_EXP3, "feasible")])
def test_evaluate_text(capsys, design, verdict):
    p = cli_inproc(capsys, "evaluate", "-e", "3", f"--design={design}")
    assert p.returncode == 0, p.stderr
    for name in CONSTRAINTS:
        assert re.search(rf"^\s+margin {name}\s", p.stdout, re.M), name
    assert f"-> {verdict} (tolerance 0.001)" in p.stdout
    assert ("VIOLATED" in p.stdout) is (verdict == "infeasible")
    m = re.search(r"roll at start (\S+) deg, at end (\S+) deg", p.stdout)
    assert m, p.stdout
    j = json.loads(cli_inproc(capsys, "evaluate", "-e", "3", f"--design={design}",
                              "--json").stdout)
    assert float(m.group(1)) == pytest.approx(j["roll_start_deg"], abs=1e-3)
    assert float(m.group(2)) == pytest.approx(j["roll_end_deg"], abs=1e-3)


@pytest.mark.parametrize("design, needles", [
    ("0,0,0,0,0,0,200", ("--design", "t_f", "outside")),
    ("0,0,0,0,0,11,20", ("--design", "a_zf", "outside")),
    ("0,0,0,0,0,0", ("--design", "exactly 7", "got 6")),
    ("0,0,0,0,0,0,20,1", ("--design", "exactly 7", "got 8")),
    ("0,0,a,0,0,0,20", ("--design", "numbers", "'0,0,a,0,0,0,20'")),
    ("nan,0,0,0,0,0,20", ("--design", "a_x0")),
])
def test_evaluate_bad_design(capsys, design, needles):
    assert_user_error(cli_inproc(capsys, "evaluate", "-e", "3", "--design", design), *needles)


def test_evaluate_bad_design_subprocess():
    """The real exit status and stderr of a user error, out of process."""
    p = cli("evaluate", "-e", "3", "--design", "0,0,0,0,0,0,200", "--json")
    assert_user_error(p, "t_f = 200.0", "outside", "[1.0, 60.0]")
    assert p.stdout == ""


def test_evaluate_negative_first_component():
    """'--design -1,...' works (argparse alone would take the value for an option)."""
    p = cli("evaluate", "-e", "3", "--design", FEASIBLE_EXP3, "--json")
    assert p.returncode == 0, p.stderr


def test_evaluate_unknown_experiment(capsys):
    assert_user_error(cli_inproc(capsys, "evaluate", "-e", "7", "--design", INFEASIBLE), "exp1", "exp3")


# ---------------------------------------------------------------------------- plan
PLAN_KEYS = {"design", "success", "t_calc", "nfval", "t_f", "objective", "max_violation",
             "status"}


def test_plan_ipopt_json():
    p = cli("plan", "-e", "3", "--backend", "ipopt", "--objective", "fuel", "--seed", "1",
            "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert PLAN_KEYS <= set(out)
    assert len(out["design"]) == 7 and out["t_f"] == out["design"][6]
    assert isinstance(out["success"], bool) and out["success"]
    assert out["max_violation"] <= 1e-3 and out["nfval"] >= 1 and out["t_calc"] > 0
    assert out["backend"] == "ipopt"
    # the returned design evaluates as reported
    ev = json.loads(cli("evaluate", "-e", "3", "--objective", "fuel", "--json",
                        "--design=" + ",".join(repr(v) for v in out["design"])).stdout)
    assert ev["feasible"] is True
    assert ev["objective"] == pytest.approx(out["objective"], rel=1e-12)


def test_plan_preset(capsys):
    p = cli_inproc(capsys, "plan", "-e", "3", "--preset", "paper-hybrid", "--objective", "fuel",
                   "--seed", "2", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert PLAN_KEYS <= set(out)
    assert out["backend"] == "hybrid" and out["preset"] == "paper-hybrid"
    assert [s["name"] for s in out["stages"]] == ["de", "ipopt"]
    assert out["nfval"] == sum(s["nfval"] for s in out["stages"])
    # text mode: a readable summary
    t = cli_inproc(capsys, "plan", "-e", "3", "--preset", "paper-hybrid", "--objective", "fuel",
                   "--seed", "2")
    assert t.returncode == 0, t.stderr
    assert t.stdout.startswith("experiment exp3, objective fuel, seed 2\nhybrid [paper-hybrid]:")
    assert "nFval" in t.stdout


def test_plan_unknown_backend():
    line = assert_user_error(cli("plan", "-e", "3", "--backend", "nope", "--seed", "1"),
                             "'nope'")
    for name in BACKENDS:
        assert f"'{name}'" in line


def test_plan_unknown_preset(capsys):
    assert_user_error(cli_inproc(capsys, "plan", "-e", "3", "--preset", "nope", "--seed", "1"),
                      "'nope'", "paper-hybrid", "paper-ip", "paper-de")


def test_plan_bad_settings(capsys):
    assert_user_error(cli("plan", "-e", "3", "--backend", "ipopt", "--objective", "fuel",
                          "--seed", "1", "--set", "bogus=1"), "bogus", "tol")
    assert_user_error(cli_inproc(capsys, "plan", "-e", "3", "--backend", "ipopt",
                                 "--set", "tol"), "key=value")
    assert_user_error(cli_inproc(capsys, "plan", "-e", "3", "--backend", "ipopt",
                                 "--set", "max_iter=oops"), "max_iter")
    assert_user_error(cli_inproc(capsys, "plan", "-e", "3"), "--backend")
    assert_user_error(cli_inproc(capsys, "plan", "-e", "3", "--preset", "paper-ip",
                                 "--backend", "snopt"), "paper-ip", "snopt")
    assert_user_error(cli_inproc(capsys, "plan", "-e", "3", "--backend", "ipopt",
                                 "--x0", "0,0,0,0,0,0,99"), "--x0", "outside")


# ---------------------------------------------------------------- run / status / misc
STATUS_ROW = r"^\s+(exp\d)\s+(\S+) objective=fuel\s+(\d+)/(\d+)\s+(.*)$"


def test_run_then_status(study_file, tmp_path, capsys):
    res = tmp_path / "results"
    p = cli_inproc(capsys, "status", str(study_file), "--results", str(res))
    assert p.returncode == 0 and "nothing run yet" in p.stdout

    p = cli("run", str(study_file), "--results", str(res), "--quiet", "--starts", "2")
    assert p.returncode == 0, p.stderr
    assert "8 new runs, 0 already stored" in p.stdout
    assert (res / "clistudy" / "runs.sqlite").exists()
    p = cli("status", str(study_file), "--results", str(res))
    assert p.returncode == 0, p.stderr
    assert "8 runs stored" in p.stdout
    rows = re.findall(STATUS_ROW, p.stdout, re.M)
    assert sorted((e, c) for e, c, *_ in rows) == [
        ("exp1", "fast-hybrid"), ("exp1", "fast-ip"), ("exp3", "fast-hybrid"),
        ("exp3", "fast-ip")]
    assert all((d, n, s.strip()) == ("2", "3", "missing 1") for *_, d, n, s in rows), rows
    assert "environment: python" in p.stdout

    p = cli_inproc(capsys, "run", str(study_file), "--results", str(res), "--quiet",
                   "--experiments", "3")
    assert p.returncode == 0, p.stderr
    assert "2 new runs, 4 already stored" in p.stdout
    p = cli_inproc(capsys, "status", str(study_file), "--results", str(res))
    assert "10 runs stored" in p.stdout
    state = {(e, c): (d, n, s.strip()) for e, c, d, n, s in re.findall(STATUS_ROW, p.stdout,
                                                                        re.M)}
    assert state == {("exp1", "fast-ip"): ("2", "3", "missing 1"),
                     ("exp1", "fast-hybrid"): ("2", "3", "missing 1"),
                     ("exp3", "fast-ip"): ("3", "3", "complete"),
                     ("exp3", "fast-hybrid"): ("3", "3", "complete")}


def test_run_bad_arguments(study_file, tmp_path, capsys):
    res = str(tmp_path / "results")
    assert_user_error(cli("run", "no-such-study", "--results", res), "no-such-study",
                      "paper", "ablation", "backends")
    assert_user_error(cli_inproc(capsys, "status", "no-such-study", "--results", res),
                      "no-such-study")
    assert_user_error(cli_inproc(capsys, "run", str(study_file), "--results", res, "--quiet",
                                 "--experiments", "9"), "exp9", "exp1", "exp3")
    assert_user_error(cli_inproc(capsys, "run", str(study_file), "--results", res, "--quiet",
                                 "--configurations", "nope"), "nope", "fast-ip")
    assert_user_error(cli_inproc(capsys, "run", str(study_file), "--results", res, "--quiet",
                                 "--starts", "4"), "--starts")
    assert_user_error(cli_inproc(capsys, "run", str(study_file), "--results", res, "--quiet",
                                 "--workers", "0"), "--workers")
    bad = tmp_path / "bad.toml"
    bad.write_text('[[experiments]]\nname = "exp1"\nconfigurations = ["paper-ip"]\n')
    assert_user_error(cli_inproc(capsys, "run", str(bad), "--results", res), str(bad),
                      "[study]")
    assert not (Path(res) / "bad").exists()
    # Bad flags are caught before anything is written.
    assert not Path(res).exists() or not any(Path(res).rglob("*.sqlite"))


def test_trailing_comma_in_a_design_is_an_error(capsys):
    assert_user_error(cli_inproc(capsys, "evaluate", "-e", "3", "--design", INFEASIBLE + ","),
                      "--design")


def test_backends_lists_all():
    p = cli("backends")
    assert p.returncode == 0, p.stderr
    names = [ln.split()[0] for ln in p.stdout.strip().splitlines()]
    assert names == BACKENDS


# -------------------------------------------------------------------------- optima
def test_optima_check_recertifies_a_committed_optimum(capsys):
    p = cli_inproc(capsys, "optima", "--check", "-e", "1", "--objectives", "fuel")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "exp1 fuel" in p.stdout and "-> certified" in p.stdout


def test_optima_bad_arguments(capsys):
    assert_user_error(cli_inproc(capsys, "optima", "--objectives", "fuel,speed"), "speed")
    assert_user_error(cli_inproc(capsys, "optima", "--starts", "-1"), "--starts")


def test_plan_reports_the_gap_to_the_reference(capsys):
    p = cli_inproc(capsys, "plan", "-e", "3", "--preset", "paper-ip", "--objective", "fuel",
                   "--seed", "2", "--json")
    out = json.loads(p.stdout)
    assert out["reference_objective"] > 0
    assert out["gap"] == pytest.approx((out["objective"] - out["reference_objective"])
                                       / out["reference_objective"])


def test_optima_adopt_replaces_a_worse_reference(study_file, tmp_path, capsys):
    import dataclasses

    from idto_study.formulations.quality import load_optima
    from idto_study.optima_file import DEFAULT_OPTIMA_FILE
    from idto_study.runners.engine.store import ResultStore
    real = next(o for o in load_optima(DEFAULT_OPTIMA_FILE).entries.values()
                if o.scenario == "exp1" and o.objective_name == "fuel")
    worse = dataclasses.replace(real, objective=real.objective * 1.01, found_by="a worse one")
    ref = load_optima(tmp_path / "optima.json")
    ref.put(worse)
    ref.save()
    with ResultStore(tmp_path / "results" / "clistudy" / "runs.sqlite") as store:
        store.put("k1", {"success": True, "gap": (real.objective - worse.objective)
                         / worse.objective, "reference_key": real.key, "x": real.design,
                         "objective": real.objective}, meta={"study": "clistudy"})
    p = cli_inproc(capsys, "optima", "--adopt", str(study_file), "--results",
                   str(tmp_path / "results"), "--out", str(tmp_path / "optima.json"))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "(adopted)" in p.stdout
    new = load_optima(tmp_path / "optima.json").entries[real.key]
    assert new.certified and new.objective == pytest.approx(real.objective, rel=1e-9)
    assert new.found_by.startswith("adopted from study clistudy")


def test_a_closed_pipe_is_not_an_error(tmp_path):
    """`idto-study presets -v | head -1`: the reader goes away; no traceback, status 0."""
    proc = subprocess.Popen([sys.executable, "-m", "idto_study.cli", "presets", "-v"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # closed before the command writes: every write is a broken pipe
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()


def test_run_and_report_write_only_under_the_current_folder(tmp_path):
    """From an empty folder, `run` and `report` write under it and say where; nothing
    lands in the installed tree."""
    def snapshot():
        # bytecode is Python's, not the tool's: a parallel test may be first to import a module
        return {p: p.stat().st_mtime_ns for d in ("results", "report") for p in (REPO / d).rglob("*")
                if "__pycache__" not in p.parts}
    before = snapshot()
    run = subprocess.run([sys.executable, "-m", "idto_study.cli", "run", "paper", "-e", "3",
                          "--starts", "1", "-c", "paper-ip", "--quiet"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    store = tmp_path / "results" / "paper" / "runs.sqlite"
    assert store.exists() and str(store) in run.stdout
    st = subprocess.run([sys.executable, "-m", "idto_study.cli", "status", "paper", "-e", "3",
                         "--starts", "1", "-c", "paper-ip"], cwd=tmp_path, capture_output=True,
                        text=True, timeout=300)
    assert st.returncode == 0, st.stderr
    rows = [ln.split() for ln in st.stdout.splitlines() if ln.startswith("  exp")]
    assert rows == [["exp3", "paper-ip", "1/1", "complete"]]  # the slice asked for, only
    rep = subprocess.run([sys.executable, "-m", "idto_study.cli", "report", "paper"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert rep.returncode == 0, rep.stderr
    out = tmp_path / "report" / "paper"
    assert (out / "index.html").exists() and str(out) in rep.stdout
    assert snapshot() == before


def test_plan_exits_1_when_the_design_is_infeasible():
    p = cli("plan", "-e", "3", "--backend", "ipopt", "--x0", INFEASIBLE, "--set", "max_iter=1")
    assert p.returncode == 1, p.stderr
    assert "FAILED (infeasible design; solver's own iteration limit reached)" in p.stdout
