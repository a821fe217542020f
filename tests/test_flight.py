"""The closed loop (runners.flight.closed_loop, formulations.plant): simulation against the plan.

Oracles: the plan's curve from scipy's BPoly (not the model's Bezier code) for the
flown path; Drake's Simulator integrates the plant (the ``drake`` simulator); the logged
path for the sensing ticks. Missions from the packaged mission study.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from conftest import END, FORMULATION, model
from scipy.interpolate import BPoly
from test_replan import v_boundary

from idto_study.formulations.plant import Gusts, Mismatch, gust_series, gust_table
from idto_study.preset_file import load_presets
from idto_study.runners.flight.closed_loop import FlightSettings, Mission, fly, preset_planner
from idto_study.runners.flight.missions import MissionSpec, make_missions

PRESETS = load_presets()
#: A feasible Exp 3 design (tests/test_inverse_dynamics.py, SMOOTH).
SMOOTH = np.array([2.14, 4.116, -4.063, -4.627, -2.81, 5.667, 11.591])
#: Replans whose latency is fixed: no outcome decided by the machine's clock.
FIXED = FlightSettings(latency="fixed:0.05")


def problem():
    return model(3).problem.with_model(objective="fuel")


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


@pytest.mark.parametrize("controller,simulator", [("feedforward", "drake"),
                                                  ("autopilot", "drake"), ("autopilot", "fast")])
def test_undisturbed_flight_reproduces_the_plan(controller, simulator, record_property):
    """No disturbance, no replan: the flown path is the plan's (BPoly) to under 0.01 % of
    its length at every tick, whichever controller and simulator fly it."""
    settings = FlightSettings(replan=False, accuracy=1e-10, controller=controller,
                              simulator=simulator)
    plan = preset_planner(PRESETS["paper-ip"])
    rec = fly(problem(), replace(mission(), record=True), settings=settings, planner=plan,
              preflight=plan)
    x = np.array(rec["preflight"]["x"])
    h = rec["history"]
    t, r = np.array(h["t"]), np.array(h["r"])
    err = np.linalg.norm(r - bpoly_path(x, t), axis=1).max() / rec["path_length"]
    record_property("open_loop_error_pct", float(100 * err))
    assert rec["n_replans"] == 0 and rec["preflight"]["success"]
    assert err < 1e-4, f"{100 * err:.2e} % of the path"
    assert rec["success"] and rec["goal_miss"] < 1e-4 * rec["path_length"]
    # the flown fuel is the plan's fuel objective (trapezoids against the integral)
    assert abs(rec["fuel"] - rec["preflight"]["objective"]) < 1e-3 * rec["fuel"]


def test_the_autopilot_corrects_what_feedforward_cannot():
    """5 % more drag: flown open loop the aircraft leaves the plan by metres (the check
    above can fail); the autopilot holds it to a tenth of that."""
    plan = preset_planner(PRESETS["paper-ip"])
    m = replace(mission(), mismatch=Mismatch(drag=1.05))
    ff = fly(problem(), m, settings=FlightSettings(replan=False, controller="feedforward",
                                                   simulator="drake"), planner=plan, preflight=plan)
    ap = fly(problem(), m, settings=FlightSettings(replan=False), planner=plan, preflight=plan)
    assert ff["goal_miss"] > 2.0
    assert ap["goal_miss"] < 0.1 * ff["goal_miss"] and ap["success"]


def test_replanning_starts_where_the_aircraft_is():
    """No disturbance, fixed latency: each replan starts at the state flown at its
    takeover (the prediction is exact in still air), and takes over at t + latency."""
    rec = fly(problem(), mission(), PRESETS["realtime"], FIXED)
    assert rec["n_replans"] >= 8
    for e in rec["replans"]:
        assert e["takeover"] == pytest.approx(e["t"] + 0.05, abs=1e-9)
        assert e["prediction_error"] <= 1e-9, e["t"]
    assert rec["on_time"] >= rec["n_replans"] - 1 and rec["success"]


def test_a_slow_planner_misses_its_slots():
    """A planner slower than the period (measured latency) never takes over: the flight
    is the pre-flight plan, and the record says every slot was missed."""
    settings = FlightSettings(period=0.5, min_horizon=9.0, latency="measured", track_limit=0.0)
    quick = preset_planner(PRESETS["realtime"])

    def slow(prob, x0, seed):
        time.sleep(0.6)
        return quick(prob, x0, seed)
    m = replace(mission(), gusts=Gusts((0.3, 0.0, 0.0), 0.0, 200.0))
    late = fly(problem(), m, settings=settings, planner=slow, preflight=quick)
    assert late["n_replans"] >= 3
    assert late["on_time"] == 0 and late["late"] == late["n_replans"]
    assert all(e["latency"] > settings.period and e["outcome"] == "late" for e in late["replans"])
    never = fly(problem(), m, settings=replace(settings, replan=False), planner=quick,
                preflight=quick)
    assert late["fuel"] == pytest.approx(never["fuel"], rel=1e-9)
    assert late["goal_miss"] == pytest.approx(never["goal_miss"], rel=1e-6)


def test_a_late_model_latency_skips_the_solve():
    """latency = fixed over the period: every replan is late, and no solve is made (its
    plan would be dropped), so the flight equals the one with no replanning."""
    calls = []
    quick = preset_planner(PRESETS["realtime"])

    def counting(prob, x0, seed):
        calls.append(seed)
        return quick(prob, x0, seed)
    rec = fly(problem(), mission(), settings=FlightSettings(latency="fixed:1.2"), planner=counting,
              preflight=quick)
    assert len(calls) == 0 and rec["n_replans"] >= 3 and rec["late"] == rec["n_replans"]
    assert all(e["status"] == "skipped_late" for e in rec["replans"])


def test_model_latency_is_drawn_and_repeatable():
    """latency = model: the latencies are drawn from the quantiles (inside their range)
    and the same flight twice is the same flight, whatever the clock says."""
    q = np.linspace(0.01, 0.2, 21)
    s = FlightSettings(latency="model")
    a = fly(problem(), mission(), PRESETS["realtime"], s, latency_model=q)
    b = fly(problem(), mission(), PRESETS["realtime"], s, latency_model=q)
    lat = [e["latency"] for e in a["replans"]]
    assert lat == [e["latency"] for e in b["replans"]] and len(set(lat)) > 3
    assert min(lat) >= 0.01 and max(lat) <= 0.2
    assert a["path"] == b["path"] and a["fuel"] == b["fuel"]
    with pytest.raises(ValueError, match="latency quantiles"):
        fly(problem(), mission(), PRESETS["realtime"], s)


def test_same_seed_same_mission():
    spec = MissionSpec(random=5, seed=11, wind_seeds=3, off_route=0.5)
    a, b = make_missions(problem(), spec), make_missions(problem(), spec)
    assert a == b and len(a) == 3 * 6
    assert make_missions(problem(), replace(spec, seed=12))[3:] != a[3:]
    # paired winds: the same mission (spheres, guess) in three different winds
    w = [m for m in a if m.name.startswith("random-001")]
    assert [m.wind for m in w] == [0, 1, 2] and len({m.gust_seed for m in w}) == 3
    assert len({(m.scenario, m.hidden, m.x0) for m in w}) == 1
    # a one-wind study keeps its missions: the first wind is the mission's own draw
    one = make_missions(problem(), replace(spec, wind_seeds=1))
    assert one == [m for m in a if m.wind == 0]
    w1 = gust_series(a[1].gusts, 10.0, 27.6, a[1].gust_seed)
    w2 = gust_series(b[1].gusts, 10.0, 27.6, b[1].gust_seed)
    ts = np.linspace(0, 10, 101)
    assert np.array_equal(np.hstack([w1.value(t) for t in ts]), np.hstack([w2.value(t) for t in ts]))


def test_off_route_threats_are_clear_of_the_straight_route():
    """The threat split: an "off" hidden sphere is clear of the start-goal line by its gap,
    an "on" one is within its offset of it."""
    spec = MissionSpec(random=40, seed=5, off_route=0.5)
    ms = make_missions(problem(), spec)[1:]
    start, end = np.array(problem().scenario.start), np.array(problem().scenario.end)
    d = (end - start) / np.linalg.norm(end - start)

    def distance(c):
        p = np.asarray(c) - start
        return np.linalg.norm(p - p.dot(d) * d)
    off = [m for m in ms if m.threat == "off"]
    on = [m for m in ms if m.threat == "on"]
    assert 10 <= len(off) <= 30 and len(on) + len(off) == 40
    assert all(distance(m.hidden[0].centre) - m.hidden[0].radius >= spec.off_gap[0] - 1e-9
               for m in off)
    assert all(distance(m.hidden[0].centre) <= np.sqrt(3) * spec.hidden_offset for m in on)


def test_gusts_have_the_set_intensity():
    dt, w = gust_table(Gusts((1.0, -2.0, 0.0), 0.5, 200.0), 4000.0, 27.6, seed=3, dt=0.5)
    assert np.allclose(w.mean(axis=0), [1.0, -2.0, 0.0], atol=0.1)
    assert np.allclose(w.std(axis=0), 0.5, rtol=0.1)
    lag = int(round(200.0 / 27.6 / dt))  # one correlation time: correlation e^-1
    c = np.corrcoef(w[:-lag, 0], w[lag:, 0])[0, 1]
    assert abs(c - np.exp(-1.0)) < 0.1


def test_a_hidden_sphere_is_seen_at_the_first_tick_within_range():
    """Sensing at every tick: the sphere is revealed at the first logged sample whose
    distance to its surface is within the range (the logged path is the oracle), and the
    replan it starts knows it."""
    rec = fly(problem(), replace(mission(), record=True), PRESETS["realtime"],
              replace(FIXED, sensing_range=90.0))
    (index, t_seen), = rec["revealed"]
    s = problem().scenario.spheres[2]
    h = rec["history"]
    t, r = np.array(h["t"]), np.array(h["r"])
    dist = np.linalg.norm(r - np.array(s.centre), axis=1) - s.radius
    first = t[np.argmax(dist <= 90.0)]
    assert index == 0 and t_seen == pytest.approx(first, abs=1e-9)
    seen = [e for e in rec["replans"] if e["reason"] == "seen"]
    assert len(seen) == 1 and seen[0]["t"] == pytest.approx(t_seen) and seen[0]["known"] == 3
    assert FORMULATION["m"] == problem().aircraft.mass and s.centre[0] == 110.0
    blind = fly(problem(), mission(), PRESETS["realtime"], replace(FIXED, sensing_range=0.0))
    assert blind["revealed"] == [] or blind["revealed"][0][1] > t_seen


def test_a_stall_is_a_failed_mission_judged_up_to_it():
    """Flown open loop (feedforward) in a 1 m/s tailwind the aircraft loses its airspeed
    below the stall speed: the flight says so and is judged up to that moment."""
    plan = preset_planner(PRESETS["realtime"])
    m = replace(mission(), gusts=Gusts((1.0, 0.0, 0.0), 0.0, 200.0))
    rec = fly(problem(), m, settings=FlightSettings(replan=False, controller="feedforward",
                                                    simulator="drake"),
              planner=plan, preflight=plan)
    assert rec["departed"] and not rec["success"] and "stall" in rec["message"]
    assert 0 < rec["flight_time"] < rec["preflight"]["x"][6]
    ap = fly(problem(), m, settings=FlightSettings(replan=False), planner=plan, preflight=plan)
    assert not ap["departed"] and ap["goal_miss"] < 1.0


def test_the_omniscient_baseline_plans_around_every_sphere_from_take_off():
    seen = []
    quick = preset_planner(PRESETS["realtime"])

    def spy(prob, x0, seed):
        seen.append(len(prob.scenario.spheres))
        return quick(prob, x0, seed)
    rec = fly(problem(), mission(), settings=replace(FIXED, knowledge="omniscient"), planner=spy,
              preflight=spy)
    assert seen and set(seen) == {3} and rec["revealed"] == []
