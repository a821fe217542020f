"""The peers at their best (issue 43): padded CasADi rows, the CasADi B-spline, the refined
jerk collocation, converted (warm and replan) starts and the study file's new keys.

Oracles: the compiled kernel's padding rule and model (through the Drake B-spline peer,
whose constraints :mod:`tests.test_peer_bspline` holds to the kernel), numpy polynomials
for the collocation's interpolant, and the dense judge for the refinement.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

casadi = pytest.importorskip("casadi", reason="the CasADi peers need the 'peers' extra")

from idto_study.formulations.model import pad_between_nodes  # noqa: E402
from idto_study.formulations.peers.bspline import build  # noqa: E402
from idto_study.formulations.peers.casadi_bspline import casadi_bspline  # noqa: E402
from idto_study.formulations.peers.casadi_mesh import JerkCollocation, refine  # noqa: E402
from idto_study.formulations.peers.casadi_peers import pad  # noqa: E402
from idto_study.formulations.problem import ConfigError  # noqa: E402
from idto_study.peers_file import load_peers_study  # noqa: E402
from idto_study.problem_file import load_problem  # noqa: E402
from idto_study.runners.engine.store import ResultStore  # noqa: E402
from idto_study.runners.studies.peers import SourcesMissing, peer_tasks, replan_sources, run_peers  # noqa: E402
from tests.test_peers import HEAD, _write  # noqa: E402


@functools.cache
def _problem(exp: str = "exp3", padding: str = "none"):
    from idto_study.data_files import packaged
    return load_problem(packaged("problem.toml")).problem(exp).with_model(objective="fuel", padding=padding)


def test_casadi_padding_is_the_kernels_rule():
    rng = np.random.default_rng(4)
    c = rng.normal(size=(40, 3))
    want = pad_between_nodes(c[None], None)[0][0]
    x = casadi.SX.sym("c", 40, 3)
    f = casadi.Function("f", [x], [casadi.horzcat(*pad(casadi, [x[:, j] for j in range(3)]))])
    np.testing.assert_allclose(np.asarray(f(c)), want, rtol=0, atol=1e-12)


def test_casadi_bspline_is_the_drake_bspline_program():
    """Same variables, samples, padded per-sample constraints and trapezoid fuel."""
    prob = _problem(padding="spacing")
    cas = casadi_bspline(prob, 10)
    drake = build(prob, 10, aggregation="nodes")
    z = drake.initial_guess(3)
    fuel, g = (np.asarray(v, float).ravel() for v in cas.model(z))
    np.testing.assert_allclose(fuel[0], drake.objective(z), rtol=1e-10)
    np.testing.assert_allclose(g, drake.constraints(z), rtol=1e-9, atol=1e-7)


def test_a_bspline_start_fitted_to_a_spline_path_is_that_spline():
    peer = build(_problem(), 16, aggregation="max")
    z = peer.initial_guess(2)
    path = peer.path(z, 400)
    np.testing.assert_allclose(peer.from_path(path.t_f, path.r, path.v, path.a), z, atol=1e-7)


def test_jerk_collocation_is_exact_on_a_cubic_path():
    """A cubic r(t) has constant jerk: Hermite-Simpson and the interpolant are exact."""
    prob = _problem()
    prog = JerkCollocation(prob, 7)
    t_f = 12.0
    coef = np.array([[1.0, 1.0, -1.0], [15.0, 14.0, -13.0], [0.3, -0.2, 0.1], [0.01, 0.02, -0.03]])
    poly = [np.polynomial.Polynomial(coef[:, i]) for i in range(3)]

    def at(t):
        return [np.stack([p.deriv(k)(t) if k else p(t) for p in poly], 1) for k in range(4)]

    s = np.linspace(0.0, t_f, 13)
    r, v, a, j = at(s)
    z = prog.pack(t_f, np.concatenate([r, v, a, j], axis=1))
    _, g = (np.asarray(q, float).ravel() for q in prog.model(z))
    np.testing.assert_allclose(g[:9 * 6], 0.0, atol=1e-9)  # the defects
    t = np.linspace(0.0, t_f, 101)
    got = prog.states(z, t)
    np.testing.assert_allclose(got, np.concatenate(at(t), axis=1), atol=1e-9)


def test_refinement_doubles_the_intervals_until_the_judge_holds_or_the_cap():
    prob = _problem("exp1")
    solving = prob.with_model(padding="spacing")
    build_at = functools.cache(lambda k: JerkCollocation(solving, k))
    done = refine(build_at, prob, lambda p: p.initial_guess(1), 10, 37, 30.0)
    knots = [s["knots"] for s in done.steps]
    assert knots == [10, 19, 37][:len(knots)]
    assert done.dense["feasible"] or knots[-1] == 37  # held, or stopped at the cap
    assert done.out["t_calc"] == pytest.approx(sum(s["t_calc"] for s in done.steps))


ROWS_WARM = """
[[rows]]
formulation = "casadi-bspline"
sizes = [10]
solvers = ["ipopt-exact"]
padding = "spacing"
start_kinds = ["cold", "warm"]
"""


def test_a_warm_start_counts_the_plan_and_its_conversion(tmp_path):
    rows = ROWS_WARM.replace('["cold", "warm"]', '["warm"]')
    study = load_peers_study(_write(tmp_path, rows, HEAD.replace("starts = 2", "starts = 1")))
    store = ResultStore(tmp_path / "runs.sqlite")
    run_peers(study, store, executor="inline", progress=False)
    (warm,) = store.records()
    assert warm["row"] == "casadi-bspline-10/ipopt-exact+pad@warm"
    assert warm["warm_t_calc"] > 0 and warm["convert_time"] > 0
    assert warm["t_calc"] >= warm["warm_t_calc"] + warm["convert_time"]
    assert warm["success"]  # from the real-time plan, the spline converges and holds on 2000 points


def test_tasks_interleave_rows_start_by_start(tmp_path):
    study = load_peers_study(_write(tmp_path, ROWS_WARM))
    starts = [t["start_index"] for t in peer_tasks(study)]
    assert starts == sorted(starts) and len(set(starts)) > 1


@pytest.mark.parametrize("rows, field", [
    (ROWS_WARM.replace('["cold", "warm"]', '["hot"]'), "start_kinds"),
    ('[[rows]]\nformulation = "collocation"\nsizes = [8]\nsolvers = ["ipopt"]\nstart_kinds = ["warm"]\n',
     "start_kinds"),
    ('[[rows]]\nformulation = "casadi-collocation"\nvariant = "fine"\nsizes = [8]\n'
     'solvers = ["ipopt-exact"]\n', "variant"),
])
def test_bad_new_row_keys_are_refused_naming_the_field(tmp_path, rows, field):
    with pytest.raises(ConfigError, match=rf"rows\[0\]\.{field}: .* -- fix: "):
        load_peers_study(_write(tmp_path, rows))


REPLAN = """
[replan]
name = "exp4"
scenario = "exp3"
study = "paper-fuel"
experiment = "exp2"
configuration = "paper-hybrid"
"""


def test_a_replan_without_its_source_runs_is_one_line(tmp_path):
    study = load_peers_study(_write(tmp_path, ROWS_WARM + REPLAN))
    with pytest.raises(SourcesMissing, match=r"replan: .*paper-fuel.*-- fix: run 'idto-study run paper-fuel"):
        replan_sources(study, tmp_path)
    assert all(t["experiment"] != "exp4" for t in peer_tasks(study))


def test_a_replan_scenario_must_be_known(tmp_path):
    with pytest.raises(ConfigError, match=r"replan\.scenario: 'exp9'"):
        load_peers_study(_write(tmp_path, ROWS_WARM + REPLAN.replace('"exp3"', '"exp9"')))
