"""`harness simulate`: one run of one model, open loop (held voltage) or under the LQR law."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reduced_model import stand
from reduced_model.params import StandParameters
from reduced_model.stand_control import HeldVoltage, LQRController

from ...options import CLIError
from .options import run_design

#: Integration steps of the reduced models per control period (classical RK4 at
#: this step, see StandModel.integrator_for). With the default 1 ms period this is
#: h = 31.25 us, the finer of the two steps `harness validate` uses with the
#: default plant.
REDUCED_SUBSTEPS = 32

OUTPUT_KEYS = ("t", "r", "theta", "alpha", "rdot", "thetadot", "i", "e", "residual")


@dataclass
class RunRecord:
    """One sampled run, equal-length arrays in SI units."""

    model: str
    t: np.ndarray
    z: np.ndarray          # nsample x 6, paper order
    e: np.ndarray
    residual: np.ndarray
    failure: str
    warnings: list

    #: With output feedback: the observer's estimate at the samples, nsample x 5
    #: (r, r_dot, theta, theta_dot, i).
    estimate: np.ndarray | None = None

    def as_json(self, params: StandParameters) -> dict:
        z = self.z
        extra = {}
        if self.estimate is not None:
            extra["estimate"] = {name: self.estimate[:, k].tolist() for k, name in
                                 enumerate(("r", "rdot", "theta", "thetadot", "i"))}
        return {
            "model": self.model,
            "params": params.as_dict(),
            "t": self.t.tolist(), "r": z[:, 0].tolist(), "theta": z[:, 2].tolist(),
            "alpha": z[:, 5].tolist(), "rdot": z[:, 1].tolist(), "thetadot": z[:, 3].tolist(),
            "i": z[:, 4].tolist(), "e": self.e.tolist(), "residual": self.residual.tolist(),
            "failure": self.failure, "warnings": self.warnings, **extra,
        }


def make_controller(params: StandParameters, voltage: float | None, choice, *, ball="paper",
                    sensor_model=None, observer: str = "kalman", control_period: float = 1e-3,
                    duration: float = 1.0):
    """The law of one run: a held voltage, the LQR on the full state, or (with
    `sensor_model`) the LQR on an observer's estimate (an :class:`EstimateRecorder`)."""
    if voltage is not None:
        if sensor_model is not None:
            raise CLIError("--voltage", f"{voltage!r}: a held voltage is open loop; drop "
                                        "--voltage for --feedback observer")
        if abs(voltage) > params.voltage_limit:
            raise CLIError("--voltage", f"{voltage!r}: must lie within the voltage limit "
                                        f"+-{params.voltage_limit} V")
        return HeldVoltage(voltage), None
    eq, des = run_design(params, choice, ball=ball)
    if sensor_model is None:
        return LQRController(eq, des.K, params.voltage_limit), eq
    from reduced_model.stand_observer import ObserverController, UnobservableError, design_observer
    try:
        od = design_observer(params, des, sensor_model, control_period, observer)
    except UnobservableError as exc:
        raise CLIError("--sensors", str(exc)) from None
    return EstimateRecorder(ObserverController(params, eq, des.K, od, [0], duration,
                                               ball=ball)), eq


class EstimateRecorder:
    """An observer-based law that also keeps its estimate at every control instant."""

    def __init__(self, law):
        self.law = law
        self.sensors = law.sensors
        self.estimates: dict[int, np.ndarray] = {}

    def __call__(self, t, z, measured=None):
        u = self.law(t, z, measured=measured)
        self.estimates[int(round(t / self.law.h))] = self.law.estimate[0].copy()
        return u

    def at(self, t: np.ndarray) -> np.ndarray:
        return np.array([self.estimates[int(round(s / self.law.h))] for s in t])


def run_reduced(kind: str, params: StandParameters, x5: np.ndarray, controller, *,
                duration: float, sample: float, control_period: float,
                ball: str = "paper") -> RunRecord:
    model = stand.StandModel(kind, params, ball=ball)
    try:
        z0 = model.assemble(x5[None, :])
    except stand.StateError as exc:
        raise CLIError("--ic", str(exc)) from None
    try:
        tr = model.simulate(z0, controller, duration=duration, control_period=control_period,
                            substeps=REDUCED_SUBSTEPS, sample_period=sample)
    except ValueError as exc:
        raise CLIError("--duration/--sample/--control-period", str(exc)) from None
    return RunRecord(model=kind, t=tr.t, z=tr.z[0], e=tr.e[0], residual=np.abs(tr.residual[0]),
                     failure=str(tr.failure[0]), warnings=[])


def format_table(rec: RunRecord, every: int = 1) -> str:
    header = f"{'t [s]':>8} {'r [m]':>10} {'theta':>10} {'alpha':>10} {'rdot':>10} " \
             f"{'thetadot':>10} {'i [A]':>10} {'e [V]':>9} {'|F| [m2]':>10}"
    lines = [f"model: {rec.model}" + (f"   failure: {rec.failure}" if rec.failure else ""), header]
    for k in range(0, len(rec.t), every):
        z = rec.z[k]
        lines.append(f"{rec.t[k]:8.3f} {z[0]:10.5f} {z[2]:10.5f} {z[5]:10.6f} {z[1]:10.5f} "
                     f"{z[3]:10.4f} {z[4]:10.5f} {rec.e[k]:9.4f} {rec.residual[k]:10.2e}")
    return "\n".join(lines)
