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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["ETDRK4", "ZOHResult", "integrate_zoh", "steps_per"]

INTEGRATOR_ORDER = 4


def steps_per(outer: float, inner: float, *, outer_name: str, inner_name: str) -> int:
    """The integer ratio outer/inner, or a ValueError naming both arguments."""
    ratio = outer / inner
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"{outer_name}={outer!r} must be a positive integer multiple of "
                         f"{inner_name}={inner!r}")
    return k


class ETDRK4:
    """One ETDRK4 step of :math:`\\dot z = c z + N(z, u)`, batched over rows of `z`."""

    def __init__(self, rhs: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 linear: np.ndarray, h: float, contour_points: int = 32):
        self.rhs = rhs
        self.c = np.asarray(linear, dtype=float)
        self.h = float(h)
        z = self.h * self.c
        roots = np.exp(1j * np.pi * (np.arange(1, contour_points + 1) - 0.5) / contour_points)
        lr = z[:, None] + roots[None, :]
        mean = lambda a: np.real(np.mean(a, axis=1))  # noqa: E731
        self.E = np.exp(z)
        self.E2 = np.exp(z / 2)
        self.Q = self.h * mean((np.exp(lr / 2) - 1) / lr)
        self.f1 = self.h * mean((-4 - lr + np.exp(lr) * (4 - 3 * lr + lr**2)) / lr**3)
        self.f2 = self.h * mean((2 + lr + np.exp(lr) * (-2 + lr)) / lr**3)
        self.f3 = self.h * mean((-4 - 3 * lr - lr**2 + np.exp(lr) * (4 - lr)) / lr**3)
        # Where c = 0 the scheme is classical RK4: its coefficients exactly (the contour
        # means equal them only to round-off).
        zero = self.c == 0
        self.E[zero], self.E2[zero] = 1.0, 1.0
        self.Q[zero] = self.h / 2
        self.f1[zero] = self.f2[zero] = self.f3[zero] = self.h / 6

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
                  period_kernel: Callable | None = None) -> ZOHResult:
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
    stepper = ETDRK4(rhs, linear, control_period / substeps)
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
            if period_kernel is not None:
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
