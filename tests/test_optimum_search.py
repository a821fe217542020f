"""The reference-optimum search runs its multistart on the engine: the same candidates as
the solves made directly, stored, resumed and shared like any study's tasks."""
from __future__ import annotations

import numpy as np

from idto_study.formulations.model import TrajectoryModel
from idto_study.problem_file import load_problem
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies import optimum_search as search


def _problem():
    return load_problem().problem("exp3").with_model(objective="fuel", n_nodes=50)


def test_the_multistart_tasks_give_the_direct_solves_candidates(tmp_path):
    prob = _problem()
    tasks = search.search_tasks(prob, starts=2, de_seeds=1)
    assert [t["label"] for t in tasks] == ["scipy-slsqp"] * 2 + ["ipopt-adaptive"] * 2 \
        + ["ipopt-monotone"] * 2 + ["de"]
    with ResultStore(tmp_path / "search.sqlite") as store:
        records = search.run_search(tasks, store, workers=2, executor="process")
        assert len(store) == len(tasks)
    # the oracle: each solve made directly in this process, as the search did before
    for t in tasks:
        direct = search.shifted_solve(prob, t["backend"], t["settings"], np.asarray(t["x0"]),
                               seed=t["seed"], max_evaluations=t["budget"])
        r = records[search.search_key(t)]
        assert r["success"] == (direct is not None)
        if direct is not None:  # the same solve on the same CPU: the same design
            np.testing.assert_array_equal(np.asarray(r["x"]), direct.x)
            assert r["objective"] == direct.objective


def test_a_search_resumes_from_its_store(tmp_path):
    prob = _problem()
    path = tmp_path / "search.sqlite"
    with ResultStore(path) as store:
        first = search.find_optimum(prob, starts=2, de_seeds=1, polish_top=1, max_rounds=1,
                                    store=store)
        n = len(store)
    with ResultStore(path) as store:
        tasks = search.search_tasks(prob, starts=2, de_seeds=1)
        before = {k: store.get(k) for k in store.keys()}
        again = search.find_optimum(prob, starts=2, de_seeds=1, polish_top=1, max_rounds=1,
                                    store=store)
        assert len(store) == n == len(tasks)  # nothing solved twice
        assert {k: store.get(k) for k in store.keys()} == before
    assert again.design == first.design and again.objective == first.objective
    model = TrajectoryModel(prob)  # the judge: the optimum found is feasible
    x = np.asarray(first.design)
    assert model.feasible(x, model.evaluate(x).c_max)[0]


def test_a_killed_search_solve_is_a_stored_record_not_a_crash():
    """The engine stores what a task kind's ``timed_out`` / ``lost`` return as any task's
    output (key, task, record): a search solve killed by its limit is no candidate."""
    from idto_study.problem_file import load_problem
    from idto_study.runners.studies.optimum_search import SEARCH, search_key, search_tasks

    task = search_tasks(load_problem().problem(1).with_model(objective="fuel"), 1, 0)[0]
    for out in (SEARCH.timed_out(task, None, 301.0), SEARCH.lost(task, "worker died")):
        assert out["key"] == search_key(task) and out["task"] is task
        assert out["record"]["success"] is False
