"""The records of a derivation: what :func:`~reduced_model.mjcf.derive_mjcf` returns
(:class:`DerivedModel` and the records it holds), and Shulgin's form evaluated
numerically for any derived system (:func:`shulgin_terms`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from ..constrained_system import ConstrainedSystem
from ..drives import DCMotor


@dataclass(frozen=True)
class Coordinate:
    """One coordinate of the system: a hinge or slide joint's qpos.

    ``symbol``/``velocity`` are the system's symbols, ``qposadr``/``dofadr`` the
    joint's addresses in MuJoCo's ``qpos``/``qvel``, ``qpos0`` its reference value
    (``ref``), ``independent`` whether it is one of the n independent coordinates.
    """

    joint: str
    joint_id: int
    kind: str
    symbol: sp.Symbol
    velocity: sp.Symbol
    qposadr: int
    dofadr: int
    qpos0: float
    independent: bool


@dataclass(frozen=True)
class ConstraintRow:
    """One scalar row of an equality: ``equality`` (name), ``eq_id``, ``row`` (its
    index within the equality), ``label`` (e.g. ``'x'``, ``'rot_z'``, ``'joint'``),
    ``kind`` (connect, weld, joint, tendon)."""

    equality: str
    eq_id: int
    row: int
    label: str
    kind: str


@dataclass(frozen=True)
class DroppedRow:
    """A constraint row dropped as redundant at the reference, and why."""

    row: ConstraintRow
    reason: str
    ratio: float


@dataclass(frozen=True)
class ActuatorInfo:
    """An actuator as the system sees it.

    ``kind``: ``'affine'`` (motor, position, velocity, damper, general with fixed or
    affine gain and affine bias), ``'dcmotor'`` (MuJoCo's, with inductance),
    ``'dcmotor-algebraic'`` (MuJoCo's without inductance: affine in voltage and
    velocity), ``'harness-dcmotor'`` (the harness's dyntype="user" form),
    ``'integrator'``, ``'filter'``, ``'filterexact'`` (an affine actuator with an
    activation state of that dyntype: position with timeconst, cylinder, intvelocity,
    general; its force is gain * act + bias).
    ``input`` is the system's input symbol (the clamped ctrl; the voltage of a DC
    motor), ``current`` the actuator state of a DC motor (else None), ``motor`` its
    :class:`~reduced_model.drives.DCMotor`, ``force`` the actuator force (scalar, in
    the transmission's units) and ``length`` its length expression, ``ctrlrange`` the
    clamp (None when unclamped), ``forcerange`` the range it is clamped to (None when
    unlimited): ``force`` is the force before that clamp. ``activation`` is the
    activation state of an actuator with dynamics (else None), ``actrange`` its range
    when ``actlimited``, in which the exact model holds it (a projected ODE; None
    otherwise), ``actearly`` MuJoCo's flag (the same ODE; MuJoCo's force then uses the
    next step's activation). :attr:`state` is the actuator's state, whichever it is.
    """

    name: str
    actuator_id: int
    kind: str
    transmission: str
    target: str
    gear: float
    input: sp.Symbol
    current: sp.Symbol | None
    motor: DCMotor | None
    force: sp.Expr
    length: sp.Expr
    ctrlrange: tuple[float, float] | None
    forcerange: tuple[float, float] | None
    ctrladr: int
    activation: sp.Symbol | None = None
    actrange: tuple[float, float] | None = None
    actearly: bool = False

    @property
    def state(self) -> sp.Symbol | None:
        """The actuator's state of the system: a DC motor's current, an activation, or
        None."""
        return self.current if self.current is not None else self.activation


@dataclass(frozen=True)
class TendonInfo:
    """A tendon that enters the dynamics: its ``kind`` (fixed/spatial), ``path`` (joint
    names with coefficients, or site names), ``length`` expression, what it carries
    (``roles``: spring, damper, armature, actuator, equality, limit) and its numbers."""

    name: str
    tendon_id: int
    kind: str
    path: tuple
    length: sp.Expr
    roles: tuple[str, ...]
    stiffness: tuple[float, float, float]
    springlength: float
    damping: tuple[float, float]
    armature: float
    length0: float


@dataclass(frozen=True)
class LimitInfo:
    """A joint or tendon limit: ``value`` kept within ``range`` moved inward by ``margin``
    (where MuJoCo's limit pushes to), which the harness gives the exact model as a
    unilateral constraint (:mod:`reduced_model.unilateral`). ``at_reference`` is the value
    at the reference configuration."""

    kind: str
    name: str
    value: sp.Expr
    range: tuple[float, float]
    margin: float
    at_reference: float


@dataclass(frozen=True)
class FrictionInfo:
    """A joint's or tendon's ``frictionloss``: dry friction of bound ``bound`` (N or N m) on
    ``value`` (the joint's coordinate, or the tendon's length), the exact model's switching
    rows (:mod:`reduced_model.dry_friction`)."""

    kind: str
    name: str
    value: sp.Expr
    bound: float


@dataclass(frozen=True)
class ForceLimit:
    """A force clamp, applied by MuJoCo and by the exact model alike (``mj_fwdActuation``'s
    order): an actuator's ``forcerange`` (``kind='actuator'``, on
    :attr:`ActuatorInfo.force`), a tendon's ``actuatorfrcrange`` (``kind='tendon'``, on the
    sum of the actuator forces on it, each scaled by bound / sum outside the range) or a
    joint's (``kind='joint'``, on the sum of the actuators' generalized forces on it).
    ``value`` is the unclamped quantity (None for a joint or tendon no actuator acts on):
    the harness reports per case how long it is outside ``range`` (the clamp active)."""

    kind: str
    name: str
    range: tuple[float, float]
    value: sp.Expr | None = None


@dataclass(frozen=True)
class ContactInfo:
    """Whether contacts can occur at all: ``enabled`` (contacts not disabled by a flag),
    ``candidate_pairs`` (geom name pairs that pass MuJoCo's static filters: contype/
    conaffinity, same or welded body, parent-child, exclude; plus explicit pairs). The
    harness checks ``mjData.ncon`` during a run; nothing here predicts whether two
    candidates touch."""

    enabled: bool
    candidate_pairs: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class ModelSettings:
    """The file's own settings, for the harness's "at the file's settings" run."""

    timestep: float
    integrator: str
    solver: str
    iterations: int
    tolerance: float
    cone: str
    jacobian: str
    impratio: float
    gravity: tuple[float, float, float]
    disabled: tuple[str, ...]
    enabled: tuple[str, ...]
    equality_solref: Mapping[str, tuple[float, ...]]
    equality_solimp: Mapping[str, tuple[float, ...]]


@dataclass(frozen=True)
class ReferenceInfo:
    """The reference configuration: ``name`` (``'qpos0'`` or the keyframe's name),
    MuJoCo's full ``qpos`` there, the coordinates' values (system order) and the
    largest |F| of the kept rows there (0 when the loops are closed); ``actuator_states``
    the actuator states' values there (system order: a keyframe's ``act`` for an
    activation, zero for qpos0 and for a DC motor's current)."""

    name: str
    qpos: np.ndarray
    coordinates: np.ndarray
    residual: float
    actuator_states: np.ndarray | None = None


@dataclass(frozen=True)
class ParameterInfo:
    """A parameter: its symbol, value and where it comes from."""

    symbol: sp.Symbol
    value: float
    source: str


@dataclass(frozen=True, eq=False)
class DerivedModel:
    """The engine's statement of an MJCF mechanism and everything the harness needs.

    Attributes
    ----------
    system : ConstrainedSystem
        T, Pi, F(q) = 0, Q, actuator states and inputs.
    parameters : numpy.ndarray
        Values of ``system.parameters``, in order.
    parameter_info : tuple of ParameterInfo
        Every parameter's symbol, value and source.
    coordinates : tuple of Coordinate
        In the system's order (independent first, then dependent).
    joint_symbols : mapping
        Joint name -> coordinate symbol.
    reference : ReferenceInfo
    constraint_rows : tuple of ConstraintRow
        The kept rows, in the order of ``system.constraints``.
    dropped_rows : tuple of DroppedRow
        Rows dropped as redundant at the reference, with the reason.
    rank_tolerance : float
        Relative tolerance of the rank decision.
    independent, dependent : tuple of str
        Joint names.
    independent_choice : str
        ``'pivoted QR'`` or ``'user'``.
    condition : float
        sigma_min / sigma_max of dF/dq_dependent at the reference (rows of each
        equality scaled to unit largest norm).
    actuators : tuple of ActuatorInfo
    tendons : tuple of TendonInfo
    limits : tuple of LimitInfo
    force_limits : tuple of ForceLimit
    contacts : ContactInfo
    settings : ModelSettings
    excluded : tuple of str
        What was left out and why (uncoupled free bodies, inactive equalities, ...).
    row_scale : tuple of float
        Per kept row, in the order of ``system.constraints``, its equality's largest row
        norm at the reference: condition (3) divides the rows by it, so that ``condition``
        here and the watch along a run measure the same quantity (rows of different
        equalities need not share units).
    """

    system: ConstrainedSystem
    parameters: np.ndarray
    parameter_info: tuple[ParameterInfo, ...]
    coordinates: tuple[Coordinate, ...]
    joint_symbols: Mapping[str, sp.Symbol]
    reference: ReferenceInfo
    constraint_rows: tuple[ConstraintRow, ...]
    dropped_rows: tuple[DroppedRow, ...]
    rank_tolerance: float
    independent: tuple[str, ...]
    dependent: tuple[str, ...]
    independent_choice: str
    condition: float
    actuators: tuple[ActuatorInfo, ...]
    tendons: tuple[TendonInfo, ...]
    limits: tuple[LimitInfo, ...]
    force_limits: tuple[ForceLimit, ...]
    contacts: ContactInfo
    settings: ModelSettings
    excluded: tuple[str, ...]
    nq: int
    nv: int
    row_scale: tuple[float, ...] = ()
    #: The joints' and tendons' frictionloss (dry friction), FrictionInfo each.
    frictions: tuple = ()
    _kinematics: Any = field(default=None, repr=False, compare=False)

    @property
    def actuator_inputs(self) -> dict[str, sp.Symbol]:
        """Actuator name -> the system's input symbol (its clamped ctrl; a DC motor's
        voltage)."""
        return {a.name: a.input for a in self.actuators}

    @property
    def actuator_currents(self) -> dict[str, sp.Symbol]:
        """DC motor name -> its armature current, an actuator state of the system."""
        return {a.name: a.current for a in self.actuators if a.current is not None}

    @property
    def actuator_activations(self) -> dict[str, sp.Symbol]:
        """Name of an actuator with dynamics (integrator, filter, filterexact) -> its
        activation, an actuator state of the system."""
        return {a.name: a.activation for a in self.actuators if a.activation is not None}

    # -- maps between the system's coordinates and MuJoCo's qpos/qvel -----------------
    def coordinate(self, joint: str) -> Coordinate:
        """The :class:`Coordinate` of joint `joint`."""
        for c in self.coordinates:
            if c.joint == joint:
                return c
        raise KeyError(f"joint={joint!r}: not a coordinate; coordinates are "
                       f"{', '.join(c.joint for c in self.coordinates)}")

    def to_mujoco(self, q: np.ndarray, w: np.ndarray | None = None):
        """MuJoCo's (qpos, qvel) from coordinates `q` (batch x (n+m), system order) and
        velocities `w` (same order; zero if None); joints outside the system keep
        their reference values, zero velocity. Shapes: batch x nq, batch x nv."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        qpos = np.tile(self.reference.qpos, (q.shape[0], 1))
        qvel = np.zeros((q.shape[0], self.nv))
        for k, c in enumerate(self.coordinates):
            qpos[:, c.qposadr] = q[:, k]
            if w is not None:
                qvel[:, c.dofadr] = np.atleast_2d(w)[:, k]
        return qpos, qvel

    def from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray | None = None):
        """Coordinates and velocities (system order) from MuJoCo's qpos/qvel
        (batch x nq / batch x nv)."""
        qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
        q = np.stack([qpos[:, c.qposadr] for c in self.coordinates], axis=1)
        if qvel is None:
            return q
        qvel = np.atleast_2d(np.asarray(qvel, dtype=float))
        return q, np.stack([qvel[:, c.dofadr] for c in self.coordinates], axis=1)

    def clamp_inputs(self, u: np.ndarray) -> np.ndarray:
        """Controls clamped as MuJoCo clamps ctrl (``ctrlrange`` when ``ctrllimited``):
        `u` is batch x inputs in ``system.inputs`` order; returns a new array."""
        u = np.array(np.atleast_2d(u), dtype=float)
        for k, act in enumerate(self.actuators):
            if act.ctrlrange is not None:
                u[:, k] = np.clip(u[:, k], act.ctrlrange[0], act.ctrlrange[1])
        return u

    def numeric(self, state_order: Sequence[sp.Symbol] | None = None):
        """The engine's :class:`~reduced_model.numeric.NumericModel` of the system."""
        from ..numeric import NumericModel
        return NumericModel(self.system, state_order)

    def body_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (batch x nbody x 3) and rotation matrices (batch x nbody x 3
        x 3) of every body frame (MuJoCo's ``xpos``/``xmat``) at coordinates `q`
        (batch x (n+m), system order), from this derivation's kinematics."""
        return self._kinematics.body_poses(np.atleast_2d(np.asarray(q, dtype=float)),
                                           self.coordinates)

    def report(self) -> str:
        """A short text summary: coordinates, dropped rows, the choice and its
        condition, actuators, what the harness must watch."""
        s = self.system
        lines = [f"{s.name}: n = {s.n} independent ({', '.join(self.independent)}), "
                 f"m = {s.m} dependent ({', '.join(self.dependent)}), "
                 f"{len(s.actuator_states)} actuator state(s), {len(s.inputs)} input(s), "
                 f"{len(self.parameters)} parameters",
                 f"reference {self.reference.name!r}: loop residual {self.reference.residual:.3g}",
                 f"independent coordinates by {self.independent_choice}: sigma_min/sigma_max "
                 f"of dF/dq_d = {self.condition:.3g}"]
        for d in self.dropped_rows:
            lines.append(f"dropped row {d.row.label} of {d.row.kind} {d.row.equality!r}: "
                         f"{d.reason}")
        for a in self.actuators:
            lines.append(f"actuator {a.name!r} ({a.kind}) on {a.transmission} {a.target!r}: "
                         f"input {a.input}" + (f", current {a.current}" if a.current else "")
                         + (f", activation {a.activation}" if a.activation is not None else "")
                         + (f" in actrange {a.actrange}" if a.actrange is not None else "")
                         + (" (actearly)" if a.actearly else ""))
        for lim in self.limits:
            lines.append(f"watch {lim.kind} limit {lim.name!r} in {lim.range} "
                         f"(at reference {lim.at_reference:.6g})")
        for f in self.force_limits:
            lines.append(f"clamp {f.kind} force {f.name!r} to {f.range}")
        for fr in self.frictions:
            lines.append(f"dry friction on {fr.kind} {fr.name!r}: frictionloss {fr.bound:g}")
        if self.contacts.enabled and self.contacts.candidate_pairs:
            lines.append(f"watch contacts: {len(self.contacts.candidate_pairs)} candidate "
                         "geom pair(s)")
        lines += [f"excluded: {e}" for e in self.excluded]
        return "\n".join(lines)


def shulgin_terms(numeric_model, q: np.ndarray, v: np.ndarray, x: np.ndarray, u: np.ndarray,
                  p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shulgin's form (8) at states, numerically, for any system (symbolic or projected):
    M* = S^T M S, f* = S^T (h + M c) with S = [I; B], B = -F_qd^-1 F_qi and
    c = [0; F_qd^-1 gamma], as the engine's projected path evaluates it.

    Parameters
    ----------
    numeric_model : reduced_model.numeric.NumericModel
    q : batch x (n+m) coordinates (system order); v : batch x n independent velocities;
    x : batch x actuator states; u : batch x inputs; p : the parameter vector.

    Returns
    -------
    M* (batch x n x n), f* (batch x n), B (batch x m x n).
    """
    s = numeric_model.system
    n = s.n
    Fq = numeric_model.constraint_jacobian(q, p)
    B = -np.linalg.solve(Fq[:, :, n:], Fq[:, :, :n])
    w = np.concatenate([v, np.einsum("bij,bj->bi", B, v)], axis=1)
    M = numeric_model.full_mass(q, p)
    h = numeric_model.full_forcing(q, w, x, u, p)
    gamma = numeric_model.constraint_bias(q, w, p)
    S = np.concatenate([np.broadcast_to(np.eye(n), (q.shape[0], n, n)), B], axis=1)
    c = np.concatenate([np.zeros((q.shape[0], n)),
                        np.linalg.solve(Fq[:, :, n:], gamma[..., None])[..., 0]], axis=1)
    Mstar = np.einsum("bai,bae,bej->bij", S, M, S)
    fstar = np.einsum("bai,ba->bi", S, h + np.einsum("bae,be->ba", M, c))
    return Mstar, fstar, B

