"""The house rules, checked: the layer contracts of ``pyproject.toml`` (import-linter) and
the lint (ruff). Each check is also shown to fail on a violation, so it cannot pass
vacuously."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=300)


#: The repository's part that each subpackage of ``idto_study`` is installed from
#: (pyproject's package-dir): ``study/`` is the package itself.
PARTS = {"": "study", "formulations": "formulations", "runners": "runners", "report": "report"}


def wheel_layout(root: Path) -> Path:
    """The package as a wheel installs it (``root/idto_study/...``), copied from the parts.

    import-linter finds a package's modules by walking its one folder, and the editable
    install maps ``idto_study.report`` to ``report/`` beside ``study/``: it would see only
    the study floor. A copy in the installed shape lets it see every module."""
    import shutil
    for sub, part in PARTS.items():
        dest = root / "idto_study" / sub
        for src in (REPO / part).rglob("*.py"):
            rel = src.relative_to(REPO / part)
            if sub == "" and len(rel.parts) > 1 and rel.parts[0] in PARTS:
                continue
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return root


def test_the_layer_contracts_hold(tmp_path):
    import os
    env = {**os.environ, "PYTHONPATH": str(wheel_layout(tmp_path))}
    r = subprocess.run([str(BIN / "lint-imports"), str(REPO / "pyproject.toml"), "--no-cache"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    import re
    analysed = int(re.search(r"Analyzed (\d+) files", r.stdout).group(1))
    assert analysed >= 90 and "0 broken" in r.stdout, r.stdout  # every module, not one floor
    assert "broken" not in r.stdout.lower().replace("0 broken", "")


def test_the_layer_check_fails_on_an_upward_import(tmp_path):
    (tmp_path / "low").mkdir()
    (tmp_path / "high").mkdir()
    (tmp_path / "high" / "__init__.py").write_text("")
    (tmp_path / "low" / "__init__.py").write_text("import high  # upward: forbidden\n")
    (tmp_path / "pyproject.toml").write_text(textwrap.dedent('''
        [tool.importlinter]
        root_packages = ["low", "high"]

        [[tool.importlinter.contracts]]
        name = "high above low"
        type = "layers"
        layers = ["high", "low"]
    '''))
    r = _run([str(BIN / "lint-imports")], tmp_path)
    assert r.returncode != 0 and "low -> high" in r.stdout, r.stdout + r.stderr


def test_ruff_finds_no_lint_error():
    r = _run([sys.executable, "-m", "ruff", "check", "."], REPO)
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_fails_on_a_lint_error(tmp_path):
    (tmp_path / "bad.py").write_text("import os\n")  # unused import: F401
    r = _run([sys.executable, "-m", "ruff", "check", "--config", str(REPO / "pyproject.toml"),
              str(tmp_path / "bad.py")], tmp_path)
    assert r.returncode != 0 and "F401" in r.stdout, r.stdout + r.stderr


# ------------------------------------------------------------------ the house, second pass
PACKAGES = ("formulations", "runners", "report", "study")


def _modules(folders=PACKAGES) -> list[Path]:
    return [p for d in folders for p in sorted((REPO / d).rglob("*.py"))]


def private_imports(files: list[Path]) -> list[str]:
    """``from pkg.module import _name`` of a project module: another module's private name."""
    import ast
    bad = []
    for p in files:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module \
                    and node.module.split(".")[0] == "idto_study":
                bad += [f"{p.name}:{node.lineno} {node.module}.{a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    return bad


def test_no_module_imports_another_modules_private_name(tmp_path):
    files = _modules((*PACKAGES, "tests", "benchmarks"))
    assert private_imports(files) == []
    bad = tmp_path / "bad.py"
    bad.write_text("from idto_study.report.figures.study import _hidden\n")
    assert private_imports([bad]) == ["bad.py:1 idto_study.report.figures.study._hidden"]


def test_every_module_says_what_its_room_is_for():
    import ast
    missing = [str(p.relative_to(REPO)) for p in _modules()
               if p.name != "__init__.py" and not ast.get_docstring(ast.parse(p.read_text()))]
    assert missing == []


def test_one_loop_puts_tasks_into_a_store():
    """Only the engine (runners/engine/loop.py) calls ``store.put``: every study kind runs
    on it (grep finds no second loop over tasks that puts into a store)."""
    import ast
    callers = set()
    for p in _modules():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr == "put" and isinstance(node.func.value, ast.Name) \
                    and "store" in node.func.value.id:
                callers.add(str(p.relative_to(REPO)))
    assert callers == {"runners/engine/loop.py"}


def test_the_cli_is_thin_and_the_readme_a_front_page():
    assert len((REPO / "study" / "cli.py").read_text().splitlines()) < 350
    assert len((REPO / "README.md").read_text().splitlines()) <= 250


def test_the_study_commands_dispatch_on_one_table_of_kinds():
    """``idto_study.api`` is a package of small modules, and its study commands name the
    three study kinds in one table (``studies.Kind``), not in an ``isinstance`` ladder per
    command."""
    import ast
    ladder = []
    for p in sorted((REPO / "study" / "api").glob("*.py")):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance" \
                    and len(node.args) == 2 and isinstance(node.args[1], ast.Name) \
                    and node.args[1].id in ("Study", "MissionStudy", "PeersStudy"):
                ladder.append(f"{p.name}:{node.lineno}")
    assert ladder == []
    assert max(len(p.read_text().splitlines()) for p in (REPO / "study" / "api").glob("*.py")) < 500
