"""The audit table (``idto-study trajectory``): a design or a stored run sampled at N
points, checked against the node judge (``evaluate``) and against margins recomputed here
from the table's own positions and the scenario's spheres (Eq. 8), independently of the
model code."""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from idto_study.cli import main
from idto_study.formulations.audit import STATE_COLUMNS, audit
from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import Problem
from idto_study.problem_file import load_problem
from idto_study.runners.engine.store import ResultStore

REPO = Path(__file__).resolve().parent.parent
#: A fuel-objective design of Exp 3 that passes the node judge.
DESIGN = [-6.760507042734963, 3.066415522551358, 3.1621740686359514, -3.4077894652817826,
          -1.5390095596532152, -1.796296682533951, 13.87262543391158]


@pytest.fixture(scope="module")
def exp3() -> Problem:
    return load_problem().problem("exp3").with_model(objective="fuel")


def test_at_the_problems_nodes_the_least_margins_are_the_judges(exp3):
    ev = TrajectoryModel(exp3).evaluate(np.array(DESIGN))
    a = audit(exp3, DESIGN, exp3.model.n_nodes)
    names = TrajectoryModel(exp3).constraint_names
    np.testing.assert_array_equal([-a["least_margin"][n] for n in names], ev.c_max[0])
    assert a["objective"] == float(ev.objective[0])
    assert a["feasible"] == bool(TrajectoryModel(exp3).feasible(np.array(DESIGN), ev.c_max)[0])


def test_dense_sphere_margins_are_eq8_of_the_tables_own_positions(exp3):
    a = audit(exp3, DESIGN, 2000)
    c = a["columns"]
    assert list(c)[:len(STATE_COLUMNS)] == list(STATE_COLUMNS) and len(c["t"]) == 2000
    r = np.column_stack([c["x"], c["y"], c["z"]])
    np.testing.assert_allclose(r[0], exp3.scenario.start, atol=1e-9)
    np.testing.assert_allclose(r[-1], exp3.scenario.end, atol=1e-9)
    assert c["t"][0] == 0.0 and c["t"][-1] == pytest.approx(DESIGN[6])
    for k, s in enumerate(exp3.scenario.spheres, start=1):
        margin = np.linalg.norm(r - np.asarray(s.centre), axis=1) - (s.radius + exp3.limits.sphere_margin)
        np.testing.assert_allclose(c[f"margin_sphere_{k}"], margin, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c["V"], np.linalg.norm(np.column_stack([c["vx"], c["vy"], c["vz"]]),
                                                      axis=1), rtol=1e-12)
    worst = max(-m.min() for n, m in c.items() if n.startswith("margin_"))
    assert a["max_violation"] == pytest.approx(max(0.0, worst), abs=1e-12)


def test_the_cli_writes_csv_json_and_a_summary_as_printed(tmp_path, capsys):
    design = ",".join(map(repr, DESIGN))
    assert main(["trajectory", "-e", "3", "--objective", "fuel", "--design", design,
                 "--samples", "2000", "--csv"]) == 0
    frame = pd.read_csv(io.StringIO(capsys.readouterr().out))
    assert len(frame) == 2000 and "margin_sphere_3" in frame
    out = tmp_path / "t.json"
    assert main(["trajectory", "-e", "3", "--objective", "fuel", "--design", design,
                 "--samples", "400", "--json", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["samples"] == 400 and len(doc["columns"]["t"]) == 400
    capsys.readouterr()
    assert main(["evaluate", "-e", "3", "--objective", "fuel", "--design", design, "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    for name, value in ev["margins"].items():  # the audit at N = 400 agrees with evaluate
        assert doc["least_margin"][name] == pytest.approx(value, rel=0, abs=1e-12), name


def test_a_stored_run_is_audited_on_the_problem_stored_with_it(tmp_path, capsys):
    path = REPO / "results" / "reference" / "paper-fuel" / "runs.sqlite"
    if not path.exists():
        pytest.skip(f"no committed reference run {path}")
    for conf in ("paper-hybrid", "realtime"):  # unpadded, and padded (presets.toml)
        with ResultStore(path, readonly=True) as store:
            key = sorted(k for k in store.keys() if f"configuration={conf}|" in k and "exp3" in k)[0]
            rec = store.get(key)
        assert main(["trajectory", "--study", "paper-fuel", "--results",
                     str(REPO / "results" / "reference"), "--key", key, "--samples", "400",
                     "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        for name, value in rec["constraints"].items():
            if conf == "paper-hybrid":  # the run's own C_j: the node values themselves
                assert doc["least_margin"][name] == pytest.approx(-value, rel=0, abs=1e-9), name
            else:  # the run saw them padded: the plain margins are never smaller
                assert doc["least_margin"][name] >= -value - 1e-12, name
        assert doc["objective"] == pytest.approx(rec["objective"], rel=1e-12)


@pytest.mark.parametrize("argv, needle", [
    (["trajectory", "-e", "3", "--design", "1,2,3"], "--design"),
    (["trajectory", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14", "--samples", "3"], "--samples"),
    (["trajectory", "--key", "k"], "--study"),
    (["trajectory"], "give a design"),
    (["trajectory", "--study", "paper-fuel", "--results", "nowhere", "--key", "k"], "no results"),
])
def test_bad_input_exits_2_with_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and needle in err, err
