r"""Actuator states with a range: the projected ODE, and fixed steps that locate its switches.

An activation clamped to a range (MuJoCo's ``actlimited``/``actrange``) follows the
projected ODE

.. math::  \dot a = \begin{cases} 0 & a = a_{hi},\ f > 0 \ \text{or}\ a = a_{lo},\ f < 0 \\
                                 f(z, u) & \text{otherwise} \end{cases}

with the state kept in ``[a_lo, a_hi]``. Its right-hand side is discontinuous where the
state reaches a bound, so a fixed step across that moment is low order (RK4's local
error there is O(h^2) in the activation and the global error second order in h), unless
the switch time is located. :class:`ProjectedStepper` does so: a step whose result puts a
ranged state beyond a bound it was inside is split at the crossing, found by the
Illinois variant of the secant method on the step fraction (the state after a step of
fraction theta, minus the bound) to round-off; the state is set to the bound there and
the rest of the step runs on the projected right-hand side (at the bound its rate is
zero, so the scheme keeps it there exactly). Leaving a bound needs no location: the
activation rates of the importer depend on the state itself and the held input only, so
the outward rate changes sign only where the input changes, at a control period's
start, which is a step's start.

The projection is applied around the system's generated right-hand side (the state is
clipped into range before it is evaluated and the outward rate zeroed after), not in
the generated code: the rendering of :mod:`reduced_model.rhs_program` is unchanged, and
so are the compiled kernels, which integrate the unprojected ODE: a ranged run takes the
compiled period and redoes here only the rows at or across a bound
(:meth:`reduced_model.simulation.FormRunner.period_kernel`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

__all__ = ["ProjectedStepper", "projected_rhs", "LOCATE_ITERATIONS"]

#: Secant iterations at most per located switch (round-off is reached in well under 20
#: on a smooth step map; the bracket keeps every iterate inside the step).
LOCATE_ITERATIONS = 60


def _bounds(index: Sequence[int], ranges: Sequence[tuple[float, float]]):
    idx = np.asarray(index, dtype=int)
    lo = np.array([r[0] for r in ranges], dtype=float)
    hi = np.array([r[1] for r in ranges], dtype=float)
    return idx, lo, hi


def projected_rhs(rhs: Callable, index: Sequence[int], ranges: Sequence[tuple[float, float]]
                  ) -> Callable:
    """`rhs` ``(z, u) -> dz`` of the projected ODE: the states `index` clipped into their
    `ranges` before `rhs` is evaluated, their rates zeroed where they sit at a bound and
    point out of it. The returned function takes an optional ``active`` (rows x
    len(index), bool): the projection then applies to those states only (the others
    follow `rhs` unclipped: the smooth extension a step up to a switch integrates)."""
    idx, lo, hi = _bounds(index, ranges)

    def f(z, u, active=None):
        zc = np.array(z, copy=True)
        a = zc[:, idx]
        ar = a.real
        clipped = np.where(ar < lo, lo, np.where(ar > hi, hi, a))
        if active is not None:
            clipped = np.where(active, clipped, a)
        zc[:, idx] = clipped
        dz = np.asarray(rhs(zc, u)).copy()
        r = dz[:, idx]
        rr, cr = r.real, clipped.real
        out = ((cr >= hi) & (rr > 0)) | ((cr <= lo) & (rr < 0))
        if active is not None:
            out &= active
        dz[:, idx] = np.where(out, 0.0, r)
        return dz
    return f


class ProjectedStepper:
    """Fixed steps of the projected ODE of :func:`projected_rhs`, by the ETDRK4 scheme of
    :class:`reduced_model.integrators.ETDRK4` (classical RK4 where `linear` is zero),
    with the switch onto a bound located (`locate`, the default) or not (then the state
    is only clipped into range after each step: second order across the switch).

    A complex state (a complex-step derivative) has its switches located on the real
    part and is stepped with that step fraction, so its imaginary part is the
    derivative of the located run (the switch time's own derivative leaves the other
    states continuous: only the ranged state's rate jumps, and it is set to its bound).

    ``events`` counts the located switches."""

    def __init__(self, rhs: Callable, linear: np.ndarray, h: float, index: Sequence[int],
                 ranges: Sequence[tuple[float, float]], *, locate: bool = True):
        from .integrators import ETDRK4
        self.idx, self.lo, self.hi = _bounds(index, ranges)
        self.rhs = projected_rhs(rhs, index, ranges)
        self.base = ETDRK4(self.rhs, linear, h)
        self.c, self.h, self.locate = self.base.c, self.base.h, locate
        # The fixed step's coefficients, as ETDRK4's (the compiled period kernels take
        # them from the stepper).
        self.E, self.E2, self.Q, self.f1, self.f2, self.f3 = (
            self.base.E, self.base.E2, self.base.Q, self.base.f1, self.base.f2, self.base.f3)
        self.events = 0

    # -- steps ---------------------------------------------------------------------
    def _step_rows(self, z: np.ndarray, u: np.ndarray, h, active=None) -> np.ndarray:
        """One ETDRK4 step of the projected ODE (projection on the `active` states; all
        when None) of size `h`: the stepper's own (None) or per row (an array)."""
        return self.base.step_rows(z, u, h, rhs=lambda x, uu: self.rhs(x, uu, active))

    def _clip(self, z: np.ndarray) -> np.ndarray:
        a = z[:, self.idx]
        ar = a.real
        z[:, self.idx] = np.where(ar < self.lo, self.lo, np.where(ar > self.hi, self.hi, a))
        return z

    def inside(self, z: np.ndarray) -> np.ndarray:
        """Rows x ranged states: strictly inside the range (real part; False for NaN)."""
        a = z[:, self.idx].real
        return (a > self.lo) & (a < self.hi)

    _inside = inside

    def _crossing(self, z0: np.ndarray, z1: np.ndarray):
        """Per row: the ranged state (column of idx) that crosses a bound first by linear
        interpolation, -1 when none; and that bound."""
        a0, a1 = z0[:, self.idx].real, z1[:, self.idx].real
        inside = self._inside(z0)
        up, down = inside & (a1 > self.hi), inside & (a1 < self.lo)
        bound = np.where(up, self.hi, self.lo)
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(up | down, (bound - a0) / (a1 - a0), np.inf)
        k = np.argmin(frac, axis=1)
        rows = np.arange(len(z0))
        hit = np.isfinite(frac[rows, k])
        return np.where(hit, k, -1), bound[rows, k]

    def step(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        if not self.locate:
            return self._clip(self._step_rows(z, u, None))
        # States inside their range follow the unprojected rate through the step (the
        # smooth extension), those at a bound the projected one.
        active = ~self._inside(z)
        z1 = self._step_rows(z, u, None, active)
        col, bound = self._crossing(z, z1)
        rows = np.flatnonzero(col >= 0)
        if rows.size == 0:
            return self._clip(z1)
        out = z1
        zr, ur, actr = z[rows].copy(), u[rows], active[rows]
        remaining = np.full(rows.size, self.h)
        colr, boundr = col[rows], bound[rows]
        # Each pass locates one switch per row and runs the rest of the step from it; a
        # row with ranged states crossing in the same step takes one pass per switch.
        for _ in range(len(self.idx) + 1):
            sel = np.flatnonzero(colr >= 0)
            if sel.size == 0:
                break
            theta = self._locate(zr[sel], ur[sel], remaining[sel], colr[sel], boundr[sel],
                                 actr[sel])
            zs = self._step_rows(zr[sel], ur[sel], theta * remaining[sel], actr[sel])
            zs[np.arange(sel.size), self.idx[colr[sel]]] = boundr[sel]
            actr[sel, colr[sel]] = True
            self.events += sel.size
            zr[sel] = self._clip(zs)
            remaining[sel] *= 1.0 - theta
            # The rest of the step, and whether another state crosses in it.
            trial = self._step_rows(zr[sel], ur[sel], remaining[sel], actr[sel])
            c2, b2 = self._crossing(zr[sel], trial)
            done = c2 < 0
            out[rows[sel[done]]] = trial[done]
            colr[sel], boundr[sel] = c2, b2
        return self._clip(out)

    def _locate(self, z, u, h, col, bound, active) -> np.ndarray:
        """The step fraction theta in (0, 1] per row at which state `col` reaches
        `bound`: Illinois false position on g(theta) = a(step(z, theta h)) - bound (real
        parts), bracketed by g(0) (inside) and g(1) (beyond), to round-off. Each row
        stops on its own (at |g| within round-off of the bound, g = 0 included, or a
        bracket of a few ulps); only the rows still open are stepped."""
        z, u = np.real(z), np.real(u)
        n = len(z)
        k = self.idx[col]
        eps = np.finfo(float).eps
        tol = 4 * eps * np.maximum(1.0, np.abs(bound))
        ta, ga = np.zeros(n), z[np.arange(n), k] - bound
        tb = np.ones(n)
        gb = self._step_rows(z, u, h, active)[np.arange(n), k] - bound
        side = np.zeros(n)
        t = tb.copy()
        open_ = np.arange(n)
        for _ in range(LOCATE_ITERATIONS):
            if open_.size == 0:
                break
            a_, b_, fa, fb = ta[open_], tb[open_], ga[open_], gb[open_]
            with np.errstate(divide="ignore", invalid="ignore"):
                tt = (a_ * fb - b_ * fa) / (fb - fa)
            tt = np.where(np.isfinite(tt) & (tt > a_) & (tt < b_), tt, 0.5 * (a_ + b_))
            g = (self._step_rows(z[open_], u[open_], tt * h[open_], active[open_])
                 [np.arange(open_.size), k[open_]] - bound[open_])
            t[open_] = tt
            done = (np.abs(g) <= tol[open_]) | (b_ - a_ <= 4 * eps) | ~np.isfinite(g)
            left = np.sign(g) == np.sign(fa)
            s_ = side[open_]
            # Illinois: the end that stays twice in a row has its value halved.
            fb = np.where(left & (s_ == 1), fb / 2, fb)
            fa = np.where(~left & (s_ == -1), fa / 2, fa)
            ta[open_], ga[open_] = np.where(left, tt, a_), np.where(left, g, fa)
            tb[open_], gb[open_] = np.where(left, b_, tt), np.where(left, fb, g)
            side[open_] = np.where(left, 1, -1)
            open_ = open_[~done]
        return t
