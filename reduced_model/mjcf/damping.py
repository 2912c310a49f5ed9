"""The dampers of the joints and the tendons, as generalized forces.

MuJoCo's convention followed (``computation/index.rst`` "Polynomial forces", joint/tendon
``damping``): damping f = -(a v + c v^3) (the anti-symmetrized b v|v| is refused).
"""

from __future__ import annotations

import sympy as sp

from .context import Context


def damping_forces(ctx: Context, lengths: dict[int, sp.Expr]) -> dict[sp.Symbol, list]:
    """Coordinate symbol -> the damping forces on it (joints first, then tendons)."""
    model, params = ctx.model, ctx.params
    q, v = ctx.coords.q, ctx.coords.v
    forces: dict[sp.Symbol, list] = {s: [] for s in q}
    if ctx.reader.off("DAMPER"):
        return forces
    for k, c in enumerate(ctx.coords):
        d1 = float(model.dof_damping[c.dofadr])
        d3 = float(model.dof_dampingpoly[c.dofadr, 1])
        if d1:
            forces[q[k]].append(-params.named(f"damping_{c.name}", d1,
                                              f"dof_damping of joint {c.name!r}") * v[k])
        if d3:
            forces[q[k]].append(-params.named(f"damping3_{c.name}", d3,
                                              f"dof_dampingpoly[1] of joint {c.name!r}")
                                * v[k] ** 3)
    for t in lengths:
        d1, d3 = float(model.tendon_damping[t]), float(model.tendon_dampingpoly[t, 1])
        if d1 or d3:
            tn = ctx.reader.tendon_name[t]
            Ldot = ctx.coords.rate(lengths[t])
            f = 0
            if d1:
                f -= params.named(f"damping_{tn}", d1, f"tendon_damping of {tn!r}") * Ldot
            if d3:
                f -= params.named(f"damping3_{tn}", d3,
                                  f"tendon_dampingpoly[1] of {tn!r}") * Ldot ** 3
            for s, f_s in ctx.coords.generalized_force(lengths[t], f):
                forces[s].append(f_s)
    return forces
