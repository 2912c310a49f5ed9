"""The tendons that carry anything: their lengths as expressions in the coordinates.

MuJoCo's convention followed: a fixed tendon's length is sum coef * qpos (not qpos -
qpos0); a spatial one's the sum of its site-to-site distances.
"""

from __future__ import annotations

import sympy as sp

from . import vectors as vec
from .context import Context
from .reading import UnsupportedModelError
from .records import TendonInfo
from .trigpoly import TrigPoly


def _fixed_length(ctx: Context, t: int) -> tuple[sp.Expr, tuple]:
    model, rd, coords = ctx.model, ctx.reader, ctx.coords
    adr, num = int(model.tendon_adr[t]), int(model.tendon_num[t])
    tn = rd.tendon_name[t]
    terms, path = [], []
    for w in range(adr, adr + num):
        j = int(model.wrap_objid[w])
        jn = rd.joint_name[j]
        if j not in coords.position:
            raise UnsupportedModelError(f"tendon {tn!r} (index {t}): a fixed tendon on joint "
                                        f"{jn!r}, not a hinge or slide of the mechanism, is not "
                                        "supported")
        coef = float(model.wrap_prm[w])
        terms.append(ctx.params.named(f"coef_{tn}_{jn}", coef,
                                      f"coefficient of joint {jn!r} in tendon {tn!r}")
                     * coords.q[coords.position[j]])
        path.append((jn, coef))
    return sp.Add(*terms), tuple(path)


def _spatial_length(ctx: Context, t: int) -> tuple[sp.Expr, tuple]:
    model = ctx.model
    adr, num = int(model.tendon_adr[t]), int(model.tendon_num[t])
    sites = [int(model.wrap_objid[w]) for w in range(adr, adr + num)]
    pts = [ctx.kinematics.point(int(model.site_bodyid[s]), model.site_pos[s]) for s in sites]
    segs = []
    for a, b in zip(pts[:-1], pts[1:]):
        d = vec.sub(b, a)
        segs.append(sp.sqrt(ctx.emitter.emit(vec.accumulate_dot(TrigPoly(), d, d).prune())))
    return sp.Add(*segs), tuple(ctx.reader.site_name[s] for s in sites)


def tendon_lengths(ctx: Context, roles: dict[int, list[str]]
                   ) -> tuple[list[TendonInfo], dict[int, sp.Expr]]:
    """The records of the tendons with a role, and tendon id -> length expression."""
    model, mj = ctx.model, ctx.reader.mj
    tendons: list[TendonInfo] = []
    lengths: dict[int, sp.Expr] = {}
    for t in range(model.ntendon):
        if not roles[t]:
            continue
        fixed = model.tendon_type[t] == int(mj.mjtTendon.mjTENDON_FIXED)
        L, path = _fixed_length(ctx, t) if fixed else _spatial_length(ctx, t)
        lengths[t] = L
        tendons.append(TendonInfo(
            name=ctx.reader.tendon_name[t], tendon_id=t, kind="fixed" if fixed else "spatial",
            path=path, length=L, roles=tuple(roles[t]),
            stiffness=(float(model.tendon_stiffness[t]),)
            + tuple(float(x) for x in model.tendon_stiffnesspoly[t]),
            springlength=float(model.tendon_lengthspring[t, 0]),
            damping=(float(model.tendon_damping[t]), float(model.tendon_dampingpoly[t, 1])),
            armature=float(model.tendon_armature[t]), length0=float(model.tendon_length0[t])))
    return tendons, lengths
