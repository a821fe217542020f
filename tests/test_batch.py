"""Tests of the study runner (:mod:`runners.studies.runs`) on small, cheap study files.

Every study here lives in ``tmp_path`` and points at the packaged problem and preset
files by absolute path; results always go to a store under ``tmp_path``. The solver
presets are cheap (tolerance 1e-3, small budgets) and the objective is ``fuel`` (the
paper objective drives Ipopt to its limits), so the whole file runs in well under a
minute.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import IPOPT_1E3, TEST_PRESETS

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import ConfigError
from idto_study.formulations.quality import EXP4_GROUPS, exp4_group
from idto_study.preset_file import DEFAULT_PRESET_FILE
from idto_study.problem_file import DEFAULT_PROBLEM_FILE, load_problem
from idto_study.runners.engine.executors import InlineExecutor, WorkerPool
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.runs import InputsChanged, make_executor, run_study, run_task, study_status
from idto_study.runners.studies.study import expand, solver_seed, task_key
from idto_study.study_file import load_study

PRESETS = TEST_PRESETS + f"""
[presets.frozen-ip]          # one evaluation: the solver cannot move the start
backend = "ipopt"
max_evaluations = 1
settings = {IPOPT_1E3}
"""

EXPERIMENTS = """
[[experiments]]
name = "exp1"
configurations = ["fast-ip", "fast-hybrid"]

[[experiments]]
name = "exp3"
configurations = ["fast-ip", "fast-hybrid"]
"""

EXP4 = """
[[experiments]]
name = "exp4"
scenario = "exp3"
configurations = ["fast-ip"]
starts_from = { experiment = "exp1", configuration = "fast-hybrid" }
"""

#: Every run's record carries these fields, whatever the backend.
RECORD_FIELDS = ("success", "t_calc", "nfval", "status", "x", "x0", "t_f")
#: A fuel-objective solve with fast-ip of Exp 2 from seed 11: feasible there, but it
#: flies through Exp 3's third sphere.
EXP2_DESIGN_CRASHING_EXP3 = [-3.37928156788038, 3.263387859807931, -3.7493422287349727,
                             -6.018501588288777, -2.0869713443976265, 5.213896195523107,
                             11.723203002590278]
#: A fuel-objective fast-ip optimum of Exp 3 (seed 0).
EXP3_OPTIMUM = [-6.760507042734963, 3.066415522551358, 3.1621740686359514,
                -3.4077894652817826, -1.5390095596532152, -1.796296682533951,
                13.87262543391158]


def write_study(tmp_path: Path, *, name: str = "small", starts: int = 3, extra: str = "",
                fuel_problem: bool = False, ablation: bool = True,
                filename: str | None = None) -> Path:
    """A small study file in ``tmp_path``: exp1 and exp3 x fast-ip and fast-hybrid.

    The fuel objective comes from ``[ablation] objective = ["fuel"]`` or, with
    ``fuel_problem``, from a copy of the packaged problem file with objective "fuel".
    """
    problem = Path(DEFAULT_PROBLEM_FILE)
    if fuel_problem:
        text, n = re.subn(r'(?m)^objective = "paper"', 'objective = "fuel"',
                          Path(DEFAULT_PROBLEM_FILE).read_text())
        assert n == 1
        problem = tmp_path / "problem_fuel.toml"
        problem.write_text(text)
        assert load_problem(problem).model.objective == "fuel"
    body = (f'[study]\nname = "{name}"\nproblem = "{problem}"\n'
            f'presets = "{Path(DEFAULT_PRESET_FILE)}"\nstarts = {starts}\nlhs_seed = 4242\n'
            + PRESETS + EXPERIMENTS + extra)
    if ablation:
        body += '\n[ablation]\nobjective = ["fuel"]\n'
    path = tmp_path / (filename or f"{name}.toml")
    path.write_text(body)
    return path


def by_key(store: ResultStore) -> dict[str, dict]:
    recs = store.records()
    out = {r["key"]: r for r in recs}
    assert len(out) == len(recs), "duplicate keys in the store"
    return out


def expected_keys(study) -> set[str]:
    return {task_key(t) for ts in expand(study).values() for t in ts}


def assert_same_results(a: dict[str, dict], b: dict[str, dict]) -> None:
    """Designs, start designs, success flags and nFval equal per key (timings aside)."""
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k]["x0"], b[k]["x0"], err_msg=k)
        np.testing.assert_array_equal(a[k]["x"], b[k]["x"], err_msg=k)
        assert a[k]["success"] == b[k]["success"], k
        assert a[k]["nfval"] == b[k]["nfval"], k
        assert a[k]["status"] == b[k]["status"], k


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small study (2 experiments x 2 configurations x 3 starts), run once serially."""
    tmp = tmp_path_factory.mktemp("small")
    study = load_study(write_study(tmp))
    store = ResultStore(tmp / "serial" / "runs.sqlite")
    summary = run_study(study, store, workers=1, progress=False, executor="inline")
    yield study, store, summary
    store.close()


# ---------------------------------------------------------------------- end to end
def test_small_study_end_to_end(small):
    study, store, summary = small
    assert (summary.done, summary.skipped) == (12, 0)
    assert len(store) == 12
    recs = by_key(store)
    assert set(recs) == expected_keys(study)
    for k, r in recs.items():
        for f in RECORD_FIELDS:
            assert f in r, (k, f)
        assert isinstance(r["success"], bool)
        assert len(r["x"]) == len(r["x0"]) == 7
        assert r["t_f"] == r["x"][6]
        assert r["nfval"] >= 1 and r["t_calc"] > 0
        assert r["group"] is None  # only starts_from experiments are grouped
        assert r["workers"] == 1
    assert summary.successes == sum(r["success"] for r in recs.values())
    assert summary.successes >= 8  # cheap presets, but still a sensible problem
    # the environment is recorded once
    env = store.environment()
    for f in ("python", "drake", "numpy", "scipy", "cpu", "cores", "git_commit", "study_hash"):
        assert f in env, f
    assert env["study_hash"] == study.file_hash
    assert env["python"] == sys.version.split()[0]
    assert env["numpy"] == np.__version__
    assert env["cores"] == os.cpu_count()
    assert env["workers"] == 1
    assert len(store.environment_history()) == 1
    # a second run skips everything and leaves the environment alone
    again = run_study(study, store, workers=1, progress=False, executor="inline")
    assert (again.done, again.skipped) == (0, 12)
    assert len(store) == 12
    assert store.environment() == env
    assert len(store.environment_history()) == 1


def test_stored_runs_get_the_dense_judge_without_a_rerun(small, tmp_path):
    """Every record carries its design judged on 2000 points (``dense``), the same figures
    as the audit of its stored design; a stored run that lacks it (made before the judge)
    gets it from its design on the next run, and is not re-run."""
    import sqlite3

    from idto_study.formulations.audit import audit

    study, store, _ = small
    recs = by_key(store)
    task = next(t for ts in expand(study).values() for t in ts if recs[task_key(t)]["success"])
    rec = recs[task_key(task)]
    dense = audit(task["problem"], rec["x"], 2000)
    assert rec["dense"]["samples"] == 2000
    assert rec["dense"]["max_violation"] == dense["max_violation"]
    assert rec["dense"]["feasible"] == dense["feasible"]
    path = tmp_path / "old" / "runs.sqlite"
    path.parent.mkdir()
    with sqlite3.connect(store.path) as src, sqlite3.connect(path) as db:
        src.backup(db)  # the whole database, its write-ahead log included
        db.execute("UPDATE runs SET record = json_remove(record, '$.dense')")
    old = ResultStore(path)
    before = by_key(old)
    assert all("dense" not in r for r in before.values())
    summary = run_study(study, old, workers=1, progress=False, executor="inline")
    assert (summary.done, summary.skipped) == (0, 12)
    after = by_key(old)
    for k, r in after.items():
        assert r["dense"] == recs[k]["dense"], k
        assert r["t_calc"] == before[k]["t_calc"] and r["x"] == before[k]["x"], k
    old.close()


def test_process_pool_matches_serial(small, tmp_path):
    study, serial_store, _ = small
    store = ResultStore(tmp_path / "pool" / "runs.sqlite")
    ex = make_executor(2, study.problem("exp3"))
    assert isinstance(ex, WorkerPool) and ex.workers == 2
    summary = run_study(study, store, workers=2, progress=False, executor=ex)
    assert summary.done == 12
    pool = by_key(store)
    assert_same_results(pool, by_key(serial_store))
    assert all(r["workers"] == 2 for r in pool.values())
    assert store.environment()["workers"] == 2


def test_make_executor():
    prob = load_problem().problem("exp1")
    assert isinstance(make_executor(1, prob, "inline"), InlineExecutor)
    pool = make_executor(1, prob)  # the serial mode of the CLI: one watched worker
    assert isinstance(pool, WorkerPool) and pool.workers == 1
    pool.close()
    with pytest.raises(ValueError, match="workers"):
        make_executor(0, prob)
    with pytest.raises(ValueError, match="process"):
        make_executor(2, prob, kind="cluster")


# --------------------------------------------------------------------- determinism
def test_lhs_and_seeds_are_deterministic(tmp_path):
    path = write_study(tmp_path)
    a, b = load_study(path), load_study(path)
    np.testing.assert_array_equal(a.lhs_starts(), b.lhs_starts())
    lo, hi = np.asarray(a.problem_file.bounds.lower), np.asarray(a.problem_file.bounds.upper)
    lhs = a.lhs_starts()
    assert lhs.shape == (3, 7) and np.all(lhs >= lo) and np.all(lhs <= hi)
    plan = expand(a)
    assert list(plan) == ["exp1", "exp3"] and all(len(v) == 6 for v in plan.values())
    for exp, tasks in plan.items():
        seeds: dict[int, set[int]] = {}
        for t in tasks:
            np.testing.assert_array_equal(t["x0"], lhs[t["start_index"]])
            assert t["seed"] == solver_seed(a.lhs_seed, exp, t["start_index"])
            seeds.setdefault(t["start_index"], set()).add(t["seed"])
        # one seed per start, shared by both configurations ...
        assert all(len(s) == 1 for s in seeds.values())
        # ... and distinct across starts
        assert len({s.pop() for s in seeds.values()}) == len(seeds)
    assert solver_seed(1, "exp1", 0) == solver_seed(1, "exp1", 0)
    assert solver_seed(1, "exp1", 0) != solver_seed(1, "exp1", 1)
    assert solver_seed(1, "exp1", 0) != solver_seed(2, "exp1", 0)


def test_same_study_twice_gives_same_results(small, tmp_path):
    study, first_store, _ = small
    store = ResultStore(tmp_path / "again" / "runs.sqlite")
    run_study(load_study(study.path), store, workers=1, progress=False, executor="inline")
    first, second = by_key(first_store), by_key(store)
    assert_same_results(first, second)
    hybrid = [k for k, r in first.items() if r["configuration"] == "fast-hybrid"]
    assert len(hybrid) == 6
    for k in hybrid:  # the stochastic configuration got its per-start seed
        r = first[k]
        assert r["seed"] == solver_seed(study.lhs_seed, r["experiment"], r["start_index"])
        assert r["seed"] == second[k]["seed"]


# -------------------------------------------------------------------------- resume
def test_resume_after_sigkill(tmp_path):
    """Kill a CLI run with SIGKILL mid-run, re-run it: one row per run, as a clean run."""
    path = write_study(tmp_path, name="resume", starts=12)
    study = load_study(path)
    keys = expected_keys(study)
    assert len(keys) == 48
    results = tmp_path / "results"
    db = results / "resume" / "runs.sqlite"
    cmd = [sys.executable, "-m", "idto_study.cli", "run", str(path), "--results", str(results),
           "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    n_before = 0
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if db.exists():
                with ResultStore(db) as s:
                    n_before = len(s)
                if n_before >= 2:
                    break
            time.sleep(0.01)
        assert proc.poll() is None, (
            f"the run ended before it could be killed: rc {proc.returncode}, "
            f"{proc.stderr.read().decode()[-2000:]}")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    with ResultStore(db) as s:
        n_killed = len(s)
        assert set(s.keys()) <= keys
    assert 2 <= n_killed < len(keys), "the kill should land mid-run"

    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert re.search(rf"\b{len(keys) - n_killed} new runs?, {n_killed} already stored", done.stdout)

    with ResultStore(db) as s:
        resumed = by_key(s)
        assert len(s) == len(keys)
    assert set(resumed) == keys

    clean_store = ResultStore(tmp_path / "clean" / "runs.sqlite")
    run_study(study, clean_store, progress=False, executor="inline")
    assert_same_results(resumed, by_key(clean_store))
    clean_store.close()


# -------------------------------------------------------------------------- Exp 4
def _task(study, configuration: str, x0, *, start_index: int = 0) -> dict:
    """A hand-made Exp 4 task: replan Exp 3 from ``x0``."""
    return dict(study=study.name, problem=study.problem("exp3"),
                preset=study.preset(configuration), experiment="exp4",
                scenario="exp3", configuration=configuration, ablation={},
                ablation_label="", start_index=start_index, x0=[float(v) for v in x0],
                seed=solver_seed(study.lhs_seed, "exp4", start_index), workers=1,
                group_from_start=True)


def test_exp4_group_of_constructed_starts(tmp_path):
    study = load_study(write_study(tmp_path, name="exp4", extra=EXP4, fuel_problem=True,
                                   ablation=False))
    pf = study.problem_file
    m2, m3 = TrajectoryModel(pf.problem("exp2")), TrajectoryModel(pf.problem("exp3"))
    tol = pf.model.feasibility_tol

    def start_c(x):
        return float(m3.evaluate(np.asarray(x, float)).c_max.max())

    # (a) an Exp 2 design, feasible there, that crashes into Exp 3's third sphere
    crash = np.array(EXP2_DESIGN_CRASHING_EXP3)
    assert m2.evaluate(crash).c_max.max() <= tol
    c3 = dict(zip(m3.constraint_names, m3.evaluate(crash).c_max[0]))
    assert c3["sphere_3"] > tol and max(v for k, v in c3.items() if k != "sphere_3") <= tol
    # (b) a feasible Exp 3 design away from the optimum (t_f 2 s too long): the solver moves it
    moved = np.array(EXP3_OPTIMUM)
    moved[6] += 2.0
    assert start_c(moved) <= tol
    # (c) a feasible Exp 3 design and a one-evaluation budget: the design stays
    stays = np.array(EXP3_OPTIMUM)
    assert start_c(stays) <= tol

    cases = [("fast-ip", crash, "Crash"), ("fast-ip", moved, "Improved"),
             ("frozen-ip", stays, "Same")]
    for i, (conf, x0, expected) in enumerate(cases):
        out = run_task(_task(study, conf, x0, start_index=i))
        rec = out["record"]
        assert out["key"] == task_key(out["task"])
        oracle = exp4_group(start_c(x0), x0, rec["x"], tol=tol)
        assert rec["group"] == oracle == expected, (expected, rec["group"], rec["status"])
        np.testing.assert_array_equal(rec["x0"], x0)
    # the moved design really moved, and to a feasible design
    rec = run_task(_task(study, "fast-ip", moved))["record"]
    assert rec["success"] and np.linalg.norm(np.subtract(rec["x"], moved)) > tol


def mark_failed(store: ResultStore, record: dict) -> None:
    """Store ``record`` again as a failure, its inputs kept (a source run that no longer
    gives a successful design)."""
    rec = dict(record, success=False)
    key = rec.pop("key")
    meta = {k: rec.pop(k) for k in ("study", "experiment", "configuration", "start_index",
                                   "ablation_hash", "scenario", "ablation_label",
                                   "input_hash", "config_hash")}
    store.put(key, rec, meta=meta, replace=True)


def test_exp4_takes_exactly_the_successful_source_designs(tmp_path):
    study = load_study(write_study(tmp_path, name="exp4", starts=3, extra=EXP4,
                                   fuel_problem=True, ablation=False))
    store = ResultStore(tmp_path / "results" / "runs.sqlite")
    # without source runs, Exp 4 has nothing to do
    assert expand(study, store)["exp4"] == []
    run_study(study, store, experiments=["exp1"], progress=False, executor="inline")
    src = {r["start_index"]: r for r in store.records()
           if r["experiment"] == "exp1" and r["configuration"] == "fast-hybrid"}
    assert len(src) == 3
    # make one source run a failure, so "successful only" is tested
    failed_idx = min(src)
    mark_failed(store, src[failed_idx])
    good = {i: r for i, r in src.items() if i != failed_idx and r["success"]}
    assert good, "the fast hybrid should solve Exp 1"

    tasks = expand(study, store)["exp4"]
    assert sorted(t["start_index"] for t in tasks) == sorted(good)
    for t in tasks:
        np.testing.assert_array_equal(t["x0"], good[t["start_index"]]["x"])
        assert t["scenario"] == "exp3" and t["group_from_start"]

    summary = run_study(study, store, progress=False, executor="inline")
    exp4 = [r for r in store.records() if r["experiment"] == "exp4"]
    assert sorted(r["start_index"] for r in exp4) == sorted(good)
    assert summary.done == 6 + len(good)  # exp3 (2 x 3) and the Exp 4 replans
    m3 = TrajectoryModel(study.problem_file.problem("exp3"))
    for r in exp4:
        x0 = np.asarray(good[r["start_index"]]["x"])
        np.testing.assert_array_equal(r["x0"], x0)
        assert r["group"] in EXP4_GROUPS
        assert r["group"] == exp4_group(float(m3.evaluate(x0).c_max.max()), x0, r["x"],
                                        tol=study.problem_file.model.feasibility_tol)
    assert all(r["group"] is None for r in store.records() if r["experiment"] != "exp4")
    store.close()


def test_a_replan_whose_source_design_is_gone_is_never_reported(tmp_path):
    """An Exp 4 run whose source run is no longer a success (the source re-ran with other
    inputs) has lost its start: a run refuses to go on beside it, status names it, and
    --rerun-changed removes it, so the report cannot count it."""
    study = load_study(write_study(tmp_path, name="gone", starts=3, extra=EXP4,
                                   fuel_problem=True, ablation=False))
    store = ResultStore(tmp_path / "results" / "runs.sqlite")
    run_study(study, store, progress=False, executor="inline")
    src = sorted((r for r in store.records() if r["experiment"] == "exp1"
                  and r["configuration"] == "fast-hybrid" and r["success"]),
                 key=lambda r: r["start_index"])
    assert src, "the fast hybrid should solve Exp 1"
    mark_failed(store, src[0])
    orphan = task_key(dict(study="gone", experiment="exp4", configuration="fast-ip",
                           ablation={}, start_index=src[0]["start_index"]))
    assert orphan in store.keys()
    with pytest.raises(InputsChanged, match="no longer a successful source run"):
        run_study(study, store, progress=False, executor="inline")
    status = "\n".join(study_status(study, store, store.path, {}).lines)
    assert "1 stored replanning run(s)" in status
    run_study(study, store, progress=False, executor="inline", rerun_changed=True)
    assert orphan not in store.keys()
    exp4 = sorted(r["start_index"] for r in store.records() if r["experiment"] == "exp4")
    assert exp4 == [r["start_index"] for r in src[1:]]
    store.close()


def test_exp4_starts_with_an_ablation_table(tmp_path):
    """Exp 4 starts from the source runs of the same ablation point."""
    study = load_study(write_study(tmp_path, name="exp4abl", extra=EXP4, ablation=True))
    store = ResultStore(tmp_path / "results" / "runs.sqlite")
    run_study(study, store, experiments=["exp1"], progress=False, executor="inline")
    n_ok = sum(r["success"] for r in store.records() if r["configuration"] == "fast-hybrid")
    assert n_ok > 0
    assert len(expand(study, store)["exp4"]) == n_ok
    store.close()


# ------------------------------------------------------------------ bad study files
def _bad(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad_study.toml"
    p.write_text(text)
    return p


def _header(starts: int = 3) -> str:
    return (f'[study]\nname = "bad"\nproblem = "{Path(DEFAULT_PROBLEM_FILE)}"\n'
            f'presets = "{Path(DEFAULT_PRESET_FILE)}"\nstarts = {starts}\nlhs_seed = 1\n')


@pytest.mark.parametrize("text, field", [
    (_header() + '[[experiments]]\nname = "exp1"\nconfigurations = ["nope"]\n',
     r"experiments\[0\]\.configurations: unknown preset 'nope'"),
    (_header() + '[[experiments]]\nname = "exp1"\nconfigurations = ["paper-ip"]\n'
     '[ablation]\nbogus = [1, 2]\n', r"ablation\.bogus"),
    (_header(starts=0) + '[[experiments]]\nname = "exp1"\nconfigurations = ["paper-ip"]\n',
     r"study\.starts"),
    ('[[experiments]]\nname = "exp1"\nconfigurations = ["paper-ip"]\n', r"\[study\]"),
])
def test_bad_study_files(tmp_path, text, field):
    path = _bad(tmp_path, text)
    with pytest.raises(ConfigError, match=field) as exc:
        load_study(path)
    assert str(path) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_unknown_preset_lists_valid_names(tmp_path):
    path = _bad(tmp_path, _header() + '[[experiments]]\nname = "exp1"\n'
                'configurations = ["nope"]\n')
    with pytest.raises(ConfigError, match="paper-hybrid") as exc:
        load_study(path)
    assert "paper-ip" in str(exc.value) and "paper-de" in str(exc.value)


def test_expand_rejects_unknown_names(tmp_path):
    study = load_study(write_study(tmp_path))
    with pytest.raises(ValueError, match=r"--experiments: unknown \['exp9'\]") as exc:
        expand(study, experiments=["exp9"])
    assert "exp1" in str(exc.value) and "exp3" in str(exc.value)
    with pytest.raises(ValueError, match=r"--configurations: unknown \['nope'\]") as exc:
        expand(study, configurations=["nope"])
    assert "fast-hybrid" in str(exc.value) and "fast-ip" in str(exc.value)
    with pytest.raises(ValueError, match="--starts"):
        expand(study, starts=4)
    # the valid subsets work
    plan = expand(study, experiments=["exp3"], configurations=["fast-ip"], starts=2)
    assert list(plan) == ["exp3"]
    assert [(t["configuration"], t["start_index"]) for t in plan["exp3"]] == [
        ("fast-ip", 0), ("fast-ip", 1)]


def test_a_run_is_one_batch_and_interleaves_its_configurations(small):
    """Every run of one invocation records the same batch, and the runs were handed out
    start by start: each start's configurations and experiments side by side."""
    _, store, _ = small
    recs = store.records()  # in the order stored (inline: the order handed out)
    assert len({r["batch"] for r in recs}) == 1
    starts = [r["start_index"] for r in recs]
    assert starts == sorted(starts)
    assert len({(r["experiment"], r["configuration"]) for r in recs if r["start_index"] == 0}) == 4


def test_execution_phases_put_sources_first_and_the_rest_together():
    from types import SimpleNamespace as NS

    from idto_study.runners.studies.runs import execution_phases
    exps = [NS(name="exp1", starts_from=None), NS(name="exp2", starts_from=None),
            NS(name="exp3", starts_from=None), NS(name="exp4", starts_from=("exp2", "h")),
            NS(name="exp5", starts_from=("exp4", "h"))]
    got = [[e.name for e in p] for p in execution_phases(exps)]
    assert got == [["exp2"], ["exp4"], ["exp1", "exp3", "exp5"]]
    assert [[e.name for e in p] for p in execution_phases(exps[:3])] == [["exp1", "exp2", "exp3"]]
