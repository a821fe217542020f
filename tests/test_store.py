"""Tests for :mod:`runners.engine.store` (SQLite results store)."""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import os
import pickle
import signal
import sqlite3
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from idto_study.runners.engine.codec import from_jsonable, to_jsonable
from idto_study.runners.engine.keys import ablation_hash, run_key
from idto_study.runners.engine.store import ResultStore

SPAWN = mp.get_context("spawn")


# ----------------------------------------------------------------------------
# helpers run in child processes (module level so that spawn can import them)
# ----------------------------------------------------------------------------
def _concurrent_writer(path: str, worker: int, n: int, barrier) -> None:
    with ResultStore(path, timeout=60.0) as store:
        barrier.wait(timeout=60)
        for i in range(n):
            store.put(
                f"w{worker}-{i:04d}",
                {"worker": worker, "i": i, "x": np.arange(10, dtype=float) * i},
                meta={"experiment": f"w{worker}", "start_index": i},
            )


def _crash_writer(path: str, ready, n_ready: int) -> None:
    rng = np.random.default_rng(0)
    with ResultStore(path) as store:
        i = 0
        while True:  # runs until the parent SIGKILLs us
            payload = rng.standard_normal(20_000)
            store.put(
                f"run-{i:06d}",
                {"i": i, "n": payload.size, "checksum": float(payload.sum()), "payload": payload},
                meta={"study": "crash", "start_index": i},
            )
            i += 1
            if i == n_ready:
                ready.set()


@dataclasses.dataclass
class _Settings:
    tol: float
    path: Path
    n: np.int64


# ----------------------------------------------------------------------------
# JSON helpers and keys
# ----------------------------------------------------------------------------
def test_to_jsonable_types():
    obj = {
        "arr": np.array([[1.0, np.nan], [np.inf, -np.inf]]),
        "i": np.int32(3),
        "b": np.bool_(True),
        "f": np.float32(0.5),
        "dc": _Settings(tol=1e-6, path=Path("/tmp/x"), n=np.int64(4)),
        "t": (1, 2),
        "s": {3, 1, 2},
        2: "int key",
    }
    out = to_jsonable(obj)
    json.dumps(out, allow_nan=False)  # strict JSON
    assert out["arr"] == [[1.0, "nan"], ["inf", "-inf"]]
    assert out["i"] == 3 and type(out["i"]) is int
    assert out["b"] is True
    assert out["f"] == 0.5
    assert out["dc"] == {"tol": 1e-6, "path": "/tmp/x", "n": 4}
    assert out["t"] == [1, 2] and out["s"] == [1, 2, 3]
    assert out["2"] == "int key"
    back = from_jsonable(out)
    assert math.isnan(back["arr"][0][1]) and back["arr"][1] == [math.inf, -math.inf]
    with pytest.raises(TypeError):
        to_jsonable({"bad": object()})


def test_ablation_hash_invariant_to_key_order():
    a = {"tol": 1e-6, "max_iter": 100, "nested": {"x": 1, "y": [1, 2]}}
    b = {"nested": {"y": [1, 2], "x": 1}, "max_iter": 100, "tol": 1e-6}
    assert ablation_hash(a) == ablation_hash(b)
    assert len(ablation_hash(a)) == 12
    assert all(c in "0123456789abcdef" for c in ablation_hash(a))
    assert ablation_hash(a) != ablation_hash({**a, "max_iter": 101})
    assert ablation_hash({"n": np.int64(3)}) == ablation_hash({"n": 3})


def test_run_key_sorted_and_stable():
    h = ablation_hash({"tol": 1e-6})
    k1 = run_key(experiment="exp1", configuration="paper-ip", start=3, settings=h)
    k2 = run_key(start=np.int64(3), settings=h, configuration="paper-ip", experiment="exp1")
    assert k1 == k2 == f"configuration=paper-ip|experiment=exp1|settings={h}|start=3"
    with pytest.raises(ValueError):
        run_key(a="x|y")
    with pytest.raises(TypeError):
        run_key(a={"x": 1})
    with pytest.raises(ValueError):
        run_key()


# ----------------------------------------------------------------------------
# store basics
# ----------------------------------------------------------------------------
def test_creates_parent_dirs_and_schema(tmp_path):
    path = tmp_path / "a" / "b" / "store.sqlite"
    with ResultStore(path) as store:
        assert len(store) == 0 and store.keys() == set()
    assert path.exists()
    with sqlite3.connect(path) as con:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert {"runs", "environment", "environment_history"} <= tables
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_amend_adds_fields_in_place(tmp_path):
    """A derived figure added later keeps the run's meta, position and other fields."""
    with ResultStore(tmp_path / "s.sqlite") as store:
        store.put("a", {"x": [1.0], "t": 0.5}, meta={"study": "s", "configuration": "c"})
        store.put("b", {"x": [2.0]}, meta={"study": "s", "configuration": "c"})
        store.amend("a", {"dense": {"feasible": np.bool_(True), "max_violation": math.inf}})
        got = store.get("a", with_meta=True)
        assert got["x"] == [1.0] and got["t"] == 0.5 and got["configuration"] == "c"
        assert got["dense"] == {"feasible": True, "max_violation": math.inf}
        assert [r["key"] for r in store.records()] == ["a", "b"]  # order kept
        with pytest.raises(KeyError):
            store.amend("missing", {"dense": {}})


def test_put_get_roundtrip_numpy_nan_inf(tmp_path):
    x = np.linspace(0.0, 1.0, 7)
    x[2] = np.nan
    record = {
        "x": x,
        "U": np.arange(6).reshape(2, 3),
        "cost": np.float64(np.inf),
        "neg": -math.inf,
        "bad": float("nan"),
        "ok": np.bool_(False),
        "n_iter": np.int64(12),
        "nested": {"solver": "ipopt", "times": [0.1, math.nan]},
        "file": Path("out/run.npz"),
        "none": None,
    }
    with ResultStore(tmp_path / "s.sqlite") as store:
        store.put("k1", record, meta={"study": "s", "configuration": "paper-ip"})
        got = store.get("k1")
    # reopen: data survives the connection
    with ResultStore(tmp_path / "s.sqlite") as store:
        assert store.get("k1") == got
    np.testing.assert_array_equal(np.asarray(got["x"]), x)  # NaN-aware equality
    assert got["U"] == [[0, 1, 2], [3, 4, 5]]
    assert got["cost"] == math.inf and got["neg"] == -math.inf
    assert math.isnan(got["bad"])
    assert got["ok"] is False and got["n_iter"] == 12
    assert got["nested"]["solver"] == "ipopt" and math.isnan(got["nested"]["times"][1])
    assert got["file"] == "out/run.npz" and got["none"] is None
    assert "study" not in got  # get() returns the record only ...
    merged = ResultStore(tmp_path / "s.sqlite").get("k1", with_meta=True)
    assert merged["study"] == "s" and merged["key"] == "k1"  # ... unless asked
    # stored JSON is strict (no NaN/Infinity tokens)
    con = sqlite3.connect(tmp_path / "s.sqlite")
    raw = con.execute("SELECT record FROM runs WHERE key='k1'").fetchone()[0]
    con.close()
    json.loads(raw, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))


def test_has_keys_len_delete(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        for i in range(5):
            store.put(f"k{i}", {"i": i})
        assert len(store) == 5
        assert store.has("k3") and "k3" in store and not store.has("nope")
        assert store.keys() == {f"k{i}" for i in range(5)}
        with pytest.raises(KeyError):
            store.get("nope")
        assert store.delete(["k1", "k3", "missing"]) == 2
        assert store.delete("k0") == 1
        assert store.delete([]) == 0
        assert store.keys() == {"k2", "k4"} and len(store) == 2


def test_duplicate_key_raises_and_replace(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        store.put("a", {"v": 1}, meta={"experiment": "e1"})
        store.put("b", {"v": 2})
        with pytest.raises(KeyError):
            store.put("a", {"v": 99})
        assert store.get("a") == {"v": 1}
        store.put("a", {"v": 3}, meta={"experiment": "e2"}, replace=True)
        assert store.get("a") == {"v": 3}
        assert len(store) == 2
        recs = store.records()
        assert [r["key"] for r in recs] == ["b", "a"]  # replacement moves to the end
        assert recs[1]["experiment"] == "e2"
        # replace=True on a new key is a plain insert
        store.put("c", {"v": 4}, replace=True)
        assert len(store) == 3


def test_meta_must_be_flat(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        with pytest.raises(TypeError):
            store.put("a", {"v": 1}, meta={"nested": {"x": 1}})
        with pytest.raises(TypeError):
            store.put("b", {"v": object()})
        assert len(store) == 0


def test_environment_stored_once_with_history(tmp_path):
    path = tmp_path / "s.sqlite"
    env_a = {"host": "machine-a", "numpy": np.__version__, "cpus": 8}
    env_b = {"host": "machine-b", "numpy": np.__version__, "cpus": 64}
    with ResultStore(path) as store:
        assert store.environment() == {}
        store.record_environment(env_a)
        store.record_environment(dict(reversed(list(env_a.items()))))  # same values: no-op
        assert store.environment() == env_a
        assert len(store.environment_history()) == 1
    with ResultStore(path) as store:  # resumed on another machine
        store.record_environment(env_b)
        assert store.environment() == env_a  # first one kept
        hist = store.environment_history()
        assert [h["info"]["host"] for h in hist] == ["machine-a", "machine-b"]
        assert all(isinstance(h["recorded"], float) for h in hist)
        assert hist[0]["recorded"] <= hist[1]["recorded"]
        store.record_environment(env_a)  # back on the first machine: visible too
        assert [h["info"]["host"] for h in store.environment_history()] == [
            "machine-a",
            "machine-b",
            "machine-a",
        ]


def test_records_and_to_dataframe(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        assert list(store.to_dataframe().columns) == ["key"]
        for i in range(3):
            store.put(
                run_key(experiment="exp1", start=i),
                {
                    "cost": float(i) if i != 1 else math.nan,
                    "solver": {"name": "snopt", "stats": {"iters": 10 + i}},
                    "x": np.arange(3) + i,
                },
                meta={"study": "s1", "experiment": "exp1", "configuration": "paper-ip", "start_index": i},
            )
        recs = store.records()
        assert [r["start_index"] for r in recs] == [0, 1, 2]
        assert recs[0]["study"] == "s1" and recs[0]["solver"]["name"] == "snopt"
        df = store.to_dataframe()
    assert len(df) == 3
    expected = {"key", "study", "experiment", "configuration", "start_index", "cost",
                "solver.name", "solver.stats.iters", "x"}
    assert set(df.columns) == expected
    assert df["key"].tolist() == [r["key"] for r in recs]
    assert df["solver.stats.iters"].tolist() == [10, 11, 12]
    assert df["x"].iloc[2] == [2, 3, 4]  # lists kept as Python lists
    assert math.isnan(df["cost"].iloc[1])
    # the indexed meta columns are plain SQL columns, readable by pandas directly
    con = sqlite3.connect(tmp_path / "s.sqlite")
    sql = pd.read_sql("SELECT key, experiment, start_index FROM runs WHERE start_index >= 1 "
                      "ORDER BY seq", con)
    con.close()
    assert sql["start_index"].tolist() == [1, 2]


def test_pickle_reopens_by_path(tmp_path):
    store = ResultStore(tmp_path / "s.sqlite")
    store.put("a", {"v": 1})
    clone = pickle.loads(pickle.dumps(store))
    assert clone.get("a") == {"v": 1} and clone.path == store.path
    clone.close()
    store.close()
    store.close()  # idempotent
    with pytest.raises(ValueError):
        store.has("a")


# ----------------------------------------------------------------------------
# multi-process behaviour
# ----------------------------------------------------------------------------
def test_concurrent_writers(tmp_path):
    path = str(tmp_path / "shared" / "store.sqlite")  # created concurrently by the workers
    n = 200
    barrier = SPAWN.Barrier(2)
    procs = [SPAWN.Process(target=_concurrent_writer, args=(path, w, n, barrier)) for w in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    for p in procs:
        if p.is_alive():
            p.kill()
        assert p.exitcode == 0
    with ResultStore(path) as store:
        assert len(store) == 2 * n
        assert store.keys() == {f"w{w}-{i:04d}" for w in range(2) for i in range(n)}
        df = store.to_dataframe()
    assert sorted(df["i"].tolist()) == sorted(list(range(n)) * 2)
    con = sqlite3.connect(path)
    seqs = [s for (s,) in con.execute("SELECT seq FROM runs ORDER BY seq")]
    con.close()
    assert seqs == list(range(1, 2 * n + 1))


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_leaves_only_whole_rows(tmp_path):
    path = tmp_path / "crash.sqlite"
    n_ready = 20
    ready = SPAWN.Event()
    proc = SPAWN.Process(target=_crash_writer, args=(str(path), ready, n_ready))
    proc.start()
    try:
        assert ready.wait(timeout=60), "child did not write its rows in time"
        time.sleep(0.05)  # let it get into the middle of further writes
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(timeout=30)
    assert proc.exitcode == -signal.SIGKILL

    # the raw file is consistent and every row is complete, valid JSON
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = con.execute("SELECT key, seq, meta, record FROM runs ORDER BY seq").fetchall()
    con.close()
    assert len(rows) >= n_ready
    for seq, (key, s, meta_json, record_json) in enumerate(rows, start=1):
        assert s == seq
        rec = json.loads(record_json)
        meta = json.loads(meta_json)
        assert key == f"run-{rec['i']:06d}" and meta["start_index"] == rec["i"] == seq - 1
        assert len(rec["payload"]) == rec["n"] == 20_000
        assert math.isclose(sum(rec["payload"]), rec["checksum"], rel_tol=1e-9, abs_tol=1e-6)

    # the store reopens cleanly and resume works
    with ResultStore(path) as store:
        assert len(store) == len(rows)
        done = store.keys()
        assert {f"run-{i:06d}" for i in range(n_ready)} <= done
        store.put(f"run-{len(rows):06d}", {"i": len(rows)})
        assert len(store) == len(rows) + 1
