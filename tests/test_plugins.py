"""Backends from outside this package: an installed distribution's entry point, a study
file's ``plugins`` list, and a backend that refuses a program with a reason.

The external package is a real wheel, built here by hand (a zip with its dist-info) and
installed with pip into a folder of the test's own, which the CLI subprocesses see on
``PYTHONPATH``; nothing is installed into the test environment itself.
"""
from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from idto_study.formulations.problem import ConfigError
from idto_study.problem_file import load_problem
from idto_study.runners.backends import base as backend_mod
from idto_study.runners.backends.base import Backend, Param, register
from idto_study.runners.backends.solve import solve
from idto_study.study_file import load_study

#: A random-search backend: the smallest honest optimiser (seeded, counted, judged).
TOY_SOURCE = textwrap.dedent('''
    """A toy random-search backend, packaged outside idto-study."""
    import numpy as np

    from idto_study.runners.backends.base import Backend, Outcome, Param
    from idto_study.runners.backends.result import Status


    class RandomSearch(Backend):
        name = "toy-random-search"
        description = "uniform random search (external plugin test)"
        stochastic = True
        parameters = {"samples": Param(30, "designs drawn", int)}

        def run(self, pp, x0, settings, *, seed, budget):
            rng = np.random.default_rng(seed)
            pp.evaluator.batch(rng.uniform(pp.lower, pp.upper, (settings["samples"], pp.lower.size)))
            best = pp.evaluator.best.x
            return Outcome(x0 if best is None else best, "done", Status.FEASIBLE_NOT_OPTIMAL)
''')


def _wheel(folder: Path, module: str = "idto_toy_backend") -> Path:
    """A pure-Python wheel declaring the backend in the ``idto_study.backends`` group."""
    dist = f"{module}-0.1.dist-info"
    files = {
        f"{module}/__init__.py": TOY_SOURCE,
        f"{dist}/METADATA": f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n",
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: hand\nRoot-Is-Purelib: true\n"
                         "Tag: py3-none-any\n",
        f"{dist}/entry_points.txt": f"[idto_study.backends]\ntoy = {module}:RandomSearch\n",
    }
    files[f"{dist}/RECORD"] = "".join(f"{name},,\n" for name in files) + f"{dist}/RECORD,,\n"
    path = folder / f"{module}-0.1-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as zf:
        for name, text in files.items():
            zf.writestr(name, text)
    return path


def _study(folder: Path, backend: str = "toy-random-search", plugins: str = "") -> Path:
    path = folder / "toy.toml"
    path.write_text(textwrap.dedent(f'''
        [study]
        name = "toy"
        starts = 2
        lhs_seed = 3
        {plugins}

        [presets.toy]
        backend = "{backend}"
        settings = {{ samples = 25 }}

        [[experiments]]
        name = "exp3"
        configurations = ["toy"]
    '''))
    return path


def _cli(args: list[str], cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(pythonpath), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def _records(store: Path) -> list[dict]:
    with sqlite3.connect(store) as con:
        return [json.loads(r) for (r,) in con.execute("SELECT record FROM runs ORDER BY seq")]


def test_an_installed_backend_runs_a_study_from_the_users_folder(tmp_path):
    site, work = tmp_path / "site", tmp_path / "work"
    work.mkdir()
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index",
                          "--quiet", "--target", str(site), str(_wheel(tmp_path))],
                         capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stderr
    listed = _cli(["backends"], work, site)
    assert listed.returncode == 0, listed.stderr
    assert "toy-random-search" in listed.stdout
    _study(work)
    before = {p for p in tmp_path.rglob("*") if p.is_file()}
    run = _cli(["run", "toy", "--quiet"], work, site)  # the study file in the current folder
    assert run.returncode == 0, run.stderr
    store = work / "results" / "toy" / "runs.sqlite"
    assert str(store) in run.stdout  # it says where
    recs = _records(store)
    assert len(recs) == 2
    prob = load_problem().problem("exp3")
    lo, hi = np.asarray(prob.bounds.lower), np.asarray(prob.bounds.upper)
    for r in recs:
        assert r["backend"] == "toy-random-search" and r["nfval"] == 25
        assert r["status"] in ("feasible_not_optimal", "infeasible")
        assert np.all((np.asarray(r["x"]) >= lo) & (np.asarray(r["x"]) <= hi))
    written = {p for p in tmp_path.rglob("*") if p.is_file()} - before
    assert written and all(work in p.parents for p in written), sorted(map(str, written))


def test_a_study_files_plugins_list_imports_the_module(tmp_path):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "toy_listed.py").write_text(TOY_SOURCE.replace("toy-random-search", "toy-listed")
                                        + "\nfrom idto_study.runners.backends.base import register\n"
                                          "register(RandomSearch)\n")
    work = tmp_path / "work"
    work.mkdir()
    _study(work, backend="toy-listed", plugins='plugins = ["toy_listed"]')
    run = _cli(["run", "toy.toml", "--quiet", "--workers", "2"], work, mods)
    assert run.returncode == 0, run.stderr
    recs = _records(work / "results" / "toy" / "runs.sqlite")
    assert [r["backend"] for r in recs] == ["toy-listed"] * 2  # spawned workers found it too
    # a module that does not exist: exit 2, one line naming the file and the field
    _study(work, backend="toy-listed", plugins='plugins = ["no_such_plugin_module"]')
    bad = _cli(["run", "toy.toml", "--quiet"], work, mods)
    assert bad.returncode == 2
    assert len(bad.stderr.strip().splitlines()) == 1
    assert "study.plugins" in bad.stderr and "toy.toml" in bad.stderr


def test_a_backend_without_a_plugin_is_refused_before_any_run(tmp_path):
    with pytest.raises(ConfigError, match=r"presets\.toy: unknown backend 'toy-nowhere'"):
        load_study(_study(tmp_path, backend="toy-nowhere"))


@pytest.fixture
def refusing_backend():
    @register
    class Refusing(Backend):
        name = "test-refusing"
        description = "serves programs with at most 5 constraints (test only)"
        parameters = {"max_constraints": Param(5, "largest constraint vector served", int)}

        def unsupported(self, pp):
            m = len(pp.model.program_constraint_names)
            return (f"{m} constraints; this backend serves at most 5" if m > 5 else None)

        def run(self, pp, x0, settings, *, seed, budget):
            raise AssertionError("a refused program must not be attempted")
    yield Refusing.name
    backend_mod._REGISTRY.pop(Refusing.name, None)


def test_a_backend_refuses_a_program_it_cannot_serve_with_a_reason(refusing_backend):
    r = solve(load_problem().problem("exp3"), refusing_backend, x0=None, seed=0)
    assert r.status == "unsupported" and not r.success
    assert "constraints; this backend serves at most 5" in r.message
    assert r.nfval == 0


def test_registering_a_taken_name_is_refused():
    class Impostor(Backend):
        name = "ipopt"

    backend_mod.load_plugins()
    with pytest.raises(ValueError, match="taken"):
        register(Impostor)
    with pytest.raises(TypeError, match="not a Backend"):
        register(object)  # type: ignore[arg-type]
