r"""Output feedback for any controlled :class:`ConstrainedSystem`: what each sensor sees,
and the LQR acting on an observer's estimate (Kalman filter or extended Kalman filter).

Sensors are states by name: any coordinate or rate (independent or dependent) and
any actuator state. In the controlled subsystem of an LQR design (after the
Aizerman-Gantmacher change, the critical variables f excluded; the controlled
states are the independent coordinates and rates and the actuator states) a
dependent reading is, to first order on the manifold f = 0, a combination of the
independent ones: :math:`q_\sigma - q_{\sigma,eq} = b^*_{\sigma j}(q_j - q_{j,eq})`,
:math:`\dot q_\sigma = b^*_{\sigma j}\dot q_j`, with :math:`b^* = B(q_{eq})` (7).

Observers (both drive the design's gain, on the estimate):

* ``kalman``: the steady-state Kalman filter of the first approximation (19),
  ZOH-discretized at the control period (:mod:`reduced_model.estimation`);
* ``ekf``: an extended Kalman filter on the nonlinear redundant model (8): the
  estimate is propagated over each period by ETDRK4 on the full model, the
  covariance by the central-difference Jacobian of that one-period map, and the
  readings are the exact nonlinear functions of the state (dependent coordinates
  from the loop constraints).

Delay: a reading of period k - d corrects the estimate of that period; the
correction (and, for the EKF, the covariance) is carried to the present through
the stored one-period Jacobians (exact for ``kalman``, first order for ``ekf``).

Process noise of the design: a disturbance on every input held over each period
(``input_noise``, in the input's unit) plus a small white disturbance on every
controlled state, :data:`PROCESS_STATE_NOISE` of its tolerance per sqrt(s).
Measurement noise: the sensor model's own (noise, quantization), at least
:data:`MEASUREMENT_FLOOR` of the tolerance of the state it reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .estimation import KalmanDesign, SensorModel, SensorModelError, kalman_design, zoh_discretize
from .integrators import steps_per
from .linear_design import LinearDesign
from .observability import ObservabilityResult, minimal_subsets, observability, sensor_subsets

__all__ = ["OBSERVERS", "PROCESS_STATE_NOISE", "MEASUREMENT_FLOOR", "EKF_SUBSTEPS",
           "UnobservableError", "SensorRows", "ObserverDesign", "design_observer",
           "sensor_table", "check_sensors", "EKFModel", "ObserverController"]

OBSERVERS = ("kalman", "ekf")
#: White disturbance on every controlled state, as a fraction of its tolerance per sqrt(s).
PROCESS_STATE_NOISE = 0.05
#: Smallest measurement standard deviation of the design, as a fraction of the
#: tolerance of the state a sensor reads (a noise-free, unquantized sensor still needs V > 0).
MEASUREMENT_FLOOR = 1e-4
#: ETDRK4 steps per control period of the EKF's internal model.
EKF_SUBSTEPS = 4

_DETECTABLE_NOTE = ("; the set is detectable (the unseen modes are stable), but an observer "
                    "is designed only from an observable set")


class UnobservableError(ValueError):
    """A sensor set from which the controlled subsystem cannot be estimated."""


class SensorRows:
    """Each sensor's row in the controlled states of a design, and the tolerance of the
    state it reads.

    `names` are the state names a sensor may read (coordinates, rates, actuator
    states); `tolerances` the controlled states' tolerances, in the design's
    controlled order (``design.transformed.controlled``)."""

    def __init__(self, design: LinearDesign, system, tolerances: Sequence[float]):
        trans = design.transformed
        controlled = [str(s) for s in trans.controlled]
        self.controlled = tuple(controlled)
        self.tolerances = np.asarray(tolerances, dtype=float)
        pos = {name: k for k, name in enumerate(controlled)}
        b = trans.b_star
        rows, tol = {}, {}
        for name in controlled:
            row = np.zeros(len(controlled))
            row[pos[name]] = 1.0
            rows[name], tol[name] = row, self.tolerances[pos[name]]
        ind = [str(q) for q in system.independent]
        ind_rates = [str(system.velocities[q]) for q in system.independent]
        for sigma, qd in enumerate(system.dependent):
            for sym, targets in ((qd, ind), (system.velocities[qd], ind_rates)):
                row = np.zeros(len(controlled))
                for j, target in enumerate(targets):
                    row[pos[target]] = b[sigma, j]
                rows[str(sym)] = row
                # The tolerance of the independent state the reading follows most.
                weight = [abs(b[sigma, j]) * self.tolerances[pos[t]] for j, t in
                          enumerate(targets)]
                tol[str(sym)] = self.tolerances[pos[targets[int(np.argmax(weight))]]]
        self.rows = rows
        self.tolerance_of = tol

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.rows)

    def matrix(self, sensors: Sequence[str]) -> np.ndarray:
        return np.array([self.rows[s] for s in sensors])

    def check(self, sensors: Sequence[str]) -> None:
        unknown = [s for s in sensors if s not in self.rows]
        if unknown:
            raise SensorModelError(f"sensors={','.join(sensors)}: unknown {unknown[0]!r}; "
                                   f"valid sensors {', '.join(self.rows)}")


def sensor_table(design: LinearDesign, rows: SensorRows, names: Sequence[str]) -> dict:
    """The observability test for every subset of `names` at one design's equilibrium."""
    results = sensor_subsets(design.transformed.P, {n: rows.rows[n] for n in names},
                             rows.tolerances, names)
    minimal = minimal_subsets(results)
    ok_det = [set(r.sensors) for r in results if r.detectable]
    minimal_det = [list(r.sensors) for r in results
                   if r.detectable and not any(o < set(r.sensors) for o in ok_det)]
    return {"results": results, "minimal": [list(m) for m in minimal],
            "minimal_detectable": minimal_det, "method": results[0].method}


def check_sensors(design: LinearDesign, rows: SensorRows, sensors) -> ObservabilityResult:
    """The test for one sensor set; UnobservableError naming it when it is not observable."""
    rows.check(sensors)
    res = observability(design.transformed.P, rows.matrix(sensors), rows.tolerances,
                        tuple(sensors))
    if not res.observable:
        unseen = [f"{m.eigenvalue.real:.4g}{m.eigenvalue.imag:+.3g}j"
                  for m in res.modes if not m.seen]
        raise UnobservableError(
            f"sensors={','.join(sensors)}: the controlled subsystem is not observable from "
            f"them (modes at {', '.join(unseen)} 1/s unseen, visibility {res.margin:.2g} <= "
            f"1e-9){_DETECTABLE_NOTE if res.detectable else ''}; `harness sensors` lists "
            "the sets that are")
    return res


@dataclass(frozen=True)
class ObserverDesign:
    """What an observer-based controller needs (picklable)."""

    kind: str
    sensor_model: SensorModel
    kalman: KalmanDesign
    observability: ObservabilityResult
    control_period: float
    tolerances: np.ndarray        # the controlled states' tolerances the design is scaled by

    @property
    def rate(self) -> float:
        return self.kalman.rate


def design_observer(design: LinearDesign, rows: SensorRows, sensor_model: SensorModel,
                    control_period: float, input_noise: Sequence[float],
                    kind: str = "kalman") -> ObserverDesign:
    """Kalman design on the first approximation for `sensor_model`'s sensors."""
    if kind not in OBSERVERS:
        raise SensorModelError(f"observer={kind!r}: valid observers {', '.join(OBSERVERS)}",
                               argument="observer")
    obs = check_sensors(design, rows, sensor_model.sensors)
    trans = design.transformed
    C = rows.matrix(sensor_model.sensors)
    h = float(control_period)
    _, Bd = zoh_discretize(trans.P, trans.Q, h)
    sigma_u = np.asarray(input_noise, dtype=float)
    # A disturbance on each input held over each period (Bd diag(sigma_u^2) Bd^T) and
    # white state noise of intensity (eps tol)^2 per second.
    W = (Bd * sigma_u**2) @ Bd.T + np.diag((PROCESS_STATE_NOISE * rows.tolerances) ** 2 * h)
    floor = np.array([MEASUREMENT_FLOOR * rows.tolerance_of[s] for s in sensor_model.sensors])
    V = np.diag(sensor_model.variance(floor))
    kal = kalman_design(trans.P, trans.Q, C, h, W, V)
    return ObserverDesign(kind=kind, sensor_model=sensor_model, kalman=kal, observability=obs,
                          control_period=h, tolerances=rows.tolerances)


@dataclass(frozen=True)
class EKFModel:
    """What the extended filter needs of the nonlinear model: the redundant form's runner
    (:class:`~reduced_model.simulation.FormRunner`), `full(x)`: redundant states from
    controlled ones (batch rows; NaN rows where they cannot be assembled), `controlled`:
    the controlled states' columns in the redundant state, and `readings(z)`: the
    sensors' exact readings of redundant states."""

    runner: object
    full: Callable[[np.ndarray], np.ndarray]
    controlled: np.ndarray
    readings: Callable[[np.ndarray], np.ndarray]


class ObserverController:
    """Batched output-feedback law: `law` (on the controlled states) on the estimate.

    Called as ``controller(t, z, measured=None)`` once per control period (the
    design's) on the batch's true reported states `z`; ``measured`` (batch x sensors)
    gives the plant's own true readings (MuJoCo's sensordata, already delayed by
    MuJoCo), otherwise `true_readings(z)` are taken and delayed here. The readings
    are then corrupted by the sensor model. A new simulation (t = 0 again) resets the
    estimate; a repeated call at the same instant returns the same input without a
    second update.

    `reference` is the equilibrium's controlled states, `y_eq` the sensors' readings
    there, `u0` its inputs (the linear filter predicts about them)."""

    def __init__(self, law, observer: ObserverDesign, true_readings: Callable, reference,
                 y_eq, u0, case_ids, duration: float, ekf: EKFModel | None = None):
        self.law = law
        self.design = observer
        self.sensors = observer.sensor_model.sensors
        self.h = observer.control_period
        self.control_period = self.h
        self.delay = observer.sensor_model.delay_periods(self.h)
        periods = steps_per(duration, self.h, outer_name="duration", inner_name="control_period")
        self.normals = observer.sensor_model.noise_samples(case_ids, periods)
        self.true_readings = true_readings
        self.reference = np.asarray(reference, dtype=float)
        self.y_eq = np.asarray(y_eq, dtype=float)
        self.u0 = np.asarray(u0, dtype=float)
        self._ekf = None
        if ekf is not None and observer.kind == "ekf":
            # The runner's own stepper: a ranged actuator state's projected ODE too.
            stepper = ekf.runner.stepper(self.h / EKF_SUBSTEPS)
            kernel = ekf.runner.period_kernel()       # compiled ETDRK4 period, or None
            if kernel is None:
                def kernel(z, u, nsteps, st):
                    for _ in range(nsteps):
                        z = st.step(z, u)
                    return z
            self._ekf = (ekf, kernel, stepper)
        elif observer.kind == "ekf":
            raise ValueError("observer='ekf' needs the nonlinear model (ekf=EKFModel(...))")
        self._k = None
        #: Central-difference steps of the EKF's Jacobians: 1e-6 of the tolerances.
        self._fd = 1e-6 * np.asarray(observer.tolerances, dtype=float)

    # ------------------------------------------------------------------ readings
    def _readings(self, k: int, z: np.ndarray, measured) -> np.ndarray | None:
        """Corrupted readings arriving at period k (of period k - d), or None."""
        if measured is None:
            self._truth.append(self.true_readings(z))
            true = self._truth.pop(0) if len(self._truth) > self.delay else None
        else:
            true = np.asarray(measured, dtype=float) if k >= self.delay else None
        if true is None:
            return None
        return self.design.sensor_model.corrupt(true.copy(), self.normals[:, k - self.delay])

    @property
    def estimate(self) -> np.ndarray:
        """The estimate (batch x controlled, absolute) the last input was computed from."""
        return self._x_now

    def reset(self, n: int) -> None:
        kal = self.design.kalman
        x0 = np.tile(self.reference, (n, 1))
        # Slots: estimates (predicted) of periods k - d .. k, and the one-period
        # Jacobians between them; the EKF also keeps the predicted covariances.
        self._x = [x0]
        self._F = []
        self._S = [np.tile(kal.Sigma, (n, 1, 1))] if self._ekf is not None else None
        self._truth = []
        self._k = -1
        self._u = None

    def __call__(self, t: float, z: np.ndarray, measured=None) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        k = int(round(t / self.h))
        if k == 0 and self._k != 0 or self._k is None:
            self.reset(z.shape[0])
        if k == self._k:
            return self._u
        if k != self._k + 1:
            raise ValueError(f"t={t!r}: the observer runs once per control period "
                             f"({self.h!r} s), in order; last period {self._k}")
        y = self._readings(k, z, measured)
        if y is not None:
            self._correct(y)
        x_now = self._x[-1]
        self._x_now = x_now
        u = self.law.on_controlled(x_now)
        self._predict(x_now, u)
        self._u = u
        self._k = k            # only once the period is done: a failed call leaves no trace
        return self._u

    # ------------------------------------------------------------------ filters
    def _h(self, x: np.ndarray) -> np.ndarray:
        ekf = self._ekf[0]
        return ekf.readings(ekf.full(x))

    def _correct(self, y: np.ndarray) -> None:
        kal = self.design.kalman
        x_old = self._x[0]
        if self._ekf is None:
            innovation = y - (self.y_eq + _matvec(kal.C, x_old - self.reference))
            delta = _matvec(kal.L, innovation)
        else:
            H = self._jacobian(self._h, x_old, len(self.sensors))
            S0 = self._S[0]
            Sy = H @ S0 @ np.swapaxes(H, 1, 2) + kal.V
            G = np.linalg.solve(Sy, H @ S0).swapaxes(1, 2)          # S0 H^T Sy^-1
            delta = _stacked_matvec(G, y - self._h(x_old))
            ImGH = np.eye(len(self.reference)) - G @ H
            self._S[0] = ImGH @ S0 @ ImGH.swapaxes(1, 2) + G @ kal.V @ G.swapaxes(1, 2)
            for j, F in enumerate(self._F):
                self._S[j + 1] = F @ self._S[j] @ F.swapaxes(1, 2) + kal.W
        self._x[0] = x_old + delta
        for j, F in enumerate(self._F):
            delta = _matvec(F, delta) if F.ndim == 2 else _stacked_matvec(F, delta)
            self._x[j + 1] = self._x[j + 1] + delta

    def _predict(self, x_now: np.ndarray, u: np.ndarray) -> None:
        kal = self.design.kalman
        if self._ekf is None:
            x_next = (self.reference + _matvec(kal.Ad, x_now - self.reference)
                      + _matvec(kal.Bd, u - self.u0))
            F = kal.Ad
        else:
            x_next, F = self._step_and_jacobian(x_now, u)
            S_next = F @ self._S[-1] @ F.swapaxes(1, 2) + kal.W
            self._S.append(S_next)
        self._x.append(x_next)
        self._F.append(F)
        if len(self._x) > self.delay + 1:
            self._x.pop(0)
            self._F.pop(0)
            if self._S is not None:
                self._S.pop(0)

    def _step_and_jacobian(self, x: np.ndarray, u: np.ndarray):
        """One period of the redundant model from x and its central-difference
        Jacobian, all 2 nc + 1 copies of the batch stepped together."""
        n, nc = x.shape
        X = self._perturbed(x)
        ekf, kernel, stepper = self._ekf
        z = kernel(ekf.full(X), np.ascontiguousarray(np.tile(u, (2 * nc + 1, 1))),
                   EKF_SUBSTEPS, stepper)[:, ekf.controlled]
        return z[:n], self._differences(z[n:], n, nc)

    def _jacobian(self, f, x: np.ndarray, rows: int) -> np.ndarray:
        """Central differences of f (batch x rows) at x, batch x rows x nc."""
        n = x.shape[0]
        return self._differences(f(self._perturbed(x)[n:]), n, rows)

    def _perturbed(self, x: np.ndarray) -> np.ndarray:
        """x, then x + s_j e_j (each j), then x - s_j e_j, stacked ((2 nc + 1) n rows)."""
        eye = np.eye(x.shape[1]) * self._fd
        return np.concatenate([x] + [x + e for e in eye] + [x - e for e in eye])

    def _differences(self, Y: np.ndarray, n: int, rows: int) -> np.ndarray:
        nc = len(self._fd)
        plus, minus = Y[:nc * n].reshape(nc, n, rows), Y[nc * n:].reshape(nc, n, rows)
        return ((plus - minus) / (2 * self._fd[:, None, None])).transpose(1, 2, 0)


def _stacked_matvec(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """M[b] @ X[b] per row b (M: batch x rows x cols) as explicit sums in a fixed order:
    einsum picks its inner loop by the operands' memory layout, which for a transposed
    stack differs between a batch of one and of many (FMA or not), and a case's estimate
    would then depend on the chunk it runs in."""
    out = M[:, :, 0] * X[:, :1]
    for j in range(1, M.shape[2]):
        out = out + M[:, :, j] * X[:, j:j + 1]
    return out


def _matvec(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Rows of X times M^T as explicit sums in a fixed order, not a BLAS product: each
    row's result is then bit-identical whatever the batch size or chunking."""
    out = X[:, :1] * M[:, 0]
    for j in range(1, M.shape[1]):
        out = out + X[:, j:j + 1] * M[:, j]
    return out
