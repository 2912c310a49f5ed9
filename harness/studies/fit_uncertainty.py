r"""The uncertainty of `harness fit`'s estimates when the record's errors are not white.

:mod:`harness.studies.fit` linearizes the weighted least-squares estimate at its optimum:
an error e in the record (columns x samples, weighted by 1/sigma) moves the unknowns by

.. math:: \delta = A\,e, \qquad A = (J^T J)^{-1} J^T = J^+ ,

so their covariance is :math:`A\,\mathrm{Cov}(e)\,A^T`. Three parts, each reported:

* ``std_white``: independent errors of the stated (or estimated) sigmas, Cov(e) = I: the
  Fisher information's inverse :math:`(J^T J)^{-1}` (Cramér-Rao), the fit's standard
  error before this module.
* ``std_correlated``: the residuals of a column whose lag-one autocorrelation is
  significant (above :data:`SIGNIFICANT_LAG1` / sqrt(N): independent errors give
  0 +- 1/sqrt(N)) are not independent: that column's errors count as N/tau independent
  ones (the effective sample size), tau its residuals' integrated autocorrelation time
  (:func:`integrated_time`, Sokal's automatic window). Its block of Cov(e) becomes
  tau max(s^2, 1) I, s^2 the residual's mean square in units of its sigma (a sandwich:
  the estimate keeps its weights). Every other column keeps Cov(e) = I, so a record
  whose residuals are white keeps ``std_white`` exactly.
* ``systematic_floor``: a record that is itself a simulation carries its integrator's
  step error b(t), smooth in time: a bias of the estimate, :math:`A\,b`, which no
  residual shows (the fit absorbs its component along J; the residual is the rest). Given
  the same motion recorded at another step (a *companion*, the ratio of its step to the
  record's, the integrator's order p), Richardson's estimate of the record's own error
  (:func:`harness.comparison.richardson_error`) pushed through A is the shift of the
  estimate it causes (``systematic_shift``, signed: estimate - truth); the floor is its
  magnitude. A companion recorded in closed loop had its own inputs: its difference from
  the record is first brought to the record's inputs by the fitted model's response to
  the difference of the inputs (one run of the model; its own error is far below).

The reported ``std`` is :math:`\sqrt{\mathrm{std\_correlated}^2 + \mathrm{floor}^2}`:
the floor added in quadrature, as a standard uncertainty of an uncorrected systematic
effect, not as a bound. The floor is an estimate, not a bound (Richardson's leading
term); in quadrature the sum is at least each part, and when the estimate is right the
95 % interval +- 1.96 std keeps a coverage of at least 95 % whatever the ratio of bias
to noise (:func:`quadrature_coverage`), where adding the floor to 1.96 std_correlated
would over-cover, and counts a residual correlation caused by the same step error twice
in the worst case by sqrt(2). The correlations are those of the whole covariance,
:math:`A\,\mathrm{Cov}(e)\,A^T + \delta\,\delta^T` (one systematic error moves every
estimate at once).

The companion's difference from the record is taken for the step's alone: both are
meant to be the same noise-free simulation. Noise in the record would enter the floor
(at ratio 0.5, 4/3 of the noise's own effect on the estimate), and the command line
warns when ``--noise`` and a companion are given together.

Checks of the floor (``systematic.residual_ratio`` per column): were the estimate b
exact on a noise-free record, its component the fit cannot absorb would *be* the
residual; far above 1 the companion is not in its integrator's asymptotic range (a
coarser companion whose stiff states are pre-asymptotic), and the floor overstates. A
companion at a finer step (ratio < 1: Richardson's estimate of the record's own, coarse,
level) is robust to that and to an order that is lower in some column than the one given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from ..comparison import richardson_error
from ..recorded import Recording

__all__ = ["Companion", "SIGNIFICANT_LAG1", "SOKAL_WINDOW", "integrated_time",
           "significant_lag1", "record_error", "Pseudoinverse", "pseudoinverse",
           "quadrature_coverage", "STD_METHODS"]

#: A column's residuals are widened when their lag-one autocorrelation exceeds this many
#: standard deviations of its value for independent errors (1/sqrt(N)): a false alarm on
#: white residuals in 3e-5 of the columns (one-sided normal tail at 4).
SIGNIFICANT_LAG1 = 4.0
#: Sokal's automatic window: the integrated autocorrelation time summed to the smallest
#: lag M with M >= SOKAL_WINDOW tau(M) (A. Sokal, Monte Carlo methods in statistical
#: mechanics, 1996, section 3: the window's bias ~exp(-M/tau), its variance ~M/N).
SOKAL_WINDOW = 5.0

#: std_method -> what it means (fit.json's ``std_method`` and fit.md's paragraph).
STD_METHODS = {
    "fisher": "the Fisher information (J^T J)^-1 at the optimum, for independent errors of "
              "the sigmas (Cramér-Rao; the residuals are white)",
    "effective-sample-size": "the Fisher information with each column whose residuals are "
                             "correlated counted as N/tau independent samples (tau its "
                             "residuals' integrated autocorrelation time), as a sandwich "
                             "A Cov(e) A^T",
}
FLOOR_METHOD = ("plus a systematic floor added in quadrature: the record's own step error, "
                "Richardson's estimate from the companion record, pushed through "
                "(J^T J)^-1 J^T")


@dataclass(frozen=True)
class Companion:
    """The same motion recorded at another step: `ratio` is its step over the record's
    (2: twice as coarse, as validate's coarse level beside its stored fine one; 0.5: half
    of it), `order` the integrator's order of convergence."""

    recording: Recording
    ratio: float
    order: float

    @property
    def level(self) -> str:
        """The record's level in the Richardson pair."""
        return "fine" if self.ratio > 1 else "coarse"


def integrated_time(x: np.ndarray, window: float = SOKAL_WINDOW) -> float:
    r"""The integrated autocorrelation time :math:`\tau = 1 + 2\sum_{k=1}^{M}\rho_k` of the
    series `x` (its mean removed), summed to Sokal's automatic window (the smallest M with
    M >= window tau(M)); N / tau is its effective number of independent samples. At least
    1 (white), at most N (one sample's worth); a series whose window never closes gets
    tau(N - 1)."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    n = len(x)
    if n < 2:
        return 1.0
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(x, size)
    acov = np.fft.irfft(f * np.conj(f), size)[:n]
    if acov[0] <= 0:
        return 1.0
    rho = acov / acov[0]
    tau = 1.0 + 2.0 * np.cumsum(rho[1:])          # tau(M) for M = 1 .. n-1
    m = np.arange(1, n)
    closed = np.flatnonzero(m >= window * tau)
    t = float(tau[closed[0]] if closed.size else tau[-1])
    return float(min(max(t, 1.0), n))


def significant_lag1(rho1: float, n: int) -> bool:
    """Whether a lag-one autocorrelation `rho1` of `n` residuals says they are correlated
    (positively: :data:`SIGNIFICANT_LAG1` standard deviations of independent errors')."""
    return rho1 > SIGNIFICANT_LAG1 / math.sqrt(max(n, 1))


def record_error(y: np.ndarray, companion_y: np.ndarray, companion: Companion) -> np.ndarray:
    """Richardson's estimate of the record's own step error b = record - exact motion
    (the negative of :func:`~harness.comparison.richardson_error`'s correction), from the
    record `y` and the companion `companion_y` (both columns x samples, the companion's
    already brought to the record's inputs)."""
    q = companion.ratio
    if q > 1:
        correction = richardson_error(companion_y, y, companion.order, ratio=q, level="fine")
    else:
        correction = richardson_error(y, companion_y, companion.order, ratio=1.0 / q,
                                      level="coarse")
    return -correction


@dataclass
class Pseudoinverse:
    """The weighted Jacobian's pseudo-inverse through the SVD of its unit-scaled columns:
    `matrix` is A = J^+ (unknowns x rows), `keep` which singular directions it inverts."""

    matrix: np.ndarray
    sv: np.ndarray
    vt: np.ndarray
    scale: np.ndarray
    keep: np.ndarray

    @property
    def covariance(self) -> np.ndarray:
        """(J^T J)^-1 on the separable directions: A A^T."""
        vk = self.vt[self.keep].T / self.scale[:, None]
        return (vk / self.sv[self.keep] ** 2) @ vk.T


def pseudoinverse(J: np.ndarray, tol: float) -> Pseudoinverse:
    """:class:`Pseudoinverse` of `J` (rows x unknowns), dropping the singular values of the
    unit-scaled columns below `tol` of the largest (combinations the record cannot
    separate)."""
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    U, sv, Vt = np.linalg.svd(J / scale, full_matrices=False)
    keep = sv / sv[0] >= tol
    vk = Vt[keep].T / scale[:, None]
    return Pseudoinverse((vk / sv[keep]) @ U[:, keep].T, sv, Vt, scale, keep)


def quadrature_coverage(ratio: float, z: float = 1.96) -> float:
    """The probability that estimate +- z sqrt(sigma^2 + b^2) holds the truth when the
    estimate's error is b + N(0, sigma^2), the bias b known in magnitude (b = `ratio`
    sigma): the coverage of an interval with the floor added in quadrature."""
    half = z * math.sqrt(1.0 + ratio ** 2)
    return float(norm.cdf(half - ratio) - norm.cdf(-half - ratio))
