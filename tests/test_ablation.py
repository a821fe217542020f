"""The ablation machinery: screen designs, the new switches, the findings report.

Oracles: the committed reference stores (their recorded identities must survive the new
options at their defaults), a spy on the model (which design a solver asked for, and
with a gradient or not), hand-built run tables with known effects.
"""
from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest_solvers import exp3
from test_reliability import cli as run_cli

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.program import build_program
from idto_study.formulations.toy import ConstrainedRosenbrock
from idto_study.optima_file import packaged_optima
from idto_study.report.stats.screen import effects, interactions, screen_findings, screen_runs
from idto_study.runners.backends.differential_evolution import DEOptions, differential_evolution
from idto_study.runners.backends.drake_solvers import DrakeBackend, Ipopt
from idto_study.runners.backends.solve import solve
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.identity import changes, digest, identity
from idto_study.runners.studies.runs import with_quality
from idto_study.runners.studies.study import expand, task_key
from idto_study.study_file import ConfigError, load_study

REFERENCE = Path(__file__).parents[1] / "results" / "reference"


# ------------------------------------------------------------------ identities kept
@pytest.mark.parametrize("name", ["paper", "paper-fuel"])
def test_new_options_at_their_defaults_keep_the_committed_identities(name):
    """The committed stores' runs were made before log_domain, segments, returned,
    spral_* and de_more_generations existed: at their defaults every run must still have
    the identity recorded in the store (else every resume would re-run them)."""
    path = REFERENCE / name / "runs.sqlite"
    if not path.exists():
        pytest.skip(f"no committed reference store {path}")
    study = load_study(name)
    stored = ResultStore(path, readonly=True).identities()
    tasks = [t for ts in expand(study, starts=2).values() for t in ts]
    assert tasks
    checked = 0
    for t in tasks:
        key = task_key(t)
        if key in stored:
            assert identity(t).input_hash == stored[key][0], (key, t["configuration"])
            checked += 1
    assert checked >= len({t["configuration"] for t in tasks})


# ------------------------------------------------------------------ screen designs
def _study(tmp_path, screen: str, confs=("paper-ip", "paper-hybrid"), study_extra: str = ""):
    text = textwrap.dedent(f"""\
        [study]
        name = "s"
        starts = 2
        lhs_seed = 5
        {study_extra}

        [[experiments]]
        name = "exp3"
        configurations = {list(confs)!r}
        """).replace("'", '"') + textwrap.dedent(screen)
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


SCREEN = """
[screen]
base = { returned = "final" }

[screen.factors]
returned = ["best"]
"settings.population" = [35]
max_evaluations = [1000, 3000]

[screen.factors.local.snopt]
"settings.local" = "snopt"
"settings.local_settings" = { major_optimality_tolerance = 1e-3 }
"""


def test_screen_runs_the_base_then_each_level_where_it_applies(tmp_path):
    study = load_study(_study(tmp_path, SCREEN))
    tasks = expand(study)["exp3"]
    points = {(t["configuration"], t["ablation_factor"], t["ablation_level"]) for t in tasks}
    # paper-ip: no population, no local solver, and its own budget is 3000 (= the base)
    assert points == {("paper-ip", "base", "base"), ("paper-ip", "returned", "best"),
                      ("paper-ip", "max_evaluations", "1000"),
                      ("paper-hybrid", "base", "base"), ("paper-hybrid", "returned", "best"),
                      ("paper-hybrid", "settings.population", "35"),
                      ("paper-hybrid", "max_evaluations", "3000"),
                      ("paper-hybrid", "local", "snopt")}
    assert len(tasks) == 2 * len(points)
    by = {(t["configuration"], t["ablation_factor"], t["ablation_level"]): t for t in tasks}
    assert by[("paper-ip", "base", "base")]["preset"].returned == "final"
    assert by[("paper-ip", "returned", "best")]["preset"].returned == "best"
    local = by[("paper-hybrid", "local", "snopt")]["preset"]
    assert local.settings["local"] == "snopt"
    assert local.settings["local_settings"] == {"major_optimality_tolerance": 1e-3}
    assert by[("paper-hybrid", "settings.population", "35")]["preset"].settings["population"] == 35
    # The budget goes to the gradient stage, with its iteration limit.
    hyb = by[("paper-hybrid", "max_evaluations", "3000")]["preset"]
    assert hyb.settings["local_max_evaluations"] == 3000
    assert hyb.settings["local_settings"]["max_iter"] == 3000 and hyb.max_evaluations is None
    ip = by[("paper-ip", "max_evaluations", "1000")]["preset"]
    assert ip.max_evaluations == 1000 and ip.settings["max_iter"] == 1000
    # Labels carry only what applies to the configuration.
    assert "population" not in by[("paper-ip", "base", "base")]["ablation_label"]


@pytest.mark.parametrize("screen, needle", [
    ('[screen]\nbase = { returned = "final" }\n[screen.factors]\nreturned = ["final"]\n',
     "equals the base point"),
    ('[screen]\n[screen.factors]\nreturnd = ["best"]\n', "'returnd' is unknown"),
    ('[screen]\n[screen.factors]\nreturned = ["last"]\n', "returned: unknown value 'last'"),
    ('[screen]\n[screen.factors]\nmax_evaluations = [0]\n', "must be an integer in 1.."),
    ('[screen]\n[screen.factors]\n"settings.no_such" = [1]\n', "no configuration of the study"),
    ('[screen]\n[screen.factors]\nlog_domain = ["complex"]\n', "model.log_domain"),
    ('[ablation]\nobjective = ["fuel"]\n[screen]\n[screen.factors]\nreturned = ["best"]\n',
     "give one design"),
    ('[screen]\ncrossed = { objective = ["fuel"] }\n[screen.factors]\nobjective = ["paper"]\n',
     "also crossed"),
    ('[screen]\n[screen.factors]\naggregation = ["segments"]\nsegments = [1000]\n',
     None),  # segments alone is fine (the max aggregation ignores it)
])
def test_bad_screens_are_refused_with_the_field(tmp_path, screen, needle):
    path = _study(tmp_path, screen)
    if needle is None:
        load_study(path)
        return
    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_study(path)


def test_bad_screen_is_exit_2_before_any_store(tmp_path):
    path = _study(tmp_path, '[screen]\n[screen.factors]\nreturned = ["last"]\n')
    p = run_cli(tmp_path, "run", str(path), "--quiet")
    assert p.returncode == 2 and "returned: unknown value 'last'" in p.stderr and str(path) in p.stderr
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("value", [7, 0, 30000, "x"])
def test_judge_nodes_is_validated(tmp_path, value):
    path = _study(tmp_path, '[screen]\n[screen.factors]\nreturned = ["best"]\n',
                  study_extra=f"judge_nodes = {value!r}".replace("'", '"'))
    with pytest.raises(ConfigError, match="study.judge_nodes"):
        load_study(path)


# ------------------------------------------------------------------ returned design
class GradSpy:
    """Records each design the solver asks for and whether it asked for a gradient."""

    def __init__(self, model):
        self._model, self.log = model, []

    def __getattr__(self, name):
        return getattr(self._model, name)

    def evaluate(self, designs, grad=False):
        for x in np.atleast_2d(designs):
            self.log.append((np.array(x, float), grad))
        return self._model.evaluate(designs, grad)


@pytest.mark.parametrize("returned", ["best", "final"])
def test_a_budget_stop_returns_the_best_or_the_last_iterate(returned):
    spy = GradSpy(ConstrainedRosenbrock())
    r = solve(build_program(spy), "ipopt", x0=np.array([-1.2, 1.0]), max_evaluations=12,
              returned=returned)
    assert r.status == "evaluation_limit"
    if returned == "final":
        last = [x for x, g in spy.log if g][-1]
        np.testing.assert_array_equal(r.x, last)
    else:  # our own order: feasible beats infeasible, then the lowest objective
        model = ConstrainedRosenbrock()
        xs = np.array([x for x, _ in spy.log])
        ev = model.evaluate(xs)
        feas = model.feasible(xs, ev.c_max)
        pool = np.flatnonzero(feas) if feas.any() else np.arange(len(xs))
        key = ev.objective[pool] if feas.any() else ev.c_max[pool].max(axis=1)
        np.testing.assert_array_equal(r.x, xs[pool[np.argmin(key)]])


# ------------------------------------------------------------------ DE stop rule
def test_more_generations_after_the_first_feasible_member():
    def evaluate(X):
        return (X ** 2).sum(axis=1), np.maximum(0.0, 1.0 - X[:, 0]) ** 2

    lo, hi = np.full(3, -5.0), np.full(3, 5.0)
    first = differential_evolution(evaluate, lo, hi, seed=3,
                                   options=DEOptions(population=20, max_generations=200))
    more = differential_evolution(evaluate, lo, hi, seed=3,
                                  options=DEOptions(population=20, max_generations=200,
                                                    more_generations=7))
    assert first.stop_reason == more.stop_reason == "feasible" and first.feasible and more.feasible
    assert more.generations == first.generations + 7
    assert more.f <= first.f


# ------------------------------------------------------------------ SPRAL settings
@pytest.mark.parametrize("aggregation, expected", [("nodes", ("none", "metis")), ("max", None)])
def test_spral_auto_analyses_large_programs_once(monkeypatch, aggregation, expected):
    seen = {}

    def capture(self, pp, x0, settings, *, seed, budget):
        seen.update(settings)
        seen["native"] = self.native_options(settings, "/dev/null")
        raise RuntimeError("captured")

    monkeypatch.setattr(DrakeBackend, "run", capture)
    pp = build_program(TrajectoryModel(exp3(aggregation=aggregation, objective="fuel")))
    be = Ipopt()
    with pytest.raises(RuntimeError, match="captured"):
        be.run(pp, np.zeros(7) + 1.0, be.settings(), seed=None, budget=None)
    if expected is None:  # Ipopt's own defaults, not even restated
        assert "spral_scaling" not in seen["native"] and "spral_order" not in seen["native"]
    else:
        assert (seen["native"]["spral_scaling"], seen["native"]["spral_order"]) == expected


# ------------------------------------------------------------------ judged grids
def test_a_coarse_grid_run_is_judged_on_the_reference_grid():
    optima = packaged_optima()
    fine = exp3(objective="fuel")
    star = optima.get(fine)
    coarse = fine.with_model(n_nodes=25)
    coarse_model = TrajectoryModel(coarse)
    ev = coarse_model.evaluate(np.asarray(star.design))
    rec = dict(objective=float(ev.objective[0]), success=True, x=list(star.design))
    out = with_quality(dict(rec), coarse, optima, reference_nodes=400, judge_nodes=2000)
    assert out["judged"]["n_nodes"] == 400
    np.testing.assert_allclose(out["judged"]["objective"], star.objective, rtol=1e-12)
    assert abs(out["gap"]) < 1e-9 and out["reference_key"] == star.key
    assert out["fine"]["n_nodes"] == 2000
    m2000 = TrajectoryModel(fine.with_model(n_nodes=2000))
    np.testing.assert_allclose(out["fine"]["max_violation"],
                               max(float(m2000.evaluate(np.asarray(star.design)).c_max.max()), 0.0))


# ------------------------------------------------------------------ findings
def _runs(levels: dict[tuple[str, str], list[bool]], n: int = 30) -> pd.DataFrame:
    rows = []
    for (factor, level), succ in levels.items():
        for e, exp in enumerate(("exp1", "exp2", "exp3")):
            for i in range(n // 3):
                s = succ[e * (n // 3) + i]
                rows.append(dict(experiment=exp, configuration="c", start_index=i,
                                 ablation_factor=factor, ablation_level=level,
                                 ablation_context="",
                                 ablation=f"{factor}={level}" if factor != "base" else "",
                                 success=s, t_calc=1.0 if factor == "base" else 2.0,
                                 objective=1.0, gap=0.0 if s else math.nan,
                                 reference_objective=1.0,
                                 **{"quality.tau_1e-02": s}))
    return pd.DataFrame(rows)


def test_findings_state_the_effects_their_tables_carry():
    n = 30
    levels = {("base", "base"): [False] * n, ("f", "on"): [True] * n,
              ("g", "on"): [False] * n}
    df = screen_runs(_runs(levels, n))
    tables = {f: effects(df, f) for f in ("f", "g")}
    t = tables["f"].iloc[0]
    assert (t.success_base_pct, t.success_pct, t.success_diff_pp) == (0.0, 100.0, 100.0)
    assert t.t_calc_ratio == pytest.approx(2.0)
    said = screen_findings(tables, paper_ranges={})
    f_rows = [s for s in said if s.table == "factor `f`"]
    assert any("from 0.0 % to 100.0 %" in s.text and s.row == int(t.row) for s in f_rows)
    g_text = [s.text for s in said if s.table == "factor `g`"]
    assert not any("success of" in s for s in g_text)  # its success did not move
    assert any("2.00 times the base t_calc" in s for s in g_text)  # only the time moved


def test_a_run_combination_gives_its_interaction():
    n = 30
    low = [i % 10 < 5 for i in range(n)]
    levels = {("base", "base"): [False] * n,
              ("a", "on"): low, ("b", "on"): [not v for v in low],
              ("ab", "both"): [False] * n}
    raw = _runs(levels, n)
    raw.loc[raw.ablation_factor == "ab", "ablation"] = "a=on|b=on"
    df = screen_runs(raw)
    inter = interactions(df)
    row = inter[(inter.kind == "combination") & (inter.measure == "success")].iloc[0]
    assert row.interaction_pp == pytest.approx(-100.0) and row.hi < 0
    said = screen_findings({}, inter, paper_ranges={})
    assert any("Interaction (combination)" in s.text and "-100.0 points" in s.text for s in said)


def test_screen_study_report_writes_findings(tmp_path):
    screen = """
    [model]
    objective = "fuel"

    [screen]
    [screen.factors]
    returned = ["final"]
    n_nodes = [50]
    """
    path = _study(tmp_path, screen, confs=("fast-ip",), study_extra="judge_nodes = 800")
    p = run_cli(tmp_path, "run", str(path), "--quiet")
    assert p.returncode == 0, p.stderr
    p = run_cli(tmp_path, "report", str(path))
    assert p.returncode == 0, p.stderr
    text = (tmp_path / "report" / "s" / "findings.md").read_text()
    for cited in re.findall(r"\[(factor `[^`]+`|interactions), row (\d+)\]", text):
        section = text.split(f"## {cited[0]}", 1)[1]
        assert f"\n| {cited[1]} |" in section
    assert "## factor `n_nodes`" in text and "## factor `returned`" in text
    df = ResultStore(tmp_path / "results" / "s" / "runs.sqlite", readonly=True).to_dataframe()
    coarse = df[df.ablation_factor == "n_nodes"]
    assert (coarse["judged.n_nodes"] == 400).all() and (df["fine.n_nodes"] == 800).all()


def test_the_paper_range_is_judged_by_the_intervals():
    n = 30
    levels = {("base", "base"): [False] * n, ("f", "on"): [i % 3 != 0 for i in range(n)],
              ("g", "on"): [True] * n}
    df = screen_runs(_runs(levels, n))
    tables = {f: effects(df, f) for f in ("f", "g")}
    said = [s.text for s in screen_findings(tables, paper_ranges={"c": (57.0, 74.0)})]
    assert any("base point gives c a success of 0.0 %" in s for s in said)
    # f: 66.7 % meets 57-74 %; g: 100 % (Wilson 88.6-100) does not
    assert any(s.startswith("f = on gives c a success consistent") for s in said)
    assert not any(s.startswith("g = on gives c") for s in said)
    # a base already inside the range says so and lists no level
    levels[("base", "base")] = [i % 3 != 0 for i in range(n)]
    df = screen_runs(_runs(levels, n))
    tables = {f: effects(df, f) for f in ("f", "g")}
    said = [s.text for s in screen_findings(tables, paper_ranges={"c": (57.0, 74.0)})]
    assert any("already consistent" in s for s in said)
    assert not any("gives c a success consistent" in s for s in said)


def test_a_log_nan_run_made_before_its_rule_is_named_precisely(tmp_path):
    """A stored run of ``log_domain = nan`` (Eq. 2) made before the rule entered its
    identity re-runs, and only ``log_nan`` is named as changed: the stored document's
    "nan" value (decoded as a float by the store) is not a difference."""
    study = load_study("ablation-fidelity")
    tasks = [t for t in expand(study, starts=1)["exp3"] if t["configuration"] == "paper-ip"]
    nan_task = next(t for t in tasks if t["problem"].model.log_domain == "nan"
                    and t["problem"].model.objective == "paper")
    floor_task = next(t for t in tasks if t["problem"].model.log_domain == "floor")
    with ResultStore(tmp_path / "s.sqlite") as store:
        for t in (nan_task, floor_task):
            ident = identity(t)
            old_doc = {k: v for k, v in ident.config.items() if k != "log_nan"}
            old_hash = digest(old_doc)
            old_input = digest({"config": old_hash, "x0": t["x0"], "seed": t["seed"]})
            store.put(task_key(t), {"x0": t["x0"], "seed": t["seed"]},
                      meta={"input_hash": old_input, "config_hash": old_hash}, inputs=old_doc)
        ch = changes(store, [nan_task, floor_task])
    assert ch.changed == [task_key(nan_task)]  # the floor run keeps its identity
    assert dict(ch.what) == {"log_nan": 1}


def test_a_no_effect_finding_states_the_smallest_effect_it_rules_out():
    """A quiet level's sentence gives each measure's equivalence bound: the larger end of
    its interval, or, where every pair agreed (a zero-width bootstrap interval), the Wilson
    bound of the discordant share; and it flags a base at 0 %."""
    nan = math.nan
    row = dict(level="exact", configuration="paper-ip", context="", row=0, experiments="exp1",
               success_diff_lo=-4.0, success_diff_hi=8.3, success_base_pct=50.0, success_n=60,
               within_diff_lo=0.0, within_diff_hi=0.0, within_base_pct=0.0, within_n=60,
               fine_diff_lo=nan, fine_diff_hi=nan, t_calc_ratio_lo=0.8, t_calc_ratio_hi=1.1)
    text = screen_findings({"gradient": pd.DataFrame([row])}, paper_ranges={})[0].text
    assert "success within ±8.3 points" in text
    assert "within 1 % within ±6.0 points at a base of 0 %, no pair of 60 differs" in text
    assert "t_calc within ×1.25" in text and "fine grid" not in text
