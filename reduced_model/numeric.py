"""Fast batched right-hand sides of both forms of a :class:`ConstrainedSystem`.

All functions take ``batch x dim`` arrays and a parameter vector, and return
``batch x ...`` arrays. The code is generated once per system definition and
cached (see :mod:`reduced_model.codegen`).

State layouts (the caller chooses the order, e.g. the paper's x1..x6):

* redundant (Shulgin) form: every coordinate, the independent velocities and
  the actuator states, in ``state_order``: dimension ``2n + m + k``;
* multiplier form: the same followed by the dependent velocities:
  ``2(n + m) + k`` differential states, plus ``m`` multipliers solved at every
  evaluation (Lyapunov's algorithm), ``2n + 3m + k`` unknowns in all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sympy as sp

from . import codegen, rhs_program
from .selections import Step
from .constrained_system import (ConstrainedSystem, ConstraintKinematics, MultiplierForm,
                                 RedundantForm)

__all__ = ["NumericModel"]


def _flat(matrix: sp.Matrix) -> list[sp.Expr]:
    return [matrix[i, j] for i in range(matrix.rows) for j in range(matrix.cols)]


@dataclass(frozen=True)
class _Layout:
    coords: np.ndarray      # indices of q (all n+m) in the state
    vel_ind: np.ndarray     # indices of independent velocities
    act: np.ndarray         # indices of actuator states
    vel_dep: np.ndarray     # indices of dependent velocities (multiplier form)


class NumericModel:
    """Batched numeric functions of a system's two forms of the equations of motion."""

    def __init__(self, system: ConstrainedSystem, state_order: Sequence[sp.Symbol] | None = None):
        self.system = system
        s = system
        if state_order is None:
            state_order = s.coordinates + s.independent_velocities + s.actuator_states
        state_order = tuple(state_order)
        expected = set(s.coordinates + s.independent_velocities + s.actuator_states)
        if set(state_order) != expected or len(state_order) != len(expected):
            raise ValueError("state_order must list every coordinate, independent velocity and "
                             "actuator state exactly once")
        self.state_order = state_order
        self.multiplier_state_order = state_order + s.dependent_velocities
        pos = {sym: k for k, sym in enumerate(self.multiplier_state_order)}
        self.layout = _Layout(
            coords=np.array([pos[q] for q in s.coordinates]),
            vel_ind=np.array([pos[v] for v in s.independent_velocities]),
            act=np.array([pos[x] for x in s.actuator_states], dtype=int),
            vel_dep=np.array([pos[v] for v in s.dependent_velocities]),
        )
        source = codegen.cached_module(f"numeric:{s.fingerprint()}", self._build_source)
        self._fn = {name: codegen.compile_source(source, name) for name in _FUNCTION_NAMES
                    if not (s.shulgin == "projected" and name in _SYMBOLIC_SHULGIN)}
        # The kinks of the forces (Min/Max: a force clamp) and their switching functions.
        self.kinks = kinks(s)
        if self.kinks:
            ksrc = codegen.cached_module(
                f"switching:{s.fingerprint()}",
                lambda: codegen.generate("switching", [("q", s.coordinates),
                                                       ("w", s.all_velocities),
                                                       ("x", s.actuator_states),
                                                       ("u", s.inputs)],
                                         s.parameters, self.kinks, (len(self.kinks),)))
            self._fn["switching"] = codegen.compile_source(ksrc, "switching")
        rhs_source = rhs_program.renderings(s, state_order)[1]
        self._rhs = {name: codegen.compile_source(rhs_source, name)
                     for name in ("redundant_rhs", "multiplier_rhs")}

    # -- code generation ---------------------------------------------------------
    def _build_source(self) -> str:
        s = self.system
        kin = ConstraintKinematics(s)
        red, mul = RedundantForm(s, kin), MultiplierForm(s, kin)
        q = ("q", s.coordinates)
        v = ("v", s.independent_velocities)
        w = ("w", s.all_velocities)
        x = ("x", s.actuator_states)
        u = ("u", s.inputs)
        p = s.parameters
        n, m, k = s.n, s.m, len(s.actuator_states)
        T = s.kinetic_energy
        parts = [_linear_coefficient_source(s, red.actuator_rates)]
        gen = codegen.generate
        parts.append(gen("constraints", [q], p, list(s.constraints), (m,)))
        if s.shulgin == "symbolic":
            parts.append(gen("dependent_velocity_matrix", [q], p,
                             _flat(kin.dependent_velocity_matrix), (m, n)))
            parts.append(gen("shulgin_mass", [q], p, _flat(red.mass_matrix), (n, n)))
            parts.append(gen("shulgin_forcing", [q, v, x, u], p, _flat(red.forcing), (n,)))
            parts.append(gen("actuator_rates_reduced", [q, v, x, u], p,
                             _flat(red.actuator_rates), (k,)))
        parts.append(gen("full_mass", [q], p, _flat(mul.mass_matrix), (n + m, n + m)))
        parts.append(gen("full_forcing", [q, w, x, u], p, _flat(mul.forcing), (n + m,)))
        parts.append(gen("constraint_jacobian", [q], p, _flat(kin.constraint_jacobian),
                         (m, n + m)))
        parts.append(gen("constraint_bias", [q, w], p, _flat(mul.constraint_bias), (m,)))
        parts.append(gen("actuator_rates_full", [q, w, x, u], p,
                         _flat(mul.actuator_rates), (k,)))
        parts.append(gen("energy", [q, w], p, [T, s.potential_energy], (2,)))
        return "\n".join(parts)

    # -- the generated functions (batch x ... arrays; p the parameter vector) -----------
    def _symbolic(self, name: str):
        try:
            return self._fn[name]
        except KeyError:
            raise NotImplementedError(
                f"{name}: {self.system.name} evaluates Shulgin's form by projection "
                "(shulgin='projected'); its symbolic terms are not generated") from None

    def constraints(self, q, p):
        """F(q), batch x m."""
        return self._fn["constraints"](q, p)

    def constraint_jacobian(self, q, p):
        """F_q, batch x m x (n+m)."""
        return self._fn["constraint_jacobian"](q, p)

    def constraint_bias(self, q, w, p):
        """gamma = dF_q/dt qdot (all n+m velocities `w`), batch x m."""
        return self._fn["constraint_bias"](q, w, p)

    def dependent_velocity_matrix(self, q, p):
        """B(q) of (7), batch x m x n: symbolic, or by a pivoted numeric solve of
        -F_qd^-1 F_qi for a system whose Shulgin form is evaluated by projection."""
        if self.system.shulgin == "projected":
            n = self.system.n
            Fq = self.constraint_jacobian(q, p)
            return -np.linalg.solve(Fq[:, :, n:], Fq[:, :, :n])
        return self._fn["dependent_velocity_matrix"](q, p)

    def shulgin_mass(self, q, p):
        """M*(q) of Shulgin's form (8), batch x n x n."""
        return self._symbolic("shulgin_mass")(q, p)

    def shulgin_forcing(self, q, v, x, u, p):
        """f*(q, qdot_i, x, u) of Shulgin's form (8), batch x n."""
        return self._symbolic("shulgin_forcing")(q, v, x, u, p)

    def actuator_rates_reduced(self, q, v, x, u, p):
        """The actuator states' rates with the dependent velocities eliminated, batch x k."""
        return self._symbolic("actuator_rates_reduced")(q, v, x, u, p)

    def full_mass(self, q, p):
        """M(q) of the multiplier form (6), batch x (n+m) x (n+m)."""
        return self._fn["full_mass"](q, p)

    def full_forcing(self, q, w, x, u, p):
        """h(q, qdot, x, u) of the multiplier form (6), batch x (n+m)."""
        return self._fn["full_forcing"](q, w, x, u, p)

    def actuator_rates_full(self, q, w, x, u, p):
        """The actuator states' rates in all n+m velocities, batch x k."""
        return self._fn["actuator_rates_full"](q, w, x, u, p)

    def energy(self, q, w, p):
        """(T, Pi) per row, batch x 2."""
        return self._fn["energy"](q, w, p)

    def close_constraints(self, q: np.ndarray, p: np.ndarray, *, tol: float = 1e-14,
                          iterations: int = 60) -> tuple[np.ndarray, np.ndarray]:
        """Coordinates (batch x (n+m)) on F(q) = 0: the dependent ones by Newton's method
        on the constraint Jacobian dF/dq_dependent, from the given values (which choose
        the branch of assembly); the independent ones as given. Returns (q, |F|max per
        row); the caller decides what residual is too large."""
        n = self.system.n
        q = np.array(q, dtype=float)
        # Each row stops on its own once its step is within `tol`: a row's result then
        # does not depend on the batch it is solved in (a batch-wide stopping rule would
        # give some rows more steps in a larger batch).
        active = np.ones(len(q), dtype=bool)
        for _ in range(iterations):
            rows = np.flatnonzero(active)
            if not rows.size:
                break
            qa = q[rows]
            F = self.constraints(qa, p)
            J = self.constraint_jacobian(qa, p)[:, :, n:]
            step = np.linalg.solve(J, F[..., None])[..., 0]
            qa[:, n:] -= step
            q[rows] = qa
            done = np.all(np.abs(step) <= tol * np.maximum(1.0, np.abs(qa[:, n:])), axis=1)
            active[rows[done | ~np.all(np.isfinite(step), axis=1)]] = False
        return q, np.abs(self.constraints(q, p)).max(axis=1)

    def linear_coefficients(self, p: np.ndarray, *, multiplier_form: bool = False) -> np.ndarray:
        """Per-state diagonal linear coefficient c (dz_k/dt = c_k z_k + ...), for ETD integration."""
        dim = len(self.multiplier_state_order if multiplier_form else self.state_order)
        c = np.zeros(dim)
        c[self.layout.act] = self._fn["actuator_linear_coefficients"](p)
        return c

    # -- right-hand sides ----------------------------------------------------------
    def redundant_rhs(self, z: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dz/dt of Shulgin's form (8) for a batch of states ``batch x (2n+m+k)``
        (the program of :mod:`reduced_model.rhs_program`, as the compiled kernels)."""
        return self._rhs["redundant_rhs"](z, u, p)

    def multipliers(self, z: np.ndarray, u: np.ndarray, p: np.ndarray):
        """Accelerations (all n+m) and multipliers of (6), by Lyapunov's elimination."""
        L = self.layout
        q, x = z[:, L.coords], z[:, L.act]
        w = np.concatenate([z[:, L.vel_ind], z[:, L.vel_dep]], axis=1)
        M = self.full_mass(q, p)
        h = self.full_forcing(q, w, x, u, p)
        Fq = self.constraint_jacobian(q, p)
        gamma = self.constraint_bias(q, w, p)
        # 1. accelerations as functions of lambda: qdd = M^-1 (h + Fq^T lambda)
        Minv_h = np.linalg.solve(M, h[..., None])
        Minv_FqT = np.linalg.solve(M, np.swapaxes(Fq, 1, 2))
        # 2-4. differentiated constraints Fq qdd + gamma = 0, solved for lambda
        S = Fq @ Minv_FqT
        rhs = -gamma[..., None] - Fq @ Minv_h
        lam = np.linalg.solve(S, rhs)
        # 5. back into (6)
        acc = (Minv_h + Minv_FqT @ lam)[..., 0]
        return acc, lam[..., 0]

    def multiplier_rhs(self, z: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dz/dt of the multiplier form, state ``batch x (2(n+m)+k)``: Lyapunov's
        elimination, the steps of :meth:`multipliers` (which uses LAPACK and agrees to
        round-off) in the program of :mod:`reduced_model.rhs_program`, as the
        compiled kernels."""
        return self._rhs["multiplier_rhs"](z, u, p)

    def all_velocities(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """All n+m velocities of a redundant-form state (dependent ones from (7))."""
        L = self.layout
        q, v = z[:, L.coords], z[:, L.vel_ind]
        B = self.dependent_velocity_matrix(q, p)
        return np.concatenate([v, np.einsum("bij,bj->bi", B, v)], axis=1)

    def switching(self, z: np.ndarray, u: np.ndarray, p: np.ndarray, *,
                  multiplier_form: bool = False) -> np.ndarray | None:
        """The switching functions of the forces' kinks (:func:`kinks`) at form states
        `z` (batch x k; None for a system without kinks): each changes sign where the
        motion crosses its kink."""
        if not self.kinks:
            return None
        L = self.layout
        q = z[:, L.coords]
        if multiplier_form:
            w = np.concatenate([z[:, L.vel_ind], z[:, L.vel_dep]], axis=1)
        else:
            w = self.all_velocities(z, p)
        x = z[:, L.act] if len(L.act) else np.zeros((len(z), 0))
        return self._fn["switching"](q, w, x, np.atleast_2d(u), p)

    def to_multiplier_state(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Append the dependent velocities (7) to a redundant-form state."""
        w = self.all_velocities(z, p)
        return np.concatenate([z, w[:, self.system.n:]], axis=1)

    def energy_parts(self, z: np.ndarray, p: np.ndarray, *, multiplier_form: bool = False):
        """(T, Pi) per state."""
        L = self.layout
        q = z[:, L.coords]
        if multiplier_form:
            w = np.concatenate([z[:, L.vel_ind], z[:, L.vel_dep]], axis=1)
        else:
            w = self.all_velocities(z, p)
        out = self.energy(q, w, p)
        return out[:, 0], out[:, 1]


def kinks(system) -> list[sp.Expr]:
    """The switching functions of the kinks of `system`'s forces: a - b for every pair
    of arguments of each Min/Max in them (a force clamp), and the argument of each
    :class:`~reduced_model.selections.Step` (a tendon clamp's zero end), in a fixed order."""
    found = set()
    for q in system.coordinates:
        f = system.forces.get(q)
        if f is not None:
            found |= sp.sympify(f).atoms(sp.Min, sp.Max, Step)
    out = []
    for atom in sorted(found, key=sp.default_sort_key):
        args = atom.args
        if isinstance(atom, Step):
            out.append(args[0])
            continue
        out += [args[i] - args[j] for i in range(len(args)) for j in range(i + 1, len(args))]
    return out


_SYMBOLIC_SHULGIN = ("dependent_velocity_matrix", "shulgin_mass", "shulgin_forcing",
                     "actuator_rates_reduced")
#: Every generated function of the module's source, by name.
_FUNCTION_NAMES = ("actuator_linear_coefficients", "constraints", "dependent_velocity_matrix",
                   "shulgin_mass", "shulgin_forcing", "actuator_rates_reduced", "full_mass",
                   "full_forcing", "constraint_jacobian", "constraint_bias",
                   "actuator_rates_full", "energy")


def _linear_coefficient_source(s: ConstrainedSystem, rates: sp.Matrix) -> str:
    """Source of ``actuator_linear_coefficients(p)``: the diagonal linear coefficient
    d rate_k / d x_k of each actuator state, for the exponential integrator, where it
    depends on the parameters only (0 where it does not)."""
    printer = codegen.Printer()
    pmap = {sym: sp.Symbol(f"p[{j}]") for j, sym in enumerate(s.parameters)}
    lin = []
    for state, rate in zip(s.actuator_states, rates):
        c = sp.diff(rate, state)
        free = c.free_symbols - set(s.parameters)
        lin.append(printer.doprint(c.xreplace(pmap)) if not free else "0.0")
    return ("def actuator_linear_coefficients(p):\n"
            f"    return np.array([{', '.join(lin)}], dtype=float)\n")
