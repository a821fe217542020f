"""The rooms of ``report/`` (docs/contributing.md, "Where a part of the report goes"),
checked by searching the package's syntax trees: one reader of a store, one way to
publish a page, one home of intervals, no pyplot, small modules, no module that both
draws and reads a store, one public name per meaning; and the caller's matplotlib
backend left alone by a report build."""
from __future__ import annotations

import ast
import os
import sqlite3
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REPORT = REPO / "report"
ROOMS = ("stores", "stats", "text", "figures", "pages")


def _modules() -> dict[str, ast.Module]:
    return {str(p.relative_to(REPO)): ast.parse(p.read_text()) for p in sorted(REPORT.rglob("*.py"))
            if "reference" not in p.parts}


def _calls(tree: ast.Module, name: str) -> bool:
    """Whether ``tree`` calls ``name(...)`` or ``x.name(...)``."""
    return any(isinstance(n, ast.Call) and (getattr(n.func, "id", None) == name
                                           or getattr(n.func, "attr", None) == name)
               for n in ast.walk(tree))


def _imports(tree: ast.Module) -> set[str]:
    out = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom) and n.module:
            out |= {n.module} | {f"{n.module}.{a.name}" for a in n.names}
    return out


def test_only_the_stores_room_opens_a_store():
    openers = {m for m, t in _modules().items() if _calls(t, "ResultStore")}
    assert openers == {"report/stores/read.py"}


def test_only_publish_builds_moves_and_indexes_a_page():
    for name in ("building", "relocate", "write_site"):
        callers = {m for m, t in _modules().items() if _calls(t, name)}
        callers.discard("report/atomic.py")  # relocate's own recursion, where it is defined
        assert callers == {"report/pages/publish.py"}, name


def test_intervals_are_computed_in_one_module():
    """A bootstrap or a quantile of a distribution (an interval's bound) only in
    ``stats/intervals.py``."""
    for name in ("bootstrap", "ppf", "proportion_ci"):
        callers = {m for m, t in _modules().items() if _calls(t, name)}
        assert callers <= {"report/stats/intervals.py"}, (name, callers)


def test_no_pyplot_and_no_backend_change_anywhere():
    files = [p for d in ("formulations", "runners", "report", "study") for p in (REPO / d).rglob("*.py")
             if "reference" not in p.parts]
    for p in files:
        tree = ast.parse(p.read_text())
        assert not any(i.startswith("matplotlib.pyplot") for i in _imports(tree)), p
        assert not any(isinstance(n, ast.Call) and getattr(n.func, "attr", None) == "use"
                       and getattr(n.func.value, "id", None) == "matplotlib"
                       for n in ast.walk(tree)), p


def test_matplotlib_only_in_the_figures_room_and_never_beside_a_store_reader():
    for m, t in _modules().items():
        imports = _imports(t)
        draws = any(i == "matplotlib" or i.startswith("matplotlib.") for i in imports)
        reads = any(i.startswith("idto_study.report.stores.read") or i.endswith("ResultStore")
                    for i in imports)
        assert not draws or m.startswith("report/figures/"), m
        assert not (draws and reads), m


def test_no_module_of_the_report_is_over_500_lines():
    long = {m: n for m in _modules() if (n := len((REPO / m).read_text().splitlines())) > 500}
    assert long == {}


def test_no_two_rooms_share_a_public_function_name():
    where = defaultdict(set)
    for m, t in _modules().items():
        room = Path(m).parts[1] if len(Path(m).parts) > 2 else "report"
        for n in t.body:
            if isinstance(n, ast.FunctionDef) and not n.name.startswith("_"):
                where[n.name].add(room)
    shared = {name: rooms for name, rooms in where.items() if len(rooms) > 1}
    assert shared == {}


def test_every_room_is_a_package_the_wheel_installs():
    import tomllib
    packages = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    for room in ROOMS:
        assert (REPORT / room / "__init__.py").is_file()
        assert f"idto_study.report.{room}" in packages


@pytest.mark.slow
def test_a_mission_report_leaves_the_callers_backend_alone(tmp_path):
    store = REPO / "results" / "reference" / "mission"
    code = ("import matplotlib; matplotlib.use('svg'); from idto_study import api; "
            f"api.report('mission', results={str(store.parent)!r}, out={str(tmp_path / 'm')!r}); "
            "print(matplotlib.get_backend())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "svg"
    assert (tmp_path / "m" / "mission_success.png").is_file()


def test_an_empty_peers_store_is_nothing_to_report(tmp_path):
    """The peers study's empty store gives the one-line "nothing to report" of every kind
    (exit 2), not a traceback."""
    from idto_study.runners.engine.store import ResultStore
    (tmp_path / "peers").mkdir()
    with ResultStore(tmp_path / "peers" / "runs.sqlite"):
        pass
    assert sqlite3.connect(tmp_path / "peers" / "runs.sqlite").execute(
        "select count(*) from sqlite_master").fetchone()[0] > 0
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    r = subprocess.run([sys.executable, "-m", "idto_study", "report", "peers", "--results",
                        str(tmp_path), "--out", str(tmp_path / "out")], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path, env=env)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds no solves: nothing to report" in lines[0], r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()


#: Dotted names in the package's text that are not module paths (a file, the site's mark).
_NOT_PATHS = {"report.md", "report.site"}


def _resolves(dotted: str) -> bool:
    import importlib
    parts = ("idto_study." + dotted.removeprefix("idto_study.")).split(".")
    for i in range(len(parts), 1, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_module_path_the_package_cites_exists():
    """A docstring or a page that names ``report.x.y`` (or ``runners.``, ``formulations.``)
    names something importable: a cited module that moved or never existed is caught here
    (the report once cited ``report.findings_figures``)."""
    import re
    cited = re.compile(r"(?<![\w/.])((?:idto_study\.)?(?:report|runners|formulations)"
                       r"(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")
    missing = set()
    for part in ("report", "runners", "formulations", "study"):
        for p in sorted((REPO / part).rglob("*.py")):
            if "reference" in p.parts:
                continue
            for name in cited.findall(p.read_text()):
                if name not in _NOT_PATHS and not _resolves(name):
                    missing.add(f"{p.relative_to(REPO)}: {name}")
    assert not missing, sorted(missing)
