"""The latency model of a mission study: each configuration's replanning latency, measured once.

``latency = "model"`` in a mission study draws each replan's latency from the
configuration's quantiles, so the study's flights do not depend on how busy the machine
is. This measures them: it flies the first ``--missions`` missions with the study's
baseline planner (latency fixed at 0.05 s) and records every replanning problem it met;
then times each configuration's in-flight planner (capped at ``solve_cap`` periods, as in
flight) on each of them, one process, one thread, adding the flight's own overhead per
replan (the prediction and the problem's set-up, the median of a measured-latency flight
less its solve time). Writes the 21 quantiles (p = 0, 0.05, ..., 1) per configuration to
the study's latency model file.

Usage: python benchmarks/latency_model.py [--study mission] [--missions 8]
       [--out study/data/latency.toml]
"""
from __future__ import annotations

import argparse
import datetime
import re
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from idto_study.mission_file import load_mission_study
from idto_study.runners.backends.solve import warm_up
from idto_study.runners.flight.closed_loop import fly, preset_planner
from idto_study.runners.flight.missions import make_missions
from idto_study.study_file import resolve_study_path

REPO = Path(__file__).resolve().parents[1]
PROBS = np.linspace(0.0, 1.0, 21)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", default="mission")
    ap.add_argument("--missions", type=int, default=8)
    ap.add_argument("--out", default=str(REPO / "study" / "data" / "latency.toml"))
    args = ap.parse_args()
    st = _measured_copy(resolve_study_path(args.study))
    warm_up(st.problem)
    ms = [m for m in make_missions(st.problem, st.spec) if m.wind == 0][:args.missions]
    cap = st.flight.solve_cap * st.flight.period
    base = preset_planner(st.presets[st.baseline_planner], cap)
    calls = []

    def recording(prob, x0, seed):
        calls.append((prob, x0, seed))
        return base(prob, x0, seed)

    overhead = []
    for m in ms:
        fly(st.problem, m, st.presets[st.baseline_planner],
            replace(st.flight, latency="fixed:0.05"), planner=recording, preflight=base)
        rec = fly(st.problem, m, st.presets[st.baseline_planner], replace(st.flight, latency="measured"))
        overhead += [r["measured"] - r["t_calc"] for r in rec["replans"] if "measured" in r]
    extra = float(np.median(overhead))
    print(f"{len(calls)} replanning problems from {len(ms)} missions; overhead per replan "
          f"{1e3 * extra:.2f} ms (median of {len(overhead)})")
    lines = [f"# The latency model of study/{Path(st.path).name}: replanning latency [s] quantiles at",
             "# p = 0, 0.05, ..., 1, per configuration, measured by benchmarks/latency_model.py on",
             f"# {datetime.date.today()} ({len(calls)} replanning problems of {len(ms)} missions; "
             "one process,",
             f"# in-flight cap {cap:g} s, so the top quantiles are censored there; the flight's own",
             f"# overhead of {1e3 * extra:.2f} ms per replan, the prediction included, is added)."]
    for c in st.configurations:
        plan = preset_planner(st.presets[c], cap)
        lat = []
        for prob, x0, seed in calls:
            t0 = time.perf_counter()
            plan(prob, x0, seed)
            lat.append(time.perf_counter() - t0 + extra)
        q = np.quantile(lat, PROBS)
        print(f"{c:18s} median {1e3 * q[10]:8.1f} ms  p95 {1e3 * q[19]:8.1f} ms  "
              f"on time {np.mean(np.asarray(lat) <= st.flight.period):.0%}")
        lines += ["", f"[{c}]", "quantiles = [" + ", ".join(f"{v:.6f}" for v in q) + "]"]
    from guard import write_result  # benchmarks/guard.py: outputs
    write_result(args.out, "\n".join(lines) + "\n")
    print(f"written: {args.out}")


def _measured_copy(path: Path):
    """The study as it would be with measured latency (its model is what is being made)."""
    text = Path(path).read_text()
    text = re.sub(r'(?m)^latency_model\s*=.*$', "", text)
    text = re.sub(r'(?m)^latency\s*=.*$', 'latency = "measured"', text)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / Path(path).name
        copy.write_text(text)
        return replace(load_mission_study(copy), path=Path(path))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
