"""The solver author's path in one file: a third-party optimiser (CMA-ES, the ``cma``
package) added as a user would, from docs/contributing.md alone.

The plugin is ``tests/data/cma_backend.py``, copied into a folder of the user's; the
commands run as the user runs them, the ``idto-study`` script in that folder with no
``PYTHONPATH``: ``backends``, ``plan`` and ``check-backend`` with ``--plugins FILE``, a
study file that names the module beside it in ``plugins``, and ``IDTO_STUDY_PLUGINS``.
The tests that need cma skip, saying so, where it is not installed; the rest (a broken
plugin, the reference rules, a study's missing problem file) run anyway.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from idto_study import api
from idto_study.formulations.problem import ConfigError
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.backends.conformance import CHECKS
from idto_study.runners.backends.plugins import PluginError, import_plugin, resolve
from idto_study.study_file import load_study

PLUGIN = Path(__file__).with_name("data") / "cma_backend.py"
SCRIPT = Path(sys.executable).with_name("idto-study")


@pytest.fixture
def user(tmp_path) -> Path:
    """The user's folder, holding the CMA-ES plugin (skips if cma is not installed)."""
    pytest.importorskip("cma", reason="the CMA-ES plugin tests need the cma package: "
                                      "pip install 'cma>=4.0' (it is in the test extra)")
    folder = tmp_path / "user"
    folder.mkdir()
    (folder / PLUGIN.name).write_text(PLUGIN.read_text())
    return folder


def _cli(args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """``idto-study ARGS`` in ``cwd``, as a user runs it: the installed script, no PYTHONPATH."""
    environ = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "IDTO_STUDY_PLUGINS")}
    command = [str(SCRIPT)] if SCRIPT.is_file() else [sys.executable, "-m", "idto_study.cli"]
    return subprocess.run([*command, *args], cwd=cwd, env={**environ, **env}, capture_output=True,
                          text=True, timeout=600)


def _one_line_error(p: subprocess.CompletedProcess, *parts: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "-- fix:" in lines[0], p.stderr
    for part in parts:
        assert part in lines[0], (part, lines[0])


def _records(store: Path) -> list[dict]:
    with sqlite3.connect(store) as con:
        return [json.loads(r) for (r,) in con.execute("SELECT record FROM runs ORDER BY seq")]


def _study(folder: Path, name: str, plugins: str = "") -> Path:
    """A tiny study of the CMA-ES backend: Exp 1, two starts, 600 evaluations each."""
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(f'''
        [study]
        name = "{name}"
        starts = 2
        lhs_seed = 3
        {plugins}

        [presets.cma]
        backend = "cma-es"
        max_evaluations = 600

        [[experiments]]
        name = "exp1"
        configurations = ["cma"]
    '''))
    return path


# ------------------------------------------------------------------ with cma
def test_backends_lists_a_plugin_file_with_each_settings_type_and_range(user):
    p = _cli(["backends", "-v", "--plugins", PLUGIN.name], user)
    assert p.returncode == 0, p.stderr
    assert re.search(r"^cma-es\s+available\s+CMA-ES", p.stdout, re.M), p.stdout
    assert re.search(r"popsize\s+= 12\s+int in \[4, 2000\]\s+designs per generation", p.stdout)
    assert re.search(r"sigma0\s+= 0\.25\s+float in \[1e-06, 1\]", p.stdout)
    settings = [ln for ln in p.stdout.splitlines() if ln.startswith("    ")]
    assert len(settings) > 20
    assert all(re.search(r"= .*\s(int|float|str|bool|dict)\b", ln) for ln in settings), settings


def test_plan_takes_the_plugin_file_and_without_it_names_the_option(user):
    p = _cli(["plan", "-e", "1", "--backend", "cma-es", "--plugins", PLUGIN.name, "--json"], user)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["backend"] == "cma-es" and doc["success"] and doc["status"] == "feasible_not_optimal"
    assert doc["nfval"] == 1200 and doc["t_calc"] < 10  # 100 generations of 12, in seconds
    bare = _cli(["plan", "-e", "1", "--backend", "cma-es"], user)
    _one_line_error(bare, "unknown backend 'cma-es'", "--plugins", "IDTO_STUDY_PLUGINS")


def test_a_study_file_runs_the_module_beside_it_and_an_edit_is_noticed(user, tmp_path):
    """``plugins = ["cma_backend"]`` is found beside the study file, by the parent and by
    its spawned worker, from another folder; the plugin's source hash is stored with each
    run, and an edit without a version bump is warned about, then re-run on request."""
    _study(user, "cmatoy", 'plugins = ["cma_backend"]')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    run = _cli(["run", str(user / "cmatoy.toml"), "--quiet", "--workers", "1"], elsewhere)
    assert run.returncode == 0, run.stderr
    store = elsewhere / "results" / "cmatoy" / "runs.sqlite"
    source = hashlib.sha256((user / PLUGIN.name).read_bytes()).hexdigest()[:16]
    recs = _records(store)
    assert [r["backend"] for r in recs] == ["cma-es"] * 2
    assert all(r["nfval"] <= 600 and r["backend_source"] == source for r in recs)
    assert all(r["success"] and r["dense"]["feasible"] for r in recs)  # the strict design
    with (user / PLUGIN.name).open("a") as fh:
        fh.write("# an edit, version not bumped\n")
    again = _cli(["run", str(user / "cmatoy.toml"), "--quiet", "--workers", "1"], elsewhere)
    assert again.returncode == 0, again.stderr
    warning, = [ln for ln in again.stderr.splitlines() if "warning" in ln]
    assert "2 stored runs of backend cma-es" in warning and "cma_backend.py" in warning
    assert "CMAES.version" in warning and "--rerun-changed" in warning
    assert "0 new runs, 2 already stored" in again.stdout  # kept, not re-run silently
    rerun = _cli(["run", str(user / "cmatoy.toml"), "--quiet", "--workers", "1",
                  "--rerun-changed"], elsewhere)
    assert rerun.returncode == 0 and "2 re-run" in rerun.stdout, rerun.stdout + rerun.stderr
    new = hashlib.sha256((user / PLUGIN.name).read_bytes()).hexdigest()[:16]
    assert {r["backend_source"] for r in _records(store)} == {new} != {source}


def test_the_environment_variable_and_the_option_reach_the_workers(user):
    """A study file that names no plugin: ``IDTO_STUDY_PLUGINS`` gives ``run`` (and its
    worker) the backend, ``--plugins`` gives it to ``status``; without either, refused."""
    _study(user, "plain")
    refused = _cli(["status", "plain.toml"], user)
    _one_line_error(refused, "plain.toml", "unknown backend 'cma-es'", "--plugins")
    run = _cli(["run", "plain.toml", "--quiet", "--workers", "1", "--starts", "1"], user,
               IDTO_STUDY_PLUGINS=PLUGIN.name)
    assert run.returncode == 0, run.stderr
    assert [r["backend"] for r in _records(user / "results" / "plain" / "runs.sqlite")] == ["cma-es"]
    status = _cli(["status", "plain.toml", "--plugins", PLUGIN.name], user)
    assert status.returncode == 0, status.stderr
    assert re.search(r"exp1\s+cma\s+1/2", status.stdout), status.stdout


def test_check_backend_passes_the_plugin_and_fails_one_that_passes_seed_0_to_cma(user):
    p = _cli(["check-backend", "cma-es", "--plugins", PLUGIN.name], user)
    assert p.returncode == 0, p.stdout + p.stderr
    lines = [ln for ln in p.stdout.splitlines() if re.match(r"(PASS|FAIL|SKIP) ", ln)]
    assert [ln[6:20].strip() for ln in lines] == list(CHECKS)
    assert all(ln.startswith("PASS") for ln in lines), p.stdout  # nothing skipped either
    # The same file without the seed mapping: cma reads seed 0 as "the clock".
    naive = PLUGIN.read_text().replace('"seed": cma_seed(seed)', '"seed": seed')
    (user / "naive_cma.py").write_text(naive.replace('name = "cma-es"', 'name = "cma-naive"'))
    bad = _cli(["check-backend", "cma-naive", "--plugins", "naive_cma.py"], user)
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert re.search(r"^FAIL  seeds .*seed 0 gave two different runs.*seed % \(2\*\*32 - 1\) \+ 1",
                     bad.stdout, re.M), bad.stdout
    assert "failed: seeds" in bad.stdout


# ------------------------------------------------------------------ without cma
def test_a_broken_plugin_file_exits_2_in_one_line(tmp_path):
    (tmp_path / "broken_backend.py").write_text("import numpy as np\nx = (\n")
    p = _cli(["backends", "--plugins", "broken_backend.py"], tmp_path)
    _one_line_error(p, "--plugins", "broken_backend.py", "SyntaxError", "line 2")
    missing = _cli(["plan", "-e", "1", "-b", "de", "--plugins", "nowhere.py"], tmp_path)
    _one_line_error(missing, "--plugins", "no such file", "nowhere.py")


@pytest.mark.parametrize("source, cause, fix", [
    ("import not_installed_lib_4711\n", "ModuleNotFoundError: No module named "
     "'not_installed_lib_4711'", "install the package that provides 'not_installed_lib_4711'"),
    ("raise RuntimeError('boom\\nsecond line')\n", "RuntimeError: boom", "shows the whole traceback"),
], ids=["a-missing-library", "an-exception"])
def test_a_plugin_that_raises_is_named_with_its_cause_and_the_fix(tmp_path, monkeypatch, source,
                                                                 cause, fix):
    monkeypatch.chdir(tmp_path)
    name = "raising_plugin.py"  # each case's own file (a file is loaded from exactly itself)
    (tmp_path / name).write_text(source)
    with pytest.raises(api.UsageError) as err:
        api.use_plugins(name)
    text = str(err.value)
    assert "\n" not in text and text.startswith("--plugins: plugin ")
    assert name in text and cause in text and fix in text, text


def test_references_mean_the_same_file_in_every_process(tmp_path):
    """A module beside the base folder becomes its path; a package's module, its file; a
    name found nowhere stays a name (the Python path's); a file clashing with an installed
    module is refused."""
    (tmp_path / "mine.py").write_text("VALUE = 1\n")
    pkg = tmp_path / "plugpkg_4711"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "backends.py").write_text("VALUE = 2\n")
    assert resolve("mine", tmp_path, "here") == str(tmp_path / "mine.py")
    assert resolve("plugpkg_4711.backends", tmp_path, "here") == str(pkg / "backends.py")
    assert resolve("./plugpkg_4711", tmp_path, "here") == str(pkg)
    assert resolve("numpy.linalg", tmp_path, "here") == "numpy.linalg"
    assert import_plugin(str(pkg / "backends.py")) == "plugpkg_4711.backends"
    assert sys.modules["plugpkg_4711.backends"].VALUE == 2
    for taken in ("json", "tabnanny"):  # imported already; installed, not imported
        (tmp_path / f"{taken}.py").write_text("")
        with pytest.raises(PluginError, match=rf"the module name '{taken}' is taken by .* rename "
                                              rf"{taken}\.py"):
            import_plugin(resolve(f"{taken}.py", tmp_path, "here"), "here")
    for bad, why in (("missing.py", "no such file"), ("not a-name", "neither a module name")):
        with pytest.raises(PluginError, match=why):
            resolve(bad, tmp_path, "here")


def test_a_study_plugins_module_that_is_nowhere_is_refused(tmp_path):
    _study(tmp_path, "lost", 'plugins = ["no_such_plugin_4711"]')
    with pytest.raises(ConfigError, match=r"lost\.toml: study\.plugins: plugin 'no_such_plugin_4711'"
                                          r": no such module .* -- fix:"):
        load_study(tmp_path / "lost.toml")


def test_a_study_that_names_a_missing_problem_file_is_refused(tmp_path):
    study = _study(tmp_path, "named")
    text = study.read_text().replace("starts = 2", 'starts = 2\nproblem = "problem.toml"')
    study.write_text(text.replace('backend = "cma-es"', 'backend = "de"'))
    with pytest.raises(ConfigError) as err:
        load_study(study)
    msg = str(err.value)
    assert msg.startswith(f"{study}: study.problem: 'problem.toml'") and "\n" not in msg
    assert str(DEFAULT_PROBLEM_FILE) in msg and "-- fix:" in msg
    # beside the study file it is that file; left out, the packaged one
    (tmp_path / "problem.toml").write_text(DEFAULT_PROBLEM_FILE.read_text())
    assert load_study(study).problem_file.path == tmp_path / "problem.toml"
    study.write_text(text.replace('backend = "cma-es"', 'backend = "de"')
                     .replace('problem = "problem.toml"\n', ""))
    (tmp_path / "problem.toml").unlink()
    assert load_study(study).problem_file.path == DEFAULT_PROBLEM_FILE


@pytest.mark.parametrize("name", ["paper", "paper-fuel", "backends", "mission", "peers"])
def test_the_packaged_studies_find_the_problem_beside_them(name):
    """``problem = "problem.toml"`` (or none) in a packaged study is the packaged file."""
    st = api.load(name)
    if hasattr(st, "problem_file"):
        assert st.problem_file.path == DEFAULT_PROBLEM_FILE
