"""Vectors of trigonometric polynomials (lists of three :class:`~.trigpoly.TrigPoly`)
and the numeric 3 x 3 rotations that act on them."""

from __future__ import annotations

import numpy as np

from .trigpoly import TrigPoly

#: Rotation-matrix entries and unit axes within this of 0 or +-1 are snapped to it, so
#: that the rounding of a quaternion's normalization (e.g. 2 * 0.7071...^2 - 1) does not
#: make an exactly planar chain look spatial. Moves an entry by at most 4 ulp.
SNAP = 4 * np.finfo(float).eps


def const(x) -> list:
    return [TrigPoly.constant(x[0]), TrigPoly.constant(x[1]), TrigPoly.constant(x[2])]


def combination(pairs) -> list:
    """sum s * v over the (number s, vector v) pairs."""
    return [TrigPoly.combination([(s, v[i]) for s, v in pairs]) for i in range(3)]


def add(a, b) -> list:
    return [a[i] + b[i] for i in range(3)]


def sub(a, b) -> list:
    return [a[i] - b[i] for i in range(3)]


def mat_vec(C: np.ndarray, v) -> list:
    """C v, C numeric."""
    return [TrigPoly.combination([(C[i, j], v[j]) for j in range(3) if C[i, j] != 0])
            for i in range(3)]


def dot_const(a: np.ndarray, v) -> TrigPoly:
    """a . v, a numeric."""
    return TrigPoly.combination([(a[i], v[i]) for i in range(3) if a[i] != 0])


def cross_const(a: np.ndarray, v) -> list:
    """a x v, a numeric."""
    return [TrigPoly.combination([(a[1], v[2]), (-a[2], v[1])]),
            TrigPoly.combination([(a[2], v[0]), (-a[0], v[2])]),
            TrigPoly.combination([(a[0], v[1]), (-a[1], v[0])])]


def cross(a, b) -> list:
    return [TrigPoly().accumulate_product(a[j], b[k]).accumulate_product(a[k], b[j], -1.0)
            .prune() for j, k in ((1, 2), (2, 0), (0, 1))]


def accumulate_dot(dst: TrigPoly, a, b, scale=1.0) -> TrigPoly:
    """dst += scale * a . b, unpruned."""
    for i in range(3):
        dst.accumulate_product(a[i], b[i], scale)
    return dst


def rotate(v, axis: np.ndarray, unit: int, sign: float) -> list:
    """R(axis, sign * phi) v for the hinge whose key unit is `unit` (Rodrigues:
    a (a.v) + cos(psi) v_perp + sin(psi) a x v, with cos and sin as exponentials)."""
    par = dot_const(axis, v)
    perp = [TrigPoly.combination([(1.0, v[i]), (-axis[i], par)]) for i in range(3)]
    axv = cross_const(axis, v)
    du = unit if sign > 0 else -unit
    out = []
    for i in range(3):
        up = TrigPoly.combination([(0.5, perp[i]), (-0.5j, axv[i])])   # coefficient of exp(+i psi)
        dn = TrigPoly.combination([(0.5, perp[i]), (0.5j, axv[i])])    # of exp(-i psi)
        out.append(TrigPoly().accumulate(par, axis[i]).accumulate(up.shifted(du, 0))
                   .accumulate(dn.shifted(-du, 0)).prune())
    return out


def snap(x: np.ndarray) -> np.ndarray:
    """`x` with the entries near 0 and +-1 snapped to them (see :data:`SNAP`)."""
    x = np.array(x, dtype=float)
    for target in (0.0, 1.0, -1.0):
        x[np.abs(x - target) <= SNAP] = target
    return x


def quat2mat(q) -> np.ndarray:
    """MuJoCo's mju_quat2Mat (unit quaternion w, x, y, z), snapped (see :data:`SNAP`)."""
    w, x, y, z = (float(c) for c in q)
    if w == 1.0 and x == 0.0 and y == 0.0 and z == 0.0:
        return np.eye(3)
    return snap(np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]]))
