"""The constraint rows F(q) = 0 of the equalities, their values and Jacobian at the
reference, and the rows kept (the redundant ones dropped, with the reason).

MuJoCo's conventions followed, ``mj_instantiateEquality`` (engine_core_constraint.c;
``computation/index.rst`` "Equality"): ``connect`` residual = global anchor 1 - global
anchor 2; body form anchors ``eq_data[0:3]`` in body1 and ``eq_data[3:6]`` in body2,
the latter computed by MuJoCo's compiler at ``qpos0`` (so the constraint holds there;
XMLreference "equality/connect/anchor"), site form the two sites' positions. ``weld``:
position as connect with anchors ``eq_data[3:6]`` (body1) and ``eq_data[0:3]`` (body2);
orientation residual ``torquescale * vec(q)`` with q = conj(q_body2) q_body1 relpose
(``eq_data[6:10]``, computed by the compiler at qpos0 when not given). Written here
through the rotation E = R2^T R1 R_rel of q as ``torquescale * axial(E - E^T) / 4`` =
``torquescale * w * vec(q)``, w = cos(angle/2) its real part: MuJoCo's residual times
w, so the same zero set near the reference, the same rows and Jacobian wherever the weld
holds (w = 1), hence the same constrained motion, and a polynomial (no square root, no
sign choice of q). ``joint``: y - y0 = a0 + a1 (x - x0) + ... + a4 (x - x0)^4 with y0,
x0 the joints' ``qpos0`` (deviations from qpos0, not from a keyframe); ``tendon`` the
same in tendon lengths with ``tendon_length0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from . import vectors as vec
from .context import Context
from .reading import UnsupportedModelError
from .records import ConstraintRow, DroppedRow
from .reference import Reference
from .trigpoly import TrigPoly


@dataclass
class Rows:
    """The constraint rows, in order: each one's record, expression and, for the loop
    closures, its polynomial (times a numeric factor), from which the reference Jacobian
    is computed exactly (None: the Jacobian is taken from the expression); ``groups``
    the equality of each row."""

    records: list[ConstraintRow] = field(default_factory=list)
    exprs: list[sp.Expr] = field(default_factory=list)
    polys: list[tuple[float, TrigPoly] | None] = field(default_factory=list)
    groups: list[int] = field(default_factory=list)

    def add(self, equality: str, e: int, kind: str, labels, exprs, polys):
        for k, (lab, ex, poly) in enumerate(zip(labels, exprs, polys)):
            self.records.append(ConstraintRow(equality, e, k, lab, kind))
            self.exprs.append(ex)
            self.polys.append(poly)
            self.groups.append(e)


def _closure_rows(ctx: Context, e: int, rows: Rows):
    """The rows of a connect or weld."""
    model, mj, kin = ctx.model, ctx.reader.mj, ctx.kinematics
    et = int(model.eq_type[e])
    data = np.array(model.eq_data[e], dtype=float)
    o1, o2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
    site_form = int(model.eq_objtype[e]) == int(mj.mjtObj.mjOBJ_SITE)
    en = ctx.reader.eq_name[e]
    if site_form:
        b1, b2 = int(model.site_bodyid[o1]), int(model.site_bodyid[o2])
        p1 = kin.point(b1, model.site_pos[o1])
        p2 = kin.point(b2, model.site_pos[o2])
    elif et == int(mj.mjtEq.mjEQ_CONNECT):
        b1, b2 = o1, o2
        p1, p2 = kin.point(b1, data[0:3]), kin.point(b2, data[3:6])
    else:
        b1, b2 = o1, o2
        p1, p2 = kin.point(b1, data[3:6]), kin.point(b2, data[0:3])
    F = vec.sub(p1, p2)
    pos_rows = [ctx.emitter.emit(f) for f in F]
    if et == int(mj.mjtEq.mjEQ_CONNECT):
        rows.add(en, e, "connect", ("x", "y", "z"), pos_rows, [(1.0, f) for f in F])
        return
    if site_form:
        R1 = kin.rotation(b1, model.site_quat[o1])
        R2 = kin.rotation(b2, model.site_quat[o2])
        Rrel = np.eye(3)
    else:
        R1, R2 = kin.rotation(b1), kin.rotation(b2)
        Rrel = vec.quat2mat(data[6:10])
    # E = R2^T R1 Rrel (R1, R2 given by rows); the rotation rows are
    # torquescale * axial(E - E^T) / 4, i.e. torquescale * w * vec(q) for the
    # quaternion q = (w, vec) of E: MuJoCo's residual torquescale * vec(q) times
    # w = cos(angle/2), the same zero set near the reference and the same
    # Jacobian on it (so the same constrained motion), and no square root. The
    # products are written unexpanded (sums of products of the two rotations'
    # entries): expanded, a spatial loop's E has hundreds of frequencies.
    R1rel = [vec.mat_vec(Rrel.T, row) for row in R1]
    e1 = [[ctx.emitter.emit(R1rel[k][j]) for j in range(3)] for k in range(3)]
    e2 = [[ctx.emitter.emit(R2[k][i]) for i in range(3)] for k in range(3)]

    def E_sym(i, j):
        return sp.Add(*[e2[k][i] * e1[k][j] for k in range(3)])

    def E(i, j):
        acc = TrigPoly()
        for k in range(3):
            acc.accumulate_product(R2[k][i], R1rel[k][j])
        return acc.prune()
    pairs = ((2, 1), (0, 2), (1, 0))
    axial = [E(i, j) - E(j, i) for i, j in pairs]
    ts_v = float(data[10])
    ts = ctx.params.named(f"torquescale_{en}", ts_v, f"eq_data[10] (torquescale) of {en!r}")
    rot = [ts * (E_sym(i, j) - E_sym(j, i)) / 4 if axial[k] else sp.Integer(0)
           for k, (i, j) in enumerate(pairs)]
    rows.add(en, e, "weld", ("x", "y", "z", "rot_x", "rot_y", "rot_z"), pos_rows + rot,
             [(1.0, f) for f in F] + [(ts_v / 4, x) for x in axial])


def _polynomial_row(ctx: Context, e: int, rows: Rows, lengths: dict[int, sp.Expr]):
    """The row of a joint or tendon equality."""
    model, mj, params = ctx.model, ctx.reader.mj, ctx.params
    joint = int(model.eq_type[e]) == int(mj.mjtEq.mjEQ_JOINT)
    data = np.array(model.eq_data[e], dtype=float)
    o1, o2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
    en = ctx.reader.eq_name[e]

    def value_ref(obj):
        if joint:
            if obj not in ctx.coords.position:
                raise UnsupportedModelError(f"equality {en!r} (index {e}): joint "
                                            f"{ctx.reader.joint_name[obj]!r} is not a hinge or "
                                            "slide of the mechanism")
            k = ctx.coords.position[obj]
            c = ctx.coords[k]
            return ctx.coords.q[k], params.named(f"qpos0_{c.name}", c.qpos0,
                                                 f"qpos0 of joint {c.name!r}")
        tn = ctx.reader.tendon_name[obj]
        return lengths[obj], params.named(f"length0_{tn}", model.tendon_length0[obj],
                                          f"tendon_length0 of {tn!r}")
    y, y0 = value_ref(o1)
    expr = y - y0 - params.named(f"polycoef0_{en}", data[0], f"polycoef[0] of {en!r}")
    if o2 >= 0:
        xv, x0 = value_ref(o2)
        dx = xv - x0
        for k in range(1, 5):
            if data[k]:
                expr -= params.named(f"polycoef{k}_{en}", data[k],
                                     f"polycoef[{k}] of {en!r}") * dx ** k
    label = "joint" if joint else "tendon"
    rows.add(en, e, label, (label,), [expr], [None])


def constraint_rows(ctx: Context, equalities, lengths: dict[int, sp.Expr]) -> Rows:
    """The rows of every active equality, in equality order."""
    mj = ctx.reader.mj
    rows = Rows()
    for e in equalities:
        et = int(ctx.model.eq_type[e])
        if et in (int(mj.mjtEq.mjEQ_CONNECT), int(mj.mjtEq.mjEQ_WELD)):
            _closure_rows(ctx, e, rows)
        elif et in (int(mj.mjtEq.mjEQ_JOINT), int(mj.mjtEq.mjEQ_TENDON)):
            _polynomial_row(ctx, e, rows, lengths)
    return rows


def values_at_reference(rows: Rows, ctx: Context, reference: Reference
                        ) -> tuple[np.ndarray, np.ndarray]:
    """F and dF/dq at the reference: from the polynomials where a row has one, else
    from its expression."""
    coords = ctx.coords
    N = len(coords)
    q_ref = reference.q
    phi_ref = np.array([q_ref[k] - c.qpos0 for k, c in enumerate(coords) if c.kind == "hinge"])
    s_ref = np.array([q_ref[k] - c.qpos0 for k, c in enumerate(coords) if c.kind == "slide"])
    hcols = [k for k, c in enumerate(coords) if c.kind == "hinge"]
    scols = [k for k, c in enumerate(coords) if c.kind == "slide"]
    J_ref = np.zeros((len(rows.records), N))
    F_ref = np.zeros(len(rows.records))
    sym_rows = [k for k, poly in enumerate(rows.polys) if poly is None]
    for k, poly in enumerate(rows.polys):
        if poly is None:
            continue
        factor, tp = poly
        gh, gs = tp.gradient(phi_ref, s_ref)
        J_ref[k, hcols] = factor * gh
        J_ref[k, scols] = factor * gs
        F_ref[k] = factor * tp.evaluate(phi_ref[None, :], s_ref[None, :])[0]
    if sym_rows:
        Jsym = sp.Matrix([rows.exprs[k] for k in sym_rows]).jacobian(sp.Matrix(coords.q))
        J_ref[sym_rows] = reference.evaluate(list(Jsym), (len(sym_rows), N))
        F_ref[sym_rows] = reference.evaluate([rows.exprs[k] for k in sym_rows], (len(sym_rows),))
    return J_ref, F_ref


def scaled_rows(J: np.ndarray, groups: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Rows of each equality (group) divided by the group's largest row norm (rows of
    one equality share units; different equalities need not). Returns the scaled
    matrix and each row's scale (0 for a group whose rows are all zero)."""
    J = np.array(J, dtype=float)
    scale = np.zeros(J.shape[0])
    norms = np.linalg.norm(J, axis=1)
    for g in set(groups):
        rows = [k for k, gg in enumerate(groups) if gg == g]
        s = norms[rows].max() if rows else 0.0
        scale[rows] = s
    out = np.zeros_like(J)
    nz = scale > 0
    out[nz] = J[nz] / scale[nz, None]
    return out, scale


def qr_pivots(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column-pivoted QR (LAPACK geqp3): the pivot order and |diag R|."""
    from scipy.linalg import qr
    if A.size == 0:
        return np.arange(A.shape[1]), np.zeros(0)
    _, R, piv = qr(A, mode="economic", pivoting=True)
    return piv, np.abs(np.diag(R))


def default_rank_tol(shape) -> float:
    """max(rows, columns) * eps: numpy's matrix_rank convention. The Jacobian is
    evaluated from exact formulas, so a row that is a combination of others at the
    reference (the z row of a planar loop closed by a 3-D connect, a weld's rotation
    rows in a plane) comes out at round-off, ~eps relative, and every genuine row far
    above it."""
    return max(shape) * np.finfo(float).eps


def _rank_gap(ratios: np.ndarray, N: int, tol: float) -> str:
    """What a rigid verdict's pivots say: the widest gap that would leave a degree of
    freedom, as the rank tolerance that takes it. Loops a file closes only to its printed
    digits leave their redundant rows at that level (1e-8 for 8 decimals), not at
    round-off."""
    r = np.asarray(ratios, dtype=float)
    text = ", ".join(f"{x:.2g}" for x in r)
    keep = [j for j in range(1, min(len(r), N)) if r[j] > 0]
    if not keep:
        return f"pivots |R_kk|/|R_00| {text}; a nearly planar loop?"
    j = max(keep, key=lambda j: r[j - 1] / r[j])
    low, high = r[j], r[j - 1]
    suggest = float(f"{np.sqrt(low * high):.0e}")
    return (f"pivots |R_kk|/|R_00| {text}, against the rank tolerance {tol:.2g}; the widest "
            f"gap is between {high:.2g} and {low:.2g}: rows below it are redundant to the "
            f"file's own precision if its loops close only to its printed digits, and "
            f"rank_tol (the command line's --rank-tol) = {suggest:g} drops {len(r) - j} of "
            f"them and leaves {N - j} degree(s) of freedom; a nearly planar loop otherwise")


@dataclass(frozen=True)
class RankDecision:
    """The rows kept (indices, in row order) and dropped, with the row-scaled Jacobian
    at the reference (``scaled``), each row's scale and the relative tolerance used."""

    kept: list[int]
    dropped: list[DroppedRow]
    scaled: np.ndarray
    tolerance: float
    scale: np.ndarray


def keep_independent_rows(rows: Rows, J_ref: np.ndarray, rank_tol: float | None,
                          model_name: str, ref_name: str) -> RankDecision:
    """The rank decision by a column-pivoted QR of the row-scaled Jacobian's transpose;
    raises ValueError when no row, or no degree of freedom, is left."""
    Js, scale = scaled_rows(J_ref, rows.groups)
    tol = default_rank_tol(Js.shape) if rank_tol is None else float(rank_tol)
    piv, diag = qr_pivots(Js.T)
    top = diag[0] if diag.size and diag[0] > 0 else 0.0
    rank = int(np.sum(diag > tol * top)) if top > 0 else 0
    kept_idx = sorted(int(k) for k in piv[:rank])
    dropped: list[DroppedRow] = []
    for pos_, k in enumerate(piv):
        k = int(k)
        if k in kept_idx:
            continue
        if scale[k] == 0 or not Js[k].any():
            reason, ratio = "its Jacobian is zero at the reference", 0.0
        else:
            ratio = float(diag[pos_] / top) if pos_ < diag.size else 0.0
            reason = (f"it is a combination of the kept rows at the reference (pivot "
                      f"|R_kk|/|R_00| = {ratio:.3g} <= rank tolerance {tol:.3g})")
        dropped.append(DroppedRow(rows.records[k], reason, ratio))
    dropped.sort(key=lambda d: (d.row.eq_id, d.row.row))
    m_dep = len(kept_idx)
    N = Js.shape[1]
    if m_dep == 0:
        raise ValueError(f"model {model_name!r}: every constraint row is redundant at the "
                         f"reference {ref_name!r}")
    if m_dep >= N:
        raise ValueError(f"model {model_name!r}: {m_dep} independent constraint rows on {N} "
                         f"coordinates at the reference {ref_name!r}: no degree of freedom is left "
                         f"({_rank_gap(diag[:m_dep] / top, N, tol)})")
    return RankDecision(kept_idx, dropped, Js, tol, scale)
