r"""Joint and tendon limits as unilateral constraints of the exact model: a hybrid
integrator with located events, plastic impacts and contact phases.

A limit is a scalar function ``value(q)`` kept inside ``[lower, upper]``; each finite
bound is one unilateral row :math:`g_i(q) \ge 0` (``value - lower`` or
``upper - value``), with gradient :math:`a_i = \partial g_i/\partial q` and the
velocity-product term :math:`\beta_i = \dot q^T (\partial^2 g_i/\partial q^2)\dot q`
(so :math:`\ddot g_i = a_i \ddot q + \beta_i`), generated once from the sympy
expressions (:func:`reduced_model.codegen.generate`, cached like the forms' code).
A joint limit is linear in q (:math:`\beta = 0`); a tendon limit's gradient is the
tendon length's.

The equations of motion with the active rows :math:`S`, in either form's own velocities
:math:`y` (all n+m rates for the multiplier form, the n independent ones for the
redundant form):

.. math:: \ddot y = \ddot y_{\rm free} + W A_y^T \mu,\qquad
          \ddot g_S = A_y \ddot y + e = 0,\qquad \mu \ge 0,

where :math:`\ddot y_{\rm free}` is the form's own right-hand side (the fast generated
one), :math:`W` its inverse mass on the bilateral constraints' tangent space
(multiplier form: :math:`M^{-1} - M^{-1}F_q^T(F_qM^{-1}F_q^T)^{-1}F_qM^{-1}`, i.e. the
KKT system of :math:`M\ddot q = h + F_q^T\lambda + A^T\mu` with :math:`F_q\ddot q =
-\gamma`; redundant form: :math:`M^{*-1}`, :math:`M^* = S_B^TMS_B`, :math:`S_B = [I; B]`),
:math:`A_y` the rows' gradients in those velocities (:math:`A` or :math:`AS_B`) and
:math:`e` their bias (:math:`\beta`, or :math:`\beta + A s_0` with :math:`s_0 = [0;
-F_{q_d}^{-1}\gamma]`). Both forms thus carry the same contact force, each in its own
coordinates: they agree in contact as in free flight.

Events, per case (rows of the batch):

* **impact**: an inactive row's :math:`g_i` changes sign over a step. The step fraction
  :math:`\theta` with :math:`g_i(\Phi_{\theta h}(z)) = 0` (:math:`\Phi` the RK4 step) is
  found by the Illinois variant of regula falsi to round-off; the case steps there,
  takes the impact, and goes on with the rest of the step (the fixed step grid is kept).
* **plastic impact law** (Moreau): every row with :math:`|g_i| \le` :data:`ON_LIMIT` is a
  candidate (so is a row in contact, whatever its g); the impulses :math:`P \ge 0` solve the LCP
  :math:`A_y v^+ \ge 0,\ P \ge 0,\ P^T A_y v^+ = 0` with :math:`v^+ = v^- + W A_y^T P`
  (bilateral rows kept: :math:`F_q v^+ = 0`). That is the velocity projected onto the
  tangent cone of the active limits in the mass-matrix metric; the kinetic energy lost is
  exactly :math:`\frac12 (v^- - v^+)^T M (v^- - v^+)`, recorded per event.
* **contact set**: after an impact (and at every control-period boundary, where the held
  input jumps) the rows on the limit with zero normal velocity form the acceleration LCP
  :math:`\ddot g = A_y\ddot y_{\rm free} + e + D\mu \ge 0,\ \mu\ge0,\ \mu^T\ddot g = 0`,
  :math:`D = A_yWA_y^T`; the rows with :math:`\mu` in the solution's set stay in contact.
* **release**: an active row's multiplier :math:`\mu_i` (compressive > 0) changes sign
  over a step: located like an impact on :math:`\mu_i(\Phi_{\theta h}(z))`; the row is
  dropped there.
* **kicked off**: an impact on one row can send a row in contact (or any row on its
  limit) off it with a separating rate :math:`\dot g_i >` :data:`AT_REST` (the LCP gives
  it no impulse): it leaves the contact set there, recorded as a ``release``, and is a
  free row again; its return is located as any impact (past the hop's apex: the bracket
  starts where the row is clear, not at the step's start, where g is at round-off).
* **captured hop**: two rows coupled positively (the 2F-85's couplers, one drives the
  other through the closed chain) kick each other off in turn, each rate the last times
  the coupling ratio, each hop shorter: a geometric sequence of plastic re-impacts
  whose accumulation point, in a finite time, is the state held on both limits. A
  separating row whose free acceleration (the struck rows held) pulls it back,
  :math:`\ddot g_i < 0`, within :data:`HOP_FRACTION` of a step, flight
  :math:`2\dot g_i/|\ddot g_i| <` ``HOP_FRACTION`` h, is captured: the velocity
  before the impact is projected (in the mass metric) onto the struck and the hopping
  rows held at rest, the accumulation point taken at once. Such a hop rises
  :math:`\dot g^2/(2|\ddot g|) < (f h)^2|\ddot g|/8` (a graze shorter than a step,
  which the stepper would not see anyway) and the time it skips is under f h; the
  kinetic energy lost is the
  projection's, recorded as the impact's, so the energy balance still closes. The rule
  also ends the event loop a hop at round-off above its limit would start (every
  located return at theta = 0: ``zeno``).
* **held rows**: every row in contact is checked at each step's end: a separating rate
  (> :data:`AT_REST`) releases it there; a row off its limit (:math:`|g| >`
  :data:`ON_LIMIT`) or moving into it (rate < -AT_REST) fails the case as
  ``contact_drift`` (:class:`ContactDriftError`): a hold must keep both at round-off,
  so a row pushed off its limit while held cannot drift silently.

Simultaneous events are settled together: the LCPs are solved in rows scaled by
sqrt(D_ii), exactly by enumerating active sets up to 8 rows and as their convex QP (NNLS)
above (:func:`solve_lcp`), never one row at a time. Every row on its limit moving in is
recorded as an impact, its impulse possibly 0 (dependent rows share one impulse). A row
the contact LCP drops at a control-period boundary (the held input jumps) is a release
there.
A case that starts with :math:`|g_i| \le` :data:`ON_LIMIT` starts on the limit: an
inward velocity is an impact at t = 0, a pressing force a contact phase. A start beyond
a limit (:math:`g_i < -` :data:`ON_LIMIT`) fails at t = 0 as
``start_outside_limit:NAME`` (:func:`start_outside`).

Free cases take the form's own batched step (with a compiled period kernel, a whole
period at once unless the case comes near a limit in it); only the cases in contact or
crossing a limit in a step are stepped row by row. A numerical failure of one case (no
LCP solution, more than :data:`MAX_EVENTS_PER_STEP` events in a step, a singular held set
or mass matrix, a held row's drift) fails that case alone (:data:`NUMERICAL_FAILURES`).

Limitations (stated): a row that enters and leaves within one step (a graze shorter
than a step) is not seen; the root is that of the RK4 step's continuous extension in
the step size, so the located time carries RK4's own error, O(h^4).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import sympy as sp

from . import codegen
from .integrators import ETDRK4, ZOHResult, steps_per
from .numeric import NumericModel

__all__ = ["UnilateralLimit", "LimitRows", "HybridStepper", "Event", "solve_lcp",
           "integrate_hybrid", "ON_LIMIT", "AT_REST", "START_OUTSIDE_LIMIT", "start_outside",
           "LCPError", "ZenoError", "ContactDriftError", "HOP_FRACTION", "NUMERICAL_FAILURES"]

#: |g| within which a row counts as on its limit (rad or m): the candidates of an impact
#: or contact LCP. Located events leave |g| at round-off (~1e-16); a drift below this in
#: a tendon row held for a long contact is still counted on the limit.
ON_LIMIT = 1e-9
#: Normal velocity below which a row on its limit is a contact candidate (after a plastic
#: impact the LCP leaves it at round-off).
AT_REST = 1e-9
#: Illinois iterations at most (each one RK4 step of a fraction of h).
ROOT_ITERATIONS = 60
#: A free case's compiled period stands when every row's distance g at both ends exceeds
#: this many times its reach over the period T, T (max |gdot| at the ends + |change of
#: gdot|) (integrate_hybrid). Under a constant gdd over the period, g's minimum is at
#: least g0 - T|gdot0| - T|change|/2 > g0 - reach, so a clearance of 1 is exact; 2 leaves
#: the same again for gdd varying within the period (a heuristic there, not a bound).
PERIOD_CLEARANCE = 2.0


class LCPError(ValueError):
    """No complementary set of an impact or contact LCP (:func:`solve_lcp`): the case
    fails as ``lcp_failed``."""


class ZenoError(RuntimeError):
    """More events in one step than :data:`MAX_EVENTS_PER_STEP` (a Zeno run of impacts,
    or an event loop): the case fails as ``zeno``."""


class ContactDriftError(RuntimeError):
    """A row held in contact left its limit (|g| > :data:`ON_LIMIT`) or moves into it
    (rate < -:data:`AT_REST`) at a step's end: a hold that no longer holds, which no
    event explains; the case fails as ``contact_drift`` (a row held with a separating
    rate is released instead, :meth:`_Runner.check_held`)."""


#: A separating row whose flight 2 rate/|gdd| (gdd its free acceleration, the other rows
#: held, pulling it back) is shorter than this fraction of the step is captured: held at
#: rest by the impact (module docstring). Such a hop rises rate^2/(2|gdd|) < (f h)^2
#: |gdd|/8: for h = 6.25e-5 s and |gdd| <= 1e4 rad/s^2, < 5e-14 rad, far below ON_LIMIT
#: and below what RK4 resolves in a step (it would be a graze shorter than a step, not
#: seen); the rows it skips are a geometric sequence of re-impacts whose accumulation
#: point, reached within the same fraction of a step, is this held state.
HOP_FRACTION = 1e-2

#: Events one step may hold before its case fails as ``zeno``.
MAX_EVENTS_PER_STEP = 64

#: The failure label of each numerical failure of the hybrid integration of one case (the
#: others run on): an LCP without a solution, a Zeno step, a singular held set's
#: Delassus matrix or mass matrix.
NUMERICAL_FAILURES = {LCPError: "lcp_failed", ZenoError: "zeno",
                      np.linalg.LinAlgError: "singular_contact",
                      ContactDriftError: "contact_drift"}


def _failure_of(exc: Exception) -> str:
    for kind, label in NUMERICAL_FAILURES.items():
        if isinstance(exc, kind):
            return label
    raise exc


@dataclass(frozen=True)
class UnilateralLimit:
    """One limit: ``value(q)`` (sympy, in the system's coordinates and parameters) kept in
    ``[lower, upper]`` (either may be infinite). ``kind`` ('joint'/'tendon') and ``name``
    label its events."""

    kind: str
    name: str
    value: sp.Expr
    lower: float
    upper: float


@dataclass
class Event:
    """One event of a case: ``time``, ``limit`` (name), ``side`` ('lower'/'upper'),
    ``kind`` ('impact', 'release', 'contact' when a row joins the contact set without
    an impulse, or 'outside' for a start beyond the limit: the case fails there),
    ``jump`` (the change of the row's value rate, d value/dt, across the event), ``dissipated`` (kinetic energy lost, (v- - v+)^T M (v- - v+)/2),
    ``residual`` (|event function| at the located time)."""

    time: float
    limit: str
    side: str
    kind: str
    jump: float = 0.0
    dissipated: float = 0.0
    residual: float = 0.0
    #: An impact's change of the row's value rate from just before it to each delay d
    #: after it ({d: rate(t + d) - rate(t-)}, measured at the first step end at or past
    #: t + d; integrate_hybrid's `probes`): what a soft limit's jump measured d later is
    #: compared with. A delay past the run's end is absent.
    rates_after: dict = field(default_factory=dict)


#: Above this many rows an LCP is solved as its convex QP (NNLS on a Cholesky factor)
#: instead of enumerating its 2^k active sets.
LCP_ENUMERATE_ROWS = 8


def solve_lcp(D: np.ndarray, q: np.ndarray, *, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Solve w = D x + q, x >= 0, w >= 0, x.w = 0: returns (x, w). D is a Delassus matrix
    A W A^T, symmetric positive semi-definite; with D positive definite the solution is
    unique. The rows are first scaled by sqrt(D_ii) (x_i sqrt(D_ii), w_i / sqrt(D_ii)),
    so rows of other units (a joint's and a tendon's, a light and a heavy link) meet one
    tolerance alike; then up to :data:`LCP_ENUMERATE_ROWS` rows the active sets are
    enumerated (smallest first) and solved exactly, above it the convex QP
    min x^T D x / 2 + q^T x, x >= 0 (whose KKT conditions are the LCP) is solved by NNLS
    on a Cholesky factor. Raises :class:`LCPError` when no set is complementary to `tol`
    (relative to the scaled data's scale)."""
    q = np.asarray(q, dtype=float)
    D = np.asarray(D, dtype=float)
    d = np.sqrt(np.clip(np.diag(D), 0.0, None)) if len(q) else np.zeros(0)
    d = np.where(d > 0, d, 1.0)
    Ds, qs = D / np.outer(d, d), q / d
    k = len(qs)
    scale = max(1.0, float(np.max(np.abs(qs), initial=0.0)),
                float(np.max(np.abs(Ds), initial=0.0)))

    def violation(x, S):
        w = Ds @ x + qs
        free = np.ones(k, dtype=bool)
        free[S] = False
        return w, max(float(np.max(-x, initial=0.0)), float(np.max(-w[free], initial=0.0)),
                      float(np.max(np.abs(w[~free]), initial=0.0)))

    def done(x, w, S):
        w = w.copy()
        w[S] = 0.0
        return np.maximum(x, 0.0) / d, w * d

    if k > LCP_ENUMERATE_ROWS:
        from scipy.optimize import nnls
        try:
            L = np.linalg.cholesky(Ds + 1e-14 * np.eye(k))
        except np.linalg.LinAlgError as exc:
            raise LCPError(f"LCP: the Delassus matrix of {k} rows is not positive "
                           f"semi-definite") from exc
        # x^T D x / 2 + q^T x = |L^T x + L^-1 q|^2 / 2 + const.
        x = nnls(L.T, -np.linalg.solve(L, qs), maxiter=50 * k)[0]
        S = list(np.flatnonzero(x > 0))
        w, viol = violation(x, S)
        if viol <= 1e-9 * scale:
            return done(x, w, S)
        raise LCPError(f"LCP: NNLS of {k} rows not complementary (violation {viol:.3g})")
    best = None
    for size in range(k + 1):
        for S in itertools.combinations(range(k), size):
            S = list(S)
            x = np.zeros(k)
            if S:
                DS = Ds[np.ix_(S, S)]
                try:
                    x[S] = np.linalg.solve(DS, -qs[S])
                except np.linalg.LinAlgError:
                    x[S] = np.linalg.lstsq(DS, -qs[S], rcond=None)[0]
            w, viol = violation(x, S)
            if viol <= tol * scale:
                return done(x, w, S)
            if best is None or viol < best:
                best = viol
    raise LCPError(f"LCP: no complementary set within {tol:g} (best violation {best:.3g})")


class LimitRows:
    """The unilateral rows of `limits` on a :class:`NumericModel`'s coordinates: values,
    gradients (n+m) and the velocity-product terms, generated once and cached."""

    def __init__(self, numeric: NumericModel, limits: Sequence[UnilateralLimit]):
        self.numeric = numeric
        s = numeric.system
        self.limits = tuple(limits)
        rows = []
        for k, lim in enumerate(self.limits):
            if np.isfinite(lim.lower):
                rows.append((k, "lower", 1.0, float(lim.lower)))
            if np.isfinite(lim.upper):
                rows.append((k, "upper", -1.0, float(lim.upper)))
        self.rows = rows
        self.limit_of = np.array([r[0] for r in rows], dtype=int)
        self.sign = np.array([r[2] for r in rows])
        self.bound = np.array([r[3] for r in rows])
        self.side = [r[1] for r in rows]
        self.names = [self.limits[r[0]].name for r in rows]
        exprs = [sp.sympify(lim.value) for lim in self.limits]
        key = "unilateral:" + s.fingerprint() + ":" + "|".join(sp.srepr(e) for e in exprs)
        source = codegen.cached_module(key, lambda: self._source(exprs))
        self._value = codegen.compile_source(source, "limit_values")
        self._grad = codegen.compile_source(source, "limit_gradients")
        self._bias = codegen.compile_source(source, "limit_bias")

    def _source(self, exprs) -> str:
        s = self.numeric.system
        q, w = sp.Matrix(s.coordinates), sp.Matrix(s.all_velocities)
        L, N = len(exprs), len(s.coordinates)
        grads = [sp.Matrix([e]).jacobian(q) for e in exprs]
        bias = [(g * w).jacobian(q) * w for g in grads]
        gen = codegen.generate
        qa, wa = ("q", s.coordinates), ("w", s.all_velocities)
        return "\n".join([
            gen("limit_values", [qa], s.parameters, exprs, (L,)),
            gen("limit_gradients", [qa], s.parameters, [g[0, j] for g in grads for j in range(N)],
                (L, N)),
            gen("limit_bias", [qa, wa], s.parameters, [b[0, 0] for b in bias], (L,)),
        ])

    def values(self, q, p) -> np.ndarray:
        """The limits' values, batch x limits."""
        return self._value(q, p)

    def g(self, q, p) -> np.ndarray:
        """The rows' distances g >= 0, batch x rows."""
        return self.sign * (self._value(q, p)[:, self.limit_of] - self.bound)

    def gradient(self, q, p) -> np.ndarray:
        """dg/dq, batch x rows x (n+m)."""
        return self.sign[:, None] * self._grad(q, p)[:, self.limit_of]

    def bias(self, q, w, p) -> np.ndarray:
        """w^T g_qq w, batch x rows."""
        return self.sign * self._bias(q, w, p)[:, self.limit_of]


@dataclass
class _Contact:
    """Per-case terms of the contact equations in the form's velocities (one row)."""

    acc_free: np.ndarray   # the form's free accelerations
    W: np.ndarray          # its inverse mass on the bilateral tangent space
    Ay: np.ndarray         # rows' gradients in its velocities (rows x dim y)
    e: np.ndarray          # rows' bias: gdd = Ay ydd + e
    M: np.ndarray          # its mass matrix (for the dissipated energy)


class HybridStepper:
    """One form (redundant or multiplier) of `numeric` at parameters `p` with the rows
    `rows`: the free RK4/ETDRK4 step, the contact step with an active set, the impact and
    the contact LCPs, per case."""

    def __init__(self, numeric: NumericModel, p: np.ndarray, rows: LimitRows, *,
                 multiplier_form: bool, rhs: Callable, linear: np.ndarray, h: float):
        self.numeric, self.p, self.rows = numeric, np.asarray(p, dtype=float), rows
        self.multiplier_form = multiplier_form
        self.rhs = rhs
        self.linear = np.asarray(linear, dtype=float)
        self.h = float(h)
        L = numeric.layout
        self.vel = (np.concatenate([L.vel_ind, L.vel_dep]) if multiplier_form
                    else np.asarray(L.vel_ind))
        self._steppers: dict[float, ETDRK4] = {}

    # -- states --------------------------------------------------------------------
    def q(self, z):
        return z[:, self.numeric.layout.coords]

    def w(self, z):
        """All n+m velocities of form states."""
        if self.multiplier_form:
            return z[:, self.vel]
        return self.numeric.all_velocities(z, self.p)

    def g(self, z):
        return self.rows.g(self.q(z), self.p)

    def gdot(self, z):
        """dg/dt per row, batch x rows."""
        A = self.rows.gradient(self.q(z), self.p)
        return np.einsum("brj,bj->br", A, self.w(z))

    def value_rates(self, z):
        """d value/dt of every row's limit (sign removed), batch x rows."""
        return self.gdot(z) * self.rows.sign

    # -- the contact terms -----------------------------------------------------------
    def batch_terms(self, z, u, free=None) -> _Contact:
        """The contact terms of every row of `z` (batch arrays); `free` the form's
        right-hand side there when already evaluated."""
        nm, p = self.numeric, self.p
        n = nm.system.n
        q, w = self.q(z), self.w(z)
        free = self.rhs(z, u) if free is None else free
        acc_free = free[:, self.vel]
        M = nm.full_mass(q, p)
        A = self.rows.gradient(q, p)
        beta = self.rows.bias(q, w, p)
        Fq = nm.constraint_jacobian(q, p)
        if self.multiplier_form:
            G = np.linalg.inv(M)
            GF = G @ np.swapaxes(Fq, 1, 2)
            W = G - GF @ np.linalg.solve(Fq @ GF, np.swapaxes(GF, 1, 2))
            W = (W + np.swapaxes(W, 1, 2)) / 2
            return _Contact(acc_free, W, A, beta, M)
        B = nm.dependent_velocity_matrix(q, p)
        SB = np.concatenate([np.broadcast_to(np.eye(n), (len(z), n, n)), B], axis=1)
        Ms = np.swapaxes(SB, 1, 2) @ M @ SB
        gamma = nm.constraint_bias(q, w, p)
        s0 = np.concatenate([np.zeros((len(z), n)),
                             -np.linalg.solve(Fq[:, :, n:], gamma[..., None])[..., 0]], axis=1)
        return _Contact(acc_free, np.linalg.inv(Ms), A @ SB,
                        beta + np.einsum("brj,bj->br", A, s0), Ms)

    def contact_terms(self, z, u) -> _Contact:
        """The contact terms of one case (a one-row `z`)."""
        c = self.batch_terms(z, u)
        return _Contact(c.acc_free[0], c.W[0], c.Ay[0], c.e[0], c.M[0])

    def _held(self, c: _Contact, active):
        """Multipliers (batch x active) holding the `active` rows at gdd = 0, and the
        rows' gradients."""
        A = c.Ay[:, active]
        D = A @ c.W @ np.swapaxes(A, 1, 2)
        rhs = -(np.einsum("brj,bj->br", A, c.acc_free) + c.e[:, active])
        return np.linalg.solve(D, rhs[..., None])[..., 0], A

    def batch_multipliers(self, z, u, active: Sequence[int]) -> np.ndarray:
        """The active rows' multipliers (equality-held), batch x active."""
        if not len(active):
            return np.zeros((len(z), 0))
        return self._held(self.batch_terms(z, u), list(active))[0]

    def multipliers(self, z, u, active: Sequence[int]) -> np.ndarray:
        """The active rows' multipliers (equality-held), one case."""
        return self.batch_multipliers(z, u, active)[0]

    def contact_rhs(self, active: Sequence[int]):
        """dz/dt (batched) with the `active` rows held (equality) at acceleration level."""
        active = list(active)
        if not active:
            return self.rhs

        def rhs(z, u):
            out = self.rhs(z, u).copy()
            c = self.batch_terms(z, u, out)
            mu, A = self._held(c, active)
            out[:, self.vel] += np.einsum("bij,bi->bj", A @ c.W, mu)
            return out
        return rhs

    def step(self, z, u, active, h):
        """One RK4/ETDRK4 step of size `h` of one case with `active` rows held."""
        key = (tuple(active), float(h))
        st = self._steppers.get(key)
        if st is None:
            if len(self._steppers) > 256:
                self._steppers.clear()
            st = ETDRK4(self.contact_rhs(active), self.linear, h)
            self._steppers[key] = st
        return st.step(z, u)

    # -- the LCPs ----------------------------------------------------------------------
    def impact(self, z, u, candidates: Sequence[int]):
        """Plastic impact of one case on `candidates` (rows on their limits): the
        post-impact state, the impulses, the dissipated kinetic energy."""
        cand = list(candidates)
        c = self.contact_terms(z, u)
        A = c.Ay[cand]
        v = z[0, self.vel]
        P, _ = solve_lcp(A @ c.W @ A.T, A @ v)
        dv = c.W @ A.T @ P
        out = z.copy()
        out[0, self.vel] = v + dv
        return out, P, 0.5 * float(dv @ c.M @ dv)

    def row_accelerations(self, z, u, held: Sequence[int]) -> np.ndarray:
        """gdd of every row of one case with the `held` rows held at gdd = 0 (their
        multipliers whatever their sign): the free acceleration of a row off its limit
        while the others stay in contact."""
        c = self.contact_terms(z, u)
        acc = c.acc_free
        held = list(held)
        if held:
            A = c.Ay[held]
            mu = np.linalg.solve(A @ c.W @ A.T, -(A @ acc + c.e[held]))
            acc = acc + c.W @ A.T @ mu
        return c.Ay @ acc + c.e

    def capture(self, z, u, held: Sequence[int]):
        """The velocity of one case projected (in the mass metric) onto A_held v = 0: the
        plastic impact that leaves every `held` row at rest (an impulse of either sign).
        Returns the state and the kinetic energy lost, (v- - v+)^T M (v- - v+)/2."""
        held = list(held)
        c = self.contact_terms(z, u)
        A = c.Ay[held]
        v = z[0, self.vel]
        dv = c.W @ A.T @ np.linalg.solve(A @ c.W @ A.T, -(A @ v))
        out = z.copy()
        out[0, self.vel] = v + dv
        return out, 0.5 * float(dv @ c.M @ dv)

    def contact_set(self, z, u, candidates: Sequence[int]) -> list[int]:
        """The rows of `candidates` that stay in contact: the acceleration LCP."""
        cand = list(candidates)
        if not cand:
            return []
        c = self.contact_terms(z, u)
        A = c.Ay[cand]
        mu, _ = solve_lcp(A @ c.W @ A.T, A @ c.acc_free + c.e[cand])
        # Rows with a multiplier at round-off are left free (their gdd >= 0 then).
        D = A @ c.W @ A.T
        tiny = 1e-12 * max(1.0, float(np.max(np.abs(D))) * float(np.max(np.abs(mu), initial=0)))
        return [r for r, m in zip(cand, mu) if m > tiny]


def _illinois(f, f0: float, f1: float, *, tol: float, a: float = 0.0) -> tuple[float, float]:
    """The root theta in (a, 1] of f with f(a) = f0 >= 0 > f1 = f(1), by the Illinois
    variant of regula falsi; returns (theta, f(theta)) with |f| at round-off or the
    bracket at one ulp. A non-finite f at an iterate (or at an end) lies on neither side:
    the search stops and returns (NaN, that value), no root to keep (the caller skips the
    event; the period's end then fails the case as non-finite)."""
    fa, b, fb = f0, 1.0, f1
    if not (np.isfinite(fa) and np.isfinite(fb)):
        return float("nan"), fb if not np.isfinite(fb) else fa
    side = 0
    theta, ft = b, fb
    for _ in range(ROOT_ITERATIONS):
        theta = (a * fb - b * fa) / (fb - fa)
        if not a < theta < b:
            theta = 0.5 * (a + b)
        ft = f(theta)
        if not np.isfinite(ft):
            return float("nan"), ft
        if abs(ft) <= tol or b - a <= 4 * np.finfo(float).eps:
            break
        if ft >= 0:
            a, fa = theta, ft
            if side == -1:
                fb /= 2
            side = -1
        else:
            b, fb = theta, ft
            if side == 1:
                fa /= 2
            side = 1
    return theta, ft


#: The event locator, shared with the other switching rows (reduced_model.dry_friction).
illinois_root = _illinois


@dataclass
class _Case:
    active: list = field(default_factory=list)
    events: list = field(default_factory=list)
    dissipated: float = 0.0
    max_violation: float = 0.0


class _Runner:
    """The event logic of one case over one step (module docstring)."""

    def __init__(self, stepper: HybridStepper, probes: Sequence[float] = ()):
        self.s = stepper
        self.R = stepper.rows
        self.probes = tuple(float(d) for d in probes)
        #: (case, event, row, rate before, delay, time due) of the probes still open.
        self.pending: list = []

    def _record(self, case: _Case, t, rows, kind, before, after, dissipated=0.0, residual=0.0):
        rates0, rates1 = self.s.value_rates(before)[0], self.s.value_rates(after)[0]
        for r in rows:
            case.events.append(Event(t, self.R.names[r], self.R.side[r], kind,
                                     float(rates1[r] - rates0[r]), dissipated, residual))
            dissipated = 0.0
            if kind == "impact":
                for d in self.probes:
                    self.pending.append((case, case.events[-1], r, float(rates0[r]), d, t + d))

    def probe(self, b_of: dict, z, t: float, alive) -> None:
        """Close the open probes due by `t` (a step's end) from the states `z` (rows of
        the batch, `b_of` a case's row); a stopped case's are dropped (unmeasured)."""
        keep = []
        for item in self.pending:
            case, ev, r, before, d, due = item
            b = b_of[id(case)]
            if not alive[b]:
                continue
            if t >= due - 1e-12 * max(1.0, abs(due)):
                ev.rates_after[d] = float(self.s.value_rates(z[b:b + 1])[0, r] - before)
            else:
                keep.append(item)
        self.pending = keep

    def _short_hop(self, rate: float, gdd: float) -> bool:
        """A separating row (rate > 0) whose hop is too short to resolve: its free
        acceleration gdd pulls it back (gdd < 0) within HOP_FRACTION of a step
        (flight 2 rate / |gdd|), module docstring."""
        return gdd < 0 and 2.0 * rate < HOP_FRACTION * self.s.h * -gdd

    def settle(self, case: _Case, z, u, t, *, located=(), residual=0.0):
        """At an instant: the impact LCP on the rows on their limits (when one moves in),
        then the contact LCP on those at rest; `located` are the rows whose located
        event brought the case here. Returns the (post-impact) state."""
        s = self.s
        g = s.g(z)[0]
        # On the limit: |g| at round-off. An active row stays a candidate whatever its g
        # (a tendon row held for a long contact drifts at the integrator's error).
        on = [r for r in range(len(g)) if abs(g[r]) <= ON_LIMIT or r in case.active]
        gd = s.gdot(z)[0]
        impacted: list[int] = []
        if any(gd[r] < -AT_REST for r in on):
            before = z
            z, P, lost = s.impact(z, u, on)
            case.dissipated += lost
            lost0 = lost
            # Every row moving in is struck (as MuJoCo sees each row enter), its impulse
            # possibly 0: with dependent rows (equal gradients) the LCP's impulse falls on
            # one of them only.
            impacted = [r for r, Pr in zip(on, P) if Pr > 0 or gd[r] < -AT_REST]
            gd = s.gdot(z)[0]
            # A row the impact leaves separating: a hop too short to matter is
            # captured (the accumulation point of plastic re-impacts, module
            # docstring), the velocity projected anew from before the impact onto the
            # struck rows and the hopping ones held at rest.
            sep = [r for r in on if gd[r] > AT_REST]
            if sep:
                struck = [r for r, Pr in zip(on, P) if Pr > 0]
                gdd = s.row_accelerations(z, u, struck)
                hop = [r for r in sep if self._short_hop(gd[r], gdd[r])]
                if hop:
                    z, lost = s.capture(before, u, struck + hop)
                    gd = s.gdot(z)[0]
                    if any(gd[r] < -AT_REST for r in on):
                        # The hold moved another row in: its impact follows; the loss
                        # is then the kinetic energy's drop over both (the velocities'
                        # metric M is the same at the one instant).
                        z, _, _ = s.impact(z, u, on)
                        Mb = s.contact_terms(before, u).M
                        v0, v1 = before[0, s.vel], z[0, s.vel]
                        lost = 0.5 * float(v0 @ Mb @ v0 - v1 @ Mb @ v1)
                        gd = s.gdot(z)[0]
                        if any(gd[r] < -AT_REST for r in on):
                            raise LCPError("unilateral: a captured hop's impact left a row "
                                           "moving in")
                    case.dissipated += lost - lost0
                    impacted = sorted(set(impacted) | set(hop))
            self._record(case, t, impacted, "impact", before, z, lost, residual)
        # A row in contact that the impact kicks off (post-impact rate > AT_REST) leaves
        # the contact set there: a release, and a free row again (its return is located
        # as an impact).
        kicked = [r for r in case.active if gd[r] > AT_REST]
        if kicked:
            case.active = [r for r in case.active if r not in kicked]
            self._record(case, t, kicked, "release", z, z, 0.0, residual)
        rest = [r for r in on if abs(gd[r]) <= AT_REST]
        new = s.contact_set(z, u, rest)
        for r in new:
            if r not in case.active and r not in impacted:
                case.events.append(Event(t, self.R.names[r], self.R.side[r], "contact",
                                         residual=residual))
        case.active = new
        return z

    def check_held(self, case: _Case, z, t):
        """Every row in contact must sit on its limit at rest: |g| <= ON_LIMIT and
        |rate| <= AT_REST. A held row with a separating rate is released at `t` (a free
        row again); one off its limit, or moving into it, fails the case
        (:class:`ContactDriftError`)."""
        if not case.active:
            return
        g, gd = self.s.g(z)[0], self.s.gdot(z)[0]
        for r in case.active:
            if not (abs(g[r]) <= ON_LIMIT and gd[r] >= -AT_REST):
                raise ContactDriftError(
                    f"unilateral: held row {self.R.names[r]} ({self.R.side[r]}) off its "
                    f"limit at t = {t:g}: g = {g[r]:.3g}, rate = {gd[r]:.3g}")
        kicked = [r for r in case.active if gd[r] > AT_REST]
        if kicked:
            case.active = [r for r in case.active if r not in kicked]
            self._record(case, t, kicked, "release", z, z)

    def _past_apex(self, f, z, u, active, r, rate, left):
        """A step fraction a past which row `r`, leaving its limit at `rate` from the
        step's start, is clear (f(a) = g > 0): its apex rate/|gdd| under the free
        acceleration there, else halvings of the step. Returns (a, g(a)); g <= 0 when
        none is found (the row then counts as not crossing: it never left)."""
        gdd = float(self.s.row_accelerations(z, u, active)[r])
        a = min(1.0, rate / -gdd / left) if gdd < 0 else 0.5
        for _ in range(30):
            ga = f(a)
            if ga > 0 or not np.isfinite(ga):
                return a, ga
            a /= 2
        return 0.0, 0.0

    def advance(self, case: _Case, z, u, t, h):
        """One step of size `h` of one case from time `t`, through its events."""
        s = self.s
        left = h
        for _ in range(MAX_EVENTS_PER_STEP):
            active = list(case.active)
            z1 = s.step(z, u, active, left)
            g0, g1 = s.g(z)[0], s.g(z1)[0]
            gd0 = s.gdot(z)[0]
            cands = []   # (theta, row, kind, |event function| there)
            for r in range(len(g1)):
                if r in active or not g1[r] < 0:    # clear, or not finite: no crossing
                    continue

                def f(th, r=r):
                    return float(s.g(s.step(z, u, active, th * left))[0, r])
                tol = 4 * np.finfo(float).eps * max(1.0, abs(self.R.bound[r]))
                a, ga = 0.0, g0[r]
                if abs(g0[r]) <= ON_LIMIT and gd0[r] > AT_REST:
                    # Leaving its limit (released, or kicked off by an impact) and back
                    # within the step: the root sought is the return, past the hop's
                    # apex, not the start (g0 at round-off) the bracket would find.
                    a, ga = self._past_apex(f, z, u, active, r, gd0[r], left)
                if ga > 0:
                    th, ft = _illinois(f, ga, g1[r], tol=tol, a=a)
                    if np.isfinite(th):
                        cands.append((th, r, "impact", abs(ft)))
                else:
                    # On (or through) the limit at the step's start and going in.
                    cands.append((0.0, r, "impact", abs(g0[r])))
            if active:
                mu0 = s.multipliers(z, u, active)
                mu1 = s.multipliers(z1, u, active)
                for j, r in enumerate(active):
                    if mu1[j] < 0 <= mu0[j]:
                        def f(th, j=j):
                            return float(s.multipliers(s.step(z, u, active, th * left), u,
                                                       active)[j])
                        tol = 1e-14 * max(1.0, abs(mu0[j]))
                        th, ft = _illinois(f, mu0[j], mu1[j], tol=tol)
                        if np.isfinite(th):
                            cands.append((th, r, "release", abs(ft)))
            if not cands:
                case.max_violation = max(case.max_violation, float(-min(g1.min(initial=0), 0)))
                self.check_held(case, z1, t + h)
                return z1
            th = min(c[0] for c in cands)
            first = [c for c in cands if c[0] == th]
            dt = th * left
            zt = s.step(z, u, active, dt) if dt > 0 else z
            te = t + (h - left) + dt
            residual = max(c[3] for c in first)
            released = [c[1] for c in first if c[2] == "release"]
            nev = len(case.events)
            if released:
                case.active = [r for r in case.active if r not in released]
                self._record(case, te, released, "release", zt, zt, 0.0, residual)
                case.active = s.contact_set(zt, u, case.active)
            else:
                zt = self.settle(case, zt, u, te, located=[c[1] for c in first],
                                 residual=residual)
            if dt == 0 and len(case.events) == nev and case.active == active:
                # An event at the step's start that changes nothing (a row at round-off
                # of its limit, at rest and not pressed): the step stands as taken.
                self.check_held(case, z1, t + h)
                return z1
            z = zt
            left -= dt
        raise ZenoError(f"unilateral: more than {MAX_EVENTS_PER_STEP} events in one step at "
                        f"t = {t:g}")


#: The failure label of a start beyond a limit (:func:`start_outside`); the same string
#: as ``harness.outcome.Outcome.START_OUTSIDE_LIMIT``.
START_OUTSIDE_LIMIT = "start_outside_limit"


def start_outside(g0: np.ndarray, rows: LimitRows) -> np.ndarray:
    """Per case of the rows' distances `g0` (batch x rows) at a start: '' when every row
    has g >= -ON_LIMIT, else ``start_outside_limit:NAME`` with NAME the limit violated
    most (a start beyond a limit by more than round-off)."""
    out = np.full(len(g0), "", dtype=object)
    for b in range(len(g0)):
        if g0.shape[1] and g0[b].min() < -ON_LIMIT:
            out[b] = f"{START_OUTSIDE_LIMIT}:{rows.names[int(np.argmin(g0[b]))]}"
    return out


def integrate_hybrid(stepper: HybridStepper, z0: np.ndarray, controller, *, duration: float,
                     control_period: float, substeps: int, sample_period: float,
                     check: Callable | None = None,
                     progress: Callable[[float], None] | None = None,
                     period_kernel: Callable | None = None,
                     probes: Sequence[float] = ()) -> ZOHResult:
    """:func:`~reduced_model.integrators.integrate_zoh` with the limits of `stepper`
    (module docstring). The cases with no active row take the form's batched step and
    only those that cross a row in the step are redone row by row through their events. ``extra['events']`` holds each case's
    list of :class:`Event`, ``extra['dissipated']`` the kinetic energy lost at impacts,
    ``extra['max_violation']`` the largest -g seen at a step's end (round-off, or a
    crossing inside a step that no step's end saw).

    With `period_kernel` (the form's compiled ``(z, u, nsteps, stepper) -> z``, as
    :func:`~reduced_model.integrators.integrate_zoh` takes it) a free case runs each
    period in one compiled call; the period stands when every row stays clear of its
    limit by :data:`PERIOD_CLEARANCE` times the row's reach over the period (the period
    T times max(|gdot| at its ends) + |change of gdot|, the travel at the ends' rates and
    their change), else the case redoes the period step by step (the events located as
    without the kernel). A case in contact always steps.

    `probes` (delays, s): each impact also records the row's rate change from just before
    it to each delay after it (:attr:`Event.rates_after`); a case with a probe open steps
    its periods step by step."""
    z = np.array(z0, dtype=float)
    nb = z.shape[0]
    periods = steps_per(duration, control_period, outer_name="duration",
                        inner_name="control_period")
    per_sample = steps_per(sample_period, control_period, outer_name="sample",
                           inner_name="control_period")
    nsample = periods // per_sample + 1
    h = control_period / substeps
    free = ETDRK4(stepper.rhs, stepper.linear, h)
    free_step = free.step
    runner = _Runner(stepper, probes)
    cases = [_Case() for _ in range(nb)]
    b_of = {id(c): b for b, c in enumerate(cases)}
    u = np.asarray(controller(0.0, z), dtype=float)
    g0 = stepper.g(z)
    failed_at = np.full(nb, np.nan)
    failure = np.full(nb, "", dtype=object)
    alive = np.ones(nb, dtype=bool)
    outside = start_outside(g0, stepper.rows)
    for b in range(nb):
        if outside[b]:
            # A start beyond a limit is no state of the mechanism: the case fails at
            # t = 0 (the same label MuJoCo's run gives it), its violation recorded.
            r = int(np.argmin(g0[b]))
            cases[b].max_violation = float(-g0[b, r])
            cases[b].events.append(Event(0.0, stepper.rows.names[r], stepper.rows.side[r],
                                         "outside"))
            failure[b], failed_at[b], alive[b] = outside[b], 0.0, False
            continue
        try:
            z[b:b + 1] = runner.settle(cases[b], z[b:b + 1], u[b:b + 1], 0.0)
        except tuple(NUMERICAL_FAILURES) as exc:
            failure[b], failed_at[b], alive[b] = _failure_of(exc), 0.0, False
    if check is not None and not alive.all():
        # The check follows the running cases in order: the ones failed at t = 0 reach it
        # once, as non-finite rows it drops (its verdict on the others is not needed yet).
        seen = z.copy()
        seen[~alive] = np.nan
        check(seen)
    Z = np.empty((nb, nsample, z.shape[1]))
    U = np.empty((nb, nsample, u.shape[1]))
    Z[:, 0], U[:, 0] = z, u
    for k in range(periods):
        t = k * control_period
        u = np.asarray(controller(t, z), dtype=float)
        z_start = z.copy()
        if k % per_sample == 0:
            U[:, k // per_sample] = u
        todo = alive.copy()
        # A numerical failure of one case (NUMERICAL_FAILURES) fails that case at the
        # period's end, frozen at its start; the others run on.
        broken: dict[int, str] = {}

        def guarded(b, fn):
            try:
                return fn()
            except tuple(NUMERICAL_FAILURES) as exc:
                broken[int(b)] = _failure_of(exc)
                todo[b] = False
                return z[b:b + 1]
        if k:
            # The held input jumps here: the contact set is settled again.
            # A row the re-settle drops (its multiplier tensile under the new input)
            # is released at the boundary: recorded like a located release.
            for b in np.flatnonzero(alive):
                if cases[b].active:
                    zb = z[b:b + 1]
                    kept = guarded(b, lambda: stepper.contact_set(zb, u[b:b + 1],
                                                                 cases[b].active))
                    if b in broken:
                        continue
                    dropped = [r for r in cases[b].active if r not in kept]
                    cases[b].active = kept
                    runner._record(cases[b], t, dropped, "release", zb, zb)
        if period_kernel is not None:
            # Free cases: the whole period compiled; those that come near a limit in it
            # redo it below, step by step.
            probing = np.zeros(nb, dtype=bool)
            probing[[b_of[id(item[0])] for item in runner.pending]] = True
            fr = np.flatnonzero(todo & ~probing & np.array([not c.active for c in cases]))
            if fr.size:
                zs = z[fr]
                ga, da = stepper.g(zs), stepper.gdot(zs)
                # (The kernel steps its argument in place: a copy, zs kept.)
                ze = period_kernel(np.array(zs, order="C"), np.ascontiguousarray(u[fr]),
                                   substeps, free)
                gb = stepper.g(ze)
                with np.errstate(invalid="ignore"):
                    db = stepper.gdot(ze)
                    reach = control_period * (np.maximum(np.abs(da), np.abs(db))
                                              + np.abs(db - da))
                    near = np.minimum(ga, gb) <= PERIOD_CLEARANCE * reach
                # A non-finite end is kept: the period's check fails the case ('nan').
                flag = np.any(near, axis=1) if near.shape[1] else np.zeros(len(fr), bool)
                z[fr[~flag]] = ze[~flag]
                todo[fr[~flag]] = False
        for j in range(substeps):
            tj = t + j * h
            contact = np.array([bool(c.active) for c in cases]) & todo
            fr = np.flatnonzero(todo & ~contact)
            if fr.size:
                zf = free_step(z[fr], u[fr])
                gf = stepper.g(zf)
                cross = np.any(gf < 0, axis=1) if gf.shape[1] else np.zeros(len(fr), bool)
                keep = fr[~cross]
                z[keep] = zf[~cross]
                for b in fr[cross]:
                    z[b:b + 1] = guarded(b, lambda: runner.advance(
                        cases[b], z[b:b + 1], u[b:b + 1], tj, h))
            groups: dict[tuple, list[int]] = {}
            for b in np.flatnonzero(contact):
                groups.setdefault(tuple(cases[b].active), []).append(int(b))
            for active, members in groups.items():
                # The cases holding the same rows step together; those with an event
                # in the step (a row crossed, a multiplier turned) are redone alone.
                rows_ = np.array(members)
                zc, uc = z[rows_], u[rows_]
                try:
                    z1 = stepper.step(zc, uc, list(active), h)
                    g1 = stepper.g(z1)
                    g1[:, list(active)] = np.inf
                    mu0 = stepper.batch_multipliers(zc, uc, active)
                    mu1 = stepper.batch_multipliers(z1, uc, active)
                    event = np.any(g1 < 0, axis=1) | np.any((mu1 < 0) & (mu0 >= 0), axis=1)
                    # A held row off its limit or not at rest (check_held) is redone
                    # alone, where it is released or fails the case.
                    ga, gda = stepper.g(z1)[:, list(active)], stepper.gdot(z1)[:, list(active)]
                    event |= np.any((np.abs(ga) > ON_LIMIT) | (np.abs(gda) > AT_REST), axis=1)
                except tuple(NUMERICAL_FAILURES):
                    # One case's singular held set: each is redone alone (and fails alone).
                    z1, event = zc, np.ones(len(rows_), dtype=bool)
                z[rows_[~event]] = z1[~event]
                for b in rows_[event]:
                    z[b:b + 1] = guarded(b, lambda: runner.advance(
                        cases[b], z[b:b + 1], u[b:b + 1], tj, h))
            if runner.pending:
                runner.probe(b_of, z, t + (j + 1) * h, todo)
        idx = np.flatnonzero(alive)
        # A numerically broken case goes to the check as a non-finite row, which the check
        # drops as it drops any (it follows the running cases in order), then takes its
        # own label.
        seen = z[idx].copy()
        seen[np.isin(idx, list(broken))] = np.nan
        reason = np.where(np.all(np.isfinite(seen), axis=1), "", "nan").astype(object)
        if check is not None and idx.size:
            extra = check(seen)
            reason = np.where(reason == "", extra, reason)
        for b, label in broken.items():
            reason[np.flatnonzero(idx == b)] = label
            z[b] = z_start[b]
        bad = reason != ""
        if np.any(bad):
            failure[idx[bad]] = reason[bad]
            failed_at[idx[bad]] = (k + 1) * control_period
            alive[idx[bad]] = False
            # A failed case is frozen at its last healthy state, as integrate_zoh does.
            z[idx[bad]] = z_start[idx[bad]]
        if (k + 1) % per_sample == 0:
            Z[:, (k + 1) // per_sample] = z
        if progress is not None and (k + 1) % max(1, periods // 100) == 0:
            progress((k + 1) / periods)
    U[:, -1] = np.asarray(controller(duration, z), dtype=float)
    return ZOHResult(t=np.arange(nsample) * sample_period, z=Z, u=U, failed_at=failed_at,
                     failure=failure, steps=periods * substeps,
                     extra={"events": [c.events for c in cases],
                            "dissipated": np.array([c.dissipated for c in cases]),
                            "max_violation": np.array([c.max_violation for c in cases])})
