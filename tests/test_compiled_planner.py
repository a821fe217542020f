"""The compiled planner (issue 41): the compiled DE is the Python DE's algorithm, counted as
it is; the realtime preset runs DE and SQP compiled; deadline_ms stops every stage and
always returns a design, and a generous deadline changes nothing."""
from __future__ import annotations

import numpy as np
import pytest
from conftest_solvers import exp3, exp3_model
from numba import njit

from idto_study.formulations.kernel import VALUES_SIGNATURE
from idto_study.formulations.model import model_for
from idto_study.formulations.problem import Problem
from idto_study.formulations.program import Budget, build_program
from idto_study.preset_file import load_presets
from idto_study.runners.backends import de_compiled
from idto_study.runners.backends.differential_evolution import DEOptions, differential_evolution
from idto_study.runners.backends.realtime import coarse_model
from idto_study.runners.backends.result import Status
from idto_study.runners.backends.solve import solve
from idto_study.runners.backends.sqp_core import TIME_LIMIT
from idto_study.runners.backends.sqp_core import polish as sqp_polish

INFEASIBLE_START = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0])
#: A feasible Exp 3 design (fuel objective) away from the optimum (tests/test_realtime.py).
FEASIBLE_START = np.array([-6.760507042734963, 3.066415522551358, 3.1621740686359514,
                           -3.4077894652817826, -1.5390095596532152, -1.796296682533951,
                           15.87262543391158])
#: the realtime preset's stages (study/data/presets.toml), its solver settings left out
STAGES = dict(coarse_nodes=8, population=70, generations=30, weight=1.5, crossover=0.3,
              mid_nodes=50, mid_scaling="bounds", mid_ftol=1e-5, mid_maxiter=30, ftol=1e-6,
              maxiter=60)
COMPILED = dict(STAGES, engine="compiled", polish="sqp")
OPTIONS = DEOptions(weight=1.5, crossover=0.3, population=70, mode="feasibility",
                    max_generations=30)


@njit(VALUES_SIGNATURE)
def _toy(X, data, F, C):
    """(x - 0.3)^2 summed, subject to x0 <= 0.1: the optimum (0.1, 0.3, 0.3), F = 0.04."""
    for b in range(X.shape[0]):
        F[b] = 0.0
        for j in range(X.shape[1]):
            F[b] += (X[b, j] - 0.3) ** 2
        C[b, 0] = X[b, 0] - data[0]
    return 0.0


def _toy_python(X):
    return np.square(X - 0.3).sum(axis=1), np.square(np.maximum(X[:, 0] - 0.1, 0.0))


def test_the_compiled_de_finds_a_known_constrained_optimum():
    lo, hi = -np.ones(3), np.ones(3)
    opts = DEOptions(population=30, mode="feasibility", max_generations=300, f_tol=1e-12,
                     x_tol=1e-7)
    for seed in range(3):
        r = de_compiled.run(_toy, np.array([0.1]), 1, lo, hi, None, seed=seed, options=opts)
        p = differential_evolution(_toy_python, lo, hi, seed=seed, options=opts)
        for got in (r, p):
            assert got.feasible
            np.testing.assert_allclose(got.x, [0.1, 0.3, 0.3], atol=2e-3)
            assert got.f == pytest.approx(0.04, abs=1e-5)
        assert r.nfev == 30 * (r.generations + 1)


@pytest.fixture(scope="module")
def fuel_problems() -> dict[str, Problem]:
    from idto_study.study_file import load_study
    study = load_study("paper-fuel")
    return {e: study.problem(e) for e in ("exp1", "exp2", "exp3")}


def test_the_compiled_de_reaches_the_python_des_basins_on_exp_1_to_3(fuel_problems):
    """On the coarse model, from one start and eight seeds per experiment: both DEs end
    feasible with comparable best objectives (the same random stream; the values differ
    in the last bits, so runs may part on a near tie) and count the same evaluations."""
    for exp, prob in fuel_problems.items():
        pp = build_program(model_for(prob.with_model(padding="spacing")))
        coarse = coarse_model(pp, 8)
        assert de_compiled.supported(coarse)

        def evaluate(X, coarse=coarse):
            e = coarse.evaluate(X)
            return e.objective, coarse.penalty(e.c_max)

        fc, fp = [], []
        for seed in range(8):
            c = de_compiled.compiled_de(coarse, pp.lower, pp.upper, INFEASIBLE_START,
                                        seed=seed, options=OPTIONS)
            p = differential_evolution(evaluate, pp.lower, pp.upper, INFEASIBLE_START,
                                       seed=seed, options=OPTIONS)
            assert (c.nfev, c.generations, c.stop_reason) == (p.nfev, p.generations,
                                                              p.stop_reason), exp
            assert c.feasible == p.feasible, exp
            fc.append(c.f)
            fp.append(p.f)
        fc, fp = np.array(fc), np.array(fp)
        assert np.all(np.isfinite(fc)), exp
        assert np.median(fc) == pytest.approx(np.median(fp), rel=0.02), exp
        assert fc.min() == pytest.approx(fp.min(), rel=0.02), exp
        assert fc.max() <= 1.1 * fp.max(), exp


def test_the_compiled_de_stops_at_its_deadline_and_evaluation_limit():
    pp = build_program(exp3_model(objective="fuel"))
    coarse = coarse_model(pp, 8)
    past = de_compiled.compiled_de(coarse, pp.lower, pp.upper, INFEASIBLE_START, seed=0,
                                   options=OPTIONS, budget=Budget(deadline=0.0))
    assert (past.stop_reason, past.generations, past.nfev) == ("deadline", 0, 70)
    capped = de_compiled.compiled_de(coarse, pp.lower, pp.upper, INFEASIBLE_START, seed=0,
                                     options=OPTIONS, budget=Budget(max_evaluations=500))
    assert (capped.stop_reason, capped.nfev) == ("max_evaluations", 490)
    # the start design is the last member of the first population
    assert np.array_equal(past.population[-1], INFEASIBLE_START)


def test_the_compiled_sqp_stops_at_a_passed_deadline():
    model = exp3_model(objective="fuel")
    x = (model.lower + model.upper) / 2
    r = sqp_polish(model, x, 1e-6, 60, deadline=0.0)
    assert r.status == TIME_LIMIT and r.nit == 0 and r.nfev == 1
    free = sqp_polish(model, x, 1e-6, 60)
    assert free.status != TIME_LIMIT and free.nit > 0


@pytest.fixture(scope="module")
def fuel():
    return exp3(objective="fuel")


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_both_engines_count_the_global_stage_alike(fuel, engine):
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3,
              settings=dict(STAGES, engine=engine, polish="sqp"))
    de = r.stages[0]
    assert de.name == "coarse-de" and de.native_status == "max_generations"
    assert de.nfval == 70 * (de.generations + 1) == 70 * 31
    assert r.nfval == 1 + sum(s.nfval for s in r.stages)
    assert r.success


def test_the_engines_plan_alike_from_one_seed(fuel):
    a = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3, settings=dict(STAGES, polish="sqp"))
    b = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=3, settings=COMPILED)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-6)


@pytest.mark.parametrize("settings", [COMPILED, STAGES], ids=["compiled", "python"])
def test_a_generous_deadline_changes_nothing(fuel, settings):
    free = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=5, settings=settings)
    bounded = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=5,
                    settings=dict(settings, deadline_ms=600e3))
    assert np.array_equal(free.x, bounded.x)
    assert (free.objective, free.nfval, free.status) == (bounded.objective, bounded.nfval,
                                                         bounded.status)
    assert [(s.name, s.nfval, s.native_status) for s in free.stages] == \
        [(s.name, s.nfval, s.native_status) for s in bounded.stages]


@pytest.mark.parametrize("settings", [COMPILED, STAGES], ids=["compiled", "python"])
def test_a_tiny_deadline_still_returns_a_design_with_a_budget_status(fuel, settings):
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=5,
              settings=dict(settings, deadline_ms=0.5))
    x = np.asarray(r.x, float)
    assert x.shape == (7,) and np.all(np.isfinite(x))
    assert r.status == Status.for_budget("time")
    # no wall-clock assertion (a loaded machine): the status and the work done say it stopped
    assert r.nfval < 1 + 70 * 31  # the global stage did not finish
    # the answer is the best the full model judged: the start, or the stage's start judged
    # late (runners.backends.realtime.judge_late), never a worse one
    start = model_for(fuel).evaluate(INFEASIBLE_START)
    assert r.max_violation <= max(float(start.c_max.max()), 0.0) + 1e-12


def test_a_deadline_in_the_middle_stage_returns_the_des_plan_judged_late(fuel, monkeypatch):
    """The middle stage stopped by its clock (forced: a deadline already past when it
    starts) hands on the DE's best member, which the full model judges once, late: the
    answer is that plan, not the infeasible initial guess."""
    from idto_study.runners.backends import sqp_core
    real = sqp_core.polish
    monkeypatch.setattr(sqp_core, "polish", lambda *a, **kw: real(*a, **{**kw, "deadline": 0.0}))
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=5, settings=COMPILED)
    assert r.status == Status.for_budget("time")
    assert [s.name for s in r.stages] == ["coarse-de", "mid-slsqp"]
    start = model_for(fuel).evaluate(INFEASIBLE_START)
    assert not np.array_equal(r.x, INFEASIBLE_START)
    assert r.max_violation < float(start.c_max.max())  # the DE's plan beats the guess


def test_a_deadline_inside_the_compiled_sqp_returns_the_best_judged(fuel, monkeypatch):
    """The compiled SQP stopped by its clock (here: a deadline already past when it
    starts, forced, since a real one cannot be timed to fall inside it): the planner
    returns a time status and the best design the full model judged, the start."""
    from idto_study.runners.backends import sqp_core
    real = sqp_core.polish
    monkeypatch.setattr(sqp_core, "polish", lambda *a, **kw: real(*a, **{**kw, "deadline": 0.0}))
    r = solve(fuel, "realtime", x0=FEASIBLE_START, seed=5, settings=COMPILED)
    assert r.status == Status.for_budget("time")
    assert [s.name for s in r.stages] == ["mid-slsqp"]  # the global stage skipped: a replan
    np.testing.assert_array_equal(r.x, FEASIBLE_START)


def test_an_evaluation_budget_stops_the_compiled_de(fuel):
    r = solve(fuel, "realtime", x0=INFEASIBLE_START, seed=5, settings=COMPILED,
              max_evaluations=500)
    assert r.status == Status.for_budget("evaluations")
    assert r.nfval <= 500 and r.stages[0].native_status == "max_evaluations"
    assert r.stages[0].nfval == 70 * 7  # the start's check, then 7 populations fit in 500


def test_the_realtime_preset_runs_the_compiled_path():
    presets = load_presets()
    assert presets["realtime"].settings["engine"] == "compiled"
    assert presets["realtime"].settings["polish"] == "sqp"
    assert presets["realtime"].settings["replan"] == "basin"
    old = presets["realtime-slsqp"].settings
    assert old.get("engine", "python") == "python" and old.get("polish", "slsqp") == "slsqp"
    assert old.get("replan", "de") == "de"
    same = {k: v for k, v in presets["realtime"].settings.items()
            if k not in ("engine", "polish", "replan")}
    assert same == old


def test_a_deadline_holds_on_a_program_run_directly(fuel):
    """A program built and run without solve()'s reset still has a clock start: the
    deadline counts from the evaluator's creation, and a design is returned."""
    from idto_study.runners.backends.realtime import RealTime
    pp = build_program(model_for(fuel))
    be = RealTime()
    out = be.run(pp, INFEASIBLE_START, be.settings(dict(COMPILED, deadline_ms=0.5)), seed=5,
                 budget=Budget())
    assert out.x.shape == (7,) and np.all(np.isfinite(out.x))
    assert out.hint == Status.for_budget("time")
