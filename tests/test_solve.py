"""Tests of runners.backends.solve.solve over every backend: accuracy on a known optimum, fault
handling (exceptions, NaN, time and evaluation budgets, bad designs), caller errors,
the hybrid's two stages, determinism and the presets.

Tests marked ``xfail(strict=True)`` document known limitations: each reason names the code
and the failing behaviour; they start to XPASS (and so fail the suite) once fixed.
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest_solvers import (
    ROSEN_OPT,
    ROSEN_X0,
    FaultyRosenbrock,
    exp3,
    exp3_model,
    feasible_exp3_fuel_design,
)

import idto_study.runners.backends.de_hybrid as evolution
from idto_study.formulations.toy import ConstrainedRosenbrock
from idto_study.preset_file import DEFAULT_PRESET_FILE, load_presets
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.backends import base as backend_mod
from idto_study.runners.backends.base import Backend, Outcome, backend_names, get_backend, register
from idto_study.runners.backends.result import STATUSES, SolveResult
from idto_study.runners.backends.solve import solve

ALL_BACKENDS = ("de", "hybrid", "ipopt", "nlopt-auglag", "nlopt-ccsaq", "nlopt-cobyla",
                "nlopt-isres", "nlopt-mma", "nlopt-slsqp", "realtime", "scipy-slsqp",
                "scipy-trust-constr", "snopt")
OK_STATUSES = ("solved", "feasible_not_optimal", "iteration_limit", "evaluation_limit")

# Drake's default NLopt xtol_rel = 1e-6 stops MMA/CCSAQ/AUGLAG/COBYLA about 2e-3 from
# (1, 1); the declared xtol_rel setting releases it.
_NLOPT_TIGHT = {"xtol_abs": 1e-10, "xtol_rel": 0.0, "max_eval": 30000, "constraint_tol": 1e-8}

#: Settings that make each backend converge tightly on ConstrainedRosenbrock, and marks.
ROSENBROCK_CASES = {
    "ipopt": ({"tol": 1e-10}, None),
    "snopt": ({"major_optimality_tolerance": 1e-10}, None),
    "nlopt-slsqp": ({"xtol_abs": 1e-10, "max_eval": 10000}, None),
    "nlopt-mma": (_NLOPT_TIGHT, None),
    "nlopt-ccsaq": (_NLOPT_TIGHT, None),
    "nlopt-auglag": (_NLOPT_TIGHT, None),
    "nlopt-cobyla": (_NLOPT_TIGHT, None),
    # ISRES is random and unseeded (NLopt seeds it from the clock); with xtol_rel
    # released it reached (1, 1) to < 1e-6 in 10 of 10 trials.
    "nlopt-isres": ({"xtol_abs": 1e-10, "xtol_rel": 0.0, "max_eval": 20000}, None),
    "scipy-slsqp": ({"ftol": 1e-12}, None),
    # gtol = xtol = 1e-10 is NOT enough (ends 1.55e-4 away): the optimum lies on the disk
    # with a zero multiplier, so the barrier (barrier_tol 1e-8, not a setting) keeps the
    # iterate ~sqrt(mu) inside; gtol = 1e-12 drives it to 1.4e-5.
    "scipy-trust-constr": ({"gtol": 1e-12, "xtol": 1e-12}, None),
    "de": ({"max_generations": 500, "f_tol": 1e-10, "x_tol": 1e-10}, None),
    "hybrid": ({"local": "ipopt", "local_settings": {"tol": 1e-10}}, None),
    # a toy model has no coarse copy: the DE stage runs on the model itself
    "realtime": ({"ftol": 1e-12, "maxiter": 500}, None),
}


def _case(name):
    settings, mark = ROSENBROCK_CASES[name]
    return pytest.param(name, settings, id=name, marks=[mark] if mark else [])


def test_every_backend_is_registered_and_has_a_case():
    # the package's own (a test may have registered fault-injection backends too)
    own = tuple(n for n in backend_names()
                if type(get_backend(n)).__module__.startswith("idto_study.runners."))
    assert own == ALL_BACKENDS
    assert set(ROSENBROCK_CASES) == set(ALL_BACKENDS)


@pytest.mark.parametrize("name, settings", [_case(n) for n in ALL_BACKENDS])
def test_backend_solves_constrained_rosenbrock(name, settings):
    r = solve(ConstrainedRosenbrock(), name, x0=ROSEN_X0, seed=3, settings=settings)
    assert r.backend == name and r.x0 == ROSEN_X0.tolist()
    assert r.nfval > 0
    assert r.status in OK_STATUSES, (r.status, r.native_status, r.message)
    assert r.success
    err = float(np.max(np.abs(np.array(r.x) - ROSEN_OPT)))
    assert err <= 1e-4, f"{name}: |x - (1, 1)|_inf = {err:.3g} ({r.native_status})"
    assert r.objective == pytest.approx(0.0, abs=1e-6)
    assert r.settings == get_backend(name).settings(settings)


def test_nlopt_default_xtol_rel_stops_short():
    """Why the cases above set xtol_rel = 0: with Drake's default (1e-6) MMA stops early."""
    r = solve(ConstrainedRosenbrock(), "nlopt-mma", x0=ROSEN_X0, seed=3,
              settings={**_NLOPT_TIGHT, "xtol_rel": 1e-6})
    assert np.max(np.abs(np.array(r.x) - ROSEN_OPT)) > 1e-4


@pytest.mark.xfail(strict=True, reason="known limitation (documented in the backend's "
                   "description): Drake passes NLopt no seed and NLopt seeds ISRES from the "
                   "clock, so two solves with the same seed differ")
def test_nlopt_isres_is_reproducible_with_a_seed():
    s = {"max_eval": 2000}
    a = solve(ConstrainedRosenbrock(), "nlopt-isres", x0=ROSEN_X0, seed=7, settings=s)
    b = solve(ConstrainedRosenbrock(), "nlopt-isres", x0=ROSEN_X0, seed=7, settings=s)
    assert a.x == b.x


# ----------------------------------------------------------- unavailable backend
def test_unavailable_backend_gives_a_crashed_record(monkeypatch):
    be = get_backend("snopt")
    monkeypatch.setattr(type(be), "available", lambda self: (False, "SNOPT licence missing (test)"))
    r = solve(ConstrainedRosenbrock(), "snopt", x0=ROSEN_X0)
    assert r.status == "crashed" and not r.success
    assert "SNOPT licence missing (test)" in r.message
    assert r.native_status == "unavailable"
    assert r.x == ROSEN_X0.tolist() and r.nfval == 0


# ------------------------------------------------------------------- the hybrid
@pytest.fixture(scope="module")
def fuel_problem():
    return exp3(objective="fuel")


def test_hybrid_from_a_feasible_guess_stops_de_at_generation_zero(fuel_problem):
    x0 = np.array(feasible_exp3_fuel_design())
    r = solve(fuel_problem, "hybrid", x0=x0, seed=7)
    de, local = r.stages
    assert de.name == "de" and local.name == "ipopt"
    assert de.generations == 0 and de.reached_feasible is True
    assert de.nfval == 70 and de.native_status == "feasible"
    assert r.nfval == de.nfval + local.nfval
    assert r.success and r.status in OK_STATUSES


def test_hybrid_de_stops_at_first_feasible_generation_and_hands_over_its_best(
        fuel_problem, monkeypatch):
    model = exp3_model(objective="fuel")
    x0 = np.random.default_rng(123).uniform(model.lower, model.upper)
    assert model.penalty(model.evaluate(x0).c_max)[0] > 0.0  # infeasible start
    generations, captured = [], {}
    de_original = evolution.differential_evolution

    def de_spy(*args, **kwargs):
        assert kwargs.get("callback") is None
        kwargs["callback"] = lambda g, pop, F, Fp: generations.append((g, pop, F, Fp))
        captured["de"] = res = de_original(*args, **kwargs)
        return res

    local = type(get_backend("ipopt"))  # backends are registered classes
    run_original = local.run

    def run_spy(self, pp, x, settings, **kw):
        captured["local_x0"] = np.array(x, float)
        return run_original(self, pp, x, settings, **kw)

    monkeypatch.setattr(evolution, "differential_evolution", de_spy)
    monkeypatch.setattr(local, "run", run_spy)
    r = solve(fuel_problem, "hybrid", x0=x0, seed=7)
    de_stage = r.stages[0]
    de = captured["de"]
    assert de_stage.reached_feasible is True and de.feasible and de.fp == 0.0
    assert de_stage.generations == de.generations >= 1
    # Stopped at the FIRST generation with F_p = 0.
    assert [g for g, *_ in generations] == list(range(de.generations + 1))
    assert all(Fp.min() > 0.0 for _, _, _, Fp in generations[:-1])
    _, pop, F, Fp = generations[-1]
    assert Fp.min() == 0.0
    assert de_stage.nfval == 70 * (de.generations + 1)
    # The local stage starts from the DE's best: F_p = 0 with the lowest F among those.
    feasible = np.flatnonzero(Fp == 0.0)
    best = feasible[np.argmin(F[feasible])]
    np.testing.assert_array_equal(captured["local_x0"], de.x)
    np.testing.assert_array_equal(captured["local_x0"], pop[best])
    assert model.penalty(model.evaluate(captured["local_x0"]).c_max)[0] == 0.0
    assert r.stages[1].name == "ipopt" and r.stages[1].nfval > 0


# ------------------------------------------------------------- fault injection
FAULT_BACKENDS = ("ipopt", "nlopt-slsqp", "scipy-slsqp", "de")
@pytest.mark.parametrize("name", FAULT_BACKENDS)
def test_model_exception_during_the_solve_gives_a_crashed_record(name):
    model = FaultyRosenbrock("raise_first")
    r = solve(model, name, x0=ROSEN_X0, seed=0)
    assert r.status == "crashed", (r.status, r.message)
    assert not r.success
    assert FaultyRosenbrock.MESSAGE in r.message and "RuntimeError" in r.message
    assert r.x == ROSEN_X0.tolist()  # nothing evaluated: the initial guess comes back


@pytest.mark.parametrize("name", FAULT_BACKENDS)
def test_model_that_always_raises_gives_a_crashed_record(name):
    r = solve(FaultyRosenbrock("raise"), name, x0=ROSEN_X0, seed=0)
    assert r.status == "crashed" and not r.success
    assert FaultyRosenbrock.MESSAGE in r.message


@pytest.mark.parametrize("name", FAULT_BACKENDS)
def test_nan_model_gives_a_numerical_error(name):
    r = solve(FaultyRosenbrock("nan"), name, x0=ROSEN_X0, seed=0,
              settings={"max_generations": 5} if name == "de" else None)
    assert r.status == "numerical_error", (r.status, r.native_status, r.message)
    assert not r.success
    assert np.all(np.isfinite(r.x))


@pytest.mark.parametrize("name", FAULT_BACKENDS)
def test_slow_model_stops_on_the_time_budget(name):
    model = FaultyRosenbrock("sleep")
    r = solve(model, name, x0=ROSEN_X0, seed=0, max_time=0.5)
    assert r.status == "time_limit", (r.status, r.native_status, r.message)
    # Stopped at the first evaluation after the deadline: at 0.3 s each, a handful of
    # evaluations (counted, not timed: no wall-clock bound is asserted).
    assert r.t_calc >= 0.5
    # (DE: one sleep per generation batch of 70, so at most two batches.)
    assert r.nfval <= (140 if name == "de" else 5)
    # The design returned was evaluated (the best so far or the initial guess).
    assert model.was_evaluated(r.x)
    if r.success:  # only if the best design seen is feasible
        assert max(r.constraints.values()) <= 1e-3


@pytest.mark.parametrize("name", FAULT_BACKENDS)
def test_evaluation_budget_gives_an_evaluation_limit(name):
    model = FaultyRosenbrock("ok")
    r = solve(model, name, x0=ROSEN_X0, seed=0, max_evaluations=10)
    assert r.status == "evaluation_limit", (r.status, r.native_status, r.message)
    assert r.nfval <= 10
    assert model.was_evaluated(r.x) or r.x == ROSEN_X0.tolist()
    assert "budget" in r.message


@pytest.mark.parametrize("kw", [{"max_evaluations": 10}], ids=["evaluations"])
def test_snopt_budget_gives_an_evaluation_limit(kw):
    r = solve(FaultyRosenbrock("ok"), "snopt", x0=ROSEN_X0, **kw)
    assert r.status == "evaluation_limit"


@pytest.fixture
def out_of_bounds_backend():
    @register
    class OutOfBounds(Backend):
        name = "test-out-of-bounds"
        description = "returns a design beyond the upper bounds (test only)"

        def run(self, pp, x0, settings, *, seed, budget):
            pp.evaluator.at(x0)
            return Outcome(np.asarray(pp.upper, float) + 0.5, "fake", "solved", 1)

    try:
        yield OutOfBounds.name
    finally:
        backend_mod._REGISTRY.pop(OutOfBounds.name, None)


def test_design_outside_the_bounds_gives_a_failed_record(out_of_bounds_backend):
    r = solve(ConstrainedRosenbrock(), out_of_bounds_backend, x0=ROSEN_X0)
    assert not r.success
    assert r.status in STATUSES and r.status not in OK_STATUSES
    assert "bounds" in r.message and "outside" in r.message
    assert r.x == [2.0, 2.0]  # reported as returned, judged failed
    assert out_of_bounds_backend in backend_names()


def test_registry_is_clean_after_the_fake_backend():
    assert "test-out-of-bounds" not in backend_names()


# ---------------------------------------------------------------- caller errors
def test_unknown_backend_lists_the_valid_names():
    with pytest.raises(ValueError) as info:
        solve(ConstrainedRosenbrock(), "fmincon", x0=ROSEN_X0)
    assert "fmincon" in str(info.value)
    for name in ALL_BACKENDS:
        assert name in str(info.value)


@pytest.mark.parametrize("name", ["ipopt", "de", "nlopt-slsqp", "hybrid"])
def test_unknown_setting_lists_the_valid_ones(name):
    with pytest.raises(ValueError) as info:
        solve(ConstrainedRosenbrock(), name, x0=ROSEN_X0, settings={"bogus_option": 1})
    text = str(info.value)
    assert "bogus_option" in text
    for valid in get_backend(name).parameters:
        assert valid in text


@pytest.mark.parametrize("settings", [{"max_iter": "many"}, {"max_iter": 1.5}, {"tol": True},
                                      {"mu_strategy": "fastest"}])
def test_bad_setting_value_is_a_caller_error(settings):
    with pytest.raises(ValueError, match="setting"):
        solve(ConstrainedRosenbrock(), "ipopt", x0=ROSEN_X0, settings=settings)


@pytest.mark.parametrize("x0", [[0.0], [np.nan, 0.0], [0.0, 0.0, 0.0]])
def test_malformed_x0_is_a_caller_error(x0):
    with pytest.raises(ValueError, match="x0"):
        solve(ConstrainedRosenbrock(), "ipopt", x0=np.array(x0))


@pytest.mark.parametrize("settings", [{"local": "fmincon"},
                                      {"local_settings": {"bogus_option": 1}}],
                         ids=["local", "local_settings"])
def test_hybrid_nested_caller_errors_raise(settings):
    try:
        r = solve(ConstrainedRosenbrock(), "hybrid", x0=ROSEN_X0, seed=0, settings=settings)
    except ValueError:
        return
    raise AssertionError(f"no ValueError; got status {r.status!r}: {r.message}")


# ----------------------------------------------------------------- determinism
@pytest.mark.parametrize("name", ["de", "hybrid"])
def test_seeded_stochastic_backends_are_deterministic(fuel_problem, name):
    assert get_backend(name).stochastic
    a = solve(fuel_problem, name, seed=7)
    b = solve(fuel_problem, name, seed=7)
    c = solve(fuel_problem, name, seed=8)
    assert a.x == b.x and a.nfval == b.nfval and a.x0 == b.x0
    assert [s.nfval for s in a.stages] == [s.nfval for s in b.stages]
    assert c.x != a.x


# --------------------------------------------------------------------- presets
@pytest.mark.parametrize("preset", ["paper-ip", "paper-hybrid", "paper-de"])
def test_presets_validate_against_their_backends(preset):
    p = load_presets()[preset]
    be = get_backend(p.backend)
    settings = be.settings(p.settings)
    assert set(settings) == set(be.parameters)
    if p.backend == "hybrid":  # the nested local settings too (not checked by settings())
        get_backend(settings["local"]).settings(settings["local_settings"])
    assert p.max_time is None or p.max_time > 0
    assert p.max_evaluations is None or p.max_evaluations >= 1


def test_paper_presets_match_the_paper_numbers():
    presets = load_presets()
    assert presets["paper-ip"].max_evaluations == 3000
    hy = presets["paper-hybrid"].settings
    assert (hy["population"], hy["weight"], hy["crossover"]) == (70, 1.5, 0.3)
    assert hy["local_max_evaluations"] == 1000
    assert presets["paper-de"].settings["max_generations"] == 100


def test_a_preset_gradient_mode_is_the_problem_model_option(fuel_problem, tmp_path):
    """The paper presets carry fmincon's forward differences as a preset field: solving
    them is solving the same preset without the field on the problem whose model option
    says "fd" (the oracle: the model-level mode, which every other path uses), and a
    study's task records the mode once, in its problem, where an ablation point's own
    ``gradient`` wins."""
    import dataclasses

    from idto_study.runners.backends.preset import fold_model_options
    from idto_study.runners.backends.solve import solve_preset
    from idto_study.runners.studies.identity import identity
    from idto_study.runners.studies.study import expand
    from idto_study.study_file import load_study

    presets = load_presets()
    ip = presets["paper-ip"]
    assert ip.gradient == "fd" and presets["paper-hybrid"].gradient == "fd"
    assert presets["realtime"].gradient is None
    x0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 15.0]
    a = solve_preset(fuel_problem, dataclasses.replace(ip, max_evaluations=120), x0=x0)
    b = solve_preset(fuel_problem.with_model(gradient="fd"),
                     dataclasses.replace(ip, max_evaluations=120, gradient=None), x0=x0)
    c = solve_preset(fuel_problem, dataclasses.replace(ip, max_evaluations=120, gradient=None),
                     x0=x0)
    assert (a.x, a.nfval, a.ngrad, a.status) == (b.x, b.nfval, b.ngrad, b.status)
    assert a.x != c.x  # exact gradients take other steps: the field is not ignored
    problem, preset = fold_model_options(fuel_problem, ip, fixed={"gradient"})
    assert problem.model.gradient == "exact" and preset.gradient is None
    with pytest.raises(ValueError, match="solve it on a Problem"):
        solve_preset(ConstrainedRosenbrock(), ip)

    study = load_study("paper-fuel")
    tasks = [t for t in expand(study, starts=1)["exp1"]]
    by = {t["configuration"]: t for t in tasks}
    assert by["paper-ip"]["problem"].model.gradient == "fd"
    assert by["paper-ip"]["preset"].gradient is None
    assert by["realtime"]["problem"].model.gradient == "exact"
    doc = identity(by["paper-ip"]).config
    assert doc["problem"]["model"]["gradient"] == "fd" and "gradient" not in doc["presets"]["paper-ip"]
    screen = tmp_path / "screen.toml"
    screen.write_text(f'''[study]
name = "screen"
problem = "{DEFAULT_PROBLEM_FILE}"
presets = "{DEFAULT_PRESET_FILE}"
starts = 1
lhs_seed = 1
[[experiments]]
name = "exp1"
configurations = ["paper-ip"]
[screen]
base = {{ objective = "fuel" }}
[screen.factors]
gradient = ["exact"]
''')
    modes = sorted(t["problem"].model.gradient for t in expand(load_study(screen))["exp1"])
    assert modes == ["exact", "fd"]


@pytest.mark.parametrize("success, status, verdict", [
    (True, "solved", "solved"),
    (True, "evaluation_limit", "feasible, evaluation budget exhausted"),
    (True, "iteration_limit", "feasible, solver's own iteration limit reached"),
    (True, "feasible_not_optimal", "feasible, solver did not report convergence"),
    (False, "infeasible", "FAILED (design violates a constraint (a margin below -zeta_C))"),
    (False, "iteration_limit", "FAILED (infeasible design; solver's own iteration limit "
                               "reached)"),
    (False, "unsupported", "FAILED (the backend cannot serve this program (reason in the "
                           "message))"),
])
def test_the_verdict_says_what_ended_the_solve(success, status, verdict):
    r = SolveResult(backend="b", preset=None, settings={}, x0=[0.0] * 7, x=[0.0] * 7,
                    success=success, objective=1.0, max_violation=0.0, constraints={},
                    t_calc=0.1, nfval=1, ngrad=0, iterations=None, native_status="n",
                    status=status)
    assert r.verdict == verdict
    assert r.summary().splitlines()[0].startswith(f"b: {verdict} (status {status};")


def test_every_status_has_one_message():
    from idto_study.runners.backends.result import STATUS_MESSAGES, STATUSES, Status
    assert set(STATUS_MESSAGES) == set(Status) and len(STATUSES) == len(set(STATUSES))
    assert Status.for_budget("time") == "time_limit"
    assert Status.for_budget("evaluations") == "evaluation_limit"
