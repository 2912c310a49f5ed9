r"""Output feedback for the stand: what each sensor sees, and LQG with the paper's LQR.

Sensors (:data:`SENSORS`): the ball position ``r`` (a resistive strip on a real
stand), the wheel angle ``theta`` (an encoder), the chute angle ``alpha``, the
armature current ``i``, and for completeness the rates ``r_dot``,
``theta_dot``, ``alpha_dot``. In the controlled subsystem of the design
(after the Aizerman-Gantmacher change, the critical variable f of the zero root
excluded; states x = (r - r0, r_dot, theta - theta_eq, theta_dot, i - i0)) a
dependent reading is a combination of the independent ones, to first order on
the manifold f = 0: :math:`\alpha - \alpha_{eq} = b^*_{r}(r-r_0) + b^*_\theta(\theta-\theta_{eq})`,
:math:`\dot\alpha = b^* \dot q`, with :math:`b^*` the dependent-velocity
coefficients at the equilibrium.

Observers (both drive the same LQR gain as the full-state law, on the estimate):

* ``kalman``: the steady-state Kalman filter of the first approximation (19),
  ZOH-discretized at the control period (:mod:`reduced_model.estimation`);
* ``ekf``: an extended Kalman filter on the nonlinear redundant model (8)+(14):
  the estimate is propagated over each period by ETDRK4 on the full model, the
  covariance by the finite-difference Jacobian of that one-period map, and the
  readings are the exact nonlinear functions of the state (alpha from the loop
  constraint).

Delay: a reading of period k - d corrects the estimate of that period; the
correction (and, for the EKF, the covariance) is carried to the present through
the stored one-period Jacobians (exact for ``kalman``, first order for ``ekf``).
The Kalman gain is the undelayed one.

Process noise of the design (:data:`PROCESS_VOLTAGE_NOISE`,
:data:`PROCESS_STATE_NOISE`): model error lumped as a drive-voltage
disturbance plus a small white disturbance on every state, scaled by the LQR's
tolerances. Measurement noise: the sensor model's own (noise, quantization).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import ballbeam as bb
from .estimation import (KalmanDesign, SensorModel, SensorModelError, kalman_design,
                         zoh_discretize)
from .integrators import ETDRK4, steps_per
from .linear_design import LinearDesign
from .observability import ObservabilityResult, minimal_subsets, observability, sensor_subsets
from .params import StandParameters
from .stand_control import BRYSON_TOLERANCES, StandEquilibrium

__all__ = ["SENSORS", "POSITION_SENSORS", "OBSERVERS", "output_rows", "true_readings",
           "sensor_table", "check_sensors", "ObserverDesign", "design_observer",
           "ObserverController", "UnobservableError"]

SENSORS = ("r", "theta", "alpha", "i", "r_dot", "theta_dot", "alpha_dot")
POSITION_SENSORS = ("r", "theta", "alpha", "i")
SENSOR_UNITS = {"r": "m", "theta": "rad", "alpha": "rad", "i": "A", "r_dot": "m/s",
                "theta_dot": "rad/s", "alpha_dot": "rad/s"}
OBSERVERS = ("kalman", "ekf")
#: Drive-voltage disturbance of the design: V rms, held over each control period.
PROCESS_VOLTAGE_NOISE = 0.5
#: White disturbance on every state, as a fraction of its Bryson tolerance per sqrt(s).
PROCESS_STATE_NOISE = 0.05
#: Smallest measurement standard deviation of the design, as a fraction of the
#: state's Bryson tolerance (a noise-free, unquantized sensor still needs V > 0).
MEASUREMENT_FLOOR = 1e-4
#: ETDRK4 steps per control period of the EKF's internal model.
EKF_SUBSTEPS = 4


_DETECTABLE_NOTE = ("; the set is detectable (the unseen modes are stable), but an observer "
                    "is designed only from an observable set")


class UnobservableError(ValueError):
    """A sensor set from which the controlled subsystem cannot be estimated."""


def output_rows(b_star: np.ndarray) -> dict[str, np.ndarray]:
    """Each sensor's row in the controlled states (r, r_dot, theta, theta_dot, i)."""
    b_r, b_th = float(b_star[0, 0]), float(b_star[0, 1])
    return {"r": np.array([1.0, 0, 0, 0, 0]), "theta": np.array([0, 0, 1.0, 0, 0]),
            "alpha": np.array([b_r, 0, b_th, 0, 0]), "i": np.array([0, 0, 0, 0, 1.0]),
            "r_dot": np.array([0, 1.0, 0, 0, 0]), "theta_dot": np.array([0, 0, 0, 1.0, 0]),
            "alpha_dot": np.array([0, b_r, 0, b_th, 0])}


def _floor() -> dict[str, float]:
    tol = dict(zip(("r", "r_dot", "theta", "theta_dot", "i"), BRYSON_TOLERANCES))
    tol.update(alpha=tol["theta"], alpha_dot=tol["theta_dot"])
    return {s: MEASUREMENT_FLOOR * tol[s] for s in SENSORS}


def true_readings(params: StandParameters, z6: np.ndarray, sensors) -> np.ndarray:
    """Exact readings (batch x sensors) of full states in the paper's order (batch x 6).

    Every reading is a column of the state except alpha_dot, which the redundant state
    does not hold: it is rebuilt with the exact constraint of `params` (for the
    linearized-constraint model, or a perturbed reduced model, this is the true
    stand's kinematics applied to that model's theta, alpha, theta_dot)."""
    cols = []
    for s in sensors:
        if s == "alpha_dot":
            cols.append(bb.dependent_velocity_coefficient(params, z6[:, 2], z6[:, 5]) * z6[:, 3])
        else:
            cols.append(z6[:, bb.STATE_INDEX[s]])
    return np.column_stack(cols)


def sensor_table(design: LinearDesign, names=POSITION_SENSORS) -> dict:
    """The observability test for every subset of `names` at one design's equilibrium."""
    trans = design.transformed
    rows = output_rows(trans.b_star)
    results = sensor_subsets(trans.P, rows, BRYSON_TOLERANCES, names)
    minimal = minimal_subsets(results)
    ok_det = [set(r.sensors) for r in results if r.detectable]
    minimal_det = [list(r.sensors) for r in results
                   if r.detectable and not any(o < set(r.sensors) for o in ok_det)]
    return {"results": results, "minimal": [list(m) for m in minimal],
            "minimal_detectable": minimal_det, "method": results[0].method}


def check_sensors(design: LinearDesign, sensors) -> ObservabilityResult:
    """The test for one sensor set; UnobservableError naming it when it is not observable."""
    unknown = [s for s in sensors if s not in SENSORS]
    if unknown:
        raise SensorModelError(f"sensors={','.join(sensors)}: unknown {unknown[0]!r}; valid "
                               f"sensors {', '.join(SENSORS)}")
    trans = design.transformed
    rows = output_rows(trans.b_star)
    res = observability(trans.P, np.array([rows[s] for s in sensors]), BRYSON_TOLERANCES,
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

    @property
    def rate(self) -> float:
        return self.kalman.rate


def design_observer(params: StandParameters, design: LinearDesign, sensor_model: SensorModel,
                    control_period: float, kind: str = "kalman") -> ObserverDesign:
    """Kalman design on the first approximation for `sensor_model`'s sensors."""
    if kind not in OBSERVERS:
        raise SensorModelError(f"observer={kind!r}: valid observers {', '.join(OBSERVERS)}")
    obs = check_sensors(design, sensor_model.sensors)
    trans = design.transformed
    rows = output_rows(trans.b_star)
    C = np.array([rows[s] for s in sensor_model.sensors])
    h = float(control_period)
    _, Bd = zoh_discretize(trans.P, trans.Q, h)
    tol = np.asarray(BRYSON_TOLERANCES)
    # A voltage disturbance held over each period (sigma_e^2 Bd Bd^T) and white state
    # noise of intensity (eps tol)^2 per second.
    W = PROCESS_VOLTAGE_NOISE**2 * (Bd @ Bd.T) + np.diag((PROCESS_STATE_NOISE * tol) ** 2 * h)
    floor = np.array([_floor()[s] for s in sensor_model.sensors])
    V = np.diag(sensor_model.variance(floor))
    kal = kalman_design(trans.P, trans.Q, C, h, W, V)
    return ObserverDesign(kind=kind, sensor_model=sensor_model, kalman=kal, observability=obs,
                          control_period=h)


class ObserverController:
    """Batched LQG law: e = clip(e0 - K x_hat, +-e_max) on the observer's estimate.

    Called as ``controller(t, z, measured=None)`` once per control period (the
    same period the design used) on the batch's true states `z` (batch x 6);
    ``measured`` (batch x sensors) gives the plant's own true readings (MuJoCo's
    sensordata, already delayed by MuJoCo), otherwise they are taken from `z` and
    delayed here. The readings are then corrupted by the sensor model. A new
    simulation (t = 0 again) resets the estimate; a repeated call at the same
    instant returns the same voltage without a second update.
    """

    def __init__(self, params: StandParameters, eq: StandEquilibrium, K: np.ndarray,
                 observer: ObserverDesign, case_ids, duration: float, *, ball: str = "paper"):
        self.params = params
        self.eq = eq
        self.K = np.asarray(K, dtype=float).reshape(1, 5)
        self.voltage_limit = float(params.voltage_limit)
        self.design = observer
        self.sensors = observer.sensor_model.sensors
        self.h = observer.control_period
        self.delay = observer.sensor_model.delay_periods(self.h)
        periods = steps_per(duration, self.h, outer_name="duration", inner_name="control_period")
        self.normals = observer.sensor_model.noise_samples(case_ids, periods)
        self.reference = eq.state[:5]
        self.y_eq = true_readings(params, eq.state[None, :], self.sensors)[0]
        self.ball = ball
        self._ekf = None
        if observer.kind == "ekf":
            from .stand import StandModel
            model = StandModel("redundant", params, ball=ball)
            stepper = ETDRK4(model.rhs, model.linear, self.h / EKF_SUBSTEPS)
            kernel = model._period_kernel()       # compiled ETDRK4 period, or None
            if kernel is None:
                def kernel(z, u, nsteps, st):
                    for _ in range(nsteps):
                        z = st.step(z, u)
                    return z
            self._ekf = (kernel, stepper)
        self._k = None

    # ------------------------------------------------------------------ readings
    def _readings(self, k: int, z: np.ndarray, measured) -> np.ndarray | None:
        """Corrupted readings arriving at period k (of period k - d), or None."""
        if measured is None:
            self._truth.append(true_readings(self.params, z, self.sensors))
            true = self._truth.pop(0) if len(self._truth) > self.delay else None
        else:
            true = np.asarray(measured, dtype=float) if k >= self.delay else None
        if true is None:
            return None
        return self.design.sensor_model.corrupt(true.copy(), self.normals[:, k - self.delay])

    # ------------------------------------------------------------------ the law
    def _law(self, x5: np.ndarray) -> np.ndarray:
        dx = x5 - self.reference
        feedback = dx[:, 0] * self.K[0, 0]
        for j in range(1, 5):
            feedback = feedback + dx[:, j] * self.K[0, j]
        return np.clip(self.eq.e - feedback, -self.voltage_limit, self.voltage_limit)

    @property
    def estimate(self) -> np.ndarray:
        """The estimate (batch x 5, absolute) the last voltage was computed from."""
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
        u = self._law(x_now)
        self._predict(x_now, u)
        self._u = u[:, None]
        self._k = k            # only once the period is done: a failed call leaves no trace
        return self._u

    # ------------------------------------------------------------------ filters
    def _h(self, x5: np.ndarray) -> np.ndarray:
        return true_readings(self.params, self._full(x5), self.sensors)

    def _full(self, x5: np.ndarray) -> np.ndarray:
        """Full states on the constraint manifold; rows that cannot be assembled (a
        diverged case's estimate: non-finite, or a wheel angle where the loop cannot
        close) come back NaN instead of stopping the whole batch."""
        from .stand import assemble_states
        x = np.column_stack([np.clip(x5[:, 0], 0.0, self.params.L), x5[:, 1:]])
        ok = np.all(np.isfinite(x), axis=1)
        out = np.full((len(x), 6), np.nan)
        try:
            out[ok] = assemble_states(self.params, x[ok])
        except ValueError:
            for row in np.flatnonzero(ok):
                try:
                    out[row] = assemble_states(self.params, x[row:row + 1])[0]
                except ValueError:
                    pass
        return out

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
            delta = np.einsum("bij,bj->bi", G, y - self._h(x_old))
            I = np.eye(5)
            ImGH = I - G @ H
            self._S[0] = ImGH @ S0 @ ImGH.swapaxes(1, 2) + G @ kal.V @ G.swapaxes(1, 2)
            for j, F in enumerate(self._F):
                self._S[j + 1] = F @ self._S[j] @ F.swapaxes(1, 2) + kal.W
        self._x[0] = x_old + delta
        for j, F in enumerate(self._F):
            delta = _matvec(F, delta) if F.ndim == 2 else np.einsum("bij,bj->bi", F, delta)
            self._x[j + 1] = self._x[j + 1] + delta

    def _predict(self, x_now: np.ndarray, u: np.ndarray) -> None:
        kal = self.design.kalman
        if self._ekf is None:
            du = (u - self.eq.e)[:, None]
            x_next = self.reference + _matvec(kal.Ad, x_now - self.reference) + _matvec(kal.Bd, du)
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

    def _step_and_jacobian(self, x5: np.ndarray, u: np.ndarray):
        """One period of the redundant model from x5 and its central-difference
        Jacobian, all 11 copies of the batch stepped together."""
        n = x5.shape[0]
        X = _perturbed(x5)
        kernel, stepper = self._ekf
        z = kernel(self._full(X), np.ascontiguousarray(np.tile(u, 11)[:, None]),
                   EKF_SUBSTEPS, stepper)[:, :5]
        return z[:n], _differences(z[n:], n, 5)

    def _jacobian(self, f, x5: np.ndarray, rows: int) -> np.ndarray:
        """Central differences of f (batch x rows) at x5, batch x rows x 5."""
        n = x5.shape[0]
        return _differences(f(_perturbed(x5)[n:]), n, rows)


def _matvec(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Rows of X times M^T as explicit sums in a fixed order, not a BLAS product: each
    row's result is then bit-identical whatever the batch size or chunking."""
    out = X[:, :1] * M[:, 0]
    for j in range(1, M.shape[1]):
        out = out + X[:, j:j + 1] * M[:, j]
    return out


#: Central-difference steps of the EKF's Jacobians: 1e-6 of the LQR's tolerances.
_FD_STEPS = 1e-6 * np.asarray(BRYSON_TOLERANCES)


def _perturbed(x5: np.ndarray) -> np.ndarray:
    """x5, then x5 + s_j e_j (j = 0..4), then x5 - s_j e_j, stacked (11 n rows)."""
    eye = np.eye(5) * _FD_STEPS
    return np.concatenate([x5] + [x5 + e for e in eye] + [x5 - e for e in eye])


def _differences(Y: np.ndarray, n: int, rows: int) -> np.ndarray:
    plus, minus = Y[:5 * n].reshape(5, n, rows), Y[5 * n:].reshape(5, n, rows)
    return ((plus - minus) / (2 * _FD_STEPS[:, None, None])).transpose(1, 2, 0)
