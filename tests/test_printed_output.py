"""What a user reads: one sign convention and a unit on every printed figure (issue 39).

Every command that prints constraints (``evaluate``, ``trajectory``, ``plan``, ``fly``
and their ``--json``) shows them as margins, ``-C_j`` in the constraint's unit, negative
when violated; the library's own values keep ``C_j <= 0`` satisfied. The commands run as
a user runs them (``python -m idto_study.cli`` subprocesses), so a command that prints a
positive figure for a violated constraint, or a figure without its unit, fails here.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from idto_study import api
from idto_study.formulations.units import constraint_unit

#: Zero accelerations over 20 s in Exp 3: violates thrust, stall speed and two spheres.
INFEASIBLE = "0,0,0,0,0,0,20"
VIOLATED_BY_INFEASIBLE = {"T_max", "V_min", "sphere_1", "sphere_2"}
UNITS = {"z_min": "m", "T_max": "N", "V_min": "m/s", "M_max": "g", "pitch_max": "-", "sphere_3": "m"}
TOL = 1e-3
#: "  margin sphere_1   -1.83 [m]   VIOLATED" (evaluate) or "  least margin ..." (trajectory).
MARGIN_LINE = re.compile(r"^\s+(?:least )?margin (\w+)\s+(\S+) \[([^\]]+)\]\s+(ok|VIOLATED)$", re.M)


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def margin_lines(stdout: str) -> dict[str, tuple[float, str, str]]:
    """name -> (margin, unit, ok / VIOLATED) of every margin line printed."""
    return {n: (float(v), u, s) for n, v, u, s in MARGIN_LINE.findall(stdout)}


def assert_margins_read_as_the_judge(lines: dict[str, tuple[float, str, str]]) -> None:
    """Negative beyond the tolerance is VIOLATED, anything else ok; each in its unit."""
    for name, (m, unit, state) in lines.items():
        assert state == ("VIOLATED" if m < -TOL else "ok"), (name, m, state)
        assert unit == constraint_unit(name) != "", (name, unit)


def test_evaluate_prints_a_violated_constraint_as_a_negative_margin():
    p = cli("evaluate", "-e", "3", "--design", INFEASIBLE)
    assert p.returncode == 0, p.stderr
    lines = margin_lines(p.stdout)
    assert len(lines) == 13, p.stdout
    assert {n for n, (_, _, s) in lines.items() if s == "VIOLATED"} == VIOLATED_BY_INFEASIBLE
    assert all(lines[n][0] < 0 for n in VIOLATED_BY_INFEASIBLE)  # negative is violated
    assert_margins_read_as_the_judge(lines)
    assert {n: lines[n][1] for n in UNITS} == UNITS
    least = min(lines, key=lambda n: lines[n][0])
    assert re.search(rf"^least margin -\S+ \[{re.escape(lines[least][1])}\] \({least}\) -> infeasible",
                     p.stdout, re.M), p.stdout
    # the JSON carries the same figures, renamed with the sign so that no reader of the
    # old positive-is-violated "constraints" reads them silently flipped
    doc = json.loads(cli("evaluate", "-e", "3", "--design", INFEASIBLE, "--json").stdout)
    assert "constraints" not in doc
    for name, (m, unit, _) in lines.items():
        assert doc["margins"][name] == pytest.approx(m, rel=1e-4, abs=1e-9), name
        assert doc["units"]["margins"][name] == unit
    assert doc["max_violation"] == pytest.approx(-min(doc["margins"].values()))


def test_trajectory_prints_its_least_margins_the_same_way():
    p = cli("trajectory", "-e", "3", "--design", INFEASIBLE, "--samples", "400")
    assert p.returncode == 0, p.stderr
    lines = margin_lines(p.stdout)
    assert {n for n, (_, _, s) in lines.items() if s == "VIOLATED"} == VIOLATED_BY_INFEASIBLE
    assert_margins_read_as_the_judge(lines)
    assert re.search(r"F = \S+ \[s ln\(kg/s\)\]; least margin -", p.stdout), p.stdout
    ev = api.evaluate(api.problem("exp3"), api.design_from_text(INFEASIBLE, "design"))
    for name, (m, _, _) in lines.items():  # at the problem's 400 nodes: evaluate's margins
        assert m == pytest.approx(ev["margins"][name], rel=1e-4, abs=1e-9), name
    doc = json.loads(cli("trajectory", "-e", "3", "--design", INFEASIBLE, "--samples", "400",
                         "--json").stdout)
    assert doc["units"]["least_margin"]["sphere_1"] == "m"
    assert doc["units"]["columns"]["T"] == "N" and doc["units"]["columns"]["margin_V_min"] == "m/s"
    assert set(doc["units"]["columns"]) == set(doc["columns"])


@pytest.mark.parametrize("objective, unit", [("paper", "s ln(kg/s)"), ("fuel", "kg")])
def test_the_objective_prints_with_its_unit(objective, unit):
    """Eq. 2 is the log of a flow in kg/s integrated over seconds, fuel a mass in kg."""
    p = cli("evaluate", "-e", "3", "--design", INFEASIBLE, "--objective", objective)
    assert re.search(rf"F = \S+ \[{re.escape(unit)}\]$", p.stdout, re.M), p.stdout
    prob = api.problem("exp3", objective=objective)
    assert api.evaluate(prob, api.design_from_text(INFEASIBLE, "design"))["units"]["objective"] == unit


def test_plan_json_carries_its_problem_and_margins():
    """``plan --json`` says what it solved (experiment, objective, nodes, seed, start,
    backend and preset), and its margins with their units; a plan that stops on a
    violated design shows a negative least margin in the text."""
    args = ("plan", "-e", "3", "--backend", "ipopt", "--objective", "fuel",
            "--x0", INFEASIBLE, "--set", "max_iter=1")
    p = cli(*args, "--json")
    assert p.returncode == 1, p.stderr  # one Ipopt iteration from a violating start
    doc = json.loads(p.stdout)
    assert (doc["experiment"], doc["objective_name"], doc["n_nodes"]) == ("exp3", "fuel", 400)
    assert (doc["backend"], doc["preset"], doc["seed"]) == ("ipopt", None, 0)
    np.testing.assert_array_equal(doc["x0"], [0, 0, 0, 0, 0, 0, 20])
    assert doc["settings"]["max_iter"] == 1
    assert min(doc["margins"].values()) < -TOL and not doc["success"]
    assert doc["max_violation"] == pytest.approx(-min(doc["margins"].values()))
    assert doc["units"]["objective"] == doc["units"]["reference_objective"] == "kg"
    assert doc["units"]["t_calc"] == "s" and doc["units"]["margins"]["T_max"] == "N"
    text = cli(*args)
    assert text.stdout.startswith("experiment exp3, objective fuel, seed 0\n"), text.stdout
    m = re.search(r"objective \S+ \[kg\], least margin (\S+) \[([^\]]+)\] \((\w+)\), t_f \S+ s",
                  text.stdout)
    assert m and float(m.group(1)) < 0 and m.group(2) == constraint_unit(m.group(3)), text.stdout
    assert re.search(r"t_calc \S+ ms", text.stdout)
    assert re.search(r"gap to the reference optimum F\* = \S+ \[kg\] \(t_f \S+ s\)", text.stdout)


def test_plan_json_names_the_preset_and_its_seed():
    doc = json.loads(cli("plan", "-e", "1", "--preset", "realtime", "--objective", "fuel",
                         "--seed", "5", "--json").stdout)
    assert (doc["experiment"], doc["objective_name"]) == ("exp1", "fuel")
    assert (doc["preset"], doc["backend"], doc["seed"]) == ("realtime", "realtime", 5)


@pytest.mark.slow
def test_fly_shows_its_limits_as_margins():
    p = cli("fly", "--preset", "realtime", "--no-replan", "--json", timeout=600)
    assert p.returncode in (0, 1), p.stderr
    doc = json.loads(p.stdout)
    assert "worst_limits" not in doc and set(doc["limit_margins"]) >= {"T_min", "V_min", "pitch_max"}
    assert doc["limits_held"] is (min(doc["limit_margins"].values()) >= -TOL)
    assert doc["units"]["limit_margins"]["V_min"] == "m/s" and doc["units"]["fuel"] == "kg"
    assert doc["units"]["preflight"]["objective"] == "kg"  # the mission study plans on fuel


def test_the_flight_line_prints_a_broken_limit_as_a_negative_margin():
    """``fly``'s line, from a record whose thrust went 2 N over its limit (C_j = +2)."""
    from idto_study.runners.flight.closed_loop import flight_line
    rec = dict(success=False, goal_miss=0.1, entered_sphere=False, limits_held=False,
               worst_limits={"T_max": 2.0, "V_min": -3.0}, min_clearance=1.0, on_time=1,
               n_replans=1, late=0, failed=0, fuel=0.0165, path_length=300.0, flight_time=14.0)
    line = flight_line("m", "realtime", rec)
    assert "limits not held: least margin -2 [N] (T_max)" in line, line
    assert "fuel 16.50 g" in line and "flight 14.00 s" in line
