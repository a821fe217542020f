"""Reports of partial stores, and reports built whole or not at all.

The stores are slices of the committed reference stores (``results/reference``), copied
flight by flight (run by run) through the :class:`runners.engine.store.ResultStore` API: nothing
is flown or solved here.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from report.atomic import NotAReportFolder, NothingToReport, building, relocate
from report.build import build_report
from report.compare import build_comparison
from report.mission_report import HIDDEN, build_mission_report
from runners.engine.store import ResultStore
from study.mission_file import load_mission_study

ROOT = Path(__file__).resolve().parents[1]
MISSION_STORE = ROOT / "results" / "reference" / "mission" / "runs.sqlite"
PAPER_STORE = ROOT / "results" / "reference" / "paper-fuel" / "runs.sqlite"
CONFIGURATIONS = ["paper-hybrid", "paper-ip", "paper-de", "converged-ip", "converged-hybrid",
                  "realtime"]

pytestmark = pytest.mark.skipif(not (MISSION_STORE.exists() and PAPER_STORE.exists()),
                                reason="the reference stores are not checked out")


# --------------------------------------------------------------------------- helpers
def copy_runs(src: Path, dst: Path, keys: list[str]) -> Path:
    """A new store at ``dst`` holding the runs ``keys`` of ``src`` (meta, record, inputs
    and environment as stored)."""
    with ResultStore(src, readonly=True) as s, ResultStore(dst) as d:
        d.record_environment(s.environment())
        for key in keys:
            record = s.get(key)
            merged = s.get(key, with_meta=True)
            meta = {k: v for k, v in merged.items() if k != "key" and k not in record}
            doc = s.inputs(meta["config_hash"]) if meta.get("config_hash") else None
            d.put(key, record, meta=meta, inputs=doc)
    return dst


def flights(configurations: list[str], missions: list[str]) -> list[str]:
    return [f"{c}/{m}" for c in configurations for m in missions]


@pytest.fixture(scope="module")
def problem():
    return load_mission_study(ROOT / "study" / "mission.toml").problem


def mission_report(tmp_path: Path, problem, keys: list[str], name: str = "rep", **kw) -> dict:
    store = copy_runs(MISSION_STORE, tmp_path / "runs.sqlite", keys)
    return build_mission_report(store, tmp_path / name, study_name="mission", problem=problem,
                                **kw)


def assert_whole(info: dict, out: Path) -> str:
    """Every file returned is in ``out``, no CSV is empty, no temporary folder is left;
    returns report.md."""
    assert Path(info["markdown"]) == out / "report.md"
    for f in info["files"]:
        assert Path(f).parent == out and Path(f).is_file(), f
    assert sorted(p.name for p in out.iterdir()) == sorted(Path(f).name for f in info["files"])
    for csv in out.glob("*.csv"):
        assert csv.stat().st_size > 50, csv
        assert len(pd.read_csv(csv)) >= 1, csv
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    return Path(info["markdown"]).read_text(encoding="utf-8")


# --------------------------------------------------------------------------- partial stores
def test_only_the_hidden_mission(tmp_path, problem):
    info = mission_report(tmp_path, problem, flights(CONFIGURATIONS, [HIDDEN]))
    md = assert_whole(info, tmp_path / "rep")
    names = {Path(f).name for f in info["files"]}
    assert {"missions_all.csv", "missions_hidden.csv", "missions_paired.csv",
            "missions_reveal.csv", "mission_paths.png", "mission_histories.png",
            "replay.html", "report.md"} <= names
    assert "missions_random.csv" not in names
    assert "No random missions in this store: the randomised-mission tables are left out." in md
    assert "## Randomised missions" not in md and f"## {HIDDEN}" in md
    assert info["n_flights"] == 6 and len(info["missing"]) == 1


def test_only_random_missions(tmp_path, problem):
    info = mission_report(tmp_path, problem,
                          flights(["paper-hybrid", "realtime"], ["random-001", "random-002",
                                                                 "random-003"]))
    md = assert_whole(info, tmp_path / "rep")
    names = {Path(f).name for f in info["files"]}
    assert {"missions_all.csv", "missions_random.csv", "missions_paired.csv"} <= names
    assert not names & {"missions_hidden.csv", "mission_paths.png", "mission_histories.png",
                        "replay.html"}
    assert f"No {HIDDEN} flight in this store" in md
    assert f"## {HIDDEN}" not in md and "mission_paths.png" not in md and "replay.html" not in md
    assert "## Randomised missions" in md and "## Paired" in md and "## Findings" in md


def test_one_configuration_without_the_paired_base(tmp_path, problem):
    info = mission_report(tmp_path, problem, flights(["realtime"], [HIDDEN, "random-001"]),
                          configurations=CONFIGURATIONS)
    md = assert_whole(info, tmp_path / "rep")
    names = {Path(f).name for f in info["files"]}
    assert "missions_paired.csv" not in names and "## Paired" not in md
    assert "No paper-hybrid flights in this store: the paired comparison" in md
    assert ("No flights of paper-hybrid, paper-ip, paper-de, converged-ip, converged-hybrid "
            "in this store") in md
    assert "(the only configuration)" in md
    assert list(pd.read_csv(tmp_path / "rep" / "missions_all.csv")["Configuration"]) == [
        "realtime"]


def test_the_paired_base_alone(tmp_path, problem):
    md = assert_whole(mission_report(tmp_path, problem, flights(["paper-hybrid"], [HIDDEN])),
                      tmp_path / "rep")
    assert "Only paper-hybrid in this store, nothing to pair it with" in md
    assert "No random missions" in md and "## Paired" not in md


def test_one_flight(tmp_path, problem):
    info = mission_report(tmp_path, problem, ["paper-ip/random-005"])
    md = assert_whole(info, tmp_path / "rep")
    assert info["n_flights"] == 1
    assert "1 flights (1 configuration, 1 mission)" in md
    assert f"No {HIDDEN} flight in this store" in md and "No paper-hybrid flights" in md
    assert "## Agreement" in md  # one configuration agrees with itself on its mission


def test_an_interrupted_run(tmp_path, problem):
    """paper-hybrid flew three missions, paper-ip one before the run stopped."""
    keys = flights(["paper-hybrid"], [HIDDEN, "random-001", "random-002"]) + ["paper-ip/"
                                                                             + HIDDEN]
    info = mission_report(tmp_path, problem, keys, configurations=CONFIGURATIONS)
    md = assert_whole(info, tmp_path / "rep")
    assert "different numbers of missions (paper-hybrid 3, paper-ip 1" in md
    paired = pd.read_csv(tmp_path / "rep" / "missions_paired.csv")
    assert paired["Missions"].tolist() == [1]  # only the mission both flew
    assert "| 1 |" in md.split("## Agreement")[1].split("##")[0]


def test_a_crashed_hidden_flight_logs_no_path(tmp_path, problem):
    store = copy_runs(MISSION_STORE, tmp_path / "runs.sqlite", ["realtime/random-001"])
    with ResultStore(store, readonly=True) as s:
        meta = {k: v for k, v in s.get("realtime/random-001", with_meta=True).items()
                if k in ("study", "experiment", "config_hash", "input_hash")}
    crashed = dict(mission=HIDDEN, success=False, status="crashed", message="RuntimeError: x",
                   reached_goal=False, entered_sphere=False, limits_held=False, n_replans=0,
                   on_time=0, late=0, failed=0, replans=[])
    with ResultStore(store) as s:
        s.put(f"realtime/{HIDDEN}", crashed,
              meta=dict(meta, configuration="realtime", start_index=0, mission=HIDDEN))
    info = build_mission_report(store, tmp_path / "rep", study_name="mission", problem=problem)
    md = assert_whole(info, tmp_path / "rep")
    assert f"No {HIDDEN} flight logged its path" in md
    assert f"No {HIDDEN} flight logged its time histories" in md
    assert not (tmp_path / "rep" / "replay.html").exists()
    assert f"## {HIDDEN}" in md  # its table is there: the flight failed


def test_an_empty_store_is_nothing_to_report(tmp_path, problem):
    """A run interrupted before its first flight leaves a store with no rows."""
    store = tmp_path / "runs.sqlite"
    ResultStore(store).close()
    with pytest.raises(NothingToReport) as exc:
        build_mission_report(store, tmp_path / "rep", study_name="mission", problem=problem)
    msg = str(exc.value)
    assert "\n" not in msg and str(store) in msg and "holds no flights" in msg
    assert "idto-study run mission" in msg
    assert isinstance(exc.value, ValueError)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs.sqlite"]  # nothing written


def test_a_missing_store_is_file_not_found(tmp_path, problem):
    with pytest.raises(FileNotFoundError):
        build_mission_report(tmp_path / "nope.sqlite", tmp_path / "rep", study_name="m",
                             problem=problem)
    assert not (tmp_path / "nope.sqlite").exists() and not (tmp_path / "rep").exists()


# --------------------------------------------------------------------------- atomicity
def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_failing_mission_report_leaves_the_previous_one(tmp_path, problem, monkeypatch):
    keys = flights(["paper-hybrid", "paper-ip"], [HIDDEN, "random-001"])
    info = mission_report(tmp_path, problem, keys)
    out = tmp_path / "rep"
    before, around = _snapshot(out), sorted(p.name for p in tmp_path.iterdir())

    def broken(*args, **kwargs):
        raise RuntimeError("figure failed")
    monkeypatch.setattr("report.mission_report.fig_hidden_histories", broken)
    with pytest.raises(RuntimeError, match="figure failed"):
        build_mission_report(tmp_path / "runs.sqlite", out, study_name="mission",
                             problem=problem)
    assert _snapshot(out) == before  # untouched, byte for byte
    assert sorted(p.name for p in tmp_path.iterdir()) == around  # no temporary folder left
    # and with no previous report, no folder at all
    with pytest.raises(RuntimeError, match="figure failed"):
        build_mission_report(tmp_path / "runs.sqlite", tmp_path / "new", study_name="mission",
                             problem=problem)
    assert sorted(p.name for p in tmp_path.iterdir()) == around
    assert info["markdown"] == out / "report.md"


def test_a_new_report_replaces_the_old_one_whole(tmp_path, problem):
    """A full report, then a report of a store without random missions: the old
    randomised-mission table must not survive next to the new report."""
    mission_report(tmp_path, problem, flights(["paper-hybrid"], [HIDDEN, "random-001"]))
    assert (tmp_path / "rep" / "missions_random.csv").exists()
    (tmp_path / "runs.sqlite").unlink()
    info = mission_report(tmp_path, problem, flights(["paper-hybrid"], [HIDDEN]))
    assert_whole(info, tmp_path / "rep")
    assert not (tmp_path / "rep" / "missions_random.csv").exists()


@pytest.fixture(scope="module")
def paper_store(tmp_path_factory) -> Path:
    """A slice of the paper-fuel reference store: 3 starts of two configurations on each
    experiment (24 runs)."""
    with ResultStore(PAPER_STORE, readonly=True) as s:
        keys = sorted(s.keys())
    keep = [k for k in keys if dict(p.split("=", 1) for p in k.split("|"))["configuration"]
            in ("paper-hybrid", "paper-ip")
            and int(dict(p.split("=", 1) for p in k.split("|"))["start"]) < 3]
    assert len(keep) == 24
    return copy_runs(PAPER_STORE, tmp_path_factory.mktemp("paper") / "runs.sqlite", keep)


def test_a_failing_paper_report_leaves_the_previous_one(tmp_path, paper_store, monkeypatch):
    out = tmp_path / "report"
    # no figures: they take long and test_report checks them
    info = build_report(paper_store, out, study_name="paper-fuel", n_resamples=50,
                        make_figures=False)
    assert info["out_dir"] == out and info["html"] == out / "index.html"
    assert info["markdown"] == out / "report.md" and info["n_runs"] == 24
    for f in info["files"]:
        assert Path(f).parent == out and Path(f).is_file(), f
    for paths in info["tables"].values():
        assert all(Path(p).parent == out for p in paths)
    for csv in out.glob("*.csv"):
        assert csv.stat().st_size > 50, csv
    before = _snapshot(out)
    # beside it: the site's index and glossary, written once the report was in place
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "glossary.html", "glossary.md", "index.html", "index.md", "report"]

    def broken(*args, **kwargs):
        raise RuntimeError("page failed")
    monkeypatch.setattr("report.page.Page.html", broken)
    with pytest.raises(RuntimeError, match="page failed"):
        build_report(paper_store, out, study_name="paper-fuel", n_resamples=50,
                     make_figures=False)
    assert _snapshot(out) == before
    assert len(list(tmp_path.iterdir())) == 5  # no temporary folder left


def test_the_comparison_is_built_whole_with_relative_links(tmp_path, paper_store, monkeypatch):
    reports = {"A": tmp_path / "a", "B": tmp_path / "b"}
    info = build_comparison({"A": paper_store, "B": paper_store}, reports, tmp_path / "both",
                            n_resamples=50)
    assert info["markdown"] == tmp_path / "both" / "report.md"
    assert info["html"] == tmp_path / "both" / "index.html"
    md = info["markdown"].read_text(encoding="utf-8")
    assert "[A](../a/report.md)" in md and "[B](../b/report.md)" in md
    assert "href='../a/index.html'" in info["html"].read_text(encoding="utf-8")
    assert str(tmp_path) not in md
    before = _snapshot(tmp_path / "both")
    monkeypatch.setattr("report.page.Page.html", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        build_comparison({"A": paper_store}, reports, tmp_path / "both", n_resamples=50)
    assert _snapshot(tmp_path / "both") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["both", "glossary.html", "glossary.md",
                                                         "index.html", "index.md"]


# --------------------------------------------------------------------------- the helper
def test_building_refuses_a_folder_that_is_not_a_report(tmp_path):
    home = tmp_path / "home"
    (home / "photos").mkdir(parents=True)
    (home / "notes.md").write_text("mine")
    with pytest.raises(NotAReportFolder, match="photos"):
        with building(home):
            pytest.fail("must not build")
    (home / "photos").rmdir()
    (home / "runs.sqlite").write_text("")
    with pytest.raises(NotAReportFolder, match="runs.sqlite"):
        with building(home):
            pytest.fail("must not build")
    with pytest.raises(NotAReportFolder, match="inside the report folder"):
        with building(tmp_path / "rep", keep=[tmp_path / "rep" / "runs.sqlite"]):
            pytest.fail("must not build")
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotAReportFolder, match="not a folder"):
        with building(tmp_path / "file"):
            pytest.fail("must not build")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "home"]
    assert sorted(p.name for p in home.iterdir()) == ["notes.md", "runs.sqlite"]


def test_building_replaces_whole_and_keeps_a_symlink(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "old.csv").write_text("a\n1\n")
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    with building(link) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".real.tmp-")
        (tmp / "new.md").write_text("new")
        got = relocate({"files": [tmp / "new.md"], "n": 1}, tmp, link)
    assert link.is_symlink() and got == {"files": [link / "new.md"], "n": 1}
    assert sorted(p.name for p in real.iterdir()) == ["new.md"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    assert oct(real.stat().st_mode & 0o777) == oct(0o755)


def test_building_interrupted_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with building(tmp_path / "rep") as tmp:
            (tmp / "half.csv").write_text("\n")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
