"""The scenario suite's generator and its committed data.

Oracles: the distribution's stated ranges (formulations/scenario_suite.py, docs), the
generator itself re-run from the committed seed (the file must be what the seed gives),
a straight-line geometry computed here for the route features, and the certificate
re-run from scratch (every polisher once, the dense judge on 2000 points) on a sample of
the committed best-known designs.
"""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from idto_study.data_files import packaged
from idto_study.formulations.conditioning import objective_rounding_bound
from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import Scenario, Sphere
from idto_study.formulations.quality import load_optima
from idto_study.formulations.scenario_suite import (
    CLIMB_DEG,
    DISTANCE,
    PAPER_START,
    RADIUS,
    draw,
    features,
    twin_sphere,
)
from idto_study.problem_file import DEFAULT_PROBLEM_FILE, load_problem
from idto_study.suite_build import SUITE_SEED, SUITE_SIZE, suite_problem

PF = load_problem(DEFAULT_PROBLEM_FILE)
MARGIN = PF.limits.sphere_margin
FILE = packaged("suite-scenarios.toml")
DATA = tomllib.loads(FILE.read_text())


def test_a_draw_is_a_pure_function_of_seed_and_index():
    assert draw(7, 3, MARGIN) == draw(7, 3, MARGIN)
    assert draw(7, 3, MARGIN) != draw(7, 4, MARGIN)
    assert draw(7, 3, MARGIN) != draw(8, 3, MARGIN)


def test_draws_keep_the_stated_ranges_and_clearances():
    kinds = set()
    for i in range(300):
        s = draw(11, i, MARGIN)
        start, end = np.array(s.start), np.array(s.end)
        assert s.start == PAPER_START
        d = np.linalg.norm(end - start)
        assert DISTANCE[0] - 1e-2 <= d <= DISTANCE[1] + 1e-2
        climb = math.degrees(math.asin((start[2] - end[2]) / d))
        assert CLIMB_DEG[0] - 0.01 <= climb <= CLIMB_DEG[1] + 0.01
        assert 0 <= len(s.spheres) <= 4
        for sph in s.spheres:
            assert RADIUS[0] - 1e-3 <= sph.radius <= RADIUS[1] + 1e-3
            for p in (start, end):  # the problem file's validation would refuse otherwise
                assert np.linalg.norm(p - np.array(sph.centre)) > sph.radius + MARGIN
        kinds.add(len(s.spheres))
    assert kinds == {0, 1, 2, 3, 4}


def test_the_paper_scenarios_have_the_features_computed_here():
    f = features(PF.scenarios["exp3"], PF.boundary, MARGIN)
    assert f.spheres == 3 and f.blocked  # the route's own spheres sit on the diagonal
    assert f.turn_deg < 0.01  # Table 1's heading and climb point along the route
    assert f.distance == pytest.approx(math.dist(PF.scenarios["exp3"].start,
                                                 PF.scenarios["exp3"].end), abs=1e-5)
    clear = Scenario("x", (0.0, 0.0, 0.0), (100.0, 0.0, 0.0), (Sphere((50.0, 20.0, 0.0), 5.0),))
    g = features(clear, PF.boundary, MARGIN)
    assert not g.blocked and g.turn_deg == pytest.approx(
        math.degrees(math.acos(math.cos(math.radians(PF.boundary.gamma_deg))
                               * math.cos(math.radians(PF.boundary.psi_deg)))), abs=1e-4)


def test_a_twin_adds_one_sphere_centred_on_the_path():
    s = draw(5, 1, MARGIN)
    path = np.linspace(s.start, s.end, 101)
    t = twin_sphere(s, path, 5, 1)
    assert t.name == f"{s.name}r" and t.spheres[:-1] == s.spheres
    centre = np.array(t.spheres[-1].centre)
    assert np.min(np.linalg.norm(path - centre, axis=1)) < 1e-3


def test_the_committed_file_is_what_its_seed_draws():
    head = DATA["suite"]
    assert head["seed"] == SUITE_SEED
    scen = DATA["scenarios"]
    base = [n for n in scen if not n.endswith("r") and not n.startswith("exp")]
    assert len(base) == SUITE_SIZE
    rejected = {r["index"] for r in head["rejected"]}
    accepted = {int(n[1:]) for n in base}
    assert accepted | rejected == set(range(head["draws"])) and not accepted & rejected
    for n in base:
        s = draw(SUITE_SEED, int(n[1:]), MARGIN)
        raw = scen[n]
        assert tuple(raw["start"]) == s.start and tuple(raw["end"]) == s.end
        assert [(tuple(o["centre"]), o["radius"]) for o in raw["spheres"]] == \
            [(sp.centre, sp.radius) for sp in s.spheres]
        assert f"{n}r" in scen


def _suite_problems():
    from idto_study.study_file import load_study
    st = load_study("suite")
    return st, [st.problem(e.scenario) for e in st.experiments]


def test_every_suite_scenario_has_a_certified_best_known():
    from idto_study.optima_file import study_optima
    st, problems = _suite_problems()
    ref = study_optima(st)
    for p in problems:
        o = ref.get(p)
        assert o is not None, p.scenario.name
        assert o.certified and o.certification["feasible"], p.scenario.name
        assert o.certification["dense_samples"] == 2000


@pytest.mark.parametrize("k", range(3))
def test_a_sample_of_the_best_known_recertifies(k):
    """Three committed suite optima (drawn with a fixed seed) certified again from
    scratch: feasible under the judge and on 2000 points, no polisher finding better."""
    from idto_study.runners.studies.optimum_search import certify
    ref = load_optima(packaged("suite-optima.json"))
    entries = sorted(ref.entries.values(), key=lambda o: o.scenario)
    o = entries[np.random.default_rng(42).permutation(len(entries))[k]]
    scen = {**PF.scenarios, **_scenarios_of_file()}[o.scenario]
    problem = suite_problem(PF, scen)
    c = certify(problem, np.asarray(o.design))
    bound = objective_rounding_bound(TrajectoryModel(problem), np.asarray(o.design))
    assert c["certified"], (o.scenario, c)
    assert abs(c["objective"] - o.objective) <= bound


def _scenarios_of_file():
    from idto_study.validation import validate_scenarios
    return validate_scenarios(DATA["scenarios"], MARGIN, FILE)
