"""The batch engine under faults: run identity, validation before any run, and injected faults.

Each test reproduces one failure of issue 11 (a stale result reused, a bad input
accepted, a hung or killed solver, Ctrl-C, a killed parent, two runs on one store, a
damaged store, an empty report) and checks what the runner does now. Misbehaving
backends come from ``tests/faultkit/fault_backends.py``, imported by the workers through
the study file's ``plugins`` (the folder is put on PYTHONPATH).
"""
from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_PRESETS
from test_cli import assert_user_error

from idto_study.api import worker_count
from idto_study.preset_file import DEFAULT_PRESET_FILE
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.engine.executors import SCRATCH_PREFIX, sweep_scratch
from idto_study.runners.engine.store import ResultStore, StoreError
from idto_study.runners.studies.identity import differences
from idto_study.runners.studies.runs import InputsChanged, run_study
from idto_study.study_file import load_study

REPO = Path(__file__).resolve().parent.parent
FAULTKIT = Path(__file__).resolve().parent / "faultkit"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(
    [str(FAULTKIT), os.environ.get("PYTHONPATH", "")])}
# The studies run in this process too (and in its spawned workers and dask workers,
# which inherit the environment): the fault backends must be importable everywhere.
sys.path.insert(0, str(FAULTKIT))
os.environ["PYTHONPATH"] = ENV["PYTHONPATH"]

FAULT_PRESETS = TEST_PRESETS + """
[presets.hang]
backend = "fault-hang"
max_time = 1.0

[presets.die]
backend = "fault-die"

[presets.slow]
backend = "fault-slow"
settings = { seconds = 0.4 }

[presets.isres-long]          # an NLopt solve of about a minute: Ctrl-C lands inside it
backend = "nlopt-isres"
max_time = 120.0
settings = { max_eval = 400000 }
"""


def write(tmp_path: Path, configurations: list[str], *, name: str = "rel", starts: int = 2,
          experiments: tuple[str, ...] = ("exp1",), extra: str = "", problem: Path | None = None,
          presets: str = FAULT_PRESETS, lhs_seed: int = 5) -> Path:
    exps = "".join(f'[[experiments]]\nname = "{e}"\nconfigurations = {configurations!r}\n'
                   for e in experiments).replace("'", '"')
    text = (f'[study]\nname = "{name}"\nproblem = "{problem or DEFAULT_PROBLEM_FILE}"\n'
            f'presets = "{DEFAULT_PRESET_FILE}"\nstarts = {starts}\nlhs_seed = {lhs_seed}\n'
            f'plugins = ["fault_backends"]\n{presets}{extra}\n{exps}')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def cli(tmp_path: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=tmp_path, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def popen(tmp_path: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "idto_study.cli", *args], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def rows(db: Path) -> list[dict]:
    with ResultStore(db, readonly=True) as s:
        recs = s.records()
    assert len({r["key"] for r in recs}) == len(recs), "duplicated rows"
    return recs


def wait_for(predicate, timeout: float = 120.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def n_rows(db: Path) -> int:
    try:
        return sqlite3.connect(f"file:{db}?mode=ro", uri=True).execute(
            "SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.Error:
        return 0


def children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def scratch_folders() -> list[Path]:
    return list(Path(tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}*"))


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split()[2] == "Z")


# ----------------------------------------------------------------- 1. run identity
def test_changed_inputs_are_named_and_rerun_on_request(tmp_path):
    path = write(tmp_path, ["fast-ip", "slow"])
    store = ResultStore(tmp_path / "results" / "runs.sqlite")
    first = run_study(load_study(path), store, progress=False, executor="inline")
    assert first.done == 4
    before = {r["key"]: r for r in store.records()}
    # edit one setting of one preset in the study file
    path.write_text(path.read_text().replace("settings = { seconds = 0.4 }",
                                             "settings = { seconds = 0.2 }"))
    with pytest.raises(InputsChanged, match=r"2 stored runs made with other inputs: "
                                            r"presets\.slow\.settings\.seconds \(2\)"):
        run_study(load_study(path), store, progress=False, executor="inline")
    assert len(store) == 4  # nothing touched
    again = run_study(load_study(path), store, progress=False, executor="inline",
                      rerun_changed=True)
    assert (again.done, again.rerun, again.skipped) == (2, 2, 2)
    after = {r["key"]: r for r in store.records()}
    assert set(after) == set(before)
    for k, r in after.items():  # the fast-ip rows are the old ones, the slow ones new
        assert (r["input_hash"] == before[k]["input_hash"]) == (r["configuration"] == "fast-ip")
    # and now nothing is stale
    assert run_study(load_study(path), store, progress=False, executor="inline").done == 0


def test_problem_and_seed_changes_are_named(tmp_path):
    problem = tmp_path / "problem.toml"
    problem.write_text(Path(DEFAULT_PROBLEM_FILE).read_text())
    path = write(tmp_path, ["slow"], problem=problem)
    store = ResultStore(tmp_path / "results" / "runs.sqlite")
    run_study(load_study(path), store, progress=False, executor="inline")
    text = problem.read_text()
    assert "radius = 10.0" in text
    problem.write_text(text.replace("radius = 10.0", "radius = 11.0", 1))
    with pytest.raises(InputsChanged, match=r"problem\.scenario\.spheres\.0\.radius \(2\)"):
        run_study(load_study(path), store, progress=False, executor="inline")
    problem.write_text(text)
    path.write_text(path.read_text().replace("lhs_seed = 5", "lhs_seed = 6"))
    with pytest.raises(InputsChanged, match=r"study\.lhs_seed \(2\)"):
        run_study(load_study(path), store, progress=False, executor="inline")


def test_cli_exit_2_on_changed_inputs_and_status_shows_them(tmp_path):
    path = write(tmp_path, ["slow"], starts=1)
    assert cli(tmp_path, "run", str(path), "--quiet").returncode == 0
    path.write_text(path.read_text().replace("seconds = 0.4", "seconds = 0.3"))
    p = cli(tmp_path, "run", str(path), "--quiet")
    line = assert_user_error(p, "presets.slow.settings.seconds", "--rerun-changed")
    assert "runs.sqlite" in line
    st = cli(tmp_path, "status", str(path))
    assert st.returncode == 0 and "1 made with other inputs" in st.stdout


def test_identity_differences_are_paths():
    old = {"a": {"b": [1, {"c": 2}]}, "d": 1}
    new = {"a": {"b": [1, {"c": 3}]}, "e": 1}
    assert differences(old, new) == ["a.b.1.c", "d", "e"]
    assert differences(old, old) == []


def test_v1_store_is_migrated_and_can_be_stamped(tmp_path):
    db = tmp_path / "old.sqlite"
    con = sqlite3.connect(db)
    con.executescript("""
        CREATE TABLE runs (key TEXT PRIMARY KEY, seq INTEGER NOT NULL UNIQUE, created REAL,
          study TEXT, experiment TEXT, configuration TEXT, start_index INTEGER,
          settings_hash TEXT, meta TEXT NOT NULL, record TEXT NOT NULL);
        CREATE INDEX runs_settings_hash ON runs(settings_hash);
        CREATE TABLE environment (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE environment_history (id INTEGER PRIMARY KEY AUTOINCREMENT,
          recorded REAL NOT NULL, info TEXT NOT NULL);
        INSERT INTO runs VALUES ('k1', 1, 0, 's', 'exp1', 'c', 0, 'h1',
          '{"study": "s", "settings_hash": "h1"}', '{"x": [1]}');
        PRAGMA user_version = 1;""")
    con.close()
    ro = ResultStore(db, readonly=True)  # read-only: readable, not migrated
    assert ro.records()[0]["ablation_hash"] == "h1"
    assert ro.identities() == {"k1": (None, None)}
    ro.close()
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 1
    s = ResultStore(db)
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 2
    rec = s.records()[0]
    assert rec["ablation_hash"] == "h1" and "settings_hash" not in rec
    assert s.identities() == {"k1": (None, None)}
    assert s.stamp({"k1": ("ih", "ch", {"doc": 1})}) == 1
    assert s.stamp({"k1": ("other", "ch2", {"doc": 2})}) == 0  # never re-stamped
    assert s.identities() == {"k1": ("ih", "ch")} and s.inputs("ch") == {"doc": 1}


# ------------------------------------------------------------ --fresh is a slice's
def test_fresh_deletes_only_the_slice(tmp_path):
    path = write(tmp_path, ["slow", "fast-ip"], starts=1, experiments=("exp1", "exp3"))
    store = ResultStore(tmp_path / "results" / "runs.sqlite")
    run_study(load_study(path), store, progress=False, executor="inline")
    old = {r["key"]: r["task_time"] for r in store.records()}
    assert len(old) == 4
    s = run_study(load_study(path), store, progress=False, executor="inline", fresh=True,
                  experiments=["exp3"], configurations=["slow"])
    assert s.done == 1
    new = {r["key"]: r["task_time"] for r in store.records()}
    changed = [k for k in new if new[k] != old[k]]
    assert len(changed) == 1 and "experiment=exp3" in changed[0] and "slow" in changed[0]


# ---------------------------------------------------------- 2. validation up front
def _study_text(body_study: str = "", experiments: str | None = None, model: str = "") -> str:
    exps = experiments if experiments is not None else (
        '[[experiments]]\nname = "exp1"\nconfigurations = ["paper-ip"]\n')
    return (f'[study]\nname = "v"\nproblem = "{DEFAULT_PROBLEM_FILE}"\nstarts = 2\n'
            f'lhs_seed = 1\n{body_study}\n{model}\n{exps}')


BAD_STUDIES = {
    "duplicated configuration": (_study_text(experiments='[[experiments]]\nname = "exp1"\n'
                                             'configurations = ["paper-ip", "paper-ip"]\n'),
                                 "experiments[0].configurations", "listed twice"),
    "two experiments, one name": (_study_text(experiments='[[experiments]]\nname = "exp1"\n'
                                              'configurations = ["paper-ip"]\n'
                                              '[[experiments]]\nname = "exp1"\n'
                                              'configurations = ["paper-de"]\n'),
                                  "experiments[1].name", "already the name"),
    "starts_from a configuration not run": (
        _study_text(experiments='[[experiments]]\nname = "exp1"\nconfigurations = ["paper-ip"]\n'
                    '[[experiments]]\nname = "exp4"\nscenario = "exp3"\n'
                    'configurations = ["paper-ip"]\n'
                    'starts_from = { experiment = "exp1", configuration = "paper-de" }\n'),
        "experiments[1].starts_from.configuration", "not run by exp1"),
    "problem = 5": (_study_text().replace(f'problem = "{DEFAULT_PROBLEM_FILE}"', "problem = 5"),
                    "study.problem", "must be a string"),
    "lhs_seed = -1": (_study_text().replace("lhs_seed = 1", "lhs_seed = -1"),
                      "study.lhs_seed", "0..2**63-1"),
    "n_nodes = 100000000": (_study_text(model="[model]\nn_nodes = 100000000\n"),
                            "model.n_nodes", "8..20000"),
    "a name with ..": (_study_text().replace('name = "v"', 'name = "../up"'),
                       "study.name", "not a folder name"),
    "a name with /": (_study_text().replace('name = "v"', 'name = "a/b"'),
                      "study.name", "not a folder name"),
    "an empty name": (_study_text().replace('name = "v"', 'name = ""'),
                      "study.name", "not a folder name"),
    "an unknown preset setting": (_study_text(model='[presets.paper-ip]\nbackend = "ipopt"\n'
                                                    'settings = { tolerance = 1e-3 }\n'),
                                  "presets.paper-ip", "unknown setting"),
    "a setting of the wrong type": (_study_text(model='[presets.paper-ip]\nbackend = "ipopt"\n'
                                                      'settings = { tol = "small" }\n'),
                                    "presets.paper-ip", "expected float"),
    "a negative iteration limit": (_study_text(model='[presets.paper-ip]\nbackend = "ipopt"\n'
                                                     'settings = { max_iter = -5 }\n'),
                                   "presets.paper-ip", "max_iter = -5"),
}


@pytest.mark.parametrize("case", sorted(BAD_STUDIES))
def test_bad_study_file_is_exit_2_before_any_store(tmp_path, case):
    text, field, fix = BAD_STUDIES[case]
    path = tmp_path / "v.toml"
    path.write_text(text)
    p = cli(tmp_path, "run", str(path), "--quiet", timeout=120)
    line = assert_user_error(p, str(path), field, fix)
    assert "\n" not in line
    assert not (tmp_path / "results").exists()  # no store was made


@pytest.mark.parametrize("args, needle", [
    (["--set", "max_iter=-5"], "max_iter = -5: must be in [1, 2147483647]"),
    (["--set", "tol=null"], "tol = null"),
    (["--set", "tol=nan"], "tol = 'nan'"),
    (["--max-time", "0"], "--max-time"),
    (["--max-time", "-1"], "--max-time"),
    (["--max-time", "nan"], "--max-time"),
])
def test_plan_rejects_bad_settings_and_budgets(tmp_path, args, needle):
    p = cli(tmp_path, "plan", "-e", "1", "-p", "paper-ip", *args, timeout=120)
    assert_user_error(p, needle)


def test_bench_rejects_zero_repeats():
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "model.py"), "--repeat", "0"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--repeat" in p.stderr and "Traceback" not in p.stderr


def test_empty_experiment_list_and_workers(tmp_path, monkeypatch, capsys):
    path = write(tmp_path, ["slow"], starts=1)
    assert_user_error(cli(tmp_path, "run", str(path), "--experiments", ""), "--experiments")
    assert_user_error(cli(tmp_path, "run", str(path), "--grace", "-1"), "--grace")
    assert_user_error(cli(tmp_path, "run", str(path), "--scheduler", "tcp://h:1"),
                      "--executor dask")
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    warned: list[str] = []
    assert worker_count(2, warned.append) == 2 and warned == []
    assert worker_count(3, warned.append) == 3 and "above the 2 cores" in warned.pop()
    assert worker_count(50, warned.append) == 4 and "capped at 4" in warned.pop()


def test_workers_are_capped_at_the_number_of_runs(tmp_path):
    path = write(tmp_path, ["slow"], starts=1)
    p = cli(tmp_path, "run", str(path), "--workers", "2", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "1 worker," in p.stdout


# ------------------------------------------------------------------ 3. faults
def test_hung_solver_is_killed_and_recorded_with_its_best_design(tmp_path):
    """Serial mode (one worker): a solver stuck outside any callback is killed after
    max_time + grace, stored as time_limit with the design it reported; the study goes on."""
    path = write(tmp_path, ["hang", "slow"], starts=2)
    before = set(scratch_folders())
    p = cli(tmp_path, "run", str(path), "--grace", "1", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "2 killed by the hard time limit" in p.stdout
    recs = rows(tmp_path / "results" / "rel" / "runs.sqlite")
    assert len(recs) == 4
    hung = [r for r in recs if r["configuration"] == "hang"]
    assert all(r["status"] == "time_limit" and r["native_status"] == "killed" for r in hung)
    for r in hung:
        assert r["x"] is not None and len(r["x"]) == 7 and r["nfval"] >= 1
        assert 2.0 <= r["t_calc"] < 30  # max_time 1 s + grace 1 s, then the watchdog's poll
        assert r["x"] != r["x0"]  # the hang backend reported a moved design
    assert all(r["status"] != "time_limit" for r in recs if r["configuration"] == "slow")
    # the killed workers' scratch went with the study run (live processes' may exist)
    leaked = [d for d in set(scratch_folders()) - before
              if not alive(int(d.name[len(SCRATCH_PREFIX):].split("-")[0]))]
    assert not leaked


def test_dead_worker_is_replaced_and_its_run_recorded(tmp_path):
    path = write(tmp_path, ["die", "slow"], starts=2)
    p = cli(tmp_path, "run", str(path), "--workers", "2", "--quiet")
    assert p.returncode == 0, p.stderr
    recs = rows(tmp_path / "results" / "rel" / "runs.sqlite")
    assert len(recs) == 4
    died = [r for r in recs if r["configuration"] == "die"]
    assert all(r["status"] == "crashed" and "died 2 times" in r["message"] for r in died)
    assert all(r["status"] == "feasible_not_optimal" or r["success"] is not None
               for r in recs if r["configuration"] == "slow")


@pytest.fixture
def busy_machine():
    """Two CPU-bound processes beside the test (as on a loaded machine), stopped after."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for h in hogs:
        h.kill()
        h.wait()


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc (Linux)")
def test_a_worker_starts_deaf_to_ctrl_c_and_the_parent_never_is(tmp_path, monkeypatch):
    """A worker process ignores SIGINT from its first instruction (so it never prints a
    traceback of its own), and the parent never sets SIGINT to ignored to get there: two
    fresh-clone CI runs lost a Ctrl-C that landed while the parent ignored it (the start
    takes seconds on a busy machine)."""
    import multiprocessing as mp

    from idto_study.runners.engine.executors import deaf_python, started_through
    calls = []
    real = signal.signal
    monkeypatch.setattr(signal, "signal", lambda s, h: (calls.append((s, h)), real(s, h))[1])
    ctx = mp.get_context("spawn")
    exe = deaf_python(str(tmp_path))
    assert exe is not None
    with started_through(ctx, exe):
        p = ctx.Process(target=time.sleep, args=(60,), daemon=True)
        p.start()
    def execd() -> bool:  # the shell has exec'd Python: the spawned child's command line
        # (between the fork and the shell's exec the child is a copy of this process, with
        # its name and environment: waiting on the name alone was a race)
        cmd = Path(f"/proc/{p.pid}/cmdline").read_bytes()
        return b"deaf" not in cmd and b"multiprocessing" in cmd

    try:
        wait_for(execd, timeout=30, what="the worker's Python")
        status = Path(f"/proc/{p.pid}/status").read_text()
        ignored = int(next(ln.split()[1] for ln in status.splitlines()
                           if ln.startswith("SigIgn:")), 16)
        assert ignored & (1 << (signal.SIGINT - 1)), status
        assert (signal.SIGINT, signal.SIG_IGN) not in calls
        # its thread pools are pinned to one thread (one solve per core), a user's own
        # setting kept: the variables as the worker's kernel sees them
        env = dict(e.split("=", 1) for e in
                   Path(f"/proc/{p.pid}/environ").read_text().split("\0") if "=" in e)
        from idto_study.runners.engine.threads import THREAD_VARIABLES
        for v in THREAD_VARIABLES:
            assert env[v] == os.environ.get(v, "1"), (v, env.get(v))
        import multiprocessing.spawn as mp_spawn
        assert os.fsdecode(mp_spawn.get_executable()) == sys.executable  # restored
    finally:
        p.kill()
        p.join(10)


@pytest.mark.parametrize("delay", [0.0, 8.0], ids=["while-starting", "inside-the-solve"])
@pytest.mark.parametrize("executor", ["process", "inline"])
def test_ctrl_c_during_an_nlopt_solve_stops_at_once(tmp_path, executor, delay, busy_machine):
    """NLopt swallows a KeyboardInterrupt raised in a callback (it returns NaN): the
    interrupted run must not be stored as a numerical error and the study must stop, on a
    busy machine, whether the Ctrl-C lands while the workers start (their imports: a
    worker now starts with SIGINT ignored; the inline executor takes it after the
    compiled model's loading) or inside the minute-long solve."""
    path = write(tmp_path, ["isres-long"], starts=3, name="cc")
    db = tmp_path / "results" / "cc" / "runs.sqlite"
    proc = popen(tmp_path, "run", str(path), "--quiet", "--executor", executor)
    try:
        wait_for(db.exists, what="the store")
        time.sleep(delay)
        assert proc.poll() is None
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted" in err
    assert n_rows(db) == 0  # the interrupted run left nothing behind


def test_killed_parent_takes_its_workers_and_scratch_along(tmp_path):
    path = write(tmp_path, ["slow"], starts=40, name="orph")
    db = tmp_path / "results" / "orph" / "runs.sqlite"
    for how in (signal.SIGKILL, signal.SIGTERM):
        n0 = n_rows(db)
        proc = popen(tmp_path, "run", str(path), "--quiet", "--workers", "2")
        try:
            wait_for(lambda n0=n0: n_rows(db) >= n0 + 2, what="two runs")
            workers = children(proc.pid)
            assert len(workers) >= 2, workers
            scratch = list(Path(tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}{proc.pid}-*"))
            assert len(scratch) == 1
            proc.send_signal(how)
            proc.wait(timeout=30)
            wait_for(lambda ws=workers: not any(alive(w) for w in ws), timeout=10,
                     what=f"the workers to die after {how.name}")
            if how == signal.SIGTERM:  # a clean stop removes the scratch folder itself
                assert not scratch[0].exists()
                assert "terminated" in proc.stderr.read()
            else:  # SIGKILL leaves it to the next run, which sweeps it
                assert sweep_scratch() >= 0 and not scratch[0].exists()
        finally:
            if proc.poll() is None:
                proc.kill()
    assert len(rows(db)) >= 2


def test_two_runs_on_one_store_share_the_work(tmp_path):
    path = write(tmp_path, ["slow"], starts=12, name="twice", experiments=("exp1", "exp2"))
    a = popen(tmp_path, "run", str(path), "--quiet")
    db = tmp_path / "results" / "twice" / "runs.sqlite"
    wait_for(lambda: n_rows(db) >= 1, what="the first run's first row")
    b = popen(tmp_path, "run", str(path), "--quiet")
    out_a, err_a = a.communicate(timeout=300)
    out_b, err_b = b.communicate(timeout=300)
    assert a.returncode == 0 and b.returncode == 0, (err_a, err_b)
    recs = rows(db)
    assert len(recs) == 24
    done = [int(re.search(r"(\d+) new runs?,", o).group(1)) for o in (out_a, out_b)]
    # together they did each run once: the second skips what the first has claimed
    assert sum(done) == 24, (out_a, out_b)


def test_damaged_and_foreign_stores_are_refused_untouched(tmp_path):
    path = write(tmp_path, ["slow"], starts=1, name="dmg")
    db = tmp_path / "results" / "dmg" / "runs.sqlite"
    assert cli(tmp_path, "run", str(path), "--quiet").returncode == 0
    good = db.read_bytes()
    for label, content in (("garbage", b"this is not a database" * 100),
                           ("truncated", good[: len(good) // 3]),
                           ("empty", b"")):
        db.write_bytes(content)
        for cmd in ("run", "status", "report", "export"):
            p = cli(tmp_path, cmd, str(path), *(["--quiet"] if cmd == "run" else []))
            assert_user_error(p, str(db))
            assert db.read_bytes() == content, (label, cmd)
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE t (a)").connection.commit()
    with pytest.raises(StoreError, match="not a results store"):
        ResultStore(other)


def test_status_and_report_open_the_store_read_only(tmp_path):
    path = write(tmp_path, ["slow"], starts=1, name="ro")
    db = tmp_path / "results" / "ro" / "runs.sqlite"
    assert cli(tmp_path, "run", str(path), "--quiet").returncode == 0
    before = db.read_bytes()
    side = [db.with_name(db.name + s) for s in ("-wal", "-shm")]
    assert not any(p.exists() for p in side)
    assert cli(tmp_path, "status", str(path)).returncode == 0
    assert cli(tmp_path, "report", str(path)).returncode == 0
    assert cli(tmp_path, "export", str(path)).returncode == 0
    assert db.read_bytes() == before and not any(p.exists() for p in side)
    ro = ResultStore(db, readonly=True)
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        ro.put("k", {"a": 1})
    ro.close()


def test_report_of_an_empty_store_is_refused(tmp_path):
    path = write(tmp_path, ["slow"], starts=1, name="empty")
    ResultStore(tmp_path / "results" / "empty" / "runs.sqlite").close()
    p = cli(tmp_path, "report", str(path))
    assert_user_error(p, "nothing to report")
    assert not (tmp_path / "report").exists()


# ------------------------------------------------------------------ 5. data out
def test_export_csv_and_parquet(tmp_path, monkeypatch):
    import pandas as pd

    from idto_study.report.stores.export import COLUMNS, export_runs

    path = write(tmp_path, ["fast-ip"], starts=2, name="exp")
    assert cli(tmp_path, "run", str(path), "--quiet").returncode == 0
    p = cli(tmp_path, "export", str(path))
    assert p.returncode == 0, p.stderr
    csv = tmp_path / "results" / "exp" / "runs.csv"
    df = pd.read_csv(csv)
    assert len(df) == 2 and list(df.columns[: len(COLUMNS)]) == list(COLUMNS)
    with ResultStore(tmp_path / "results" / "exp" / "runs.sqlite", readonly=True) as s:
        recs = {r["key"]: r for r in s.records()}
    for row in df.to_dict("records"):
        r = recs[row["key"]]
        np.testing.assert_allclose([row[f"x_{n}"] for n in ("a_x0", "a_xf", "a_y0", "a_yf",
                                                            "a_z0", "a_zf", "t_f")], r["x"],
                                   rtol=1e-15)
        assert row["t_f"] == row["x_t_f"]
        assert row["status"] == r["status"] and row["nfval"] == r["nfval"]
        assert row["input_hash"] == r["input_hash"]
    out = tmp_path / "runs.parquet"
    assert cli(tmp_path, "export", str(path), "--format", "parquet", "--out",
               str(out)).returncode == 0
    pq = pd.read_parquet(out)
    assert list(pq.columns) == list(df.columns) and len(pq) == len(df)
    numeric = [c for c in df.columns if pd.api.types.is_numeric_dtype(df[c])
               and pd.api.types.is_numeric_dtype(pq[c])]
    assert "x_t_f" in numeric and "gap" in numeric
    pd.testing.assert_frame_equal(pq[numeric], df[numeric], check_dtype=False)
    assert list(pq["key"]) == list(df["key"])
    monkeypatch.setattr("importlib.util.find_spec",
                        lambda name: None if name == "pyarrow" else object())
    with ResultStore(tmp_path / "results" / "exp" / "runs.sqlite", readonly=True) as s:
        with pytest.raises(ImportError, match=r"pip install -e \"\.\[parquet\]\""):
            export_runs(s, out, "parquet")


def test_report_draws_the_spheres_of_the_studys_own_problem_file(tmp_path, monkeypatch):
    import idto_study.report.figures.study as figures
    from idto_study.cli import main

    problem = tmp_path / "problem.toml"
    text = Path(DEFAULT_PROBLEM_FILE).read_text()
    problem.write_text(text.replace("{ centre = [50.5, 50.5, -50.5], radius = 10.0 },",
                                    "{ centre = [40.0, 60.0, -50.0], radius = 7.0 },", 1))
    # a feasible Exp 1 design, so that the trajectory figure has a path to draw
    path = write(tmp_path, ["fast-ip"], starts=1, name="own", problem=problem)
    results = tmp_path / "results"
    assert run_study(load_study(path), ResultStore(results / "own" / "runs.sqlite"),
                     progress=False, executor="inline").done == 1
    drawn: list[tuple] = []
    monkeypatch.setattr(figures, "sphere_wire",
                        lambda ax, centre, radius: drawn.append((tuple(centre), radius)))
    assert main(["report", str(path), "--results", str(results),
                 "--out", str(tmp_path / "rep")]) == 0
    assert drawn and set(drawn) == {((40.0, 60.0, -50.0), 7.0)}


def test_an_unconverged_infeasible_design_is_infeasible_not_feasible_not_optimal():
    """Found with the fault kit: a backend's "did not converge" hint on a design that
    fails the judge was stored as feasible_not_optimal."""
    from idto_study.problem_file import load_problem
    from idto_study.runners.backends.base import load_plugins
    from idto_study.runners.backends.preset import Preset
    from idto_study.runners.backends.solve import solve_preset

    load_plugins(["fault_backends"])
    prob = load_problem().problem("exp1")
    bad = np.array([0, 0, 0, 0, 0, 0, 20.0])  # violates thrust, stall speed, spheres
    r = solve_preset(prob, Preset("slow", "fault-slow", {"seconds": 0.0}), x0=bad)
    assert not r.success and r.status == "infeasible"
