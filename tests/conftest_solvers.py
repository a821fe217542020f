"""Shared helpers of ``test_program.py`` and ``test_solve.py`` (imported, not a pytest conftest).

* :func:`exp3` / :func:`exp3_model`: the Exp 3 problem and cached models with some
  model options changed;
* :data:`SMOOTH_DESIGN`: a design of Exp 3 near the fuel optimum, every C_j < 0, away
  from kinks (checked by the FD-versus-exact test itself);
* :class:`SpyModel`: delegates to a model and records every design it is asked for;
* fault-injecting wrappers of :class:`~formulations.toy.ConstrainedRosenbrock`;
* :func:`feasible_exp3_fuel_design`: a design of Exp 3 (fuel) with F_p exactly 0, found
  by Ipopt (cached for the session).
"""
from __future__ import annotations

import time
from functools import cache

import numpy as np

from idto_study.formulations.model import Evaluation, TrajectoryModel
from idto_study.formulations.problem import Problem
from idto_study.formulations.toy import ConstrainedRosenbrock
from idto_study.problem_file import load_problem

#: The Rosenbrock start of the backend tests (the classic one) and its optimum.
ROSEN_X0 = np.array([-1.2, 1.0])
ROSEN_OPT = np.array([1.0, 1.0])

#: Near the Exp 3 fuel optimum (Ipopt from seed 2, rounded): feasible, C_j in [-800, -5e-4].
SMOOTH_DESIGN = np.array([-2.886, 0.109, -2.886, 0.109, 0.465, -3.187, 14.645])


@cache
def exp3(**model) -> Problem:
    """Exp 3 with some :class:`~formulations.problem.ModelOptions` changed."""
    base = load_problem().problem(3)
    return base.with_model(**model) if model else base


@cache
def exp3_model(**model) -> TrajectoryModel:
    return TrajectoryModel(exp3(**model))


class SpyModel:
    """Wraps a model; counts ``evaluate`` calls and records every design asked for."""

    def __init__(self, model) -> None:
        self._model = model
        self.calls = 0
        self.designs: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self._model, name)

    def evaluate(self, designs, grad: bool = False) -> Evaluation:
        self.calls += 1
        self.designs.append(np.atleast_2d(np.array(designs, float)).copy())
        return self._model.evaluate(designs, grad)

    def seen(self) -> np.ndarray:
        return np.vstack(self.designs) if self.designs else np.zeros((0, len(self.lower)))


class FaultyRosenbrock(ConstrainedRosenbrock):
    """ConstrainedRosenbrock with an injected fault; records every design evaluated.

    mode
        ``"raise"``: every evaluate raises RuntimeError(:attr:`MESSAGE`);
        ``"raise_first"``: only the first evaluate raises (the final judgement by
        ``solve`` then works); ``"nan"``: NaN objective, constraints and derivatives;
        ``"sleep"``: sleeps :attr:`SLEEP` seconds per evaluate (a batch is one call);
        ``"ok"``: no fault.
    """

    MESSAGE = "injected model fault 1234"
    SLEEP = 0.3

    def __init__(self, mode: str) -> None:
        super().__init__()
        self.mode = mode
        self.calls = 0
        self.designs: list[np.ndarray] = []

    def evaluate(self, designs, grad: bool = False) -> Evaluation:
        self.calls += 1
        self.designs.append(np.atleast_2d(np.array(designs, float)).copy())
        if self.mode == "raise" or (self.mode == "raise_first" and self.calls == 1):
            raise RuntimeError(self.MESSAGE)
        ev = super().evaluate(designs, grad)
        if self.mode == "nan":
            def nan(a):
                return None if a is None else np.full_like(a, np.nan)
            return Evaluation(nan(ev.objective), nan(ev.constraints), nan(ev.c_max),
                              nan(ev.d_objective), nan(ev.d_constraints))
        if self.mode == "sleep":
            time.sleep(self.SLEEP)
        return ev

    def was_evaluated(self, x) -> bool:
        x = np.asarray(x, float)
        return any(np.any(np.all(d == x, axis=1)) for d in self.designs)


@cache
def feasible_exp3_fuel_design() -> tuple[float, ...]:
    """A design of Exp 3 (fuel) that Ipopt found, with F_p = sum max(0, C_j)^2 exactly 0.

    Exactly zero (not just within zeta_C) because the hybrid's DE stage stops on F_p == 0.
    """
    from idto_study.runners.backends.solve import solve
    problem = exp3(objective="fuel")
    model = exp3_model(objective="fuel")
    for seed in (2, 4, 5, 3, 0):  # seeds that converge quickly, fastest first
        r = solve(problem, "ipopt", seed=seed)
        if r.success:
            x = np.array(r.x)
            if model.penalty(model.evaluate(x).c_max)[0] == 0.0:
                return tuple(x)
    # Fall back on the rounded optimum, feasible with margin.
    x = SMOOTH_DESIGN
    assert model.penalty(model.evaluate(x).c_max)[0] == 0.0
    return tuple(x)
