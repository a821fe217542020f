"""Feasibility that holds between the nodes: the ``padding = "spacing"`` model option.

Oracles: a parabola's true maximum (closed form), central differences for the padded
gradients, and the dense audit at 2000 points (every sample of the path, the judge the
issue asks for) for what a padded solve returns.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from idto_study.formulations.audit import audit
from idto_study.formulations.model import TrajectoryModel, pad_between_nodes
from idto_study.mission_file import load_mission_study
from idto_study.preset_file import DEFAULT_PRESET_FILE, load_presets
from idto_study.runners.backends.preset import fold_model_options
from idto_study.runners.backends.solve import solve_preset
from tests.conftest import problem

#: A fuel design of Exp 3 feasible at its 400 nodes that cuts into sphere 1 between them
#: (the reference optimum of before padding: 7.5 mm inside on 2000 points).
NODE_OPTIMUM = [-2.88108434079929, 0.11766035761326372, -2.8810844480668596, 0.11766041032465524,
                0.45643741517893616, -3.1906017438389513, 14.644663856382186]


def test_the_padded_max_is_numpys_max_and_argmax_of_the_padded_table():
    """Oracle: the rule written out in numpy (c_n - min(0, d_m) / 8, m = n clipped to
    1..N-2), then numpy's max and its argmax (the first NaN wins); the kernel's fused
    reduction must give the same figures bit for bit, NaNs and ties included."""
    from idto_study.formulations import kernel
    rng = np.random.default_rng(5)
    b, n, j, w = 6, 40, 5, 7
    c = rng.normal(size=(b, n, j))
    c[0, 17, 2] = np.nan
    c[1, :, 3] = 0.5  # a tie everywhere: the first node
    dc = rng.normal(size=(b, n, j, w))
    m = np.clip(np.arange(n), 1, n - 2)
    d = c[:, m + 1] - 2.0 * c[:, m] + c[:, m - 1]
    dd = dc[:, m + 1] - 2.0 * dc[:, m] + dc[:, m - 1]
    pc = np.where(d < 0.0, c - d / 8.0, c)
    pdc = np.where((d < 0.0)[..., None], dc - dd / 8.0, dc)
    first = pc.argmax(axis=1)
    want = np.take_along_axis(pdc, first[:, None, :, None], axis=1)[:, 0]
    c_max, dc_max = np.empty((b, j)), np.empty((b, j, w))
    kernel.padded_max(c, dc, True, c_max, dc_max)
    np.testing.assert_array_equal(c_max, pc.max(axis=1))
    np.testing.assert_array_equal(dc_max, want)
    assert np.isnan(c_max[0, 2]) and first[1, 3] == 0


@pytest.mark.parametrize("peak", [0.13, 0.46, 0.77])
def test_padding_bounds_a_parabola_between_its_nodes(peak):
    """c(t) = 1 - K (t - peak)^2 on nodes 0, h, ..: the padded node maximum is at least
    the true maximum 1 (which lies between nodes), and no more than |c''| h^2 / 8 =
    2 K h^2 / 8 above it."""
    h, k = 0.1, 3.0
    t = np.arange(0.0, 1.0 + 1e-12, h)
    c = (1.0 - k * (t - peak) ** 2)[None, :, None]
    padded, _ = pad_between_nodes(c, None)
    assert c.max() < 1.0 - 1e-6  # the peak is between nodes: the nodes miss it
    assert 1.0 <= padded.max() <= 1.0 + 2 * k * h * h / 8 + 1e-12


@pytest.mark.parametrize("aggregation", ["max", "ks", "nodes"])
def test_padded_gradients_match_central_differences(aggregation):
    m = TrajectoryModel(problem(3, objective="fuel", padding="spacing", aggregation=aggregation))
    x = np.array(NODE_OPTIMUM) + 0.01
    ev = m.evaluate(x, grad=True)
    h = 1e-6
    fd = np.stack([(m.evaluate(x + h * e).constraints[0] - m.evaluate(x - h * e).constraints[0])
                   / (2 * h) for e in np.eye(7)], axis=-1)
    scale = np.abs(fd).max()
    assert np.abs(fd - ev.d_constraints[0]).max() <= 1e-6 * scale


def test_padding_changes_only_the_constraints():
    x = np.array(NODE_OPTIMUM)
    plain = TrajectoryModel(problem(3, objective="fuel")).evaluate(x)
    padded = TrajectoryModel(problem(3, objective="fuel", padding="spacing")).evaluate(x)
    assert padded.objective[0] == plain.objective[0]
    assert np.all(padded.c_max >= plain.c_max)
    # the node judge passes this design; the padded one sees the cut into sphere 1
    assert plain.c_max.max() <= 1e-3 < padded.c_max[0, 10]


def test_a_padded_solve_is_feasible_between_the_nodes():
    """converged-ip (padded) from the node optimum: dense-feasible at 1e-3 on 2000 points,
    where its start was not, for a fuel cost below 0.01 %."""
    exp3 = problem(3, objective="fuel")
    before = audit(exp3, NODE_OPTIMUM, 2000)
    assert not before["feasible"] and before["least_margin"]["sphere_1"] < -5e-3
    res = solve_preset(exp3, load_presets()["converged-ip"], x0=NODE_OPTIMUM)
    after = audit(exp3, res.x, 2000)
    assert res.success and after["feasible"]
    assert 0.0 <= res.objective / before["objective"] - 1.0 < 1e-4


def test_the_planners_are_padded_and_the_paper_presets_are_not():
    presets = load_presets()
    assert {n for n, p in presets.items() if p.padding == "spacing"} == {
        "converged-ip", "converged-hybrid", "realtime", "realtime-slsqp"}
    exp3 = problem(3, objective="fuel")
    folded, preset = fold_model_options(exp3, presets["realtime"])
    assert folded.model.padding == "spacing" and preset.padding is None
    # an ablation point that sets padding itself keeps its own
    kept, _ = fold_model_options(exp3, presets["realtime"], fixed={"padding"})
    assert kept.model.padding == "none"
    # the mission study flies the packaged (padded) planners
    mission = load_mission_study(DEFAULT_PRESET_FILE.with_name("mission.toml")).presets
    assert all(mission[n].padding == "spacing" for n in ("realtime", "converged-ip"))


def test_every_packaged_reference_holds_between_the_nodes():
    """The reference optima are feasible at 1e-3 on 2000 points of their paths."""
    from idto_study.formulations.quality import load_optima
    from idto_study.optima_file import DEFAULT_OPTIMA_FILE

    ref = load_optima(DEFAULT_OPTIMA_FILE)
    checked = 0
    for exp in (1, 2, 3):
        for objective in ("fuel", "paper"):
            prob = problem(exp, objective=objective)
            opt = ref.get(prob)
            assert opt is not None, (exp, objective)
            dense = audit(prob, opt.design, 2000)
            assert dense["feasible"], (exp, objective, dense["max_violation"])
            checked += 1
    assert checked == 6


def test_a_preset_padding_is_a_preset_field(tmp_path):
    from idto_study.preset_file import load_presets as read

    f = tmp_path / "p.toml"
    f.write_text('[presets.x]\nbackend = "ipopt"\npadding = "sideways"\n')
    with pytest.raises(Exception, match="padding"):
        read(f)
    f.write_text('[presets.x]\nbackend = "ipopt"\npadding = "spacing"\n')
    assert dataclasses.asdict(read(f)["x"])["padding"] == "spacing"
