r"""The general method: equations of motion of a system with geometric constraints.

A :class:`ConstrainedSystem` is what a modeller writes down and nothing more:
coordinates :math:`q_1..q_{n+m}` split into `n` independent and `m` dependent
ones, the kinetic energy :math:`T(q,\dot q)` of the general form (4) (quadratic,
linear and zero-order parts in the velocities), the potential :math:`\Pi(q)`,
the constraints :math:`F(q) = 0` (2), the non-potential generalized forces
:math:`Q_i`, and optionally first-order actuator states (a motor's armature
current, say) with their rates. It knows nothing of balls and beams.

Its two forms of the equations of motion derive from it, symbolically and from first
principles (:class:`RedundantForm` and :class:`MultiplierForm`, on the shared
:class:`ConstraintKinematics`):

* the dependent-velocity matrix :math:`B(q) = -F_{q_d}^{-1} F_{q_i}` of (7),
  after checking condition (3), :math:`\det F_{q_d} \ne 0`;
* Shulgin's equations in redundant coordinates (8). With
  :math:`T^*(q,\dot q_i) = T(q, \dot q_i, B\dot q_i)`, for each independent `j`

  .. math:: \frac{d}{dt}\frac{\partial T^*}{\partial \dot q_j}
            - \frac{\partial T^*}{\partial q_j}
            - B_{\sigma j}\frac{\partial T^*}{\partial q_\sigma}
            = Q_j + B_{\sigma j} Q_\sigma,\qquad \dot q_\sigma = B_{\sigma j}\dot q_j,

  where the `Q` include the potential forces :math:`-\partial\Pi/\partial q`.
  (The left side equals :math:`E_j + B_{\sigma j}E_\sigma` of Lagrange's
  operators of `T` exactly because the constraints are integrable: the
  Frobenius bracket of `B` vanishes.) Written as
  :math:`M^*(q)\,\ddot q_i = f^*(q, \dot q_i, x, u)`, state dimension `2n+m`;
* the classical equations with multipliers (6), :math:`M\ddot q = h + F_q^T\lambda`,
  with the acceleration-level constraint :math:`F_q\ddot q = -\gamma`, state
  `2(n+m)` plus `m` multipliers: `2n+3m`. The multipliers are eliminated
  numerically as in Lyapunov's algorithm (section 3 of the paper):
  :math:`\lambda = (F_q M^{-1} F_q^T)^{-1}(-\gamma - F_q M^{-1} h)`.
"""

from __future__ import annotations

import abc
import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

import sympy as sp

__all__ = ["ConstrainedSystem", "ConstraintKinematics", "FormEquations", "RedundantForm",
           "MultiplierForm", "ConstraintConditionError"]


class ConstraintConditionError(ValueError):
    """Condition (3) fails: the constraints cannot be solved for the dependent coordinates."""


@dataclass(frozen=True, eq=False)
class ConstrainedSystem:
    """A mechanical system with geometric constraints, as a modeller states it.

    Parameters
    ----------
    name : str
        A label, used in cache keys and reports.
    independent, dependent : sequence of sympy.Symbol
        The `n` independent and `m` dependent coordinates.
    velocities : mapping Symbol -> Symbol
        The velocity symbol of every coordinate (both kinds).
    kinetic_energy : sympy.Expr
        :math:`T(q, \\dot q)` in all `n+m` coordinates and velocities, form (4).
    potential_energy : sympy.Expr
        :math:`\\Pi(q)`.
    constraints : sequence of sympy.Expr
        The `m` functions :math:`F_\\sigma(q)` with :math:`F(q) = 0`.
    forces : mapping Symbol -> Expr
        Non-potential generalized forces by coordinate; missing ones are zero.
        They may depend on coordinates, velocities, actuator states and inputs.
    actuator_states, actuator_rates : sequences
        First-order states appended to the mechanics (e.g. armature current) and
        their time derivatives.
    actuator_ranges : sequence, optional
        Per actuator state, its range ``(lo, hi)`` or None; empty (the default) when
        none has one. A state with a range follows the projected ODE: held in range,
        its rate zeroed while it sits at a bound with the rate pointing out (MuJoCo's
        ``actrange``; :mod:`reduced_model.projection` integrates it).
    inputs : sequence of Symbol
        Control inputs (e.g. drive voltage).
    parameters : sequence of Symbol
        Every other symbol; numeric functions take their values as one vector.
    shulgin : {"symbolic", "projected"}
        How the numeric code evaluates Shulgin's form (8). ``"symbolic"`` (the
        default) differentiates :math:`T^*` as written. ``"projected"`` evaluates
        the same equations through the identity of the left side with
        :math:`S^T(M\\ddot q - h)`, :math:`S = [I; B]`,
        :math:`\\ddot q = S\\ddot q_i - [0; F_{q_d}^{-1}\\gamma]`, solving for `B`
        numerically at every evaluation: for many dependent coordinates
        (Andrews' squeezer has six) the symbolic `B` and the derivatives of
        :math:`T^*` grow to expressions that take minutes to derive and compile.
        Same state (2n+m), same solution; the tests check one against the other.
    """

    name: str
    independent: tuple[sp.Symbol, ...]
    dependent: tuple[sp.Symbol, ...]
    velocities: Mapping[sp.Symbol, sp.Symbol]
    kinetic_energy: sp.Expr
    potential_energy: sp.Expr
    constraints: tuple[sp.Expr, ...]
    parameters: tuple[sp.Symbol, ...]
    forces: Mapping[sp.Symbol, sp.Expr] = field(default_factory=dict)
    actuator_states: tuple[sp.Symbol, ...] = ()
    actuator_rates: tuple[sp.Expr, ...] = ()
    inputs: tuple[sp.Symbol, ...] = ()
    shulgin: str = "symbolic"
    actuator_ranges: tuple = ()

    def __post_init__(self) -> None:
        if self.shulgin not in ("symbolic", "projected"):
            raise ValueError(f"shulgin={self.shulgin!r}: valid options symbolic, projected")
        for name in ("independent", "dependent", "constraints", "parameters",
                     "actuator_states", "actuator_rates", "inputs"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "velocities", dict(self.velocities))
        object.__setattr__(self, "forces", dict(self.forces))
        if len(self.constraints) != len(self.dependent):
            raise ValueError(
                f"constraints: {len(self.constraints)} equations for "
                f"{len(self.dependent)} dependent coordinates; they must match"
            )
        if len(self.actuator_rates) != len(self.actuator_states):
            raise ValueError("actuator_rates: one rate per actuator state is required")
        ranges = tuple(None if r is None else (float(r[0]), float(r[1]))
                       for r in self.actuator_ranges)
        if any(r is not None for r in ranges):
            if len(ranges) != len(self.actuator_states):
                raise ValueError("actuator_ranges: one range (or None) per actuator state")
            bad = [r for r in ranges if r is not None and not r[0] < r[1]]
            if bad:
                raise ValueError(f"actuator_ranges: {bad[0]!r} is empty (lo < hi required)")
            # The projected stepper assumes a ranged state's rate depends on that state,
            # the held inputs and parameters only (reduced_model.projection: leaving a
            # bound then needs no location, and a step's end value shows any crossing).
            allowed = set(self.inputs) | set(self.parameters)
            for x, rate, r in zip(self.actuator_states, self.actuator_rates, ranges):
                other = (sp.sympify(rate).free_symbols - allowed - {x}) if r is not None else ()
                if other:
                    raise ValueError(
                        f"actuator_ranges: the rate of ranged state {x} depends on "
                        f"{', '.join(sorted(map(str, other)))} (only on itself, the inputs "
                        "and parameters is supported)")
        else:
            ranges = ()
        object.__setattr__(self, "actuator_ranges", ranges)
        missing = [q for q in self.coordinates if q not in self.velocities]
        if missing:
            raise ValueError(f"velocities: no velocity symbol for {missing}")
        unknown = set(self.forces) - set(self.coordinates)
        if unknown:
            raise ValueError(f"forces: {sorted(map(str, unknown))} are not coordinates")

    @property
    def n(self) -> int:
        return len(self.independent)

    @property
    def m(self) -> int:
        return len(self.dependent)

    @property
    def coordinates(self) -> tuple[sp.Symbol, ...]:
        return self.independent + self.dependent

    @property
    def independent_velocities(self) -> tuple[sp.Symbol, ...]:
        return tuple(self.velocities[q] for q in self.independent)

    @property
    def dependent_velocities(self) -> tuple[sp.Symbol, ...]:
        return tuple(self.velocities[q] for q in self.dependent)

    @property
    def all_velocities(self) -> tuple[sp.Symbol, ...]:
        return tuple(self.velocities[q] for q in self.coordinates)

    def fingerprint(self) -> str:
        """A hash of the whole definition: the key under which derived code is cached."""
        parts = [self.name, *map(sp.srepr, self.coordinates), *map(sp.srepr, self.all_velocities),
                 sp.srepr(self.kinetic_energy), sp.srepr(self.potential_energy),
                 *map(sp.srepr, self.constraints), *map(sp.srepr, self.parameters),
                 *(sp.srepr(k) + sp.srepr(v) for k, v in sorted(self.forces.items(), key=str)),
                 *map(sp.srepr, self.actuator_states), *map(sp.srepr, self.actuator_rates),
                 *map(sp.srepr, self.inputs), str(self.n), str(self.m)]
        if self.shulgin != "symbolic":
            parts.append(self.shulgin)
        if self.actuator_ranges:
            parts.append(repr(self.actuator_ranges))
        return hashlib.sha256("\x1f".join(parts).encode()).hexdigest()[:20]

    @property
    def dimensions(self) -> dict[str, int]:
        """State dimensions of the two forms (mechanics only, and with actuator states)."""
        n, m, k = self.n, self.m, len(self.actuator_states)
        return {"n": n, "m": m, "actuator_states": k,
                "redundant": 2 * n + m, "multipliers": 2 * n + 3 * m,
                "redundant_total": 2 * n + m + k, "multipliers_total": 2 * n + 3 * m + k}


class ConstraintKinematics:
    """What the constraints say of the velocities and accelerations, shared by both forms
    (computed lazily, once per instance): :math:`F_q`, the dependent-velocity matrix
    :math:`B(q)` of (7) and the acceleration bias :math:`\\gamma`."""

    def __init__(self, system: ConstrainedSystem):
        self.system = system

    @cached_property
    def constraint_jacobian(self) -> sp.Matrix:
        """:math:`F_q`, shape m x (n+m): the :math:`b_{\\sigma i}` of (5)."""
        s = self.system
        return sp.Matrix(s.constraints).jacobian(sp.Matrix(s.coordinates))

    @cached_property
    def dependent_velocity_matrix(self) -> sp.Matrix:
        """:math:`B(q)` of (7), shape m x n: :math:`\\dot q_d = B \\dot q_i`."""
        s = self.system
        jac = self.constraint_jacobian
        jac_ind, jac_dep = jac[:, : s.n], jac[:, s.n:]
        det = sp.simplify(jac_dep.det())
        if det == 0:
            raise ConstraintConditionError(
                "condition (3) fails: det dF/dq_dependent is identically zero; choose other "
                "dependent coordinates"
            )
        if s.m == 1:
            return -jac_dep.LUsolve(jac_ind)     # its one pivot is the determinant
        # Cramer's rule, B = -adj(F_qd) F_qi / det F_qd: the only division is by the
        # determinant, nonzero wherever condition (3) holds. A symbolic LU solve would
        # divide by the pivots it picks, expressions that may pass through zero on the
        # motion (a removable singularity, evaluated with catastrophic cancellation
        # near it: Andrews' squeezer with LUsolve lost 5 digits at one instant).
        return -(jac_dep.adjugate(method="berkowitz") * jac_ind) / det

    @cached_property
    def dependent_velocity_substitution(self) -> dict[sp.Symbol, sp.Expr]:
        """qdot_sigma -> B_sigma j qdot_j, the elimination (7)."""
        s = self.system
        B = self.dependent_velocity_matrix
        qdot_i = sp.Matrix(s.independent_velocities)
        return {v: (B[k, :] * qdot_i)[0] for k, v in enumerate(s.dependent_velocities)}

    def eliminate_dependent_velocities(self, expr: sp.Expr) -> sp.Expr:
        """`expr` with the dependent velocities replaced by (7)."""
        subs = self.dependent_velocity_substitution
        return expr.xreplace(subs) if subs else expr

    @cached_property
    def acceleration_bias(self) -> sp.Matrix:
        """:math:`\\gamma = \\dot F_q \\dot q`, so that :math:`\\ddot F = F_q\\ddot q + \\gamma`."""
        s = self.system
        v = sp.Matrix(s.all_velocities)
        first = self.constraint_jacobian * v
        return first.jacobian(sp.Matrix(s.coordinates)) * v


class FormEquations(abc.ABC):
    """One form of the equations of motion, :math:`M\\ddot y = f`, of a
    :class:`ConstrainedSystem`, derived symbolically and lazily.

    Both forms share the constraints' :class:`ConstraintKinematics` (pass one to the
    second form to derive B(q) once). ``mass_matrix`` and ``forcing`` are the form's
    :math:`M` and :math:`f`; ``actuator_rates`` the actuator states' rates in the form's
    variables."""

    #: The form's name, as the harness and :class:`~reduced_model.simulation.FormRunner`
    #: spell it.
    name: str

    def __init__(self, system: ConstrainedSystem,
                 kinematics: ConstraintKinematics | None = None):
        if kinematics is not None and kinematics.system is not system:
            raise ValueError("kinematics: derived for another system")
        self.system = system
        self.kinematics = kinematics or ConstraintKinematics(system)

    @property
    @abc.abstractmethod
    def mass_matrix(self) -> sp.Matrix: ...

    @property
    @abc.abstractmethod
    def forcing(self) -> sp.Matrix: ...

    @property
    @abc.abstractmethod
    def actuator_rates(self) -> sp.Matrix: ...

    @property
    @abc.abstractmethod
    def dimension(self) -> int:
        """Unknowns of the form in normal form, mechanics only (the paper's count)."""


class RedundantForm(FormEquations):
    """Shulgin's equations in redundant coordinates (8):
    :math:`M^*(q)\\,\\ddot q_i = f^*(q, \\dot q_i, x, u)`, :math:`\\dot q_d = B\\dot q_i`;
    state dimension 2n+m."""

    name = "redundant"

    @cached_property
    def reduced_kinetic_energy(self) -> sp.Expr:
        """:math:`T^*(q, \\dot q_i)`: `T` with the dependent velocities eliminated by (7)."""
        return self.kinematics.eliminate_dependent_velocities(self.system.kinetic_energy)

    @cached_property
    def _equations(self) -> tuple[sp.Matrix, sp.Matrix]:
        s = self.system
        kin = self.kinematics
        B = kin.dependent_velocity_matrix
        T_star = self.reduced_kinetic_energy
        q_i, q_d = s.independent, s.dependent
        qdot_i = s.independent_velocities
        all_rates = list(qdot_i) + [kin.dependent_velocity_substitution[v]
                                    for v in s.dependent_velocities]
        Pi = s.potential_energy
        forces = {q: kin.eliminate_dependent_velocities(sp.sympify(s.forces.get(q, 0)))
                  for q in s.coordinates}
        momenta = [sp.diff(T_star, v) for v in qdot_i]
        mass = sp.Matrix(s.n, s.n, lambda j, k: sp.diff(momenta[j], qdot_i[k]))
        forcing = []
        for j, qj in enumerate(q_i):
            # d/dt p_j minus its acceleration part: sum over every coordinate's rate.
            convective = sum(sp.diff(momenta[j], qa) * rate
                             for qa, rate in zip(s.coordinates, all_rates))
            rhs = sp.diff(T_star, qj) - sp.diff(Pi, qj) + forces[qj]
            for sigma, q_sigma in enumerate(q_d):
                rhs += B[sigma, j] * (sp.diff(T_star, q_sigma) - sp.diff(Pi, q_sigma)
                                      + forces[q_sigma])
            forcing.append(rhs - convective)
        return mass, sp.Matrix(forcing)

    @property
    def mass_matrix(self) -> sp.Matrix:
        """:math:`M^*(q)`, n x n."""
        return self._equations[0]

    @property
    def forcing(self) -> sp.Matrix:
        """:math:`f^*(q, \\dot q_i, x, u)`, n x 1."""
        return self._equations[1]

    @cached_property
    def actuator_rates(self) -> sp.Matrix:
        """Actuator-state rates with dependent velocities eliminated."""
        return sp.Matrix([self.kinematics.eliminate_dependent_velocities(sp.sympify(r))
                          for r in self.system.actuator_rates])

    @property
    def dimension(self) -> int:
        return 2 * self.system.n + self.system.m


class MultiplierForm(FormEquations):
    """The classical equations with multipliers (6): :math:`M\\ddot q = h + F_q^T\\lambda`
    with :math:`F_q\\ddot q = -\\gamma`; state 2(n+m) plus m multipliers, 2n+3m."""

    name = "multipliers"

    @cached_property
    def mass_matrix(self) -> sp.Matrix:
        """:math:`M(q)` = Hessian of `T` in all n+m velocities."""
        s = self.system
        v = sp.Matrix(s.all_velocities)
        return sp.hessian(s.kinetic_energy, v)

    @cached_property
    def forcing(self) -> sp.Matrix:
        """:math:`h(q,\\dot q,x,u)`."""
        s = self.system
        T = s.kinetic_energy
        rows = []
        for qi, vi in zip(s.coordinates, s.all_velocities):
            p = sp.diff(T, vi)
            convective = sum(sp.diff(p, qa) * va for qa, va in zip(s.coordinates, s.all_velocities))
            rows.append(sp.diff(T, qi) - sp.diff(s.potential_energy, qi)
                        + sp.sympify(s.forces.get(qi, 0)) - convective)
        return sp.Matrix(rows)

    @property
    def constraint_bias(self) -> sp.Matrix:
        """:math:`\\gamma` of the acceleration-level constraint."""
        return self.kinematics.acceleration_bias

    @cached_property
    def actuator_rates(self) -> sp.Matrix:
        """Actuator-state rates in all n+m velocities, as stated."""
        return sp.Matrix([sp.sympify(r) for r in self.system.actuator_rates])

    @property
    def dimension(self) -> int:
        return 2 * self.system.n + 3 * self.system.m
