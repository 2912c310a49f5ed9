"""One run of one model of any mechanism (`harness simulate`): open loop with held inputs,
or under its closed loop (state feedback, or an observer's estimate)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..forms import scheme_for
from ..mechanisms.base import Mechanism
from ..outcome import Outcome, detail_of, label_of
from ..plant import MujocoSetup, simulate_mujoco
from ..runs import Start, simulate_reduced
from ..versions import versions

__all__ = ["RunRecord", "simulate_one", "EstimateRecorder"]


@dataclass
class RunRecord:
    """One sampled run, equal-length arrays in SI units (reported columns)."""

    mechanism: str
    model: str
    step: float
    t: np.ndarray
    z: np.ndarray          # nsample x state_names
    u: np.ndarray          # nsample x inputs
    residual: np.ndarray
    failure: str
    warnings: list = field(default_factory=list)
    #: With output feedback: the observer's estimate at the samples (controlled states).
    estimate: dict | None = None

    def as_json(self, mechanism: Mechanism, params) -> dict:
        out = {"mechanism": self.mechanism, "model": self.model, "step": self.step,
               "params": params.as_dict(), "t": self.t.tolist()}
        for var in mechanism.state_table:
            values = self.z[:, mechanism.column[var.name]].tolist()
            out[var.name] = values
            for alias in var.aliases:
                out[alias] = values
        for j, name in enumerate(mechanism.inputs):
            out[name] = self.u[:, j].tolist()
        out.update({"residual": self.residual.tolist(), "failure": self.failure,
                    "warnings": self.warnings, "exit_code": 0, "versions": versions()})
        if self.estimate is not None:
            out["estimate"] = self.estimate
        return out


class EstimateRecorder:
    """An observer-based law that also keeps its estimate at every control instant."""

    def __init__(self, law):
        self.law = law
        self.sensors = law.sensors
        self.delay = law.delay
        self.control_period = law.control_period
        self.estimates: dict[int, np.ndarray] = {}

    def __call__(self, t, z, measured=None):
        u = self.law(t, z, measured=measured)
        self.estimates[int(round(t / self.law.h))] = self.law.estimate[0].copy()
        return u

    def at(self, t: np.ndarray) -> np.ndarray:
        return np.array([self.estimates[int(round(s / self.law.h))] for s in t])


def simulate_one(mechanism: Mechanism, params, model: str, start: Start, *, law,
                 duration: float, sample: float, step: float, setup: MujocoSetup | None = None
                 ) -> RunRecord:
    """One case of `model` from `start` (one row; MuJoCo takes its reported columns, a
    reduced model its redundant-form state) under `law` (None: inputs at zero)."""
    if model == "mujoco":
        tr = simulate_mujoco(mechanism, params, start.reported, duration=duration,
                             sample_period=sample, setup=setup, law=law)
    else:
        scheme = scheme_for(mechanism, model, params, step)
        tr = simulate_reduced(mechanism, model, params, start.z0, duration=duration,
                              sample_period=sample, step=step, scheme=scheme, law=law)
    failure = str(tr.failure[0])
    warnings = ([detail_of(failure)] if label_of(failure) == Outcome.MUJOCO_WARNING.value
                else [])
    return RunRecord(mechanism=mechanism.name, model=model, step=step, t=tr.t, z=tr.z[0],
                     u=tr.u[0], residual=np.abs(tr.residual[0]), failure=failure,
                     warnings=warnings)
