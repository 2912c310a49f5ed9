r"""Stabilizing an equilibrium of any :class:`ConstrainedSystem` by the paper's method.

The pipeline of section 5, for any number of inputs and actuator states:

1. the equilibrium for given values (:func:`solve_equilibrium`: some coordinates,
   actuator states or inputs fixed, the rest solved with every velocity,
   acceleration and actuator rate zero and F(q) = 0);
2. the first approximation in redundant coordinates (:func:`~reduced_model.linear_design.linearize`);
3. the Aizerman-Gantmacher change of variables, which isolates one critical zero
   root per constraint and leaves the controlled subsystem :math:`\dot x = Px + Qu`;
4. PBH controllability of (P, Q);
5. the LQR gain by Krasovskii's method (the Lyapunov-Bellman-Riccati equation),
   :math:`u = u_0 - K (x - x_0)`, K acting on the controlled states only.

:class:`StateFeedback` is that law under the inputs' limits, on the columns of a
reported state (every coordinate, every rate, every actuator state, by name).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import sympy as sp

from .constrained_system import ConstrainedSystem, RedundantForm
from .linear_design import (Equilibrium, EquilibriumError, LinearDesign, aizerman_gantmacher,
                            controllability, find_equilibrium, linearize, lqr)

__all__ = ["symbol_table", "solve_equilibrium", "design_lqr", "StateFeedback", "HeldInputs",
           "bryson_weights", "EquilibriumError"]


def symbol_table(system: ConstrainedSystem) -> dict[str, sp.Symbol]:
    """Name -> symbol of every coordinate, velocity, actuator state and input."""
    syms = (system.coordinates + system.all_velocities + tuple(system.actuator_states)
            + tuple(system.inputs))
    return {str(s): s for s in syms}


def solve_equilibrium(system: ConstrainedSystem, pvec: Sequence[float],
                      fixed: Mapping[str, float], guess: Mapping[str, float], *,
                      form: RedundantForm | None = None) -> Equilibrium:
    """The rest point with the values `fixed` (by name) and the unknowns of `guess` (by
    name, in that order, with their starting values) solved: see
    :func:`~reduced_model.linear_design.find_equilibrium`."""
    table = symbol_table(system)
    unknown = [k for k in list(fixed) + list(guess) if k not in table]
    if unknown:
        raise EquilibriumError(f"{unknown[0]!r} is no coordinate, actuator state or input of "
                               f"{system.name}; names: {', '.join(table)}")
    return find_equilibrium(system, pvec, {table[k]: float(v) for k, v in fixed.items()},
                            {table[k]: float(v) for k, v in guess.items()},
                            form=form)


def bryson_weights(tolerances: Sequence[float]) -> np.ndarray:
    """Bryson's rule: the weight of each state or input is 1 / tolerance^2."""
    return 1.0 / np.square(np.asarray(tolerances, dtype=float))


def design_lqr(system: ConstrainedSystem, pvec, equilibrium: Equilibrium, state_order,
               q_weights, r_weights, *, form: RedundantForm | None = None) -> LinearDesign:
    """First approximation about `equilibrium` in `state_order` (symbols of the redundant
    form's state), the AG subsystem, its controllability and the LQR gain for the
    diagonal weights `q_weights` (one per controlled state: `state_order` without the
    dependent coordinates) and `r_weights` (one per input).

    ``K`` (inputs x controlled states) acts on the controlled states; the closed-loop
    eigenvalues are those of A - B K on the whole first approximation (one zero per
    constraint remains: the critical variables f)."""
    form = form or RedundantForm(system)
    lin = linearize(system, pvec, equilibrium, state_order, form=form)
    trans = aizerman_gantmacher(system, lin, pvec, equilibrium, form=form)
    nc, nu = len(trans.controlled), len(system.inputs)
    q_weights = np.asarray(q_weights, dtype=float)
    r_weights = np.asarray(r_weights, dtype=float)
    if q_weights.shape != (nc,) or np.any(q_weights < 0) or not np.any(q_weights > 0):
        raise ValueError(f"q={q_weights.tolist()}: {nc} non-negative LQR state weights "
                         f"(not all zero) are required, one per controlled state "
                         f"{', '.join(map(str, trans.controlled))}")
    if r_weights.shape != (nu,) or not np.all(r_weights > 0):
        raise ValueError(f"r={r_weights.tolist()}: {nu} LQR input weights > 0 are required, "
                         f"one per input {', '.join(map(str, system.inputs))}")
    ctrb = controllability(trans.P, trans.Q)
    K, S = lqr(trans.P, trans.Q, np.diag(q_weights), np.diag(r_weights))
    pos = {sym: k for k, sym in enumerate(lin.state_order)}
    K_full = np.zeros((nu, len(lin.state_order)))
    for j, sym in enumerate(trans.controlled):
        K_full[:, pos[sym]] = K[:, j]
    closed = np.linalg.eigvals(lin.A - lin.B @ K_full)
    return LinearDesign(equilibrium=equilibrium, linearization=lin, transformed=trans,
                        controllability=ctrb, K=K, S=S, closed_loop_eigenvalues=closed,
                        q_weights=q_weights, r_weight=r_weights[0] if nu == 1 else r_weights)


def _feedback(K: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """dx (batch x controlled) times K^T as explicit sums in a fixed order, not a BLAS
    product: each row's result is then bit-identical whatever the batch size or chunking."""
    out = np.empty((dx.shape[0], K.shape[0]))
    for j in range(K.shape[0]):
        acc = dx[:, 0] * K[j, 0]
        for k in range(1, K.shape[1]):
            acc = acc + dx[:, k] * K[j, k]
        out[:, j] = acc
    return out


@dataclass(frozen=True)
class StateFeedback:
    """The LQR law on reported states: u = clip(u0 - K (x - x0), lo, hi), batched.

    ``columns`` are the controlled states' columns in the reported state (batch x
    columns), ``reference`` their values x0 at the equilibrium, ``u0`` the holding
    inputs; the law is held over each ``control_period`` (zero-order hold). It is a pure
    function of (t, z), acting on each row alone."""

    K: np.ndarray
    columns: np.ndarray
    reference: np.ndarray
    u0: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    control_period: float

    def __call__(self, t: float, z: np.ndarray, measured=None) -> np.ndarray:
        return self.on_controlled(np.asarray(z)[:, self.columns])

    def on_controlled(self, x: np.ndarray) -> np.ndarray:
        """The law on the controlled states themselves (batch x controlled)."""
        u = self.u0 - _feedback(self.K, x - self.reference)
        return np.clip(u, self.lo, self.hi)

    def jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        """du/dz (batch x inputs x columns of z): -K on the controlled columns where the
        input is within its limits, 0 where it is clipped."""
        z = np.asarray(z)
        u = self.u0 - _feedback(self.K, z[:, self.columns] - self.reference)
        free = (u > self.lo) & (u < self.hi)
        out = np.zeros((z.shape[0], len(self.u0), z.shape[1]))
        out[:, :, self.columns] = -self.K[None, :, :]
        return out * free[:, :, None]


@dataclass(frozen=True)
class HeldInputs:
    """Open loop: the same inputs for every case and every period; `lo`, `hi` the
    inputs' limits when they have any (the values are held within them), for telling
    which run holds an input at its limit."""

    values: np.ndarray
    control_period: float
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None

    def __call__(self, t: float, z: np.ndarray, measured=None) -> np.ndarray:
        return np.tile(np.asarray(self.values, dtype=float), (np.asarray(z).shape[0], 1))

    def jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z)
        return np.zeros((z.shape[0], len(self.values), z.shape[1]))
