"""The tool a GNC engineer would pick instead: the mission in CasADi, solved by its Ipopt.

Two programs, each built once as CasADi SX expressions and solved by CasADi's bundled
Ipopt with the exact Hessian of the Lagrangian (CasADi's algorithmic differentiation):

* :func:`casadi_idto` -- the project's 7-variable IDTO problem (the Bezier design of
  :mod:`formulations.kinematics`), its node constraints aggregated per node (``nodes``:
  each limit pair at each node one two-sided row, as ``TrajectoryModel.two_sided_rows``)
  or by Kreisselmeier-Steinhauser (``ks``: one smooth row per constraint, the model's
  ``C_j = max_n c_jn + ln(sum_n exp(rho (c_jn - max_n c_jn))) / rho``).
* :func:`casadi_collocation` -- Hermite-Simpson direct collocation of the same mission:
  states r, v at K knots, the acceleration u (a flat stand-in for thrust, C_L and bank)
  at the knots and the interval midpoints, a free t_f, the model's constraints at knots
  and midpoints and the fuel integral by Simpson's rule.

The inverse dynamics are the kernel's (:mod:`formulations.kernel`), written again in
CasADi symbols: V = |v|, x_w = v / V, f = a - g e_z, f_t = f . x_w, f_perp = f - f_t x_w,
L = m |f_perp|, M = |f_perp| / g, qbar S = rho S V^2 / 2, C_L = L / (qbar S),
C_D = cd1 C_L^2 + cd2 C_L + cd3, D = qbar S C_D, T = m f_t + D, s = -x_w[2]; the raw
constraints (c <= 0) z_min, z_max, T_min, T_max, V_min, V_max, M_min, M_max, pitch_min,
pitch_max, sphere_k = (R_k + margin) - |r - c_k| and the fuel-flow integrand
T V sfc / eta. ``tests/test_peer_casadi.py`` holds them to the kernel at 1e-9.

CasADi's own objective is reported, but every solution is meant to be judged by the
project's dense judge (:func:`formulations.audit.audit` for a design,
:func:`formulations.audit.judge_path` on :meth:`CollocationSolution.path` samples).

CasADi is an optional dependency (the ``peers`` extra), imported only when a program is
built.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from idto_study.formulations import kernel
from idto_study.formulations.extras import install_hint
from idto_study.formulations.kinematics import N_DESIGN, CurveData
from idto_study.formulations.model import PERFORMANCE_NAMES
from idto_study.formulations.peers.base import PathSamples
from idto_study.formulations.problem import Problem

__all__ = ["AGGREGATIONS", "CasadiCollocation", "CasadiIdto", "Constants", "PHASES", "Program",
           "casadi_collocation", "casadi_idto", "casadi_module", "casadi_version", "node_model",
           "node_rows", "pad"]

AGGREGATIONS = ("ks", "nodes")
#: The phases of CasADi's ``solver.stats()`` reported in ``timings`` (wall seconds), plus
#: ``total`` (t_wall_total) and ``ipopt`` (total minus the phases: Ipopt's own work, its
#: linear algebra (MUMPS) above all).
PHASES = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
#: Ipopt statuses counted as converged.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Ipopt options of both programs (the project's converged setting: tol 1e-8; the other
#: tolerances at Ipopt's defaults, which are also the project's Ipopt backend defaults).
IPOPT_OPTIONS: dict[str, Any] = {"tol": 1e-8, "mu_strategy": "adaptive", "print_level": 0,
                                 "sb": "yes", "max_iter": 3000}


def _casadi():
    try:
        import casadi
    except ImportError:
        raise ImportError(f"CasADi peers need CasADi -- fix: {install_hint('peers')}") from None
    return casadi


def casadi_module():
    """The ``casadi`` module, or the ImportError that names the extra to install."""
    return _casadi()


def casadi_version() -> str:
    """The installed CasADi's version string."""
    return str(_casadi().CasadiMeta.version())


# --------------------------------------------------------------------------- the model
class Constants:
    """The problem's numbers as the kernel reads them (see ``TrajectoryModel.__init__``)."""

    def __init__(self, problem: Problem) -> None:
        opts = problem.model
        if opts.objective != "fuel":
            raise ValueError(f"the CasADi peers model the fuel objective only, not {opts.objective!r}")
        #: ``padding = "spacing"``: the per-sample constraints padded by the kernel's rule
        #: (:func:`pad`), as the Drake peers and the IDTO model pad theirs.
        self.padded = getattr(opts, "padding", "none") == "spacing"
        ac, lim = problem.aircraft, problem.limits
        self.m, self.S, self.rho, self.g = ac.mass, ac.wing_area, ac.rho, ac.g
        self.cd1, self.cd2, self.cd3, self.v_stall = ac.cd1, ac.cd2, ac.cd3, ac.v_stall
        self.scale = ac.sfc / ac.eta  # fuel flow = T V sfc / eta (kg/s)
        self.lim = lim
        spheres = problem.scenario.spheres
        self.centres = np.array([s.centre for s in spheres], float).reshape(-1, 3)
        self.radii = np.array([s.radius for s in spheres], float) + lim.sphere_margin
        self.n_constraints = len(PERFORMANCE_NAMES) + len(spheres)
        # (upper row, width hi - lo) of each limit pair: c_lower = -c_upper - width.
        self.pairs = ((1, lim.z_max - lim.z_min), (3, lim.thrust_max - lim.thrust_min),
                      (5, lim.speed_max - ac.v_stall), (7, lim.load_max - lim.load_min),
                      (9, 2.0 * lim.pitch_sin_max))


def node_model(ca, k: Constants, r, v, a):
    """Per-sample constraints (list of J column vectors) and fuel-flow integrand.

    ``r``, ``v``, ``a``: lists of 3 column vectors (one per NED axis), SX or DM.
    """
    V = ca.fmax(ca.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2), kernel.V_FLOOR)
    xw = [v[i] / V for i in range(3)]
    f = [a[0], a[1], a[2] - k.g]  # f = rddot - g e_z (NED, z down)
    ft = f[0] * xw[0] + f[1] * xw[1] + f[2] * xw[2]
    fp = [f[i] - ft * xw[i] for i in range(3)]
    lift = ca.sqrt(fp[0] ** 2 + fp[1] ** 2 + fp[2] ** 2)
    L = k.m * lift
    M = lift / k.g
    qs = 0.5 * k.rho * k.S * V * V
    CL = L / qs
    CD = (k.cd1 * CL + k.cd2) * CL + k.cd3
    D = qs * CD
    T = k.m * ft + D
    s = -xw[2]
    lim = k.lim
    c = [lim.z_min - r[2], r[2] - lim.z_max, lim.thrust_min - T, T - lim.thrust_max,
         k.v_stall - V, V - lim.speed_max, lim.load_min - M, M - lim.load_max,
         -lim.pitch_sin_max - s, s - lim.pitch_sin_max]
    for centre, radius in zip(k.centres, k.radii):
        e = [r[i] - float(centre[i]) for i in range(3)]
        # + 1e-12 m^2: a start through a centre (Exp 1's straight line) would otherwise
        # give Ipopt the infinite slope of sqrt at 0 (5e-14 m at the sphere's surface)
        c.append(float(radius) - ca.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + 1e-12))
    return c, k.scale * T * V


def pad(ca, c: list) -> list:
    """Each per-sample column padded by its sample spacing, the kernel's rule
    (:func:`formulations.kernel.pad_between`): c_n - min(0, d_m) / 8 with
    d_m = c_{m+1} - 2 c_m + c_{m-1} and m = n clipped to 1..S-2 (an end sample takes its
    neighbour's difference). The samples must be equally spaced in time."""
    out = []
    for cj in c:
        n = cj.shape[0]
        d = cj[2:] - 2 * cj[1:-1] + cj[:-2]  # (S - 2,): the interior samples' differences
        d = ca.vertcat(d[0], d, d[n - 3])
        out.append(cj - ca.fmin(0, d) / 8)
    return out


def node_rows(ca, k: Constants, c):
    """The per-sample constraints as program rows: g, lbg, ubg.

    Unpadded: each limit pair one two-sided row and each sphere one row (5 + K a sample).
    Padded: every constraint its own padded row (10 + K a sample), since a limit pair's
    lower side is padded where the upper side is convex, which one row cannot express.
    """
    if not k.padded:
        return _two_sided(ca, k, c)
    c = pad(ca, c)
    g = ca.vertcat(*c)
    return g, np.full(g.shape[0], -np.inf), np.zeros(g.shape[0])


def _two_sided(ca, k: Constants, c):
    """The per-sample constraints as two-sided rows (5 + K per sample): g, lbg, ubg."""
    n = c[0].shape[0]
    rows, lbg = [], []
    for upper, width in k.pairs:
        rows.append(c[upper])
        lbg.append(np.full(n, -width))
    for j in range(len(PERFORMANCE_NAMES), len(c)):
        rows.append(c[j])
        lbg.append(np.full(n, -np.inf))
    lbg = np.concatenate(lbg)
    return ca.vertcat(*rows), lbg, np.zeros(len(lbg))


def _ks(ca, cj, rho: float):
    """The model's KS aggregate of one constraint's column: max + ln(sum exp(rho (c - max))) / rho.
    The shift by the max is exact: its derivative cancels (d/dmax = 1 - sum e / sum e)."""
    top = ca.mmax(cj)
    return top + ca.log(ca.sum1(ca.exp(rho * (cj - top)))) / rho


def _stats(solver, wall: float) -> dict:
    st = solver.stats()
    timings = {p: float(st.get(f"t_wall_{p}", 0.0)) for p in PHASES}
    total = float(st.get("t_wall_total", wall))
    timings["total"] = total
    timings["ipopt"] = total - sum(timings[p] for p in PHASES)
    status = str(st.get("return_status", "unknown"))
    return dict(status=status, converged=status in CONVERGED, t_calc=wall,
                iterations=int(st.get("iter_count", -1)), n_fval=int(st.get("n_call_nlp_f", 0)),
                timings=timings)


class Program:
    """An NLP built once; one Ipopt instance per time limit (CasADi fixes options at build)."""

    name = "casadi"

    def _setup(self, nlp: dict, lbx, ubx, lbg, ubg, obj_scale: float, ipopt: dict | None) -> None:
        self._nlp, self.lbx, self.ubx = nlp, np.asarray(lbx, float), np.asarray(ubx, float)
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.obj_scale = float(obj_scale)
        self.ipopt_options = {**IPOPT_OPTIONS, **(ipopt or {})}
        self._solvers: dict[float, Any] = {}
        self.n_variables = int(nlp["x"].shape[0])
        self.n_rows = int(nlp["g"].shape[0])

    def solver(self, max_time: float):
        """The Ipopt solver with this wall-time limit (built on first use, then cached).

        The first build derives the exact Hessian and Jacobian (seconds for the 7-variable
        problem: ``t_build_solver``); a later time limit reuses those derivative functions
        (``hess_lag``, ``jac_g``, ``grad_f``) and only rebuilds the Ipopt interface."""
        key = float(max_time)
        if key not in self._solvers:
            ca = _casadi()
            t0 = time.perf_counter()
            opts = {f"ipopt.{k}": v for k, v in self.ipopt_options.items()}
            opts.update({"ipopt.max_wall_time": key, "ipopt.max_cpu_time": key, "print_time": False})
            if self._solvers:
                first = next(iter(self._solvers.values()))
                opts.update({"hess_lag": first.get_function("nlp_hess_l"),
                             "jac_g": first.get_function("nlp_jac_g"),
                             "grad_f": first.get_function("nlp_grad_f")})
            self._solvers[key] = ca.nlpsol(self.name, "ipopt", self._nlp, opts)
            self.t_build_solver = time.perf_counter() - t0
        return self._solvers[key]

    def _run(self, z0: np.ndarray, max_time: float) -> tuple[np.ndarray, dict]:
        solver = self.solver(max_time)
        t0 = time.perf_counter()
        sol = solver(x0=np.clip(z0, self.lbx, self.ubx), lbx=self.lbx, ubx=self.ubx,
                     lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t0
        out = _stats(solver, wall)
        out["objective"] = float(sol["f"]) / self.obj_scale
        z = np.clip(np.asarray(sol["x"], float).ravel(), self.lbx, self.ubx)
        return z, out


# ------------------------------------------------------------------------ IDTO (7 vars)
class CasadiIdto(Program):
    """The 7-variable IDTO problem in CasADi (see :func:`casadi_idto`).

    Attributes
    ----------
    model : casadi.Function
        x (7) -> (c (N, J) per-node constraints in the model's order, objective (kg),
        program rows g): the oracle for :class:`formulations.model.TrajectoryModel`.
    t_build : float
        Seconds to build the symbols and the NLP (excluding the Ipopt instance).
    """

    name = "casadi_idto"

    def __init__(self, problem: Problem, aggregation: str = "ks", ks_rho: float = 50.0,
                 obj_scale: float = 1.0, ipopt: dict | None = None) -> None:
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, not {aggregation!r}")
        ca = _casadi()
        t0 = time.perf_counter()
        self.problem, self.aggregation, self.ks_rho = problem, aggregation, float(ks_rho)
        k = Constants(problem)
        cd = CurveData(problem)
        n = problem.model.n_nodes
        x = ca.SX.sym("x", N_DESIGN)
        tf = x[6]
        r, v, a = [], [], []
        for i in range(3):
            a0, af = x[2 * i], x[2 * i + 1]
            acc = [ca.DM(cd.h_acc[j, 0]) * a0 + ca.DM(cd.h_acc[j, 1]) * af for j in range(3)]
            p = [ca.DM(cd.fixed[j, 0, :, i]) for j in range(3)]
            w = [ca.DM(cd.fixed[j, 1, :, i]) for j in range(3)]
            r.append(p[0] + tf * w[0] + tf * tf * acc[0])
            v.append(p[1] / tf + w[1] + tf * acc[1])
            a.append(p[2] / tf ** 2 + w[2] / tf + acc[2])
        c, integrand = node_model(ca, k, r, v, a)
        trap = np.ones(n)
        trap[[0, -1]] = 0.5
        fuel = tf * ca.dot(ca.DM(trap / (n - 1)), integrand)
        if aggregation == "ks":
            g = ca.vertcat(*[_ks(ca, cj, self.ks_rho) for cj in (pad(ca, c) if k.padded else c)])
            lbg, ubg = np.full(len(c), -np.inf), np.zeros(len(c))
        else:
            g, lbg, ubg = node_rows(ca, k, c)
        self.model = ca.Function("idto_model", [x], [ca.horzcat(*c), fuel, g],
                                 ["x"], ["c", "objective", "g"])
        nlp = {"x": x, "f": obj_scale * fuel, "g": g}
        self._setup(nlp, problem.bounds.lower, problem.bounds.upper, lbg, ubg, obj_scale, ipopt)
        self.t_build = time.perf_counter() - t0

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """CasADi's (per-node c (N, J), objective, program rows g) at design ``x``."""
        c, f, g = self.model(np.asarray(x, float))
        return np.asarray(c, float), float(f), np.asarray(g, float).ravel()

    def solve(self, x0: np.ndarray, max_time: float = 60.0) -> dict:
        """Solve from design ``x0`` (clipped into the bounds) within ``max_time`` wall seconds.

        Returns
        -------
        dict
            ``design`` (7,) (clipped into the bounds: Ipopt relaxes them by 1e-8),
            ``objective`` (CasADi's own, kg), ``status`` (Ipopt's return_status),
            ``converged``, ``t_calc`` (wall s of the solver call), ``iterations``,
            ``n_fval`` (nlp_f evaluations), ``timings`` {phase: wall s}.
        """
        z, out = self._run(np.asarray(x0, float), max_time)
        return {"design": z, **out}


def casadi_idto(problem: Problem, aggregation: str = "ks", ks_rho: float = 50.0,
                **options: Any) -> CasadiIdto:
    """The 7-variable IDTO problem as a CasADi NLP (built once), solved by Ipopt with the
    exact Hessian; ``aggregation`` ``"ks"`` (13 smooth rows) or ``"nodes"`` (5 + K two-sided
    rows a node). ``options``: ``obj_scale`` (Ipopt sees obj_scale * fuel), ``ipopt``
    (extra Ipopt options)."""
    return CasadiIdto(problem, aggregation, ks_rho, **options)


# ------------------------------------------------------------------- collocation (HS)
class CasadiCollocation(Program):
    """Hermite-Simpson direct collocation of the mission (see :func:`casadi_collocation`).

    Decision vector z = [t_f, R (K, 3), V (K, 3), U (2K - 1, 3)] (row-major), U[2k] at
    knot k and U[2k + 1] at the midpoint of interval k. Per interval, with h = t_f / (K - 1):
    r_m = (r_k + r_k+1) / 2 + h (v_k - v_k+1) / 8,  v_m = (v_k + v_k+1) / 2 + h (u_k - u_k+1) / 8,
    r_k+1 - r_k = h (v_k + 4 v_m + v_k+1) / 6,  v_k+1 - v_k = h (u_k + 4 u_m + u_k+1) / 6.
    The end positions and velocities are fixed by the variable bounds.

    The constraints hold at the knots and midpoints only. On Exp 3 fuel the solution's
    thrust chatters between T_min and T_max from one collocation point to the next, so
    the dense judge of :meth:`path` finds T_max exceeded between them (and at them too with
    the Hermite acceleration, whose midpoint value is (u_k + 4 u_m + u_k+1) / 6, not u_m).
    """

    name = "casadi_collocation"

    def __init__(self, problem: Problem, knots: int = 20, obj_scale: float = 1.0,
                 ipopt: dict | None = None, perturbation: float = 0.03) -> None:
        if knots < 3:
            raise ValueError("collocation needs at least 3 knots")
        ca = _casadi()
        t0 = time.perf_counter()
        self.problem, self.knots, self.perturbation = problem, int(knots), float(perturbation)
        k = Constants(problem)
        cd = CurveData(problem)
        self.p0, self.pf, self.v0, self.vf = cd.p0, cd.pf, cd.v0, cd.vf
        K, P = self.knots, 2 * self.knots - 1
        z = ca.SX.sym("z", 1 + 6 * K + 3 * P)
        tf = z[0]
        R = ca.reshape(z[1:1 + 3 * K], 3, K).T  # (K, 3): row-major layout of z
        Vk = ca.reshape(z[1 + 3 * K:1 + 6 * K], 3, K).T
        U = ca.reshape(z[1 + 6 * K:], 3, P).T
        h = tf / (K - 1)
        Uk, Um = U[0::2, :], U[1::2, :]
        r0, r1, v0, v1 = R[:-1, :], R[1:, :], Vk[:-1, :], Vk[1:, :]
        u0, u1 = Uk[:-1, :], Uk[1:, :]
        rm = 0.5 * (r0 + r1) + h / 8 * (v0 - v1)
        vm = 0.5 * (v0 + v1) + h / 8 * (u0 - u1)
        defects = ca.vertcat(ca.vec(r1 - r0 - h / 6 * (v0 + 4 * vm + v1)),
                             ca.vec(v1 - v0 - h / 6 * (u0 + 4 * Um + u1)))
        # All samples in time order: knot k at row 2k, midpoint k at row 2k + 1.
        rs = ca.SX.zeros(P, 3)
        vs = ca.SX.zeros(P, 3)
        rs[0::2, :], rs[1::2, :] = R, rm
        vs[0::2, :], vs[1::2, :] = Vk, vm
        c, integrand = node_model(ca, k, [rs[:, i] for i in range(3)],
                                   [vs[:, i] for i in range(3)], [U[:, i] for i in range(3)])
        simpson = np.full(P, 2.0)
        simpson[1::2] = 4.0
        simpson[[0, -1]] = 1.0
        fuel = h / 6 * ca.dot(ca.DM(simpson), integrand)
        gm, lbm, ubm = node_rows(ca, k, c)  # knots and midpoints: equally spaced (h / 2)
        g = ca.vertcat(defects, gm)
        lbg = np.concatenate([np.zeros(defects.shape[0]), lbm])
        ubg = np.concatenate([np.zeros(defects.shape[0]), ubm])
        lbx, ubx = np.full(z.shape[0], -np.inf), np.full(z.shape[0], np.inf)
        lo, hi = problem.bounds.lower[6], problem.bounds.upper[6]
        lbx[0], ubx[0] = lo, hi
        for vec, idx in ((self.p0, self._r_index(0)), (self.pf, self._r_index(K - 1)),
                         (self.v0, self._v_index(0)), (self.vf, self._v_index(K - 1))):
            lbx[idx] = ubx[idx] = vec
        self.model = ca.Function("collocation_model", [z], [ca.horzcat(*c), fuel, g],
                                 ["z"], ["c", "objective", "g"])
        self._setup({"x": z, "f": obj_scale * fuel, "g": g}, lbx, ubx, lbg, ubg, obj_scale, ipopt)
        self.t_build = time.perf_counter() - t0

    def _r_index(self, knot: int) -> np.ndarray:
        return 1 + 3 * knot + np.arange(3)

    def _v_index(self, knot: int) -> np.ndarray:
        return 1 + 3 * self.knots + 3 * knot + np.arange(3)

    def unpack(self, z: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(t_f, R (K, 3), V (K, 3), U (2K - 1, 3)) of a decision vector."""
        K = self.knots
        z = np.asarray(z, float)
        return (float(z[0]), z[1:1 + 3 * K].reshape(K, 3), z[1 + 3 * K:1 + 6 * K].reshape(K, 3),
                z[1 + 6 * K:].reshape(2 * K - 1, 3))

    def initial_guess(self, start: int) -> np.ndarray:
        """Start 0: the straight line from start to end at the boundary speed (u = 0, the end
        velocities at their fixed values); start k > 0: t_f scaled by U(0.8, 1.2) and the
        interior knot positions moved by N(0, (perturbation |pf - p0|)^2) per axis, drawn
        from ``np.random.default_rng(k)``; velocities the chord's over the new t_f."""
        K = self.knots
        chord = self.pf - self.p0
        dist = float(np.linalg.norm(chord))
        lo, hi = self.problem.bounds.lower[6], self.problem.bounds.upper[6]
        tf = float(np.clip(dist / self.problem.boundary.speed, lo, hi))
        s = np.linspace(0.0, 1.0, K)[:, None]
        R = self.p0 + s * chord
        if start > 0:
            rng = np.random.default_rng(start)
            tf = float(np.clip(tf * rng.uniform(0.8, 1.2), lo, hi))
            R[1:-1] += rng.normal(0.0, self.perturbation * dist, size=(K - 2, 3))
        Vk = np.tile(chord / tf, (K, 1))
        Vk[0], Vk[-1] = self.v0, self.vf
        U = np.zeros((2 * K - 1, 3))
        return np.concatenate([[tf], R.ravel(), Vk.ravel(), U.ravel()])

    def path(self, z: np.ndarray, samples: int, acceleration: str = "hermite") -> PathSamples:
        """The interpolant at ``samples`` equally spaced times over [0, t_f]: per interval the
        cubic Hermite position from (r, v) at its ends, v its derivative and a its second
        derivative (``acceleration="hermite"``), or a the quadratic through the collocated
        controls u_k, u_m, u_k+1 (``"control"``)."""
        tf, R, Vk, U = self.unpack(z)
        K = self.knots
        h = tf / (K - 1)
        t = np.linspace(0.0, tf, int(samples))
        idx = np.minimum((t / h).astype(int), K - 2)
        tau = (t / h - idx)[:, None]
        r0, r1, v0, v1 = R[idx], R[idx + 1], Vk[idx], Vk[idx + 1]
        t2, t3 = tau ** 2, tau ** 3
        r = ((2 * t3 - 3 * t2 + 1) * r0 + (t3 - 2 * t2 + tau) * h * v0 + (-2 * t3 + 3 * t2) * r1
             + (t3 - t2) * h * v1)
        v = ((6 * t2 - 6 * tau) * r0 + (3 * t2 - 4 * tau + 1) * h * v0 + (-6 * t2 + 6 * tau) * r1
             + (3 * t2 - 2 * tau) * h * v1) / h
        if acceleration == "hermite":
            a = ((12 * tau - 6) * r0 + (6 * tau - 4) * h * v0 + (6 - 12 * tau) * r1
                 + (6 * tau - 2) * h * v1) / h ** 2
        elif acceleration == "control":
            ua, um, ub = U[2 * idx], U[2 * idx + 1], U[2 * idx + 2]
            a = (2 * (tau - 0.5) * (tau - 1) * ua - 4 * tau * (tau - 1) * um
                 + 2 * tau * (tau - 0.5) * ub)
        else:
            raise ValueError(f"acceleration must be 'hermite' or 'control', not {acceleration!r}")
        return PathSamples(tf, r, v, a)

    def solve(self, start: int = 0, max_time: float = 60.0) -> dict:
        """Solve from :meth:`initial_guess` (``start``) within ``max_time`` wall seconds.

        Returns the keys of :meth:`CasadiIdto.solve` with ``design`` the decision vector z,
        plus ``t_f`` and ``path(samples, acceleration="hermite") -> PathSamples``.
        """
        z, out = self._run(self.initial_guess(start), max_time)
        return {"design": z, "t_f": float(z[0]), **out,
                "path": lambda samples, acceleration="hermite": self.path(z, samples, acceleration)}


def casadi_collocation(problem: Problem, knots: int = 20, **options: Any) -> CasadiCollocation:
    """Hermite-Simpson collocation of the mission with ``knots`` knots as a CasADi NLP
    (built once), solved by Ipopt with the exact Hessian. ``options``: ``obj_scale``,
    ``ipopt`` (extra Ipopt options), ``perturbation`` (of the starts k > 0)."""
    return CasadiCollocation(problem, knots, **options)
