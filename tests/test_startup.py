"""A newcomer's first minute: one import name, a parser that answers before anything loads.

The times themselves are in benchmarks/startup-result.json (never asserted here: the
machine is shared); these tests check what makes them short, the modules each path
imports, and show that the detector sees a heavy import where there is one.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from importlib.metadata import version
from pathlib import Path

import pytest

HEAVY = ("numpy", "pandas", "matplotlib", "scipy", "pydrake", "numba")
#: What evaluate and plan need not load (the report's half of the house).
REPORTING = ("pandas", "matplotlib", "scipy.stats")
#: The report's modules that import only the standard library (the output writer, the
#: export formats): the CLI names their errors and flags without loading the rest.
LIGHT_REPORT = {"idto_study.report.atomic", "idto_study.report.stores", "idto_study.report.stores.formats"}

PROBE = textwrap.dedent('''
    import json, sys
    sys.argv = ["idto-study", *json.loads(sys.argv[1])]
    from idto_study.entry import main
    try:
        rc = main()
    except SystemExit as exc:
        rc = exc.code
    sys.stdout.flush()
    print("\\nPROBE " + json.dumps([rc, sorted(sys.modules)]))
''')


def _probe(args: list[str], cwd: Path) -> tuple[int, set[str], str, str]:
    """Run ``idto-study ARGS`` in a fresh interpreter: exit code, modules loaded, out, err."""
    r = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args)], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    head, _, tail = r.stdout.rpartition("\nPROBE ")
    rc, modules = json.loads(tail)
    return rc, set(modules), head, r.stderr


def _roots(modules: set[str], names=HEAVY) -> list[str]:
    return sorted(n for n in names if n in modules)


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["plan", "--help"],
                                  ["--version"], ["run"], ["plan", "-e", "3", "--bogus"]])
def test_help_version_and_a_bad_flag_load_nothing_heavy(tmp_path, args):
    rc, modules, out, err = _probe(args, tmp_path)
    assert rc in (0, 2)
    assert _roots(modules) == [], f"idto-study {' '.join(args)} imported {_roots(modules)}"


def test_the_detector_sees_a_heavy_import(tmp_path):
    """The same probe on a command that solves: numpy and Drake do load (the check can fail)."""
    rc, modules, _, _ = _probe(["evaluate", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14",
                                "--objective", "fuel"], tmp_path)
    assert rc == 0 and {"numpy", "pydrake"} <= modules


@pytest.mark.parametrize("args", [
    ["evaluate", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14", "--objective", "fuel"],
    ["plan", "-e", "3", "--preset", "realtime", "--objective", "fuel", "--json"]])
def test_evaluate_and_plan_load_no_report_module(tmp_path, args):
    rc, modules, out, _ = _probe(args, tmp_path)
    assert rc in (0, 1) and out.strip()
    assert _roots(modules, REPORTING) == []
    report = {m for m in modules if m.startswith("idto_study.report.")}
    assert report <= LIGHT_REPORT, sorted(report - LIGHT_REPORT)


def test_version_prints_the_installed_version(tmp_path):
    r = subprocess.run([sys.executable, "-m", "idto_study", "--version"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"idto-study {version('idto-study')}"


@pytest.mark.parametrize("args, says", [
    (["run"], "the following arguments are required: study"),
    (["plan", "-e", "3", "--bogus"], "unrecognized arguments: --bogus"),
    (["nosuchcommand"], "invalid choice: 'nosuchcommand'"),
    (["run", "paper", "--executor", "mpi"], "invalid choice: 'mpi'")])
def test_a_bad_flag_is_one_line_with_the_fix(tmp_path, args, says):
    r = subprocess.run([sys.executable, "-m", "idto_study", *args], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert says in lines[0] and "fix: see 'idto-study" in lines[0] and "usage:" not in r.stderr


def test_one_import_name(tmp_path):
    """From an empty folder only ``idto_study`` imports; the parts are its subpackages
    (without PYTHONPATH, which another test module may have set for its fault plugins)."""
    import os
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = ("import importlib, json\n"
            "out = {}\n"
            "for name in ('report', 'study', 'runners', 'formulations', 'idto_study',\n"
            "             'idto_study.report', 'idto_study.runners', 'idto_study.formulations'):\n"
            "    try:\n        importlib.import_module(name); out[name] = True\n"
            "    except ModuleNotFoundError:\n        out[name] = False\n"
            "print(json.dumps(out))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120, env=env)
    found = json.loads(r.stdout)
    assert [n for n, ok in found.items() if ok] == ["idto_study", "idto_study.report",
                                                    "idto_study.runners", "idto_study.formulations"]


def test_importing_the_api_keeps_the_plotting_backend(tmp_path):
    code = ("import matplotlib\nmatplotlib.use('svg')\n"
            "from idto_study import api\nprint(matplotlib.get_backend())")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "svg", r.stderr


@pytest.mark.slow
def test_the_api_example_runs_twice_beside_the_folders_it_writes(tmp_path):
    """docs/api.md's slice, from a folder that holds ./report/ and ./study/: the report
    the first run writes (./report/paper/) cannot shadow the library on the second."""
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "notes.txt").write_text("a user's own folder\n")
    code = textwrap.dedent('''
        from idto_study import api
        sl = api.Slice(experiments=["exp3"], configurations=["paper-ip"], starts=1)
        done = api.run("paper", sl, api.RunOptions(workers=1), results="results")
        info = api.report("paper", results="results", out="report/paper")
        print(done.summary.done, done.summary.skipped, info["n_runs"])
    ''')
    said = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        said.append(r.stdout.split())
        assert (tmp_path / "report" / "paper" / "report.md").is_file()
    assert said == [["1", "0", "1"], ["0", "1", "1"]]  # the second resumed: nothing re-run
