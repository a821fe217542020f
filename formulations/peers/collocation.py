"""Direct collocation (Hermite-Simpson) of the IDTO mission: the field's usual transcription.

The same mission as the 7-variable Bezier design: the start and end states of the problem
(position and velocity, ``boundary="pv"``), the aircraft's limits, the sphere obstacles
and the objective, with a free final time, written as a Drake ``MathematicalProgram`` on
the point-mass model and solvable by any Drake NLP solver (Ipopt, SNOPT).

Variables and control
---------------------
``z = [t_f, r_0..r_{N-1}, v_0..v_{N-1}, u_0..u_{N-1}, u_{1/2}..u_{N-3/2}]`` (NED, z down):
position r and velocity v at N equally spaced knots (h = t_f / (N - 1)), and the
acceleration u = rddot at the knots and at the interval midpoints (the separated
Hermite-Simpson form's midpoint controls). The control is the acceleration, not
(thrust, C_L, bank): acceleration is a flat-output equivalent of those, since the
project's inverse dynamics map (v, u) to thrust, lift (C_L, load factor) and the
wind-axes attitude (bank, pitch) uniquely. So the model's constraints and fuel flow at a
sample are exactly :func:`formulations.path.evaluate_path` at (r, v, u) there: the project's
single source of truth, never re-implemented here. The dynamics then are the double
integrator rdot = v, vdot = u.

Transcription
-------------
On interval k (knots k, k+1; u_k, u_m = u_{k+1/2}, u_{k+1}) the Hermite-Simpson defects

    v_m = (v_k + v_{k+1}) / 2 + h (u_k - u_{k+1}) / 8
    r_{k+1} - r_k - h (v_k + 4 v_m + v_{k+1}) / 6 = 0
    v_{k+1} - v_k - h (u_k + 4 u_m + u_{k+1}) / 6 = 0

(bilinear in h and the knot values; Python constraints with exact gradients). For the
double integrator with the control held *quadratic* through (u_k, u_m, u_{k+1}), these
defects are exact: v is then the cubic, r the quartic that integrate that control, and
Simpson's rule integrates both exactly. That piecewise polynomial (r quartic, v cubic,
a quadratic on each interval; r, v, a continuous when the defects hold) is the
interpolant of this transcription: the model constraints c <= 0 are imposed on it at
every knot and every midpoint, with the midpoint state taken from it,

    r_m = (r_k + r_{k+1}) / 2 + h (v_k - v_{k+1}) / 8 + h^2 (u_k - 2 u_m + u_{k+1}) / 96,

(the cubic-Hermite midpoint plus the quartic's correction), and the fuel is Simpson's
rule over the knots and midpoints, h/6 sum_k (f_k + 4 f_m + f_{k+1}), its gradient exact
including the t_f dependence (through h and the midpoint states).

:meth:`Collocation.path` samples, on each interval, the quintic Hermite of (r, v, u) at
its two knots: when the defects hold this is that same quartic (the unique quintic
meeting six end conditions the quartic meets), and when they do not (a start) it still
passes through every knot state, so every path starts at (p0, v0) and ends at (pf, vf).

Chattering, and its cure (``problem.model.padding == "spacing"``)
-----------------------------------------------------------------
Unpadded, the constraints hold only at the samples, and two effects show in the dense
judge (:func:`formulations.audit.judge_path`): a path grazing a sphere cuts the chord
between two samples (about (V h / 2)^2 / (8 R) deep: 0.9 m at N = 20), and, the fuel
being nearly linear in thrust, the optimum chatters: many thrust profiles cost nearly
the same fuel, and the one the solver finds alternates between 0 and T_max from sample
to sample while its quadratic interpolant overshoots both limits in between (50 N on
Exp 3, at every knot count tried). That is the discrete problem's answer, not a bug.

Three options cure it, all on by default on a padded problem (and off on an unpadded
one, which keeps the plain transcription):

* Padding (the IDTO model's rule, :func:`formulations.model.pad_between_nodes`, called
  as is; :func:`pad_stencil` gets its exact weights from it): each sample of c is padded
  by max(0, -(c_{n+1} - 2 c_n + c_{n-1})) / 8, an end sample taking its neighbour's.
  ``pad_scope="interval"`` (default) pads each interval's samples, both knots included,
  as their own sequence, so every knot is constrained twice, with each side's
  curvature: on each interval c is (nearly) the quadratic-control polynomial's smooth
  function, so chord + sagitta at both ends of every sub-interval bounds it there (up
  to third-order terms), whereas a stencil straddling a knot (``"sequence"``: all
  samples in time order, one sequence per constraint, as the IDTO model pads its nodes)
  mixes two pieces across the jerk jump at the knot and let the thrust overshoot by
  0.01 N next to knots in our runs. A binding then reads only its interval's 22
  variables; with ``"sequence"`` the knot row also reads the previous interval's (34).
* ``check_points`` (default (0.25, 0.75) when padded): interior samples at those
  fractions of every interval, on the transcription's polynomial (below), constrained
  (and padded) like the midpoints; they quarter the spacing the padding extrapolates.
  They do not enter the fuel (Simpson over knots and midpoints).
* ``smoothing`` (default :data:`DEFAULT_SMOOTHING` = 1e-3 when padded): a convex
  quadratic cost, weight * sum ||u_{i+1} - u_i||^2 over the controls in time order
  (u_0, u_{1/2}, u_1, ...), that removes the near-degeneracy which lets the solver land
  on a chattering profile. Padding alone shrank the overshoot from 50 N to 10 N,
  padding and check points to 2 N (the profile still rippled at 250 N per interval);
  with the smoothing the thrust profile is smooth and the residual overshoot is of the
  order of 1e-3 N, at a judged-fuel cost of about 0.03 % (the weight is about 1e-5 of
  the fuel's cost in grams at the solution; the judged fuel, not the solver's
  objective, is what is compared).

Measured on Exp 3 fuel with these defaults (judged on 2000 samples of :meth:`path`):
two local optima of the padded program appear. One (t_f = 14.23 s, reached by SNOPT from
start 0 at N = 20 and at N = 40) is dense-feasible to 1.3e-3 N (N = 20) and 6.4e-4 m
(N = 40) at +0.01 to +0.03 % of the IDTO optimum's dense fuel (0.0163067 kg); the other
(t_f = 14.53 s at N = 20, 14.58 s at N = 40; Ipopt from every start, SNOPT from starts
1 and 2) is 0.07 to 0.08 % cheaper and keeps a T_max overshoot of 2.7e-2 N (N = 20) and
5.1e-3 N (N = 40) next to a knot: within 5e-2, not 1e-3. The residual is the padding's
third-order error where thrust rides T_max, not chattering.

Samples on an interval
----------------------
A sample at fraction s of interval k is linear in (r_k, v_k, u_k, u_m, r_{k+1},
v_{k+1}, u_{k+1}) with coefficients polynomial in h (:meth:`Collocation.sample_map`):
r the cubic Hermite of (r, h v) plus the quartic's correction
h^2 (u_k - 2 u_m + u_{k+1}) s^2 (1 - s)^2 / 6, v the cubic Hermite of (v, h u), a the
quadratic through (u_k, u_m, u_{k+1}); at s = 1/2 the midpoint above, at s = 0 and 1
the knots, and on the defect manifold exactly the transcription's polynomial.

:meth:`Collocation.flown` integrates rdot = v, vdot = u(t) forward from (p0, v0) with
``solve_ivp`` (DOP853, rtol 1e-10) and the control interpolant: ``hold="quadratic"`` (the
transcription's own, so the flight reproduces the path up to the integrator's error) or
``hold="linear"`` (piecewise linear through knots and midpoints, a cruder autopilot whose
end-state miss shows the transcription's sensitivity to the control interpolant). The
physical controls are not flown through :mod:`formulations.plant` here.

Program structure (for speed): one cost binding over all variables evaluates the model at
every constraint sample (knots, midpoints, check points) in one :func:`evaluate_path`
call and caches it (and so does a first constraint binding, t_f in its bounds with one
declared nonzero, for solvers that evaluate the constraints before the cost at a new
point); one constraint binding per interval (its variables :meth:`Collocation._local`:
defects, the model at knot k, the interval's interior samples, and with the interval pad
scope or for the last interval knot k + 1) reads that cache when its variables match it,
else evaluates its own samples; the padding is applied per binding from the cached raw
samples (cheap, and exact in its derivatives: the stencil weights times each
neighbour's chain-ruled derivatives). Thrust rows are divided by :data:`THRUST_SCALE` and
the cost is in grams (:data:`COST_SCALE`) to keep the solvers' scaling sane; neither
changes the feasible set or the minimiser (the padding commutes with the row scale).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import MathematicalProgram
from scipy.integrate import solve_ivp

from idto_study.formulations.kinematics import CurveData
from idto_study.formulations.model import TrajectoryModel, pad_between_nodes
from idto_study.formulations.path import evaluate_path
from idto_study.formulations.peers.base import BOUNDARY_CONDITIONS, PathSamples, PeerProgram
from idto_study.formulations.problem import Problem

__all__ = ["COST_SCALE", "DEFAULT_CHECK_POINTS", "DEFAULT_SMOOTHING", "PAD_SCOPES", "THRUST_SCALE",
           "Collocation", "build", "pad_stencil"]

#: The cost is the fuel times this (grams for the fuel objective).
COST_SCALE = 1e3
#: Thrust constraint rows (N) are divided by this in the program.
THRUST_SCALE = 100.0
#: Box bounds keeping the solvers in a sane region (not active at a sensible solution).
POSITION_PAD, SPEED_BOX, ACCEL_BOX = 500.0, 100.0, 80.0
#: Interior check samples (fractions of an interval, besides the midpoint) of a padded
#: problem by default.
DEFAULT_CHECK_POINTS: tuple[float, ...] = (0.25, 0.75)
#: Weight of the control-smoothness cost (COST_SCALE units per (m/s^2)^2 of the squared
#: differences of consecutive control samples) of a padded problem by default.
DEFAULT_SMOOTHING = 1e-3
#: How the padded samples are sequenced: ``"interval"`` (each interval's samples, its two
#: knots included, padded as their own sequence: a knot is constrained once per side,
#: with each side's curvature) or ``"sequence"`` (all samples in time order, one
#: sequence per constraint, as the IDTO model pads its nodes).
PAD_SCOPES = ("interval", "sequence")


class Collocation(PeerProgram):
    """Hermite-Simpson collocation of ``problem`` at ``knots`` knots (see the module).

    Attributes
    ----------
    n : int
        Knots N.
    idx_tf, idx_r, idx_v, idx_u, idx_um : int, (N, 3), (N, 3), (N, 3), (N-1, 3)
        Positions of the variables in ``z``.
    evaluations : int
        Calls into :func:`evaluate_path` from the callbacks.
    cache_hits : int
        Interval constraint evaluations served from the cost's batch evaluation.
    """

    formulation = "collocation"

    def __init__(self, problem: Problem, knots: int, boundary: str = "pv",
                 check_points: tuple[float, ...] | str | None = "auto",
                 smoothing: float | str = "auto", pad_scope: str = "interval") -> None:
        if boundary not in BOUNDARY_CONDITIONS:
            raise ValueError(f"boundary must be one of {BOUNDARY_CONDITIONS}")
        if boundary != "pv":
            raise NotImplementedError("collocation imposes position and velocity only ('pv')")
        if knots < 3:
            raise ValueError("knots must be >= 3")
        self.problem, self.size, self.boundary = problem, int(knots), boundary
        self.n = n = int(knots)
        self.evaluations = 0
        self.cache_hits = 0
        self.padded = problem.model.padding == "spacing"
        if pad_scope not in PAD_SCOPES:
            raise ValueError(f"pad_scope must be one of {PAD_SCOPES}")
        self.pad_scope = pad_scope
        if isinstance(check_points, str):
            if check_points != "auto":
                raise ValueError("check_points is 'auto', None or a tuple of fractions")
            check_points = DEFAULT_CHECK_POINTS if self.padded else ()
        extra = tuple(sorted({float(s) for s in (check_points or ())}))
        if any(not 0.0 < s < 1.0 or s == 0.5 for s in extra):
            raise ValueError("check points are fractions in (0, 1) other than 0.5")
        self.check_points = extra
        if isinstance(smoothing, str):
            if smoothing != "auto":
                raise ValueError("smoothing is 'auto' or a weight >= 0")
            smoothing = DEFAULT_SMOOTHING if self.padded else 0.0
        self.smoothing = float(smoothing)
        cd = CurveData(problem)
        self.p0, self.pf, self.v0, self.vf = cd.p0, cd.pf, cd.v0, cd.vf
        self.constraint_names = TrajectoryModel(problem).constraint_names
        self.n_con = j = len(self.constraint_names)
        self.row_scale = np.ones(j)
        self.row_scale[[self.constraint_names.index("T_min"),
                        self.constraint_names.index("T_max")]] = 1.0 / THRUST_SCALE
        self.tf_lower = float(problem.bounds.lower[6])
        self.tf_upper = float(problem.bounds.upper[6])
        self.n_vars = 1 + 9 * n + 3 * (n - 1)
        self.idx_tf = 0
        self.idx_r = 1 + np.arange(3 * n).reshape(n, 3)
        self.idx_v = self.idx_r + 3 * n
        self.idx_u = self.idx_v + 3 * n
        self.idx_um = 1 + 9 * n + np.arange(3 * (n - 1)).reshape(n - 1, 3)
        self._layout()
        self._cache: tuple[np.ndarray, _Batch] | None = None

        prog = self.prog = MathematicalProgram()
        z = self.variables = prog.NewContinuousVariables(self.n_vars, "z")
        lo, hi = self._box()
        prog.AddBoundingBoxConstraint(lo, hi, z)
        prog.AddCost(self._cost, z).evaluator().set_description("fuel (Simpson)")
        if self.smoothing > 0.0:
            ids = self._control_sequence()  # (S_u, 3) variable indices in time order
            dmat = np.zeros((ids.shape[0] - 1, ids.shape[0]))
            dmat[np.arange(ids.shape[0] - 1), np.arange(ids.shape[0] - 1)] = -1.0
            dmat[np.arange(ids.shape[0] - 1), np.arange(1, ids.shape[0])] = 1.0
            q = 2.0 * self.smoothing * np.kron(dmat.T @ dmat, np.eye(3))
            prog.AddQuadraticCost(q, np.zeros(q.shape[0]), z[ids.ravel()],
                                  is_convex=True).evaluator().set_description(
                "control smoothness")
        # Evaluated before the interval constraints: fills the batch cache (t_f in its
        # bounds once more, one nonzero declared, so the solvers see no dense row).
        trigger = prog.AddConstraint(self._trigger, [self.tf_lower], [self.tf_upper], z)
        trigger.evaluator().SetGradientSparsityPattern([(0, 0)])
        trigger.evaluator().set_description("t_f (batch model evaluation)")
        for k in range(n - 1):
            rows = 6 + len(self._rows_local[k]) * j
            lb = np.concatenate([np.zeros(6), np.full(rows - 6, -np.inf)])
            ub = np.zeros(rows)
            b = prog.AddConstraint(lambda x, k=k: self._interval(k, x), lb, ub,
                                   z[self._local(k)])
            b.evaluator().set_description(f"interval {k}: defects and model")

    # ------------------------------------------------------------------ layout
    def _layout(self) -> None:
        """The constraint samples in time order and each binding's plan.

        Sample n lies on interval ``self._s_int[n]`` at fraction ``self._s_frac[n]`` (a knot
        k < N-1 is interval k at 0, knot N-1 the last interval at 1); it depends on the
        z-indices ``self._s_deps[n]`` (the positions ``self._s_cols[n]`` of its
        interval's 22 locals: 9 for a knot, all 22 for an interior sample). Binding k
        holds the rows of knot k and of interval k's interior samples (and knot N-1 for
        the last); with padding a row depends on its stencil (the sample and its two
        neighbours, an end sample its neighbour's), so the binding's variables are the
        union of the stencil's dependencies."""
        n = self.n
        fr = np.array(sorted((0.5,) + self.check_points))
        self.fractions = fr
        p = fr.size
        self.per = per = p + 1  # samples per interval (its start knot and interior ones)
        s_count = self.n_samples = (n - 1) * per + 1
        s_int = np.repeat(np.arange(n - 1), per)
        s_frac = np.tile(np.concatenate([[0.0], fr]), n - 1)
        self._s_int = np.append(s_int, n - 2)
        self._s_frac = np.append(s_frac, 1.0)
        self._knot_sample = np.append(np.arange(n - 1) * per, s_count - 1)  # (N,)
        self._mid_sample = np.arange(n - 1) * per + 1 + int(np.flatnonzero(fr == 0.5)[0])
        locals22 = np.array([self._locals22(k) for k in range(n - 1)])  # (N-1, 22)
        self._s_locals = locals22[self._s_int]  # (S, 22)
        cols = []
        for nn in range(s_count):
            if self._s_frac[nn] == 0.0:
                cols.append(np.arange(1, 10))
            elif self._s_frac[nn] == 1.0:
                cols.append(np.arange(13, 22))
            else:
                cols.append(np.arange(22))
        self._s_cols = cols
        self._s_deps = [self._s_locals[nn, cols[nn]] for nn in range(s_count)]
        self._seq, self._rows_local, self._windows, self._plans, self._defect_pos = [], [], [], [], []
        for k in range(n - 1):
            first, last = k * per, (k + 1) * per  # knot k, knot k + 1
            rows = list(range(first, last)) + ([s_count - 1] if k == n - 2 else [])
            if not self.padded:
                seq, rows_local = np.array(rows), np.arange(len(rows))
            elif self.pad_scope == "interval":
                seq = np.arange(first, last + 1)
                rows_local = np.arange(seq.size)
            else:
                lo, hi = max(first - 1, 0), min(rows[-1] + 2, s_count)
                seq = np.arange(lo, hi)
                rows_local = np.array(rows) - lo
            members = [self._members(int(i), seq.size) for i in rows_local]
            deps = [locals22[k]] + [self._s_deps[seq[m]] for mem in members for _, m in mem]
            window = np.unique(np.concatenate(deps))
            plan = [(i, t, m, int(seq[m]), np.searchsorted(window, self._s_deps[seq[m]]))
                    for i, mem in enumerate(members) for t, m in mem]
            self._seq.append(seq)
            self._rows_local.append(rows_local)
            self._windows.append(window)
            self._plans.append(plan)
            self._defect_pos.append(np.searchsorted(window, locals22[k]))

    def _members(self, i: int, size: int) -> list[tuple[int, int]]:
        """(t, m): the positions m = centre - 1 + t in its local sequence (of ``size``)
        that row i depends on (itself alone unpadded)."""
        if not self.padded:
            return [(0, i)]
        c = min(max(i, 1), size - 2)
        return [(t, c - 1 + t) for t in range(3)]

    def _control_sequence(self) -> np.ndarray:
        """Variable indices (2N - 1, 3) of the controls in time order: u_0, u_1/2, u_1, ..."""
        seq = np.empty((2 * self.n - 1, 3), int)
        seq[0::2], seq[1::2] = self.idx_u, self.idx_um
        return seq

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        lim = self.problem.limits
        lo, hi = np.empty(self.n_vars), np.empty(self.n_vars)
        lo[0], hi[0] = self.tf_lower, self.tf_upper
        pts = np.vstack([self.p0, self.pf] + [s.centre for s in self.problem.scenario.spheres])
        rlo, rhi = pts.min(0) - POSITION_PAD, pts.max(0) + POSITION_PAD
        rlo[2], rhi[2] = max(rlo[2], lim.z_min - 1.0), min(rhi[2], lim.z_max + 1.0)
        lo[self.idx_r], hi[self.idx_r] = rlo, rhi
        lo[self.idx_v], hi[self.idx_v] = -SPEED_BOX, SPEED_BOX
        lo[self.idx_u], hi[self.idx_u] = -ACCEL_BOX, ACCEL_BOX
        lo[self.idx_um], hi[self.idx_um] = -ACCEL_BOX, ACCEL_BOX
        for i, val in ((self.idx_r[0], self.p0), (self.idx_v[0], self.v0),
                       (self.idx_r[n - 1], self.pf), (self.idx_v[n - 1], self.vf)):
            lo[i] = hi[i] = val
        return lo, hi

    def _locals22(self, k: int) -> np.ndarray:
        """The 22 variables of interval k: t_f, r_k, v_k, u_k, u_m, r_k1, v_k1, u_k1."""
        return np.concatenate([[self.idx_tf], self.idx_r[k], self.idx_v[k], self.idx_u[k],
                               self.idx_um[k], self.idx_r[k + 1], self.idx_v[k + 1],
                               self.idx_u[k + 1]])

    def _local(self, k: int) -> np.ndarray:
        """The variables of binding k (sorted z-indices): interval k's 22 unpadded; with
        padding also those of the previous interval's last interior sample (34 for
        k >= 1), which knot k's padding reads."""
        return self._windows[k]

    def unpack(self, z: np.ndarray):
        """(t_f, r (N,3), v (N,3), u (N,3), u_mid (N-1,3)) of ``z``."""
        z = np.asarray(z, float)
        return (float(z[0]), z[self.idx_r], z[self.idx_v], z[self.idx_u], z[self.idx_um])

    def pack(self, t_f, r, v, u, um) -> np.ndarray:
        z = np.empty(self.n_vars)
        z[0] = t_f
        z[self.idx_r], z[self.idx_v], z[self.idx_u], z[self.idx_um] = r, v, u, um
        return z

    # ------------------------------------------------------------------ samples
    @staticmethod
    def _mid(h, r0, v0, u0, um, r1, v1, u1):
        rm = 0.5 * (r0 + r1) + h * (v0 - v1) / 8.0 + h * h * (u0 - 2.0 * um + u1) / 96.0
        vm = 0.5 * (v0 + v1) + h * (u0 - u1) / 8.0
        return rm, vm

    @staticmethod
    def sample_map(s: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(A, dA/dh), each (len(s), 3, 7): the state (r, v, a) at fraction s of an
        interval as A @ (r0, v0, u0, u_m, r1, v1, u1) (see the module: the cubic Hermite
        plus the quartic's correction for r, the cubic Hermite of (v, u) for v, the
        quadratic control for a)."""
        s = np.asarray(s, float)
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        q = s**2 * (1 - s) ** 2 / 6.0
        l0, lm, l1 = 2 * s**2 - 3 * s + 1, 4 * s - 4 * s**2, 2 * s**2 - s
        z = np.zeros_like(s)
        a = np.stack([np.stack([h00, h * h10, q * h * h, -2 * q * h * h, h01, h * h11, q * h * h], -1),
                      np.stack([z, h00, h * h10, z, z, h01, h * h11], -1),
                      np.stack([z, z, l0, lm, z, z, l1], -1)], axis=1)
        da = np.stack([np.stack([z, h10, 2 * q * h, -4 * q * h, z, h11, 2 * q * h], -1),
                       np.stack([z, z, h10, z, z, z, h11], -1),
                       np.stack([z, z, z, z, z, z, z], -1)], axis=1)
        return a, da

    def _states(self, z: np.ndarray, samples: np.ndarray):
        """(X (S', 7, 3) the interval values, A, dA (S', 3, 7), states (S', 3, 3) rows
        r, v, a) at the constraint samples ``samples``."""
        h = float(z[0]) / (self.n - 1)
        loc = self._s_locals[samples][:, 1:]  # (S', 21)
        x = z[loc].reshape(-1, 7, 3)
        a, da = self.sample_map(self._s_frac[samples], h)
        return x, a, da, np.einsum("sri,sia->sra", a, x)

    def _samples(self, z: np.ndarray):
        """r, v, a at the 2N - 1 knots and midpoints: knots 0..N-1, then midpoints."""
        idx = np.concatenate([self._knot_sample, self._mid_sample])
        st = self._states(np.asarray(z, float), idx)[3]
        return st[:, 0], st[:, 1], st[:, 2]

    def _evaluate(self, r, v, a):
        self.evaluations += 1
        return evaluate_path(self.problem, r, v, a, grad=True)

    def _batch(self, z: np.ndarray, samples: np.ndarray) -> _Batch:
        """The model at the consecutive constraint samples ``samples`` of ``z``: row-scaled
        c (not padded) and each sample's derivatives with respect to its interval's 22
        locals."""
        x, a, da, st = self._states(z, samples)
        ev = self._evaluate(st[:, 0], st[:, 1], st[:, 2])
        dn = self.n - 1
        c = ev.c * self.row_scale
        dc4 = (ev.dc * self.row_scale[None, :, None]).reshape(len(samples), -1, 3, 3)
        dxa = np.einsum("sri,sia->sra", da, x)  # d state / dh
        dloc = np.empty(dc4.shape[:2] + (22,))
        dloc[..., 0] = np.einsum("sjra,sra->sj", dc4, dxa) / dn
        dloc[..., 1:] = np.einsum("sjra,sri->sjia", dc4, a).reshape(dc4.shape[:2] + (21,))
        di4 = ev.dintegrand.reshape(len(samples), 3, 3)
        diloc = np.empty((len(samples), 22))
        diloc[:, 0] = np.einsum("sra,sra->s", di4, dxa) / dn
        diloc[:, 1:] = np.einsum("sra,sri->sia", di4, a).reshape(-1, 21)
        return _Batch(int(samples[0]), c, dloc, ev.integrand, diloc)

    def _full(self, z: np.ndarray) -> _Batch:
        """The batch at every sample of ``z``, cached."""
        if self._cache is not None and np.array_equal(self._cache[0], z):
            return self._cache[1]
        b = self._batch(z, np.arange(self.n_samples))
        self._cache = (z.copy(), b)
        return b

    # ------------------------------------------------------------------ cost
    def fuel(self, z: np.ndarray, grad: bool = False):
        """Simpson's fuel (kg) of ``z`` over knots and midpoints and, with ``grad``, its
        exact gradient."""
        z = np.asarray(z, float)
        n = self.n
        h = float(z[0]) / (n - 1)
        b = self._full(z)
        idx = np.concatenate([self._knot_sample, self._mid_sample])
        w = np.concatenate([np.full(n, 2.0), np.full(n - 1, 4.0)])
        w[[0, n - 1]] = 1.0
        s = float(w @ b.integrand[idx])
        value = h / 6.0 * s
        if not grad:
            return value
        g = np.zeros(self.n_vars)
        np.add.at(g, self._s_locals[idx], (h / 6.0 * w)[:, None] * b.dintegrand[idx])
        g[0] += s / 6.0 / (n - 1)
        return value, g

    def _cost(self, x):
        if x.dtype != object:
            return COST_SCALE * self.fuel(x)
        xv = ExtractValue(x).ravel()
        val, g = self.fuel(xv, grad=True)
        return InitializeAutoDiff(np.array([COST_SCALE * val]),
                                  (COST_SCALE * g)[None, :] @ _input_gradient(x))[0, 0]

    def _trigger(self, x):
        if x.dtype != object:
            self.fuel(x)
            return np.array([x[0]])
        xv = ExtractValue(x).ravel()
        self.fuel(xv)  # fills the cache (or finds it filled)
        row = np.zeros((1, self.n_vars))
        row[0, 0] = 1.0
        return InitializeAutoDiff(xv[:1], row @ _input_gradient(x)).ravel()

    # ------------------------------------------------------------------ constraints
    def interval(self, k: int, xl: np.ndarray, grad: bool = False):
        """Rows of binding k at its variables ``xl`` (= z[_local(k)]): the six defects
        (= 0), then c (row-scaled, padded with padding, <= 0) at knot k, at the interval's
        interior samples in time order, and for the last interval at knot N-1; with
        ``grad`` also the (rows, len(xl)) Jacobian."""
        xl = np.asarray(xl, float)
        n, j = self.n, self.n_con
        window, seq, rows = self._windows[k], self._seq[k], self._rows_local[k]
        b = None
        if self._cache is not None:
            zc, bc = self._cache
            if np.array_equal(zc[window], xl):
                self.cache_hits += 1
                b = bc
        if b is None:
            z = np.zeros(self.n_vars)
            z[window] = xl
            b = self._batch(z, seq)
        c = b.c[seq - b.start]
        if self.padded:
            c, weights = pad_stencil(c)
        else:
            weights = np.ones(c.shape + (1,))  # only the sample itself is read
        loc = xl[self._defect_pos[k]]
        t_f = loc[0]
        r0, v0, u0, um, r1, v1, u1 = (loc[1 + 3 * i: 4 + 3 * i] for i in range(7))
        h = t_f / (n - 1)
        dr = r1 - r0 - h * (v0 + v1) / 2.0 - h * h * (u0 - u1) / 12.0
        dv = v1 - v0 - h * (u0 + 4.0 * um + u1) / 6.0
        out = np.concatenate([dr, dv, c[rows].ravel()])
        if not grad:
            return out
        jd = np.zeros((6, 22))
        eye = np.eye(3)
        T, R0, V0, U0, UM, R1, V1, U1 = 0, slice(1, 4), slice(4, 7), slice(7, 10), \
            slice(10, 13), slice(13, 16), slice(16, 19), slice(19, 22)
        dhdt = 1.0 / (n - 1)
        jd[0:3, R1], jd[0:3, R0] = eye, -eye
        jd[0:3, V0] = jd[0:3, V1] = -h / 2.0 * eye
        jd[0:3, U0], jd[0:3, U1] = -h * h / 12.0 * eye, h * h / 12.0 * eye
        jd[0:3, T] = (-(v0 + v1) / 2.0 - h * (u0 - u1) / 6.0) * dhdt
        jd[3:6, V1], jd[3:6, V0] = eye, -eye
        jd[3:6, U0] = jd[3:6, U1] = -h / 6.0 * eye
        jd[3:6, UM] = -4.0 * h / 6.0 * eye
        jd[3:6, T] = -(u0 + 4.0 * um + u1) / 6.0 * dhdt
        jac = np.zeros((out.size, window.size))
        jac[:6, self._defect_pos[k]] = jd
        for i, t, _m, mg, pos in self._plans[k]:
            wgt = weights[rows[i], :, t]
            jac[6 + i * j: 6 + (i + 1) * j, pos] += wgt[:, None] * b.dc[mg - b.start][:, self._s_cols[mg]]
        return out, jac

    def _interval(self, k: int, x):
        if x.dtype != object:
            return self.interval(k, x)
        xv = ExtractValue(x).ravel()
        val, jac = self.interval(k, xv, grad=True)
        return InitializeAutoDiff(val, jac @ ExtractGradient(x)).ravel()

    def constraints(self, z: np.ndarray) -> np.ndarray:
        """All binding rows at ``z`` (defects first per interval; model rows are
        ``c * row_scale``, padded with padding)."""
        z = np.asarray(z, float)
        return np.concatenate([self.interval(k, z[self._local(k)]) for k in range(self.n - 1)])

    def model_rows(self, z: np.ndarray) -> np.ndarray:
        """(rows, J) the program's model rows (row-scaled, padded with padding), binding
        by binding (knot k, interval k's interior samples, and with the interval pad scope
        knot k + 1 again)."""
        z = np.asarray(z, float)
        j = self.n_con
        return np.concatenate([self.interval(k, z[self._local(k)])[6:].reshape(-1, j)
                               for k in range(self.n - 1)])

    # ------------------------------------------------------------------ starts
    def initial_guess(self, start: int) -> np.ndarray:
        """Start 0: the cubic Hermite from (p0, v0) to (pf, vf) with t_f = distance /
        boundary speed (the straight line at that speed when the boundary velocities
        point along it, as in the paper's missions); u its acceleration (linear, so the
        defects hold exactly). Start k > 0: t_f scaled by U(0.8, 1.2) and the interior
        positions moved by three random modes sin(pi s) sin(m pi s) per axis (m = 1..3,
        zero with their slope at both ends; amplitudes N(0, 15 m) / m),
        with their exact derivatives, all from ``np.random.default_rng(k)``."""
        n = self.n
        speed = 0.5 * (np.linalg.norm(self.v0) + np.linalg.norm(self.vf))
        t_f = float(np.linalg.norm(self.pf - self.p0) / speed)
        amp = np.zeros((3, 3))
        if start:
            rng = np.random.default_rng(start)
            t_f *= rng.uniform(0.8, 1.2)
            amp = rng.normal(0.0, 15.0, size=(3, 3)) / np.arange(1, 4)[:, None]
        t_f = float(np.clip(t_f, self.tf_lower, self.tf_upper))
        s_k = np.linspace(0.0, 1.0, n)
        s_m = (np.arange(n - 1) + 0.5) / (n - 1)
        r, v, a = self._guess_at(s_k, t_f, amp)
        _, _, am = self._guess_at(s_m, t_f, amp)
        return self.pack(t_f, r, v, a, am)

    def _guess_at(self, s, t_f, amp):
        s = s[:, None]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
        p0, pf, m0, m1 = self.p0, self.pf, self.v0 * t_f, self.vf * t_f
        r = h00 * p0 + h10 * m0 + h01 * pf + h11 * m1
        v = (d00 * p0 + d10 * m0 + d01 * pf + d11 * m1) / t_f
        a = (e00 * p0 + e10 * m0 + e01 * pf + e11 * m1) / t_f**2
        # modes sin(pi s) sin(m pi s): zero with their slope at both ends
        p, sp, cp = np.pi, np.sin(np.pi * s), np.cos(np.pi * s)
        for i in range(amp.shape[0]):
            m = i + 1
            sm, cm = np.sin(m * p * s), np.cos(m * p * s)
            r = r + sp * sm * amp[i]
            v = v + p * (cp * sm + m * sp * cm) * amp[i] / t_f
            a = a + p * p * (2 * m * cp * cm - (1 + m * m) * sp * sm) * amp[i] / t_f**2
        return r, v, a

    # ------------------------------------------------------------------ paths
    def _interp(self, z, t):
        """The transcription's piecewise polynomial (r quartic, v cubic, a quadratic) at
        times ``t`` (clipped to [0, t_f])."""
        t_f, r, v, u, um = self.unpack(z)
        n = self.n
        h = t_f / (n - 1)
        t = np.clip(np.asarray(t, float), 0.0, t_f)
        k = np.minimum((t / h).astype(int), n - 2)
        s = ((t - k * h) / h)[:, None]
        u0, umid, u1 = u[k], um[k], u[k + 1]
        a = u0 * (2 * s**2 - 3 * s + 1) + umid * (4 * s - 4 * s**2) + u1 * (2 * s**2 - s)
        vel = v[k] + h * (u0 * (2 * s**3 / 3 - 1.5 * s**2 + s) + umid * (2 * s**2 - 4 * s**3 / 3)
                          + u1 * (2 * s**3 / 3 - s**2 / 2))
        pos = r[k] + h * s * v[k] + h * h * (u0 * (s**4 / 6 - s**3 / 2 + s**2 / 2)
                                            + umid * (2 * s**3 / 3 - s**4 / 3)
                                            + u1 * (s**4 / 6 - s**3 / 6))
        return pos, vel, a

    def path(self, z: np.ndarray, samples: int) -> PathSamples:
        """The transcription's path at ``samples`` equally spaced times over [0, t_f]:
        on each interval the quintic Hermite of (r, v, u) at its two knots. When the
        defects hold it *is* the quartic that the quadratic control integrates to (the
        quartic meets those six end conditions and the quintic Hermite is unique), so it
        equals :meth:`flown`; when they do not (a start, an unconverged iterate) it is
        still C2 and passes through every knot state, so it starts at (p0, v0) and ends
        at (pf, vf)."""
        z = np.asarray(z, float)
        t_f, r, v, u, _ = self.unpack(z)
        n = self.n
        h = t_f / (n - 1)
        t = np.linspace(0.0, t_f, int(samples))
        k = np.minimum((t / h).astype(int), n - 2)
        s = np.clip((t - k * h) / h, 0.0, 1.0)
        vals = (r[k], h * v[k], h * h * u[k], h * h * u[k + 1], h * v[k + 1], r[k + 1])
        out = []
        for d in range(3):
            basis = [np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(c, d))
                     if d else np.polynomial.polynomial.polyval(s, c) for c in _QUINTIC]
            out.append(sum(b[:, None] * q for b, q in zip(basis, vals)) / h**d)
        return PathSamples(t_f, *out)

    def control(self, z: np.ndarray, t: np.ndarray, hold: str = "quadratic") -> np.ndarray:
        """The acceleration command at times ``t``: quadratic through (u_k, u_m, u_k+1)
        on each interval, or piecewise linear through knots and midpoints."""
        if hold == "quadratic":
            return self._interp(z, np.atleast_1d(t))[2]
        if hold != "linear":
            raise ValueError("hold is 'quadratic' or 'linear'")
        t_f, _, _, u, um = self.unpack(z)
        tt = np.linspace(0.0, t_f, 2 * self.n - 1)
        uu = np.empty((2 * self.n - 1, 3))
        uu[0::2], uu[1::2] = u, um
        t = np.atleast_1d(np.asarray(t, float))
        return np.stack([np.interp(t, tt, uu[:, i]) for i in range(3)], axis=1)

    def flown(self, z: np.ndarray, samples: int, hold: str = "quadratic") -> PathSamples:
        """The acceleration commands flown forward, rdot = v, vdot = u(t), from (p0, v0)
        (solve_ivp DOP853, rtol 1e-10, atol 1e-9, one interval or half-interval at a time
        so the integrator never steps over a kink of u), sampled at ``samples`` equally
        spaced times over [0, t_f]."""
        z = np.asarray(z, float)
        t_f = float(z[0])
        n = self.n
        t_s = np.linspace(0.0, t_f, int(samples))
        step = t_f / (n - 1) / (2 if hold == "linear" else 1)
        edges = np.linspace(0.0, t_f, int(round(t_f / step)) + 1)

        def rhs(t, y):
            return np.concatenate([y[3:], self.control(z, t, hold)[0]])

        y = np.concatenate([self.p0, self.v0])
        out = np.empty((t_s.size, 6))
        for a0, a1 in zip(edges[:-1], edges[1:]):
            sol = solve_ivp(rhs, (a0, a1), y, method="DOP853", rtol=1e-10, atol=1e-9,
                            dense_output=True)
            inside = (t_s >= a0) & ((t_s < a1) | (a1 == edges[-1]))
            if inside.any():
                out[inside] = sol.sol(t_s[inside]).T
            y = sol.y[:, -1]
        return PathSamples(t_f, out[:, :3], out[:, 3:], self.control(z, t_s, hold))


#: Quintic Hermite basis on [0, 1] (coefficients of s^0..s^5) for r0, r0', r0'', r1'',
#: r1', r1 (derivatives in s).
_QUINTIC = tuple(np.array(c, float) for c in (
    (1, 0, 0, -10, 15, -6), (0, 1, 0, -6, 8, -3), (0, 0, 0.5, -1.5, 1.5, -0.5),
    (0, 0, 0, 0.5, -1, 0.5), (0, 0, 0, -4, 7, -3), (0, 0, 0, 10, -15, 6)))


@dataclass(frozen=True)
class _Batch:
    """The model at consecutive constraint samples start, start + 1, ...: row-scaled c
    (S', J), unpadded; dc (S', J, 22) and the integrand and its (S', 22) derivatives,
    with respect to each sample's interval's 22 locals."""

    start: int
    c: np.ndarray
    dc: np.ndarray
    integrand: np.ndarray
    dintegrand: np.ndarray


def pad_stencil(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples c (S, J) in time order padded by :func:`formulations.model.pad_between_nodes`
    (the project's rule, called as is), and its exact linear weights (S, J, 3):
    padded[n] = sum_t weights[n, :, t] * c[m_t] over the stencil m_t = centre(n) - 1 + t,
    centre(n) = clip(n, 1, S - 2) (an end sample takes its neighbour's stencil).

    The padding is piecewise linear in c (the concavity mask fixed), so its derivative
    is those weights; they come from ``pad_between_nodes`` itself, by passing as tangent
    the indicator of each sample in a column m mod 3 (every stencil is three consecutive
    samples, so the three columns never mix)."""
    s, j = c.shape
    ind = np.zeros((1, s, j, 3))
    ind[0, np.arange(s), :, np.arange(s) % 3] = 1.0
    out, tan = pad_between_nodes(c[None], ind)
    centre = np.clip(np.arange(s), 1, s - 2)
    cols = (centre[:, None] - 1 + np.arange(3)[None, :]) % 3  # (S, 3)
    weights = np.take_along_axis(tan[0], np.broadcast_to(cols[:, None, :], (s, j, 3)), axis=2)
    return out[0], weights


def _input_gradient(x) -> np.ndarray:
    """dx/d(solver's variables) of an AutoDiff input: the identity when the derivatives
    are the unit vectors (Drake's solvers pass x that way; spot-checked), else extracted
    (ExtractGradient of ~1000 dense derivatives costs ~15 ms, too much per call)."""
    n = x.size
    if n < 64:
        return ExtractGradient(x)
    flat = x.ravel()
    for i in {0, n // 2, n - 1}:
        d = flat[i].derivatives()
        if d.size != n or d[i] != 1.0 or np.count_nonzero(d) != 1:
            return ExtractGradient(x)
    return _Identity(n)


class _Identity:
    """A lazy identity: ``g @ I`` is ``g``."""

    __array_ufunc__ = None  # make numpy defer ``ndarray @ _Identity`` to __rmatmul__

    def __init__(self, n):
        self.n = n

    def __rmatmul__(self, g):
        return np.asarray(g)


def build(problem: Problem, knots: int, boundary: str = "pv",
          check_points: tuple[float, ...] | str | None = "auto",
          smoothing: float | str = "auto", pad_scope: str = "interval") -> Collocation:
    """The Hermite-Simpson collocation of ``problem`` at ``knots`` knots (options: see
    :class:`Collocation` and the module)."""
    return Collocation(problem, knots, boundary, check_points, smoothing, pad_scope)
