"""The sweep every study of a mechanism is built on: its configuration, typed once.

A :class:`SweepConfig` says which mechanism (with its model options chosen), which
parameters, which closed loop (the set point and weights of its design, state or
observer feedback), which cases (a region sampled, or rows of a CSV), which MuJoCo
setup at which timestep levels, which reduced models at which steps, and how the work
is chunked. Validate, power, roa and bench take one; what they derive from it
(the MuJoCo setups per level, the reduced models' scheme, the design) is derived here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from reduced_model.estimation import SensorModel
from reduced_model.simulation import RK4_FIRST

from .. import runs
from ..mechanisms.base import Mechanism, PlantSetup, RegionAxis
from ..perturb import Perturbation
from ..plant import MujocoSetup
from ..sweep import LevelsAndPairs

__all__ = ["SweepConfig", "MIN_SAMPLES"]

#: Below this many samples over the horizon the error estimates, taken pointwise at
#: the samples, can miss the error between them: a probe saw 4 samples over 0.2 s
#: give `differs` where 20 gave `consistent`, with observed orders down to -0.6.
MIN_SAMPLES = 20
#: The configuration keys that are not the sweep's settings (what a power or roa
#: study of the same settings shares with a validate run): the models compared, an
#: injected error, the feedback.
NOT_SETTINGS = ("models", "perturb", "feedback", "observer", "sensors")


@dataclass(frozen=True, eq=False)
class SweepConfig(LevelsAndPairs):
    mechanism: Mechanism
    params: Any
    params_label: str
    setpoint: Mapping[str, Any] = field(default_factory=dict)
    q: tuple | None = None
    r: tuple | None = None
    cases: int = 32
    sampler: str = "sobol"
    seed: int = 0
    ics: np.ndarray | None = None          # absolute, rows x mechanism.independent_names
    ics_label: str | None = None
    duration: float | None = None
    dt: float | None = None
    levels: int = 2
    control_period: float | None = None
    sample_period: float | None = None
    reduced_step: float | None = None
    models: tuple = ()
    plant: str | None = None
    integrator: str | None = None
    nthread: int = 0
    #: Cases per task on an executor; results do not depend on it.
    chunk_size: int = 128
    keep_all: bool = False
    perturb: Perturbation = Perturbation()
    #: "state": the law reads the full state; "observer": an observer's estimate from the
    #: sensors of `sensor_model` (reduced_model.observer).
    feedback: str = "state"
    sensor_model: SensorModel | None = None
    observer: str = "kalman"

    def __post_init__(self):
        m = self.mechanism
        setup = m.plant_setups[self.plant] if self.plant else m.default_plant
        defaults = {"plant": setup.name, "integrator": setup.integrator, "dt": setup.dt,
                    "reduced_step": setup.reduced_step, "duration": m.duration,
                    "sample_period": m.sample_period}
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        object.__setattr__(self, "integrator", self.integrator.lower())
        if self.control_period is None and m.control is not None:
            object.__setattr__(self, "control_period", m.control.control_period)
        if not self.models:
            object.__setattr__(self, "models", runs.all_models(m))
        if self.feedback not in ("state", "observer"):
            raise ValueError(f"feedback={self.feedback!r}: valid values state, observer")
        if self.feedback == "observer" and self.sensor_model is None:
            raise ValueError("feedback='observer' needs a sensor_model")

    # -- what the configuration derives ------------------------------------------------
    @property
    def plant_setup(self) -> PlantSetup:
        return self.mechanism.plant_setups[self.plant]

    @property
    def mujoco_setups(self) -> list[MujocoSetup]:
        sensors = {}
        if self.feedback == "observer":
            sensors = {"sensor_delay": self.sensor_model.delay,
                       "sensor_noise": tuple(self.sensor_model.noise.items())}
        return [MujocoSetup(timestep=dt, integrator=self.integrator,
                            drive=self.plant_setup.drive, **sensors)
                for dt in self.mujoco_timesteps]

    @property
    def file_setups(self) -> list[MujocoSetup]:
        """The ``mujoco_file`` model's setups (a mechanism with a file plant): its file's
        timestep and the levels halving it, at the file's own solref and solver."""
        fp = self.mechanism.file_plant
        if fp is None or "mujoco_file" not in self.models:
            return []
        return [MujocoSetup(timestep=fp.dt / 2**k, integrator=fp.integrator, drive=fp.drive,
                            tie_solref=False) for k in range(fp.levels)]

    @property
    def mujoco_order(self) -> float:
        return self.mujoco_setups[0].order

    @property
    def reduced_params(self):
        """The reduced models' parameters: the true ones with the injected error, if any."""
        return self.perturb.apply(self.params)

    @cached_property
    def design(self):
        """The controller's design (None for an open-loop mechanism or one with a law of
        its own)."""
        from ..control import design_for
        return design_for(self.mechanism, self.params, self)

    @property
    def law(self):
        """The state-feedback law every model runs under (None: open loop)."""
        from ..control import law_for
        return law_for(self.mechanism, self.params, self.design)

    @property
    def period(self) -> float:
        """The hold period of the runs: the law's, or the sample period open loop."""
        law = self.law
        return float(law.control_period) if law is not None else float(self.sample_period)

    @cached_property
    def point(self) -> dict[str, float] | None:
        """The equilibrium's values by name (None open loop)."""
        return None if self.design is None else dict(self.design.point)

    @cached_property
    def nominal(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qdot, x) the region is about."""
        return runs.nominal(self.mechanism, self.params, self.point)

    @cached_property
    def region(self) -> tuple[RegionAxis, ...]:
        """The sweep region's axes (the mechanism's default about the nominal state)."""
        m = self.mechanism
        if self.point is not None:
            return m.region_axes(self.params, self.point)
        q, qd, x = self.nominal
        values = dict(zip(m.state_names, np.concatenate([q, qd, x])))
        return m.region_axes(self.params, values)

    def reduced_scheme(self, model: str) -> str:
        return runs.scheme_for(self.mechanism, model, self.reduced_params, self.reduced_step,
                               true_params=self.params)

    def reduced_first_steps(self, model: str) -> tuple[float, float] | None:
        """The first, cheaper pair of steps of reduced model `model`, ``(4h/3, h)`` with h
        the reduced step: a case whose own error estimate from it serves the allowance
        (:func:`harness.studies.validate.reduced_runs`) keeps it, any other is refined to
        ``(h, h/2)``. None when the sweep has no MuJoCo model to serve, or 4h/3 is not a
        whole part of the hold period, or the model's scheme is not classical RK4 at
        both (ETDRK4's error estimates are poor) with its stiffness at 4h/3 within
        :data:`~reduced_model.simulation.RK4_FIRST`."""
        if "mujoco" not in self.models or self.feedback != "state":
            return None     # (an observer's law follows the cases of its chunk, all of them)
        coarse = 4.0 * self.reduced_step / 3.0
        k = self.period / coarse
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            return None
        if self.reduced_scheme(model) != "rk4":
            return None
        stiff = max(runs.runner(self.mechanism, model, p).stiffness(coarse)
                    for p in (self.params, self.reduced_params))
        if stiff > RK4_FIRST:
            return None
        return (coarse, self.reduced_step)

    def first_steps_list(self, model: str) -> list[float] | None:
        """:meth:`reduced_first_steps` as the run files write it (a list, or None)."""
        first = self.reduced_first_steps(model)
        return None if first is None else list(first)

    @property
    def samples(self) -> int:
        """Samples over the horizon, after t = 0."""
        return int(round(self.duration / self.sample_period))

    def warnings(self) -> list[str]:
        """What makes this configuration's verdicts less trustworthy than they look."""
        out = []
        if self.samples < MIN_SAMPLES:
            out.append(f"only {self.samples} samples over the horizon (--duration "
                       f"{self.duration:g} / --sample {self.sample_period:g}): the error "
                       f"estimates are taken at the samples and can miss the error between "
                       f"them; at least {MIN_SAMPLES} are advised")
        return out

    def as_dict(self) -> dict:
        """The configuration as reported (independent of executor and chunking)."""
        m = self.mechanism
        d = self.design
        out = {"mechanism": m.name, "params": self.params_label}
        if d is not None:
            out.update({k: (list(v) if isinstance(v, tuple) else v)
                        for k, v in d.setpoint.items()})
            out["q"] = None if self.q is None else list(self.q)
            out["r"] = (None if self.r is None else
                        (self.r[0] if len(self.r) == 1 else list(self.r)))
        out.update({
            "cases": int(self.cases), "sampler": self.sampler if self.ics is None else "csv",
            "seed": self.seed, "ics": self.ics_label, "duration": self.duration,
            "dt": self.dt, "levels": self.levels, "mujoco_timesteps": self.mujoco_timesteps,
            "mujoco_integrator": self.integrator.upper(), "mujoco_order": self.mujoco_order,
            "control_period": self.period if m.closed_loop else None,
            "sample_period": self.sample_period,
            "reduced_steps": [self.reduced_step, self.reduced_step / 2],
            "reduced_first_steps": {name: self.first_steps_list(name)
                                    for name in self.reduced_models},
            "reduced_order": runs.REDUCED_ORDER, "models": list(self.models)})
        out.update(m.option_values)
        out.update({"integrator": self.integrator, "plant": self.plant,
                    "motor": self.plant_setup.drive, "perturb": self.perturb.as_dict(),
                    "feedback": self.feedback,
                    "region": {a.name: a.half_width for a in self.region},
                    "floors": dict(m.compared)})
        if self.file_setups:
            fp = m.file_plant
            out["file_plant"] = {"timesteps": [s.timestep for s in self.file_setups],
                                 "integrator": fp.integrator.upper(),
                                 "description": fp.description}
        if any(a.below is not None for a in self.region):
            out["region_below"] = {a.name: a.low for a in self.region}
        if self.feedback == "observer":
            out.update({"observer": self.observer, "sensors": self.sensor_model.as_dict()})
        return out

    def settings(self) -> dict:
        """What makes two sweeps' studies interchangeable: the sweep and the parameters."""
        d = self.as_dict()
        return {"sweep": {k: v for k, v in d.items() if k not in NOT_SETTINGS},
                "parameters": self.params.as_dict()}
