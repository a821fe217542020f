"""Fixed parts of the node kinematics of a scenario (the design-independent data of the kernel).

A design is Xi = [a_x0, a_xf, a_y0, a_yf, a_z0, a_zf, t_f]. With the operators H_k of
:mod:`formulations.bezier` the kinematics at the nodes are, per axis,

    r     = P_0 + t_f V_0 + t_f^2 A_0
    rdot  = P_1 / t_f + V_1 + t_f A_1
    rddot = P_2 / t_f^2 + V_2 / t_f + A_2

where P_k = H_k[:, x0] x_0 + H_k[:, xf] x_f and V_k = H_k[:, v0] v_0 + H_k[:, vf] v_f are
fixed by the scenario and A_k = H_k[:, a0] a_0 + H_k[:, af] a_f carries the design (jerks
are zero). :class:`CurveData` precomputes P_k, V_k and the acceleration columns; the
per-design arithmetic lives in :mod:`formulations.kernel`.
"""
from __future__ import annotations

import numpy as np

from idto_study.formulations.bezier import node_operators
from idto_study.formulations.problem import Problem

N_DESIGN = 7
# Columns of H_k (paper Eq. 1 order x0, v0, a0, j0, xf, vf, af, jf).
_X0, _V0, _A0, _XF, _VF, _AF = 0, 1, 2, 4, 5, 6


def boundary_velocity(speed: float, gamma_deg: float, psi_deg: float) -> np.ndarray:
    """NED velocity from speed, flight-path angle and heading: V [cg cp, cg sp, -sg]."""
    g, p = np.radians(gamma_deg), np.radians(psi_deg)
    return speed * np.array([np.cos(g) * np.cos(p), np.cos(g) * np.sin(p), -np.sin(g)])


def end_states(problem: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(p0, v0, pf, vf): the curve's start and end positions and velocities (a replanning
    problem starts at its flown velocity; Exp 1-4 at the boundary state's)."""
    b = problem.boundary
    vf = boundary_velocity(b.speed, b.gamma_deg, b.psi_deg)
    sv = problem.scenario.start_velocity
    v0 = vf if sv is None else np.asarray(sv, float)
    return (np.asarray(problem.scenario.start, float), v0,
            np.asarray(problem.scenario.end, float), vf)


class CurveData:
    """Design-independent kinematic data of a scenario at its N nodes.

    Attributes
    ----------
    fixed : ndarray (3, 2, N, 3)
        ``fixed[k, 0]`` = P_k and ``fixed[k, 1]`` = V_k for derivative order k.
    h_acc : ndarray (3, 2, N)
        ``h_acc[k, 0]`` = H_k[:, a0], ``h_acc[k, 1]`` = H_k[:, af].
    """

    def __init__(self, problem: Problem) -> None:
        h = node_operators(problem.model.n_nodes)
        self.p0, self.v0, self.pf, self.vf = end_states(problem)
        self.fixed = np.ascontiguousarray(np.array([
            [hk[:, [_X0]] * self.p0 + hk[:, [_XF]] * self.pf,
             hk[:, [_V0]] * self.v0 + hk[:, [_VF]] * self.vf] for hk in h]))
        self.h_acc = np.ascontiguousarray(np.array([[hk[:, _A0], hk[:, _AF]] for hk in h]))
