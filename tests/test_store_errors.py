"""Store write errors are one line, and ``status`` tells the truth (reliability issue).

Each probe is run the way a user meets it (a subprocess of the CLI on a real store):

* a store that cannot be written -- a read-only file, a read-only folder, a read-only
  file system, a full disk, a folder in its place, a read-only ``-wal`` left behind --
  gives exit 2 and one line ``<path>: cannot write the result store: <cause> -- fix: ...``
  before any run starts, never a traceback and never "damaged"; the store's bytes are
  unchanged and no ``-wal``/``-shm`` file is left behind;
* a disk that fills up during a run gives the same one line; the runs committed before
  are kept, none is duplicated, and the run resumes once there is room;
* ``status`` calls a claim of a dead process stale (not "running now"), does not call a
  group with a damaged record complete, and refuses, as ``run`` does, a store reached
  through a symlink that holds another study's runs.

This machine may run the tests as root, for whom file modes do not stop a write: the
read-only probes then use ``chattr +i`` (which stops root too) or a read-only bind mount,
and the full disk a small tmpfs; a probe that needs them is skipped, saying why, when
they are not available.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from mounts import fill, read_only_folder, small_disk
from test_cli import assert_user_error
from test_reliability import cli, rows, write

import idto_study.runners.engine.store as store_module
from idto_study.runners.engine.store import ResultStore, StoreError, StoreWriteError

NAME = "se"
#: The study's starts; the template store holds the first one, so a ``run`` has work.
STARTS = 20
ROOT = os.geteuid() == 0


# ------------------------------------------------------------------ helpers
def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def side_files(db: Path) -> list[Path]:
    return [p for p in (db.with_name(db.name + s) for s in ("-wal", "-shm")) if p.exists()]


def integrity(db: Path) -> str:
    """SQLite's integrity check, read-only; immutable when no writer left a ``-wal``
    (``mode=ro`` would make the side files, and could not remove them)."""
    mode = "mode=ro" if side_files(db) else "immutable=1"
    with contextlib.closing(sqlite3.connect(f"file:{db}?{mode}", uri=True)) as c:
        return c.execute("PRAGMA integrity_check").fetchone()[0]


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> tuple[Path, bytes]:
    """The study file, and the bytes of a store of it holding its first run."""
    folder = tmp_path_factory.mktemp("template")
    study = write(folder, ["slow"], starts=STARTS, name=NAME)
    p = cli(folder, "run", str(study), "--quiet", "--starts", "1")
    assert p.returncode == 0, p.stderr
    db = folder / "results" / NAME / "runs.sqlite"
    assert not side_files(db)
    return study, db.read_bytes()


def place(template: tuple[Path, bytes], results: Path) -> Path:
    """A copy of the template store in ``results`` (its study's folder in it)."""
    db = results / NAME / "runs.sqlite"
    db.parent.mkdir(parents=True, exist_ok=True)
    db.write_bytes(template[1])
    return db


def run(tmp_path: Path, study: Path, results: Path, *extra: str) -> subprocess.CompletedProcess:
    return cli(tmp_path, "run", str(study), "--quiet", "--workers", "2", "--results",
               str(results), *extra)


def assert_write_error(p: subprocess.CompletedProcess, db: Path, cause: str) -> str:
    """Exit 2, one line naming the store and the cause, not called damaged."""
    line = assert_user_error(p, str(db), f"cannot write the result store: {cause}", "-- fix:")
    assert "damaged" not in line and "restore it from a copy" not in line, line
    return line


@pytest.fixture
def read_only() -> Iterator[Callable[[Path], None]]:
    """Make a file or folder read-only for this user, root included (``chattr +i``);
    undone at the end whatever happens (pytest must be able to remove it)."""
    undo: list[Callable[[], object]] = []

    def make(path: Path) -> None:
        if not ROOT:
            mode = path.stat().st_mode
            path.chmod(0o555 if path.is_dir() else 0o444)
            undo.append(lambda: path.chmod(mode))
            return
        if shutil.which("chattr") is None:
            pytest.skip("running as root, for whom a file mode does not stop a write, and "
                        "chattr is not installed to make the file immutable")
        p = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True)
        if p.returncode:
            pytest.skip(f"running as root and chattr +i failed here ({p.stderr.strip()})")
        undo.append(lambda: subprocess.run(["chattr", "-i", str(path)], check=True))

    yield make
    for step in reversed(undo):
        step()


# --------------------------------------------------- 1. a store that cannot be written
def test_a_read_only_store_file_is_one_line_and_leaves_nothing(tmp_path, template, read_only):
    study, _ = template
    db = place(template, tmp_path / "results")
    before = sha(db)
    read_only(db)
    p = run(tmp_path, study, tmp_path / "results")
    line = assert_write_error(p, db, "permission denied (read-only file)")
    assert "chmod" in line
    assert sha(db) == before and not side_files(db)  # SQLite never opened it


def test_a_store_made_writable_again_runs(tmp_path, template, read_only):
    """The read-only open used to leave read-only -wal/-shm files: run kept failing."""
    study, _ = template
    db = place(template, tmp_path / "results")
    made = []
    read_only(db)
    made.append(run(tmp_path, study, tmp_path / "results"))
    assert made[0].returncode == 2
    if ROOT:
        subprocess.run(["chattr", "-i", str(db)], check=True)
    else:
        db.chmod(0o644)
    p = run(tmp_path, study, tmp_path / "results", "--starts", "2")
    assert p.returncode == 0, p.stderr
    assert "1 new run, 1 already stored" in p.stdout
    assert len(rows(db)) == 2 and not side_files(db)


def test_a_read_only_results_folder_is_not_a_damaged_store(tmp_path, template, read_only):
    study, _ = template
    db = place(template, tmp_path / "results")
    before = sha(db)
    read_only(db.parent)
    p = run(tmp_path, study, tmp_path / "results")
    line = assert_write_error(p, db, "permission denied (read-only folder)")
    assert str(db.parent) in line  # the folder to make writable
    assert sha(db) == before and not side_files(db)


def test_a_read_only_file_system_is_one_line(tmp_path, template):
    study, _ = template
    db = place(template, tmp_path / "results")
    before = sha(db)
    with read_only_folder(db.parent):
        p = run(tmp_path, study, tmp_path / "results")
        assert_write_error(p, db, "read-only file system")
        assert not side_files(db)
        status = cli(tmp_path, "status", str(study), "--results", str(tmp_path / "results"))
        assert status.returncode == 0, status.stderr  # reading it still works
    assert sha(db) == before


def test_a_full_disk_is_refused_before_any_run_starts(tmp_path, template):
    study, _ = template
    with small_disk(tmp_path / "disk") as disk:
        db = place(template, disk)
        before = sha(db)
        fill(disk, 0)
        p = run(tmp_path, study, disk)
        line = assert_write_error(p, db, "no space left on device")
        assert "KiB free" in line
        assert sha(db) == before and not side_files(db)


def test_a_disk_that_fills_during_a_run_loses_and_repeats_nothing(tmp_path, template):
    study, _ = template
    with small_disk(tmp_path / "disk") as disk:
        db = place(template, disk)
        filler = fill(disk, 320 * 1024)  # room to start, not for the study's WAL
        p = run(tmp_path, study, disk)
        assert_write_error(p, db, "no space left on device")
        assert integrity(db) == "ok"
        kept = rows(db)  # unique keys, every record readable
        assert 1 < len(kept) < STARTS  # the runs committed before the disk filled
        # (their -wal stays: it holds commits the full disk kept out of the main file)
        filler.unlink()
        again = run(tmp_path, study, disk)
        assert again.returncode == 0, again.stderr
        assert re.search(rf"\b{STARTS - len(kept)} new runs?, {len(kept)} already stored", again.stdout)
        recs = rows(db)
        assert len(recs) == STARTS and {r["key"] for r in kept} <= {r["key"] for r in recs}
        assert not side_files(db) and integrity(db) == "ok"


def test_a_read_only_wal_left_behind_is_named(tmp_path, template, read_only):
    study, _ = template
    db = place(template, tmp_path / "results")
    before = sha(db)
    wal = db.with_name(db.name + "-wal")
    wal.write_bytes(b"")  # what an older idto-study left after a read-only open
    read_only(wal)
    p = run(tmp_path, study, tmp_path / "results")
    line = assert_write_error(p, db, f"permission denied (read-only {wal.name})")
    assert "do not delete it" in line
    assert sha(db) == before and side_files(db) == [wal]


def test_a_folder_in_place_of_the_store_is_one_line(tmp_path, template):
    study, _ = template
    db = tmp_path / "results" / NAME / "runs.sqlite"
    db.mkdir(parents=True)
    assert_write_error(run(tmp_path, study, tmp_path / "results"), db, "is a folder")
    assert db.is_dir() and not list(db.iterdir()) and not side_files(db)


def test_only_real_corruption_is_called_damaged(tmp_path, template):
    study, data = template
    db = place(template, tmp_path / "results")
    db.write_bytes(data[: len(data) // 3])
    before = sha(db)
    line = assert_user_error(run(tmp_path, study, tmp_path / "results"), str(db), "damaged")
    assert "cannot write" not in line
    assert sha(db) == before and not side_files(db)


# ------------------------------------------------------ store-level write failures
def test_a_write_on_a_full_disk_is_rolled_back_and_named(tmp_path):
    with small_disk(tmp_path / "disk") as disk:
        path = disk / "s" / "runs.sqlite"
        store = ResultStore(path)
        store.put("kept", {"x": [1.0] * 10}, meta={"study": "s"})
        filler = fill(disk, 0)
        calls = {"put": lambda: store.put("big", {"x": [0.5] * 200_000}, meta={"study": "s"}),
                 "record_environment": lambda: store.record_environment({"big": "y" * 500_000}),
                 "claim": lambda: [store.claim(f"c{i}", "me") for i in range(200)]}
        for name, call in calls.items():
            with pytest.raises(StoreWriteError, match="cannot write the result store: no space "
                                                      "left on device") as err:
                call()
            assert "\n" not in str(err.value), name
        filler.unlink()
        store.close()
        with ResultStore(path, readonly=True) as again:
            assert again.keys() == {"kept"} and not again.environment()
        assert integrity(path) == "ok"


def test_a_failed_open_removes_the_side_files_it_made(tmp_path, monkeypatch):
    """Past the up-front check (the disk filled just after it), SQLite's own open fails:
    the ``-wal``/``-shm`` files it made hold nothing and are removed."""
    with small_disk(tmp_path / "disk") as disk:
        path = disk / "s" / "runs.sqlite"
        ResultStore(path).close()
        before = sha(path)
        fill(disk, 0)
        monkeypatch.setattr(store_module, "MIN_FREE", 0)
        with pytest.raises(StoreWriteError, match="no space left on device"):
            ResultStore(path)
        assert sha(path) == before and not side_files(path)


def test_a_write_to_a_read_only_opened_store_stays_a_programming_error(tmp_path):
    ResultStore(tmp_path / "s.sqlite").close()
    with ResultStore(tmp_path / "s.sqlite", readonly=True) as ro:
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            ro.put("k", {"a": 1})


# ------------------------------------------------------------- 2. status tells the truth
def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()  # reaped: no process has this pid now
    return child.pid


def test_a_claim_of_a_dead_process_is_stale_not_running(tmp_path, template):
    study, _ = template
    db = place(template, tmp_path / "results")
    with ResultStore(db) as store:
        store.claim("made-the-table", "me")
        store.release("me")
    host, now, dead = socket.gethostname(), time.time(), _dead_pid()
    with contextlib.closing(sqlite3.connect(db)) as c, c:
        c.execute("INSERT INTO claims VALUES ('gone', 'other', ?, ?, ?)", (host, dead, now))
    status = ("status", str(study), "--results", str(tmp_path / "results"))
    before = sha(db)
    p = cli(tmp_path, *status)
    assert p.returncode == 0, p.stderr
    assert "running now" not in p.stdout, p.stdout
    stale = [ln for ln in p.stdout.splitlines() if ln.startswith("stale claims:")]
    assert len(stale) == 1 and f"{host}:{dead}" in stale[0] and "gone" in stale[0], p.stdout
    assert sha(db) == before and not side_files(db)  # status only reads
    # a live holder (this test's process) is still running now; the dead one is not
    with contextlib.closing(sqlite3.connect(db)) as c, c:
        c.execute("INSERT INTO claims VALUES ('live', 'other', ?, ?, ?)",
                  (host, os.getpid(), time.time()))
    p = cli(tmp_path, *status)
    running = [ln for ln in p.stdout.splitlines() if ln.startswith("running now:")]
    assert len(running) == 1 and f"{host}:{os.getpid()}" in running[0], p.stdout
    assert f"{host}:{dead}" not in running[0] and "1 task claimed" in running[0]


def test_a_group_with_a_damaged_record_is_not_complete(tmp_path, template):
    study, _ = template
    db = place(template, tmp_path / "results")
    args = ("status", str(study), "--results", str(tmp_path / "results"), "--starts", "1")
    p = cli(tmp_path, *args)
    assert p.returncode == 0 and "1/1" in p.stdout and "complete" in p.stdout, p.stdout
    (key,) = [r["key"] for r in rows(db)]
    with contextlib.closing(sqlite3.connect(db)) as c, c:
        c.execute("UPDATE runs SET record = '{\"x\": [1, 2' WHERE key = ?", (key,))
    before = sha(db)
    p = cli(tmp_path, *args)
    assert p.returncode == 0, p.stderr
    assert "complete" not in p.stdout and "0/1" in p.stdout and "missing 1" in p.stdout, p.stdout
    damaged = [ln for ln in p.stdout.splitlines() if ln.startswith("damaged:")]
    assert len(damaged) == 1 and key in damaged[0] and "1 stored record" in damaged[0]
    assert sha(db) == before and not side_files(db)
    with ResultStore(db, readonly=True) as ro:
        assert ro.damaged_keys() == [key] and key not in ro.keys() and len(ro) == 1


@pytest.mark.parametrize("link", ["folder", "file"])
def test_a_symlinked_store_of_another_study_is_refused(tmp_path, template, link):
    study, _ = template
    db = place(template, tmp_path / "real")
    other = write(tmp_path, ["slow"], starts=STARTS, name="se2")
    results = tmp_path / "results"
    if link == "folder":
        results.mkdir()
        (results / "se2").symlink_to(db.parent, target_is_directory=True)
    else:
        (results / "se2").mkdir(parents=True)
        (results / "se2" / "runs.sqlite").symlink_to(db)
    seen = results / "se2" / "runs.sqlite"
    before = sha(db)
    for command in (("run", "--quiet"), ("status",)):
        p = cli(tmp_path, command[0], str(other), *command[1:], "--results", str(results))
        assert_user_error(p, str(seen), "a store of study 'se', not of 'se2'", "symlink",
                          "-- fix:")
    assert sha(db) == before and not side_files(db)
    # a link to a store of the same study is fine
    alias = tmp_path / "alias"
    alias.mkdir()
    (alias / NAME).symlink_to(db.parent, target_is_directory=True)
    p = cli(tmp_path, "status", str(study), "--results", str(alias))
    assert p.returncode == 0 and "1 runs stored" in p.stdout, p.stderr


def test_a_store_of_another_study_is_refused_when_named(tmp_path):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as store:
        store.record_environment({"study": "paper"})
    with pytest.raises(StoreError, match="a store of study 'paper', not of 'fuel'"):
        ResultStore(path, study="fuel")
    with pytest.raises(StoreError, match="a store of study 'paper', not of 'fuel'"):
        ResultStore(path, study="fuel", readonly=True)
    ResultStore(path, study="paper").close()
    assert not side_files(path)
