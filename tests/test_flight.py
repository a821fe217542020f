"""The closed loop (runners.flight.closed_loop, formulations.plant): simulation against the plan.

Oracles: the plan's curve from scipy's BPoly (not the model's Bezier code) for the
flown path; Drake's Simulator integrates the plant. Missions from the packaged mission
study.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from conftest import END, FORMULATION, model
from scipy.interpolate import BPoly
from test_replan import v_boundary

from formulations.plant import Gusts, Mismatch, gust_series
from runners.flight.closed_loop import FlightSettings, Mission, fly, preset_planner
from runners.flight.missions import MissionSpec, make_missions
from study.preset_file import DEFAULT_PRESET_FILE, load_presets

#: The mission study's presets: the packaged ones with the earlier paper mapping and the
#: unpadded planners over them (study/mission.toml), so these flights fly the planners
#: the committed missions flew.
PRESETS = {**load_presets(),
           **load_presets(DEFAULT_PRESET_FILE.with_name("presets-x0gradient.toml")),
           **load_presets(DEFAULT_PRESET_FILE.with_name("presets-nodes.toml"))}
#: A feasible Exp 3 design (tests/test_inverse_dynamics.py, SMOOTH).
SMOOTH = np.array([2.14, 4.116, -4.063, -4.627, -2.81, 5.667, 11.591])


def problem():
    return model(3).problem.with_model(objective="fuel")


def fixed(x):
    """A planner that always returns the design ``x`` (as a solve would, judged)."""
    from runners.backends.solve import solve

    def plan(prob, x0, seed):
        return solve(prob, "scipy-slsqp", x0=x, settings={"maxiter": 1}, trace=False)
    return plan


def mission(**kw) -> Mission:
    scen = problem().scenario
    return Mission("test", replace(scen, spheres=scen.spheres[:2]), hidden=scen.spheres[2:],
                   x0=tuple(SMOOTH), **kw)


def bpoly_path(x, t):
    vb = v_boundary()
    start = np.array([1.0, 1.0, -1.0])
    out = np.zeros((len(t), 3))
    for i in range(3):
        bp = BPoly.from_derivatives([0.0, x[6]], [[start[i], vb[i], x[2 * i], 0.0],
                                                  [END[3][i], vb[i], x[2 * i + 1], 0.0]])
        out[:, i] = bp(t)
    return out


def test_open_loop_flight_reproduces_the_plan(record_property):
    """No disturbance, a period longer than the flight: the flown path is the plan's
    to under 0.01 % of its length (at every 0.02 s sample)."""
    settings = FlightSettings(period=100.0, accuracy=1e-10)
    plan = preset_planner(PRESETS["paper-ip"])
    rec = fly(problem(), replace(mission(), record=True), settings=settings, planner=plan,
              preflight=plan)
    x = np.array(rec["preflight"]["x"])
    h = rec["history"]
    t, r = np.array(h["t"]), np.array(h["r"])
    err = np.linalg.norm(r - bpoly_path(x, t), axis=1).max() / rec["path_length"]
    record_property("open_loop_error_pct", 100 * err)
    assert rec["n_replans"] == 0 and rec["preflight"]["success"]
    assert err < 1e-4, f"{100 * err:.2e} % of the path"
    assert rec["success"] and rec["goal_miss"] < 1e-4 * rec["path_length"]
    # the flown fuel is the plan's fuel objective (trapezoids against the integral)
    assert abs(rec["fuel"] - rec["preflight"]["objective"]) < 1e-3 * rec["fuel"]


def test_the_check_can_fail_with_a_mismatch():
    """The same flight with 5 % more drag leaves the plan: the test above can fail."""
    settings = FlightSettings(period=100.0)
    plan = preset_planner(PRESETS["paper-ip"])
    rec = fly(problem(), replace(mission(), mismatch=Mismatch(drag=1.05)), settings=settings,
              planner=plan, preflight=plan)
    assert rec["goal_miss"] > 1e-2 * rec["path_length"]


def test_replanning_start_is_the_flown_state():
    """No disturbance: each replan starts at the state flown at its takeover (1e-9), and
    its node 0 holds that state and the commanded acceleration."""
    settings = FlightSettings(period=1.0, accuracy=1e-13)
    rec = fly(problem(), mission(), PRESETS["realtime"], settings)
    assert rec["n_replans"] >= 8
    for e in rec["replans"]:
        for q in "rv":
            assert np.max(np.abs(np.subtract(e["start"][q], e["flown"][q]))) <= 1e-9, (e["t"], q)
    assert rec["on_time"] >= rec["n_replans"] - 1 and rec["success"]


def test_a_slow_planner_misses_its_slots():
    """A planner slower than the period never takes over: the flight is the pre-flight
    plan, flown open loop, and the record says every slot was missed."""
    settings = FlightSettings(period=0.5, min_horizon=9.0)
    fast = preset_planner(PRESETS["realtime"])

    def slow(prob, x0, seed):
        time.sleep(0.6)
        return fast(prob, x0, seed)
    m = replace(mission(), gusts=Gusts((0.3, 0.0, 0.0), 0.0, 200.0))
    late = fly(problem(), m, settings=settings, planner=slow, preflight=fast)
    assert late["n_replans"] >= 3
    assert late["on_time"] == 0 and late["late"] == late["n_replans"]
    assert all(e["latency"] > settings.period and e["outcome"] == "late" for e in late["replans"])
    never = fly(problem(), m, settings=replace(settings, period=100.0), planner=fast, preflight=fast)
    assert late["fuel"] == pytest.approx(never["fuel"], rel=1e-9)
    assert late["goal_miss"] == pytest.approx(never["goal_miss"], rel=1e-6)
    on_time = fly(problem(), m, settings=settings, planner=fast, preflight=fast)
    assert on_time["on_time"] >= on_time["n_replans"] - 1
    assert on_time["goal_miss"] < late["goal_miss"]  # replanning is what corrects the wind


def test_same_seed_same_mission():
    spec = MissionSpec(random=5, seed=11)
    a, b = make_missions(problem(), spec), make_missions(problem(), spec)
    assert a == b
    assert make_missions(problem(), replace(spec, seed=12))[1:] != a[1:]
    w1 = gust_series(a[1].gusts, 10.0, 27.6, a[1].gust_seed)
    w2 = gust_series(b[1].gusts, 10.0, 27.6, b[1].gust_seed)
    ts = np.linspace(0, 10, 101)
    assert np.array_equal(np.hstack([w1.value(t) for t in ts]), np.hstack([w2.value(t) for t in ts]))
    f1 = fly(problem(), a[1], PRESETS["realtime"], FlightSettings())
    f2 = fly(problem(), b[1], PRESETS["realtime"], FlightSettings())
    if f1["on_time"] == f2["on_time"] == f1["n_replans"]:  # no slot decided by the clock
        assert f1["path"] == f2["path"] and f1["fuel"] == f2["fuel"]


def test_gusts_have_the_set_intensity():
    g = gust_series(Gusts((1.0, -2.0, 0.0), 0.5, 200.0), 4000.0, 27.6, seed=3)
    w = np.hstack([g.value(t) for t in np.arange(0, 4000, 0.5)])
    assert np.allclose(w.mean(axis=1), [1.0, -2.0, 0.0], atol=0.1)
    assert np.allclose(w.std(axis=1), 0.5, rtol=0.1)
    lag = int(round(200.0 / 27.6 / 0.5))  # one correlation time: correlation e^-1
    c = np.corrcoef(w[0, :-lag], w[0, lag:])[0, 1]
    assert abs(c - np.exp(-1.0)) < 0.1


def test_hidden_sphere_is_revealed_within_range():
    rec = fly(problem(), mission(), PRESETS["realtime"], FlightSettings(sensing_range=60.0))
    (index, t_seen), = rec["revealed"]
    centre = np.array(problem().scenario.spheres[2].centre)
    knows = [e["known"] for e in rec["replans"]]
    assert index == 0 and knows[0] == 2 and knows[-1] == 3
    assert FORMULATION["m"] == problem().aircraft.mass and centre[0] == 110.0
    blind = fly(problem(), mission(), PRESETS["realtime"], FlightSettings(sensing_range=0.0))
    assert blind["revealed"] == [] or blind["revealed"][0][1] > t_seen


def test_a_departure_is_a_failed_mission_judged_up_to_it():
    """Flown open loop in a 1 m/s wind the aircraft loses its airspeed (below half the
    stall speed): the flight says so and is judged up to that moment."""
    plan = preset_planner(PRESETS["realtime"])
    m = replace(mission(), gusts=Gusts((1.0, 0.0, 0.0), 0.0, 200.0))
    rec = fly(problem(), m, settings=FlightSettings(period=100.0), planner=plan, preflight=plan)
    assert rec["departed"] and not rec["success"] and "V_stall" in rec["message"]
    assert 0 < rec["flight_time"] < rec["preflight"]["x"][6]


def test_a_departing_prediction_is_a_failed_slot_not_a_crash():
    """A slow planner in a 1 m/s wind: the aircraft loses its airspeed; a replan whose
    nominal prediction departs is a failed slot, and the flight ends departed."""
    fast = preset_planner(PRESETS["realtime"])

    def slow(prob, x0, seed):
        time.sleep(0.6)
        return fast(prob, x0, seed)
    m = replace(mission(), gusts=Gusts((1.0, 0.0, 0.0), 0.0, 200.0))
    rec = fly(problem(), m, settings=FlightSettings(period=0.5), planner=slow, preflight=fast)
    assert rec["departed"] and not rec["success"]
    assert rec["on_time"] == 0 and rec["late"] + rec["failed"] == rec["n_replans"]
