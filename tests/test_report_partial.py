"""Reports of partial stores, and reports built whole or not at all.

The stores are slices of the committed reference stores (``results/reference``), copied
flight by flight (run by run) through the :class:`runners.engine.store.ResultStore` API: nothing
is flown or solved here.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from idto_study.mission_file import load_mission_study
from idto_study.report.atomic import REPORT_MARK, NotAReportFolder, NothingToReport, building, relocate
from idto_study.report.pages.comparison import build_comparison
from idto_study.report.pages.mission import build_mission_report
from idto_study.report.pages.study import build_report
from idto_study.report.stores.flights import HIDDEN
from idto_study.runners.engine.store import ResultStore

ROOT = Path(__file__).resolve().parents[1]
MISSION_STORE = ROOT / "results" / "reference" / "mission" / "runs.sqlite"
PAPER_STORE = ROOT / "results" / "reference" / "paper-fuel" / "runs.sqlite"
CONFIGURATIONS = ["paper-hybrid", "paper-ip", "paper-de", "converged-ip", "converged-hybrid",
                  "realtime"]
#: The hidden-sphere mission in its three paired winds (keys "<entry>/<mission>").
HIDDEN_WINDS = [HIDDEN, f"{HIDDEN}/w1", f"{HIDDEN}/w2"]
#: Names of the report's tables and figures (a figure also has its .pdf).
TABLES = {"missions_success.csv", "missions_replanning.csv", "missions_paired.csv",
          "missions_sweep.csv", "missions_threat.csv", "missions_hidden.csv"}
HIDDEN_FILES = {"missions_hidden.csv", "mission_paths.png", "mission_paths.pdf",
                "mission_histories.png", "mission_histories.pdf", "replay.html"}
SWEEP_FILES = {"missions_sweep.csv", "mission_sweep.png", "mission_sweep.pdf"}
WINNABLE = "Success, winnable cases [%] [95 % CI]"

# The sentences of "Missing from this store" (report.pages.mission._missing and
# _hidden_section), as written.
NO_ORACLE = "No oracle flights: success over winnable cases is left out."
NO_FLOOR = ("No no-replan flights: the floor is left out, and the threat split uses the "
            "generator's labels.")
NO_CEILING = "No omniscient flights: the ceiling is left out."
NO_SWEEP = "No sensing-range sweep flights: the sweep table and figure are left out."
NO_HIDDEN = (f"No {HIDDEN} flight in this store: its table, the figure of flown paths, the "
             "time histories and the replay are left out.")
ONE_MISSION = "Fewer than two missions: no interval (the bootstrap resamples missions)."
UNTESTABLE = ("Fewer than two missions in some paired comparison: no test for it (the "
              "permutation test needs two missions).")


def only_one(configuration: str) -> str:
    return (f"Only one configuration ({configuration}), nothing to pair it with: the paired "
            "tests are left out.")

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
    return load_mission_study(ROOT / "study" / "data" / "mission.toml").problem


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
    assert sorted(p.name for p in out.iterdir() if p.name != REPORT_MARK) == sorted(
        Path(f).name for f in info["files"])
    assert (out / REPORT_MARK).is_file()  # the mark that this tool may replace it
    for csv in out.glob("*.csv"):
        assert csv.stat().st_size > 50, csv
        assert len(pd.read_csv(csv)) >= 1, csv
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    md = Path(info["markdown"]).read_text(encoding="utf-8")
    assert missing_bullets(md) == info["missing"]  # each one named on the page
    return md


def missing_bullets(md: str) -> list[str]:
    """The bullets of the section "Missing from this store" of report.md ([] without it)."""
    if "\n## Missing from this store\n" not in md:
        return []
    section = md.split("\n## Missing from this store\n", 1)[1].split("\n## ", 1)[0]
    return [line[2:] for line in section.splitlines() if line.startswith("- ")]


def names_of(info: dict) -> set[str]:
    return {Path(f).name for f in info["files"]}


# --------------------------------------------------------------------------- partial stores
def test_only_the_hidden_mission(tmp_path, problem):
    """Every configuration on exp3-hidden in its three winds: one mission, no baselines,
    no sweep."""
    info = mission_report(tmp_path, problem, flights(CONFIGURATIONS, HIDDEN_WINDS))
    md = assert_whole(info, tmp_path / "rep")
    names = names_of(info)
    assert {"missions_success.csv", "missions_replanning.csv", "missions_paired.csv",
            "missions_threat.csv", "mission_success.png", "mission_threat.png",
            "report.md"} | HIDDEN_FILES <= names
    assert not names & SWEEP_FILES
    assert info["n_flights"] == 18
    assert ("18 flights read from runs.sqlite: 18 base flights of 6 entries (6 configurations, "
            "0 baselines) on 3 cases (1 mission, up to 3 paired winds each), and 0 "
            "sensing-range sweep flights.") in md
    # the hidden mission's own section is there, the sweep's is not
    assert f"## {HIDDEN} (Exp 3, third sphere hidden until within sensing range)" in md
    assert ("Interactive 3D replay of its wind-0 flights (Meshcat, self-contained): "
            "replay.html.") in md
    assert "## Sensing-range sweep" not in md and "## Paired against paper-hybrid" in md
    # missing: the baselines, the sweep and (one mission) the intervals and tests; not the
    # hidden mission
    assert info["missing"] == [NO_ORACLE, NO_FLOOR, NO_CEILING, UNTESTABLE, ONE_MISSION,
                               NO_SWEEP]
    hidden = pd.read_csv(tmp_path / "rep" / "missions_hidden.csv")
    assert hidden["Entry"].tolist() == CONFIGURATIONS and hidden["Cases"].tolist() == [3] * 6
    paired = pd.read_csv(tmp_path / "rep" / "missions_paired.csv")
    assert set(paired["Against"]) == {"paper-hybrid"}
    assert paired["Verdict"].tolist() == ["not testable"] * 5  # one mission: no test


def test_only_random_missions(tmp_path, problem):
    info = mission_report(tmp_path, problem,
                          flights(["paper-hybrid", "realtime"], ["random-001", "random-002",
                                                                 "random-003"]))
    md = assert_whole(info, tmp_path / "rep")
    names = names_of(info)
    assert {"missions_success.csv", "missions_replanning.csv", "missions_paired.csv",
            "missions_threat.csv"} <= names
    assert not names & (HIDDEN_FILES | SWEEP_FILES)
    assert info["missing"] == [NO_ORACLE, NO_FLOOR, NO_CEILING, NO_SWEEP, NO_HIDDEN]
    assert f"## {HIDDEN}" not in md and "mission_paths.png" not in md and "replay.html" not in md
    for section in ("## Findings", "## Success", "## Replanning and cost",
                    "## Paired against paper-hybrid", "## Threat split"):
        assert section in md, section
    paired = pd.read_csv(tmp_path / "rep" / "missions_paired.csv")
    assert paired[["Configuration", "Against", "Missions", "Cases"]].values.tolist() == [
        ["realtime", "paper-hybrid", 3, 3]]


def test_one_configuration_without_the_paired_base(tmp_path, problem):
    info = mission_report(tmp_path, problem, flights(["realtime"], [HIDDEN, "random-001"]),
                          configurations=CONFIGURATIONS)
    md = assert_whole(info, tmp_path / "rep")
    assert "missions_paired.csv" not in names_of(info) and "## Paired" not in md
    assert only_one("realtime") in info["missing"]
    assert "No paper-hybrid flights" not in md  # nothing to pair, not paired instead
    assert ("No flights of paper-hybrid, paper-ip, paper-de, converged-ip, converged-hybrid "
            "in this store: they are left out of every table.") in info["missing"]
    assert "realtime is the only configuration (table 'Success'" in md
    success = pd.read_csv(tmp_path / "rep" / "missions_success.csv")
    assert success["Entry"].tolist() == ["realtime"] and success["Cases"].tolist() == [2]


def test_two_configurations_without_the_paired_base(tmp_path, problem):
    """No paper-hybrid flights: the first configuration is the one paired against."""
    info = mission_report(tmp_path, problem,
                          flights(["paper-ip", "realtime"], ["random-001", "random-002"]))
    md = assert_whole(info, tmp_path / "rep")
    assert ("No paper-hybrid flights: the configurations are paired against paper-ip "
            "instead.") in info["missing"]
    assert "## Paired against paper-ip" in md and "## Paired against paper-hybrid" not in md
    paired = pd.read_csv(tmp_path / "rep" / "missions_paired.csv")
    assert paired[["Configuration", "Against", "Missions", "Cases"]].values.tolist() == [
        ["realtime", "paper-ip", 2, 2]]


def test_the_paired_base_alone(tmp_path, problem):
    info = mission_report(tmp_path, problem, flights(["paper-hybrid"], [HIDDEN]))
    md = assert_whole(info, tmp_path / "rep")
    assert only_one("paper-hybrid") in info["missing"] and ONE_MISSION in info["missing"]
    assert "missions_paired.csv" not in names_of(info) and "## Paired" not in md
    assert "missions_hidden.csv" in names_of(info)  # the mission it flew keeps its table


def test_one_flight(tmp_path, problem):
    info = mission_report(tmp_path, problem, ["paper-ip/random-005"])
    md = assert_whole(info, tmp_path / "rep")
    assert info["n_flights"] == 1
    assert ("1 flight read from runs.sqlite: 1 base flight of 1 entry (1 configuration, "
            "0 baselines) on 1 case (1 mission, up to 1 paired wind each), and 0 "
            "sensing-range sweep flights.") in md
    # everything it has no data for is named, and only that
    assert info["missing"] == [NO_ORACLE, NO_FLOOR, NO_CEILING, only_one("paper-ip"),
                               ONE_MISSION, NO_SWEEP, NO_HIDDEN]
    assert "paper-ip is the only configuration (table 'Success'" in md
    assert names_of(info) & TABLES == {"missions_success.csv", "missions_replanning.csv",
                                       "missions_threat.csv"}


def test_an_interrupted_run(tmp_path, problem):
    """paper-hybrid flew three missions, paper-ip one before the run stopped."""
    keys = flights(["paper-hybrid"], [HIDDEN, "random-001", "random-002"]) + ["paper-ip/"
                                                                             + HIDDEN]
    info = mission_report(tmp_path, problem, keys, configurations=CONFIGURATIONS)
    md = assert_whole(info, tmp_path / "rep")
    assert ("The entries flew different numbers of cases (paper-hybrid 3, paper-ip 1; an "
            "interrupted run?)") in md
    assert UNTESTABLE in info["missing"]
    success = pd.read_csv(tmp_path / "rep" / "missions_success.csv")
    assert success["Cases"].tolist() == [3, 1]  # each rate over the cases its entry flew
    paired = pd.read_csv(tmp_path / "rep" / "missions_paired.csv")
    assert paired["Missions"].tolist() == [1] and paired["Cases"].tolist() == [1]  # both flew
    assert "by success over the 1 cases every configuration flew" in md  # the order too


def test_the_baselines_and_a_sweep_leave_nothing_of_them_missing(tmp_path, problem):
    """realtime and the three baselines on two missions (wind 0), and realtime's sweep
    flights at 40 m: the winnable column, the floor, the ceiling, the data-driven threat
    split and the sweep are there; only the paired tests are missing."""
    keys = (flights(["realtime", "oracle", "no-replan", "omniscient"], [HIDDEN, "random-001"])
            + [f"realtime/{HIDDEN}/sensing-40", "realtime/random-001/sensing-40"])
    info = mission_report(tmp_path, problem, keys)
    md = assert_whole(info, tmp_path / "rep")
    assert info["n_flights"] == 10 and info["missing"] == [only_one("realtime")]
    assert SWEEP_FILES | {"missions_success.csv", "missions_threat.csv"} <= names_of(info)
    assert ("10 flights read from runs.sqlite: 8 base flights of 4 entries (1 configuration, "
            "3 baselines) on 2 cases (2 missions, up to 1 paired wind each), and 2 "
            "sensing-range sweep flights.") in md
    success = pd.read_csv(tmp_path / "rep" / "missions_success.csv")
    assert success["Entry"].tolist() == ["realtime", "omniscient", "oracle", "no-replan"]
    assert WINNABLE in success.columns and success[WINNABLE].notna().all()
    sweep = pd.read_csv(tmp_path / "rep" / "missions_sweep.csv")
    assert sweep[["Entry", "Sensing range [m]", "Flights from", "Flights"]].values.tolist() == [
        ["realtime", 40.0, "sweep", 2], ["realtime", 60.0, "base", 2]]
    assert "## Sensing-range sweep" in md and "Floor and ceiling (table 'Success'" in md
    assert ("A case is on the route when the no-replan flight of it entered the hidden "
            "sphere") in md  # the split from the flights, not the generator's labels
    for line in (NO_ORACLE, NO_FLOOR, NO_CEILING, NO_SWEEP):
        assert line not in md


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
    monkeypatch.setattr("idto_study.report.pages.mission.fig_hidden_histories", broken)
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
    """A report with the hidden mission and a sweep, then one of a store without them: the
    old hidden-mission table, figures and replay and the old sweep table and figure must
    not survive next to the new report."""
    first = mission_report(tmp_path, problem, flights(["realtime"], [HIDDEN, "random-001"])
                           + ["realtime/random-001/sensing-40"])
    assert HIDDEN_FILES | SWEEP_FILES <= names_of(first)
    assert all((tmp_path / "rep" / name).exists() for name in HIDDEN_FILES | SWEEP_FILES)
    (tmp_path / "runs.sqlite").unlink()
    info = mission_report(tmp_path, problem, flights(["realtime"], ["random-001"]))
    assert_whole(info, tmp_path / "rep")
    assert NO_HIDDEN in info["missing"] and NO_SWEEP in info["missing"]
    assert not [name for name in HIDDEN_FILES | SWEEP_FILES if (tmp_path / "rep" / name).exists()]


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
    monkeypatch.setattr("idto_study.report.text.page.Page.html", broken)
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
    monkeypatch.setattr("idto_study.report.text.page.Page.html", lambda *a, **k: 1 / 0)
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


def test_building_replaces_only_a_folder_it_built(tmp_path):
    """Report-like suffixes do not make a report: a folder of a user's CSV and notes is
    refused (issue 37's probe), unless ``force``; one this tool built is replaced."""
    mydata = tmp_path / "mydata"
    mydata.mkdir()
    (mydata / "experiment.csv").write_text("x\n")
    (mydata / "notes.md").write_text("n\n")
    with pytest.raises(NotAReportFolder, match="experiment.csv"):
        with building(mydata):
            pytest.fail("must not build")
    assert sorted(p.name for p in mydata.iterdir()) == ["experiment.csv", "notes.md"]
    with building(tmp_path / "rep") as tmp:
        (tmp / "a.md").write_text("a")
    with building(tmp_path / "rep") as tmp:  # its own: replaced whole
        (tmp / "b.md").write_text("b")
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == [REPORT_MARK, "b.md"]
    with building(mydata, force=True) as tmp:
        (tmp / "c.md").write_text("c")
    assert sorted(p.name for p in mydata.iterdir()) == [REPORT_MARK, "c.md"]


def test_building_replaces_whole_and_keeps_a_symlink(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "old.csv").write_text("a\n1\n")
    (real / REPORT_MARK).write_text("built before\n")
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    with building(link) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".real.tmp-")
        (tmp / "new.md").write_text("new")
        got = relocate({"files": [tmp / "new.md"], "n": 1}, tmp, link)
    assert link.is_symlink() and got == {"files": [link / "new.md"], "n": 1}
    assert sorted(p.name for p in real.iterdir()) == [REPORT_MARK, "new.md"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    assert oct(real.stat().st_mode & 0o777) == oct(0o755)


def test_building_interrupted_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with building(tmp_path / "rep") as tmp:
            (tmp / "half.csv").write_text("\n")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
