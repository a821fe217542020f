"""The peers study: its file, its tasks on the engine, and the report.

Oracles: the dense judge recomputed here from each stored decision vector
(:func:`formulations.audit.audit` for a design, the peer's own path for a peer), and
the rows' counts recomputed from the stored records.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from idto_study.cli import main
from idto_study.formulations.audit import audit, judge_path
from idto_study.formulations.fields import ConfigError
from idto_study.peers_file import load_peers_study
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.peers import peer_tasks, run_peers

REPO = Path(__file__).resolve().parent.parent
HEAD = f"""[study]
kind = "peers"
name = "tiny"
problem = "{REPO / 'study' / 'data' / 'problem.toml'}"
presets = "{REPO / 'study' / 'data' / 'presets.toml'}"
experiments = ["exp1"]
starts = 2
max_time = 60.0
"""


def _write(tmp_path: Path, rows: str, head: str = HEAD) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(head + rows)
    return p


ROWS = """
[[rows]]
formulation = "idto"
solvers = ["realtime"]

[[rows]]
formulation = "bspline"
sizes = [8]
solvers = ["ipopt"]
padding = "spacing"
"""


@pytest.mark.parametrize("rows, field", [
    ('[[rows]]\nformulation = "spline"\nsolvers = ["ipopt"]\n', "formulation"),
    ('[[rows]]\nformulation = "bspline"\nsizes = [10]\nsolvers = ["knitro"]\n', "rows[0].solvers"),
    ('[[rows]]\nformulation = "idto"\nsizes = [9]\nsolvers = ["realtime"]\n', "rows[0].sizes"),
    ('[[rows]]\nformulation = "idto"\nsolvers = ["no-such-preset"]\n', "rows[0].solvers"),
    ('[[rows]]\nformulation = "casadi-idto"\nsolvers = ["ipopt-exact"]\n', "rows[0].variant"),
    ('[[rows]]\nformulation = "bspline"\nsizes = [10]\nsolvers = ["ipopt"]\npadding = "x"\n',
     "rows[0].padding"),
    ('[[rows]]\nformulation = "bspline"\nsizes = [10]\nsolvers = ["ipopt"]\ncolour = 1\n',
     "rows[0]"),
])
def test_a_bad_row_is_one_line_naming_its_field(tmp_path, rows, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")) as exc:
        load_peers_study(_write(tmp_path, rows))
    assert "\n" not in str(exc.value) and "fix:" in str(exc.value)


def test_the_cli_refuses_a_bad_peers_file_with_exit_2(tmp_path, capsys):
    bad = _write(tmp_path, '[[rows]]\nformulation = "spline"\nsolvers = ["ipopt"]\n')
    assert main(["run", str(bad), "--results", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "formulation" in err[0]
    assert not (tmp_path / "r").exists()  # refused before anything was written


def test_the_idto_rows_start_where_the_paper_fuel_study_starts(tmp_path):
    from idto_study.study_file import load_study

    study = load_peers_study(_write(tmp_path, ROWS, HEAD.replace(
        "starts = 2", "starts = 2\nlhs_seed = 20180909\nlhs_size = 100")))
    paper = load_study("paper-fuel").lhs_starts()
    idto = [t for t in peer_tasks(study) if t["row"].formulation == "idto"]
    assert [t["start_index"] for t in idto] == [0, 1]
    np.testing.assert_array_equal(np.array([t["x0"] for t in idto]), paper[:2])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("peers")
    study = load_peers_study(_write(tmp, ROWS))
    store = ResultStore(tmp / "tiny" / "runs.sqlite")
    summary = run_peers(study, store, executor="inline", progress=False)
    yield study, store, summary, tmp
    store.close()


def test_every_solve_is_stored_once_with_the_dense_judge(tiny):
    study, store, summary, _ = tiny
    assert (summary.done, summary.skipped) == (4, 0)
    recs = store.records()
    assert len(recs) == len({r["key"] for r in recs}) == 4
    for r in recs:
        problem = study.problem(r["experiment"])
        if r["formulation"] == "idto":
            dense = audit(problem, r["z"], 2000)
        else:
            from idto_study.formulations.peers.bspline import build
            peer = build(problem.with_model(padding=r["padding"]), r["size"])
            p = peer.path(np.asarray(r["z"]), 2000)
            dense = judge_path(problem, p.t_f, p.r, p.v, p.a)
        assert r["dense"]["objective"] == pytest.approx(dense["objective"], rel=1e-12)
        assert r["dense"]["max_violation"] == pytest.approx(dense["max_violation"], abs=1e-12)
        assert r["dense"]["feasible"] == dense["feasible"]
        assert r["t_calc"] > 0 and r["n_fval"] >= 1
    again = run_peers(study, store, executor="inline", progress=False)
    assert (again.done, again.skipped) == (0, 4)


def test_the_report_counts_what_the_store_holds(tiny, tmp_path):
    from idto_study.report.pages.peers import build_peers_report

    study, store, _, _ = tiny
    info = build_peers_report(store.path, tmp_path / "out", study_name="tiny")
    table = pd.read_csv(tmp_path / "out" / "peers.csv")
    recs = pd.DataFrame(store.records())
    for _, row in table.iterrows():
        mine = recs[recs["row"] == row["row"]]
        ok = [bool(r["converged"]) and bool(r["dense"]["feasible"]) for _, r in mine.iterrows()]
        assert row["n"] == len(mine) and row["success"] == sum(ok)
    assert set(table["formulation"]) == {"idto", "bspline"}
    html = (tmp_path / "out" / "index.html").read_text()
    assert "Verdict" in html and "fig_pareto_exp1" in html
    assert {p.name for p in info["files"]} >= {"peers.csv", "best.csv", "index.html"}


def test_a_partial_or_empty_peers_store_says_so(tiny, tmp_path):
    """A store holding fewer solves than the study plans says so before its answers; an
    empty one is nothing to report (one line, not a bare ValueError)."""
    from idto_study.report.atomic import NothingToReport
    from idto_study.report.pages.peers import build_peers_report
    from idto_study.runners.engine.store import ResultStore
    from idto_study.runners.studies.peers import peer_tasks

    study, store, _, _ = tiny
    planned = len(peer_tasks(study))
    whole = build_peers_report(store.path, tmp_path / "whole", study_name="tiny", planned=planned)
    assert "Partial store" not in whole["markdown"].read_text()
    part = build_peers_report(store.path, tmp_path / "part", study_name="tiny",
                              planned=planned + 3)
    md = part["markdown"].read_text()
    assert f"{planned} of the study's {planned + 3} solves" in md
    first = md.index("## ")  # the verdict: the sentence stands in it, before the rows
    assert first < md.index("Partial store") < md.index("## ", first + 3)
    with ResultStore(tmp_path / "empty.sqlite"):
        pass
    with pytest.raises(NothingToReport, match="holds no solves: nothing to report"):
        build_peers_report(tmp_path / "empty.sqlite", tmp_path / "e", study_name="tiny")


def test_a_crashing_peer_is_a_failed_record_not_a_crashed_study(tmp_path, monkeypatch):
    import idto_study.runners.studies.peers as peers

    def boom(*a, **k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(peers, "_drake_peer", boom)
    study = load_peers_study(_write(tmp_path, ROWS))
    with ResultStore(tmp_path / "s.sqlite") as store:
        s = run_peers(study, store, executor="inline", progress=False)
        recs = {r["key"]: r for r in store.records()}
    assert s.done == 4
    bad = [r for r in recs.values() if r["formulation"] == "bspline"]
    assert len(bad) == 2 and all(r["status"] == "crashed" and not r["converged"] for r in bad)
    assert all("solver exploded" in r["message"] for r in bad)
    assert all(r["dense"]["feasible"] is False for r in bad)
    json.dumps([r["dense"] for r in bad])  # stored as plain JSON


def test_the_no_sphere_relaxation_solves_the_same_mission_without_spheres(tmp_path):
    rows = ROWS + '\n[[rows]]\nformulation = "idto"\nsolvers = ["converged-ip"]\n'
    study = load_peers_study(_write(tmp_path, rows, HEAD + "lower_bound_starts = 1\n"))
    free = [t for t in peer_tasks(study) if t["experiment"] == "exp1-free"]
    assert {t["row"].label for t in free} == {"idto-7/converged-ip", "bspline-8/ipopt+pad"}
    assert all(t["problem"].scenario.spheres == () and t["start_index"] == 0 for t in free)
    full = study.problem("exp1")
    assert free[0]["problem"].scenario.end == full.scenario.end and full.scenario.spheres


def test_a_solve_past_its_limit_is_killed_into_a_failed_record(tmp_path):
    """SNOPT has no time limit here: the engine's hard limit (max_time + grace) kills it;
    the batch goes on and the record says so."""
    head = HEAD.replace("max_time = 60.0", "max_time = 0.1").replace("starts = 2", "starts = 1")
    rows = '[[rows]]\nformulation = "bspline"\nsizes = [16]\nsolvers = ["snopt"]\n'
    study = load_peers_study(_write(tmp_path, rows, head))
    with ResultStore(tmp_path / "k.sqlite") as store:
        s = run_peers(study, store, executor="process", workers=1, progress=False, grace=0.5)
        (rec,) = store.records()
    assert s.done == 1 and rec["status"] == "timeout" and rec["success"] is False
    assert rec["t_calc"] >= 0.6 and "hard time limit" in rec["message"]


def test_status_counts_each_row_of_each_experiment(tiny):
    from idto_study.runners.studies.peers import peers_status

    study, store, _, _ = tiny
    lines = peers_status(study, store)
    assert lines == ["tiny exp1 idto-7/realtime: 2 of 2 solves stored",
                     "tiny exp1 bspline-8/ipopt+pad: 2 of 2 solves stored"]
    assert [line.split(": ")[1] for line in peers_status(study, None)] == [
        "0 of 2 solves stored"] * 2


def test_a_casadi_row_without_casadi_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    """The packaged peers study names CasADi rows: with CasADi missing, run refuses before
    any store is made (it printed a traceback before)."""
    from idto_study.formulations.peers import casadi_peers

    def missing():
        raise ImportError("CasADi peers need CasADi -- fix: pip install -e \".[peers]\"")
    monkeypatch.setattr(casadi_peers, "_casadi", missing)
    assert main(["run", "peers", "--results", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "peers.toml: rows:" in err[0] and "fix" in err[0]
    assert not (tmp_path / "r").exists()


def test_time_to_target_counts_a_miss_as_never_and_the_lead_is_a_ratio_of_medians():
    """Synthetic rows with known medians: the table and the lead follow the written rule."""
    from idto_study.report.stats.peers import judged_solves, lead_ratio, target_table
    rows = []
    for i in range(9):  # fast: 9 starts reach 1 % at 1..9 ms; slow: 5 of 9 at 0.1 s each
        rows.append({"experiment": "e", "row": "fast", "formulation": "idto", "start_index": i,
                     "converged": True, "dense.feasible": True, "dense.objective": 1.0 + 2e-3,
                     "t_calc": 1e-3 * (i + 1)})
        rows.append({"experiment": "e", "row": "slow", "formulation": "bspline", "start_index": i,
                     "converged": i < 5, "dense.feasible": True, "dense.objective": 1.0,
                     "t_calc": 0.1})
    d = judged_solves(pd.DataFrame(rows))
    tt = target_table(d).set_index(["row", "target_pct"])
    assert tt.loc[("fast", 1.0), "median_time_s"] == pytest.approx(5e-3)
    assert tt.loc[("slow", 1.0), "reached"] == 5 and tt.loc[("slow", 1.0), "median_time_s"] == 0.1
    assert tt.loc[("fast", 0.1), "reached"] == 0  # 0.2 % above the best: not within 0.1 %
    assert tt.loc[("fast", 0.1), "median_time_s"] == np.inf
    ratio, lo, hi = lead_ratio(d, "e", "slow", "fast", 1e-2)
    assert ratio == pytest.approx(20.0) and lo <= ratio <= hi
