"""Hardening (issue 20): every limit bounded, every bad input one line, shared work.

Each case of the issue is run the way a user types it (a subprocess of the CLI) and must
give exit 2 and one line naming the field and the fix, or now work. Two concurrent
``run`` processes of one study (a paper-like study and a mission study) must both exit 0
and together run each task once; the claims they share in the store are tested against
dead and live holders.
"""
from __future__ import annotations

import os
import re
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_cli import assert_user_error
from test_missions import small_study
from test_reliability import ENV, cli, n_rows, popen, rows, wait_for, write

from idto_study.runners.engine.executors import DEFAULT_RUN_LIMIT, MAX_RUN_LIMIT, hard_limit
from idto_study.runners.engine.store import ResultStore, StoreError

REPO = Path(__file__).resolve().parent.parent
DESIGN = "1,2,-1,0.5,2,-3,14"


def _edit(path: Path, old: str, new: str) -> Path:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))
    return path


def _presets(extra: str) -> str:
    return "\n[presets.bad]\nbackend = \"ipopt\"\n" + extra + "\n"


# ------------------------------------------------------------- 1. non-finite limits
@pytest.mark.parametrize("value", ["nan", "inf", "1e300", "-1.0"])
def test_a_non_finite_or_huge_preset_time_limit_is_refused(tmp_path, value):
    path = write(tmp_path, ["bad"], presets=_presets(f"max_time = {value}"), name="nanlimit")
    p = cli(tmp_path, "run", str(path), "--quiet")
    assert_user_error(p, "presets.bad.max_time", "fix")
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("edit,field", [
    (("configurations = [", "flight_limit = nan\nconfigurations = ["), "study.flight_limit"),
    (("configurations = [", "flight_limit = inf\nconfigurations = ["), "study.flight_limit"),
    (("max_flight_time = 60.0", "max_flight_time = 1e9"), "flight.max_flight_time"),
    (("max_flight_time = 60.0\nsample_dt = 0.02", "max_flight_time = 3600.0\nsample_dt = 0.001"),
     "flight.max_flight_time"),
    (("gust_sigma = 0.5", "gust_sigma = 1e6"), "disturbance.gust_sigma"),
    (("steady_max = 1.0", "steady_max = 1e6"), "disturbance.steady_max"),
    (("period = 1.0", "period = nan"), "flight.period"),
])
def test_unbounded_mission_settings_are_refused(tmp_path, edit, field):
    study = _edit(small_study(tmp_path), *edit)
    for command in ("run", "status"):
        p = cli(tmp_path, command, str(study))
        assert_user_error(p, field, "fix")
    assert not (tmp_path / "results").exists()


def test_every_hard_limit_is_finite():
    for bad in (None, float("nan"), float("inf"), -1.0, 0.0):
        assert hard_limit(bad, 10.0) == DEFAULT_RUN_LIMIT + 10.0
    assert hard_limit(1e300, float("nan")) == MAX_RUN_LIMIT + 10.0
    assert hard_limit(5.0, 1e9) <= 5.0 + 3600.0


def test_an_in_process_command_has_a_hard_limit_of_its_own(tmp_path):
    code = ("import time\nfrom runners.engine.executors import in_process_limit\n"
            "with in_process_limit(0.5, 'idto-study plan: error: over the limit'):\n"
            "    time.sleep(60)\n")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=30)
    assert p.returncode == 1 and p.stderr.strip() == "idto-study plan: error: over the limit"
    assert time.monotonic() - t0 < 20


# --------------------------------------------------------- 6. one line, never a traceback
@pytest.mark.parametrize("args,needles", [
    (["plan", "-e", "3", "--preset", "fast-ip", "--x0", "0,0,0,0,0,0,nan"], ["--x0", "finite"]),
    (["evaluate", "-e", "3", "--design", "1,2,-1,0.5,2,-3,inf"], ["--design", "finite"]),
    (["plan", "-e", "3", "--preset", "fast-ip", "--seed", "-1"], ["--seed"]),
    (["plan", "-e", "3", "--preset", "fast-ip", "--max-time", "nan"], ["--max-time"]),
    (["plan", "-e", "3", "--preset", "fast-ip", "--set", "max_iter=1e20"], ["max_iter"]),
    (["plan", "-e", "3", "--preset", "fast-ip", "--set", "max_iter=3000000000"], ["max_iter"]),
    (["status", "mission", "-c", "nope"], ["--configurations", "nope"]),
    (["status", "mission", "--starts", "-5"], ["--starts"]),
    (["run", "mission", "--starts", "0"], ["--starts"]),
    (["run", "paper", "--grace", "nan"], ["--grace"]),
])
def test_bad_flags_are_one_line(tmp_path, args, needles):
    assert_user_error(cli(tmp_path, *args), *needles)
    assert not (tmp_path / "results").exists()


def test_results_pointing_at_a_file_is_one_line(tmp_path):
    (tmp_path / "afile").write_text("x")
    for command in (["run", "paper", "-e", "1", "--starts", "1"], ["status", "paper"],
                    ["status", "mission"], ["report", "paper"]):
        assert_user_error(cli(tmp_path, *command, "--results", "afile"), "afile")


# ----------------------------------------------------------------------- 4. Dask
def test_an_unreachable_dask_scheduler_is_one_line_and_quick(tmp_path):
    path = write(tmp_path, ["slow"], starts=1, name="nosched")
    t0 = time.monotonic()
    p = cli(tmp_path, "run", str(path), "--quiet", "--executor", "dask", "--scheduler",
            "tcp://127.0.0.1:9", timeout=120)
    assert_user_error(p, "dask", "127.0.0.1:9", "fix")
    assert time.monotonic() - t0 < 60


def test_a_dask_cluster_that_fails_to_start_is_one_error(monkeypatch):
    pytest.importorskip("distributed")
    import idto_study.runners.engine.dask_cluster as de
    from idto_study.problem_file import load_problem
    from idto_study.runners.engine.executors import ExecutorError
    from idto_study.runners.studies.runs import make_executor

    def broken(*a, **k):
        raise RuntimeError("Nanny failed to start.\nmore lines")
    monkeypatch.setattr(de, "LocalCluster", broken)
    with pytest.raises(ExecutorError, match=r"^dask: could not start on a local Dask cluster "
                                            r"\(RuntimeError: Nanny failed to start.\) -- fix"):
        make_executor(1, load_problem().problem("exp1"), "dask")


def test_missions_run_on_the_dask_executor_too(tmp_path):
    pytest.importorskip("distributed")
    study = small_study(tmp_path)
    p = cli(tmp_path, "run", str(study), "-c", "fast-ip", "--starts", "1", "--executor", "dask",
            "--quiet", timeout=300)
    assert p.returncode == 0, p.stderr
    assert "1 new flight," in p.stdout
    env = ResultStore(tmp_path / "results" / "mission" / "runs.sqlite", readonly=True)
    recs = env.records()
    assert len(recs) == 1 and recs[0]["status"] == "flown"


# ------------------------------------------------------------ 2. shared work, claims
def test_claims_skip_live_holders_and_take_over_dead_or_silent_ones(tmp_path):
    store = ResultStore(tmp_path / "c.sqlite")
    assert store.claim("a", "me")
    assert store.claim("a", "me")  # one's own claim
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        db = sqlite3.connect(store.path)
        now = time.time()
        import socket
        host = socket.gethostname()
        with db:
            db.execute("INSERT INTO claims VALUES ('live', 'other', ?, ?, ?)", (host, child.pid, now))
            db.execute("INSERT INTO claims VALUES ('silent', 'other', ?, ?, ?)",
                       (host, child.pid, now - 3600))
            db.execute("INSERT INTO claims VALUES ('far', 'other', 'elsewhere', 1, ?)", (now,))
        assert not store.claim("live", "me")
        assert store.claim("silent", "me", stale_after=60)
        assert not store.claim("far", "me")  # another host: only its heartbeat says
    finally:
        child.kill()
        child.wait()
    assert store.claim("live", "me")  # its process is gone
    store.put("a", {"x": 1}, meta={})
    assert "a" not in store.claims()  # stored: the claim goes in the same transaction
    store.release("me")
    assert set(store.claims()) == {"far"}


def _done(out: str, noun: str) -> int:
    m = re.search(rf"(\d+) new {noun}s?,", out)
    assert m, out
    return int(m.group(1))


def test_two_concurrent_paper_runs_run_each_task_once(tmp_path):
    path = write(tmp_path, ["slow"], starts=20, name="pair", experiments=("exp1", "exp2"))
    db = tmp_path / "results" / "pair" / "runs.sqlite"
    a = popen(tmp_path, "run", str(path), "--quiet", "--workers", "1")  # one each: both share the work
    try:
        wait_for(lambda: db.exists() and n_rows(db) >= 1, what="the first run's first row")
        b = popen(tmp_path, "run", str(path), "--quiet", "--workers", "1")
        out_b, err_b = b.communicate(timeout=300)
        out_a, err_a = a.communicate(timeout=300)
    finally:
        for p in (a,):
            if p.poll() is None:
                p.kill()
    assert a.returncode == 0 and b.returncode == 0, (err_a, err_b)
    recs = rows(db)
    assert len(recs) == 40
    assert _done(out_a, "run") + _done(out_b, "run") == 40, (out_a, out_b)
    assert "stored first by another run" not in out_a + out_b
    by_runner = {r["runner_pid"] for r in recs}
    assert by_runner == {a.pid, b.pid}, by_runner  # both did part of the work
    assert not ResultStore(db, readonly=True).claims()  # every claim released


def test_two_concurrent_mission_runs_fly_each_flight_once(tmp_path):
    study = small_study(tmp_path)
    db = tmp_path / "results" / "mission" / "runs.sqlite"
    args = ("run", str(study), "--quiet", "--starts", "2", "--workers", "1")
    a = popen(tmp_path, *args)
    try:
        wait_for(lambda: db.exists() and n_rows(db) >= 1, timeout=240, what="the first flight")
        b = popen(tmp_path, *args)
        out_b, err_b = b.communicate(timeout=400)
        out_a, err_a = a.communicate(timeout=400)
    finally:
        if a.poll() is None:
            a.kill()
    assert a.returncode == 0 and b.returncode == 0, (err_a, err_b)
    assert "Traceback" not in err_a + err_b
    recs = rows(db)
    assert len(recs) == 4  # 2 configurations x 2 missions, each once
    assert _done(out_a, "flight") + _done(out_b, "flight") == 4, (out_a, out_b)


# ---------------------------------------------------- 3. reports and damaged records
def test_report_of_a_mission_store_without_flights_is_one_line(tmp_path):
    study = small_study(tmp_path)
    store = ResultStore(tmp_path / "results" / "mission" / "runs.sqlite")
    store.close()  # a run interrupted before its first flight leaves an empty store
    assert_user_error(cli(tmp_path, "report", str(study)), "no flights")
    assert not (tmp_path / "report").exists()


def test_a_damaged_record_is_named_and_can_be_skipped(tmp_path):
    path = write(tmp_path, ["slow"], starts=2, name="dmgrec")
    assert cli(tmp_path, "run", str(path), "--quiet").returncode == 0
    db = tmp_path / "results" / "dmgrec" / "runs.sqlite"
    key = rows(db)[0]["key"]
    with sqlite3.connect(db) as c:
        c.execute("UPDATE runs SET record = '{\"x\": [1, 2' WHERE key = ?", (key,))
    for command in (("report", str(path)), ("export", str(path))):
        line = assert_user_error(cli(tmp_path, *command), key, "damaged record", "--skip-damaged")
        assert "Traceback" not in line
    p = cli(tmp_path, "export", str(path), "--skip-damaged")
    assert p.returncode == 0, p.stderr
    assert key in p.stderr and "1 damaged record" in p.stderr
    assert "1 runs of dmgrec written" in p.stdout
    with pytest.raises(StoreError, match="damaged record"):
        ResultStore(db, readonly=True).records()


def test_a_second_store_in_one_process_keeps_our_commits_visible(tmp_path):
    """Opening the same store twice in one process must not drop this process's POSIX
    locks on it (reading its header with a plain open/close did): another process must
    see every commit at once."""
    path = tmp_path / "v.sqlite"
    first = ResultStore(path)
    second = ResultStore(path)
    for i in range(3):
        first.put(f"k{i}", {"i": i}, meta={})
        seen = subprocess.run([sys.executable, "-c", "import sqlite3, sys; print(sqlite3.connect("
                               "sys.argv[1]).execute('SELECT COUNT(*) FROM runs').fetchone()[0])",
                               str(path)], capture_output=True, text=True, env=ENV, timeout=30)
        assert seen.stdout.strip() == str(i + 1)
    second.close()
    first.close()


def test_reports_are_written_whole(tmp_path):
    """The report folder appears whole or not at all (see also test_report_partial.py)."""
    path = write(tmp_path, ["slow"], starts=1, name="whole")
    assert cli(tmp_path, "run", str(path), "--quiet").returncode == 0
    p = cli(tmp_path, "report", str(path))
    assert p.returncode == 0, p.stderr
    out = tmp_path / "report" / "whole"
    assert (out / "report.md").exists()
    assert not [q for q in out.parent.iterdir() if q.name.startswith(".")]
    assert os.path.getsize(out / "table2.csv") > 1
