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

import sympy as sp

from ..drives import DCMotor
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


def actuator_terms(ctx: Context, actuators, kinds: dict[int, str], symbols,
                   lengths: dict[int, sp.Expr]) -> ActuatorTerms:
    """Every enabled actuator's record, input, current and its rate, force and armature
    (`symbols`: from :func:`actuator_symbols`)."""
    model, rd, params, coords = ctx.model, ctx.reader, ctx.params, ctx.coords
    out = ActuatorTerms()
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
        if motor is not None:
            # The motor's torque acts on its coordinate directly (the DCMotor carries the
            # gear); only the damping goes through the transmission.
            out.forces.append((motor.coordinate, motor.torque()))
            if total is not force:
                out.forces += coords.generalized_force(length, total - force)
        else:
            out.forces += coords.generalized_force(length, total)
        cadr = int(model.actuator_ctrladr[a])
        ctrlrange, forcerange = _ranges(ctx, a, cadr)
        out.infos.append(ActuatorInfo(
            name=an, actuator_id=a, kind=kind, transmission=transmission, target=target,
            gear=gear_v, input=u, current=cur if kind in WITH_CURRENT else None, motor=motor,
            force=force, length=length, ctrlrange=ctrlrange, forcerange=forcerange,
            ctrladr=cadr, **_activation_info(model, a, kind, cur)))
    return out


def _activation_info(model, a: int, kind: str, act) -> dict:
    """The ActuatorInfo fields of an actuator with dynamics (a motor's current: its
    actearly only; none for the others)."""
    if kind not in WITH_ACTIVATION:
        return ({"actearly": bool(model.actuator_actearly[a])} if kind in WITH_CURRENT
                else {})
    return {"activation": act, "actrange": _activation_range(model, a),
            "actearly": bool(model.actuator_actearly[a])}
