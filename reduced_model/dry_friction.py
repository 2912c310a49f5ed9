r"""Dry friction (MuJoCo's ``frictionloss``) as switching velocity-level constraints of
the exact model.

A friction row is a scalar ``value(q)`` (a joint coordinate, or a tendon's length) with
a load-independent bound :math:`F_j > 0` on its friction force. In the form's own
velocities :math:`y` (all n+m rates for the multiplier form, the n independent ones for
the redundant form) its rate is :math:`v_j = a_j y` and :math:`\dot v_j = a_j\dot y +
e_j`, with :math:`a_j` and :math:`e_j` built exactly as the limits' rows are
(:class:`~reduced_model.unilateral.HybridStepper.batch_terms`: :math:`A` or
:math:`AS_B`, the bias with the redundant form's :math:`s_0`). A friction force
:math:`\tau_j` on the row enters the form as :math:`W a_j^T\tau_j` (:math:`W` the
form's inverse mass on the bilateral tangent space), like a limit's multiplier.

Each row is, per case, either

* **sliding** with sign :math:`s_j = \pm 1` (the sign of :math:`v_j`): a constant
  force :math:`\tau_j = -F_j s_j` against its motion; or
* **stuck**: :math:`v_j = 0` held as one more equality row (:math:`\dot v_j = 0`); its
  friction force is that row's multiplier.

The accelerations of a mode (sliding signs, stuck set :math:`S`):

.. math:: \dot y = \dot y_{\rm free} + W A^T\tau,\qquad
          \tau_{\bar S} = -F_{\bar S}\odot s,\qquad
          A_S\dot y + e_S = 0 .

**Redundant stuck rows.** On a closed chain the stuck rows may outnumber the chain's
freedoms (the xArm hand: six rows, one freedom): :math:`D = A_SWA_S^T` is singular, the
motion (:math:`\dot y`, :math:`W A_S^T\tau_S`) is unique but :math:`\tau_S` is not. The
engine carries the minimum-norm :math:`\tau_S` (pseudo-inverse) for the motion, and
decides *sticking* on the set of all the friction forces that hold it:

.. math:: \rho = 1 - \min_{\tau:\ D\tau = r}\ \max_j |\tau_j|/F_j ,\qquad
          r = -(A_S\dot y_{\bar S} + e_S),

a linear programme over the null space of :math:`D` (:func:`stick_margin`;
``scipy.optimize.linprog``; closed form when :math:`D` is regular). The chain stays
stuck while :math:`\rho \ge 0` (a set of friction forces within the bounds exists); the
motion is compared, never the per-joint friction torques.

**Which rows slip: maximal dissipation.** At an instant the rows at rest
:math:`R` (:math:`v_R = 0`) take the friction forces :math:`\tau_R \in [-F_R, F_R]` of
the box-constrained complementarity problem at the acceleration level: with
:math:`\alpha = \dot v_R = D\tau_R + b` (:math:`D = A_RWA_R^T`, :math:`b = A_R\dot
y_{\bar R} + e_R`, the other rows' sliding forces in :math:`\dot y_{\bar R}`), for each
row :math:`j \in R`

.. math:: |\tau_j| < F_j \Rightarrow \alpha_j = 0,\qquad
          \tau_j = -F_j \Rightarrow \alpha_j \ge 0,\qquad
          \tau_j = +F_j \Rightarrow \alpha_j \le 0,

i.e. :math:`\tau_j\alpha_j = -F_j|\alpha_j|` (the friction dissipates at the maximal rate).
These are exactly the optimality conditions of the convex bounded QP
:math:`\min_{|\tau|\le F}\ \tfrac12\tau^TD\tau + b^T\tau` (:func:`box_friction`, solved
as the bounded least-squares problem :math:`\min\|C\tau + c\|` with :math:`D = C^TC`,
:math:`b = C^Tc`, by BVLS). Its accelerations :math:`\alpha` are unique even when
:math:`\tau_R` is not (D positive semi-definite); a row with :math:`\alpha_j = 0` sticks,
the others slide with :math:`s_j = \operatorname{sign}\alpha_j`.

**Events**, per case, located like the limits' (the Illinois root of the RK4 step's
continuous extension, :data:`reduced_model.unilateral.illinois_root`), the fixed step
grid kept:

* slip-to-stick: a sliding row's :math:`s_jv_j` turns negative; at the root the rows at
  rest (that row and the stuck ones) take the box problem: the row sticks (``stick``) or
  slides on, reversed (``reversal``);
* stick-to-slip: :math:`\rho` turns negative; the rows that slip, and their directions,
  are the box problem's at the step's end (where the lock is no longer feasible: at the
  root itself the problem is degenerate, :math:`\alpha = 0`), applied at the root
  (``slip``);
* a held input's jump at a control-period boundary settles the stuck rows again, and at
  t = 0 the rows with :math:`|v_j| \le` :data:`AT_REST` take the box problem.

Velocities are continuous at every friction event (no impulse). ``extra['dissipated']``
is the work of the sliding friction, :math:`\sum_j F_j\int|v_j|dt`, accumulated as
:math:`F_j|\Delta\,{\rm value}_j|` over each stretch a row slides with one sign (exact:
the value is monotone there).

**With limits** (:class:`FrictionRows` ``limits=``; every menagerie model with friction
has them) the limits' rows join the same machinery: the held set is the stuck friction rows
and the active limit rows, held together (minimum-norm multipliers); its margin is one LP
in which a limit's multiplier must stay >= 0 (``hold_margin``; its slack scaled by the
largest friction bound); the rows at rest take one bounded QP, a limit row with the bound
x >= 0 (its contact LCP), held when it presses (x > 0) and does not accelerate off; an
inactive limit row crossing its bound is the limits' located impact, plastic, through
:meth:`~reduced_model.unilateral.HybridStepper.impact` (the friction's bounded forces carry
no impulse), after which the rows at rest take the QP again; a held limit row that the
margin lets go is a ``release``. Events of the limits keep their kinds ('impact',
'release', 'contact').

Limitations (stated): a sliding row that stops and restarts within one step, or a limit
met and left within one step, is not seen; the located times carry RK4's own error,
O(h^4); where the stuck rows and the limits are redundant the split of the holding forces
between them is not unique (the motion is) and neither is whether a pressed limit counts
as in contact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import sympy as sp
from scipy.optimize import linprog, lsq_linear

from .integrators import ETDRK4, ZOHResult, steps_per
from .numeric import NumericModel
from .unilateral import (ON_LIMIT, Event, HybridStepper, LimitRows, UnilateralLimit,
                         illinois_root)

__all__ = ["FrictionRow", "FrictionRows", "FrictionStepper", "Mode", "box_friction",
           "bounded_rows", "hold_margin",
           "stick_margin", "integrate_friction", "AT_REST"]

#: |v_j| below which a row counts as at rest (a stick candidate).
AT_REST = 1e-9
#: A row of the box problem with |alpha_j| within this (relative to the problem's scale)
#: sticks.
STICK_ACC = 1e-9
EPS = np.finfo(float).eps
#: The held rows' D = A W A^T keeps its singular values above this (relative to the
#: largest) and takes the others as the rows' structural redundancy. The multiplier form's
#: W is a difference, M^-1 - M^-1 F^T (F M^-1 F^T)^-1 F M^-1, whose round-off on a model
#: with rows dropped at --rank-tol reaches ~1e-12 of its size (ToddlerBot's neck: its held
#: pitch rows' D had a "kept" 1.1e-12 beside a dropped 8.9e-13 at a 1e-12 cut, and the
#: forms differed by 6e-8 rad; the redundant form's D, 0.49 and 1.4e-16); 1e-9 stays above
#: that round-off and far below any conditioning a lock could be trusted at
#: (:meth:`FrictionStepper.held_conditioning` reports the smallest kept one).
RANK_CUT = 1e-9


@dataclass(frozen=True)
class FrictionRow:
    """One dry-friction row: ``value(q)`` (sympy) with force bound ``bound`` > 0; ``kind``
    ('joint'/'tendon') and ``name`` label its events."""

    kind: str
    name: str
    value: sp.Expr
    bound: float


class FrictionRows:
    """The friction rows, and the limits (``limits``, the joint and tendon limits held as
    unilateral rows, :class:`~reduced_model.unilateral.UnilateralLimit`) when the model has
    both, on a NumericModel: one :class:`~reduced_model.unilateral.LimitRows` whose first
    ``kf`` rows are the friction rows (each the value itself: lower bound 0, no upper) and
    the rest the limits' rows, generated once."""

    def __init__(self, numeric: NumericModel, rows: Sequence[FrictionRow],
                 limits: Sequence[UnilateralLimit] = ()):
        self.rows = tuple(rows)
        if any(not (r.bound > 0 and np.isfinite(r.bound)) for r in self.rows):
            raise ValueError("friction rows need finite bounds > 0")
        self.kf = len(self.rows)
        self.names = [r.name for r in self.rows]
        self.bound = np.array([float(r.bound) for r in self.rows])
        self.limits = tuple(limits)
        self.all_rows = LimitRows(numeric, [UnilateralLimit(r.kind, r.name, r.value, 0.0,
                                                            np.inf) for r in self.rows]
                                  + list(self.limits))
        #: The limits' rows, as indices into all_rows.
        self.limit_index = list(range(self.kf, len(self.all_rows.rows)))
        R = self.all_rows
        self.row_names = [R.names[i] for i in range(len(R.rows))]
        self.row_side = [R.side[i] for i in range(len(R.rows))]
        # Per row of all_rows: the multiplier's bounds (friction [-F, F]; a limit's >= 0).
        self.lo = np.concatenate([-self.bound, np.zeros(len(self.limit_index))])
        self.hi = np.concatenate([self.bound, np.full(len(self.limit_index), np.inf)])

    def values(self, q, p):
        """The friction rows' values, batch x friction rows."""
        return self.all_rows.values(q, p)[:, :self.kf]


@dataclass(frozen=True)
class Mode:
    """The state of a case: ``slide`` ((friction row, sign), ...), ``stuck`` friction rows
    and ``active`` limit rows (held on their limits; indices into ``all_rows``)."""

    slide: tuple = ()
    stuck: tuple = ()
    active: tuple = ()

    @property
    def signs(self):
        return dict(self.slide)

    @property
    def held(self) -> tuple:
        """The rows held as equalities: the stuck friction rows and the active limits."""
        return tuple(self.stuck) + tuple(self.active)


def bounded_rows(D: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    r"""The complementarity problem of rows at rest with multiplier bounds lo <= x <= hi
    (friction [-F, F], a limit [0, inf)): :math:`\min_{lo\le x\le hi}\ \tfrac12x^TDx+b^Tx`,
    D symmetric positive semi-definite; its optimality conditions are the rows' laws
    (module docstring: a friction row sticks inside its bound or slides against its
    acceleration at it; a limit row is held with x >= 0 or leaves with w >= 0). Returns
    (x, alpha = D x + b, residual), residual the part of b outside D's range."""
    D = (np.asarray(D, float) + np.asarray(D, float).T) / 2
    b = np.asarray(b, float)
    lam, V = np.linalg.eigh(D)
    keep = lam > RANK_CUT * max(float(lam.max(initial=0.0)), 1e-300)
    residual = float(np.linalg.norm(b - V[:, keep] @ (V[:, keep].T @ b)))
    if not keep.any():
        return np.clip(np.zeros_like(b), lo, hi), b.copy(), residual
    C = np.sqrt(lam[keep])[:, None] * V[:, keep].T
    c = (V[:, keep].T @ b) / np.sqrt(lam[keep])
    res = lsq_linear(C, -c, bounds=(lo, hi), method="bvls", tol=1e-14)
    x = np.clip(res.x, lo, hi)
    return x, D @ x + b, residual


def box_friction(D: np.ndarray, b: np.ndarray, F: np.ndarray):
    r"""The box-constrained friction problem of the rows at rest (module docstring):
    :math:`\min_{|\tau|\le F} \tfrac12\tau^TD\tau + b^T\tau`. Returns (tau, alpha = D tau
    + b, residual) (:func:`bounded_rows` with the bounds -F, F)."""
    F = np.asarray(F, float)
    return bounded_rows(D, b, -F, F)


def hold_margin(D: np.ndarray, r: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                scale: float = 1.0) -> tuple[float, np.ndarray]:
    r"""The margin of a held set: the largest s <= 1 such that some x with D x = r has
    every friction row (finite lo = -hi) within (1 - s) of its bound, |x_j| <= (1 - s)
    F_j, and every limit row (lo = 0, hi = inf) pressing with x_i >= s `scale`; and the
    minimum-norm x. s >= 0: the set holds (a linear programme over D's null space; its
    exact vertex; closed form when D is regular)."""
    D = (D + D.T) / 2
    U, sig, _ = np.linalg.svd(D)
    rank = int(np.sum(sig > RANK_CUT * max(float(sig.max(initial=0.0)), 1e-300)))
    x0 = U[:, :rank] @ ((U[:, :rank].T @ r) / sig[:rank])
    fric = np.isfinite(hi)
    F = np.where(fric, hi, 1.0)

    def slack(x):
        return np.where(fric, 1.0 - np.abs(x) / F, x / scale)
    s0 = float(min(1.0, np.min(slack(x0), initial=1.0)))
    N = U[:, rank:]
    if N.shape[1] == 0:
        return s0, x0
    # max s over (zeta, s), s <= 1: friction x_j + F_j s <= F_j, -x_j + F_j s <= F_j;
    # limit -x_i + scale s <= 0; with x = x0 + N zeta.
    d = N.shape[1]
    rows_, rhs = [], []
    for j in range(len(r)):
        if fric[j]:
            rows_ += [np.append(N[j], F[j]), np.append(-N[j], F[j])]
            rhs += [F[j] - x0[j], F[j] + x0[j]]
        else:
            rows_.append(np.append(-N[j], scale))
            rhs.append(x0[j])
    A_ub, b_ub = np.array(rows_), np.array(rhs)
    cost = np.zeros(d + 1)
    cost[-1] = -1.0
    lp = linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * d + [(None, 1.0)],
                 method="highs", options={"primal_feasibility_tolerance": 1e-10,
                                          "dual_feasibility_tolerance": 1e-10})
    if lp.status != 0:
        return s0, x0
    x = lp.x
    if x[-1] < 1.0 - 1e-12:
        # Polish the vertex: the d+1 tightest constraints, solved exactly.
        act = np.argsort(b_ub - A_ub @ x)[:d + 1]
        try:
            xe = np.linalg.solve(A_ub[act], b_ub[act])
            if np.all(A_ub @ xe <= b_ub + 1e-12 * max(1.0, float(np.abs(b_ub).max()))) and \
                    abs(xe[-1] - x[-1]) <= 1e-7:
                x = xe
        except np.linalg.LinAlgError:
            pass
    return max(s0, float(x[-1])), x0


def stick_margin(D: np.ndarray, r: np.ndarray, F: np.ndarray) -> tuple[float, np.ndarray]:
    r"""rho = 1 - min over tau with D tau = r of max_j |tau_j| / F_j, and the minimum-norm
    tau. rho >= 0: a set of friction forces within the bounds holds the lock
    (:func:`hold_margin` of friction rows alone)."""
    F = np.asarray(F, float)
    return hold_margin(D, r, -F, F)


class FrictionStepper:
    """One form of `numeric` at `p` with the friction rows (and limits) `rows`: the mode's
    right-hand side and step, the hold margin, the rows' complementarity problem and the
    limits' plastic impact, per case. `rhs` is the form's own (free) right-hand side,
    `linear` its ETDRK4 linear part."""

    def __init__(self, numeric: NumericModel, p: np.ndarray, rows: FrictionRows, *,
                 multiplier_form: bool, rhs: Callable, linear: np.ndarray, h: float):
        self.numeric, self.p, self.rows = numeric, np.asarray(p, float), rows
        self.F = rows.bound
        self.kf = rows.kf
        self.multiplier_form = multiplier_form
        self.rhs, self.linear, self.h = rhs, np.asarray(linear, float), float(h)
        # The limits' stepper carries the terms of all rows: W, the rows' gradients in the
        # form's velocities, their bias, the free accelerations; and the plastic impact.
        self.terms = HybridStepper(numeric, self.p, rows.all_rows,
                                   multiplier_form=multiplier_form, rhs=rhs,
                                   linear=self.linear, h=h)
        self.vel = self.terms.vel
        self.scale = float(self.F.max(initial=1.0))
        self._steppers: dict = {}

    # -- rates and values ------------------------------------------------------------
    def rates(self, z):
        """v_j per friction row, batch x friction rows."""
        return self.terms.gdot(z)[:, :self.kf]

    def values(self, z):
        return self.rows.values(self.terms.q(z), self.p)

    def g(self, z):
        """The limit rows' distances, batch x all rows (inf on the friction rows)."""
        g = self.terms.g(z)
        g[:, :self.kf] = np.inf
        return g

    # -- the mode's equations ----------------------------------------------------------
    def _forces(self, c, mode: Mode):
        """(x batch x rows with the sliding forces, W A^T, r of the held rows, D)."""
        nb, k = c.Ay.shape[0], c.Ay.shape[1]
        x = np.zeros((nb, k))
        for j, s in mode.slide:
            x[:, j] = -self.F[j] * s
        WAt = c.W @ np.swapaxes(c.Ay, 1, 2)
        H = list(mode.held)
        if not H:
            return x, WAt, None, None
        acc = c.acc_free + np.einsum("byk,bk->by", WAt, x)
        A = c.Ay[:, H]
        D = A @ WAt[:, :, H]
        r = -(np.einsum("brj,bj->br", A, acc) + c.e[:, H])
        return x, WAt, r, D

    def _held_forces(self, x, r, D, mode):
        if mode.held:
            # The minimum-norm holding forces (the motion is unique; the forces of
            # redundant rows are not).
            x[:, list(mode.held)] = (np.linalg.pinv(D, rcond=RANK_CUT, hermitian=True)
                                     @ r[..., None])[..., 0]
        return x

    def mode_rhs(self, mode: Mode):
        if not mode.slide and not mode.held:
            return self.rhs

        def rhs(z, u):
            out = self.rhs(z, u).copy()
            c = self.terms.batch_terms(z, u, out)
            x, WAt, r, D = self._forces(c, mode)
            x = self._held_forces(x, r, D, mode)
            out[:, self.vel] += np.einsum("byk,bk->by", WAt, x)
            return out
        return rhs

    def step(self, z, u, mode: Mode, h):
        key = (mode, float(h))
        st = self._steppers.get(key)
        if st is None:
            if len(self._steppers) > 256:
                self._steppers.clear()
            st = ETDRK4(self.mode_rhs(mode), self.linear, h)
            self._steppers[key] = st
        return st.step(z, u)

    def holding_forces(self, z, u, mode: Mode) -> np.ndarray:
        """The force of every row, batch x rows (friction rows first): -F s on sliding
        rows, the minimum-norm holding forces on held ones (unique when the rows are
        independent), zero on the others."""
        c = self.terms.batch_terms(z, u)
        x, _, r, D = self._forces(c, mode)
        return self._held_forces(x, r, D, mode)

    # -- holding -----------------------------------------------------------------------
    def margin(self, z, u, mode: Mode) -> float:
        """The held set's margin of one case (>= 0: it holds; :func:`hold_margin`)."""
        if not mode.held:
            return 1.0
        c = self.terms.batch_terms(z, u)
        _, _, r, D = self._forces(c, mode)
        H = list(mode.held)
        return hold_margin(D[0], r[0], self.rows.lo[H], self.rows.hi[H], self.scale)[0]

    def feasible(self, z, u, mode: Mode) -> np.ndarray:
        """Whether each case's held set holds (batch of bools): the minimum-norm forces
        within their bounds settle it without a programme; the others take the LP."""
        if not mode.held:
            return np.ones(len(z), bool)
        H = list(mode.held)
        c = self.terms.batch_terms(z, u)
        _, _, r, D = self._forces(c, mode)
        x = (np.linalg.pinv(D, rcond=RANK_CUT, hermitian=True) @ r[..., None])[..., 0]
        lo, hi = self.rows.lo[H], self.rows.hi[H]
        ok = np.all((x >= lo) & (x <= hi), axis=1)
        for b in np.flatnonzero(~ok):
            ok[b] = hold_margin(D[b], r[b], lo, hi, self.scale)[0] >= 0
        return ok

    def held_conditioning(self, z, u, mode: Mode) -> tuple[np.ndarray, np.ndarray]:
        """Per case, the locked rows' conditioning: sigma_r / sigma_1 of D = A_H W A_H^T
        over the singular values the holding forces keep (relative RANK_CUT and above), and
        the largest dropped one's sigma / sigma_1 (the structural redundancy: round-off).
        A kept ratio falling toward the cut means the held set nears a rank change that is
        not structural, where the minimum-norm forces lose their digits; (1, 0) without
        held rows."""
        nb = len(z)
        if not mode.held:
            return np.ones(nb), np.zeros(nb)
        c = self.terms.batch_terms(z, u)
        _, _, _, D = self._forces(c, mode)
        lam = np.linalg.eigvalsh((D + np.swapaxes(D, 1, 2)) / 2)[:, ::-1]
        top = np.maximum(lam[:, :1], 1e-300)
        ratio = np.clip(lam / top, 0.0, None)
        kept = ratio >= RANK_CUT
        smallest_kept = np.where(kept, ratio, np.inf).min(axis=1)
        largest_dropped = np.where(kept, 0.0, ratio).max(axis=1)
        return smallest_kept, largest_dropped

    def settle(self, z, u, mode: Mode, at_rest: Sequence[int]) -> tuple[Mode, np.ndarray]:
        """The complementarity problem of one case's rows `at_rest` (friction rows at
        v = 0, limit rows on their limits at rest; the other friction rows keep their
        sliding signs, the other limits are free): the new mode and the rows'
        accelerations alpha."""
        R = sorted(set(at_rest))
        slide = tuple((j, s) for j, s in mode.slide if j not in R)
        if not R:
            return Mode(slide, (), ()), np.zeros(0)
        c = self.terms.batch_terms(z, u)
        x, WAt, _, _ = self._forces(c, Mode(slide))
        acc = c.acc_free[0] + WAt[0] @ x[0]
        A = c.Ay[0, R]
        D = A @ WAt[0][:, R]
        b = A @ acc + c.e[0, R]
        x, alpha, _ = bounded_rows(D, b, self.rows.lo[R], self.rows.hi[R])
        scale = max(1.0, float(np.max(np.abs(b), initial=0.0)),
                    float(np.max(np.abs(D), initial=0.0)) * self.scale)
        stuck, active, new = [], [], list(slide)
        for j, a, xj in zip(R, alpha, x):
            if j >= self.kf:
                # A limit row is held when it presses (x > 0, as the limits' contact set
                # takes it) and does not accelerate off; one that friction alone can
                # hold is left free (a redundant lock's forces are not unique: should the
                # friction give way, the row is met again as an impact at zero speed).
                # A row already held stays so until it accelerates off (its release is
                # then a motion, not a choice among equal splits).
                if a <= STICK_ACC * scale and (xj > 1e-12 * self.scale or j in mode.active):
                    active.append(j)
            elif abs(a) <= STICK_ACC * scale:
                stuck.append(j)
            else:
                new.append((j, 1.0 if a > 0 else -1.0))
        return Mode(tuple(sorted(new)), tuple(stuck), tuple(active)), alpha


@dataclass
class _FCase:
    mode: Mode = field(default_factory=Mode)
    events: list = field(default_factory=list)
    work: float = 0.0
    dissipated: float = 0.0
    max_violation: float = 0.0
    held_kept: float = 1.0       # smallest kept sigma_r / sigma_1 of the locked rows
    held_dropped: float = 0.0    # largest dropped sigma / sigma_1


class _FRunner:
    def __init__(self, st: FrictionStepper, probes: Sequence[float] = ()):
        self.s = st
        self.probes = tuple(float(d) for d in probes)
        #: (case index, event, row, rate before, delay, time due) of the probes still open.
        self.pending: list = []
        self.index: dict = {}

    def probe(self, z, t: float, alive) -> None:
        """Close the impact probes due by `t` (a step's end) from the states `z` (as
        :func:`~reduced_model.unilateral.integrate_hybrid`'s: Event.rates_after); a stopped
        case's are dropped (unmeasured)."""
        keep = []
        for item in self.pending:
            b, ev, r, before, d, due = item
            if not alive[b]:
                continue
            if t >= due - 1e-12 * max(1.0, abs(due)):
                ev.rates_after[d] = float(self.s.terms.value_rates(z[b:b + 1])[0, r] - before)
            else:
                keep.append(item)
        self.pending = keep

    def work(self, case: _FCase, z0, z1):
        """Friction work over a stretch in one mode: F_j |delta value_j| on sliding rows."""
        if case.mode.slide:
            dv = self.s.values(z1)[0] - self.s.values(z0)[0]
            case.work += float(sum(self.s.F[j] * abs(dv[j]) for j, _ in case.mode.slide))

    def _record(self, case, t, old: Mode, new: Mode, rows, residual, before=None,
                after=None):
        o, n = old.signs, new.signs
        names, sides = self.s.rows.row_names, self.s.rows.row_side
        for j in rows:
            if j >= self.s.kf:
                if j in new.active and j not in old.active:
                    kind = "contact"
                elif j in old.active and j not in new.active:
                    kind = "release"
                else:
                    continue
                case.events.append(Event(t, names[j], sides[j], kind, residual=residual))
                continue
            if j in new.stuck and j not in old.stuck:
                kind, side = "stick", ""
            elif j in n and j in old.stuck:
                kind, side = "slip", "positive" if n[j] > 0 else "negative"
            elif j in n and j in o and n[j] != o[j]:
                kind, side = "reversal", "positive" if n[j] > 0 else "negative"
            else:
                continue
            case.events.append(Event(t, names[j], side, kind, residual=residual))

    def _at_rest(self, z, mode: Mode, vscale: float = 1.0) -> list[int]:
        """Friction rows at rest and limit rows on their limits at rest (or held)."""
        s = self.s
        v = s.rates(z)[0]
        g, gd = s.terms.g(z)[0], s.terms.gdot(z)[0]
        rest = [j for j in range(s.kf) if abs(v[j]) <= AT_REST * vscale]
        rest += [i for i in s.rows.limit_index
                 if i in mode.active or (g[i] <= ON_LIMIT and abs(gd[i]) <= AT_REST)]
        return rest

    def impact_and_settle(self, case: _FCase, z, u, t, residual=0.0, starting=False):
        """At an instant: the limits' plastic impact when a row on its limit moves in (the
        friction's bounded forces carry no impulse), then every row at rest takes the
        complementarity problem; the moving friction rows slide with their velocity's
        sign. Returns the (post-impact) state."""
        s = self.s
        g, gd = s.terms.g(z)[0], s.terms.gdot(z)[0]
        on = [i for i in s.rows.limit_index if g[i] <= ON_LIMIT]
        hit: list[int] = []
        if any(gd[i] < -AT_REST for i in on):
            before = z
            z, P, lost = s.terms.impact(z, u, on)
            case.dissipated += lost
            rates0, rates1 = s.terms.value_rates(before)[0], s.terms.value_rates(z)[0]
            hit = [i for i, Pi in zip(on, P) if Pi > 0]
            for i in hit:
                case.events.append(Event(t, s.rows.row_names[i], s.rows.row_side[i], "impact",
                                         float(rates1[i] - rates0[i]), lost, residual))
                lost = 0.0
                for d in self.probes:
                    self.pending.append((self.index[id(case)], case.events[-1], i,
                                         float(rates0[i]), d, t + d))
        old = case.mode
        v = s.rates(z)[0]
        vscale = max(1.0, float(np.max(np.abs(v), initial=0.0)))
        rest = self._at_rest(z, old, vscale)
        slide = tuple((j, 1.0 if v[j] > 0 else -1.0) for j in range(s.kf) if j not in rest)
        case.mode, _ = s.settle(z, u, Mode(slide, (), old.active), rest)
        # A run starting at rest starts stuck (no event); its limits in contact are
        # recorded as the limits' engine records them.
        stuck_before = tuple(j for j in rest if j < s.kf) if starting else old.stuck
        # (An impacted row joining the contact is its impact, not another event.)
        self._record(case, t, Mode(slide, stuck_before, old.active + tuple(hit)), case.mode,
                     rest, residual)
        return z

    def start(self, case: _FCase, z, u):
        g = self.s.terms.g(z)[0, self.s.rows.limit_index]
        if g.size and np.any(g < -ON_LIMIT):
            case.max_violation = float(-g.min())
        return self.impact_and_settle(case, z, u, 0.0, starting=True)

    def resettle(self, case: _FCase, z, u, t):
        """At a held input's jump: the held rows take the problem again."""
        if case.mode.held:
            old = case.mode
            case.mode, _ = self.s.settle(z, u, old, old.held)
            self._record(case, t, old, case.mode, old.held, 0.0)

    def advance(self, case: _FCase, z, u, t, h):
        s = self.s
        left = h
        for _ in range(64):
            mode = case.mode
            z1 = s.step(z, u, mode, left)
            v0, v1 = s.rates(z)[0], s.rates(z1)[0]
            cands = []
            for j, sg in mode.slide:
                f0, f1 = sg * v0[j], sg * v1[j]
                if f1 >= 0:
                    continue
                if f0 <= 0:
                    # At rest (or at round-off against its sign) at the step's start and
                    # going against its sign: settled here.
                    cands.append((0.0, j, "stop", abs(f0)))
                else:
                    def f(th, j=j, sg=sg):
                        return float(sg * s.rates(s.step(z, u, mode, th * left))[0, j])
                    th, ft = illinois_root(f, f0, f1, tol=4 * EPS * max(abs(f0), abs(f1)))
                    cands.append((th, j, "stop", abs(ft)))
            g0, g1 = s.g(z)[0], s.g(z1)[0]
            for i in s.rows.limit_index:
                if i in mode.active or g1[i] >= 0:
                    continue
                if g0[i] > 0:
                    def f(th, i=i):
                        return float(s.g(s.step(z, u, mode, th * left))[0, i])
                    tol = 4 * EPS * max(1.0, abs(s.rows.all_rows.bound[i]))
                    th, ft = illinois_root(f, g0[i], g1[i], tol=tol)
                    cands.append((th, i, "impact", abs(ft)))
                else:
                    cands.append((0.0, i, "impact", abs(g0[i])))
            if mode.held and not s.feasible(z1, u, mode)[0]:
                r0 = s.margin(z, u, mode)
                if r0 < 0:
                    cands.append((0.0, None, "break", abs(r0)))
                else:
                    def f(th):
                        return s.margin(s.step(z, u, mode, th * left), u, mode)
                    th, ft = illinois_root(f, r0, s.margin(z1, u, mode), tol=1e-14)
                    cands.append((th, None, "break", abs(ft)))
            if not cands:
                self.work(case, z, z1)
                gl = g1[s.rows.limit_index]
                case.max_violation = max(case.max_violation, float(-min(gl.min(initial=0), 0)))
                return z1
            th = min(c[0] for c in cands)
            first = [c for c in cands if c[0] == th]
            dt = th * left
            zt = s.step(z, u, mode, dt) if dt > 0 else z
            self.work(case, z, zt)
            te = t + (h - left) + dt
            residual = max(c[3] for c in first)
            nev = len(case.events)
            if any(c[2] == "break" for c in first):
                # Which rows let go, and which way: the problem past the root (at the
                # root the accelerations are zero), applied at the root.
                probe, _ = s.settle(z1, u, mode, mode.held)
                ps = probe.signs
                slipping = [j for j in mode.stuck if j in ps]
                released = [i for i in mode.active if i not in probe.active]
                if not slipping and not released:
                    # The set still holds past the root to the problem's tolerance: the
                    # step stands as taken.
                    self.work(case, zt, z1)
                    return z1
                new = Mode(tuple(sorted(mode.slide + tuple((j, ps[j]) for j in slipping))),
                           tuple(j for j in mode.stuck if j not in slipping),
                           tuple(i for i in mode.active if i not in released))
                self._record(case, te, mode, new, slipping + released, residual)
                case.mode = new
            stopping = [c[1] for c in first if c[2] == "stop"]
            if any(c[2] == "impact" for c in first):
                zt = self.impact_and_settle(case, zt, u, te, residual)
            elif stopping:
                # Rows of a closed chain come to rest together: every sliding row at rest
                # at the root (to round-off of the speeds of the step) joins the problem.
                vt = s.rates(zt)[0]
                vscale = max(1.0, float(np.max(np.abs(v0), initial=0.0)))
                stopping += [j for j, _ in mode.slide if j not in stopping
                             and abs(vt[j]) <= AT_REST * vscale]
                old = case.mode
                case.mode, _ = s.settle(zt, u, old, list(old.held) + stopping)
                self._record(case, te, old, case.mode, list(old.held) + stopping, residual)
            if dt == 0 and len(case.events) == nev and case.mode == mode:
                return z1
            z = zt
            left -= dt
        raise RuntimeError(f"dry friction: more than 64 events in one step at t = {t:g}")


def integrate_friction(stepper: FrictionStepper, z0: np.ndarray, controller, *,
                       duration: float, control_period: float, substeps: int,
                       sample_period: float, check: Callable | None = None,
                       progress: Callable[[float], None] | None = None,
                       probes: Sequence[float] = ()) -> ZOHResult:
    """:func:`~reduced_model.integrators.integrate_zoh` with dry friction and limits
    (module docstring). The cases in one mode step together; those with an event in a
    step are redone alone through their events. ``extra['events']`` holds each case's
    :class:`~reduced_model.unilateral.Event` list (friction: kinds 'stick', 'slip',
    'reversal', ``limit`` the row's name, ``side`` the slip's direction; limits: 'impact',
    'release', 'contact' as :func:`~reduced_model.unilateral.integrate_hybrid`'s),
    ``extra['friction_work']`` the friction's work, ``extra['dissipated']`` the kinetic
    energy lost at the limits' impacts, ``extra['max_violation']`` the largest limit
    penetration at a step's end, ``extra['modes']`` each case's final :class:`Mode`;
    `probes` (delays, s): each limit impact also records its row's rate change to each
    delay after it (``Event.rates_after``, as integrate_hybrid's);
    the locked rows' conditioning watched at every sample
    (:meth:`FrictionStepper.held_conditioning`): ``extra['held_conditioning']`` the smallest
    kept sigma_r/sigma_1 of a case's held set, ``extra['held_redundancy']`` the largest
    dropped (structural redundancy: round-off)."""
    z = np.array(z0, dtype=float)
    nb = z.shape[0]
    periods = steps_per(duration, control_period, outer_name="duration",
                        inner_name="control_period")
    per_sample = steps_per(sample_period, control_period, outer_name="sample",
                           inner_name="control_period")
    nsample = periods // per_sample + 1
    h = control_period / substeps
    runner = _FRunner(stepper, probes)
    cases = [_FCase() for _ in range(nb)]
    runner.index = {id(c): b for b, c in enumerate(cases)}
    u = np.asarray(controller(0.0, z), dtype=float)
    for b in range(nb):
        z[b:b + 1] = runner.start(cases[b], z[b:b + 1], u[b:b + 1])
    Z = np.empty((nb, nsample, z.shape[1]))
    U = np.empty((nb, nsample, u.shape[1]))
    failed_at = np.full(nb, np.nan)
    failure = np.full(nb, "", dtype=object)
    alive = np.ones(nb, dtype=bool)
    Z[:, 0], U[:, 0] = z, u
    limit_index = stepper.rows.limit_index
    for k in range(periods):
        t = k * control_period
        u = np.asarray(controller(t, z), dtype=float)
        z_start = z.copy()
        if k % per_sample == 0:
            U[:, k // per_sample] = u
        if k:
            for b in np.flatnonzero(alive):
                runner.resettle(cases[b], z[b:b + 1], u[b:b + 1], t)
        for j in range(substeps):
            tj = t + j * h
            groups: dict = {}
            for b in np.flatnonzero(alive):
                groups.setdefault(cases[b].mode, []).append(int(b))
            for mode, members in groups.items():
                rows_ = np.array(members)
                zc, uc = z[rows_], u[rows_]
                z1 = stepper.step(zc, uc, mode, h)
                event = np.zeros(len(rows_), bool)
                if mode.slide:
                    v1 = stepper.rates(z1)
                    for jj, sg in mode.slide:
                        event |= sg * v1[:, jj] < 0
                if limit_index:
                    g1 = stepper.g(z1)
                    g1[:, list(mode.active)] = np.inf
                    event |= np.any(g1 < 0, axis=1)
                if mode.held:
                    event |= ~stepper.feasible(z1, uc, mode)
                if mode.slide:
                    # The friction's work in the step: F_j |delta value_j| (monotone).
                    sl = [jj for jj, _ in mode.slide]
                    dval = np.abs(stepper.values(z1)[:, sl] - stepper.values(zc)[:, sl])
                    work = dval @ stepper.F[sl]
                for i, b in enumerate(rows_):
                    if event[i]:
                        z[b:b + 1] = runner.advance(cases[b], z[b:b + 1], u[b:b + 1], tj, h)
                    else:
                        if mode.slide:
                            cases[b].work += float(work[i])
                        z[b] = z1[i]
            if runner.pending:
                runner.probe(z, tj + h, alive)
        idx = np.flatnonzero(alive)
        reason = np.where(np.all(np.isfinite(z[idx]), axis=1), "", "nan").astype(object)
        if check is not None and idx.size:
            extra = check(z[idx])
            reason = np.where(reason == "", extra, reason)
        bad = reason != ""
        if np.any(bad):
            failure[idx[bad]] = reason[bad]
            failed_at[idx[bad]] = (k + 1) * control_period
            alive[idx[bad]] = False
            z[idx[bad]] = z_start[idx[bad]]
        if (k + 1) % per_sample == 0:
            Z[:, (k + 1) // per_sample] = z
            # The locked rows' conditioning, watched at every sample.
            held: dict = {}
            for b in np.flatnonzero(alive):
                if cases[b].mode.held:
                    held.setdefault(cases[b].mode, []).append(int(b))
            for mode, members in held.items():
                kept, dropped = stepper.held_conditioning(z[members], u[members], mode)
                for b, kk, dd in zip(members, kept, dropped):
                    cases[b].held_kept = min(cases[b].held_kept, float(kk))
                    cases[b].held_dropped = max(cases[b].held_dropped, float(dd))
        if progress is not None and (k + 1) % max(1, periods // 100) == 0:
            progress((k + 1) / periods)
    U[:, -1] = np.asarray(controller(duration, z), dtype=float)
    return ZOHResult(t=np.arange(nsample) * sample_period, z=Z, u=U, failed_at=failed_at,
                     failure=failure, steps=periods * substeps,
                     extra={"events": [c.events for c in cases],
                            "held_conditioning": np.array([c.held_kept for c in cases]),
                            "held_redundancy": np.array([c.held_dropped for c in cases]),
                            "friction_work": np.array([c.work for c in cases]),
                            "dissipated": np.array([c.dissipated for c in cases]),
                            "max_violation": np.array([c.max_violation for c in cases]),
                            "modes": [c.mode for c in cases]})
