"""No command overwrites or deletes a file it did not write, and every write failure is
one line (issue 37: the probes of a careless or unlucky user, as subprocesses).

A user's file is planted at the output target of every writing command (``export``,
``trajectory --out``, ``report --out``, ``fly --html``, ``reproduce --out``) and must
survive byte for byte; the store a command reads is never its output; a full disk
(a small tmpfs, where this process may mount one) gives one line and leaves no partial
file; ``fly`` prints its result before its replay is written.
"""
from __future__ import annotations

import contextlib
import hashlib
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from mounts import fill, read_only_folder, small_disk
from test_cli import assert_user_error

from idto_study.report.atomic import LEDGER, REPORT_MARK

REPO = Path(__file__).resolve().parent.parent
REFERENCE = REPO / "results" / "reference"


def cli(cwd: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def results(tmp_path) -> Path:
    """A copy of the committed paper store (the commands must not touch the original)."""
    src = REFERENCE / "paper" / "runs.sqlite"
    if not src.is_file():
        pytest.skip(f"no committed reference store {src}")
    (tmp_path / "res" / "paper").mkdir(parents=True)
    copy = tmp_path / "res" / "paper" / "runs.sqlite"
    shutil.copy(src, copy)
    from idto_study.runners.engine.store import ResultStore
    with ResultStore(copy) as store:  # a few runs: the commands' behaviour, not their speed
        keys = sorted(store.keys())
        store.delete([k for k in keys if not ("experiment=exp3" in k and "paper-ip" in k
                                              and ("|start=0|" in k or "|start=1|" in k))])
    return tmp_path / "res"


@contextlib.contextmanager
def full_disk(where: Path) -> Iterator[Path]:
    """A tiny tmpfs at ``where``, filled: no output fits, however small."""
    with small_disk(where, "64k") as disk:
        fill(disk, 0)
        yield disk


def left(folder: Path) -> list[str]:
    """What a failed command left in a filled disk (the filler aside)."""
    return sorted(p.name for p in folder.iterdir() if p.name != "filler")


def test_export_never_overwrites_the_store_it_reads_or_a_users_file(tmp_path, results):
    store = results / "paper" / "runs.sqlite"
    before = digest(store)
    p = cli(tmp_path, "export", "paper", "--results", str(results), "--out", str(store))
    assert_user_error(p, "runs.sqlite", "reads")
    assert digest(store) == before
    mine = tmp_path / "mine.csv"
    mine.write_text("my own data\n")
    p = cli(tmp_path, "export", "paper", "--results", str(results), "--out", str(mine))
    assert_user_error(p, "mine.csv", "not written by idto-study", "--force")
    assert mine.read_text() == "my own data\n"
    study = tmp_path / "study.toml"
    study.write_text("[study]\nname = 'x'\n")
    assert_user_error(cli(tmp_path, "export", "paper", "--results", str(results),
                          "--out", str(study)), "study.toml")
    assert study.read_text() == "[study]\nname = 'x'\n"
    assert_user_error(cli(tmp_path, "export", "paper", "--results", str(results),
                          "--out", str(tmp_path)), "is a folder")
    # its own output, unchanged since, is replaced; once edited by hand it is the user's
    out = tmp_path / "runs.csv"
    for _ in range(2):
        p = cli(tmp_path, "export", "paper", "--results", str(results), "--out", str(out))
        assert p.returncode == 0, p.stderr
    assert (tmp_path / LEDGER).is_file()
    out.write_text(out.read_text() + "an edit\n")
    assert_user_error(cli(tmp_path, "export", "paper", "--results", str(results),
                          "--out", str(out)), "changed since")
    p = cli(tmp_path, "export", "paper", "--results", str(results), "--out", str(out), "--force")
    assert p.returncode == 0 and "an edit" not in out.read_text()
    assert digest(store) == before
    assert not list(tmp_path.glob(".*.tmp-*"))  # no temporary sibling left behind


def test_trajectory_never_overwrites_a_users_file(tmp_path):
    mine = tmp_path / "notes.txt"
    mine.write_text("keep me\n")
    p = cli(tmp_path, "trajectory", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14", "--objective",
            "fuel", "--samples", "50", "--csv", "--out", str(mine))
    assert_user_error(p, "notes.txt", "not written by idto-study")
    assert mine.read_text() == "keep me\n"
    p = cli(tmp_path, "trajectory", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14", "--objective",
            "fuel", "--samples", "50", "--csv", "--out", str(tmp_path / "t.csv"))
    assert p.returncode == 0 and (tmp_path / "t.csv").read_text().count("\n") == 51


def test_report_never_deletes_a_folder_it_did_not_build(tmp_path, results):
    mydata = tmp_path / "mydata"
    mydata.mkdir()
    (mydata / "experiment.csv").write_text("x\n")
    (mydata / "notes.md").write_text("n\n")
    p = cli(tmp_path, "report", "paper", "--results", str(results), "--out", str(mydata))
    assert_user_error(p, "mydata", REPORT_MARK, "--force")
    assert sorted(q.name for q in mydata.iterdir()) == ["experiment.csv", "notes.md"]
    out = tmp_path / "rep"
    for _ in range(2):  # its own report folder is replaced whole
        p = cli(tmp_path, "report", "paper", "--results", str(results), "--out", str(out))
        assert p.returncode == 0, p.stderr
    assert (out / REPORT_MARK).is_file() and (out / "report.md").is_file()
    # reproduce refuses a report folder of the user's before it runs anything
    root = tmp_path / "root"
    (root / "paper-fuel").mkdir(parents=True)
    (root / "paper-fuel" / "draft.md").write_text("d\n")
    p = cli(tmp_path, "reproduce", "--starts", "1", "--results", str(tmp_path / "r2"),
            "--out", str(root), timeout=120)
    assert_user_error(p, "paper-fuel", REPORT_MARK)
    assert (root / "paper-fuel" / "draft.md").read_text() == "d\n"
    assert not (tmp_path / "r2").exists()  # nothing ran


def test_fly_checks_its_replay_target_first_and_shows_the_result_before_writing_it(tmp_path):
    mine = tmp_path / "replay.html"
    mine.write_text("<p>mine</p>")
    p = cli(tmp_path, "fly", "--preset", "realtime", "--no-replan", "--html", str(mine))
    assert_user_error(p, "replay.html", "not written by idto-study")
    assert mine.read_text() == "<p>mine</p>" and p.stdout == ""  # refused before flying
    with full_disk(tmp_path / "full") as full:
        p = cli(tmp_path, "fly", "--preset", "realtime", "--no-replan", "--json",
                "--html", str(full / "r.html"))
        line = assert_user_error(p, "no space left")
        assert '"goal_miss"' in p.stdout, (p.stdout, line)  # the flight's result came first
        assert left(full) == []


def _export_and_report_fail(tmp_path: Path, results: Path, folder: Path, cause: str) -> None:
    """``export`` and ``report`` into ``folder`` each fail with one line naming ``cause``."""
    assert_user_error(cli(tmp_path, "export", "paper", "--results", str(results),
                          "--out", str(folder / "x.csv")), cause)
    assert_user_error(cli(tmp_path, "report", "paper", "--results", str(results),
                          "--out", str(folder / "rep")), cause)


def test_a_full_disk_is_one_line_and_leaves_nothing_behind(tmp_path, results):
    with full_disk(tmp_path / "full") as full:
        _export_and_report_fail(tmp_path, results, full, "no space left on device")
        assert left(full) == []


def test_stored_designs_read_back_and_other_records_are_named(tmp_path):
    """An ablation run with ``log_domain = "nan"`` reads back (the codec turns the string
    "nan" into a float); a peers row is no IDTO run: one line, not ``KeyError: 'x'``."""
    from idto_study.api import stored_design
    from idto_study.runners.engine.store import ResultStore
    abl = REFERENCE / "ablation-fidelity" / "runs.sqlite"
    peers = REFERENCE / "peers" / "runs.sqlite"
    if not (abl.is_file() and peers.is_file()):
        pytest.skip("no committed ablation-fidelity / peers stores")
    nan_runs = 0
    with ResultStore(abl, readonly=True) as s:
        for r in s.records():
            doc = s.inputs(s.get(r["key"], with_meta=True).get("config_hash") or "")
            if doc and isinstance(doc["problem"]["model"].get("log_domain"), float):
                nan_runs += 1
                prob, _ = stored_design("ablation-fidelity", r["key"], REFERENCE)
                assert prob.model.log_domain == "nan"
                break
    assert nan_runs == 1
    with ResultStore(peers, readonly=True) as s:
        pkey = next(iter(s.keys()))
    p = cli(tmp_path, "trajectory", "--study", "peers", "--results", str(REFERENCE), "--key", pkey)
    assert_user_error(p, "not an IDTO run")


def test_benchmarks_and_optima_never_overwrite_a_users_file(tmp_path):
    """A benchmark refuses its result target before it starts; ``optima --out`` refuses
    a file that is not an optima file; the committed result files are the tool's own
    (the ledger holds their hashes, so a benchmark may replace them)."""
    mine = tmp_path / "mine.json"
    mine.write_text("mine\n")
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "solvers.py"), "--starts", "1",
                        "--json", str(mine)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "mine.json" in p.stderr
    assert mine.read_text() == "mine\n"
    csv = tmp_path / "data.csv"
    csv.write_text("a,b\n1,2\n")
    assert_user_error(cli(tmp_path, "optima", "--check", "-e", "3", "--objectives", "fuel",
                          "--out", str(csv)), "data.csv")
    assert csv.read_text() == "a,b\n1,2\n"
    import json
    ledger = json.loads((REPO / "benchmarks" / LEDGER).read_text())
    results = sorted(p.name for p in (REPO / "benchmarks").glob("*-result*.json"))
    assert sorted(ledger) == results
    assert all(ledger[n] == digest(REPO / "benchmarks" / n) for n in results)


def test_a_read_only_folder_is_one_line(tmp_path, results):
    with read_only_folder(tmp_path / "ro") as ro:
        _export_and_report_fail(tmp_path, results, ro, "read-only file system")
        assert_user_error(cli(tmp_path, "trajectory", "-e", "3", "--design",
                              "1,2,-1,0.5,2,-3,14", "--samples", "50", "--out",
                              str(ro / "t.csv")), "read-only file system")
        assert list(ro.iterdir()) == []
