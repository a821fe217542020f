"""Shared fixtures of the model tests: the problem file, cached models and the
formulation's constants written out again by hand (the independent oracle values).

Every number in :data:`FORMULATION` is copied from ``shared/docs/formulation.md``, not
read from ``study/data/problem.toml``, so a drift of the problem file shows up as a failure.
"""
from __future__ import annotations

from idto_study.runners.engine.threads import pin_threads

pin_threads()  # before numpy loads: the tests plan as the study's workers do

import dataclasses  # noqa: E402
from functools import cache  # noqa: E402

import numpy as np  # noqa: E402

from idto_study.formulations.model import TrajectoryModel  # noqa: E402
from idto_study.formulations.problem import Problem  # noqa: E402
from idto_study.problem_file import load_problem  # noqa: E402

#: The formulation page, by hand (SI units, NED).
FORMULATION = {
    "m": 45.0, "S": 2.7, "rho": 1.225, "eta": 0.7, "sfc": 1.1111e-7, "v_stall": 11.547,
    "g": 9.8, "cd1": 0.1754, "cd2": -0.0168, "cd3": 0.0258,
    "V": 27.6026, "gamma_deg": 35.2656, "psi_deg": 45.0,
    "lower": np.array([-10.0] * 6 + [1.0]), "upper": np.array([10.0] * 6 + [60.0]),
    "z_min": -1000.0, "z_max": 0.0, "T_max": 400.0, "V_max": 70.0,
    "M_min": -1.0, "M_max": 2.5, "s_max": 0.8601, "sphere_margin": 1.0,
    "feasibility_tol": 1e-3, "log_floor": 1e-9,
}
START = (1.0, 1.0, -1.0)
END = {1: (100.0, 100.0, -100.0), 2: (200.0, 200.0, -200.0), 3: (200.0, 200.0, -200.0)}
_S1 = ((50.5, 50.5, -50.5), 10.0)
_S2 = ((150.5, 150.5, -150.5), 10.0)
_S3 = ((110.0, 90.0, -100.0), 10.0)
SPHERES = {1: (_S1,), 2: (_S1, _S2), 3: (_S1, _S2, _S3)}
DESIGN_NAMES = ("a_x0", "a_xf", "a_y0", "a_yf", "a_z0", "a_zf", "t_f")


@cache
def problem(exp: int = 3, **model) -> Problem:
    """The Problem of experiment ``exp`` with some model options changed."""
    base = load_problem().problem(exp)
    return base.with_model(**model) if model else base


@cache
def model(exp: int = 3, **options) -> TrajectoryModel:
    """A cached TrajectoryModel of experiment ``exp`` (options: ModelOptions fields)."""
    return TrajectoryModel(problem(exp, **options))


def random_designs(seed: int, n: int, *, t_min: float = 1.0) -> np.ndarray:
    """``n`` designs uniform in the formulation's bounds (t_f >= t_min)."""
    rng = np.random.default_rng(seed)
    lo = FORMULATION["lower"].copy()
    lo[6] = max(lo[6], t_min)
    return rng.uniform(lo, FORMULATION["upper"], size=(n, 7))


def steady_level_problem(speed: float, psi_deg: float, distance: float,
                         n_nodes: int = 400) -> tuple[Problem, np.ndarray]:
    """A straight, level, constant-speed scenario and the design that flies it.

    Start and end lie on one horizontal line along heading ``psi_deg``, both boundary
    velocities are ``speed`` along it (gamma = 0), the accelerations are zero and
    t_f = distance / speed: the Bezier curve is then the straight line r0 + v t.
    """
    base = problem(3, n_nodes=n_nodes)
    start = np.array([0.0, 0.0, -100.0])
    p = np.radians(psi_deg)
    end = start + distance * np.array([np.cos(p), np.sin(p), 0.0])
    scenario = dataclasses.replace(base.scenario, name="level", start=tuple(start),
                                   end=tuple(end))
    boundary = dataclasses.replace(base.boundary, speed=speed, gamma_deg=0.0,
                                   psi_deg=psi_deg)
    design = np.array([0.0] * 6 + [distance / speed])
    return dataclasses.replace(base, scenario=scenario, boundary=boundary), design


def assert_close_rel(actual, expected, rtol, *, scale=None, what=""):
    """|actual - expected| <= rtol * scale, scale = max |expected| (at least 1) by default."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    if scale is None:
        scale = max(float(np.max(np.abs(expected))), 1.0)
    err = float(np.max(np.abs(actual - expected)))
    assert err <= rtol * scale, f"{what}: max error {err:.3e} > {rtol:.1e} * {scale:.4g}"


# ------------------------------------------------------------ cheap study presets
#: Ipopt settings with the paper's 1e-3 tolerances and a small iteration cap (TOML).
IPOPT_1E3 = ("{ tol = 1e-3, dual_inf_tol = 1e-3, constr_viol_tol = 1e-3, "
             "compl_inf_tol = 1e-3, max_iter = 200 }")

#: Fast presets for small test studies (TOML text to paste into a study file).
TEST_PRESETS = f"""
[presets.fast-ip]
backend = "ipopt"
max_evaluations = 300
settings = {IPOPT_1E3}

[presets.fast-hybrid]
backend = "hybrid"
[presets.fast-hybrid.settings]
de_max_time = 2.0
local_max_evaluations = 200
local_settings = {IPOPT_1E3}
"""
