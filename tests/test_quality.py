"""Solution quality: anytime traces, the relative fmincon tolerance, reference optima as
data, and the profile / target measures of report.stats.quality.

Oracles: a :class:`SpyModel` replay of every design the solver asked for (the running
minimum of the feasible objectives, recomputed here by the model itself), central
differences for the gradient norm, and hand-computed profiles on synthetic traces.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from conftest_solvers import SMOOTH_DESIGN, SpyModel, exp3, exp3_model

from idto_study.formulations.problem import problem_key
from idto_study.formulations.program import Trace, build_program
from idto_study.formulations.quality import TAUS, Optimum, gap, quality, tau_label
from idto_study.report.stats.quality import (
    add_targets,
    data_profile,
    gap_curve,
    performance_profile,
    quality_ranking,
    to_target,
)
from idto_study.runners.backends.drake_solvers import relative_optimality
from idto_study.runners.backends.solve import solve

IPOPT_PAPER = dict(tol=1e-3, dual_inf_tol=1e-3, constr_viol_tol=1e-3, compl_inf_tol=1e-3,
                   max_iter=300)


# ----------------------------------------------------------------- anytime traces
@pytest.mark.parametrize("backend,settings", [("ipopt", IPOPT_PAPER),
                                              ("de", {"max_generations": 5})])
def test_trace_is_the_running_best_feasible_objective(backend, settings):
    spy = SpyModel(exp3_model(objective="fuel"))
    x0 = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 2.0, 20.0])
    res = solve(spy, backend, x0=x0, seed=3, settings=settings, max_evaluations=600)
    tr = res.trace
    assert tr is not None and len(tr["objective"]) >= 1
    # Oracle: replay every design the solver asked for through the model itself.
    seen = spy.seen()
    ev = spy._model.evaluate(seen)
    feas = spy._model.feasible(seen, ev.c_max)
    running = np.minimum.accumulate(np.where(feas, ev.objective, np.inf))
    assert np.isfinite(running[-1])
    assert tr["objective"][-1] == pytest.approx(running[-1], rel=1e-12)
    f = np.asarray(tr["objective"])
    assert np.all(np.diff(f) < 0)  # strictly improving
    assert np.all(np.diff(tr["time"]) >= 0) and np.all(np.diff(tr["nfval"]) >= 0)
    assert tr["nfval"][-1] <= res.nfval and tr["time"][-1] <= res.t_calc
    # Every entry is the objective of a feasible design the solver asked for.
    feasible_values = ev.objective[feas]
    for value in f:
        assert np.min(np.abs(feasible_values - value)) <= 1e-12 * abs(value)
    assert res.success and res.objective >= running[-1] * (1 - 1e-12)


def test_trace_thins_tiny_steps_but_keeps_the_final_best():
    t = Trace(origin=0.0, rel_step=1e-3)
    for n, f in enumerate([10.0, 9.0, 8.9999, 8.9998, 8.0, 7.99999], start=1):
        t.add(n, f)
    d = t.to_dict()
    assert d["objective"] == [10.0, 9.0, 8.0, 7.99999]
    assert d["nfval"] == [1, 2, 5, 6]


def test_solve_without_trace():
    res = solve(exp3(objective="fuel"), "ipopt", x0=SMOOTH_DESIGN, settings=IPOPT_PAPER,
                max_evaluations=50, trace=False)
    assert res.trace is None


# ------------------------------------------------------------ relative tolerance
def test_relative_optimality_scales_by_the_x0_gradient_norm():
    model = exp3_model(objective="fuel")
    pp = build_program(model)
    x0 = SMOOTH_DESIGN + 0.3
    out = relative_optimality(pp, x0, dict(IPOPT_PAPER))
    # Oracle: central differences of the objective.
    h = 1e-6 * np.maximum(np.abs(x0), 1.0)
    g = [(model.evaluate(x0 + h[i] * np.eye(7)[i]).objective[0]
          - model.evaluate(x0 - h[i] * np.eye(7)[i]).objective[0]) / (2 * h[i])
         for i in range(7)]
    mu = np.max(np.abs(g))
    assert out["tol"] == pytest.approx(1e-3 * mu, rel=1e-5)
    assert out["dual_inf_tol"] == pytest.approx(1e-3 * mu, rel=1e-5)
    assert pp.evaluator.counters.values == 1  # one counted evaluation at x0


def test_relative_tolerance_goes_further_on_the_fuel_objective():
    x0 = np.array([4.0, -3.0, 2.0, 1.0, -2.0, 3.0, 30.0])
    prob = exp3(objective="fuel")
    absolute = solve(prob, "ipopt", x0=x0, settings=IPOPT_PAPER, max_evaluations=3000)
    relative = solve(prob, "ipopt", x0=x0, max_evaluations=3000,
                     settings={**IPOPT_PAPER, "max_iter": 3000,
                               "tolerance_scaling": "x0-gradient"})
    assert relative.success and absolute.success
    assert relative.nfval > absolute.nfval
    assert relative.objective < absolute.objective


# ------------------------------------------------------------- optima as data
def test_problem_key_tracks_objective_and_feasible_set_only():
    base = exp3(objective="fuel")
    assert problem_key(base) == problem_key(base.with_model(aggregation="ks"))
    assert problem_key(base) == problem_key(base.with_model(gradient="fd"))
    assert problem_key(base) != problem_key(exp3(objective="paper"))
    assert problem_key(base) != problem_key(base.with_model(n_nodes=200))
    import dataclasses
    sph = dataclasses.replace(base.scenario.spheres[0], radius=11.0)
    moved = dataclasses.replace(base, scenario=dataclasses.replace(
        base.scenario, spheres=(sph, *base.scenario.spheres[1:])))
    assert problem_key(moved) != problem_key(base)


def test_gap_and_quality_flags():
    assert gap(1.01, 1.0) == pytest.approx(0.01)
    assert gap(-99.0, -100.0) == pytest.approx(0.01)  # F* < 0: divided by |F*|
    assert math.isnan(gap(float("nan"), 1.0)) and math.isnan(gap(1.0, 0.0))
    ref = Optimum("k", "exp3", "fuel", 400, 2.0, [0.0] * 6 + [10.0], 0.0, {}, "test")
    q = quality(2.01, True, ref)
    assert q["gap"] == pytest.approx(0.005) and q["reference_t_f"] == 10.0
    assert q["quality"] == {tau_label(1e-1): True, tau_label(1e-2): True,
                            tau_label(1e-3): False}
    assert not any(quality(2.01, False, ref)["quality"].values())  # infeasible: never
    none = quality(2.0, True, None)
    assert math.isnan(none["gap"]) and set(none["quality"].values()) == {None}
    assert [tau_label(t) for t in TAUS] == ["tau_1e-01", "tau_1e-02", "tau_1e-03"]


# --------------------------------------------------------- targets and profiles
def _synthetic() -> pd.DataFrame:
    """Two configurations x two starts, F* = 1, hand-made traces."""
    def row(cfg, start, t, f, ok=True):
        return {"configuration": cfg, "experiment": "exp1", "start_index": start,
                "success": ok, "reference_objective": 1.0, "gap": f[-1] - 1.0,
                "t_calc": t[-1], "trace.time": t, "trace.objective": f,
                "trace.nfval": [8 * (i + 1) for i in range(len(t))],
                "quality.tau_1e-02": ok and f[-1] <= 1.01}
    return pd.DataFrame([row("a", 0, [0.1, 0.2], [1.5, 1.005]),
                         row("a", 1, [0.1], [1.2]),
                         row("b", 0, [0.4], [1.0]),
                         row("b", 1, [0.3, 0.9], [1.1, 1.001]),
                         ])


def test_time_to_target_and_data_profile():
    df = add_targets(_synthetic(), (1e-2,))
    assert df["ttt_1e-02"].tolist() == [0.2, math.inf, 0.4, 0.9]
    assert df["ett_1e-02"].tolist() == [16.0, math.inf, 8.0, 16.0]
    grid = np.array([0.15, 0.25, 0.5, 1.0])
    a = df[df.configuration == "a"]
    np.testing.assert_allclose(data_profile(a, 1e-2, "time", grid), [0, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(data_profile(a, 1e-2, "nfval", np.array([1.0, 2.0])),
                               [0, 0.5])  # 16 evaluations = 2 simplex gradients
    assert to_target(None, 1.0, 0.1) == (math.inf, math.inf)


def test_failed_runs_never_reach_a_target():
    df = _synthetic()
    df.loc[0, "success"] = False
    assert math.isinf(add_targets(df, (1e-2,))["ttt_1e-02"].iloc[0])


def test_performance_profile_by_hand():
    df = add_targets(_synthetic(), (1e-2,))
    prof = performance_profile(df, 1e-2, ["a", "b"], np.array([1.0, 2.0, 5.0]))
    # start 0: a 0.2, b 0.4 -> ratios 1, 2; start 1: a never, b 0.9 -> ratios inf, 1.
    np.testing.assert_allclose(prof["a"], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(prof["b"], [0.5, 1.0, 1.0])


def test_gap_curve_steps():
    df = _synthetic().iloc[[0]]
    out = gap_curve(df, np.array([0.05, 0.1, 0.15, 0.3]))
    np.testing.assert_allclose(out[0], [np.inf, 0.5, 0.5, 0.005])


def test_quality_ranking_orders_by_time_to_target():
    rank = quality_ranking(_synthetic(), n_resamples=200)
    assert rank["configuration"].tolist() == ["a", "b"] or rank["ttt_median_s"].is_monotonic_increasing
    a = rank.set_index("configuration").loc["a"]
    assert a["within_pct"] == 50.0 and a["n_runs"] == 2
    assert a["ttt_median_s"] == 0.2  # inverted-CDF median of {0.2, inf}


def test_refresh_quality_rederives_gaps_from_logged_objectives():
    from idto_study.formulations.quality import ReferenceOptima
    from idto_study.report.stores.runs import refresh_quality
    ref = Optimum("k", "exp3", "fuel", 400, 1.9, [0.0] * 6 + [10.0], 0.0, {}, "adopted")
    opt = ReferenceOptima(path=None, entries={"k": ref})
    runs = pd.DataFrame([{"reference_key": "k", "reference_objective": 2.0, "objective": 2.0,
                          "success": True, "gap": 0.0, "quality.tau_1e-02": True},
                         {"reference_key": "other", "reference_objective": 5.0,
                          "objective": 5.0, "success": True, "gap": 0.0,
                          "quality.tau_1e-02": True}])
    out, n = refresh_quality(runs, opt)
    assert n == 1
    assert out.loc[0, "gap"] == pytest.approx(0.1 / 1.9)
    assert out.loc[0, "quality.tau_1e-02"] is False or not out.loc[0, "quality.tau_1e-02"]
    assert out.loc[1, "gap"] == 0.0  # its reference is not in the file: left as logged
    assert runs.loc[0, "gap"] == 0.0  # the input is not modified


def test_a_malformed_optima_file_is_a_config_error(tmp_path):
    from idto_study.formulations.problem import ConfigError
    from idto_study.formulations.quality import load_optima
    bad = tmp_path / "optima.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="optima.json: optima: not a valid"):
        load_optima(bad)
    bad.write_text('{"optima": [{"key": "k"}]}')
    with pytest.raises(ConfigError, match=r"optima\[0\]"):
        load_optima(bad)
    assert load_optima(tmp_path / "missing.json").entries == {}
