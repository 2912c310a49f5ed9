"""World poses of the stand's bodies from reduced states, and their shapes (for the viewers).

All hinges turn about -y (x horizontal, z up), so every rotation is a
quaternion about -y: (x, y, z, w) = (0, -sin(phi/2), 0, cos(phi/2)).
"""

from __future__ import annotations

import numpy as np

from reduced_model import ballbeam as bb
from reduced_model.params import StandParameters

BODIES = ("beam", "ball", "wheel", "lever")


def quaternion_about_minus_y(phi: np.ndarray) -> np.ndarray:
    phi = np.asarray(phi, dtype=float)
    q = np.zeros(phi.shape + (4,))
    q[..., 1] = -np.sin(phi / 2)
    q[..., 3] = np.cos(phi / 2)
    return q


def body_poses(params: StandParameters, z: np.ndarray, offset=(0.0, 0.0, 0.0)):
    """body -> (translation nsample x 3, quaternion nsample x 4 [x, y, z, w]) in the world."""
    z = np.atleast_2d(z)
    r, theta, alpha = z[:, 0], z[:, 2], z[:, 5]
    off = np.asarray(offset, dtype=float)
    n = len(r)
    zeros = np.zeros(n)
    A = bb.chute_tip(params, alpha)
    B = bb.crank_pin(params, theta)
    phi = np.arctan2(A[:, 1] - B[:, 1], A[:, 0] - B[:, 0])
    def vec(x, zz):
        return np.column_stack([x, zeros, zz]) + off
    return {
        "beam": (vec(zeros, zeros), quaternion_about_minus_y(alpha)),
        "ball": (vec(r * np.cos(alpha), r * np.sin(alpha)), quaternion_about_minus_y(alpha)),
        "wheel": (vec(np.full(n, params.L - params.d), np.full(n, -params.l)),
                  quaternion_about_minus_y(theta)),
        "lever": (vec(B[:, 0], B[:, 1]), quaternion_about_minus_y(phi - np.pi / 2)),
    }


def shapes(params: StandParameters) -> dict:
    """body -> (kind, centre in the body frame, full size x, y, z) of the drawn shape."""
    p = params
    return {
        "beam": ("box", (p.L / 2, 0.0, -(p.R + 0.005)), (p.L, 0.016, 0.01)),
        "ball": ("sphere", (0.0, 0.0, 0.0), (2 * p.R, 2 * p.R, 2 * p.R)),
        "wheel": ("cylinder_y", (0.0, 0.0, 0.0), (2.4 * p.d, 0.008, 2.4 * p.d)),
        "lever": ("box", (0.0, -0.01, p.l / 2), (0.006, 0.006, p.l)),
    }
