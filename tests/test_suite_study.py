"""The suite study: its file, a tiny suite on the engine with its peer companion, the
claims' rules and the report.

Oracles: counts and medians recomputed here from hand-made run frames (the rules of
report/stats/generality.py, applied by hand), scipy's Wilson interval
(``binomtest(...).proportion_ci(method="wilson")``), and the stored records themselves.
"""
from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest

from idto_study.cli import main
from idto_study.formulations.problem import ConfigError
from idto_study.formulations.scenario_suite import draw, twin_sphere
from idto_study.peers_file import load_peers_study
from idto_study.report.stats.generality import (
    CLAIMS,
    GENERAL,
    SuiteData,
    generality_table,
    scenario_table,
)
from idto_study.study_file import load_study
from idto_study.suite_build import write

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "study" / "data"


def test_the_packaged_suite_has_an_experiment_per_scenario_and_twin():
    st = load_study("suite")
    base = [e for e in st.experiments if e.starts_from is None]
    replans = [e for e in st.experiments if e.starts_from is not None]
    assert [e.name for e in base[:3]] == ["exp1", "exp2", "exp3"]
    assert len(base) == 3 + len(st.suite.base) and len(st.suite.base) >= 30
    assert st.starts == 20 and st.problem_file.model.objective == "fuel"
    assert {e.configurations for e in base} == {
        ("paper-hybrid", "paper-de", "paper-ip", "realtime", "converged-ip")}
    names = [e.name for e in st.experiments]
    for e in replans:  # each replans its base scenario's twin from the hybrid's designs
        assert e.starts_from[1] == "paper-hybrid"
        assert names.index(e.starts_from[0]) < names.index(e.name)
        assert e.scenario == ("exp3" if e.name == "exp4" else f"{e.starts_from[0]}r")
    peers = load_peers_study(DATA / "suite-peers.toml")
    assert list(peers.experiments) == [e.name for e in base]
    assert [r.label for r in peers.rows] == ["bspline-10/snopt+pad"]


def _tiny(tmp_path: Path, suite: str, extra: str = "") -> Path:
    """A suite of two generated scenarios (one rejected draw between) and its files."""
    draws = []
    for i in range(3):
        s = draw(3, i, 1.0)
        path = np.linspace(s.start, s.end, 60)
        draws.append(dict(index=i, name=s.name, scenario=asdict(s),
                          twin=asdict(twin_sphere(s, path, 3, i)), optima=[],
                          accepted=i != 1, reason="" if i != 1 else "made up"))
    write(draws, tmp_path, seed=3)
    (tmp_path / "tiny-peers.toml").write_text(f"""[study]
kind = "peers"
name = "tiny-peers"
presets = "{DATA / 'presets.toml'}"
scenarios = "suite-scenarios.toml"
experiments = ["exp1"]
starts = 1
max_time = 60.0

[[rows]]
formulation = "idto"
solvers = ["realtime"]
""")
    p = tmp_path / "tiny.toml"
    p.write_text(f"""[study]
name = "tiny"
presets = "{DATA / 'presets.toml'}"
scenarios = "suite-scenarios.toml"
starts = 1
lhs_seed = 1
{extra}
[model]
objective = "fuel"

{suite}""")
    return p


SUITE = """[suite]
paper = ["exp1"]
configurations = ["realtime", "paper-ip"]
replan_configurations = ["realtime"]
replan_from = "paper-ip"
"""


def test_a_tiny_suite_runs_with_its_peer_companion_and_reports(tmp_path, capsys):
    study = _tiny(tmp_path, SUITE, extra='peers = "tiny-peers"')
    res = tmp_path / "res"
    import os
    here = os.getcwd()
    os.chdir(tmp_path)  # the companion is found by name, beside the study file
    try:
        assert main(["run", str(study), "--results", str(res), "--quiet"]) == 0
        st = load_study(study)
        # no twin of exp1 in this file: the generated scenarios' twins only
        assert [e.name for e in st.experiments] == ["exp1", "s000", "s002", "s000r", "s002r"]
        import sqlite3
        runs = sqlite3.connect(res / "tiny" / "runs.sqlite").execute(
            "select experiment, configuration from runs").fetchall()
        base = [r for r in runs if not r[0].endswith("r")]
        assert len(base) == 3 * 2  # 3 scenarios x 2 configurations x 1 start
        assert {r[1] for r in runs if r[0].endswith("r")} <= {"realtime"}
        solves = sqlite3.connect(res / "tiny-peers" / "runs.sqlite").execute(
            "select experiment from runs").fetchall()
        assert sorted(s[0] for s in solves) == ["exp1", "s000", "s002"]
        out = tmp_path / "rep"
        assert main(["report", str(study), "--results", str(res), "--out", str(out)]) == 0
    finally:
        os.chdir(here)
    g = pd.read_csv(out / "generality.csv")
    assert list(g["claim"]) == [c.name for c in CLAIMS]
    assert {"verdict_exp123", "scenarios_holding", "share", "ci_low", "ci_high"} <= set(g.columns)
    for f in ("fig_ecdf.png", "fig_scenarios.png", "scenarios.csv", "rates.csv", "readme.md"):
        assert (out / f).is_file()
    assert (out / "readme.md").read_text().strip() in (out / "report.md").read_text()


def test_a_suite_table_without_a_scenarios_file_is_refused(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(f'[study]\nname = "bad"\npresets = "{DATA / "presets.toml"}"\nstarts = 1\n'
                 f'lhs_seed = 1\n\n{SUITE}')
    with pytest.raises(ConfigError, match="suite: give study.scenarios"):
        load_study(p)


def test_a_missing_scenarios_file_is_one_line_and_exit_2(tmp_path, capsys):
    study = _tiny(tmp_path, SUITE)
    study.write_text(study.read_text().replace("suite-scenarios.toml", "nowhere.toml"))
    assert main(["run", str(study), "--results", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere.toml" in err[0] and "fix" in err[0]
    assert not (tmp_path / "r").exists()


def test_a_replan_source_outside_the_configurations_is_refused(tmp_path):
    study = _tiny(tmp_path, SUITE.replace('replan_from = "paper-ip"', 'replan_from = "paper-de"'))
    with pytest.raises(ConfigError, match="suite.replan_from"):
        load_study(study)


# ------------------------------------------------------------------ the rules, by hand
def _runs(rows):
    df = pd.DataFrame(rows, columns=["experiment", "configuration", "success", "nfval", "t_f",
                                     "t_calc", "gap"])
    df["dense"] = [dict(feasible=True)] * len(df)
    return df


def _data(runs, peers=None, best=None):
    peers = pd.DataFrame(columns=["experiment", "success", "fuel"]) if peers is None else peers
    return SuiteData(runs, peers, ("exp1",), ("s000",), {"exp1": "exp1r", "s000": "s000r"},
                     best or {"exp1": 1.0, "s000": 1.0, "exp1r": 1.0, "s000r": 1.0})


def test_the_paper_ordering_rules_read_the_medians():
    rows = []
    for e, de_nf, ip_tf in (("exp1", 5000, 30.0), ("s000", 100, 5.0)):
        for k in range(3):
            rows += [(e, "paper-de", True, de_nf + k, 10.0, 1.0, 0.0),
                     (e, "paper-hybrid", k > 0, 400 + k, 12.0, 0.1, 0.0),
                     (e, "paper-ip", True, 200 + k, ip_tf, 0.05, 0.0),
                     (e, "realtime", True, 2000, 12.0, 0.001, 0.0)]
    rows += [("exp1r", "paper-hybrid", True, 50, 12.0, 0.01, 0.0),
             ("s000r", "paper-hybrid", True, 5000, 12.0, 0.01, 0.0),
             ("exp1r", "realtime", True, 90, 12.0, 0.001, 0.005),
             ("s000r", "realtime", True, 90, 12.0, 0.001, 0.02)]
    t = scenario_table(_data(_runs(rows))).set_index("scenario")
    assert t.loc["exp1", "de_slowest"] and not t.loc["s000", "de_slowest"]
    assert t.loc["exp1", "de_most_reliable"]  # 3/3 against 2/3 and 3/3: ties hold
    assert t.loc["exp1", "ip_longest"] and not t.loc["s000", "ip_longest"]
    assert t.loc["exp1", "hybrid_cheaper_than_de"] and not t.loc["s000", "hybrid_cheaper_than_de"]
    assert t.loc["exp1", "replanning_cheaper"] and not t.loc["s000", "replanning_cheaper"]
    assert t.loc["exp1", "realtime_replan_within_1pct"]
    assert not t.loc["s000", "realtime_replan_within_1pct"]  # a 2 % gap is no hit
    assert t.loc["exp1", "realtime_fastest"]
    assert t.loc["exp1", "converged_ip_within_1pct"] is None  # not run: n/a
    assert t.loc["exp1", "peer_holds"] is None


def test_a_scenario_without_a_best_known_is_not_judged_on_gaps():
    rows = [("exp1", "realtime", True, 1, 1.0, 0.001, 0.0),
            ("s000", "realtime", True, 1, 1.0, 0.001, math.nan)]
    t = scenario_table(_data(_runs(rows), best={"exp1": 1.0})).set_index("scenario")
    assert t.loc["exp1", "realtime_within_1pct"] and t.loc["s000", "realtime_within_1pct"] is None


@pytest.mark.parametrize("k, n", [(30, 30), (29, 30), (25, 30), (10, 30), (0, 30)])
def test_the_generality_verdict_follows_wilsons_interval(k, n):
    table = pd.DataFrame([dict(scenario="exp1", paper=True, **{c.name: True for c in CLAIMS})]
                         + [dict(scenario=f"s{i:03d}", paper=False,
                                 **{c.name: i < k for c in CLAIMS}) for i in range(n)])
    g = generality_table(table).iloc[0]
    ci = binomtest(k, n).proportion_ci(method="wilson")
    assert g.ci_low == pytest.approx(ci.low) and g.ci_high == pytest.approx(ci.high)
    assert g.verdict == ("generalises" if ci.low >= GENERAL else
                         "does not generalise" if ci.high < GENERAL else "undecided")
    assert g.scenarios_holding == k and g.verdict_exp123 == "holds"


def test_the_readme_and_the_results_quote_the_committed_suite_report():
    rep = REPO / "report" / "reference" / "suite"
    para = (rep / "readme.md").read_text().strip()
    assert para in (REPO / "README.md").read_text()
    results = (REPO / "docs" / "results.md").read_text()
    rows = [ln for ln in (rep / "generality.md").read_text().splitlines() if ln.startswith("|")]
    assert rows and all(r in results for r in rows)
    g = pd.read_csv(rep / "generality.csv")
    assert len(g) == len(CLAIMS) and g["scenarios_judged"].max() <= 30
