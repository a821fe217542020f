"""Collocation as its field runs it: a smooth transcription, padded, refined until the dense judge holds.

The 20-knot Hermite-Simpson rows (:class:`formulations.peers.casadi_peers.CasadiCollocation`)
take the acceleration as the control: their fuel-optimal thrust chatters from one
collocation point to the next and the interpolant exceeds T_max between them. A
practitioner would (1) make the control smooth enough for the limits to hold between the
points, (2) tighten the path constraints at the points, (3) refine the mesh until the
dense error is small, checking it before calling a solve done. This module does each:

1. :class:`JerkCollocation` -- Hermite-Simpson on the chain r' = v, v' = a, a' = j: the
   states r, v, a at K knots, the jerk j at the knots and interval midpoints, a free t_f.
   Thrust, lift and load factor depend on (v, a), now continuous and cubic per interval.
2. Its constraints at the 2K - 1 knots and midpoints (equally spaced, h / 2) are padded
   by the kernel's sample-spacing rule when the problem pads (``padding = "spacing"``).
3. :func:`refine` -- solve at ``knots`` knots; judge the interpolant on
   :data:`~formulations.audit.DENSE_SAMPLES` points; while it fails, double the intervals
   (K -> 2K - 1, the previous solution interpolated as the start) until it holds, the
   knots reach ``max_knots`` or the solve's wall-clock budget is spent. Each step is
   reported (knots, wall time, status, dense violation).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from idto_study.formulations.audit import DENSE_SAMPLES, judge_path
from idto_study.formulations.kinematics import CurveData
from idto_study.formulations.peers.base import PathSamples
from idto_study.formulations.peers.casadi_peers import (
    Constants,
    Program,
    casadi_module,
    node_model,
    node_rows,
)
from idto_study.formulations.problem import Problem

__all__ = ["SMOOTHING", "JerkCollocation", "Refined", "refine"]

#: Weight of the jerk effort int |j|^2 dt added to the objective (grams of fuel per
#: m^2 s^-5): without it the jerk, which no cost or limit sees, rings from point to
#: point and the acceleration's cubic swings between them (7.9 m/s^2 below its knot
#: values on Exp 3, 193 N of negative thrust). At 1e-4 the term is about 1e-3 g on a
#: smooth 16 g path; the solution's fuel is judged without it.
SMOOTHING = 1e-3


def _hermite(tau: np.ndarray, h: float, y0, d0, y1, d1) -> np.ndarray:
    """The cubic Hermite value at ``tau`` in [0, 1] of an interval of length ``h``."""
    t2, t3 = tau ** 2, tau ** 3
    return ((2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + tau) * h * d0 + (-2 * t3 + 3 * t2) * y1
            + (t3 - t2) * h * d1)


class JerkCollocation(Program):
    """Hermite-Simpson collocation of the mission with the jerk as the control.

    Decision vector z = [t_f, X (K, 9), J (2K - 1, 3)] (row-major): X[k] = (r, v, a) at knot
    k, J[2k] the jerk at knot k and J[2k + 1] at the midpoint of interval k. Per interval,
    with h = t_f / (K - 1) and f = (v, a, j): x_m = (x_k + x_k+1) / 2 + h (f_k - f_k+1) / 8
    and x_k+1 - x_k = h (f_k + 4 f_m + f_k+1) / 6. The end positions and velocities are
    fixed by the variable bounds; the end accelerations are free, as the paper's curve has.
    """

    name = "casadi_jerk_collocation"

    def __init__(self, problem: Problem, knots: int, obj_scale: float = 1e3,
                 ipopt: dict | None = None, perturbation: float = 0.03,
                 smoothing: float = SMOOTHING) -> None:
        if knots < 3:
            raise ValueError("collocation needs at least 3 knots")
        ca = casadi_module()
        self.problem, self.knots, self.perturbation = problem, int(knots), float(perturbation)
        k = Constants(problem)
        cd = CurveData(problem)
        self.p0, self.pf, self.v0, self.vf = cd.p0, cd.pf, cd.v0, cd.vf
        K, P = self.knots, 2 * self.knots - 1
        z = ca.SX.sym("z", 1 + 9 * K + 3 * P)
        tf = z[0]
        X = ca.reshape(z[1:1 + 9 * K], 9, K).T  # (K, 9)
        J = ca.reshape(z[1 + 9 * K:], 3, P).T  # (P, 3)
        h = tf / (K - 1)
        F = ca.horzcat(X[:, 3:9], J[0::2, :])  # f = (v, a, j) at the knots
        x0, x1, f0, f1 = X[:-1, :], X[1:, :], F[:-1, :], F[1:, :]
        xm = 0.5 * (x0 + x1) + h / 8 * (f0 - f1)
        fm = ca.horzcat(xm[:, 3:9], J[1::2, :])
        defects = ca.vec(x1 - x0 - h / 6 * (f0 + 4 * fm + f1))
        xs = ca.SX.zeros(P, 9)  # knot k at row 2k, midpoint k at row 2k + 1
        xs[0::2, :], xs[1::2, :] = X, xm
        c, integrand = node_model(ca, k, *[[xs[:, 3 * b + i] for i in range(3)] for b in range(3)])
        simpson = np.full(P, 2.0)
        simpson[1::2] = 4.0
        simpson[[0, -1]] = 1.0
        fuel = h / 6 * ca.dot(ca.DM(simpson), integrand)
        gm, lbm, ubm = node_rows(ca, k, c)
        g = ca.vertcat(defects, gm)
        lbg = np.concatenate([np.zeros(defects.shape[0]), lbm])
        ubg = np.concatenate([np.zeros(defects.shape[0]), ubm])
        lbx, ubx = np.full(z.shape[0], -np.inf), np.full(z.shape[0], np.inf)
        lbx[0], ubx[0] = problem.bounds.lower[6], problem.bounds.upper[6]
        for vec, knot, block in ((self.p0, 0, 0), (self.pf, K - 1, 0), (self.v0, 0, 1),
                                 (self.vf, K - 1, 1)):
            idx = 1 + 9 * knot + 3 * block + np.arange(3)
            lbx[idx] = ubx[idx] = vec
        self.model = ca.Function("jerk_collocation_model", [z], [fuel, g], ["z"], ["objective", "g"])
        self.smoothing = float(smoothing)
        effort = h / 6 * ca.dot(ca.DM(simpson), ca.sum2(J ** 2))  # int |j|^2 dt, Simpson
        self._setup({"x": z, "f": obj_scale * fuel + self.smoothing * effort, "g": g}, lbx, ubx, lbg, ubg,
                    obj_scale, ipopt)

    def unpack(self, z: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(t_f, X (K, 9), J (2K - 1, 3)) of a decision vector."""
        K = self.knots
        z = np.asarray(z, float)
        return float(z[0]), z[1:1 + 9 * K].reshape(K, 9), z[1 + 9 * K:].reshape(2 * K - 1, 3)

    def pack(self, t_f: float, rvaj: np.ndarray) -> np.ndarray:
        """The decision vector of r, v, a, j (2K - 1, 12) at the knots and midpoints."""
        return np.concatenate([[t_f], rvaj[0::2, :9].ravel(), rvaj[:, 9:12].ravel()])

    def states(self, z: np.ndarray, t: np.ndarray) -> np.ndarray:
        """r, v, a (cubic Hermite per interval, each from its derivative) and j (linear
        through the collocated jerks) at times ``t``: (len(t), 12)."""
        tf, X, J = self.unpack(z)
        K = self.knots
        h = tf / (K - 1)
        t = np.clip(np.asarray(t, float), 0.0, tf)
        idx = np.minimum((t / h).astype(int), K - 2)
        tau = (t / h - idx)[:, None]
        jk = J[0::2]
        d = np.concatenate([X[:, 3:9], jk], axis=1)  # the derivative of each state at the knots
        rva = _hermite(tau, h, X[idx], d[idx], X[idx + 1], d[idx + 1])
        j = np.stack([np.interp(t, np.linspace(0.0, tf, 2 * K - 1), J[:, i]) for i in range(3)], 1)
        return np.concatenate([rva, j], axis=1)

    def path(self, z: np.ndarray, samples: int) -> PathSamples:
        tf = float(np.asarray(z)[0])
        s = self.states(z, np.linspace(0.0, tf, int(samples)))
        return PathSamples(tf, s[:, 0:3], s[:, 3:6], s[:, 6:9])

    def initial_guess(self, start: int) -> np.ndarray:
        """Start 0: the straight line at the boundary speed (a = j = 0, the end velocities
        at their fixed values); start k > 0: t_f scaled by U(0.8, 1.2) and the interior
        knots moved by N(0, (perturbation |pf - p0|)^2) per axis (``default_rng(k)``)."""
        K = self.knots
        chord = self.pf - self.p0
        dist = float(np.linalg.norm(chord))
        lo, hi = self.problem.bounds.lower[6], self.problem.bounds.upper[6]
        tf = float(np.clip(dist / self.problem.boundary.speed, lo, hi))
        R = self.p0 + np.linspace(0.0, 1.0, K)[:, None] * chord
        if start > 0:
            rng = np.random.default_rng(start)
            tf = float(np.clip(tf * rng.uniform(0.8, 1.2), lo, hi))
            R[1:-1] += rng.normal(0.0, self.perturbation * dist, size=(K - 2, 3))
        V = np.tile(chord / tf, (K, 1))
        V[0], V[-1] = self.v0, self.vf
        X = np.concatenate([R, V, np.zeros((K, 3))], axis=1)
        return np.concatenate([[tf], X.ravel(), np.zeros(3 * (2 * K - 1))])

    def from_path(self, t_f: float, r, v, a) -> np.ndarray:
        """The decision vector of a path sampled at equally spaced times over [0, t_f]
        (ends included): interpolated at the knots and midpoints, the jerk its difference."""
        s = np.linspace(0.0, t_f, len(r))
        t = np.linspace(0.0, t_f, 2 * self.knots - 1)
        jerk = np.gradient(np.asarray(a, float), s, axis=0)
        cols = [np.asarray(q, float) for q in (r, v, a)] + [jerk]
        rvaj = np.concatenate([np.stack([np.interp(t, s, q[:, i]) for i in range(3)], 1)
                               for q in cols], axis=1)
        return self.pack(float(t_f), rvaj)

    def solve(self, z0: np.ndarray, max_time: float = 60.0) -> dict:
        z, out = self._run(np.asarray(z0, float), max_time)
        return {"design": z, "t_f": float(z[0]), **out}


@dataclass
class Refined:
    """A refined solve: its last step's solution and every step's record."""

    program: JerkCollocation
    design: np.ndarray
    out: dict[str, Any]
    steps: list[dict[str, Any]] = field(default_factory=list)
    dense: dict[str, Any] = field(default_factory=dict)


def refine(build, judge_problem: Problem, z0_of, knots: int, max_knots: int,
           max_time: float) -> Refined:
    """Solve, judge densely, double the intervals until the judge holds (see the module).

    ``build(K)`` gives the program at K knots (cached by the caller); ``z0_of(program)``
    the first step's start; ``judge_problem`` the unpadded problem the judge uses. Every
    step's Ipopt gets the whole ``max_time`` as its own limit (one Ipopt instance a
    program) and refinement stops once the steps' wall time passes ``max_time``: the
    engine's hard limit bounds the last step.
    """
    t0 = time.perf_counter()
    prog = build(knots)
    z0 = z0_of(prog)
    steps: list[dict[str, Any]] = []
    while True:
        out = prog.solve(z0, max_time)
        z = out.pop("design")
        path = prog.path(z, DENSE_SAMPLES)
        dense = judge_path(judge_problem, path.t_f, path.r, path.v, path.a)
        dense.pop("least_margin", None)
        steps.append(dict(knots=prog.knots, t_calc=float(out["t_calc"]), status=out["status"],
                          iterations=out["iterations"], max_violation=dense["max_violation"]))
        spent = time.perf_counter() - t0
        done = out["converged"] and dense["feasible"]
        finer = 2 * prog.knots - 1
        if done or finer > max_knots or spent >= max_time:
            break
        nxt = build(finer)
        z0 = nxt.pack(path.t_f, prog.states(z, np.linspace(0.0, path.t_f, 2 * finer - 1)))
        prog = nxt
    out["t_calc"] = float(sum(s["t_calc"] for s in steps))
    return Refined(prog, z, out, steps, dense)
