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


FRAME_COLOR = (120, 120, 130)


def frame_shapes(params: StandParameters) -> dict:
    """The fixed frame in the world, (kind, centre, full size): hinge pin at O, its post,
    the wheel's axle and a base plate under both (drawn only; nothing here is simulated)."""
    p = params
    base_z = -(p.l + 1.2 * p.d) - 0.012
    wheel_x = p.L - p.d
    return {
        "hinge_O": ("cylinder_y", (0.0, 0.0, 0.0), (0.012, 0.03, 0.012)),
        "post": ("box", (0.0, 0.012, base_z / 2), (0.012, 0.006, -base_z)),
        "axle": ("cylinder_y", (wheel_x, 0.0, -p.l), (0.008, 0.03, 0.008)),
        "motor": ("box", (wheel_x, 0.03, (base_z - p.l) / 2), (0.04, 0.03, -p.l - base_z)),
        "base": ("box", ((wheel_x + 0.02 - 0.03) / 2, 0.015, base_z - 0.003),
                 (wheel_x + 0.02 + 0.03, 0.06, 0.006)),
    }


def stand_extent(params: StandParameters, *, alpha_max: float | None = None) -> tuple:
    """(x_min, x_max, z_min, z_max) in the world of everything drawn, for any state with
    |alpha| <= alpha_max (default: asin(d / L), the crank's full swing): the frame, the
    wheel disc, the chute and the ball on it, the lever between them."""
    p = params
    if alpha_max is None:
        alpha_max = float(np.arcsin(min(1.0, p.d / p.L)))
    frame = frame_shapes(p)
    xs, zs = [], []
    for kind, c, size in frame.values():
        xs += [c[0] - size[0] / 2, c[0] + size[0] / 2]
        zs += [c[2] - size[2] / 2, c[2] + size[2] / 2]
    wheel_r = shapes(p)["wheel"][2][0] / 2
    xs += [p.L - p.d - wheel_r, p.L - p.d + wheel_r]
    zs += [-p.l - wheel_r, -p.l + wheel_r]
    lift = p.L * np.sin(alpha_max) + 2 * p.R + 0.01   # chute tip raised, ball on top
    xs += [p.L + 0.01]
    zs += [-lift, lift]
    return min(xs), max(xs), min(zs), max(zs)
