"""The CasADi peers (formulations.peers.casadi_peers): the same model as the kernel, and
solutions the project's dense judge accepts.

Needs CasADi (the ``peers`` extra); skipped without it.
"""
from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import qmc

pytest.importorskip("casadi", reason='CasADi peers need the peers extra: pip install -e ".[peers]"')

from idto_study.formulations.audit import audit, judge_path  # noqa: E402
from idto_study.formulations.model import TrajectoryModel  # noqa: E402
from idto_study.formulations.peers.casadi_peers import casadi_collocation, casadi_idto  # noqa: E402
from idto_study.problem_file import load_problem  # noqa: E402

OPTIMA = Path(__file__).resolve().parents[1] / "study" / "data" / "optima.json"


@cache
def exp3_fuel():
    return load_problem().problem(3).with_model(objective="fuel")


@cache
def optimum() -> float:
    entries = json.loads(OPTIMA.read_text())["optima"]
    best = [e for e in entries if e["scenario"] == "exp3" and e["objective_name"] == "fuel"]
    return float(best[0]["objective"])


@cache
def program(aggregation: str):
    return casadi_idto(exp3_fuel(), aggregation)


def designs(seed: int, n: int) -> np.ndarray:
    pr = exp3_fuel()
    lo, hi = np.array(pr.bounds.lower), np.array(pr.bounds.upper)
    lo[6] = 5.0  # keep away from t_f -> 1 s, where the numbers become huge
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 7))


def close(got: np.ndarray, want: np.ndarray, rtol: float = 1e-9) -> None:
    """Equal to ``rtol`` relative to each column's magnitude (entries may pass zero)."""
    got, want = np.atleast_2d(got), np.atleast_2d(want)
    scale = np.maximum(np.abs(want).max(axis=0), 1e-12)
    assert np.all(np.abs(got - want) <= rtol * scale), np.max(np.abs(got - want) / scale)


@pytest.mark.parametrize("aggregation", ["ks", "nodes"])
def test_casadi_model_is_the_kernel(aggregation):
    """At random designs CasADi's per-node constraints, objective and program rows equal
    the compiled model's (TrajectoryModel.evaluate / trajectory) to 1e-9."""
    pr = exp3_fuel()
    prog = program(aggregation)
    model = TrajectoryModel(pr)
    agg = TrajectoryModel(pr.with_model(aggregation=aggregation))
    rows = agg.two_sided_rows()
    for x in designs(7, 5):
        c, f, g = prog.evaluate(x)
        ev = model.evaluate(x)
        close(c, model.trajectory(x).node_constraints)
        assert f == pytest.approx(float(ev.objective[0]), rel=1e-9)
        want = agg.evaluate(x).constraints[0]
        close(g, want if rows is None else want[rows[0]])


def test_ks_solve_reaches_the_optimum():
    """One start on Exp 3 fuel: Ipopt converges and the dense judge (2000 samples) finds
    the design feasible and its fuel within 1 % of the best known optimum."""
    pr = exp3_fuel()
    lo, hi = np.array(pr.bounds.lower), np.array(pr.bounds.upper)
    x0 = qmc.scale(qmc.LatinHypercube(d=7, seed=1).random(10), lo, hi)[7]  # about 35 iterations
    out = program("ks").solve(x0, max_time=30.0)
    assert out["converged"], out["status"]
    assert set(out["timings"]) >= {"nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l"}
    assert out["iterations"] > 0 and out["n_fval"] > 0 and out["t_calc"] > 0
    judged = audit(pr, out["design"], 2000)
    assert judged["feasible"]
    assert judged["objective"] == pytest.approx(optimum(), rel=0.01)


def test_collocation_20_knots_is_judged_near_the_optimum():
    """Hermite-Simpson with 20 knots from the straight line: converges; its Hermite
    interpolant starts and ends at the boundary states; the dense judge puts its fuel
    within a few % of the IDTO optimum; and at its own collocation points (knots and
    midpoints, equally spaced, acceleration = the collocated control) the project's judge
    finds the constraints the solver enforced satisfied. Between those points the
    interpolant may violate them (the thrust chatters between its limits: see the module)."""
    pr = exp3_fuel()
    prog = casadi_collocation(pr, 20)
    out = prog.solve(0, max_time=30.0)
    assert out["converged"], out["status"]
    path = out["path"](2000)
    assert np.allclose(path.r[[0, -1]], [prog.p0, prog.pf])
    assert np.allclose(path.v[[0, -1]], [prog.v0, prog.vf])
    judged = judge_path(pr, path.t_f, path.r, path.v, path.a)
    assert judged["objective"] == pytest.approx(optimum(), rel=0.05)
    own = out["path"](2 * prog.knots - 1, acceleration="control")
    at_points = judge_path(pr, own.t_f, own.r, own.v, own.a)
    assert at_points["max_violation"] <= pr.model.feasibility_tol
