"""The actuators: their inputs and DC motor currents, their forces and the generalized
forces, damping and armature these put on the coordinates.

MuJoCo's conventions followed (``engine_forward.c`` ``mj_fwdActuation``; XMLreference
actuator/general, /dcmotor): length l = gear * qpos (joint) or gear * tendon length,
velocity its rate; force = gain * ctrl + bias, gain ``gainprm[0]`` (fixed) or
``gainprm[0] + gainprm[1] l + gainprm[2] l'`` (affine), bias ``biasprm[0] + biasprm[1]
l + biasprm[2] l'`` (affine); generalized force = moment^T force, moment = gear dl/dq.
``motor``, ``position``, ``velocity``, ``damper`` compile to these. The control is
clamped to ``ctrlrange`` when ``ctrllimited`` (unless ``clampctrl`` is disabled): the
system's inputs are the *clamped* controls, and :meth:`DerivedModel.clamp_inputs`
applies the clamp. ``dcmotor`` (voltage input, plain): compiled ``gainprm[0]`` = R,
``gainprm[1]`` = K = sqrt(Kt Ke) (one constant for torque and back-EMF, XMLreference
dcmotor/motorconst), ``dynprm[0]`` = L/R (the electrical time constant); with it, di/dt
= (V/R - K/R l' - i)/(L/R) = (V - R i - K l')/L and force = K i (engine_forward.c,
``mjDYN_DCMOTOR``/``mjGAIN_DCMOTOR``): a :class:`reduced_model.drives.DCMotor` with La =
dynprm[0] gainprm[0], Ra = R and k1 = k2 = gear K. Without inductance (L = 0) the
current is algebraic: force = (K/R) V - (K^2/R) l', an affine actuator. The harness's
own DC motor (a ``general`` actuator with ``dyntype="user"``, ``dynprm = (La, Ra, k1)``,
fixed gain k2, whose activation is the armature current; harness/native/
armature_current.c) is the DCMotor with La, Ra, k1 and k2 reduced by the gear.

Activation dynamics (XMLreference general/dyntype; computation, "Stateful actuators"):
an affine actuator of dyntype integrator, filter or filterexact (``position`` with
``timeconst`` > 0 compiles to filterexact, ``cylinder`` to filter, ``intvelocity`` to
integrator) has one activation ``act_NAME``, an actuator state of the system, with
da/dt = ctrl (integrator) or (ctrl - a)/tau, tau = ``dynprm[0]`` (filter and
filterexact: the same ODE; MuJoCo steps the first by Euler and the second exactly), and
force = gain * act + bias: MuJoCo uses the activation in place of ctrl. -1/tau is a
parameter-only linear coefficient, which ETDRK4 integrates exactly. tau = 0 is refused
(MuJoCo divides by max(mjMINVAL, tau)). ``actlimited``/``actrange`` keeps the
activation in range: the system's ``actuator_ranges`` (a projected ODE, integrated by
:mod:`reduced_model.projection` with its switches located). ``actearly`` is the same ODE:
MuJoCo's force then takes the next step's activation (act + dt act_dot, or the exact
update), an O(dt) difference that vanishes as dt -> 0; it is recorded
(``ActuatorInfo.actearly``) and accepted, and the harness counts MuJoCo's order on such
a model as 1 (harness.mechanisms.from_mjcf). Refused (reading.py): delay, nsample,
muscle, more than one activation per actuator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..drives import DCMotor
from ..selections import Step
from .context import Context
from .reading import Reader, UnsupportedModelError
from .records import ActuatorInfo
from .symbols import Names

#: The actuator kinds whose armature current is a state of the system.
WITH_CURRENT = ("dcmotor", "harness-dcmotor")
#: The actuator kinds with an activation state (MuJoCo's dyntype of the same name).
WITH_ACTIVATION = ("integrator", "filter", "filterexact")


def actuator_symbols(reader: Reader, actuators, kinds: dict[int, str], names: Names
                     ) -> dict[int, tuple[sp.Symbol, sp.Symbol | None]]:
    """Actuator id -> (its input symbol, its state's symbol or None): the state is the
    current ``i_NAME`` of a DC motor, the activation ``act_NAME`` of an actuator with
    dynamics."""
    out = {}
    for a in actuators:
        an = reader.act_name[a]
        u = sp.Symbol(names.take(f"u_{an}"), real=True)
        if kinds[a] in WITH_CURRENT:
            out[a] = (u, sp.Symbol(names.take(f"i_{an}"), real=True))
        elif kinds[a] in WITH_ACTIVATION:
            out[a] = (u, sp.Symbol(names.take(f"act_{an}"), real=True))
        else:
            out[a] = (u, None)
    return out


@dataclass
class ActuatorTerms:
    """What the actuators add to the system, in actuator order: their records, inputs,
    states (the DC motors' currents) and the states' rates, kinetic energy terms (the
    actuator armatures) and generalized forces (coordinate symbol, force)."""

    infos: list[ActuatorInfo] = field(default_factory=list)
    inputs: list[sp.Symbol] = field(default_factory=list)
    states: list[sp.Symbol] = field(default_factory=list)
    rates: list[sp.Expr] = field(default_factory=list)
    kinetic: list[sp.Expr] = field(default_factory=list)
    forces: list[tuple[sp.Symbol, sp.Expr]] = field(default_factory=list)
    #: The joints' and tendons' actuatorfrcrange clamps: (kind, name, range, the total
    #: actuator force they clamp).
    clamps: list[tuple] = field(default_factory=list)


def _affine_force(ctx: Context, a: int, u, length, ldot) -> sp.Expr:
    model, P, an = ctx.model, ctx.params.named, ctx.reader.act_name[a]
    mj = ctx.reader.mj
    gp, bp = model.actuator_gainprm[a], model.actuator_biasprm[a]
    gain = P(f"gain_{an}", gp[0], f"gainprm[0] of {an!r}")
    if model.actuator_gaintype[a] == int(mj.mjtGain.mjGAIN_AFFINE):
        gain = (gain + P(f"gain1_{an}", gp[1], f"gainprm[1] of {an!r}") * length
                + P(f"gain2_{an}", gp[2], f"gainprm[2] of {an!r}") * ldot)
    force = gain * u
    if model.actuator_biastype[a] == int(mj.mjtBias.mjBIAS_AFFINE):
        force += (P(f"bias0_{an}", bp[0], f"biasprm[0] of {an!r}")
                  + P(f"bias1_{an}", bp[1], f"biasprm[1] of {an!r}") * length
                  + P(f"bias2_{an}", bp[2], f"biasprm[2] of {an!r}") * ldot)
    return force


def _activation_rate(ctx: Context, a: int, kind: str, u, act) -> sp.Expr:
    """d act/dt of MuJoCo's dyntype `kind` (engine_forward.c ``mj_fwdActuation``):
    integrator u, filter and filterexact (u - act)/tau, tau = dynprm[0] (> 0: the
    reader refuses tau = 0). -1/tau is a parameter-only linear coefficient, which the
    engine's ETDRK4 integrates exactly (``numeric.linear_coefficients``)."""
    if kind == "integrator":
        return u
    an = ctx.reader.act_name[a]
    tau = ctx.params.named(f"tau_{an}", ctx.model.actuator_dynprm[a, 0],
                           f"dynprm[0] (activation time constant) of {an!r}")
    return (u - act) / tau


def _activation_range(model, a: int) -> tuple[float, float] | None:
    """The activation's range when ``actlimited`` (None otherwise)."""
    if not model.actuator_actlimited[a]:
        return None
    return float(model.actuator_actrange[a, 0]), float(model.actuator_actrange[a, 1])


def _dcmotor_constants(ctx: Context, a: int):
    """The compiled dcmotor's resistance R and motor constant K."""
    model, P, an = ctx.model, ctx.params.named, ctx.reader.act_name[a]
    R = P(f"R_{an}", model.actuator_gainprm[a, 0], f"dcmotor resistance of {an!r}")
    K = P(f"K_{an}", model.actuator_gainprm[a, 1], f"dcmotor constant K = sqrt(Kt Ke) of {an!r}")
    return R, K


def _dc_motor(ctx: Context, a: int, kind: str, gear, u, current) -> DCMotor:
    """The DCMotor of MuJoCo's dcmotor with inductance, or of the harness's DC motor."""
    model, P, an = ctx.model, ctx.params.named, ctx.reader.act_name[a]
    if kind == "dcmotor":
        R, K = _dcmotor_constants(ctx, a)
        te = P(f"te_{an}", model.actuator_dynprm[a, 0],
               f"dcmotor electrical time constant L/R of {an!r}")
        La, Ra, k1, k2 = te * R, R, gear * K, gear * K
    else:
        La = P(f"La_{an}", model.actuator_dynprm[a, 0], f"dynprm[0] (La) of {an!r}")
        Ra = P(f"Ra_{an}", model.actuator_dynprm[a, 1], f"dynprm[1] (Ra) of {an!r}")
        k1 = gear * P(f"k1_{an}", model.actuator_dynprm[a, 2], f"dynprm[2] (k1) of {an!r}")
        k2 = gear * P(f"k2_{an}", model.actuator_gainprm[a, 0], f"gainprm[0] (k2) of {an!r}")
    coordinate = ctx.coords.q[ctx.coords.position[int(model.actuator_trnid[a, 0])]]
    return DCMotor(coordinate, current, u, La=La, Ra=Ra, k1=k1, k2=k2)


def _transmission(ctx: Context, a: int, lengths: dict[int, sp.Expr]):
    """The actuator's length before the gear (a coordinate or a tendon's length), its
    target's name and the transmission's kind."""
    model, rd, coords = ctx.model, ctx.reader, ctx.coords
    an = rd.act_name[a]
    if int(model.actuator_trntype[a]) == int(rd.mj.mjtTrn.mjTRN_TENDON):
        t = int(model.actuator_trnid[a, 0])
        return lengths[t], rd.tendon_name[t], "tendon"
    j = int(model.actuator_trnid[a, 0])
    if j not in coords.position:
        raise UnsupportedModelError(f"actuator {an!r} (index {a}): joint {rd.joint_name[j]!r} "
                                    "is not a hinge or slide of the mechanism")
    return coords.q[coords.position[j]], rd.joint_name[j], "joint"


def _ranges(ctx: Context, a: int, cadr: int):
    """The control's clamp (None when unclamped) and the force's range (None when
    unlimited)."""
    model = ctx.model
    ctrlrange = None
    if model.actuator_ctrllimited[cadr] and not ctx.reader.off("CLAMPCTRL"):
        ctrlrange = (float(model.actuator_ctrlrange[cadr, 0]),
                     float(model.actuator_ctrlrange[cadr, 1]))
    forcerange = None
    if model.actuator_forcelimited[a]:
        forcerange = (float(model.actuator_forcerange[a, 0]),
                      float(model.actuator_forcerange[a, 1]))
    return ctrlrange, forcerange


def clip(value: sp.Expr, bounds) -> sp.Expr:
    """`value` clamped to `bounds` (lo, hi: parameter symbols or exact numbers, None for
    an open end) as MuJoCo clamps it (``mju_clip``: below the low end the low end, above
    the high end the high end), as ``Min(Max(value, lo), hi)``; `bounds` None: `value`."""
    if bounds is None:
        return value
    lo, hi = bounds
    out = value
    if lo is not None:
        out = sp.Max(out, lo)
    if hi is not None:
        out = sp.Min(out, hi)
    return out


def _bounds(ctx: Context, base: str, rng, what: str):
    """The range `rng` as parameters ``{base}_lo``/``{base}_hi`` (None for an infinite
    end): every number of the expressions is a parameter (the package docstring)."""
    lo, hi = (float(x) for x in rng)
    P = ctx.params.named
    return (P(f"{base}_lo", lo, f"low end of {what}") if np.isfinite(lo) else None,
            P(f"{base}_hi", hi, f"high end of {what}") if np.isfinite(hi) else None)


def _tendon_factor(total: sp.Expr, bound, value: float, *, above: bool) -> sp.Expr:
    """MuJoCo's factor on a tendon's actuator forces for one end of its
    ``actuatorfrcrange`` (``mj_fwdActuation``: force *= bound / total where total is
    beyond the end, else unchanged): bound / Max(total, bound) for the high end (`above`),
    bound / Min(total, bound) for the low one, exactly 1 inside (x / x is 1 in IEEE); at
    a zero end (`value` 0) bound / total is 0 beyond it, so the factor is a selection, 1
    on the range's side (total == 0 included: MuJoCo scales only strictly beyond) and 0
    beyond: Step(-total) for a high end 0, Step(total) for a low end 0; None: no end."""
    if value == 0.0:
        return Step(-total) if above else Step(total)
    if bound is None:
        return sp.Integer(1)
    return bound / (sp.Max(total, bound) if above else sp.Min(total, bound))


def _clamped_forces(ctx: Context, pending, gravcomp: dict):
    """The generalized forces of the actuators' (clamped) forces, in MuJoCo's order
    (``mj_fwdActuation``): each actuator's force is already clamped to its
    ``forcerange``; then a tendon's ``actuatorfrcrange`` scales every actuator force on
    it by bound / total where their total leaves the range; then the generalized forces
    moment^T force are summed per joint and a joint's ``actuatorfrcrange`` clamps that
    sum (MuJoCo's ``qfrc_actuator``: actuator damping is passive there, so it is not in
    the sum). `pending`: (transmission, tendon id or None, length, force) per actuator.
    Returns (coordinate, force) pairs and the joint and tendon clamps as
    ``(kind, name, range, unclamped value)``."""
    model, rd, coords = ctx.model, ctx.reader, ctx.coords
    clamps = []
    totals: dict[int, sp.Expr] = {}
    for t, _, force in pending:
        if t is not None and model.tendon_actfrclimited[t]:
            totals[t] = totals.get(t, sp.Integer(0)) + force
    scale = {}
    for t, total in totals.items():
        lo, hi = (float(x) for x in model.tendon_actfrcrange[t])
        if not lo <= 0 <= hi:
            raise UnsupportedModelError(
                f"tendon {rd.tendon_name[t]!r} (index {t}): actuatorfrcrange [{lo:g}, {hi:g}] "
                "does not contain 0 (MuJoCo then scales a zero total by a bound / 0)")
        tn = rd.tendon_name[t]
        # A zero end is structural (a selection, no parameter): only the others are.
        slo, shi = _bounds(ctx, f"actfrc_{tn}", (lo or -np.inf, hi or np.inf),
                           f"actuatorfrcrange of tendon {tn!r}")
        scale[t] = (_tendon_factor(total, shi, hi, above=True)
                    * _tendon_factor(total, slo, lo, above=False))
        clamps.append(("tendon", rd.tendon_name[t], (lo, hi), total))
    per_q: dict[sp.Symbol, list[sp.Expr]] = {}
    for t, length, force in pending:
        if t in scale:
            force = force * scale[t]
        for q, f in coords.generalized_force(length, force):
            per_q.setdefault(q, []).append(f)
    for q, f in gravcomp.items():
        per_q.setdefault(q, [])
    out = []
    for q, fs in per_q.items():
        c = coords[coords.q.index(q)]
        if q in gravcomp:
            fs = fs + [gravcomp[q]]
            out.append((q, -gravcomp[q]))
        total = sp.Add(*fs)
        if model.jnt_actfrclimited[c.joint_id]:
            rng = tuple(float(x) for x in model.jnt_actfrcrange[c.joint_id])
            clamps.append(("joint", c.name, rng, total))
            out.append((q, clip(total, _bounds(ctx, f"actfrc_{c.name}", rng,
                                               f"actuatorfrcrange of joint {c.name!r}"))))
        else:
            out += [(q, f) for f in fs]
    return out, clamps


def actuator_terms(ctx: Context, actuators, kinds: dict[int, str], symbols,
                   lengths: dict[int, sp.Expr], gravcomp=None) -> ActuatorTerms:
    """Every enabled actuator's record, input, current and its rate, force and armature
    (`symbols`: from :func:`actuator_symbols`); `gravcomp`: the gravity compensation on
    the coordinates of joints with ``actuatorgravcomp`` and ``actuatorfrcrange``
    (:func:`~reduced_model.mjcf.energies.gravcomp_forces`), clamped with their actuators'
    sum as MuJoCo does."""
    model, rd, params, coords = ctx.model, ctx.reader, ctx.params, ctx.coords
    out = ActuatorTerms()
    # A model with a clamp (forcerange, a joint's or tendon's actuatorfrcrange) has its
    # actuator forces gathered and clamped as MuJoCo clamps them (_clamped_forces); one
    # without keeps the expressions it always had.
    clamping = any(model.actuator_forcelimited[a] for a in actuators) or any(
        model.jnt_actfrclimited[c.joint_id] for c in coords) or any(
        model.tendon_actfrclimited[t] for t in lengths)
    pending = []
    for a in actuators:
        an = rd.act_name[a]
        kind = kinds[a]
        u, cur = symbols[a]
        oadr = int(model.actuator_outadr[a])
        gear_v = float(model.actuator_gear[oadr, 0])
        gear = params.named(f"gear_{an}", gear_v, f"actuator_gear[0] of {an!r}")
        base_len, target, transmission = _transmission(ctx, a, lengths)
        length = gear * base_len
        ldot = coords.rate(length)
        motor = None
        if kind == "affine":
            force = _affine_force(ctx, a, u, length, ldot)
        elif kind in WITH_ACTIVATION:
            # MuJoCo's force uses the activation in place of ctrl: gain * act + bias.
            force = _affine_force(ctx, a, cur, length, ldot)
            out.states.append(cur)
            out.rates.append(_activation_rate(ctx, a, kind, u, cur))
        elif kind == "dcmotor-algebraic":
            R, K = _dcmotor_constants(ctx, a)
            force = K / R * u - K * K / R * ldot
        else:
            motor = _dc_motor(ctx, a, kind, gear, u, cur)
            force = motor.torque() / gear
            out.states.append(cur)
            out.rates.append(motor.current_rate(coords.v[coords.q.index(motor.coordinate)]))
        out.inputs.append(u)
        # Generalized force: moment^T force, moment = dl/dq; actuator damping likewise.
        total = force
        if model.actuator_damping[a] or model.actuator_dampingpoly[a, 1]:
            if not rd.off("DAMPER"):
                if model.actuator_damping[a]:
                    total -= params.named(f"damping_{an}", model.actuator_damping[a],
                                          f"actuator_damping of {an!r}") * ldot
                if model.actuator_dampingpoly[a, 1]:
                    total -= params.named(f"damping3_{an}", model.actuator_dampingpoly[a, 1],
                                          f"actuator_dampingpoly[1] of {an!r}") * ldot ** 3
        if model.actuator_armature[a]:
            arm = params.named(f"armature_{an}", model.actuator_armature[a],
                               f"actuator_armature of {an!r}")
            out.kinetic.append(sp.Rational(1, 2) * arm * ldot ** 2)
        cadr = int(model.actuator_ctrladr[a])
        ctrlrange, forcerange = _ranges(ctx, a, cadr)
        if clamping:
            tendon = (int(model.actuator_trnid[a, 0]) if transmission == "tendon" else None)
            bounds = None if forcerange is None else _bounds(
                ctx, f"frc_{an}", forcerange, f"forcerange of {an!r}")
            pending.append((tendon, length, clip(force, bounds)))
            if total is not force:
                out.forces += coords.generalized_force(length, total - force)
        elif motor is not None:
            # The motor's torque acts on its coordinate directly (the DCMotor carries the
            # gear); only the damping goes through the transmission.
            out.forces.append((motor.coordinate, motor.torque()))
            if total is not force:
                out.forces += coords.generalized_force(length, total - force)
        else:
            out.forces += coords.generalized_force(length, total)
        out.infos.append(ActuatorInfo(
            name=an, actuator_id=a, kind=kind, transmission=transmission, target=target,
            gear=gear_v, input=u, current=cur if kind in WITH_CURRENT else None, motor=motor,
            force=force, length=length, ctrlrange=ctrlrange, forcerange=forcerange,
            ctrladr=cadr, **_activation_info(model, a, kind, cur)))
    if clamping:
        forces, out.clamps = _clamped_forces(ctx, pending, gravcomp or {})
        out.forces += forces
    return out


def _activation_info(model, a: int, kind: str, act) -> dict:
    """The ActuatorInfo fields of an actuator with dynamics (a motor's current: its
    actearly only; none for the others)."""
    if kind not in WITH_ACTIVATION:
        return ({"actearly": bool(model.actuator_actearly[a])} if kind in WITH_CURRENT
                else {})
    return {"activation": act, "actrange": _activation_range(model, a),
            "actearly": bool(model.actuator_actearly[a])}
