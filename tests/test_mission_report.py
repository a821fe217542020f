"""The mission report's statistics and its partial stores, on synthetic flight records.

Nothing is flown: the records are dicts with the fields a mission flight logs, written to
a temporary :class:`runners.engine.store.ResultStore` when a whole report is built. The
last test builds the report of a sample store when one is on this machine.
"""
from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest

from idto_study.mission_file import load_mission_study
from idto_study.report.pages.mission import build_mission_report
from idto_study.report.stats.mission import analyse, case_routes, paired_tests, rate, winnable_cases
from idto_study.report.stores.flights import BASELINES, flight_frame
from idto_study.report.text.mission import mission_findings
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.flight.missions import BASELINES as FLOWN_BASELINES

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = Path("/tmp/s23/sample/mission/runs.sqlite")


# --------------------------------------------------------------------------- records
def flight(entry: str, base: str, wind: int, success: bool, *, hidden: float = 20.0,
           threat: str = "off", sweep: bool = False, sensing: float = 60.0,
           departed: bool = False, status: str = "flown") -> dict:
    """One flight record as the runner stores it (meta fields merged in)."""
    mission = base if wind == 0 else f"{base}/w{wind}"
    key = f"{entry}/{mission}" + (f"/sensing-{sensing:g}" if sweep else "")
    if status != "flown":  # a crashed flight logs a few fields only
        return dict(key=key, configuration=entry, mission=mission, base=base, wind=wind,
                    sweep=sweep, sensing_range=sensing, threat=threat, success=False,
                    status=status, message="RuntimeError: x", replans=[], n_replans=0,
                    on_time=0, late=0, failed=0)
    replans = [dict(t=float(t), reason="seen" if t == 2 else "period", horizon=0.01,
                    latency=0.005 * (t + 1), measured=0.02,
                    outcome="failed" if t == 3 else "on_time", status="solved")
               for t in range(4)]
    return dict(
        key=key, configuration=entry, mission=mission, base=base, wind=wind, sweep=sweep,
        sensing_range=sensing, threat=threat, success=success, reached_goal=success,
        entered_sphere=hidden < 0, limits_held=True, departed=departed, goal_miss=1.0,
        min_clearance=min(hidden, 3.0), min_clearance_hidden=hidden, fuel=0.0163,
        path_length=350.0, time_to_goal=15.0 if success else math.nan, flight_time=15.0,
        replans=replans, n_replans=4, on_time=3, late=0, failed=1, capped=0, status=status,
        latency_mode="model", task_time=0.3)


def store_of(tmp_path: Path, records: list[dict]) -> Path:
    path = tmp_path / "runs.sqlite"
    with ResultStore(path) as store:
        for r in records:
            record = {k: v for k, v in r.items() if k != "key"}
            store.put(r["key"], record, meta=dict(study="t", experiment="exp3",
                                                  configuration=r["configuration"],
                                                  start_index=0, mission=r["mission"]))
    return path


@pytest.fixture(scope="module")
def problem():
    return load_mission_study(ROOT / "study" / "data" / "mission.toml").problem


def build(tmp_path: Path, problem, records: list[dict], **kw) -> tuple[dict, str]:
    info = build_mission_report(store_of(tmp_path, records), tmp_path / "rep",
                                study_name="t", problem=problem, **kw)
    return info, info["markdown"].read_text(encoding="utf-8")


def test_the_baselines_are_the_flown_ones():
    assert set(BASELINES) == set(FLOWN_BASELINES)


# --------------------------------------------------------------------------- (a) winnable
def test_winnable_cases_are_the_oracles_successes():
    recs = [flight(e, f"m{i}", w, True) for e in ("paper-hybrid", "oracle")
            for i in range(4) for w in range(2)]
    for r in recs:
        if r["configuration"] == "oracle" and r["key"] == "oracle/m2/w1":
            r["success"] = False  # the oracle failed this case: not winnable
        if r["key"] == "paper-hybrid/m3":
            r["success"] = False
    a = analyse(flight_frame(recs))
    assert winnable_cases(a.base) == {f"m{i}/w{w}" for i in range(4) for w in range(2)} - {"m2/w1"}
    ph = a.success["paper-hybrid"]
    assert (ph["all"].k, ph["all"].n) == (7, 8)
    assert (ph["winnable"].k, ph["winnable"].n) == (6, 7)  # m2/w1 is not in the denominator
    assert a.success["oracle"]["winnable"].value == 100.0


def test_no_oracle_no_winnable():
    a = analyse(flight_frame([flight("realtime", "m0", 0, True), flight("realtime", "m1", 0, False)]))
    assert a.winnable is None and a.success["realtime"]["winnable"].n == 0


# --------------------------------------------------------------------------- (b) intervals
def test_the_interval_is_clustered_by_mission():
    wins = [1, 1, 1, 0, 1, 0, 1, 1, 0, 1]
    three = flight_frame([flight("realtime", f"m{i}", w, bool(s))
                          for i, s in enumerate(wins) for w in range(3)])
    one = three[three["wind"] == 0]
    r3, r1 = rate(three), rate(one)
    assert (r3.k, r3.n, r3.missions) == (21, 30, 10) and r3.value == pytest.approx(70.0)
    # three identical winds add no information: the interval is the one over the missions
    assert (r3.lo, r3.hi) == pytest.approx((r1.lo, r1.hi), abs=1e-9)
    # and wider than a per-flight binomial interval, which counts 30 independent flights
    naive = binomtest(21, 30).proportion_ci(0.95, method="wilson")
    assert r3.hi - r3.lo > 100 * (naive.high - naive.low)
    assert r3.lo <= r3.value <= r3.hi


def test_one_mission_has_no_interval():
    r = rate(flight_frame([flight("realtime", "m0", w, w != 1) for w in range(3)]))
    assert r.value == pytest.approx(200 / 3) and math.isnan(r.lo) and r.cell() == "66.7"


# --------------------------------------------------------------------------- (c) paired
def _paired_records() -> list[dict]:
    """12 missions x 3 winds: paper-hybrid loses missions 0-7, paper-ip wins every one,
    paper-de flies exactly as paper-hybrid."""
    recs = []
    for i in range(12):
        for w in range(3):
            recs += [flight("paper-hybrid", f"m{i:02d}", w, i >= 8),
                     flight("paper-ip", f"m{i:02d}", w, True),
                     flight("paper-de", f"m{i:02d}", w, i >= 8)]
    return recs


def test_paired_sign_flip_test_and_holm():
    a = analyse(flight_frame(_paired_records()), ["paper-hybrid", "paper-ip", "paper-de"])
    tests = {t.configuration: t for t in a.paired}
    assert a.against == "paper-hybrid" and set(tests) == {"paper-ip", "paper-de"}
    ip, de = tests["paper-ip"], tests["paper-de"]
    assert (ip.missions, ip.cases) == (12, 36)
    assert ip.difference == pytest.approx(100 * 8 / 12)
    assert ip.p == pytest.approx(2 / 2 ** 8)  # exact: only the 8 non-zero signs matter
    assert ip.p_holm < 0.05 and ip.outcome == "differs" and ip.lo > 0
    assert de.p == 1.0 and de.p_holm == 1.0 and de.outcome == "not distinguishable"
    assert (de.difference, de.lo, de.hi) == (0.0, 0.0, 0.0)
    text = " ".join(s for s in mission_findings(a) if "Paired against" in s)
    assert "paper-ip differs from paper-hybrid" in text
    assert "paper-de is not distinguishable from paper-hybrid" in text


def test_pairing_uses_only_the_cases_both_flew():
    recs = [r for r in _paired_records() if not (r["configuration"] == "paper-ip"
                                                 and r["base"] >= "m06")]
    t = {t.configuration: t for t in paired_tests(flight_frame(recs), ["paper-ip"],
                                                  "paper-hybrid")}["paper-ip"]
    assert (t.missions, t.cases) == (6, 18) and t.difference == pytest.approx(100.0)
    # the order of the configurations compares the same cases too
    a = analyse(flight_frame(recs), ["paper-hybrid", "paper-ip", "paper-de"])
    order = next(s for s in mission_findings(a) if s.startswith("Configurations"))
    assert "over the 18 cases every configuration flew" in order
    assert "paper-ip 100 % [100, 100]" in order


def test_the_first_configuration_is_the_pair_base_without_paper_hybrid():
    recs = [r for r in _paired_records() if r["configuration"] != "paper-hybrid"]
    a = analyse(flight_frame(recs), ["paper-ip", "paper-de"])
    assert a.against == "paper-ip" and [t.configuration for t in a.paired] == ["paper-de"]


# --------------------------------------------------------------------------- (d) threat
def test_the_threat_split_comes_from_the_no_replan_flights():
    clearance = {"m0": -3.0, "m1": 4.0, "m2": -0.1, "m3": 12.0}
    label = {"m0": "on", "m1": "on", "m2": "off", "m3": "off"}  # m1 and m2 disagree
    recs = [flight(e, m, w, e != "no-replan" or c >= 0, hidden=c if e == "no-replan" else 5.0,
                   threat=label[m])
            for e in ("realtime", "no-replan") for m, c in clearance.items() for w in range(2)]
    a = analyse(flight_frame(recs))
    routes, source = case_routes(a.base)
    assert source == "no-replan"
    assert routes.to_dict() == {f"{m}/w{w}": "on" if c < 0 else "off"
                                for m, c in clearance.items() for w in range(2)}
    assert a.agreement == {("on", "on"): 2, ("on", "off"): 2, ("off", "on"): 2,
                           ("off", "off"): 2}
    assert a.threat["no-replan"]["on"].value == 0.0 and a.threat["realtime"]["on"].n == 4
    # without no-replan flights: the generator's label
    routes, source = case_routes(a.base[a.base["entry"] != "no-replan"])
    assert source == "label" and routes["m1/w0"] == "on" and routes["m2/w1"] == "off"


def test_a_crashed_no_replan_flight_leaves_its_case_unsplit():
    recs = [flight("no-replan", "m0", 0, False, hidden=-1.0),
            flight("no-replan", "m1", 0, False, status="crashed")]
    routes, _ = case_routes(flight_frame(recs))
    assert routes.to_dict() == {"m0/w0": "on"}


# --------------------------------------------------------------------------- (e) reports
def _full_records() -> list[dict]:
    """Two configurations and the three baselines on 4 missions x 2 winds, a sweep."""
    recs = []
    for i in range(4):
        on = i % 2 == 0
        for w in range(2):
            m = f"random-{i + 1:03d}"
            recs += [flight("paper-hybrid", m, w, i != 1, threat="on" if on else "off"),
                     flight("realtime", m, w, True, threat="on" if on else "off",
                            departed=(i, w) == (3, 1)),
                     flight("omniscient", m, w, True),
                     flight("oracle", m, w, (i, w) != (2, 0)),
                     flight("no-replan", m, w, not on, hidden=-2.0 if on else 8.0)]
            for r in (40.0, 150.0):
                recs += [flight(e, m, w, r > 50 or i < 2, sweep=True, sensing=r)
                         for e in ("realtime", "oracle")]
    return recs


STUDY = ["paper-hybrid", "paper-ip", "realtime", "omniscient", "oracle", "no-replan"]


def test_a_full_synthetic_store(tmp_path, problem):
    info, md = build(tmp_path, problem, _full_records(), configurations=STUDY)
    out = tmp_path / "rep"
    for name in ("missions_success", "missions_replanning", "missions_paired",
                 "missions_sweep", "missions_threat"):
        assert len(pd.read_csv(out / f"{name}.csv")) >= 1, name
    for stem in ("mission_success", "mission_sweep", "mission_threat"):
        assert (out / f"{stem}.png").stat().st_size > 5_000 and (out / f"{stem}.pdf").exists()
    success = pd.read_csv(out / "missions_success.csv")
    assert list(success["Entry"]) == ["paper-hybrid", "realtime", *BASELINES]
    sweep = pd.read_csv(out / "missions_sweep.csv")
    assert sweep.groupby("Entry")["Sensing range [m]"].apply(list).to_dict() == {
        "oracle": [40.0, 60.0, 150.0], "realtime": [40.0, 60.0, 150.0]}
    assert set(sweep.loc[sweep["Sensing range [m]"] == 60.0, "Flights from"]) == {"base"}
    body = md.split("## Findings")[1].split("\n## ")[0]
    sentences = [line for line in body.splitlines() if line.startswith("- ")]
    assert 5 <= len(sentences) <= 7 and all("(table '" in s for s in sentences)
    assert "1 of 40 base flights departed (realtime 1)" in body
    assert "No flights of paper-ip in this store" in md
    assert "No exp3-hidden flight in this store" in md and "## exp3-hidden" not in md
    assert "## Paired against paper-hybrid" in md and "## Threat split" in md
    assert info["n_flights"] == len(_full_records())


def test_a_partial_store_names_what_it_lacks(tmp_path, problem):
    recs = [flight("realtime", f"random-{i:03d}", w, (i + w) % 3 != 0)
            for i in range(1, 4) for w in range(2)]
    recs.append(flight("realtime", "random-004", 0, False, status="crashed"))
    info, md = build(tmp_path, problem, recs, configurations=STUDY)
    missing = "\n".join(info["missing"])
    assert "No oracle flights: success over winnable cases is left out." in missing
    assert "No sensing-range sweep flights" in missing
    assert "No no-replan flights" in missing and "No omniscient flights" in missing
    assert "1 flight crashed or was killed" in missing
    assert "Only one configuration (realtime)" in missing
    names = {Path(f).name for f in info["files"]}
    assert not names & {"missions_sweep.csv", "missions_paired.csv", "mission_sweep.png",
                        "missions_hidden.csv", "replay.html"}
    assert "## Sensing-range sweep" not in md and "## Paired" not in md
    assert "## Missing from this store" in md and "winnable" not in pd.read_csv(
        tmp_path / "rep" / "missions_success.csv").columns.str.cat()
    success = pd.read_csv(tmp_path / "rep" / "missions_success.csv")
    assert success["Cases"].item() == 7  # the crashed flight counts, as a failure
    # the threat split falls back to the generator's labels
    assert "No no-replan flights: the split uses the generator's threat label" in md


def test_an_old_store_without_winds(tmp_path, problem):
    """Records of an older mission store: no wind, base, sweep or threat fields."""
    recs = []
    for i in range(3):
        for e in ("paper-hybrid", "paper-ip"):
            r = flight(e, f"random-{i:03d}", 0, i != 1 or e == "paper-ip")
            for k in ("wind", "base", "sweep", "threat", "sensing_range"):
                r.pop(k)
            recs.append(r)
    info, md = build(tmp_path, problem, recs)
    assert "3 cases (3 missions, up to 1 paired wind each)" in md
    assert "## Paired against paper-hybrid" in md
    assert "No no-replan flights and no threat labels" in "\n".join(info["missing"])


# --------------------------------------------------------------------------- sample store
@pytest.mark.skipif(not SAMPLE.exists(), reason="no sample mission store on this machine")
def test_the_sample_store(tmp_path, problem):
    copy = tmp_path / "runs.sqlite"
    src, dst = sqlite3.connect(f"file:{SAMPLE}?mode=ro", uri=True), sqlite3.connect(copy)
    with dst:
        src.backup(dst)
    src.close()
    dst.close()
    st = load_mission_study(ROOT / "study" / "data" / "mission.toml")
    info = build_mission_report(copy, tmp_path / "rep", study_name="mission", problem=problem,
                                configurations=list(st.entries))
    out = tmp_path / "rep"
    for name in ("missions_success", "missions_replanning", "missions_paired",
                 "missions_sweep", "missions_threat", "missions_hidden"):
        assert len(pd.read_csv(out / f"{name}.csv")) >= 1, name
    for stem in ("mission_success", "mission_sweep", "mission_threat", "mission_paths",
                 "mission_histories"):
        assert (out / f"{stem}.png").stat().st_size > 10_000, stem
    assert (out / "replay.html").stat().st_size > 10_000
    md = info["markdown"].read_text(encoding="utf-8")
    body = md.split("## Findings")[1].split("\n## ")[0]
    assert 1 <= sum(line.startswith("- ") for line in body.splitlines()) <= 7
    success = pd.read_csv(out / "missions_success.csv")
    assert list(success["Entry"])[-3:] == list(BASELINES)
    assert np.all(success["Cases"] > 0)
