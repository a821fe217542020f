"""Mission studies: the file reader's checks, the runner's store, the report and the replay.

The replay is opened in a real headless browser (Debian's Chromium): its three.js
canvas must be created and its animation controls present, offline.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from idto_study.cli import main
from idto_study.formulations.problem import ConfigError
from idto_study.mission_file import load_mission_study
from idto_study.report.pages.mission import build_mission_report
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.flight.missions import InputsChanged, flight_hash, run_missions, tasks

MISSION_TOML = Path(__file__).parents[1] / "study" / "data" / "mission.toml"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def small_study(tmp_path: Path, extra: str = "", *, baselines: bool = False) -> Path:
    """The packaged mission study made small: 3 missions in one wind, realtime and fast-ip,
    a fixed latency (fast-ip has no latency quantiles), no sweep and (unless asked) no
    baselines."""
    text = re.sub(r"(?m)^random = \d+", "random = 2", MISSION_TOML.read_text())
    text = re.sub(r"(?m)^wind_seeds = \d+", "wind_seeds = 1", text)
    text = re.sub(r"configurations = \[[^]]*\]", 'configurations = ["realtime", "fast-ip"]', text)
    text = re.sub(r'(?m)^latency = .*$', 'latency = "fixed:0.05"', text)
    text = re.sub(r"(?ms)^\[sweep\].*?(?=^\[)", "", text)
    if not baselines:
        text = re.sub(r"(?ms)^\[baselines\].*?(?=^\[)", "", text)
    p = tmp_path / "mission-small.toml"
    p.write_text(text + extra)
    return p


@pytest.mark.parametrize("edit,field", [
    (("period = 1.0", "period = -1.0"), "flight.period"),
    (("solve_cap = 1.5", "solve_cap = 1.0"), "flight.solve_cap"),
    (("random = 2", "random = -3"), "missions.random"),
    (("along = [0.35, 0.75]", "along = [0.8, 0.2]"), "missions.along"),
    (("gust_sigma = 0.5", "gust_sigma = \"big\""), "disturbance.gust_sigma"),
    (("mass_factor = 1.0", "mass_factor = 5.0"), "disturbance.mass_factor"),
    (("scenario = \"exp3\"", "scenario = \"exp1\""), "missions.scenario"),
    (('"realtime", "fast-ip"', '"realtime", "nope"'), "study.configurations"),
    (("[flight]\nperiod", "[flight]\nperiodd = 2.0\nperiod"), "flight.periodd"),
])
def test_bad_mission_file_is_exit_2_before_any_flight(tmp_path, capsys, edit, field):
    p = small_study(tmp_path)
    p.write_text(p.read_text().replace(*edit))
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_mission_study(p)
    assert main(["run", str(p), "--results", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(p) in err[0] and "fix" in err[0]
    assert not (tmp_path / "res").exists()


def test_runner_stores_resumes_and_refuses_changed_inputs(tmp_path):
    st = load_mission_study(small_study(tmp_path))
    path = tmp_path / "runs.sqlite"
    with ResultStore(path) as store:
        s = run_missions(st, store, configurations=["realtime"], missions=2, executor="inline",
                         progress=False)
        assert (s.done, s.skipped) == (2, 0)
        s = run_missions(st, store, configurations=["realtime"], missions=2, executor="inline",
                         progress=False)
        assert (s.done, s.skipped) == (0, 2)  # resumed: nothing flown twice
        assert len(store) == 2
        changed = replace(st, flight=replace(st.flight, goal_radius=7.0))
        with pytest.raises(InputsChanged, match="other inputs"):
            run_missions(changed, store, configurations=["realtime"], missions=2,
                         executor="inline", progress=False)
        s = run_missions(changed, store, configurations=["realtime"], missions=2,
                         executor="inline", progress=False, rerun_changed=True)
        assert s.rerun == 2 and len(store) == 2
        recs = store.records()
    assert {r["mission"] for r in recs} == {"exp3-hidden", "random-001"}
    assert all(r["n_replans"] >= 5 for r in recs)


def test_a_crashing_flight_is_a_failed_record_not_a_crashed_batch(tmp_path, monkeypatch):
    st = load_mission_study(small_study(tmp_path))

    def broken(*args, **kwargs):
        raise RuntimeError("simulated fault")
    monkeypatch.setattr("idto_study.runners.flight.missions.fly", broken)
    with ResultStore(tmp_path / "runs.sqlite") as store:
        s = run_missions(st, store, configurations=["fast-ip"], missions=2, executor="inline",
                         progress=False)
        recs = store.records()
    assert s.done == 2 and all(not r["success"] and r["status"] == "crashed" for r in recs)
    assert all("simulated fault" in r["message"] for r in recs)


def test_a_bad_preset_setting_is_refused_before_any_flight(tmp_path):
    p = small_study(tmp_path, "\n[presets.fast-ip]\nbackend = \"ipopt\"\nsettings = { no_such = 1 }\n")
    with pytest.raises(ConfigError, match=r"presets\.fast-ip.*no_such"):
        load_mission_study(p)


def test_report_and_replay_in_a_headless_browser(tmp_path):
    st = load_mission_study(small_study(tmp_path))
    path = tmp_path / "runs.sqlite"
    with ResultStore(path) as store:
        run_missions(st, store, configurations=["realtime"], missions=2, executor="inline",
                     progress=False)
    info = build_mission_report(path, tmp_path / "rep", study_name="small", problem=st.problem)
    md = info["markdown"].read_text()
    assert "exp3-hidden" in md and "## Success" in md and "## Findings" in md
    for f in ("mission_paths.png", "mission_histories.png", "mission_success.png",
              "replay.html"):
        assert (tmp_path / "rep" / f).stat().st_size > 10_000
    with ResultStore(path, readonly=True) as store:
        cases = {(r["mission"], r.get("wind")) for r in store.records() if not r.get("sweep")}
    table = pd.read_csv(tmp_path / "rep" / "missions_success.csv")
    assert list(table["Entry"]) == ["realtime"] and table["Cases"].item() == len(cases)
    assert "No oracle flights: success over winnable cases is left out." in info["missing"]
    html = (tmp_path / "rep" / "replay.html").read_text()
    assert "<script src=\"http" not in html  # self-contained: no remote script
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("CI needs Chromium for the replay check (.ci/run installs it)")
        pytest.skip("no Chromium here: the replay is not checked in a browser")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'chromium'}", "--virtual-time-budget=6000",
             "--window-size=900,600"]
    url = (tmp_path / "rep" / "replay.html").as_uri()
    dom = subprocess.run([CHROMIUM, *flags, "--dump-dom", url], capture_output=True, text=True,
                         timeout=120).stdout
    assert 'data-engine="three.js' in dom  # the viewer ran and made its WebGL canvas
    assert "Animations" in dom and "play" in dom  # the recording's controls
    shot = tmp_path / "shot.png"
    subprocess.run([CHROMIUM, *flags, f"--screenshot={shot}", url], capture_output=True,
                   timeout=120)
    img = mpimg.imread(shot)[..., :3]
    blue = (img[..., 2] > img[..., 0] + 0.25) & (img[..., 2] > img[..., 1])  # the flown path
    assert blue.sum() > 50, "no flown path drawn"


def test_fly_command(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = small_study(tmp_path)
    code = main(["fly", str(p), "--preset", "realtime", "--mission", "exp3-hidden"])
    out = capsys.readouterr().out
    assert code in (0, 1) and "exp3-hidden flown with realtime" in out and "replans on time" in out
    assert main(["fly", str(p), "--mission", "99"]) == 2
    assert "--mission" in capsys.readouterr().err
    assert main(["fly", "paper"]) == 2  # not a mission study


def test_status_counts_stored_and_stale_flights(tmp_path, capsys):
    p = small_study(tmp_path)
    st = load_mission_study(p)
    with ResultStore(tmp_path / "res" / st.name / "runs.sqlite") as store:
        run_missions(st, store, configurations=["realtime"], missions=1, executor="inline",
                     progress=False)
    assert main(["status", str(p), "--results", str(tmp_path / "res")]) == 0
    out = capsys.readouterr().out
    assert "realtime: 1 of 3 flights stored" in out and "other inputs" not in out
    p.write_text(p.read_text().replace("goal_radius = 5.0", "goal_radius = 6.0"))
    assert main(["status", str(p), "--results", str(tmp_path / "res")]) == 0
    assert "1 made with other inputs" in capsys.readouterr().out


def test_the_committed_mission_store_is_the_codes():
    """Every committed reference flight was made with today's inputs and flight code (a
    change to either without re-flying the study fails here)."""
    path = MISSION_TOML.parents[1] / "results" / "reference" / "mission" / "runs.sqlite"
    if not path.exists():
        pytest.skip("no committed mission store")
    st = load_mission_study(MISSION_TOML)
    with ResultStore(path, readonly=True) as store:
        ids = store.identities()
    todo = tasks(st)
    assert len(ids) == len(todo) == 41 * 3 * (9 + 2 * 4)
    assert all(ids[t["key"]][0] == flight_hash(t) for t in todo)


def test_baselines_and_the_sweep_are_tasks_with_their_settings(tmp_path):
    """Each baseline flies the baseline planner with its overrides; each sweep entry flies
    every mission again at each range; every key is unique; a latency model without a
    configuration's quantiles is refused in one line."""
    p = small_study(tmp_path, baselines=True)
    p.write_text(p.read_text() + '\n[sweep]\nsensing_range = [40.0, 200.0]\nentries = ["oracle"]\n')
    st = load_mission_study(p)
    ts = tasks(st)
    assert len(ts) == 3 * (2 + 3) + 3 * 2 and len({t["key"] for t in ts}) == len(ts)
    by = {t["key"]: t for t in ts}
    assert by["omniscient/exp3-hidden"]["flight"].knowledge == "omniscient"
    assert by["oracle/exp3-hidden"]["flight"].latency == "fixed:0"
    assert not by["no-replan/exp3-hidden"]["flight"].replan
    assert by["oracle/exp3-hidden"]["preset"] == st.presets["realtime"]
    assert by["oracle/exp3-hidden/sensing-200"]["flight"].sensing_range == 200.0
    assert flight_hash(by["oracle/exp3-hidden"]) != flight_hash(by["oracle/exp3-hidden/sensing-200"])
    q = p.read_text().replace('latency = "fixed:0.05"', 'latency = "model"')
    p.write_text(q)
    with pytest.raises(ConfigError, match="fast-ip.*latency"):
        load_mission_study(p)


def test_tasks_cover_every_configuration_and_mission(tmp_path):
    st = load_mission_study(small_study(tmp_path))
    ts = tasks(st)
    assert len(ts) == 2 * 3 and len({t["key"] for t in ts}) == 6
    assert np.array_equal(ts[0]["mission"].x0, ts[3]["mission"].x0)  # the same for each configuration
