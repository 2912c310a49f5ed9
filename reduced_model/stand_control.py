"""Stabilizing the ball at a chosen position: the stand's use of :mod:`linear_design`.

Two equilibria, both with alpha = 0 and the ball at r0:

* ``zero``: theta = 0, the lever vertical (figure 2 of the paper);
* ``upper``: theta = theta* != 0 (figure 3), found by solving the constraint.

The control law acts on the controlled subsystem only::

    e = e0 - K (r - r0, r_dot, theta - theta_eq, theta_dot, i - i0),  |e| <= voltage_limit

Default LQR weights come from Bryson's rule, W = diag(1 / tolerance^2), with the
tolerances in :data:`BRYSON_TOLERANCES` and :data:`BRYSON_VOLTAGE`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import ballbeam as bb
from .constrained_system import Derivation
from .linear_design import (Equilibrium, EquilibriumError, LinearDesign, aizerman_gantmacher,
                            controllability, find_equilibrium, linearize, lqr)
from .params import StandParameters

__all__ = ["EQUILIBRIA", "BRYSON_TOLERANCES", "BRYSON_VOLTAGE", "default_weights",
           "stand_equilibrium", "design", "LQRController", "StandEquilibrium"]

EQUILIBRIA = ("zero", "upper")

#: Bryson's-rule tolerances on (r - r0 [m], r_dot [m/s], theta - theta_eq [rad],
#: theta_dot [rad/s], i - i0 [A]) and on the voltage [V].
BRYSON_TOLERANCES = (0.01, 0.1, 0.2, 10.0, 2.0)
BRYSON_VOLTAGE = 3.0


def default_weights() -> tuple[np.ndarray, float]:
    q = 1.0 / np.square(BRYSON_TOLERANCES)
    return q, 1.0 / BRYSON_VOLTAGE**2


@lru_cache(maxsize=None)
def _derivation(ball: str) -> Derivation:
    return Derivation(bb.stand_system(ball, "exact"))


@dataclass(frozen=True)
class StandEquilibrium:
    """r, theta, alpha, i, e at the rest point (SI units), and which one it is."""

    kind: str
    r: float
    theta: float
    alpha: float
    i: float
    e: float

    @property
    def state(self) -> np.ndarray:
        """Full state in the paper's order (r, r_dot, theta, theta_dot, i, alpha)."""
        return np.array([self.r, 0.0, self.theta, 0.0, self.i, self.alpha])

    def as_dict(self) -> dict[str, float]:
        return {"r": self.r, "theta": self.theta, "alpha": self.alpha, "i": self.i, "e": self.e}


def stand_equilibrium(params: StandParameters, kind: str = "zero", r0: float | None = None,
                      *, ball: str = "paper") -> StandEquilibrium:
    """Solve the rest point with the ball at `r0` (default L/2) and alpha = 0."""
    if kind not in EQUILIBRIA:
        raise EquilibriumError(f"equilibrium={kind!r}: valid equilibria {', '.join(EQUILIBRIA)}")
    r0 = params.L / 2 if r0 is None else float(r0)
    if not 0.0 < r0 < params.L:
        raise EquilibriumError(f"r0={r0!r}: the ball must rest on the chute, 0 < r0 < L={params.L}")
    system = bb.stand_system(ball, "exact")
    # Guesses only seed Newton's method; theta is found from the constraint itself.
    theta_guess = 0.0 if kind == "zero" else bb.upper_equilibrium_angle(params) * 0.97
    eq = find_equilibrium(system, bb.parameter_vector(params, ball),
                          fixed={bb.r: r0, bb.alpha: 0.0},
                          guess={bb.theta: theta_guess, bb.i_a: 0.0, bb.e_v: 0.0},
                          derivation=_derivation(ball))
    theta = eq[bb.theta]
    if kind == "zero" and abs(theta) > 1e-9:
        raise EquilibriumError(f"equilibrium='zero': Newton converged to theta={theta!r}")
    if kind == "upper" and abs(theta) < 1e-6:
        raise EquilibriumError("equilibrium='upper': no theta* != 0 with alpha = 0 for this "
                               "geometry")
    result = StandEquilibrium(kind=kind, r=r0, theta=theta, alpha=0.0, i=eq[bb.i_a], e=eq[bb.e_v])
    if abs(result.e) > params.voltage_limit:
        raise EquilibriumError(
            f"equilibrium={kind!r}, r0={r0!r}: holding needs e0={result.e:.4g} V, beyond "
            f"voltage_limit={params.voltage_limit}")
    return result


def design(params: StandParameters, kind: str = "zero", r0: float | None = None, *,
           q_weights=None, r_weight=None, ball: str = "paper") -> tuple[StandEquilibrium,
                                                                         LinearDesign]:
    """Equilibrium, first approximation, AG substitution, controllability and LQR gain."""
    q_def, r_def = default_weights()
    q_weights = np.asarray(q_def if q_weights is None else q_weights, dtype=float)
    r_weight = float(r_def if r_weight is None else r_weight)
    if q_weights.shape != (5,) or np.any(q_weights < 0) or not np.any(q_weights > 0):
        raise ValueError(f"q={q_weights.tolist()}: five non-negative LQR weights are required")
    if not r_weight > 0:
        raise ValueError(f"r={r_weight!r}: the LQR voltage weight must be > 0")
    eq = stand_equilibrium(params, kind, r0, ball=ball)
    system = bb.stand_system(ball, "exact")
    der = _derivation(ball)
    pvec = bb.parameter_vector(params, ball)
    values = Equilibrium({bb.r: eq.r, bb.theta: eq.theta, bb.alpha: eq.alpha, bb.i_a: eq.i,
                          bb.e_v: eq.e})
    lin = linearize(system, pvec, values, bb.STATE_SYMBOLS, derivation=der)
    trans = aizerman_gantmacher(system, lin, pvec, values, derivation=der)
    ctrb = controllability(trans.P, trans.Q)
    K, S = lqr(trans.P, trans.Q, np.diag(q_weights), np.array([[r_weight]]))
    K6 = np.zeros((1, 6))
    K6[0, :5] = K[0]           # the controlled states are x1..x5; alpha (x6) is not fed back
    closed = np.linalg.eigvals(lin.A - lin.B @ K6)
    return eq, LinearDesign(equilibrium=values, linearization=lin, transformed=trans,
                            controllability=ctrb, K=K, S=S, closed_loop_eigenvalues=closed,
                            q_weights=q_weights, r_weight=r_weight)


class LQRController:
    """Batched law e = clip(e0 - K x5, -e_max, e_max) on full states (batch x 6)."""

    def __init__(self, eq: StandEquilibrium, K: np.ndarray, voltage_limit: float):
        self.eq = eq
        self.K = np.asarray(K, dtype=float).reshape(1, 5)
        self.voltage_limit = float(voltage_limit)
        self.reference = eq.state[:5]

    def __call__(self, t: float, z: np.ndarray) -> np.ndarray:
        dx = z[:, :5] - self.reference
        # An explicit sum in a fixed order, not a BLAS product: each row's result
        # is then bit-identical whatever the batch size or chunking.
        feedback = dx[:, 0] * self.K[0, 0]
        for k in range(1, 5):
            feedback = feedback + dx[:, k] * self.K[0, k]
        e = self.eq.e - feedback
        return np.clip(e, -self.voltage_limit, self.voltage_limit)[:, None]


class HeldVoltage:
    """Open loop: the same drive voltage for every case and every period."""

    def __init__(self, voltage: float):
        self.voltage = float(voltage)

    def __call__(self, t: float, z: np.ndarray) -> np.ndarray:
        return np.full((z.shape[0], 1), self.voltage)
