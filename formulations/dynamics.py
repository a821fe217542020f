"""Wind-axes attitude of the quaternion point-mass model (formulation page, step 6).

Steps 1-5 (V, T, L, M, C_L, C_D) are in the compiled :mod:`formulations.kernel`, which
also returns x_w and f_perp per node; from those this module builds the rotation
R = [x_w y_w z_w] (body-to-NED), its scalar-first quaternion (q1 >= 0) and roll, pitch,
heading. The pitch term of constraint 7, s = 2 (q1 q3 - q2 q4), is
:attr:`Attitude.pitch_term`; the kernel uses its closed form s = -R[2, 0] = -zdot / V,
the same number for every orthonormal R (the tests check the identity to round-off),
whose derivative is then the exact derivative of s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idto_study.formulations.kernel import LIFT_EPS


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last (spatial) axis."""
    return np.einsum("...i,...i->...", a, b)


@dataclass(frozen=True)
class Attitude:
    """Wind-axes attitude at the nodes: R (..., 3, 3) body-to-NED, q (..., 4) scalar first."""

    R: np.ndarray
    quaternion: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    heading: np.ndarray

    @property
    def pitch_term(self) -> np.ndarray:
        """s = 2 (q1 q3 - q2 q4) of constraint 7, from the quaternion."""
        q = self.quaternion
        return 2.0 * (q[..., 0] * q[..., 2] - q[..., 1] * q[..., 3])


def wind_attitude(x_w: np.ndarray, f_perp: np.ndarray) -> Attitude:
    """Rotation R = [x_w y_w z_w], its quaternion (q1 >= 0) and roll/pitch/heading (ZYX).

    Parameters
    ----------
    x_w : ndarray (..., 3)
        Unit velocity direction.
    f_perp : ndarray (..., 3)
        Required specific force normal to x_w; lift acts along -z_w.
    """
    norm = np.sqrt(_dot(f_perp, f_perp))
    # Lift along -z_w; without lift, wings level: NED +z projected normal to x_w.
    down = np.zeros_like(x_w)
    down[..., 2] = 1.0
    level = down - x_w[..., 2:3] * x_w
    lifting = (norm > LIFT_EPS)[..., None]
    z_w = np.where(lifting, -f_perp, level)
    z_w = z_w / np.sqrt(_dot(z_w, z_w))[..., None]
    y_w = np.cross(z_w, x_w)
    R = np.stack([x_w, y_w, z_w], axis=-1)  # columns
    q = rotation_to_quaternion(R)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    heading = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return Attitude(R, q, roll, pitch, heading)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of rotation matrices R (..., 3, 3).

    Shepperd's method: take the largest of the four squared components for accuracy.
    """
    r = R
    tr = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    cand = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # Each branch: one component from the diagonal, the others from off-diagonal sums.
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    s1 = np.sqrt(np.maximum(1.0 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2], 1e-300)) * 2.0
    s2 = np.sqrt(np.maximum(1.0 - r[..., 0, 0] + r[..., 1, 1] - r[..., 2, 2], 1e-300)) * 2.0
    s3 = np.sqrt(np.maximum(1.0 - r[..., 0, 0] - r[..., 1, 1] + r[..., 2, 2], 1e-300)) * 2.0
    branches = [
        (0.25 * s0, (r[..., 2, 1] - r[..., 1, 2]) / s0, (r[..., 0, 2] - r[..., 2, 0]) / s0,
         (r[..., 1, 0] - r[..., 0, 1]) / s0),
        ((r[..., 2, 1] - r[..., 1, 2]) / s1, 0.25 * s1, (r[..., 0, 1] + r[..., 1, 0]) / s1,
         (r[..., 0, 2] + r[..., 2, 0]) / s1),
        ((r[..., 0, 2] - r[..., 2, 0]) / s2, (r[..., 0, 1] + r[..., 1, 0]) / s2, 0.25 * s2,
         (r[..., 1, 2] + r[..., 2, 1]) / s2),
        ((r[..., 1, 0] - r[..., 0, 1]) / s3, (r[..., 0, 2] + r[..., 2, 0]) / s3,
         (r[..., 1, 2] + r[..., 2, 1]) / s3, 0.25 * s3),
    ]
    for b, comps in enumerate(branches):
        sel = k == b
        for c in range(4):
            q[..., c] = np.where(sel, comps[c], q[..., c]) if b else comps[c]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q *= np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q
