"""The energies: T (the bodies' kinetic energy and the armatures) and Pi (gravity and
the joints' and tendons' springs).

MuJoCo's conventions followed:

* Mass matrix: the bodies' kinetic energy plus ``dof_armature`` on the diagonal,
  ``tendon_armature`` J^T J and ``actuator_armature`` (moment^T moment; the actuators'
  stage adds it) (checked against ``mj_fullM`` in the tests).
* Passive forces (``computation/index.rst`` "Polynomial forces", joint/tendon
  ``stiffness``): spring f = -(a x + b x^2 + c x^3), x = qpos - qpos_spring (tendon:
  length - lengthspring), so Pi = a x^2/2 + b x^3/3 + c x^4/4; gravity -m g . x_com,
  gravity compensation ``body_gravcomp`` scales it by (1 - gravcomp).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import sympy as sp

from . import vectors as vec
from .context import Context
from .trigpoly import TrigPoly


def kinetic_terms(ctx: Context, bodies: Sequence[int]) -> list[sp.Expr]:
    """The bodies' kinetic energy, entry by entry of the mass matrix, and the joints'
    armatures."""
    model, v = ctx.model, ctx.coords.v
    terms = []
    for (i, k), poly in sorted(ctx.kinematics.mass_matrix(model, bodies).items()):
        entry = ctx.emitter.emit(poly)
        if entry == 0:
            continue
        if i == k:
            terms.append(sp.Rational(1, 2) * entry * v[i] ** 2)
        else:
            terms.append(entry * v[i] * v[k])
    for k, c in enumerate(ctx.coords):
        arm = float(model.dof_armature[c.dofadr])
        if arm:
            terms.append(sp.Rational(1, 2) * ctx.params.named(f"armature_{c.name}", arm,
                                                              f"dof_armature of joint {c.name!r}")
                         * v[k] ** 2)
    return terms


def tendon_armature_terms(ctx: Context, lengths: dict[int, sp.Expr]) -> list[sp.Expr]:
    """The tendons' armatures: armature * (dL/dt)^2 / 2."""
    model, names = ctx.model, ctx.reader.tendon_name
    terms = []
    for t in lengths:
        if model.tendon_armature[t]:
            arm = ctx.params.named(f"armature_{names[t]}", model.tendon_armature[t],
                                   f"tendon_armature of tendon {names[t]!r}")
            terms.append(sp.Rational(1, 2) * arm * ctx.coords.rate(lengths[t]) ** 2)
    return terms


def potential_terms(ctx: Context, bodies: Sequence[int],
                    lengths: dict[int, sp.Expr]) -> list[sp.Expr]:
    """Gravity (less the gravity compensation), then the joints' and the tendons'
    springs."""
    model, rd, params, q = ctx.model, ctx.reader, ctx.params, ctx.coords.q
    terms = []
    g = np.array(model.opt.gravity, dtype=float)
    if not rd.off("GRAVITY") and g.any():
        acc = TrigPoly()
        for b in bodies:
            mass = float(model.body_mass[b]) * (1.0 - float(model.body_gravcomp[b]))
            if mass:
                com = ctx.kinematics.point(b, model.body_ipos[b])
                acc.accumulate(vec.dot_const(g, com), -mass)
        terms.append(ctx.emitter.emit(acc.prune()))

    def spring(xdev, a, b3, c4, base, what):
        out = []
        for coef, power, tag in ((a, 2, ""), (b3, 3, "2"), (c4, 4, "3")):
            if coef:
                k = params.named(f"stiffness{tag}_{base}", coef,
                                 f"{what}: stiffness term x^{power - 1}")
                out.append(k * xdev ** power / power)
        return out

    if not rd.off("SPRING"):
        for k, c in enumerate(ctx.coords):
            a = float(model.jnt_stiffness[c.joint_id])
            b3, c4 = (float(x) for x in model.jnt_stiffnesspoly[c.joint_id])
            if a or b3 or c4:
                ref = params.named(f"springref_{c.name}", model.qpos_spring[c.qposadr],
                                   f"qpos_spring (springref) of joint {c.name!r}")
                terms += spring(q[k] - ref, a, b3, c4, c.name, f"joint {c.name!r}")
        for t in lengths:
            a = float(model.tendon_stiffness[t])
            b3, c4 = (float(x) for x in model.tendon_stiffnesspoly[t])
            if a or b3 or c4:
                tn = rd.tendon_name[t]
                ref = params.named(f"springlength_{tn}", model.tendon_lengthspring[t, 0],
                                   f"tendon_lengthspring of tendon {tn!r}")
                terms += spring(lengths[t] - ref, a, b3, c4, tn, f"tendon {tn!r}")
    return terms


def gravcomp_forces(ctx: Context, bodies: Sequence[int]) -> dict[sp.Symbol, sp.Expr]:
    """The gravity compensation's generalized force on every coordinate whose joint has
    ``actuatorgravcomp`` and ``actuatorfrcrange`` (MuJoCo adds it to qfrc_actuator there,
    before that joint's clamp: the actuators' stage clamps it with their sum): dW/dq for
    W = -sum_b gravcomp_b m_b g . x_com,b (the part of gravity :func:`potential_terms`
    leaves out, so -W's gradient is the compensation it already applies). Empty without
    such a joint, without gravity or without gravcomp."""
    model, rd = ctx.model, ctx.reader
    wanted = [c for c in ctx.coords if model.jnt_actgravcomp[c.joint_id]
              and model.jnt_actfrclimited[c.joint_id]]
    g = np.array(model.opt.gravity, dtype=float)
    if not wanted or rd.off("GRAVITY") or not g.any():
        return {}
    acc = TrigPoly()
    for b in bodies:
        mass = float(model.body_mass[b]) * float(model.body_gravcomp[b])
        if mass:
            com = ctx.kinematics.point(b, model.body_ipos[b])
            acc.accumulate(vec.dot_const(g, com), -mass)
    W = ctx.emitter.emit(acc.prune())
    out = {}
    for c in wanted:
        f = sp.diff(W, c.symbol)
        if f != 0:
            out[c.symbol] = f
    return out
