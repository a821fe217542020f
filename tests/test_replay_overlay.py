"""The replay's injected overlay: legend, mission-time readout and follow-the-aircraft camera.

The page is checked as text, then (with Chromium) run headless: the readout only shows a
number once the injected script has read the viewer's animation time, so a number there
means the script ran without error.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import problem

from idto_study.report.figures.replay import write_replay

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CONFIGS = ("realtime", "fast-ip")


def fake_flights() -> dict[str, dict]:
    """Two configurations flying the straight line start -> goal in 2 s (50 samples)."""
    p = problem(3)
    t = np.linspace(0.0, 2.0, 50)
    s = t[:, None] / t[-1]
    flights = {}
    for k, c in enumerate(CONFIGS):
        r = (1 - s) * np.asarray(p.scenario.start) + s * np.asarray(p.scenario.end) + 5.0 * k
        flights[c] = {"history": {"t": t.tolist(), "r": r.tolist(),
                                  "quaternion": [[1.0, 0.0, 0.0, 0.0]] * len(t)}}
    return flights


@pytest.fixture
def replay(tmp_path: Path) -> Path:
    spheres = ([{"centre": (50.5, 50.5, -50.5), "radius": 10.0}],
               [{"centre": (110.0, 90.0, -100.0), "radius": 10.0}])
    return write_replay(fake_flights(), problem(3), tmp_path / "replay.html", spheres=spheres)


def test_overlay_is_in_the_page(replay):
    page = replay.read_text()
    legend = page[page.index('id="replay-legend"'):]
    for entry in (*CONFIGS, "known sphere", "hidden sphere", "start / goal", "flown path",
                  "planned segments"):
        assert entry in legend
    assert 'id="replay-time"' in page and "/ 2.00 s" in page  # the mission's duration
    assert re.search(r'<input type="checkbox" id="replay-follow" checked>', page)
    assert '"world", "flights", FOLLOW, "aircraft"' in page and 'FOLLOW = "realtime"' in page
    assert page.rstrip().endswith("</html>")  # injected inside the body, page intact


def test_names_are_escaped(tmp_path):
    flights = {"<b>&x": fake_flights()["realtime"]}
    page = write_replay(flights, problem(3), tmp_path / "r.html").read_text()
    overlay = page[page.index('<div id="replay-overlay"'):page.index("</div></div>")]
    assert "&lt;b&gt;&amp;x" in overlay and "<b>&x" not in overlay


def test_readout_runs_in_a_headless_browser(replay, tmp_path):
    if CHROMIUM is None:
        pytest.skip("no Chromium here: the replay's overlay script is not run in a browser")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'chromium'}", "--virtual-time-budget=6000",
             "--window-size=900,600"]
    dom = subprocess.run([CHROMIUM, *flags, "--dump-dom", replay.as_uri()], capture_output=True,
                         text=True, timeout=120).stdout
    assert 'data-engine="three.js' in dom  # the viewer ran
    readout = re.search(r'id="replay-time"[^>]*>([^<]*)<', dom)
    assert readout, "no time readout in the page"
    assert re.fullmatch(r"t = \d+\.\d\d s / 2\.00 s", readout.group(1)), readout.group(1)
