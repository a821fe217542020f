"""The realtime planner's basin replanning path (runners/backends/replan_path.py): as good
as polishing the start, every evaluation counted, and the default path unchanged."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from idto_study.runners.backends.realtime import RealTime
from idto_study.runners.backends.replan_path import CANDIDATES, candidates, direct_time, is_replan
from idto_study.runners.backends.solve import program_for, solve_preset
from idto_study.runners.studies.identity import recorded_settings
from idto_study.study_file import load_study

#: Successful Exp 2 paper-hybrid designs of results/reference/paper-fuel (Exp 4 starts):
#: 0 replans well today; 6 crashes into the new sphere; 18 and 81 end 12-14 % above F*
#: with replan = "de" (docs/results.md, "Replans that stay in the basin").
STARTS = {
    0: [-6.499272250893112, -1.3878997351796345, -2.428598876819215, 3.6012690995885617,
        -3.422551541434867, 2.6857296395142902, 14.879421838177592],
    6: [-4.149265639770094, 1.75909909459011, -6.814724028604235, -0.70658025475316,
        -4.390151207248607, 7.074281595568064, 12.584654412643681],
    18: [-4.504865085531014, -3.466650929840197, 3.4186116440349714, 2.4009358032820796,
         0.5075428236881312, -3.2021861753394845, 41.27458961944096],
    81: [-3.5548227310984695, -6.208403008034117, 5.285713717346459, 0.41168218285673785,
         2.10321169500035, -5.056955823850672, 22.567568219794545],
}
SEED = 11


@pytest.fixture(scope="module")
def setup():
    study = load_study("paper-fuel")
    rt = study.presets["realtime"]  # the preset replans by the basin path
    without = {k: v for k, v in rt.settings.items() if k != "replan"}
    pre = dataclasses.replace(rt, settings=without)  # the setting's default: the DE path
    basin = dataclasses.replace(rt, settings={**without, "replan": "basin"})
    return study.problem("exp3"), pre, basin


@pytest.mark.parametrize("i", sorted(STARTS))
def test_basin_is_feasible_and_no_worse_than_polishing_the_start(setup, i):
    prob, pre, basin = setup
    x0 = np.array(STARTS[i])
    de, b = (solve_preset(prob, p, x0=x0, seed=SEED) for p in (pre, basin))
    assert b.success and de.success
    assert [s.name for s in b.stages] == [f"mid-slsqp/{c}" for c in CANDIDATES] + ["slsqp"]
    if "coarse-de" not in [s.name for s in de.stages]:  # de polished the start itself
        assert b.objective <= de.objective * (1 + 1e-9)
    if i in (18, 81):  # the misses: the basin path leaves the 18.2-18.5 g basin
        assert b.objective < 0.95 * de.objective


@pytest.mark.parametrize("i", [6, 18])
def test_every_evaluation_is_counted(setup, i):
    prob, _, basin = setup
    r = solve_preset(prob, basin, x0=np.array(STARTS[i]), seed=SEED)
    # the start's judgement, the stages, and one middle-model judgement per candidate
    assert r.nfval == 1 + sum(s.nfval for s in r.stages) + len(CANDIDATES)
    # about one middle stage a candidate and one polish, never a DE's thousands
    assert r.nfval < 4 * 30 + 60 + 10


def test_default_is_the_de_path_unchanged(setup):
    prob, pre, _ = setup
    explicit = dataclasses.replace(pre, settings={**pre.settings, "replan": "de"})
    for x0 in (STARTS[6], STARTS[18]):
        a, b = (solve_preset(prob, p, x0=np.array(x0), seed=SEED) for p in (pre, explicit))
        np.testing.assert_array_equal(a.x, b.x)
        assert a.nfval == b.nfval and [s.name for s in a.stages] == [s.name for s in b.stages]
    cfg = RealTime().settings(pre.settings)
    assert cfg["replan"] == "de" and "replan" not in recorded_settings(RealTime(), cfg)


def test_a_random_start_is_not_a_replan_and_takes_the_de(setup):
    prob, pre, basin = setup
    x0 = np.array([9.0, -9.0, 9.0, -9.0, 9.0, -9.0, 2.0])  # far outside the load limits
    pp = program_for(prob.with_model(padding="spacing"))
    assert not is_replan(pp, x0)
    a, b = (solve_preset(prob, p, x0=x0, seed=SEED) for p in (pre, basin))
    np.testing.assert_array_equal(a.x, b.x)
    assert b.stages[0].name == "coarse-de"


def test_candidates_reset_only_the_time(setup):
    prob, _, _ = setup
    pp = program_for(prob)
    x0 = np.array(STARTS[18])
    (n0, c0), (n1, c1) = candidates(pp, x0)
    assert (n0, n1) == CANDIDATES
    np.testing.assert_array_equal(c0, x0)
    np.testing.assert_array_equal(c1[:6], x0[:6])
    assert c1[6] == pytest.approx(np.sqrt(3) * 199 / 27.6026)  # (1,1,-1) to (200,200,-200)
    assert direct_time(pp) == c1[6]
