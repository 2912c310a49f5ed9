r"""Batched fixed-step integration that stays accurate with a stiff motor pole.

The armature circuit (14) makes the model stiff: its pole :math:`-R_a/L_a` is
about :math:`-1.4\cdot10^4` 1/s for the Quanser figures, while the mechanics
move on a scale of :math:`10^{-2}` s. The current's self-coupling is linear with
a constant coefficient, so the system is semilinear,
:math:`\dot z = c \odot z + N(z)` with `c` diagonal (zero for the mechanical
states). The exponential time-differencing Runge-Kutta scheme ETDRK4 of
Cox & Matthews (J. Comput. Phys. 176, 2002) integrates the linear part exactly
and `N` to fourth order; its coefficients are evaluated by the contour-integral
mean of Kassam & Trefethen (SIAM J. Sci. Comput. 26, 2005), accurate for every
:math:`hc` including 0, where the scheme is the classical RK4.

The control input is held over each control period (zero-order hold), which
is an integer number of steps, so the integrator never steps across a jump.

A right-hand side with kinks (a force clamp: ``Min``/``Max``, continuous with a jump
in its derivative) makes a fixed step that straddles one locally second order (the
stages sample both branches: an O(h^2) local error, which no later step corrects).
Given the kinks' switching functions (``switching(z, u)``, batch x k, each changing
sign where its kink is crossed), :func:`integrate_zoh` locates every crossing instead
(:func:`located_step`): the switching functions are compared across every step (the
period's states after each step evaluated in one batch), and a step whose ends differ
in a sign is split at the root
of that function in the step's fraction theta (Illinois' regula falsi on
theta -> g(step(z, theta h)), to |delta theta| < 1e-13, the root's new side kept), so
each sub-step integrates one smooth branch and the scheme keeps its order, whatever the
number of crossings in a control period. A kink crossed and crossed back within one
step is not seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import ArgumentError

__all__ = ["ETDRK4", "ZOHResult", "etdrk4_coefficients", "integrate_zoh",
           "integrate_zoh_stretches", "located_step", "steps_per", "whole_ratio"]

INTEGRATOR_ORDER = 4


def whole_ratio(outer: float, inner: float) -> int | None:
    """outer/inner when it is a whole number >= 0 (to 1e-9 of itself: the two were
    written in decimal, so their float ratio is a whole number only to round-off), else
    None. The one test of "a multiple of" every step, period and delay is held to."""
    ratio = outer / inner
    k = int(round(ratio))
    if k < 0 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
        return None
    return k


def steps_per(outer: float, inner: float, *, outer_name: str, inner_name: str) -> int:
    """The integer ratio outer/inner >= 1, or an ArgumentError blaming `outer_name` and
    naming both."""
    k = whole_ratio(outer, inner)
    if k is None or k < 1:
        raise ArgumentError(f"{outer_name}={outer!r} must be a positive integer multiple of "
                            f"{inner_name}={inner!r}", argument=outer_name)
    return k


def etdrk4_coefficients(c: np.ndarray, h, contour_points: int = 32) -> tuple:
    """ETDRK4's coefficients (E, E2, Q, f1, f2, f3) of the diagonal linear part `c` (dim)
    for a step `h`: a float (each dim) or one per row (rows -> each rows x dim). Where
    c = 0 they are classical RK4's exactly (the contour means equal them only to
    round-off)."""
    c = np.asarray(c, dtype=float)
    per_row = np.ndim(h) > 0
    H = np.asarray(h, dtype=float).reshape(-1, 1)        # rows x 1 (1 x 1 for a float)
    z = H * c[None, :]
    roots = np.exp(1j * np.pi * (np.arange(1, contour_points + 1) - 0.5) / contour_points)
    lr = z[..., None] + roots
    mean = lambda a: np.real(np.mean(a, axis=-1))  # noqa: E731
    E, E2 = np.exp(z), np.exp(z / 2)
    Q = H * mean((np.exp(lr / 2) - 1) / lr)
    f1 = H * mean((-4 - lr + np.exp(lr) * (4 - 3 * lr + lr**2)) / lr**3)
    f2 = H * mean((2 + lr + np.exp(lr) * (-2 + lr)) / lr**3)
    f3 = H * mean((-4 - 3 * lr - lr**2 + np.exp(lr) * (4 - lr)) / lr**3)
    zero = np.broadcast_to(c[None, :] == 0, z.shape)
    Hb = np.broadcast_to(H, z.shape)
    E[zero], E2[zero], Q[zero] = 1.0, 1.0, Hb[zero] / 2
    f1[zero] = f2[zero] = f3[zero] = Hb[zero] / 6
    out = (E, E2, Q, f1, f2, f3)
    return out if per_row else tuple(a[0] for a in out)


class ETDRK4:
    """One ETDRK4 step of :math:`\\dot z = c z + N(z, u)`, batched over rows of `z`."""

    def __init__(self, rhs: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 linear: np.ndarray, h: float, contour_points: int = 32):
        self.rhs = rhs
        self.c = np.asarray(linear, dtype=float)
        self.h = float(h)
        self.contour_points = contour_points
        self.E, self.E2, self.Q, self.f1, self.f2, self.f3 = etdrk4_coefficients(
            self.c, self.h, contour_points)

    def nonlinear(self, z, u):
        return self.rhs(z, u) - self.c * z

    def step(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        Nz = self.nonlinear(z, u)
        a = self.E2 * z + self.Q * Nz
        Na = self.nonlinear(a, u)
        b = self.E2 * z + self.Q * Na
        Nb = self.nonlinear(b, u)
        c = self.E2 * a + self.Q * (2 * Nb - Nz)
        Nc = self.nonlinear(c, u)
        return self.E * z + self.f1 * Nz + 2 * self.f2 * (Na + Nb) + self.f3 * Nc

    def step_rows(self, z: np.ndarray, u: np.ndarray, h=None, rhs=None) -> np.ndarray:
        """One step of the same scheme of size `h` per row (rows; None: the stepper's
        own), of `rhs` ``(z, u) -> dz`` (None: the stepper's): a step to a located
        switch, or the rest of a step after one."""
        coef = ((self.E, self.E2, self.Q, self.f1, self.f2, self.f3) if h is None
                else etdrk4_coefficients(self.c, np.asarray(h, dtype=float),
                                         self.contour_points))
        E, E2, Q, f1, f2, f3 = coef
        f = self.rhs if rhs is None else rhs
        nl = lambda x: f(x, u) - self.c * x  # noqa: E731
        Nz = nl(z)
        a = E2 * z + Q * Nz
        Na = nl(a)
        b = E2 * z + Q * Na
        Nb = nl(b)
        c = E2 * a + Q * (2 * Nb - Nz)
        Nc = nl(c)
        return E * z + f1 * Nz + 2 * f2 * (Na + Nb) + f3 * Nc


#: Root of a switching function in the step fraction: the bracket's width at which
#: Illinois' iteration stops (round-off of theta near 1), and its iteration cap.
ROOT_TOL = 1e-13
ROOT_ITERATIONS = 60
#: Splits of one step at most (each at the earliest crossing left in it).
MAX_SPLITS = 4


def _root(phi, fa: float, fb: float) -> float | None:
    """theta in (0, 1] on phi's new side (phi(theta) has fb's sign), within ROOT_TOL of
    its root; fa = phi(0), fb = phi(1) of opposite signs (Illinois' regula falsi). None
    where phi is not finite at an iterate (a NaN lies on neither side: no root to keep)."""
    a, b = 0.0, 1.0
    side = 0
    for _ in range(ROOT_ITERATIONS):
        if b - a < ROOT_TOL:
            break
        c = (a * fb - b * fa) / (fb - fa)
        if not a < c < b:
            c = 0.5 * (a + b)
        fc = phi(c)
        if not np.isfinite(fc):
            return None
        if fc == 0.0:
            return c
        if (fc > 0) == (fb > 0):
            b, fb = c, fc
            if side == 1:
                fa *= 0.5
            side = 1
        else:
            a, fa = c, fc
            if side == -1:
                fb *= 0.5
            side = -1
    return b


def located_step(z: np.ndarray, u: np.ndarray, h: float, step, switching,
                 splits: int = MAX_SPLITS) -> np.ndarray:
    """One step of size `h` of rows `z` (inputs `u`) with every kink crossed located:
    `step(z, u, h)` is the scheme's step, `switching(z, u)` the kinks' switching
    functions (batch x k). A row whose switching functions change sign over the step is
    stepped to the earliest root (:func:`_root`) and on from there (module docstring)."""
    z1 = step(z, u, h)
    g0 = np.asarray(switching(z.real, u.real), dtype=float)
    g1 = np.asarray(switching(z1.real, u.real), dtype=float)
    for r in np.flatnonzero(np.any(g0 * g1 < 0, axis=1)) if splits > 0 else ():
        zr, ur = z[r:r + 1], u[r:r + 1]
        theta = 1.0
        for k in np.flatnonzero(g0[r] * g1[r] < 0):
            def phi(c, k=k):
                return float(np.asarray(switching(step(zr, ur, c * h).real, ur.real))[0, k])
            root = _root(phi, float(g0[r, k]), float(g1[r, k]))
            if root is not None:          # a non-finite value: that split is skipped
                theta = min(theta, root)
        if theta >= 1.0:
            continue
        mid = step(zr, ur, theta * h)
        z1[r] = located_step(mid, ur, (1.0 - theta) * h, step, switching, splits - 1)[0]
    return z1


@dataclass
class ZOHResult:
    """Sampled trajectories of a batch: ``t`` (nsample), ``z`` (batch x nsample x dim),
    ``u`` (batch x nsample x nu, the input held from each sample on), ``failed_at``
    (batch, time of the first failure or NaN), ``failure`` (batch, '' or a reason)."""

    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    failed_at: np.ndarray
    failure: np.ndarray
    steps: int = 0
    extra: dict = field(default_factory=dict)


def integrate_zoh(rhs, linear, z0: np.ndarray, controller, *, duration: float,
                  control_period: float, substeps: int, sample_period: float,
                  check: Callable[[np.ndarray], np.ndarray] | None = None,
                  progress: Callable[[float], None] | None = None,
                  period_kernel: Callable | None = None,
                  stepper: Callable | None = None,
                  switching: Callable | None = None) -> ZOHResult:
    """Integrate a batch under a zero-order-hold controller.

    Parameters
    ----------
    rhs : callable ``(z, u) -> dz``, batched.
    linear : per-state diagonal linear coefficients (see :class:`ETDRK4`).
    z0 : ``batch x dim`` initial states.
    controller : callable ``(t, z) -> u`` (``batch x nu``), evaluated at the start
        of every control period and held over it.
    substeps : integration steps per control period.
    check : optional ``z -> reason`` array (``batch``, '' for healthy) of failures;
        a failed case is frozen at its last healthy state.
    progress : optional callable receiving the fraction done, every 1 % of the periods.
    period_kernel : optional compiled ``(z, u, nsteps, stepper) -> z`` doing `nsteps`
        ETDRK4 steps of the same scheme in one call (see :mod:`reduced_model.fast_kernels`).
    stepper : optional ``(rhs, linear, h) -> object with step(z, u)``, the scheme's
        stepper in place of :class:`ETDRK4` (a projected ODE's,
        :class:`reduced_model.projection.ProjectedStepper`).
    switching : optional ``(z, u) -> g`` (batch x k), the switching functions of the
        right-hand side's kinks, compared across every step: a step over which a row's g
        changes sign is redone with its crossing located (:func:`located_step`, the
        module docstring).
    """
    # float64, or complex128 for a complex-step derivative (the controller's inputs
    # then carry the step too; the failure check sees the real part).
    dtype = complex if np.iscomplexobj(z0) else float
    z = np.array(z0, dtype=dtype)
    nbatch = z.shape[0]
    periods = steps_per(duration, control_period, outer_name="duration",
                        inner_name="control_period")
    per_sample = steps_per(sample_period, control_period, outer_name="sample",
                           inner_name="control_period")
    nsample = periods // per_sample + 1
    make = stepper or ETDRK4
    stepper = make(rhs, linear, control_period / substeps)
    u = np.asarray(controller(0.0, z), dtype=dtype)
    Z = np.empty((nbatch, nsample, z.shape[1]), dtype=dtype)
    U = np.empty((nbatch, nsample, u.shape[1]), dtype=dtype)
    failed_at = np.full(nbatch, np.nan)
    failure = np.full(nbatch, "", dtype=object)
    alive = np.ones(nbatch, dtype=bool)
    Z[:, 0], U[:, 0] = z, u
    for k in range(periods):
        t = k * control_period
        u = np.asarray(controller(t, z), dtype=dtype)
        if k % per_sample == 0:
            U[:, k // per_sample] = u
        idx = np.flatnonzero(alive)
        if idx.size:
            zi, ui = z[idx], u[idx]
            if switching is not None:
                zi = _located_period(zi, ui, substeps, stepper, period_kernel, switching,
                                     make)
            elif period_kernel is not None:
                zi = period_kernel(zi, np.ascontiguousarray(ui), substeps, stepper)
            else:
                for _ in range(substeps):
                    zi = stepper.step(zi, ui)
            reason = np.where(np.all(np.isfinite(zi), axis=1), "", "nan").astype(object)
            if check is not None:
                extra = check(zi.real if dtype is complex else zi)
                reason = np.where(reason == "", extra, reason)
            bad = reason != ""
            if np.any(bad):
                failure[idx[bad]] = reason[bad]
                # (k + 1) * period, as the samples' times are j * sample_period: t +
                # control_period can round an ulp past the sample it coincides with.
                failed_at[idx[bad]] = (k + 1) * control_period
                alive[idx[bad]] = False
                zi[bad] = z[idx[bad]]
            z[idx] = zi
        if (k + 1) % per_sample == 0:
            Z[:, (k + 1) // per_sample] = z
        if progress is not None and (k + 1) % max(1, periods // 100) == 0:
            progress((k + 1) / periods)
    U[:, -1] = np.asarray(controller(duration, z), dtype=dtype)
    return ZOHResult(t=np.arange(nsample) * sample_period, z=Z, u=U, failed_at=failed_at,
                     failure=failure, steps=periods * substeps)


#: States (numbers) kept at once by :func:`_located_period` for the batch evaluation of
#: the switching functions: a long control period is taken in blocks of steps.
LOCATE_BLOCK = 1 << 20


def _located_period(z, u, substeps, stepper, period_kernel, switching, make=ETDRK4):
    """`substeps` steps of rows `z` (inputs `u`) with the switching functions compared
    across every step: the period's states after each step are evaluated in one batch,
    and a row whose signs differ between a step's ends has that step redone with its
    crossing located (:func:`located_step`) and the rest of its period stepped (and
    checked) again from there, so a period with any number of crossings, an even one
    included, keeps the order. A fractional step (a root's iterate, a split's rest)
    builds its scheme afresh: each fraction is used once."""
    def step(zz, uu, h):
        st = stepper if h == stepper.h else make(stepper.rhs, stepper.c, h)
        if period_kernel is not None:
            return period_kernel(np.array(zz), np.ascontiguousarray(uu), 1, st)
        return st.step(zz, uu)
    # In blocks of steps, so the states kept at once stay within LOCATE_BLOCK.
    block = max(1, LOCATE_BLOCK // max(1, z.size))
    done = 0
    while done < substeps and len(z):
        n = min(block, substeps - done)
        z = _located_block(z, u, n, stepper, step, switching)
        done += n
    return z


def _located_block(z, u, substeps, stepper, step, switching):
    """:func:`_located_period`'s `substeps` steps, the states after each kept and their
    switching functions evaluated in one batch."""
    states = [z]
    for _ in range(substeps):
        states.append(step(states[-1], u, stepper.h))
    Z = np.stack(states)                                   # (substeps + 1) x rows x dim
    rows, dim = z.shape
    G = np.asarray(switching(Z.reshape(-1, dim).real,
                             np.tile(u.real, (substeps + 1, 1))), dtype=float)
    G = G.reshape(substeps + 1, rows, -1)
    change = np.any(G[1:] * G[:-1] < 0, axis=2)            # substeps x rows
    out = Z[-1].copy()
    for r in np.flatnonzero(change.any(axis=0)):
        j = int(np.argmax(change[:, r]))                   # its first straddling step
        zr, ur = Z[j, r:r + 1], u[r:r + 1]
        zr = located_step(zr, ur, stepper.h, step, switching)
        if substeps - j - 1:
            zr = _located_block(zr, ur, substeps - j - 1, stepper, step, switching)
        out[r] = zr[0]
    return out


#: Control periods per compiled call of :func:`integrate_zoh_stretches` (rounded down to
#: whole sample periods, at least one): long enough that the per-call work in Python (the
#: health check on every period's states at once) is small beside the periods' own.
STRETCH_PERIODS = 50


def integrate_zoh_stretches(stretch, inputs, z0: np.ndarray, *, duration: float,
                            control_period: float, substeps: int, sample_period: float,
                            stepper: ETDRK4, health: Callable, progress=None) -> ZOHResult:
    """:func:`integrate_zoh` with the law inside a compiled stretch of periods.

    `stretch(z, nper, substeps, stepper)` advances the rows `z` by `nper` control periods,
    each under the law evaluated at its start and held, and returns every period's end
    states (nper x rows x dim); `inputs(z)` is the same law on rows of states (the
    recorded inputs); `health(z) -> (reason per row, '' healthy; condition (3) per row)`
    is the check of every period's end, pure and row-wise.

    The result equals :func:`integrate_zoh`'s under the same law and check: the check
    runs on the stored states of every period after the stretch instead of after each
    period, and a case that failed inside a stretch is set back to its last healthy
    state, where the per-period loop would have frozen it (the cases are independent,
    so the periods it ran past its failure change nothing else). ``extra`` holds
    ``checked_conditioning``: per case, the smallest condition (3) over the states the
    check saw."""
    z = np.array(z0, dtype=float)
    nbatch, dim = z.shape
    periods = steps_per(duration, control_period, outer_name="duration",
                        inner_name="control_period")
    per_sample = steps_per(sample_period, control_period, outer_name="sample",
                           inner_name="control_period")
    nsample = periods // per_sample + 1
    per_call = max(1, STRETCH_PERIODS // per_sample) * per_sample
    Z = np.empty((nbatch, nsample, dim))
    failed_at = np.full(nbatch, np.nan)
    failure = np.full(nbatch, "", dtype=object)
    alive = np.ones(nbatch, dtype=bool)
    checked = np.full(nbatch, np.inf)
    Z[:, 0] = z
    k0 = 0
    while k0 < periods:
        nper = min(per_call, periods - k0)
        idx = np.flatnonzero(alive)
        ends = None
        if idx.size:
            ends = stretch(np.ascontiguousarray(z[idx]), nper, substeps, stepper)
            flat = ends.reshape(-1, dim)
            finite = np.all(np.isfinite(flat), axis=1)
            reason = np.full(flat.shape[0], "nan", dtype=object)
            cond = np.full(flat.shape[0], np.nan)
            if finite.any():
                reason[finite], cond[finite] = health(flat[finite])
            reason = reason.reshape(nper, idx.size)
            cond = cond.reshape(nper, idx.size)
            bad = reason != ""
            first = np.where(bad.any(axis=0), np.argmax(bad, axis=0), nper)
            # The check saw every period up to and including a case's failure.
            seen = np.arange(nper)[:, None] <= first[None, :]
            checked[idx] = np.fmin(checked[idx], np.fmin.reduce(np.where(seen, cond, np.nan),
                                                                 axis=0))
            stopped = first < nper
            # Each case's states at the period ends, frozen from its failure on.
            last = np.minimum(np.arange(nper)[:, None], first[None, :] - 1)
            start = z[idx]
            frozen = np.where((last >= 0)[:, :, None],
                              ends[np.maximum(last, 0), np.arange(idx.size)[None, :]],
                              start[None, :, :])
            if stopped.any():
                rows = idx[stopped]
                failure[rows] = reason[first[stopped], np.flatnonzero(stopped)]
                failed_at[rows] = (k0 + first[stopped] + 1) * control_period
                alive[rows] = False
            ends = frozen
        for j in range(per_sample - 1, nper, per_sample):
            if ends is not None:
                z[idx] = ends[j]
            Z[:, (k0 + j + 1) // per_sample] = z
        if ends is not None:
            z[idx] = ends[-1]
        k0 += nper
        if progress is not None:
            progress(k0 / periods)
    # The inputs as the per-period loop records them: the law at each sample's start, on
    # every case (a stopped one at its frozen state).
    U = np.asarray(inputs(Z.reshape(-1, dim)), dtype=float).reshape(nbatch, nsample, -1)
    return ZOHResult(t=np.arange(nsample) * sample_period, z=Z, u=U, failed_at=failed_at,
                     failure=failure, steps=periods * substeps,
                     extra={"checked_conditioning": checked})
