"""The tracking autopilot (formulations.autopilot) and the compiled simulator (formulations.fastsim).

Oracles: scipy's BPoly for the reference curves; the model's own inverse dynamics (the
optimisation kernel, written apart from the autopilot) for the commands on the plan;
Drake's Simulator on the Drake diagram for the compiled simulator; the command line for
the issue's targets.
"""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import END, model
from scipy.interpolate import BPoly
from test_flight import PRESETS, SMOOTH, problem
from test_replan import v_boundary

from idto_study.formulations import fastsim
from idto_study.formulations.autopilot import (
    Gains,
    aircraft_vector,
    command,
    limits_vector,
    reference_coefficients,
)
from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.plant import Gusts
from idto_study.runners.flight.closed_loop import FlightSettings, fly
from idto_study.runners.flight.missions import MissionSpec, make_missions


def test_reference_is_the_bezier_curve():
    """r*, v*, a* from the power-basis coefficients equal BPoly's curve and its first two
    derivatives (the model's boundary conditions, zero end jerks)."""
    x = SMOOTH
    coef = reference_coefficients(problem(), x)
    vb = v_boundary()
    start = np.array([1.0, 1.0, -1.0])
    r, v, a = np.empty(3), np.empty(3), np.empty(3)
    for tau in np.linspace(0.0, x[6], 17):
        fastsim.reference(coef, x[6], tau, r, v, a)
        for i in range(3):
            bp = BPoly.from_derivatives([0.0, x[6]], [[start[i], vb[i], x[2 * i], 0.0],
                                                      [END[3][i], vb[i], x[2 * i + 1], 0.0]])
            assert r[i] == pytest.approx(bp(tau), abs=1e-9)
            assert v[i] == pytest.approx(bp.derivative()(tau), abs=1e-9)
            assert a[i] == pytest.approx(bp.derivative(2)(tau), abs=1e-8)


def test_on_the_plan_the_commands_are_the_inverse_dynamics():
    """With no error and still air the law commands the thrust and lift the model's own
    inverse dynamics gives at each node (its kernel: an independent implementation)."""
    prob = model(3).problem
    tr = TrajectoryModel(prob).trajectory(SMOOTH)
    coef = reference_coefficients(prob, SMOOTH)
    ac, lim, gains = aircraft_vector(prob.aircraft), limits_vector(prob.limits), Gains().vector()
    u, di = np.empty(8), np.empty(3)
    for n in range(0, 400, 37):
        command(tr.r[n], tr.v[n], np.zeros(3), tr.t[n], coef, SMOOTH[6], ac, lim, gains, u, di)
        assert u[0] == pytest.approx(tr.T[n], rel=1e-7, abs=1e-6)
        assert u[1] == pytest.approx(tr.L[n], rel=1e-7)
        assert np.allclose(u[5:8], tr.attitude.R[n][:, 2], atol=1e-7)  # the wind-axes z column


def _path_gap(a, b, until: float = np.inf):
    ra, rb = np.array(a["path"]["r"]), np.array(b["path"]["r"])
    assert ra.shape == rb.shape
    keep = np.array(a["path"]["t"]) <= until
    return float(np.abs(ra[keep] - rb[keep]).max())


#: Two plans are one plan when their fuel agrees to this (relative): far below what the
#: planner's own stopping test resolves (SQP ftol 1e-6 on the scaled objective).
SAME_PLAN = 1e-9


def _parting(a, b) -> tuple[float, float]:
    """(when the two flights' plans part, the largest replan start-state gap until then).

    A replan from states a few nm apart may return plans that differ at the planner's
    stopping tolerance (about 1e-5 in fuel), which gusts and tracking then grow to
    decimetres: from there on the flights test the planner's conditioning, not the
    simulators. They part at the takeover of the first replan whose plans differ."""
    gap, until = 0.0, np.inf
    for p, q in zip(a["replans"], b["replans"]):
        gap = max(gap, float(np.abs(np.subtract(p["start"]["r"], q["start"]["r"])).max()))
        if abs(p["objective"] - q["objective"]) > SAME_PLAN * abs(q["objective"]):
            until = float(p["takeover"])
            break
    return until, gap


@pytest.mark.parametrize("index", [0, 1, 2])
def test_fast_and_drake_simulators_agree(index, record_property):
    """The compiled simulator against the Drake diagram, same missions, replans at a fixed
    latency: in calm air the flown paths agree to 1e-4 m and the goal miss to 1e-3 m; in
    the mission's own gusts (the same seed) to 1e-3 m until their plans part (see
    :func:`_parting`), and every replan until then starts from states 1e-4 m apart."""
    m = make_missions(problem(), MissionSpec(random=3, seed=2026))[index]
    calm = replace(m, gusts=Gusts())
    s = FlightSettings(latency="fixed:0.05")
    gaps = {}
    for name, mm in (("calm", calm), ("gusts", m)):
        fast = fly(problem(), mm, PRESETS["realtime"], replace(s, simulator="fast"))
        drake = fly(problem(), mm, PRESETS["realtime"], replace(s, simulator="drake"))
        assert fast["n_replans"] == drake["n_replans"] > 0
        until, start_gap = _parting(fast, drake) if name == "gusts" else (np.inf, 0.0)
        assert start_gap <= 1e-4, (name, start_gap)
        gaps[name] = _path_gap(fast, drake, until)
        record_property(f"gap_{name}_m", float(gaps[name]))
        record_property(f"plans_part_{name}_s", until)
        if name == "calm":
            assert abs(fast["goal_miss"] - drake["goal_miss"]) <= 1e-3
    assert gaps["calm"] <= 1e-4 and gaps["gusts"] <= 1e-3, gaps


def test_nominal_missions_do_not_depart():
    """Missions drawn from the generator, flown with no replanning through their own
    winds: none departs (the closing note's 1,000-flight count is benchmarks/autopilot.py)."""
    ms = [m for m in make_missions(problem(), MissionSpec(random=20, seed=99)) if m.wind == 0]
    s = FlightSettings(replan=False)
    recs = [fly(problem(), m, PRESETS["realtime"], s) for m in ms]
    assert not any(r["departed"] for r in recs)
    assert np.median([r["goal_miss"] for r in recs]) < 1.0


def _fly_cli(*args):
    out = subprocess.run([sys.executable, "-m", "idto_study.cli", "fly", "--preset", "realtime",
                          "--mission", "0", "--no-replan", "--json", *args],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode in (0, 1), out.stderr
    return json.loads(out.stdout)


def test_the_issue_targets_from_the_command_line():
    """The autopilot's targets on the exp3 path, no replanning: a miss under 1 m in a
    1 m/s steady wind, under 2 m in 3 m/s plus 1 m/s gusts, not departed; and the two
    simulators' goal miss within 1e-3 m in calm air."""
    one = _fly_cli("--wind", "1,0,0")
    three = _fly_cli("--wind", "3,0,0", "--gust-sigma", "1")
    for rec in (one, three):
        assert {"status", "goal_miss", "departed", "min_clearance", "replans"} <= set(rec)
    assert one["goal_miss"] < 1.0 and not one["departed"]
    assert three["goal_miss"] < 2.0 and not three["departed"]
    calm = [_fly_cli("--wind", "0,0,0", "--gust-sigma", "0", "--simulator", s) for s in ("fast", "drake")]
    assert abs(calm[0]["goal_miss"] - calm[1]["goal_miss"]) <= 1e-3


@pytest.mark.parametrize("args,words", [
    (["--wind", "nan,0,0"], "--wind"), (["--wind", "31,0,0"], "30 m/s"),
    (["--wind", "1,2"], "WX,WY,WZ"), (["--gust-sigma", "inf"], "--gust-sigma"),
    (["--latency", "fixed:-1"], "--latency"), (["--latency", "soon"], "--latency")])
def test_bad_flight_values_exit_2_with_one_line(args, words):
    out = subprocess.run([sys.executable, "-m", "idto_study.cli", "fly", *args], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "fix:" in lines[0]
