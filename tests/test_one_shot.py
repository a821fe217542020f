"""The backend's ``prepare`` hook: called before the clock by ``plan`` and each batch run,
once per process for a problem and its settings, and never changing a design.

Whether a one-shot plan's t_calc then matches a warm solve's is measured, not asserted
(benchmarks/one_shot.py: CI asserts no wall-clock figure).
"""
from __future__ import annotations

import numpy as np
import pytest

from idto_study import api
from idto_study.formulations.model import model_for
from idto_study.runners.backends import base
from idto_study.runners.backends.base import Backend, get_backend, prepare_preset
from idto_study.runners.backends.preset import fold_model_options
from idto_study.runners.backends.realtime import RealTime
from idto_study.runners.backends.solve import solve_preset
from idto_study.runners.studies.runs import run_task
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study


@pytest.fixture
def spy(monkeypatch):
    """Every call of RealTime.prepare, as (problem, settings); the process memo emptied."""
    calls: list[tuple] = []
    orig = RealTime.prepare

    def record(self, problem, settings):
        calls.append((problem, settings))
        orig(self, problem, settings)

    monkeypatch.setattr(RealTime, "prepare", record)
    monkeypatch.setattr(base, "_PREPARED", set())
    return calls


def _fuel3():
    return api.problem("3", None, "fuel"), api.plan_preset(None, "realtime", {})


def test_plan_prepares_the_solved_problem_once(spy):
    prob, preset = _fuel3()
    res, _, _ = api.plan(prob, preset, seed=2)
    folded, fpre = fold_model_options(prob, preset)
    assert len(spy) == 1
    problem, settings = spy[0]
    assert problem == folded and problem.model.padding == "spacing"  # the preset's padding
    assert settings == get_backend("realtime").settings(fpre.settings)
    api.plan(prob, preset, seed=3)
    assert len(spy) == 1  # the same problem and settings: prepared already
    api.plan(prob, preset.with_settings(generations=5), seed=3)
    assert len(spy) == 2 and spy[1][1]["generations"] == 5
    assert res.success


def test_a_batch_run_prepares_before_its_solve(spy):
    study = load_study("paper-fuel")
    x0 = study.lhs_starts()[0]
    task = dict(study=study.name, problem=study.problem("exp3"),
                preset=study.preset("realtime"), experiment="exp3", scenario="exp3",
                configuration="realtime", ablation={}, ablation_label="", start_index=0,
                x0=[float(v) for v in x0], seed=solver_seed(study.lhs_seed, "exp3", 0),
                workers=1, group_from_start=False)
    rec = run_task(task)["record"]
    assert len(spy) == 1 and rec["status"] != "crashed"
    assert spy[0][0] == fold_model_options(task["problem"], task["preset"])[0]


def test_a_solve_after_prepare_returns_the_same_design(monkeypatch):
    """Seeded, from a cold model cache each time: without prepare, then after it (and its
    rehearsal run), the same design, objective and counts, bit for bit."""
    monkeypatch.setattr(base, "_PREPARED", set())
    prob, preset = _fuel3()
    x0 = np.random.default_rng(5).uniform(prob.bounds.lower, prob.bounds.upper)
    out = []
    for prepared in (False, True):
        model_for.cache_clear()
        if prepared:
            prepare_preset(prob, preset)
        r = solve_preset(prob, preset, x0=x0, seed=11)
        out.append((r.x, r.objective, r.nfval, [(s.name, s.nfval) for s in r.stages]))
    assert out[0] == out[1]
    assert out[0][3][0][0] == "coarse-de"  # the start was infeasible: every stage ran


def test_the_default_prepare_does_nothing_and_bad_settings_are_left_to_the_solve(monkeypatch):
    monkeypatch.setattr(base, "_PREPARED", set())
    prob, _ = _fuel3()
    assert Backend.prepare(get_backend("ipopt"), prob, {}) is None
    bad = api.plan_preset(None, "realtime", {}).with_settings(population=1)
    prepare_preset(prob, bad)  # refused by the solve, not here
    assert base._PREPARED == set()
