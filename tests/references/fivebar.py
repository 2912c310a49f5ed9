r"""The five-bar manipulator in minimal coordinates: an independent reference.

A plain helper module (not a test file), written from the mechanism's statement
alone (reduced_model/mechanisms/fivebar.py's docstring: the same plane, base joints, angles,
bodies and drives) and sharing no code with the engine: it imports nothing from
``reduced_model``. Parameters come in as a mapping of the field names.

Formulation (different from the engine's on purpose, so an error in either shows):

* Coordinates s = (theta1, theta4) only. The loop is solved in closed form, not by
  angles: P is the apex of the triangle B, D, P with |BP| = l2, |DP| = l3 on the
  left of B -> D (P above BD),

  .. math:: P = B + \alpha\,(D - B) + \beta\,(D - B)^\perp, \quad
            \alpha = \frac{l_2^2 - l_3^2 + d^2}{2 d^2}, \quad
            \beta = \sqrt{l_2^2/d^2 - \alpha^2}, \quad d = |D - B|,

  so theta2 and theta3 never appear; they are recovered only for comparison.
* Kinetic energy of each rod from the velocities of its two ends (a uniform rod
  with end velocities v0, v1 has T = m (v0^2 + v0.v1 + v1^2)/6); the proximal
  rods and rotors turn about fixed axes, (J0 + m l^2/3)/2 thetadot^2; the payload
  mp/2 |vP|^2. Potential: every rod's centre is the midpoint of its ends.
* Lagrange's equations of the second kind in s, derived by sympy from T(s, sdot)
  and Pi(s) with P(s) substituted:
  :math:`M(s)\ddot s = Q - \partial\Pi/\partial s + \partial T/\partial s
  - (\partial^2 T/\partial \dot s\,\partial s)\,\dot s`, with
  Q = (k2 i1 - b0 theta1_dot, k2 i2 - b0 theta4_dot), plus the two armature circuits
  La di/dt = e - Ra i - k1 thetadot.
* Integration: scipy's DOP853 at rtol 1e-13 (see :func:`simulate`).

State of the reference: y = (theta1, theta4, theta1_dot, theta4_dot, i1, i2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

NAMES = ("a", "l1", "l2", "l3", "l4", "m1", "m2", "m3", "m4", "mp", "J0", "b0", "La", "Ra",
         "k1", "k2", "g")
STATE = ("theta1", "theta4", "theta1_dot", "theta4_dot", "i1", "i2")


@dataclass(frozen=True)
class _Functions:
    terms: object       # (s, sd, p) -> [M00, M01, M11, h0, h1], h without Q (see rhs)
    point: object       # (s, p) -> (Bx, By, Dx, Dy, Px, Py)
    energy: object      # (s, sd, p) -> (T, Pi)


@lru_cache(maxsize=None)
def _functions() -> _Functions:
    p = {n: sp.Symbol(n, real=True) for n in NAMES}
    t1, t4, w1, w4 = sp.symbols("t1 t4 w1 w4", real=True)
    s, sd = sp.Matrix([t1, t4]), sp.Matrix([w1, w4])
    B = sp.Matrix([-p["a"] / 2 + p["l1"] * sp.cos(t1), p["l1"] * sp.sin(t1)])
    D = sp.Matrix([p["a"] / 2 + p["l4"] * sp.cos(t4), p["l4"] * sp.sin(t4)])
    BD = D - B
    d2 = BD.dot(BD)
    alpha = (p["l2"] ** 2 - p["l3"] ** 2 + d2) / (2 * d2)
    beta = sp.sqrt(p["l2"] ** 2 / d2 - alpha**2)
    P = B + alpha * BD + beta * sp.Matrix([-BD[1], BD[0]])

    def vel(point):
        return point.jacobian(s) * sd

    vB, vD, vP = vel(B), vel(D), vel(P)

    def rod(m, v0, v1):
        return m / 6 * (v0.dot(v0) + v0.dot(v1) + v1.dot(v1))

    T = (sp.Rational(1, 2) * (p["J0"] + p["m1"] * p["l1"] ** 2 / 3) * w1**2
         + sp.Rational(1, 2) * (p["J0"] + p["m4"] * p["l4"] ** 2 / 3) * w4**2
         + rod(p["m2"], vB, vP) + rod(p["m3"], vD, vP)
         + sp.Rational(1, 2) * p["mp"] * vP.dot(vP))
    Pi = p["g"] * ((p["m1"] + p["m2"]) / 2 * B[1] + (p["m3"] + p["m4"]) / 2 * D[1]
                   + ((p["m2"] + p["m3"]) / 2 + p["mp"]) * P[1])
    M = sp.hessian(T, sd)
    momentum = sp.Matrix([T]).jacobian(sd).T
    h = (sp.Matrix([T]).jacobian(s).T - sp.Matrix([Pi]).jacobian(s).T
         - momentum.jacobian(s) * sd)
    pars = [p[n] for n in NAMES]

    def fn(args, exprs):
        return sp.lambdify(args, exprs, modules="numpy", cse=True)

    return _Functions(
        terms=fn([s, sd, pars], [M[0, 0], M[0, 1], M[1, 1], h[0], h[1]]),
        point=fn([s, pars], [B[0], B[1], D[0], D[1], P[0], P[1]]),
        energy=fn([s, sd, pars], [T, Pi]))


def _pv(params: Mapping[str, float]) -> list[float]:
    return [float(params[n]) for n in NAMES]


def mass_matrix(params, s) -> np.ndarray:
    """M(s), 2 x 2, of T = sdot' M sdot / 2 in s = (theta1, theta4)."""
    M00, M01, M11, _, _ = _functions().terms(np.asarray(s, float), np.zeros(2), _pv(params))
    return np.array([[M00, M01], [M01, M11]], dtype=float)


def points(params, s) -> dict[str, np.ndarray]:
    """B, D and P (each (2,)) at s, on the nominal assembly mode."""
    v = np.asarray(_functions().point(np.asarray(s, float), _pv(params)), dtype=float).ravel()
    return {"B": v[0:2], "D": v[2:4], "P": v[4:6]}


def dependent_angles(params, s) -> np.ndarray:
    """(theta2, theta3) at s, from the closed-form P (for comparison only)."""
    pts = points(params, s)
    r2, r3 = pts["P"] - pts["B"], pts["P"] - pts["D"]
    return np.array([np.arctan2(r2[1], r2[0]), np.arctan2(r3[1], r3[0])])


def energies(params, s, sd) -> tuple[float, float]:
    """(T, Pi) at s, sdot."""
    T, Pi = _functions().energy(np.asarray(s, float), np.asarray(sd, float), _pv(params))
    return float(T), float(Pi)


def rhs(params, y, e) -> np.ndarray:
    """dy/dt of y = (theta1, theta4, theta1_dot, theta4_dot, i1, i2) under voltages e;
    y (6, ...) and e (2, ...) may carry trailing batch axes (every case at once)."""
    pv = _pv(params)
    pr = dict(zip(NAMES, pv))
    y, e = np.asarray(y, float), np.asarray(e, float)
    s, sd, i = y[0:2], y[2:4], y[4:6]
    M00, M01, M11, h0, h1 = _functions().terms(s, sd, pv)
    Q = pr["k2"] * i - pr["b0"] * sd
    f0, f1 = h0 + Q[0], h1 + Q[1]
    det = M00 * M11 - M01 * M01           # M is symmetric positive definite (J0 > 0)
    acc = np.stack([(M11 * f0 - M01 * f1) / det, (M00 * f1 - M01 * f0) / det])
    if not np.all(np.isfinite(acc)):
        # beta = sqrt(negative): |BD| > l2 + l3, the loop cannot close (or at the type-2
        # singularity, where M's derivatives blow up). Fail here: an ODE solver fed NaN
        # shrinks its step without end.
        raise FloatingPointError(f"reference: the loop cannot close at s = {s.tolist()}")
    di = (e - pr["Ra"] * i - pr["k1"] * sd) / pr["La"]
    return np.concatenate([sd, acc, di])


def simulate(params, y0, e, times, *, rtol: float = 1e-13) -> np.ndarray:
    """y at `times` (ncase x len(times) x 6) from y0 (ncase x 6) under constant voltages
    e (ncase x 2), one case at a time.

    DOP853 (order 8) at rtol 1e-13 with atol 1e-15 times each component's scale (angles
    ~1 rad, rates ~1 rad/s, currents ~0.5 A: atol never governs), restarted at every
    sample time, so that the samples are step ends and not values of the dense-output
    interpolant (whose error in the fast armature currents, with steps near their
    1 ms time constant, is 100x the step's). Its own error over 0.1 s, measured
    against rtol 1e-12 and 3e-14 on the test's cases, is in tests/test_fivebar_engine.py.
    """
    y0 = np.atleast_2d(np.asarray(y0, dtype=float))
    e = np.atleast_2d(np.asarray(e, dtype=float))
    out = np.empty((len(y0), len(times), 6))
    for k, (yk, ek) in enumerate(zip(y0, e)):
        out[k, 0] = yk
        atol = 1e-15 * np.maximum(np.abs(yk), 1.0)
        for j in range(1, len(times)):
            sol = solve_ivp(lambda t, y: rhs(params, y, ek), (times[j - 1], times[j]),
                            out[k, j - 1], method="DOP853", rtol=rtol, atol=atol)
            if not sol.success:
                raise RuntimeError(f"reference integration failed: {sol.message}")
            out[k, j] = sol.y[:, -1]
    return out
