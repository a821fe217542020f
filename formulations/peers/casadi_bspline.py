"""The B-spline peer in CasADi: the Drake peer's curve with exact derivatives and Hessian.

The variables, end conditions and samples are those of :class:`formulations.peers.bspline.Bspline`
(its basis tables are reused, so the two rows solve the same program): the free control
points of a clamped degree-5 B-spline per axis and t_f, with

    r = B P,   v = B' P / t_f,   a = B'' P / t_f^2,   P = M P_free + G0 + t_f G1.

The model's constraints hold at every one of the N samples as two-sided rows (``nodes``,
each padded by the kernel's sample-spacing rule when the problem pads), and the fuel is
their trapezoid. CasADi differentiates the whole program exactly, so Ipopt runs with the
exact Hessian of the Lagrangian instead of the Drake rows' limited-memory one and their
Python callbacks: the two rows side by side show what each costs.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from idto_study.formulations.peers.base import PathSamples
from idto_study.formulations.peers.bspline import Bspline
from idto_study.formulations.peers.casadi_peers import (
    Constants,
    Program,
    casadi_module,
    node_model,
    node_rows,
)
from idto_study.formulations.problem import Problem

__all__ = ["CasadiBspline", "casadi_bspline"]


class CasadiBspline(Program):
    """A clamped degree-5 B-spline of ``control_points`` per axis as a CasADi NLP.

    Attributes
    ----------
    geometry : Bspline
        The Drake peer of the same size, whose tables, starts and path this one shares.
    """

    name = "casadi_bspline"

    def __init__(self, problem: Problem, control_points: int, obj_scale: float = 1e3,
                 ipopt: dict | None = None) -> None:
        ca = casadi_module()
        k = Constants(problem)
        geo = Bspline(problem.with_model(padding="none"), control_points, "pv", aggregation="max")
        self.problem, self.geometry, self.size = problem, geo, int(control_points)
        z = ca.SX.sym("z", 3 * geo.n_free + 1)
        tf = z[-1]
        pf = ca.reshape(z[:-1], 3, geo.n_free).T  # point-major, as the Drake peer's z
        t = geo._tables
        (r0, r1, r2), (g00, g01, g02), (g10, g11, g12) = t["R"], t["G0"], t["G1"]
        # The basis is local (6 control points a sample): its zeros kept structural, or
        # every row would depend on every point and Ipopt would factor a dense KKT system.
        r0, r1, r2 = (ca.sparsify(ca.DM(b)) for b in (r0, r1, r2))
        r = ca.mtimes(r0, pf) + ca.DM(g00) + tf * ca.DM(g10)
        v = (ca.mtimes(r1, pf) + ca.DM(g01)) / tf + ca.DM(g11)
        a = (ca.mtimes(r2, pf) + ca.DM(g02)) / tf ** 2 + ca.DM(g12) / tf
        c, integrand = node_model(ca, k, [r[:, i] for i in range(3)],
                                   [v[:, i] for i in range(3)], [a[:, i] for i in range(3)])
        fuel = tf * ca.dot(ca.DM(geo._w), integrand)
        g, lbg, ubg = node_rows(ca, k, c)
        lbx, ubx = np.full(z.shape[0], -np.inf), np.full(z.shape[0], np.inf)
        lbx[-1], ubx[-1] = geo.tf_bounds
        self.model = ca.Function("bspline_model", [z], [fuel, g], ["z"], ["objective", "g"])
        self._setup({"x": z, "f": obj_scale * fuel, "g": g}, lbx, ubx, lbg, ubg, obj_scale, ipopt)

    def initial_guess(self, start: int) -> np.ndarray:
        """The Drake peer's start (:meth:`Bspline.initial_guess`)."""
        return self.geometry.initial_guess(start)

    def path(self, z: np.ndarray, samples: int) -> PathSamples:
        return self.geometry.path(z, samples)

    def solve(self, z0: np.ndarray, max_time: float = 60.0) -> dict:
        """Solve from the variables ``z0`` within ``max_time`` wall seconds: the keys of
        :meth:`CasadiIdto.solve` with ``design`` the variables, plus ``t_f``."""
        z, out = self._run(np.asarray(z0, float), max_time)
        return {"design": z, "t_f": float(z[-1]), **out}


def casadi_bspline(problem: Problem, control_points: int, **options: Any) -> CasadiBspline:
    """The B-spline peer with ``control_points`` per axis as a CasADi NLP (built once)."""
    return CasadiBspline(problem, control_points, **options)
