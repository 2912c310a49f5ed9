r"""Discrete-time estimation at the control period: the sensor model and the Kalman gain.

Sensor model (the same on every model, MuJoCo and reduced, so the comparison
stays like for like). At control instant :math:`t_k = k h` the controller gets

.. math:: y_k = \mathcal{Q}_\Delta\big(s(t_{k-d}) + \sigma\,n_{k-d}\big),
   \qquad \mathcal{Q}_\Delta(x) = \Delta\,\mathrm{round}(x/\Delta)

per sensor: the true reading `s` (MuJoCo's ``sensordata``, or the reduced
model's state), delayed by ``d = delay / h`` control periods, plus white
Gaussian noise of standard deviation :math:`\sigma` (``noise``), rounded to the
quantization step :math:`\Delta` (``quantization``; 0: none). Before
:math:`t = \text{delay}` no reading has arrived. The noise samples of case `c`
come from their own stream, ``SeedSequence([seed, 12, c])``, so a case's
readings do not depend on the batch it runs in, the chunking or the model.

Kalman gain. On :math:`x_{k+1} = A_d x_k + B_d u_k + w_k`,
:math:`y_k = C x_k + v_k` with :math:`\mathrm{cov}\,w = W`,
:math:`\mathrm{cov}\,v = V` (quantization counted as uniform noise of variance
:math:`\Delta^2/12`), the steady-state filter (current-estimator form)

.. math:: \hat x_{k|k} = \hat x_{k|k-1} + L (y_k - C \hat x_{k|k-1}),\qquad
          \hat x_{k+1|k} = A_d \hat x_{k|k} + B_d u_k,

with :math:`L = \Sigma C^T (C \Sigma C^T + V)^{-1}` and :math:`\Sigma` the
stabilizing solution of the discrete Riccati equation. Its estimation error
obeys :math:`e_{k+1} = (I - L C) A_d\,e_k`; the spectral radius of that matrix
is the convergence rate the design predicts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import scipy.linalg

from .errors import ArgumentError
from .integrators import whole_ratio

__all__ = ["SENSOR_STREAM", "SensorModel", "SensorModelError", "zoh_discretize",
           "KalmanDesign", "kalman_design"]

#: Key of the sensor-noise stream in the SeedSequence (the sampler uses others).
SENSOR_STREAM = 12


class SensorModelError(ArgumentError):
    """A sensor model that cannot be applied; the message names the value, ``argument``
    the field at fault (``sensors``, ``noise``, ``quantization``, ``delay``,
    ``observer``)."""

    default_argument = "sensors"


@dataclass(frozen=True)
class SensorModel:
    """Which quantities are measured and how: noise, quantization, delay, seed."""

    sensors: tuple[str, ...]
    noise: Mapping[str, float] = field(default_factory=dict)          # standard deviation
    quantization: Mapping[str, float] = field(default_factory=dict)   # step (0: none)
    delay: float = 0.0                                                # s
    seed: int = 0

    def __post_init__(self):
        if not self.sensors:
            raise SensorModelError("sensors=(): at least one sensor is needed")
        for kind, table in (("noise", self.noise), ("quantization", self.quantization)):
            for name, value in table.items():
                if name not in self.sensors:
                    raise SensorModelError(f"{kind} {name}={value!r}: {name} is not among the "
                                           f"sensors {', '.join(self.sensors)}", argument=kind)
                if not (np.isfinite(value) and value >= 0):
                    raise SensorModelError(f"{kind} {name}={value!r}: must be finite and >= 0",
                                           argument=kind)
        if not (np.isfinite(self.delay) and self.delay >= 0):
            raise SensorModelError(f"delay={self.delay!r}: must be finite and >= 0 s",
                                   argument="delay")

    @property
    def sigma(self) -> np.ndarray:
        return np.array([float(self.noise.get(s, 0.0)) for s in self.sensors])

    @property
    def step(self) -> np.ndarray:
        return np.array([float(self.quantization.get(s, 0.0)) for s in self.sensors])

    def delay_periods(self, control_period: float) -> int:
        k = whole_ratio(self.delay, control_period)
        if k is None:
            raise SensorModelError(f"delay={self.delay!r}: must be an integer multiple of the "
                                   f"control period {control_period!r} s", argument="delay")
        return k

    def noise_samples(self, case_ids: Sequence[int], periods: int) -> np.ndarray:
        """Standard normal samples, cases x (periods + 1) x sensors, one stream per case."""
        out = np.empty((len(case_ids), periods + 1, len(self.sensors)))
        for row, case in enumerate(case_ids):
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, SENSOR_STREAM,
                                                                int(case)]))
            out[row] = rng.standard_normal((periods + 1, len(self.sensors)))
        return out

    def corrupt(self, true: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Noisy, quantized readings from true ones (batch x sensors) and unit normals."""
        y = true + self.sigma * normals
        step = self.step
        q = step > 0
        if np.any(q):
            y[:, q] = step[q] * np.round(y[:, q] / step[q])
        return y

    def variance(self, floor: np.ndarray) -> np.ndarray:
        """Per-sensor measurement variance for the filter design: sigma^2 + step^2 / 12,
        at least ``floor^2`` (a perfect sensor still needs V > 0)."""
        return np.maximum(self.sigma**2 + self.step**2 / 12.0, np.square(floor))

    def as_dict(self) -> dict:
        return {"sensors": list(self.sensors), "noise": {s: float(self.noise.get(s, 0.0))
                                                         for s in self.sensors},
                "quantization": {s: float(self.quantization.get(s, 0.0)) for s in self.sensors},
                "delay": self.delay, "seed": self.seed,
                "model": "y_k = round_step(s(t_{k-d}) + sigma n_{k-d}), n ~ N(0,1) per case "
                         "stream SeedSequence([seed, 12, case]); no reading before t = delay"}


def zoh_discretize(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization: expm([[A, B], [0, 0]] h)."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * h)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class KalmanDesign:
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    W: np.ndarray
    V: np.ndarray
    L: np.ndarray             # measurement-update gain
    Sigma: np.ndarray         # steady prediction covariance
    error_matrix: np.ndarray  # (I - L C) Ad
    rate: float               # its spectral radius: the error shrinks by this per period


def kalman_design(A: np.ndarray, B: np.ndarray, C: np.ndarray, h: float, W: np.ndarray,
                  V: np.ndarray) -> KalmanDesign:
    """Steady-state Kalman filter of the ZOH discretization of (A, B) at period `h`."""
    Ad, Bd = zoh_discretize(A, B, h)
    C = np.atleast_2d(C)
    Sigma = scipy.linalg.solve_discrete_are(Ad.T, C.T, W, V)
    L = Sigma @ C.T @ np.linalg.inv(C @ Sigma @ C.T + V)
    E = (np.eye(A.shape[0]) - L @ C) @ Ad
    return KalmanDesign(Ad=Ad, Bd=Bd, C=C, W=W, V=V, L=L, Sigma=Sigma, error_matrix=E,
                        rate=float(np.max(np.abs(np.linalg.eigvals(E)))))
