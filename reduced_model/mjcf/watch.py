"""What MuJoCo applies beyond the equalities, for the harness: joint and tendon limits
(the exact model's unilateral constraints, :mod:`reduced_model.unilateral`), joint and
tendon frictionloss (the exact model's dry friction, :mod:`reduced_model.dry_friction`),
the force clamps (both models apply them; the harness reports how long each is active),
and what the exact model does not describe, to watch during a run: contacts."""

from __future__ import annotations

import numpy as np
import sympy as sp

from .coordinates import Coordinates
from .reading import Reader
from .records import ActuatorInfo, ContactInfo, ForceLimit, FrictionInfo, LimitInfo
from .reference import Reference


def limits(model, reader: Reader, coords: Coordinates, lengths: dict[int, sp.Expr],
           reference: Reference) -> list[LimitInfo]:
    """The joints' and the tendons' limits (none when limits or constraints are
    disabled), each with its value at the reference."""
    out: list[LimitInfo] = []
    if reader.off("LIMIT") or reader.off("CONSTRAINT"):
        return out
    for c in coords:
        if model.jnt_limited[c.joint_id]:
            out.append(LimitInfo("joint", c.name, c.symbol,
                                 tuple(float(x) for x in model.jnt_range[c.joint_id]),
                                 float(model.jnt_margin[c.joint_id]),
                                 float(reference.qpos[c.qposadr])))
    for t in lengths:
        if model.tendon_limited[t]:
            out.append(LimitInfo("tendon", reader.tendon_name[t], lengths[t],
                                 tuple(float(x) for x in model.tendon_range[t]),
                                 float(model.tendon_margin[t]),
                                 float(reference.evaluate([lengths[t]], (1,))[0])))
    return out


def frictions(model, reader: Reader, coords: Coordinates,
              lengths: dict[int, sp.Expr]) -> list[FrictionInfo]:
    """The joints' and the tendons' ``frictionloss`` (none when friction loss or
    constraints are disabled): the exact model's dry-friction rows."""
    out: list[FrictionInfo] = []
    if reader.off("FRICTIONLOSS") or reader.off("CONSTRAINT"):
        return out
    for c in coords:
        F = float(model.dof_frictionloss[c.dofadr])
        if F > 0:
            out.append(FrictionInfo("joint", c.name, c.symbol, F))
    for t in lengths:
        F = float(model.tendon_frictionloss[t])
        if F > 0:
            out.append(FrictionInfo("tendon", reader.tendon_name[t], lengths[t], F))
    return out


def force_limits(model, reader: Reader, coords: Coordinates, lengths: dict[int, sp.Expr],
                 actuators: list[ActuatorInfo], clamps=()) -> list[ForceLimit]:
    """The actuators' ``forcerange``, then the joints' and the tendons'
    ``actuatorfrcrange`` (each with the unclamped value it clamps: `clamps` from
    :func:`~reduced_model.mjcf.actuators.actuator_terms`)."""
    out = [ForceLimit("actuator", a.name, a.forcerange, a.force) for a in actuators
           if a.forcerange is not None]
    values = {(kind, name): value for kind, name, _, value in clamps}
    for c in coords:
        if model.jnt_actfrclimited[c.joint_id]:
            out.append(ForceLimit("joint", c.name,
                                  tuple(float(x) for x in model.jnt_actfrcrange[c.joint_id]),
                                  values.get(("joint", c.name))))
    for t in lengths:
        if model.tendon_actfrclimited[t]:
            out.append(ForceLimit("tendon", reader.tendon_name[t],
                                  tuple(float(x) for x in model.tendon_actfrcrange[t]),
                                  values.get(("tendon", reader.tendon_name[t]))))
    return out


def contacts(reader: Reader) -> ContactInfo:
    """The geom pairs that pass MuJoCo's static contact filters, and the explicit
    pairs (none when contacts or constraints are disabled)."""
    m = reader.m
    enabled = not (reader.off("CONTACT") or reader.off("CONSTRAINT"))
    pairs: list[tuple[str, str]] = []
    if enabled:
        weld = np.asarray(m.body_weldid)
        parent = np.asarray(m.body_parentid)
        excl = set(int(s) for s in np.asarray(m.exclude_signature).ravel())
        filterparent = not reader.off("FILTERPARENT")
        ct, ca = np.asarray(m.geom_contype), np.asarray(m.geom_conaffinity)
        gb = np.asarray(m.geom_bodyid)
        for g1 in range(m.ngeom):
            for g2 in range(g1 + 1, m.ngeom):
                if not ((ct[g1] & ca[g2]) or (ct[g2] & ca[g1])):
                    continue
                b1, b2 = int(gb[g1]), int(gb[g2])
                w1, w2 = int(weld[b1]), int(weld[b2])
                if w1 == w2:
                    continue
                if filterparent and w1 and w2 and (
                        w1 == int(weld[parent[w2]]) or w2 == int(weld[parent[w1]])):
                    continue
                if ((b1 << 16) + b2) in excl or ((b2 << 16) + b1) in excl:
                    continue
                pairs.append((reader.geom_name[g1], reader.geom_name[g2]))
        for k in range(m.npair):
            pair = (reader.geom_name[int(m.pair_geom1[k])], reader.geom_name[int(m.pair_geom2[k])])
            if pair not in pairs:
                pairs.append(pair)
    return ContactInfo(enabled=enabled, candidate_pairs=tuple(pairs))
