"""Commands a newcomer drives (issue 39): ``compare`` two stores by the agreement rule of
``reproduce``, ``run --dry-run`` / ``reproduce --dry-run``, the export's provenance and
dense-judge columns, and a run whose executor cannot start making no store.

Each command runs as printed (``python -m idto_study.cli``), on copies of committed
stores or one fresh run in ``tmp_path``; nothing under results/reference is written
(its bytes are checked).
"""
from __future__ import annotations

import hashlib
import importlib.util
import shutil
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from idto_study.cli import main
from idto_study.dry_run import STARTUP
from idto_study.report.stores.export import COLUMNS, RUN_COLUMNS
from idto_study.runners.engine.store import ResultStore

REPO = Path(__file__).resolve().parent.parent
REFERENCE = REPO / "results" / "reference"
PAPER = REFERENCE / "paper" / "runs.sqlite"


def cli(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def one_error(p: subprocess.CompletedProcess, *needles: str) -> None:
    """Exit 2 with one line on stderr naming the problem (no traceback)."""
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def files_under(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*")}


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> Path:
    """A results root holding one fresh run: paper, Exp 3, paper-ip, start 0 (in process)."""
    root = tmp_path_factory.mktemp("fresh")
    p = cli(root, "run", "paper", "-e", "3", "-c", "paper-ip", "--starts", "1", "--executor",
            "inline", "--quiet", "--results", str(root / "results"))
    assert p.returncode == 0, p.stderr
    return root / "results"


# ------------------------------------------------------------------ compare
def test_compare_agrees_with_a_copy_and_differs_from_a_changed_one(tmp_path):
    before = digest(PAPER)
    copy = tmp_path / "mine" / "paper" / "runs.sqlite"
    copy.parent.mkdir(parents=True)
    shutil.copy(PAPER, copy)
    p = cli(tmp_path, "compare", "paper", "--results", str(tmp_path / "mine"))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "15 of 15 cells agree" in p.stdout and "bit-identical" in p.stdout
    assert p.stdout.rstrip().endswith("verdict: the stores agree")
    # one run's nFval moved by one: that cell differs, the command exits 1
    with sqlite3.connect(copy) as db:
        (key,) = db.execute("SELECT key FROM runs WHERE experiment = 'exp3' AND configuration "
                            "= 'paper-ip' ORDER BY seq LIMIT 1").fetchone()
        db.execute("UPDATE runs SET record = json_set(record, '$.nfval', "
                   "json_extract(record, '$.nfval') + 1) WHERE key = ?", (key,))
    db.close()
    p = cli(tmp_path, "compare", str(copy.parent), str(REFERENCE / "paper"))
    assert p.returncode == 1, p.stdout + p.stderr
    row = next(ln for ln in p.stdout.splitlines() if "exp3" in ln and "paper-ip" in ln)
    assert "differs" in row and "1 of 100 runs" in row
    assert "14 of 15 cells agree" in p.stdout and "verdict: the stores differ" in p.stdout
    assert digest(PAPER) == before  # compare reads, never writes


def test_compare_a_fresh_run_against_the_committed_reference(fresh, tmp_path):
    """The natural use: a run of one's own against the committed runs of its study (the
    same keys): the first form with its defaults, and the page with --out."""
    p = cli(tmp_path, "compare", "paper", "--results", str(fresh), "--out", str(tmp_path / "cmp"))
    assert p.returncode in (0, 1), p.stderr  # bit for bit here, statistics on another CPU
    assert "1 run in common; 1205 only in the reference (not compared)" in p.stdout
    row = next(ln for ln in p.stdout.splitlines() if "paper-ip" in ln)
    assert row.split()[:3] == ["exp3", "paper-ip", "1"]
    assert (p.returncode == 0) == ("verdict: the stores agree" in p.stdout)
    agreement = pd.read_csv(tmp_path / "cmp" / "agreement.csv")
    assert list(agreement[["experiment", "configuration", "n"]].iloc[0]) == ["exp3", "paper-ip", 1]
    assert (tmp_path / "cmp" / "index.html").is_file()


def test_compare_refuses_a_pair_it_cannot_judge(tmp_path, capsys):
    one_error(cli(tmp_path, "compare", str(PAPER), str(REFERENCE / "backends")),
              "study 'paper'", "'backends'", "fix:")
    for args, needle in [
            (["compare", "paper", "--results", str(tmp_path)], "no results for study paper"),
            (["compare", str(tmp_path / "nope"), str(PAPER)], "no such store"),
            (["compare", str(PAPER), str(REFERENCE / "paper")], "the same store twice"),
            (["compare", str(PAPER), str(PAPER), "--against", "x"], "only with one STUDY"),
            (["compare", "mission"], "a mission study"),
            (["compare", "paper", "--results", str(REFERENCE), "--against", str(tmp_path)],
             "--against")]:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, (args, err)
    assert not any(tmp_path.iterdir())  # nothing made


# ------------------------------------------------------------------ dry runs
def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path):
    results = tmp_path / "results"
    p = cli(tmp_path, "run", "paper", "-e", "3", "--starts", "2", "--workers", "2",
            "--results", str(results), "--dry-run")
    assert p.returncode == 0, p.stderr
    assert "runs: 8 to do, 0 already stored" in p.stdout
    assert "(does not exist yet" in p.stdout and "about" in p.stdout
    assert f"committed reference {PAPER}" in p.stdout and "on 2 workers" in p.stdout
    assert not results.exists() and list(tmp_path.iterdir()) == []  # no store, no folder


def test_dry_run_of_a_store_counts_stored_and_stale_runs(fresh, tmp_path):
    store = tmp_path / "results" / "paper" / "runs.sqlite"
    store.parent.mkdir(parents=True)
    shutil.copy(fresh / "paper" / "runs.sqlite", store)
    args = ["run", "paper", "-e", "3", "-c", "paper-ip,realtime", "--starts", "2",
            "--results", str(tmp_path / "results"), "--dry-run"]
    before = files_under(tmp_path)
    p = cli(tmp_path, *args)
    assert p.returncode == 0, p.stderr
    assert files_under(tmp_path) == before  # read-only: no -wal/-shm, nothing touched
    assert "runs: 3 to do, 1 already stored" in p.stdout
    row = next(ln for ln in p.stdout.splitlines() if "paper-ip" in ln)
    assert "1 to do" in row and "1 stored" in row and "(store)" in row  # its own history
    assert "this store" in p.stdout and "committed reference" in p.stdout  # realtime's
    # a stored run made with other inputs: named, and the run would stop without the flag
    with sqlite3.connect(store) as db:
        db.execute("UPDATE runs SET input_hash = 'another'")
    db.close()
    p = cli(tmp_path, *args)
    assert p.returncode == 0, p.stderr
    assert "of them 1 made with other inputs" in p.stdout and "--rerun-changed" in p.stdout
    p = cli(tmp_path, *args, "--rerun-changed")
    assert "runs: 4 to do, 1 already stored" in p.stdout, p.stdout


def test_reproduce_dry_run_lists_its_four_studies(tmp_path):
    p = cli(tmp_path, "reproduce", "--starts", "1", "--results", str(tmp_path / "r"),
            "--out", str(tmp_path / "rep"), "--dry-run")
    assert p.returncode == 0, p.stderr
    studies = [ln.split()[3] for ln in p.stdout.splitlines() if ln.startswith("dry run of")]
    assert studies == ["paper-heldout", "paper", "paper-fuel-heldout", "paper-fuel"]
    # Exp 4 waits for its source: counted apart, one per source run at most
    assert "up to 1 more once their source runs" in p.stdout
    total = next(ln for ln in p.stdout.splitlines() if ln.startswith("in all:"))
    assert total.startswith("in all: 54 to do, 0 already stored")  # 9 + 12 + 9 + 24
    assert list(tmp_path.iterdir()) == []


def test_dry_run_estimate_is_the_stored_time_of_each_run(fresh):
    """A run the reference holds is timed as stored there; one no source holds by its
    cell's mean (the store's own first); checked by hand against the records."""
    from idto_study import api
    plan = api.dry_run("paper", api.Slice(["exp3"], ["paper-ip"], 2), api.RunOptions(workers=1),
                       results=fresh.parent / "none")
    with ResultStore(PAPER, readonly=True) as s:
        ref = [r for r in s.records() if r["experiment"] == "exp3"
               and r["configuration"] == "paper-ip" and r["start_index"] < 2]
    (cell,) = plan.cells
    assert dict(cell.basis) == {("reference", "same run"): 2}
    assert plan.seconds() == pytest.approx(sum(r["task_time"] for r in ref))
    assert plan.wall() == pytest.approx(STARTUP + plan.seconds())  # one worker
    assert not (fresh.parent / "none").exists()
    plan = api.dry_run("paper", api.Slice(["exp3"], ["paper-ip"], 2), api.RunOptions(workers=1),
                       results=fresh)
    with ResultStore(fresh / "paper" / "runs.sqlite", readonly=True) as s:
        (rec,) = s.records()
    (cell,) = plan.cells
    assert (cell.todo, cell.stored, dict(cell.basis)) == (1, 1, {("store", "cell mean"): 1})
    assert plan.seconds() == pytest.approx(rec["task_time"])


# ------------------------------------------------------------------ export
def test_export_adds_the_objective_machine_time_and_dense_judge(fresh, tmp_path):
    started = time.time()
    out = tmp_path / "runs.csv"
    p = cli(tmp_path, "export", "paper", "--results", str(fresh), "--out", str(out))
    assert p.returncode == 0, p.stderr
    df = pd.read_csv(out)
    n_x = 14  # x0_* and x_* of the 7 design variables
    assert list(df.columns[:len(COLUMNS)]) == list(COLUMNS)  # the old columns keep their places
    assert list(df.columns[len(COLUMNS) + n_x:]) == list(RUN_COLUMNS)
    with ResultStore(fresh / "paper" / "runs.sqlite", readonly=True) as s:
        (rec,) = s.records()
        env = s.environment()
    row = df.iloc[0]
    assert row["objective_name"] == "paper" and row["cpu"] == env["cpu"]
    assert row["host"] == socket.gethostname().split(":")[0]
    created = pd.Timestamp(row["created"])
    assert created.tzinfo is not None and created.timestamp() <= started
    assert started - created.timestamp() < 3600  # made by the fixture of this module
    assert bool(row["dense_feasible"]) == rec["dense"]["feasible"]
    assert row["dense_max_violation"] == pytest.approx(rec["dense"]["max_violation"])
    assert row["dense_samples"] == rec["dense"]["samples"] == 2000


def test_export_of_a_committed_store_names_its_machines(tmp_path):
    """The backends store was made on two machines: each run names its own."""
    root = tmp_path / "results" / "backends"
    root.mkdir(parents=True)
    shutil.copy(REFERENCE / "backends" / "runs.sqlite", root / "runs.sqlite")
    out = tmp_path / "runs.csv"
    assert cli(tmp_path, "export", "backends", "--results", str(tmp_path / "results"),
               "--out", str(out)).returncode == 0
    df = pd.read_csv(out)
    assert df["cpu"].value_counts().to_dict() == {"Intel(R) Xeon(R) Processor": 660,
                                                  "Intel(R) Xeon(R) Processor @ 2.60GHz": 60}
    assert set(df["objective_name"]) == {"paper"} and df["dense_feasible"].dtype == bool


# ------------------------------------------------------------------ executor
def test_an_executor_that_cannot_start_makes_no_store(tmp_path, monkeypatch, capsys):
    """``--executor dask`` with an unreachable scheduler, or without dask.distributed:
    exit 2 with one line (naming the address, or the extra to install), before a store
    (or its folder) exists; the dry run says the same."""
    results = tmp_path / "results"
    run = ["run", "paper", "-e", "3", "--starts", "1", "--executor", "dask", "--results",
           str(results)]
    for extra in ([], ["--dry-run"]):
        assert main([*run, "--scheduler", "tcp://127.0.0.1:9", *extra]) == 2
        err = capsys.readouterr().err
        assert "could not start on the scheduler at tcp://127.0.0.1:9" in err, err
    real = importlib.util.find_spec
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a, **k: None
                        if name in ("dask", "distributed") else real(name, *a, **k))
    for extra in ([], ["--dry-run"]):
        assert main([*run, *extra]) == 2
        err = capsys.readouterr().err
        assert '".[dask]"' in err and err.count("\n") == 1, err
    assert not results.exists()
