r"""Equilibria, first approximation, Aizerman-Gantmacher change of variables,
controllability and LQR (Krasovskii's method), for any :class:`ConstrainedSystem`.

All of it works on the redundant (Shulgin) form with state order chosen by
the caller; the stand's is the paper's x1..x6.

First approximation. At an equilibrium the forcing :math:`f^*` vanishes, so
:math:`\partial(M^{*-1} f^*)/\partial z = M^{*-1}\,\partial f^*/\partial z` there,
and :math:`\partial (B v)/\partial z = B\,\partial v/\partial z` because
:math:`v = 0`. Both are exact, and symbolic in `z`.

Aizerman-Gantmacher. With :math:`b^* = B(q_{eq})`, the substitution
:math:`x_\sigma = f_\sigma + b^*_{\sigma j} x_j` (dependent deviation = critical
variable + dependent-velocity coefficient times independent deviation) gives
:math:`\dot f = b^* \dot x_j - b^* \dot x_j = 0` in the first approximation: a
zero row per constraint. On the constraint manifold :math:`f = 0` (to first
order), leaving the controlled subsystem :math:`\dot x = P x + Q u` of (19).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import scipy.linalg
import sympy as sp

from . import codegen
from .constrained_system import ConstrainedSystem, RedundantForm

__all__ = ["Equilibrium", "EquilibriumError", "find_equilibrium", "linearize",
           "aizerman_gantmacher", "controllability", "lqr", "LinearDesign"]


class EquilibriumError(ValueError):
    """No equilibrium with the requested fixed values."""


@dataclass(frozen=True)
class Equilibrium:
    """Values of every coordinate, actuator state and input at a rest point."""

    values: Mapping[sp.Symbol, float]

    def __getitem__(self, sym: sp.Symbol) -> float:
        return self.values[sym]


def _numeric_subs(system: ConstrainedSystem, pvec: Sequence[float]) -> dict:
    return dict(zip(system.parameters, map(sp.Float, pvec)))


def _cache_path(*parts) -> Path:
    key = "\x1f".join(str(p) for p in parts)
    return codegen.cache_dir() / f"{codegen.cache_digest(key)}.npz"


def _hex(values) -> list[str]:
    return [float(v).hex() for v in np.asarray(values, dtype=float).ravel()]


def _load(path, *names):
    try:
        with np.load(path) as stored:
            return tuple(stored[n] for n in names)
    except (OSError, KeyError, ValueError):
        return None


def _store(path, **arrays) -> None:
    codegen.store_atomically(path, lambda fh: np.savez(fh, **arrays), binary=True)


def _redundant(system: ConstrainedSystem, form: RedundantForm | None) -> RedundantForm:
    """`form` (derived once by the caller and shared), or the system's redundant form."""
    if form is None:
        return RedundantForm(system)
    if form.system is not system:
        raise ValueError("form: the redundant form of another system")
    return form


def find_equilibrium(system: ConstrainedSystem, pvec: Sequence[float],
                     fixed: Mapping[sp.Symbol, float], guess: Mapping[sp.Symbol, float],
                     *, form: RedundantForm | None = None) -> Equilibrium:
    """Solve for a rest point: zero velocities, accelerations and actuator rates, F(q) = 0.

    `fixed` gives some coordinates/states/inputs; the rest (the keys of `guess`)
    are solved by Newton's method in 30-digit arithmetic (``sympy.nsolve``),
    dropping equations that vanish identically once the fixed values are in.
    """
    # Solved once per system, parameters and request; later processes read the values
    # back bit for bit (the symbolic derivation it needs takes seconds).
    path = _cache_path("equilibrium", system.fingerprint(), *_hex(pvec),
                       *(f"{k}={float(v).hex()}" for k, v in fixed.items()),
                       *(f"{k}~{float(v).hex()}" for k, v in guess.items()))
    stored = _load(path, "values")
    if stored is not None and len(stored[0]) == len(guess):
        values = {k: float(v) for k, v in fixed.items()}
        values.update({u: float(x) for u, x in zip(guess, stored[0])})
        return Equilibrium(values)
    red = _redundant(system, form)
    s = system
    subs = _numeric_subs(s, pvec)
    subs.update({v: 0 for v in s.all_velocities})
    subs.update({k: sp.Float(v) for k, v in fixed.items()})
    equations = list(red.forcing) + list(s.constraints) + list(red.actuator_rates)
    eqs = [sp.nsimplify(0) if e == 0 else e.xreplace(subs) for e in equations]
    eqs = [e for e in eqs if not (e.is_number and abs(complex(e)) < 1e-14)]
    unknowns = list(guess)
    if len(eqs) != len(unknowns):
        raise EquilibriumError(f"{len(eqs)} independent equilibrium equations for "
                               f"{len(unknowns)} unknowns {unknowns}")
    try:
        sol = sp.nsolve(eqs, unknowns, [guess[u] for u in unknowns], prec=30, tol=1e-25,
                        verify=True)
    except (ValueError, ZeroDivisionError) as exc:
        raise EquilibriumError(f"no equilibrium near {dict(guess)}: {exc}") from None
    values = {k: float(v) for k, v in fixed.items()}
    values.update({u: float(sol[k]) for k, u in enumerate(unknowns)})
    _store(path, values=np.array([values[u] for u in unknowns]))
    return Equilibrium(values)


@dataclass(frozen=True)
class Linearization:
    """dz/dt = A dz + B du about an equilibrium, in the caller's state order."""

    A: np.ndarray
    B: np.ndarray
    state_order: tuple


def _jacobian_symbolic(system: ConstrainedSystem, red: RedundantForm, state_order, eq: Equilibrium,
                       pvec) -> tuple[np.ndarray, np.ndarray]:
    s = system
    z = sp.Matrix(state_order)
    u = sp.Matrix(s.inputs)
    subs = _numeric_subs(s, pvec)
    subs.update({k: sp.Float(v) for k, v in eq.values.items()})
    subs.update({v: 0 for v in s.all_velocities})
    f = red.forcing
    M = np.array(red.mass_matrix.xreplace(subs).evalf(), dtype=float)
    Bq = np.array(red.kinematics.dependent_velocity_matrix.xreplace(subs).evalf(), dtype=float)
    df_dz = np.array(f.jacobian(z).xreplace(subs).evalf(), dtype=float)
    df_du = np.array(f.jacobian(u).xreplace(subs).evalf(), dtype=float)
    pos = {sym: k for k, sym in enumerate(state_order)}
    dim, nu = len(state_order), len(s.inputs)
    rates = red.actuator_rates
    if rates.rows:
        dr_dz = np.array(rates.jacobian(z).xreplace(subs).evalf(), dtype=float)
        dr_du = np.array(rates.jacobian(u).xreplace(subs).evalf(), dtype=float)
    else:     # no actuator states (sympy cannot take the Jacobian of a 0 x 0 matrix)
        dr_dz, dr_du = np.zeros((0, dim)), np.zeros((0, nu))
    A = np.zeros((dim, dim))
    Bm = np.zeros((dim, nu))
    vel = [pos[v] for v in s.independent_velocities]
    Minv = np.linalg.inv(M)
    for j, q in enumerate(s.independent):
        A[pos[q], vel[j]] = 1.0
    for sigma, q in enumerate(s.dependent):
        A[pos[q], vel] = Bq[sigma]
    A[vel] = Minv @ df_dz
    Bm[vel] = Minv @ df_du
    act = [pos[x] for x in s.actuator_states]
    A[act] = dr_dz
    Bm[act] = dr_du
    return A, Bm


def linearize(system: ConstrainedSystem, pvec, eq: Equilibrium, state_order,
              *, form: RedundantForm | None = None) -> Linearization:
    """The first approximation about `eq` (symbolic Jacobians, evaluated at `eq`).

    Differentiating the symbolic forcing takes seconds for a large system (12 s for the
    five-bar); the matrices are kept in the code cache (:func:`codegen.cache_dir`) under
    the system's fingerprint, the parameters, the equilibrium and the state order, so
    a later process with the same design reads them back bit for bit."""
    state_order = tuple(state_order)
    path = _cache_path("linearize", system.fingerprint(), *state_order, *_hex(pvec),
                       *(f"{k}={float(v).hex()}" for k, v in
                         sorted(eq.values.items(), key=lambda kv: str(kv[0]))))
    stored = _load(path, "A", "B")
    if stored is not None:
        return Linearization(A=stored[0], B=stored[1], state_order=state_order)
    A, B = _jacobian_symbolic(system, _redundant(system, form), state_order, eq, pvec)
    _store(path, A=A, B=B)
    return Linearization(A=A, B=B, state_order=state_order)


@dataclass(frozen=True)
class TransformedSystem:
    """The first approximation after the Aizerman-Gantmacher substitution.

    ``A_tilde``/``B_tilde`` act on (controlled states..., f...), with the critical
    variables f last; ``P``, ``Q`` are the controlled subsystem (19);
    ``b_star`` (m x n) the dependent-velocity coefficients at the equilibrium.
    """

    A_tilde: np.ndarray
    B_tilde: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    b_star: np.ndarray
    controlled: tuple          # symbols of the controlled states, in order
    critical_rows_zero: bool
    transform: np.ndarray      # y = S x, with x in the linearization's order


def aizerman_gantmacher(system: ConstrainedSystem, lin: Linearization, pvec, eq: Equilibrium,
                        *, form: RedundantForm | None = None) -> TransformedSystem:
    red = _redundant(system, form)
    s = system
    subs = _numeric_subs(s, pvec)
    subs.update({k: sp.Float(v) for k, v in eq.values.items()})
    b_star = np.array(red.kinematics.dependent_velocity_matrix.xreplace(subs).evalf(), dtype=float)
    order = lin.state_order
    pos = {sym: k for k, sym in enumerate(order)}
    controlled = tuple(sym for sym in order if sym not in s.dependent)
    dim = len(order)
    # y = S x: controlled states unchanged, f_sigma = x_sigma - b*_sigma j x_j.
    S = np.zeros((dim, dim))
    for row, sym in enumerate(controlled):
        S[row, pos[sym]] = 1.0
    for sigma, qd in enumerate(s.dependent):
        row = len(controlled) + sigma
        S[row, pos[qd]] = 1.0
        for j, qi in enumerate(s.independent):
            S[row, pos[qi]] = -b_star[sigma, j]
    Sinv = np.linalg.inv(S)
    At = S @ lin.A @ Sinv
    Bt = S @ lin.B
    nc = len(controlled)
    crit = At[nc:]
    scale = max(1.0, np.abs(lin.A).max())
    zero_rows = bool(np.all(np.abs(crit) <= 1e-12 * scale) and np.all(np.abs(Bt[nc:]) <= 1e-12))
    return TransformedSystem(A_tilde=At, B_tilde=Bt, P=At[:nc, :nc], Q=Bt[:nc], b_star=b_star,
                             controlled=controlled, critical_rows_zero=zero_rows, transform=S)


@dataclass(frozen=True)
class Controllability:
    controllable: bool
    rank: int
    method: str
    pbh_margins: list          # per eigenvalue: smallest singular value / norm of [lI-P, Q]
    exact_kalman_rank: int     # rank over the rationals of the Kalman matrix of P, Q as given
    float_kalman_rank: int     # numpy.linalg.matrix_rank of the same matrix (for contrast)
    kalman_condition: float


def controllability(P: np.ndarray, Q: np.ndarray, *, tol: float = 1e-9) -> Controllability:
    """PBH test at every eigenvalue of P, with the exact and floating Kalman ranks.

    PBH: (P, Q) is controllable iff rank [lambda I - P, Q] = dim for every
    eigenvalue lambda; each check is one well-conditioned SVD, unlike the Kalman
    matrix whose columns span ~|lambda_max|^4 in scale with a stiff motor pole.
    """
    dim = P.shape[0]
    margins = []
    for lam in np.linalg.eigvals(P):
        Mx = np.hstack([lam * np.eye(dim) - P, Q.astype(complex)])
        sv = np.linalg.svd(Mx, compute_uv=False)
        margins.append(float(sv[-1] / sv[0]))
    ok = all(mg > tol for mg in margins)
    cols = [Q]
    for _ in range(dim - 1):
        cols.append(P @ cols[-1])
    W = np.hstack(cols)
    exact = sp.Matrix([[sp.Rational(float(v)) for v in row] for row in W]).rank()
    return Controllability(controllable=ok, rank=dim if ok else int(sum(mg > tol for mg in margins)),
                           method="PBH (SVD of [lambda I - P, Q] at every eigenvalue of P)",
                           pbh_margins=margins, exact_kalman_rank=int(exact),
                           float_kalman_rank=int(np.linalg.matrix_rank(W)),
                           kalman_condition=float(np.linalg.cond(W)))


def lqr(P: np.ndarray, Q: np.ndarray, q_weights: np.ndarray, r_weight: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray]:
    r"""Gain of :math:`u = -Kx` minimising :math:`\int (x^T W_x x + u^T W_u u)\,dt`.

    Krasovskii's method: the stationary Lyapunov-Bellman (Riccati) equation
    :math:`P^T S + S P - S Q W_u^{-1} Q^T S + W_x = 0`, :math:`K = W_u^{-1} Q^T S`.
    Returns (K, S).
    """
    Wx = np.atleast_2d(q_weights)
    Wu = np.atleast_2d(r_weight)
    S = scipy.linalg.solve_continuous_are(P, Q, Wx, Wu)
    K = np.linalg.solve(Wu, Q.T @ S)
    return K, S


@dataclass
class LinearDesign:
    """Everything `harness design` reports for one equilibrium."""

    equilibrium: Equilibrium
    linearization: Linearization
    transformed: TransformedSystem
    controllability: Controllability
    K: np.ndarray
    S: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    q_weights: np.ndarray
    r_weight: float
    extra: dict = field(default_factory=dict)
