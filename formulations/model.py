"""The IDTO trajectory model: design -> objective and constraints, batched, with exact gradients.

This is the one place the problem of the formulation page is written. Everything else
(the Drake program, the DE, the report) calls :class:`TrajectoryModel`.

Constraints per node, in the formulation's order (c <= 0 satisfied)::

    z_min, z_max, T_min, T_max, V_min, V_max, M_min, M_max, pitch_min, pitch_max, sphere_1..K

aggregated over the nodes by ``max`` (the paper, C_j = max_n c_jn), ``ks``
(Kreisselmeier-Steinhauser, a smooth upper bound of the max), ``segments`` (the max over
each of G contiguous node groups: J x G constraints) or ``nodes`` (no aggregation: J x N
constraints). Whatever the aggregation, feasibility is judged on the
max-aggregated C_j (formulation: max_j C_j <= zeta_C inside the bounds).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from idto_study.formulations import kernel
from idto_study.formulations.dynamics import Attitude, wind_attitude
from idto_study.formulations.kinematics import N_DESIGN, CurveData
from idto_study.formulations.objectives import get_objective
from idto_study.formulations.problem import DESIGN_NAMES, Problem

#: Version of what the model computes, part of every run's identity: bump it with any
#: change that alters a value the model returns, so stored runs are re-run, not reused.
MODEL_VERSION = "1"

PERFORMANCE_NAMES = ("z_min", "z_max", "T_min", "T_max", "V_min", "V_max",
                     "M_min", "M_max", "pitch_min", "pitch_max")
#: Floor inside ln() of the paper objective (formulation: keeps ln defined for T <= 0).
LOG_FLOOR = 1e-9
#: The 4.5 printed in Eq. 2, ln(T V SFC / (4.5 eta)) (Theron et al. 2018, Sec. 2.3, who
#: credit the expression to Phillips, Mechanics of Flight, 2004). The paper does not
#: define it; kept as printed. Where the log floor is inactive it only shifts F by
#: -t_f ln 4.5, a pull towards long flights (docs/formulation.md, "The constant 4.5").
EQ2_DIVISOR = 4.5


class DesignError(ValueError):
    """A design has the wrong shape, is not finite, or lies outside the bounds."""


@dataclass(frozen=True)
class Evaluation:
    """Model outputs for B designs.

    Attributes
    ----------
    objective : (B,)
    constraints : (B, m)
        The program's constraint vector (per the aggregation; m = J or J N).
    c_max : (B, J)
        Max-aggregated C_j, the feasibility judge.
    d_objective : (B, 7) or None
    d_constraints : (B, m, 7) or None
    """

    objective: np.ndarray
    constraints: np.ndarray
    c_max: np.ndarray
    d_objective: np.ndarray | None = None
    d_constraints: np.ndarray | None = None


@dataclass(frozen=True)
class Trajectory:
    """Every node quantity of one design (for reports, plots and tests).

    ``nodes`` maps each name of :data:`formulations.kernel.NODE_FIELDS` (x, y, z, vx, ...,
    V, T, L, M, CL, CD, D, s) to an (N,) array; ``r``, ``v``, ``a`` are (N, 3).
    """

    t: np.ndarray
    r: np.ndarray
    v: np.ndarray
    a: np.ndarray
    nodes: dict[str, np.ndarray]
    attitude: Attitude
    node_constraints: np.ndarray  # (N, J)

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.__dict__["nodes"][name]
        except KeyError:
            raise AttributeError(name) from None


class TrajectoryModel:
    """Objective and constraints of one planning problem as functions of the design.

    Parameters
    ----------
    problem : Problem
        Aircraft, limits, bounds, model options and scenario.
    """

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.curves = CurveData(problem)
        self.n_nodes = problem.model.n_nodes
        self.lower = np.asarray(problem.bounds.lower, float)
        self.upper = np.asarray(problem.bounds.upper, float)
        ac, lim = problem.aircraft, problem.limits
        spheres = problem.scenario.spheres
        self._centres = np.array([s.centre for s in spheres], float).reshape(-1, 3)
        self._radii = np.array([s.radius for s in spheres], float) + lim.sphere_margin
        paper = problem.model.objective == "paper"
        scale = ac.sfc / ((EQ2_DIVISOR if paper else 1.0) * ac.eta)
        self._objective_kind = kernel.PAPER if paper else kernel.FUEL
        # A registered objective: g(p) of the kernel's fuel-flow integrand (chain rule).
        obj = get_objective(problem.model.objective)
        self._added_objective = None if obj.compiled else obj
        self._aircraft = np.array([ac.mass, ac.wing_area, ac.rho, ac.g, ac.cd1, ac.cd2,
                                   ac.cd3, ac.v_stall, scale])
        self._limits = np.array([lim.z_min, lim.z_max, lim.thrust_min, lim.thrust_max,
                                 lim.speed_max, lim.load_min, lim.load_max,
                                 lim.pitch_sin_max])
        self.constraint_names = PERFORMANCE_NAMES + tuple(
            f"sphere_{k + 1}" for k in range(len(spheres)))
        self.n_constraints = len(self.constraint_names)
        # Trapezoidal weights for dt = t_f / (N - 1), divided by t_f.
        w = np.ones(self.n_nodes)
        w[[0, -1]] = 0.5
        self._trap = w / (self.n_nodes - 1)
        self._dummy = np.zeros((1, 1, 1, 1))
        self._log_mode = {"floor": kernel.LOG_FLOOR, "nan": kernel.LOG_NAN,
                          "real": kernel.LOG_REAL}[problem.model.log_domain]
        # Each lower/upper limit pair as (lower row, upper row, hi - lo): c_lower = -c_upper - width.
        self.limit_pairs = ((0, 1, lim.z_max - lim.z_min), (2, 3, lim.thrust_max - lim.thrust_min),
                            (4, 5, lim.speed_max - ac.v_stall), (6, 7, lim.load_max - lim.load_min),
                            (8, 9, 2.0 * lim.pitch_sin_max))

    @property
    def fuel_flow_scale(self) -> float:
        """``s`` of the objective's flow ``p = s T V``: sfc / eta (over 4.5 on Eq. 2)."""
        return float(self._aircraft[8])

    @property
    def node_weights(self) -> np.ndarray:
        """The trapezoidal weights of the nodes divided by t_f (``F = t_f w . g(p)``)."""
        return self._trap.copy()

    @functools.cached_property
    def _segment_nodes(self) -> np.ndarray:
        """Node indices of each group of the ``segments`` aggregation (equal sizes +-1), as
        a (G, L) table; a shorter group repeats its last node, which changes neither its
        max nor the first node that attains it. Built on first use (about 1 ms)."""
        groups = np.array_split(np.arange(self.n_nodes), min(self.problem.model.segments,
                                                             self.n_nodes))
        width = max(len(a) for a in groups)
        return np.array([np.pad(a, (0, width - len(a)), mode="edge") for a in groups])

    @property
    def program_constraint_names(self) -> tuple[str, ...]:
        """Names of the program's constraint vector (``name@node`` for ``nodes``)."""
        agg = self.problem.model.aggregation
        if agg == "nodes":
            return tuple(f"{j}@{n}" for j in self.constraint_names for n in range(self.n_nodes))
        if agg == "segments":
            return tuple(f"{j}@seg{g}" for j in self.constraint_names
                         for g in range(len(self._segment_nodes)))
        return self.constraint_names

    def two_sided_rows(self) -> tuple[np.ndarray, np.ndarray] | None:
        """For ``nodes``: the program rows as two-sided ones, (rows, lower bounds).

        Each limit pair (z, T, V, M, pitch) at a node is one row, c_upper, with
        -(hi - lo) <= c_upper <= 0 (the lower limit's row is c_lower = -c_upper - (hi -
        lo)); the sphere rows keep -inf <= c <= 0. The same constraints in 5 + K rows a
        node instead of 10 + K, so a solver's linear algebra (Ipopt's slacks) is smaller.
        None for the other aggregations.
        """
        if self.problem.model.aggregation != "nodes":
            return None
        n = self.n_nodes
        rows, lower = [], []
        for _, upper, width in self.limit_pairs:
            rows.append(np.arange(upper * n, (upper + 1) * n))
            lower.append(np.full(n, -width))
        for k in range(len(self._radii)):
            j = len(PERFORMANCE_NAMES) + k
            rows.append(np.arange(j * n, (j + 1) * n))
            lower.append(np.full(n, -np.inf))
        return np.concatenate(rows), np.concatenate(lower)

    # ------------------------------------------------------------------ inputs
    def check_design(self, design: np.ndarray, *, batch: bool = False) -> np.ndarray:
        """Validate a design (7,) or batch (B, 7): shape, finiteness and bounds.

        Raises
        ------
        DesignError
            Naming the offending component, its value and its bounds.
        """
        x = np.asarray(design, dtype=float)
        x2 = np.atleast_2d(x)
        if x2.ndim != 2 or x2.shape[1] != N_DESIGN or (not batch and x.ndim != 1):
            raise DesignError(f"a design has {N_DESIGN} values {list(DESIGN_NAMES)}; "
                              f"got shape {x.shape}")
        bad = ~np.isfinite(x2) | (x2 < self.lower) | (x2 > self.upper)
        if bad.any():
            b, j = map(int, np.argwhere(bad)[0])
            raise DesignError(f"design component {DESIGN_NAMES[j]} = {float(x2[b, j])!r} is outside "
                              f"its bounds [{self.lower[j]}, {self.upper[j]}]")
        return x

    # ----------------------------------------------------------------- hot path
    def evaluate(self, designs: np.ndarray, grad: bool = False) -> Evaluation:
        """Objective and constraints of B designs in one vectorised pass.

        Parameters
        ----------
        designs : ndarray, shape (B, 7) or (7,)
            Designs; not bounds-checked here (solvers may probe slightly outside).
        grad : bool
            Also return exact derivatives with respect to the 7 design variables.
        """
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(designs, float)))
        agg = self.problem.model.aggregation
        padded = self.problem.model.padding == "spacing"
        if agg == "max" and not padded:  # the kernel keeps the max and its tangent only
            c_max, dcons, integ, dinteg = self._max_pass(x, grad)
        elif agg == "max":  # the padded max and its tangent, without the padded table
            c, dc, integ, dinteg, *_ = self._node_pass(x, grad, nodes=False)
            c_max = np.empty((x.shape[0], c.shape[2]))
            dcons = np.empty((x.shape[0], c.shape[2], N_DESIGN)) if grad else self._dummy[0]
            kernel.padded_max(c, dc, grad, c_max, dcons)
        else:
            c, dc, integ, dinteg, *_ = self._node_pass(x, grad, nodes=False)
            if padded:
                c, dc = pad_between_nodes(c, dc if grad else None)
            c_max = c.max(axis=1)
        if self._added_objective is not None:
            if grad:
                dinteg = self._added_objective.derivative(integ)[..., None] * dinteg
            integ = self._added_objective.integrand(integ)
        tf = x[:, 6]
        mean = integ @ self._trap  # (B,): the trapezoidal integral divided by t_f
        obj = tf * mean
        if grad:
            d_obj = tf[:, None] * np.einsum("bnd,n->bd", dinteg, self._trap)
            d_obj[:, 6] += mean  # the node spacing t_f / (N - 1) depends on t_f
        b = x.shape[0]
        if agg == "max":
            cons = c_max
        elif agg == "ks":
            rho = self.problem.model.ks_rho
            e = np.exp(rho * (c - c_max[:, None, :]))
            sum_e = e.sum(axis=1)
            cons = c_max + np.log(sum_e) / rho
            if grad:
                dcons = np.einsum("bnj,bnjd->bjd", e / sum_e[:, None, :], dc)
        elif agg == "segments":  # constraint j of group g is entry j * G + g
            grouped = c[:, self._segment_nodes]  # (B, G, L, J)
            local = grouped.argmax(axis=2)  # (B, G, J): first active node within each group
            seg = np.take_along_axis(grouped, local[:, :, None, :], axis=2)[:, :, 0]
            cons = seg.transpose(0, 2, 1).reshape(b, -1)
            if grad:
                arg = self._segment_nodes[np.arange(len(self._segment_nodes))[None, :, None], local]
                dseg = np.take_along_axis(dc, arg[..., None], axis=1)  # (B, G, J, 7)
                dcons = dseg.transpose(0, 2, 1, 3).reshape(b, -1, N_DESIGN)
        else:  # "nodes": constraint j at node n is entry j * N + n
            cons = c.transpose(0, 2, 1).reshape(b, -1)
            if grad:
                dcons = dc.transpose(0, 2, 1, 3).reshape(b, -1, N_DESIGN)
        if not grad:
            return Evaluation(obj, cons, c_max)
        return Evaluation(obj, cons, c_max, d_obj, dcons)

    def _node_pass(self, x: np.ndarray, grad: bool, nodes: bool, reduce_max: bool = False):
        b, n, j = x.shape[0], self.n_nodes, self.n_constraints
        rows = 1 if reduce_max else n  # reduce_max: one node's scratch
        c = np.empty((b, rows, j))
        integ = np.empty((b, n))
        dc = np.empty((b, rows, j, N_DESIGN)) if grad else self._dummy
        dinteg = np.empty((b, n, N_DESIGN)) if grad else self._dummy[0]
        q = np.empty((b, n, len(kernel.NODE_FIELDS))) if nodes else self._dummy[0]
        c_max = np.empty((b, j)) if reduce_max else self._dummy[0, 0]
        dc_max = np.empty((b, j, N_DESIGN)) if reduce_max and grad else self._dummy[0]
        kernel.node_pass(x, self.curves.fixed, self.curves.h_acc, self._aircraft,
                         self._limits, self._centres, self._radii, self._objective_kind,
                         LOG_FLOOR, self._log_mode, grad, c, dc, integ, dinteg, nodes, q,
                         reduce_max, c_max, dc_max)
        return c, dc, integ, dinteg, q, c_max, dc_max

    def node_pass(self, x: np.ndarray, fixed: np.ndarray, h_acc: np.ndarray, grad: bool,
                  c: np.ndarray, dc: np.ndarray, integ: np.ndarray, dinteg: np.ndarray,
                  q: np.ndarray) -> None:
        """The kernel's per-node pass on other kinematic tables (``fixed``, ``h_acc``),
        this problem's aircraft, limits, spheres and objective: how
        :mod:`formulations.path` judges a path that is not this model's Bezier curve.
        A registered objective's g(p) is applied to ``integ`` (and its tangent)."""
        kernel.node_pass(x, fixed, h_acc, self._aircraft, self._limits, self._centres,
                         self._radii, self._objective_kind, LOG_FLOOR, self._log_mode, grad,
                         c, dc, integ, dinteg, True, q, False, self._dummy[0, 0], self._dummy[0])
        if self._added_objective is not None:
            if grad:
                dinteg[...] = self._added_objective.derivative(integ)[..., None] * dinteg
            integ[...] = self._added_objective.integrand(integ)

    def program_data(self, scaling: str = "none") -> tuple[np.ndarray, np.ndarray] | None:
        """``(data, work)`` of :func:`formulations.kernel.compiled_program` for this model.

        The compiled function computes what the program's evaluator gives the realtime
        polish (objective, -C_j and their derivatives), on the design (``scaling =
        "none"``) or the design scaled to the unit box (``"bounds"``). None where it
        cannot: an aggregation other than ``max``, or a registered objective, whose g(p)
        is Python. ``data`` is built once per model and scaling (shared, as models are:
        never write it; numba's signature takes no read-only array), ``work`` is new
        scratch for each call.
        """
        if self.problem.model.aggregation != "max" or self._added_objective is not None:
            return None
        if scaling not in ("none", "bounds"):
            raise ValueError(f"scaling = {scaling!r}: use 'none' or 'bounds'")
        packed = self.__dict__.setdefault("_program_data", {})
        if scaling not in packed:
            packed[scaling] = self._pack_program(scaling)
        data = packed[scaling]
        n, j = self.n_nodes, self.n_constraints
        return data, np.empty(n * j * (1 + N_DESIGN) + n * (1 + N_DESIGN) + j * (1 + N_DESIGN)
                              + N_DESIGN + 1)

    def _pack_program(self, scaling: str) -> np.ndarray:
        n, k = self.n_nodes, len(self._radii)
        header = {"n_nodes": n, "n_spheres": k, "objective": self._objective_kind,
                  "log_floor": LOG_FLOOR, "log_mode": self._log_mode,
                  "padded": self.problem.model.padding == "spacing",
                  "bounds_scaling": scaling == "bounds", "layout": kernel.PROGRAM_LAYOUT}
        width = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        data = np.concatenate([
            np.array([float(header[name]) for name in kernel.PROGRAM_HEADER]),
            self.curves.fixed.ravel(), self.curves.h_acc.ravel(), self._aircraft,
            self._limits, self._centres.ravel(), self._radii, self._trap, self.lower,
            self.upper, width])
        return data

    def _max_pass(self, x: np.ndarray, grad: bool):
        """(c_max, its tangent or None, integrand, its tangent) from the fused max pass."""
        _, _, integ, dinteg, _, c_max, dc_max = self._node_pass(x, grad, False, reduce_max=True)
        return c_max, dc_max if grad else None, integ, dinteg

    # ---------------------------------------------------------------- judgement
    def penalty(self, c_max: np.ndarray) -> np.ndarray:
        """DE penalty F_p = sum_j max(0, C_j)^2 (paper Eq. 9); rows of ``c_max`` are designs."""
        return np.square(np.maximum(c_max, 0.0)).sum(axis=-1)

    def in_bounds(self, designs: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(designs)
        return np.all((x >= self.lower) & (x <= self.upper), axis=-1)

    def feasible(self, designs: np.ndarray, c_max: np.ndarray) -> np.ndarray:
        """The formulation's test: inside [L, U] and max_j C_j <= zeta_C."""
        tol = self.problem.model.feasibility_tol
        return self.in_bounds(designs) & (np.atleast_2d(c_max).max(axis=-1) <= tol)

    # ------------------------------------------------------------------ outputs
    def trajectory(self, design: np.ndarray) -> Trajectory:
        """All node quantities (kinematics, dynamics, attitude, per-node c) of one design."""
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(design, float)))
        c, _, _, _, q, *_ = self._node_pass(x[:1], False, nodes=True)
        q = q[0]
        nodes = {name: q[:, i] for i, name in enumerate(kernel.NODE_FIELDS)}
        v = q[:, 3:6]
        x_w = v / np.linalg.norm(v, axis=1, keepdims=True)
        att = wind_attitude(x_w, q[:, 17:20])
        t = np.linspace(0.0, x[0, 6], self.n_nodes)
        return Trajectory(t, q[:, 0:3], v, q[:, 6:9], nodes, att, c[0])


def pad_between_nodes(c: np.ndarray, dc: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Node constraints (B, N, J) padded by what a curve can do between its nodes.

    Between two nodes a smooth c(t) exceeds the larger node value by at most |c''| h^2 / 8
    (its departure from the chord at mid-interval). The centred second difference
    d_n = c_{n+1} - 2 c_n + c_{n-1} estimates c'' h^2, so each node gets
    max(0, -d_n) / 8: only where c is concave can it peak between nodes (an end node
    takes its neighbour's). For a sphere passed at speed V this is the sagitta
    (V h)^2 / (8 d) of the chord between two nodes; for thrust riding its lower limit, the
    dip between nodes. Returns the padded table and its tangent (``dc`` (B, N, J, D), any
    width D: the peers pass their own variables). Compiled (:func:`kernel.pad_between`):
    numpy's temporaries cost 5 ms a gradient at N = 400, the loop 0.1 ms.
    """
    c = np.ascontiguousarray(c)
    out = np.empty_like(c)
    if dc is None:
        kernel.pad_between(c, np.zeros((1, 1, 1, 1)), False, out, np.zeros((1, 1, 1, 1)))
        return out, None
    dc = np.ascontiguousarray(dc)
    dout = np.empty_like(dc)
    kernel.pad_between(c, dc, True, out, dout)
    return out, dout


@functools.lru_cache(maxsize=64)
def model_for(problem: Problem) -> TrajectoryModel:
    """The model of ``problem``, built once per process and shared.

    Its tables (Bezier operators, node weights) depend on the problem alone, and a model
    keeps no state between evaluations, so a solve need not rebuild them (about 0.5 ms,
    a tenth of a real-time plan).
    """
    return TrajectoryModel(problem)


def warm_up(problem: Problem) -> None:
    """Load the compiled kernel (from numba's on-disk cache, or compile it) once.

    Call before timing anything: the first kernel call of a process pays the load
    (about 0.2-0.3 s from cache, several seconds on a cold cache), which is a process
    start-up cost, not part of any one planning call.
    """
    model = TrajectoryModel(problem.with_model(n_nodes=8))  # any problem: one compiled kernel
    x = (model.lower + model.upper) / 2
    model.evaluate(x, grad=True)
    model.evaluate(np.tile(x, (2, 1)))
    model.trajectory(x)
    # the padded path's own compiled loop (a first padded solve would pay seconds for it)
    TrajectoryModel(problem.with_model(n_nodes=8, padding="spacing")).evaluate(x, grad=True)
