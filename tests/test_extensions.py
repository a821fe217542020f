"""Conformance of the extension points (docs/contributing.md): a backend, an objective, a
figure and a controller, each added from outside the package in exactly one file, run
through the engine (the CLI, in worker processes) and the report.

Each recipe's file is written to a folder of its own on ``PYTHONPATH``; a study file
names the modules in its ``plugins``. The package's own sources are hashed before and
after: adding an extension touches no file of the package (files touched: 1 each).
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.objectives import REGISTRY as OBJECTIVES
from idto_study.formulations.objectives import Objective
from idto_study.problem_file import load_problem

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("formulations", "runners", "report", "study")

#: One file per recipe, as docs/contributing.md gives them.
RECIPES = {
    "ext_backend": '''
        """A backend: uniform random search (seeded, counted and judged by the solve)."""
        import numpy as np

        from idto_study.runners.backends.base import Backend, Outcome, Param, register
        from idto_study.runners.backends.result import Status


        @register
        class RandomSearch(Backend):
            name = "ext-random-search"
            description = "uniform random search (conformance test)"
            stochastic = True
            parameters = {"samples": Param(40, "designs drawn", int, low=1)}

            def run(self, pp, x0, settings, *, seed, budget):
                rng = np.random.default_rng(seed)
                X = rng.uniform(pp.lower, pp.upper, (settings["samples"], 7))
                ev = pp.evaluator.batch(X)            # one model call, counted and budgeted
                strict = (ev.c_max <= 0).all(axis=1)  # every constraint holds, no tolerance used
                if not strict.any():
                    return Outcome(x0, "none feasible", Status.INFEASIBLE)
                i = np.flatnonzero(strict)[np.argmin(ev.objective[strict])]
                return Outcome(X[i], "done", Status.FEASIBLE_NOT_OPTIMAL)
    ''',
    "ext_objective": '''
        """An objective: the integral of the squared fuel flow (penalises bursts of thrust)."""
        from idto_study.formulations.objectives import Objective, register


        class SquaredFuelFlow(Objective):
            name = "ext-fuel-squared"
            description = "the integral of (sfc T V / eta)^2"

            def integrand(self, p):
                return p * p

            def derivative(self, p):
                return 2.0 * p


        register(SquaredFuelFlow())
    ''',
    "ext_figure": '''
        """A figure: the histogram of nFval over all runs, from the logged runs only."""
        from matplotlib.figure import Figure

        from idto_study.report.figures.added import FIGURES, ReportFigure
        from idto_study.report.figures.canvas import save


        class NfvalHistogram(ReportFigure):
            name = "fig_ext_nfval"
            caption = "nFval of every run (conformance test figure)."

            def draw(self, runs, out_dir, *, seed, problem_file):
                fig = Figure(figsize=(4, 3))
                ax = fig.subplots()
                ax.hist(runs["nfval"].astype(float), bins=5)
                ax.set_xlabel("nFval")
                return save(fig, out_dir, self.name)


        FIGURES.register(NfvalHistogram())
    ''',
    "ext_controller": '''
        """A controller that reads the plant's state (a closed loop's wiring) and flies the
        plan's commands unchanged: its flights must equal the built-in feedforward's."""
        from pydrake.systems.framework import BasicVector, LeafSystem

        from idto_study.formulations.plant import PlanCommands
        from idto_study.runners.flight.controllers import Controller, register


        class StateReadingFeedforward(LeafSystem):
            def __init__(self):
                super().__init__()
                self._inner = PlanCommands()
                self._version = self.DeclareNumericParameter(BasicVector([0.0]))
                self.state = self.DeclareVectorInputPort("state", 7)
                self.DeclareVectorOutputPort("command", 8, self._calc)

            def switch(self, context, plan):
                self._plan, self._t0 = plan.commands, float(plan.origin)
                p = context.get_mutable_numeric_parameter(self._version)
                p.SetAtIndex(0, p.GetAtIndex(0) + 1.0)

            def _calc(self, context, output):
                self.state.Eval(context)  # unconnected, this would raise
                tau = min(max(context.get_time() - self._t0, self._plan.start_time()),
                          self._plan.end_time())
                output.SetFromVector(self._plan.value(tau).ravel())


        class Mirror(Controller):
            name = "ext-mirror"
            description = "feedforward through a state-reading system (conformance test)"

            def system(self, aircraft, limits):
                return StateReadingFeedforward()


        register(Mirror())
    ''',
}


def _source_hashes() -> dict[str, str]:
    return {str(p.relative_to(REPO)): hashlib.sha256(p.read_bytes()).hexdigest()
            for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*"))
            if p.is_file() and "__pycache__" not in p.parts}


@pytest.fixture
def extensions(tmp_path):
    """Each recipe in a folder of its own; the PYTHONPATH that sees all of them."""
    before = _source_hashes()
    folders = []
    for module, source in RECIPES.items():
        folder = tmp_path / "ext" / module
        folder.mkdir(parents=True)
        (folder / f"{module}.py").write_text(textwrap.dedent(source))
        folders.append(folder)
    yield os.pathsep.join([*map(str, folders), str(REPO)])
    after = _source_hashes()
    assert after == before, "an extension changed the package's own files"
    for folder in folders:  # files touched: one per extension
        assert [p.name for p in folder.iterdir() if p.suffix == ".py"] == [f"{folder.name}.py"]


def _cli(args: list[str], cwd: Path, pythonpath: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": pythonpath, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, "-m", "idto_study.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def _records(store: Path) -> list[dict]:
    with sqlite3.connect(store) as con:
        return [json.loads(r) for (r,) in con.execute("SELECT record FROM runs ORDER BY seq")]


def test_a_backend_an_objective_and_a_figure_from_outside_run_and_report(tmp_path, extensions):
    work = tmp_path / "work"
    work.mkdir()
    (work / "ext.toml").write_text(textwrap.dedent('''
        [study]
        name = "ext"
        starts = 3
        lhs_seed = 5
        plugins = ["ext_backend", "ext_objective", "ext_figure"]

        [model]
        objective = "ext-fuel-squared"

        [presets.search]
        backend = "ext-random-search"
        settings = { samples = 30 }

        [[experiments]]
        name = "exp3"
        configurations = ["search"]
    '''))
    run = _cli(["run", "ext.toml", "--quiet", "--workers", "2"], work, extensions)
    assert run.returncode == 0, run.stderr
    recs = _records(work / "results" / "ext" / "runs.sqlite")
    assert len(recs) == 3 and {r["backend"] for r in recs} == {"ext-random-search"}
    assert all(r["nfval"] == 30 for r in recs)
    # The stored objective is the added one: the squared fuel flow's integral, which an
    # independent trapezoid over the fuel objective's own node values reproduces.
    prob = load_problem().problem("exp3").with_model(objective="fuel")
    fuel = TrajectoryModel(prob)
    for r in recs:
        x = np.asarray(r["x"])
        tr = fuel.trajectory(x)
        p = prob.aircraft.sfc * tr.T * np.linalg.norm(tr.v, axis=1) / prob.aircraft.eta
        assert r["objective"] == pytest.approx(np.trapezoid(p * p, tr.t), rel=1e-9)
    rep = _cli(["report", "ext.toml"], work, extensions)
    assert rep.returncode == 0, rep.stderr
    out = work / "report" / "ext"
    assert (out / "fig_ext_nfval.png").stat().st_size > 0
    assert "conformance test figure" in (out / "report.md").read_text()


def test_an_added_objective_has_exact_gradients(tmp_path):
    """The chain rule through a registered objective, against central differences."""
    path = tmp_path / "ext_objective.py"
    path.write_text(textwrap.dedent(RECIPES["ext_objective"]))
    spec = importlib.util.spec_from_file_location("ext_objective", path)
    try:
        spec.loader.exec_module(importlib.util.module_from_spec(spec))  # registers it
        assert isinstance(OBJECTIVES.get("ext-fuel-squared"), Objective)
        prob = load_problem().problem("exp3").with_model(objective="ext-fuel-squared")
        model = TrajectoryModel(prob)
        x = np.array([1.0, 2.0, -1.0, 0.5, 2.0, -3.0, 14.0])
        ev = model.evaluate(x, grad=True)
        h = 1e-6 * np.maximum(1.0, np.abs(x))
        fd = [(model.evaluate(x + h[i] * e).objective[0] - model.evaluate(x - h[i] * e).objective[0])
              / (2 * h[i]) for i, e in enumerate(np.eye(7))]
        np.testing.assert_allclose(ev.d_objective[0], fd, rtol=1e-5, atol=1e-12)
    finally:
        OBJECTIVES.unregister("ext-fuel-squared")


def test_a_controller_from_outside_flies_a_mission_study(tmp_path, extensions):
    """The added controller reads the state and flies the plan unchanged, so its flight
    must match the built-in feedforward's (the oracle) while its identity differs. Both
    fly on the Drake simulator (the compiled one flies the autopilot only), with no
    replanning, so no latency decides which replan takes over."""
    work = tmp_path / "work"
    work.mkdir()
    base = re.sub(r"(?m)^random = \d+", "random = 0", (REPO / "study" / "data" / "mission.toml").read_text())
    base = re.sub(r"(?m)^wind_seeds = \d+", "wind_seeds = 1", base)
    base = re.sub(r"configurations = \[[^]]*\]", 'configurations = ["realtime"]', base)
    base = re.sub(r"(?ms)^\[(baselines|sweep)\].*?(?=^\[)", "", base)
    base = base.replace('kind = "mission"', 'kind = "mission"\nplugins = ["ext_controller"]', 1)
    base = re.sub(r'(?m)^latency = .*$', 'latency = "fixed:0"\nreplan = false', base)
    base = re.sub(r'(?m)^simulator = .*$', 'simulator = "drake"', base)
    (work / "ff.toml").write_text(base.replace('name = "mission"', 'name = "ff"', 1)
                                  .replace('controller = "autopilot"', 'controller = "feedforward"'))
    (work / "mirror.toml").write_text(base.replace('name = "mission"', 'name = "mirror"', 1)
                                      .replace('controller = "autopilot"', 'controller = "ext-mirror"'))
    for name in ("ff", "mirror"):
        p = _cli(["run", f"{name}.toml", "--quiet"], work, extensions)
        assert p.returncode == 0, p.stderr
    ff, = _records(work / "results" / "ff" / "runs.sqlite")
    mirror, = _records(work / "results" / "mirror" / "runs.sqlite")
    for k in ("success", "goal_miss", "min_clearance", "fuel", "flight_time"):
        assert mirror[k] == pytest.approx(ff[k], rel=1e-6, abs=1e-9), k
    with sqlite3.connect(work / "results" / "ff" / "runs.sqlite") as con:
        h_ff = con.execute("SELECT input_hash FROM runs").fetchone()[0]
    with sqlite3.connect(work / "results" / "mirror" / "runs.sqlite") as con:
        h_mirror = con.execute("SELECT input_hash FROM runs").fetchone()[0]
    assert h_ff != h_mirror
    rep = _cli(["report", "mirror.toml"], work, extensions)
    assert rep.returncode == 0, rep.stderr
