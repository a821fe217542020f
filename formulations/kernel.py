"""The compiled hot path: kinematics, inverse dynamics, node constraints and objective integrand.

One pass over (design, node) computes, per node, the Bezier kinematics, the
quaternion point-mass inverse dynamics (formulation steps 1-5), the 10 + K constraint
values and the objective integrand, and, on request, their exact derivatives with
respect to the 7 design variables (hand-written forward mode: every quantity carries a
7-vector tangent). It is compiled with numba because the problem is many tiny
per-node formulas: numpy's per-call overhead dominated (about 260 us per value
evaluation at N = 400 against about 15 us compiled). numba keeps the compiled code on
disk (``cache=True``): in ``__pycache__`` beside this file, or in the user's cache folder
where the install is read-only; an edit to this file (or a renamed package: the cache
names the module) recompiles it.

Kinematics at node n, axis i (H_k the Bezier operators, P_k/V_k their fixed parts):
    r = P_0 + t_f V_0 + t_f^2 A_0,   rdot = P_1/t_f + V_1 + t_f A_1,
    rddot = P_2/t_f^2 + V_2/t_f + A_2,   A_k = H_k[n, a0] a_0i + H_k[n, af] a_fi,
with design columns a_0i = x[2i], a_fi = x[2i + 1], t_f = x[6].
"""
from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit, types

#: Columns of the per-node output table of :func:`node_pass` (``want_nodes``).
NODE_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "V", "T", "L", "M",
               "CL", "CD", "D", "s", "fpx", "fpy", "fpz")
N_PERFORMANCE = 10
FUEL, PAPER = 0, 1
LOG_FLOOR, LOG_NAN, LOG_REAL = 0, 1, 2  # how PAPER's ln treats p <= 0
#: What LOG_NAN computes, named in a run's identity (runners.studies.identity): until this
#: rule, the nan mode still floored 0 < p < 1e-9 at 1e-9, so stored runs of it are re-run.
LOG_NAN_RULE = "ln(p) for p > 0 (no floor), -inf at p = 0, NaN below (MATLAB's real log)"
LIFT_EPS = 1e-9  # |f_perp| below this: no lift direction (formulation step 6)
V_FLOOR = 1e-12  # keeps x_w finite at a degenerate V = 0 (infeasible anyway)


@njit(cache=True, error_model="numpy")
def node_pass(x, fixed, h_acc, aircraft, limits, centres, radii, objective, log_floor,
              log_mode, want_grad, c, dc, integrand, dintegrand, want_nodes, nodes,
              reduce_max, c_max, dc_max):
    """Fill per-node constraints ``c`` (B, N, J) and objective ``integrand`` (B, N).

    Parameters
    ----------
    x : (B, 7) designs.
    fixed : (3, 2, N, 3) fixed kinematic parts: fixed[k, 0] = P_k, fixed[k, 1] = V_k.
    h_acc : (3, 2, N) acceleration columns of H_k: [k, 0] start, [k, 1] end.
    aircraft : (m, S, rho, g, cd1, cd2, cd3, v_stall, power_scale).
    limits : (z_min, z_max, T_min, T_max, V_max, M_min, M_max, s_max).
    centres, radii : spheres (K, 3) and radii + margin (K,).
    objective : FUEL or PAPER.
    log_floor, log_mode : PAPER's ln(p): LOG_FLOOR mode ln(max(p, log_floor)); LOG_NAN
        ln(p) for p > 0, -inf at 0 and NaN below (a non-real log as an evaluation
        failure), derivatives NaN there; LOG_REAL ln|p| (the real part of MATLAB's
        complex log), -inf at 0.
    dc, dintegrand : tangents (B, N, J, 7), (B, N, 7), written when ``want_grad``.
    nodes : (B, N, len(NODE_FIELDS)) written when ``want_nodes``.
    reduce_max : instead of the (B, N, J) table, ``c`` (B, 1, J) and ``dc`` (B, 1, J, 7)
        are one node's scratch and the pass keeps ``c_max`` (B, J), the max over the
        nodes, and ``dc_max`` (B, J, 7), its tangent at the first node attaining it (a NaN
        wins from its node on): numpy's ``max`` and ``argmax`` of the table, without
        writing the table's tangents (the gradient's main cost at N = 400).
    """
    m, S, rho, g = aircraft[0], aircraft[1], aircraft[2], aircraft[3]
    cd1, cd2, cd3, v_stall, pscale = aircraft[4], aircraft[5], aircraft[6], aircraft[7], aircraft[8]
    n_des, n_nodes = x.shape[0], fixed.shape[2]
    n_sph = centres.shape[0]
    r = np.empty(3)
    v = np.empty(3)
    a = np.empty(3)
    dr = np.zeros((3, 7))
    dv = np.zeros((3, 7))
    da = np.zeros((3, 7))
    xw = np.empty(3)
    dxw = np.empty((3, 7))
    fp = np.empty(3)
    dfp = np.empty((3, 7))
    dV = np.empty(7)
    dft = np.empty(7)
    dlift = np.empty(7)
    dT = np.empty(7)
    n_con = c.shape[2]
    took = np.zeros(n_con, dtype=np.bool_)  # reduce_max: this node is the new max of c_j
    for b in range(n_des):
        tf = x[b, 6]
        itf = 1.0 / tf
        itf2 = itf * itf
        for n in range(n_nodes):
            slot = 0 if reduce_max else n
            # --- kinematics
            for i in range(3):
                a0, af = x[b, 2 * i], x[b, 2 * i + 1]
                acc0 = h_acc[0, 0, n] * a0 + h_acc[0, 1, n] * af
                acc1 = h_acc[1, 0, n] * a0 + h_acc[1, 1, n] * af
                acc2 = h_acc[2, 0, n] * a0 + h_acc[2, 1, n] * af
                p0, v0 = fixed[0, 0, n, i], fixed[0, 1, n, i]
                p1, v1 = fixed[1, 0, n, i], fixed[1, 1, n, i]
                p2, v2 = fixed[2, 0, n, i], fixed[2, 1, n, i]
                r[i] = p0 + tf * v0 + tf * tf * acc0
                v[i] = p1 * itf + v1 + tf * acc1
                a[i] = p2 * itf2 + v2 * itf + acc2
                if want_grad:
                    dr[i, 2 * i] = tf * tf * h_acc[0, 0, n]
                    dr[i, 2 * i + 1] = tf * tf * h_acc[0, 1, n]
                    dr[i, 6] = v0 + 2.0 * tf * acc0
                    dv[i, 2 * i] = tf * h_acc[1, 0, n]
                    dv[i, 2 * i + 1] = tf * h_acc[1, 1, n]
                    dv[i, 6] = -p1 * itf2 + acc1
                    da[i, 2 * i] = h_acc[2, 0, n]
                    da[i, 2 * i + 1] = h_acc[2, 1, n]
                    da[i, 6] = -2.0 * p2 * itf2 * itf - v2 * itf2
            # --- inverse dynamics (formulation steps 1-5)
            V = max(math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), V_FLOOR)
            for i in range(3):
                xw[i] = v[i] / V
            f0, f1, f2 = a[0], a[1], a[2] - g  # f = rddot - g e_z (NED, z down)
            ft = f0 * xw[0] + f1 * xw[1] + f2 * xw[2]
            fp[0] = f0 - ft * xw[0]
            fp[1] = f1 - ft * xw[1]
            fp[2] = f2 - ft * xw[2]
            lift = math.sqrt(fp[0] * fp[0] + fp[1] * fp[1] + fp[2] * fp[2])
            L = m * lift
            M = lift / g
            qs = 0.5 * rho * S * V * V
            CL = L / qs
            CD = (cd1 * CL + cd2) * CL + cd3
            D = qs * CD
            T = m * ft + D
            s = -xw[2]  # = 2 (q1 q3 - q2 q4) = -R[2, 0] for the wind-axes R
            power = T * V
            p_ln = pscale * power
            if objective == FUEL:
                integrand[b, n] = p_ln
            elif log_mode != LOG_FLOOR and p_ln == 0.0:
                integrand[b, n] = -math.inf
            elif log_mode == LOG_NAN and p_ln < 0.0:
                integrand[b, n] = math.nan
            elif log_mode == LOG_REAL:
                integrand[b, n] = math.log(abs(p_ln))
            elif log_mode == LOG_NAN:  # p > 0 here: MATLAB's log, no floor below 1e-9
                integrand[b, n] = math.log(p_ln)
            else:
                integrand[b, n] = math.log(max(p_ln, log_floor))
            # --- constraints
            cb = c[b, slot]
            cb[0] = limits[0] - r[2]
            cb[1] = r[2] - limits[1]
            cb[2] = limits[2] - T
            cb[3] = T - limits[3]
            cb[4] = v_stall - V
            cb[5] = V - limits[4]
            cb[6] = limits[5] - M
            cb[7] = M - limits[6]
            cb[8] = -limits[7] - s
            cb[9] = s - limits[7]
            for k in range(n_sph):
                e0 = r[0] - centres[k, 0]
                e1 = r[1] - centres[k, 1]
                e2 = r[2] - centres[k, 2]
                cb[N_PERFORMANCE + k] = radii[k] - math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if want_nodes:
                q = nodes[b, n]
                for i in range(3):
                    q[i] = r[i]
                    q[3 + i] = v[i]
                    q[6 + i] = a[i]
                    q[17 + i] = fp[i]
                q[9], q[10], q[11], q[12] = V, T, L, M
                q[13], q[14], q[15], q[16] = CL, CD, D, s
            if reduce_max:
                for j in range(n_con):
                    cm = c_max[b, j]
                    took[j] = (n == 0 or cb[j] > cm
                               or (math.isnan(cb[j]) and not math.isnan(cm)))
                    if took[j]:
                        c_max[b, j] = cb[j]
            if not want_grad:
                continue
            # --- tangents (same steps, forward mode)
            for d in range(7):
                dV[d] = xw[0] * dv[0, d] + xw[1] * dv[1, d] + xw[2] * dv[2, d]
                for i in range(3):
                    dxw[i, d] = (dv[i, d] - xw[i] * dV[d]) / V
                dft[d] = (xw[0] * da[0, d] + xw[1] * da[1, d] + xw[2] * da[2, d]
                          + f0 * dxw[0, d] + f1 * dxw[1, d] + f2 * dxw[2, d])
                for i in range(3):
                    dfp[i, d] = da[i, d] - dft[d] * xw[i] - ft * dxw[i, d]
                if lift > LIFT_EPS:
                    dlift[d] = (fp[0] * dfp[0, d] + fp[1] * dfp[1, d] + fp[2] * dfp[2, d]) / lift
                else:
                    dlift[d] = 0.0  # a subgradient where there is no lift
                dqs = rho * S * V * dV[d]
                dCL = (m * dlift[d] - CL * dqs) / qs
                dD = dqs * CD + qs * (2.0 * cd1 * CL + cd2) * dCL
                dT[d] = m * dft[d] + dD
                dpower = dT[d] * V + T * dV[d]
                if objective == FUEL:
                    dintegrand[b, n, d] = pscale * dpower
                elif log_mode == LOG_NAN:
                    dintegrand[b, n, d] = dpower / power if p_ln > 0.0 else math.nan
                elif log_mode == LOG_REAL:
                    dintegrand[b, n, d] = dpower / power if p_ln != 0.0 else math.nan
                elif p_ln > log_floor:
                    dintegrand[b, n, d] = dpower / power
                else:
                    dintegrand[b, n, d] = 0.0
                dcb = dc[b, slot]
                dcb[0, d] = -dr[2, d]
                dcb[1, d] = dr[2, d]
                dcb[2, d] = -dT[d]
                dcb[3, d] = dT[d]
                dcb[4, d] = -dV[d]
                dcb[5, d] = dV[d]
                dcb[6, d] = -dlift[d] / g
                dcb[7, d] = dlift[d] / g
                dcb[8, d] = dxw[2, d]
                dcb[9, d] = -dxw[2, d]
            for k in range(n_sph):
                if reduce_max and not took[N_PERFORMANCE + k]:
                    continue  # only the max's node needs the tangent
                e0 = r[0] - centres[k, 0]
                e1 = r[1] - centres[k, 1]
                e2 = r[2] - centres[k, 2]
                dist = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                for d in range(7):
                    dc[b, slot, N_PERFORMANCE + k, d] = -(e0 * dr[0, d] + e1 * dr[1, d]
                                                          + e2 * dr[2, d]) / dist
            if reduce_max:
                for j in range(n_con):
                    if took[j]:
                        for d in range(7):
                            dc_max[b, j, d] = dc[b, 0, j, d]


@njit(cache=True)
def pad_between(c, dc, want_grad, pc, pdc):
    """Node constraints padded by their sample spacing (model.pad_between_nodes's rule).

    ``c`` (B, N, J), ``dc`` (B, N, J, D) its tangent (any width D); writes ``pc`` and, when
    ``want_grad``, ``pdc``: c_n - min(0, d_m) / 8 with d_m = c_{m+1} - 2 c_m + c_{m-1} and
    m = n clipped to 1..N-2 (an end node takes its neighbour's difference). N >= 3.
    """
    n_des, n_nodes, n_con = c.shape
    width = dc.shape[3]
    for b in range(n_des):
        for n in range(n_nodes):
            m = min(max(n, 1), n_nodes - 2)
            for j in range(n_con):
                d = c[b, m + 1, j] - 2.0 * c[b, m, j] + c[b, m - 1, j]
                concave = d < 0.0
                pc[b, n, j] = c[b, n, j] - d / 8.0 if concave else c[b, n, j]
                if want_grad:
                    for k in range(width):
                        g = dc[b, n, j, k]
                        if concave:
                            g -= (dc[b, m + 1, j, k] - 2.0 * dc[b, m, j, k]
                                  + dc[b, m - 1, j, k]) / 8.0
                        pdc[b, n, j, k] = g


@njit(cache=True)
def padded_max(c, dc, want_grad, c_max, dc_max):
    """The max over nodes of the padded constraints and its tangent, without the table.

    ``c`` (B, N, J), ``dc`` (B, N, J, D) as for :func:`pad_between`; writes ``c_max``
    (B, J), numpy's ``max`` over the padded nodes (a NaN wins), and, when ``want_grad``,
    ``dc_max`` (B, J, D), the padded tangent at the first node attaining it (numpy's
    ``argmax``): the same arithmetic as :func:`pad_between`, node by node, so the figures
    are those of padding the whole table and reducing it.
    """
    n_des, n_nodes, n_con = c.shape
    width = dc.shape[3]
    for b in range(n_des):
        for j in range(n_con):
            cm = 0.0
            at = 0
            for n in range(n_nodes):
                m = min(max(n, 1), n_nodes - 2)
                d = c[b, m + 1, j] - 2.0 * c[b, m, j] + c[b, m - 1, j]
                val = c[b, n, j] - d / 8.0 if d < 0.0 else c[b, n, j]
                if n == 0 or (not math.isnan(cm) and (math.isnan(val) or val > cm)):
                    cm = val
                    at = n
            c_max[b, j] = cm
            if want_grad:
                m = min(max(at, 1), n_nodes - 2)
                d = c[b, m + 1, j] - 2.0 * c[b, m, j] + c[b, m - 1, j]
                for k in range(width):
                    g = dc[b, at, j, k]
                    if d < 0.0:
                        g -= (dc[b, m + 1, j, k] - 2.0 * dc[b, m, j, k] + dc[b, m - 1, j, k]) / 8.0
                    dc_max[b, j, k] = g


# ----------------------------------------------------------------- the compiled program
#: The compiled program's signature (:func:`compiled_program`, and any function a compiled
#: solver such as :mod:`runners.backends.sqp_core` takes): ``f = fun(x, data, work, g, c,
#: A)`` returns the objective at ``x`` (n,) and writes its gradient ``g`` (n,), the
#: constraints ``c`` (m,), feasible where c >= 0, and their Jacobian ``A`` (m, n);
#: ``data`` holds the problem, ``work`` is the function's scratch. A first-class function
#: type: a compiled caller takes it as a pointer, so the caller's on-disk cache neither
#: names this module's code nor goes stale when it changes.
PROGRAM_SIGNATURE = types.float64(types.float64[::1], types.float64[::1], types.float64[::1],
                                  types.float64[::1], types.float64[::1], types.float64[:, ::1])
#: Slots of the header of a program's ``data`` (TrajectoryModel.program_data packs it).
PROGRAM_HEADER = ("n_nodes", "n_spheres", "objective", "log_floor", "log_mode", "padded",
                  "bounds_scaling", "layout")
PROGRAM_LAYOUT = 1.0  # bumped with any change of the packing below
#: The batch values' signature (:func:`compiled_values`): ``fun(X, data, F, C)`` writes
#: the objective ``F`` (B,) and the max-aggregated constraints ``C`` (B, m), feasible
#: where C <= 0, of the designs ``X`` (B, n), without derivatives; returns 0.
VALUES_SIGNATURE = types.float64(types.float64[:, ::1], types.float64[::1],
                                 types.float64[::1], types.float64[:, ::1])


@njit(cache=True)
def unpack_program(data):
    """The views of a program's ``data`` (:func:`_program` lists them)."""
    n_nodes, n_sph = int(data[0]), int(data[1])
    objective, log_floor, log_mode = int(data[2]), data[3], int(data[4])
    padded, scaled = data[5] != 0.0, data[6] != 0.0
    o = len(PROGRAM_HEADER)
    fixed = data[o:o + 18 * n_nodes].reshape((3, 2, n_nodes, 3))
    o += 18 * n_nodes
    h_acc = data[o:o + 6 * n_nodes].reshape((3, 2, n_nodes))
    o += 6 * n_nodes
    aircraft = data[o:o + 9]
    limits = data[o + 9:o + 17]
    o += 17
    centres = data[o:o + 3 * n_sph].reshape((n_sph, 3))
    radii = data[o + 3 * n_sph:o + 4 * n_sph]
    o += 4 * n_sph
    trap = data[o:o + n_nodes]
    o += n_nodes
    lo, hi, width = data[o:o + 7], data[o + 7:o + 14], data[o + 14:o + 21]
    return (n_nodes, n_sph, objective, log_floor, log_mode, padded, scaled, fixed, h_acc,
            aircraft, limits, centres, radii, trap, lo, hi, width)


def _program(x, data, work, g, c, A):
    """The polish problem of the realtime planner at one design, in one kernel pass.

    What :func:`runners.backends.realtime.polish` asks of the program's evaluator, with
    the max aggregation: the objective F (unscaled) and its gradient, c = -C_j (the
    max-aggregated constraints, padded by the node spacing when ``padded``) and its
    Jacobian. With ``bounds_scaling`` the variables are u = (x - L) / (U - L) and the
    design is clip(L + u (U - L), L, U), as that function's ``scaling = "bounds"``.
    ``data``: the header (:data:`PROGRAM_HEADER`), then fixed (3, 2, N, 3), h_acc (3, 2,
    N), aircraft (9), limits (8), centres (K, 3), radii (K), the trapezoidal weights over
    t_f (N), L, U and the widths (7 each); ``work``: c (N, J), dc (N, J, 7), the integrand
    (N) and its tangent (N, 7), c_max (J), dc_max (J, 7), the design (7).
    """
    (n_nodes, n_sph, objective, log_floor, log_mode, padded, scaled, fixed, h_acc,
     aircraft, limits, centres, radii, trap, lo, hi, width) = unpack_program(data)
    n_con = N_PERFORMANCE + n_sph
    rows = n_nodes if padded else 1  # unpadded: the fused max pass needs one node's scratch
    w = 0
    cn = work[w:w + rows * n_con].reshape((1, rows, n_con))
    w += n_nodes * n_con
    dcn = work[w:w + rows * n_con * 7].reshape((1, rows, n_con, 7))
    w += n_nodes * n_con * 7
    integ = work[w:w + n_nodes].reshape((1, n_nodes))
    w += n_nodes
    dinteg = work[w:w + 7 * n_nodes].reshape((1, n_nodes, 7))
    w += 7 * n_nodes
    c_max = work[w:w + n_con].reshape((1, n_con))
    w += n_con
    dc_max = work[w:w + 7 * n_con].reshape((1, n_con, 7))
    w += 7 * n_con
    xb = work[w:w + 7].reshape((1, 7))
    nodes = work[w + 7:w + 8].reshape((1, 1, 1))  # not asked for
    for i in range(7):
        xb[0, i] = min(max(lo[i] + x[i] * width[i], lo[i]), hi[i]) if scaled else x[i]
    if padded:  # the whole table, then its padded max and the tangent at the argmax
        node_pass(xb, fixed, h_acc, aircraft, limits, centres, radii, objective, log_floor,
                  log_mode, True, cn, dcn, integ, dinteg, False, nodes, False,
                  c_max[:, :1], dc_max)
        padded_max(cn, dcn, True, c_max, dc_max)
    else:
        node_pass(xb, fixed, h_acc, aircraft, limits, centres, radii, objective, log_floor,
                  log_mode, True, cn, dcn, integ, dinteg, False, nodes, True, c_max, dc_max)
    tf = xb[0, 6]
    mean = 0.0
    for n in range(n_nodes):
        mean += integ[0, n] * trap[n]
    for d in range(7):
        s = 0.0
        for n in range(n_nodes):
            s += dinteg[0, n, d] * trap[n]
        g[d] = tf * s
    g[6] += mean  # the node spacing t_f / (N - 1) depends on t_f
    for j in range(n_con):
        c[j] = -c_max[0, j]
        for d in range(7):
            A[j, d] = -dc_max[0, j, d]
    if scaled:
        for d in range(7):
            g[d] *= width[d]
            for j in range(n_con):
                A[j, d] *= width[d]
    return tf * mean


@functools.cache
def compiled_program():
    """:func:`_program` compiled to :data:`PROGRAM_SIGNATURE` (from numba's disk cache
    after the first time), on first use: importing the kernel stays as cheap as before."""
    return njit(PROGRAM_SIGNATURE, cache=True, error_model="numpy")(_program)


def _values(X, data, F, C):
    """The objective and the constraints C_j of :func:`_program` for a batch of designs in
    one kernel pass, without derivatives: what a compiled global stage
    (:mod:`runners.backends.de_kernel`) asks of a generation. One pass over the batch
    costs about a seventh of a pass per design at 8 nodes (the pass's scratch allocated
    once)."""
    (n_nodes, n_sph, objective, log_floor, log_mode, padded, scaled, fixed, h_acc,
     aircraft, limits, centres, radii, trap, lo, hi, width) = unpack_program(data)
    n_des, n_con = X.shape[0], N_PERFORMANCE + n_sph
    xb = np.empty((n_des, 7))
    for b in range(n_des):
        for i in range(7):
            xb[b, i] = min(max(lo[i] + X[b, i] * width[i], lo[i]), hi[i]) if scaled else X[b, i]
    cn = np.empty((n_des, n_nodes if padded else 1, n_con))
    integ = np.empty((n_des, n_nodes))
    dummy = np.zeros((1, 1, 1, 1))
    if padded:
        node_pass(xb, fixed, h_acc, aircraft, limits, centres, radii, objective, log_floor,
                  log_mode, False, cn, dummy, integ, dummy[0], False, dummy[0], False,
                  C[:, :1], dummy[0])
        padded_max(cn, dummy, False, C, dummy[0])
    else:
        node_pass(xb, fixed, h_acc, aircraft, limits, centres, radii, objective, log_floor,
                  log_mode, False, cn, dummy, integ, dummy[0], False, dummy[0], True, C,
                  dummy[0])
    for b in range(n_des):
        mean = 0.0
        for n in range(n_nodes):
            mean += integ[b, n] * trap[n]
        F[b] = xb[b, 6] * mean
    return 0.0


@functools.cache
def compiled_values():
    """:func:`_values` compiled to :data:`VALUES_SIGNATURE`, on first use."""
    return njit(VALUES_SIGNATURE, cache=True, error_model="numpy")(_values)
