"""The library API (docs/api.md) does what the CLI does: the same records, the same refusals.

Each check sets an API call beside the CLI command that wraps it (the CLI's output is
the oracle for the API's data), so a logic change in one shows up in the other.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from idto_study import api
from idto_study.cli import main

DESIGN = "1,2,-1,0.5,2,-3,14"


def test_evaluate_returns_what_the_cli_prints(capsys):
    prob = api.problem("exp3", objective="fuel")
    ev = api.evaluate(prob, api.design_from_text(DESIGN, "--design"))
    assert main(["evaluate", "-e", "3", "--design", DESIGN, "--objective", "fuel", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == ev  # floats survive JSON exactly


def test_user_errors_are_one_line_usage_errors():
    with pytest.raises(api.UsageError, match="--design: give exactly 7 values"):
        api.design_from_text("1,2", "--design")
    with pytest.raises(api.UsageError, match="component 6 .t_f. is inf"):
        api.design_from_text("1,2,3,4,5,6,inf", "--design")
    with pytest.raises(api.UsageError, match="give --backend or --preset"):
        api.plan_preset(None, None)
    with pytest.raises(api.UsageError, match="--scheduler needs --executor dask"):
        api.RunOptions(scheduler="tcp://h:1").checked()
    with pytest.raises(api.UsageError, match="--experiments: a mission study has missions"):
        api.status("mission", api.Slice(experiments=["exp3"]))


def test_plan_gives_the_cli_design_and_judges_after_the_solve(capsys):
    prob = api.problem("exp3", objective="fuel")
    res, q, ref = api.plan(prob, api.plan_preset(None, "paper-hybrid"), seed=4)
    assert main(["plan", "-e", "3", "--preset", "paper-hybrid", "--seed", "4",
                 "--objective", "fuel", "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    np.testing.assert_array_equal(res.x, cli["design"])  # same solve, same CPU: bit-identical
    assert cli["gap"] == pytest.approx(q["gap"]) and ref is not None
    assert q["gap"] == pytest.approx((res.objective - ref.objective) / abs(ref.objective))


def test_run_status_report_export_on_a_slice(tmp_path):
    sl = api.Slice(experiments=["exp3"], configurations=["paper-ip"], starts=1)
    said: list[str] = []
    done = api.run("paper", sl, results=tmp_path / "res", say=said.append)
    assert (done.summary.done, done.summary.skipped) == (1, 0)
    assert said and str(done.store) in said[0]
    assert list(done.table["runs"]) == [1]
    again = api.run("paper", sl, results=tmp_path / "res")
    assert (again.summary.done, again.summary.skipped) == (0, 1)  # resumed
    st = api.status("paper", sl, results=tmp_path / "res")
    assert [ln.split() for ln in st.lines if ln.startswith("  exp")] == \
        [["exp3", "paper-ip", "1/1", "complete"]]
    info = api.report("paper", results=tmp_path / "res", out=tmp_path / "rep")
    assert info["n_runs"] == 1 and (tmp_path / "rep" / "index.html").exists()
    out = api.export("paper", results=tmp_path / "res", out=tmp_path / "runs.csv")
    assert out["n"] == 1 and (tmp_path / "runs.csv").read_text().count("\n") == 2
