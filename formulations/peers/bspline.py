"""The B-spline inverse-dynamics peer: a flat path with many more degrees of freedom.

The IDTO design is a 7th-order Bezier per axis with only the end accelerations and t_f
free (the end jerks are zero). This peer writes the same mission as the field often
writes it: a clamped degree-5 B-spline per axis with ``n`` control points over the
normalised time tau = t / t_f in [0, 1], and the final time free,

    r(t) = B(tau) P,   v(t) = B'(tau) P / t_f,   a(t) = B''(tau) P / t_f^2.

The end conditions are linear in the control points P and affine in t_f:

* ``"pv"``: r(0) = p0, r(1) = pf, B'(0) P = t_f v0, B'(1) P = t_f vf (position and
  velocity, so P_0, P_1, P_{n-2}, P_{n-1} are fixed by the ends and t_f).
* ``"bezier"``: also zero jerk at both ends, B'''(0) P = B'''(1) P = 0, as the paper's
  curve has (this fixes P_3 and P_{n-4} from their neighbours). The Bezier's own end
  accelerations stay free, as in the paper.

The fixed control points are eliminated exactly: P = M P_free + G0 + t_f G1 (per axis),
so the program's variables are the free control points (point-major: x, y, z of each)
and t_f, and the ends hold at every iterate. The model constraints of
:func:`formulations.path.evaluate_path` hold at N equally spaced samples (the problem's
node count by default) as one vector constraint c <= 0: per sample (``aggregation =
"nodes"``), as the max over all samples (``"max"``, the IDTO default) or per group of
consecutive samples (``"segments"``, the default, as the IDTO's segments option); the
objective is the integrand's trapezoid over the same samples. Both have exact gradients:
the model's per-sample derivatives chained through the basis matrices and the t_f
scaling above.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import IpoptSolver, MathematicalProgram
from scipy.interpolate import BSpline

from idto_study.formulations.kinematics import CurveData
from idto_study.formulations.model import TrajectoryModel, pad_between_nodes
from idto_study.formulations.path import PathEvaluation, evaluate_path
from idto_study.formulations.peers.base import BOUNDARY_CONDITIONS, PathSamples, PeerProgram
from idto_study.formulations.problem import Problem

__all__ = ["AGGREGATIONS", "DEGREE", "IPOPT_OPTIONS", "Bspline", "basis_matrices", "build", "clamped_knots"]

#: Polynomial degree of every span (continuous acceleration and jerk).
DEGREE = 5
#: How the per-sample constraints reach the solver.
AGGREGATIONS = ("nodes", "segments", "max")
#: Ipopt options the program carries (``prog.SetSolverOption``; options given to Solve
#: override them): Drake's Ipopt factors with SPRAL, whose default scaling is slow on
#: many dense constraint rows (7 s per iteration at 5200 rows, 0.5 s with MC64, Exp 3).
IPOPT_OPTIONS = {"spral_scaling": "mc64"}
#: Perturbation of the interior control points for starts k > 0 (uniform, metres) and of
#: t_f (relative, uniform).
PERTURB_METRES = 20.0
PERTURB_TF = 0.2


def clamped_knots(n: int, degree: int = DEGREE) -> np.ndarray:
    """The clamped, uniform knot vector on [0, 1] of ``n`` control points."""
    if n < degree + 1:
        raise ValueError(f"{n} control points: a degree-{degree} spline needs at least "
                         f"{degree + 1}")
    inner = np.linspace(0.0, 1.0, n - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def basis_matrices(knots: np.ndarray, tau: np.ndarray, orders: int = 3,
                   degree: int = DEGREE) -> list[np.ndarray]:
    """``[B, B', B'', ...]`` (each (len(tau), n)): the basis and its tau-derivatives."""
    n = len(knots) - degree - 1
    spline = BSpline(knots, np.eye(n), degree)
    tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
    out = [spline(tau)]
    for k in range(1, orders):
        out.append(spline.derivative(k)(tau))
    return out


def greville(knots: np.ndarray, degree: int = DEGREE) -> np.ndarray:
    """Greville abscissae: control points there reproduce a linear function exactly."""
    n = len(knots) - degree - 1
    return np.array([knots[i + 1:i + degree + 1].mean() for i in range(n)])


class Bspline(PeerProgram):
    """The mission as a clamped degree-5 B-spline of ``control_points`` points per axis.

    Parameters
    ----------
    problem : Problem
        Scenario, aircraft, limits and objective (fuel for the study).
    control_points : int
        n per axis (at least 6 for ``"pv"``, 8 for ``"bezier"``).
    boundary : {"pv", "bezier"}
    n_samples : int, optional
        Equally spaced samples of the constraints and the trapezoid (both ends included);
        the problem's ``n_nodes`` (400) by default.
    aggregation : {"segments", "nodes", "max"}
        The max of each constraint over each of ``segments`` groups of consecutive
        samples (J * segments rows, the default), per-sample rows (S * J) or the max over
        all samples (J rows). Measured on Exp 3 (10 control points): all three reach the
        same optimum with Ipopt, but ``nodes`` takes 20x longer (5200 dense rows: Drake's
        AutoDiff hand-over and the KKT factorisation) and SNOPT stalls on it, while SNOPT
        fails on the non-smooth ``max``.
    objective_scale : float
        The program's cost is ``objective_scale`` times the objective (1e3: grams of
        fuel, which the solvers' tolerances suit better than kg; :meth:`objective`
        gives it unscaled).
    segments : int, optional
        Groups of ``segments`` aggregation (the problem's ``model.segments``, 40).
    """

    formulation = "bspline"

    def __init__(self, problem: Problem, control_points: int, boundary: str = "pv",
                 n_samples: int | None = None, aggregation: str = "segments",
                 objective_scale: float = 1e3, segments: int | None = None) -> None:
        if boundary not in BOUNDARY_CONDITIONS:
            raise ValueError(f"boundary = {boundary!r}: use one of {list(BOUNDARY_CONDITIONS)}")
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation = {aggregation!r}: use one of {list(AGGREGATIONS)}")
        n = int(control_points)
        pinned_each = 2 if boundary == "pv" else 3
        if n < 2 * pinned_each + (2 if boundary == "bezier" else 0):
            raise ValueError(f"{n} control points: too few for boundary {boundary!r}")
        self.problem = problem
        self.size = n
        self.boundary = boundary
        self.aggregation = aggregation
        self.objective_scale = float(objective_scale)
        self.n_samples = int(n_samples or problem.model.n_nodes)
        self.evaluations = 0
        self.knots = clamped_knots(n)
        cd = CurveData(problem)
        self.p0, self.pf, self.v0, self.vf = cd.p0, cd.pf, cd.v0, cd.vf
        self.tf_bounds = (float(problem.bounds.lower[6]), float(problem.bounds.upper[6]))
        self.constraint_names = TrajectoryModel(problem).constraint_names
        self._elimination(pinned_each)
        s = self.n_samples
        self._w = np.ones(s)
        self._w[[0, -1]] = 0.5
        self._w /= s - 1
        self._tables = self._sample_tables(s)
        groups = {"nodes": s, "segments": min(int(segments or problem.model.segments), s),
                  "max": 1}[aggregation]
        self._groups = np.array_split(np.arange(s), groups)
        self._starts = np.array([g[0] for g in self._groups])
        if aggregation == "nodes":
            self.program_constraint_names = tuple(
                f"{c}@{i}" for c in self.constraint_names for i in range(s))
        elif aggregation == "segments":
            self.program_constraint_names = tuple(
                f"{c}@seg{g}" for c in self.constraint_names for g in range(groups))
        else:
            self.program_constraint_names = self.constraint_names
        self._cache: OrderedDict[bytes, PathEvaluation] = OrderedDict()
        self._build_program()

    # -- the end conditions ---------------------------------------------------------
    def _elimination(self, pinned_each: int) -> None:
        """P = M P_free + G0 + t_f G1 from the end conditions C P = D0 + t_f D1."""
        n = self.size
        b0, b1, _, b3 = basis_matrices(self.knots, np.array([0.0, 1.0]), orders=4)
        rows = [b0[0], b1[0], b0[1], b1[1]]
        d0 = [self.p0, np.zeros(3), self.pf, np.zeros(3)]
        d1 = [np.zeros(3), self.v0, np.zeros(3), self.vf]
        pinned = [0, 1, n - 1, n - 2]
        if pinned_each == 3:  # zero jerk at both ends (in tau, hence in t)
            rows += [b3[0], b3[1]]
            d0 += [np.zeros(3), np.zeros(3)]
            d1 += [np.zeros(3), np.zeros(3)]
            pinned += [3, n - 4]
        c = np.array(rows)
        d0, d1 = np.array(d0), np.array(d1)
        free = np.array([i for i in range(n) if i not in pinned])
        c_pin_inv = np.linalg.inv(c[:, pinned])
        m = np.zeros((n, len(free)))
        m[free, np.arange(len(free))] = 1.0
        m[pinned] = -c_pin_inv @ c[:, free]
        g0 = np.zeros((n, 3))
        g1 = np.zeros((n, 3))
        g0[pinned] = c_pin_inv @ d0
        g1[pinned] = c_pin_inv @ d1
        self.free, self.pinned = free, np.array(pinned)
        self._m, self._g0, self._g1 = m, g0, g1
        self.n_free = len(free)

    def control_points(self, z: np.ndarray) -> np.ndarray:
        """All n control points (n, 3) of solution ``z``."""
        z = np.asarray(z, float)
        pf, t_f = z[:-1].reshape(self.n_free, 3), z[-1]
        return self._m @ pf + self._g0 + t_f * self._g1

    def _sample_tables(self, samples: int) -> dict:
        tau = np.linspace(0.0, 1.0, int(samples))
        b = basis_matrices(self.knots, tau)
        return dict(R=[bk @ self._m for bk in b], G0=[bk @ self._g0 for bk in b],
                    G1=[bk @ self._g1 for bk in b])

    # -- kinematics at the samples --------------------------------------------------
    def _kinematics(self, z: np.ndarray, tables: dict):
        """r, v, a at the samples and their derivatives with respect to t_f."""
        pf, t_f = z[:-1].reshape(self.n_free, 3), float(z[-1])
        (r0, r1, r2), (g00, g01, g02), (g10, g11, g12) = tables["R"], tables["G0"], tables["G1"]
        q1 = r1 @ pf + g01  # B' (M P_free + G0)
        q2 = r2 @ pf + g02
        r = r0 @ pf + g00 + t_f * g10
        v = q1 / t_f + g11
        a = q2 / t_f ** 2 + g12 / t_f
        dr_dt = g10
        dv_dt = -q1 / t_f ** 2
        da_dt = -2.0 * q2 / t_f ** 3 - g12 / t_f ** 2
        return r, v, a, (dr_dt, dv_dt, da_dt)

    def path(self, z: np.ndarray, samples: int) -> PathSamples:
        """The spline at ``samples`` equally spaced times over [0, t_f]."""
        z = np.asarray(z, float)
        r, v, a, _ = self._kinematics(z, self._sample_tables(samples))
        return PathSamples(float(z[-1]), r, v, a)

    # -- the model and its chain rule -----------------------------------------------
    def evaluate(self, z: np.ndarray, grad: bool = False) -> PathEvaluation:
        """The model at the program's samples (cached by z; each miss is one evaluation)."""
        z = np.asarray(z, float).ravel()
        key = z.tobytes()
        hit = self._cache.get(key)
        if hit is not None and (hit.dc is not None or not grad):
            return hit
        r, v, a, _ = self._kinematics(z, self._tables)
        ev = evaluate_path(self.problem, r, v, a, grad=grad)
        self.evaluations += 1
        self._cache[key] = ev
        while len(self._cache) > 4:
            self._cache.popitem(last=False)
        return ev

    def _chain(self, d: np.ndarray, z: np.ndarray) -> np.ndarray:
        """d (S, m, 9) per-sample derivatives -> (m, 3 n_free + 1) in the program's variables."""
        t_f = float(z[-1])
        _, _, _, (dr_dt, dv_dt, da_dt) = self._kinematics(z, self._tables)
        r0, r1, r2 = self._tables["R"]
        # (m, S, 3) per block, then contract over the samples with the basis columns.
        dr, dv, da = (np.moveaxis(d[..., k:k + 3], 0, 1) for k in (0, 3, 6))
        m = d.shape[1]
        jp = (np.einsum("msx,sj->mjx", dr, r0) + np.einsum("msx,sj->mjx", dv, r1) / t_f
              + np.einsum("msx,sj->mjx", da, r2) / t_f ** 2).reshape(m, -1)
        jt = (np.einsum("msx,sx->m", dr, dr_dt) + np.einsum("msx,sx->m", dv, dv_dt)
              + np.einsum("msx,sx->m", da, da_dt))
        return np.concatenate([jp, jt[:, None]], axis=1)

    def objective(self, z: np.ndarray) -> float:
        """The trapezoid of the integrand over the samples (kg of fuel for ``fuel``)."""
        ev = self.evaluate(z)
        return float(z[-1]) * float(self._w @ ev.integrand)

    def objective_and_gradient(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        z = np.asarray(z, float).ravel()
        ev = self.evaluate(z, grad=True)
        t_f = float(z[-1])
        integral = float(self._w @ ev.integrand)
        g = self._chain(ev.dintegrand[:, None, :] * (t_f * self._w)[:, None, None], z)[0]
        g[-1] += integral
        return t_f * integral, g

    def constraints(self, z: np.ndarray) -> np.ndarray:
        """The program's constraint vector (c <= 0): constraint-major, one row per
        sample (``nodes``), per group of samples (``segments``) or per constraint (``max``)."""
        c = self.evaluate(z).c
        if self.padded:
            c = pad_between_nodes(c[None], None)[0][0]
        if self.aggregation == "nodes":
            return c.T.ravel()
        return np.maximum.reduceat(c, self._starts, axis=0).T.ravel()

    @property
    def padded(self) -> bool:
        """``padding = "spacing"``: the samples' constraints padded by their spacing, by the
        IDTO model's own rule (:func:`formulations.model.pad_between_nodes`)."""
        return self.problem.model.padding == "spacing"

    def _padded_rows(self, ev: PathEvaluation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The padded per-sample constraints (S, J) and their Jacobian (S, J, nz): the pad
        couples each sample to its neighbours, so every sample's rows are chained."""
        c, jac = pad_between_nodes(ev.c[None], self._chain_rows(ev.dc, z)[None])
        return c[0], jac[0]

    def constraints_and_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.asarray(z, float).ravel()
        ev = self.evaluate(z, grad=True)
        s, j = ev.c.shape
        if self.padded:
            c, jac = self._padded_rows(ev, z)
            if self.aggregation == "nodes":
                return c.T.ravel(), np.swapaxes(jac, 0, 1).reshape(s * j, -1)
            at = np.array([g[np.argmax(c[g], axis=0)] for g in self._groups])  # (G, J)
            cols = np.broadcast_to(np.arange(j), at.shape)
            return c[at, cols].T.ravel(), np.swapaxes(jac[at, cols], 0, 1).reshape(at.size, -1)
        if self.aggregation == "nodes":
            jac = self._chain_rows(ev.dc, z)  # (S, J, nz)
            return ev.c.T.ravel(), np.swapaxes(jac, 0, 1).reshape(s * j, -1)
        # The worst sample of each group and constraint carries the group's derivative.
        at = np.array([g[np.argmax(ev.c[g], axis=0)] for g in self._groups])  # (G, J)
        cols = np.broadcast_to(np.arange(j), at.shape)
        jac = self._chain_rows(ev.dc[at, cols][:, :, None, :].reshape(-1, 1, 9),
                               z, samples=at.ravel())
        jac = jac.reshape(at.shape[0], j, -1)
        return ev.c[at, cols].T.ravel(), np.swapaxes(jac, 0, 1).reshape(at.size, -1)

    def _chain_rows(self, dc: np.ndarray, z: np.ndarray,
                    samples: np.ndarray | None = None) -> np.ndarray:
        """dc (S', J', 9) at ``samples`` (all S by default) -> (S', J', 3 n_free + 1):
        each sample's rows on their own."""
        t_f = float(z[-1])
        _, _, _, (dr_dt, dv_dt, da_dt) = self._kinematics(z, self._tables)
        r0, r1, r2 = self._tables["R"]
        if samples is not None:
            r0, r1, r2 = r0[samples], r1[samples], r2[samples]
            dr_dt, dv_dt, da_dt = dr_dt[samples], dv_dt[samples], da_dt[samples]
        dr, dv, da = dc[..., 0:3], dc[..., 3:6], dc[..., 6:9]
        s, j = dc.shape[:2]
        jp = (dr[:, :, None, :] * r0[:, None, :, None]
              + dv[:, :, None, :] * (r1 / t_f)[:, None, :, None]
              + da[:, :, None, :] * (r2 / t_f ** 2)[:, None, :, None]).reshape(s, j, -1)
        jt = (np.einsum("sjx,sx->sj", dr, dr_dt) + np.einsum("sjx,sx->sj", dv, dv_dt)
              + np.einsum("sjx,sx->sj", da, da_dt))
        return np.concatenate([jp, jt[..., None]], axis=2)

    # -- the program ----------------------------------------------------------------
    def _build_program(self) -> None:
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(3 * self.n_free + 1, "z")
        lo = np.full(len(x), -np.inf)
        hi = np.full(len(x), np.inf)
        lo[-1], hi[-1] = self.tf_bounds
        prog.AddBoundingBoxConstraint(lo, hi, x)
        for key, value in IPOPT_OPTIONS.items():  # merged under any options given to Solve
            prog.SetSolverOption(IpoptSolver.id(), key, value)
        scale = self.objective_scale

        def cost(z: np.ndarray):
            if z.dtype == object:
                f, g = self.objective_and_gradient(ExtractValue(z).ravel())
                return AutoDiffXd(scale * f, scale * g @ ExtractGradient(z))
            return scale * self.objective(z)

        def constraint(z: np.ndarray):
            if z.dtype == object:
                c, jac = self.constraints_and_jacobian(ExtractValue(z).ravel())
                return InitializeAutoDiff(c, jac @ ExtractGradient(z))
            return self.constraints(z)

        rows = len(self.program_constraint_names)
        self.cost_binding = prog.AddCost(cost, vars=x, description="objective")
        self.constraint_binding = prog.AddConstraint(
            constraint, lb=np.full(rows, -np.inf), ub=np.zeros(rows), vars=x,
            description="constraints")
        self.prog, self.variables = prog, x

    def initial_guess(self, start: int) -> np.ndarray:
        """Start 0: the straight line p0 -> pf (free control points at their Greville
        abscissae on it) flown at the boundary speed; start k > 0: t_f scaled by a seeded
        factor in [0.8, 1.2] and the free control points moved by up to 20 m per axis."""
        g = greville(self.knots)[self.free]
        pts = self.p0 + g[:, None] * (self.pf - self.p0)
        speed = float(self.problem.boundary.speed)
        t_f = float(np.linalg.norm(self.pf - self.p0)) / speed
        if start:
            rng = np.random.default_rng(int(start))
            t_f *= 1.0 + rng.uniform(-PERTURB_TF, PERTURB_TF)
            pts = pts + rng.uniform(-PERTURB_METRES, PERTURB_METRES, pts.shape)
        t_f = float(np.clip(t_f, *self.tf_bounds))
        return np.concatenate([pts.ravel(), [t_f]])


    def from_path(self, t_f: float, r: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The variables whose spline is nearest (least squares) to a path's positions
        ``r`` at equally spaced times over [0, ``t_f``], its t_f kept: a converted start."""
        t_f = float(np.clip(t_f, *self.tf_bounds))
        tables = self._sample_tables(len(r))
        rhs = np.asarray(r, float) - tables["G0"][0] - t_f * tables["G1"][0]
        pts = np.linalg.lstsq(tables["R"][0], rhs, rcond=None)[0]
        return np.concatenate([pts.ravel(), [t_f]])


def build(problem: Problem, control_points: int, boundary: str = "pv",
          n_samples: int | None = None, **options) -> Bspline:
    """The B-spline peer of ``problem`` with ``control_points`` per axis (``options``:
    ``aggregation``, ``objective_scale``; see :class:`Bspline`)."""
    return Bspline(problem, control_points, boundary, n_samples, **options)
