"""The sweep every study of a mechanism is built on: its configuration, typed once, with
its rules.

A :class:`SweepConfig` says which mechanism (with its model options chosen), which
parameters, which closed loop (the set point and weights of its design, state or
observer feedback), which cases (a region sampled, or rows of a CSV), which MuJoCo
setup at which timestep levels, which reduced models at which steps, and how the work
is chunked. Validate, power, roa and bench take one; what they derive from it (the
MuJoCo setups per level, the reduced models' scheme, the design) is derived here.

Its rules are checked as it is built, so that no ``dataclasses.replace`` can skip them:
the cheap ones (ranges, whole multiples of steps and periods, sizes) in the
constructor, the ones that build something (the MuJoCo model, the design, the cases
of a CSV, the region) in :meth:`SweepConfig.preflight`, which a front end calls once
before anything is written. Both raise :class:`ConfigError` naming the field at fault.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from reduced_model.errors import ArgumentError
from reduced_model.estimation import SensorModel
from reduced_model.integrators import whole_ratio
from reduced_model.observer import OBSERVERS
from reduced_model.simulation import RK4_FIRST

from .. import sweep
from ..comparison import REFERENCE_MODEL, pair_key
from ..control import check_observable, control_period_of, design_for, law_for
from ..drives import check_stability
from ..forms import REDUCED_ORDER, all_models, numeric_model, runner, scheme_for
from ..mechanisms.base import Mechanism, PlantSetup, RegionAxis
from ..perturb import Perturbation
from ..plant import MujocoSetup, mujoco_model, refsafe_raises
from ..runs import nominal, start_of, start_shift
from ..tolerance import parse_tolerance

__all__ = ["SweepConfig", "ConfigError", "check_delay", "GATES", "START_SHIFT_BOUND", "MIN_SAMPLES", "MAX_SAMPLES",
           "MAX_CHUNK_BYTES", "MAX_STEPS", "MAX_DELAY", "MUJOCO_MODELS"]

#: Below this many samples over the horizon the error estimates, taken pointwise at
#: the samples, can miss the error between them: a probe saw 4 samples over 0.2 s
#: give `differs` where 20 gave `consistent`, with observed orders down to -0.6.
MIN_SAMPLES = 20
#: Samples per case and bytes of one chunk's trajectories that a run may hold.
MAX_SAMPLES = 1_000_000
MAX_CHUNK_BYTES = 4 * 2**30
#: MuJoCo steps per case at its finest level that a run may take.
MAX_STEPS = 5e7
#: Longest measurement delay of output feedback, s.
MAX_DELAY = 0.1
#: The largest move of a dependent coordinate (rad or m) the assembly may make at the
#: reference (a keyframe, qpos0, a declaration's nominal state) before a run refuses it:
#: beyond it the reference does not close the loops, and MuJoCo's own run from there
#: starts with a closing transient of that size. A keyframe written to four digits
#: moves by 1e-4 or less.
START_SHIFT_BOUND = 1e-3
#: A move below this is the assembly's round-off, not the reference's opening.
START_SHIFT_SILENT = 1e-9
#: The MuJoCo runs of a sweep: at the harness's accurate setup, and (a mechanism with a
#: ``file_setup``) at its file's own settings.
MUJOCO_MODELS = ("mujoco", "mujoco_file")
#: The names ``gate`` takes (besides pair keys), and what each gates.
GATES = {"exact": "MuJoCo at the accurate settings against the redundant form (the default)",
         "forms": "the two exact forms against each other (redundant~multipliers)",
         "file": "MuJoCo at a file's own settings against the redundant form, held to the "
                 "tolerance (mujoco_file~redundant)",
         "all": "every pair of the run"}
#: The configuration keys that are not the sweep's settings (what a power or roa
#: study of the same settings shares with a validate run): the models compared, an
#: injected error, the feedback.
NOT_SETTINGS = ("models", "perturb", "feedback", "observer", "sensors", "tolerance", "gate",
                "assemble")
#: The configuration keys a region of attraction does not depend on (the sweep's own).
SWEEP_ONLY = ("cases", "sampler", "seed", "ics", "duration", "levels", "mujoco_timesteps",
              "models", "perturb", "feedback", "observer", "sensors", "region",
              "region_below", "floors", "mujoco_order", "reduced_order", "tolerance", "gate",
              "assemble")


class ConfigError(ArgumentError):
    """A sweep configuration that breaks a rule: ``argument`` is the field at fault;
    ``alternatives`` the other fields the rule involves, which a front end blames instead
    when the user set one of them and not `argument` (a period that is no multiple of the
    default timestep is the period's fault)."""

    default_argument = "config"

    def __init__(self, message: str, *, argument: str, alternatives: tuple[str, ...] = ()):
        super().__init__(message, argument=argument)
        self.alternatives = alternatives


def _multiple(outer: float, outer_name: str, inner: float, inner_name: str, *,
              blame: str | None = None, alternatives: tuple[str, ...] = ()) -> None:
    k = whole_ratio(outer, inner)
    if k is None or k < 1:
        raise ConfigError(f"{outer_name}={outer!r} must be a positive integer multiple of "
                          f"{inner_name}={inner!r}", argument=blame or outer_name,
                          alternatives=alternatives)


def check_delay(delay: float, period: float, duration: float) -> float:
    """A measurement delay of output feedback: a whole number of control periods (returned
    as that multiple of `period`, free of the decimal's round-off), at most MAX_DELAY and
    shorter than the `duration`; ConfigError blaming ``delay`` otherwise."""
    k = whole_ratio(delay, period) if np.isfinite(delay) else None
    if k is None or not 0 <= delay <= MAX_DELAY or delay >= duration:
        raise ConfigError(f"{delay!r}: must be a multiple of the control period {period:g} s "
                          f"in [0, {MAX_DELAY:g}] s, shorter than the duration {duration:g} s",
                          argument="delay")
    return k * period


@dataclass(frozen=True, eq=False)
class SweepConfig:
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
    #: The models run (None: every model the mechanism has, ``all_models``).
    models: tuple | None = None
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
    #: Per compared variable, the bound its discrepancy is held to (None: the defaults
    #: per unit, ``harness.tolerance``); a variable missing from a mapping has none.
    tolerance: Mapping[str, float | None] | None = None
    #: The pairs the exit code (and a JUnit file's failures) counts: names of GATES or
    #: pair keys (None: ``exact``, where the run has that pair).
    gate: tuple[str, ...] | None = None
    #: Run from a start the assembly moved farther than ``START_SHIFT_BOUND`` from the
    #: reference (a keyframe that does not close the loops).
    assemble: bool = False

    def __post_init__(self):
        m = self.mechanism
        if self.plant is not None and self.plant not in m.plant_setups:
            raise ConfigError(f"plant={self.plant!r}: valid setups of {m.name} "
                              f"{', '.join(m.plant_setups)}", argument="plant")
        setup = m.plant_setups[self.plant] if self.plant else m.default_plant
        defaults = {"plant": setup.name, "integrator": setup.integrator, "dt": setup.dt,
                    "reduced_step": setup.reduced_step, "duration": m.defaults.duration,
                    "sample_period": m.defaults.sample_period}
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        object.__setattr__(self, "integrator", self.integrator.lower())
        if self.control_period is None and m.control is not None:
            object.__setattr__(self, "control_period", m.control.control_period)
        if self.models is None:
            object.__setattr__(self, "models", all_models(m))
        object.__setattr__(self, "models", tuple(self.models))
        units = {v: m.variable(v).unit for v in m.defaults.compared}
        tolerance = (parse_tolerance(None, units) if self.tolerance is None
                     else {v: self.tolerance.get(v) for v in units})
        object.__setattr__(self, "tolerance", tolerance)
        if self.gate is not None:
            object.__setattr__(self, "gate", tuple(self.gate))
        self._check()

    # -- the rules -------------------------------------------------------------------
    def _check(self) -> None:
        m = self.mechanism
        if self.feedback not in ("state", "observer"):
            raise ConfigError(f"feedback={self.feedback!r}: valid values state, observer",
                              argument="feedback")
        if self.feedback == "observer":
            if m.control is None:
                raise ConfigError(f"feedback='observer': {m.name} has no designed controller to "
                                  "estimate the state for", argument="feedback")
            if self.sensor_model is None:
                raise ConfigError("feedback='observer' needs a sensor_model", argument="sensors")
        if self.observer not in OBSERVERS:
            raise ConfigError(f"observer={self.observer!r}: valid observers "
                              f"{', '.join(OBSERVERS)}", argument="observer")
        if self.sampler not in sweep.SAMPLERS:
            raise ConfigError(f"sampler={self.sampler!r}: valid samplers "
                              f"{', '.join(sweep.SAMPLERS)}", argument="sampler")
        if self.ics is not None:
            width = len(m.independent_names)
            if np.ndim(self.ics) != 2 or np.shape(self.ics)[1] != width:
                raise ConfigError(f"ics: {np.shape(self.ics)} values; rows of {width} "
                                  f"({', '.join(m.independent_names)}) expected", argument="ics")
        n_cases = len(self.ics) if self.ics is not None else self.cases
        if not (isinstance(n_cases, (int, np.integer)) and 1 <= n_cases <= 1_000_000):
            raise ConfigError(f"{n_cases!r}: must be a whole number in 1..1000000",
                              argument="cases")
        if self.seed < 0:
            raise ConfigError(f"{self.seed}: must be >= 0", argument="seed")
        for name, tol in self.tolerance.items():
            if tol is not None and not (np.isfinite(tol) and tol > 0):
                raise ConfigError(f"{name}={tol!r}: a tolerance is a finite number > 0",
                                  argument="tolerance")
        if not 2 <= self.levels <= 5:
            raise ConfigError(f"{self.levels}: must lie in 2..5", argument="levels")
        if not 0 <= self.chunk_size <= 100_000:
            raise ConfigError(f"{self.chunk_size}: must lie in 0..100000", argument="chunk_size")
        known = all_models(m)
        models = self.models
        if (any(x not in known for x in models) or "mujoco" not in models or len(models) < 2
                or len(set(models)) != len(models)):
            raise ConfigError(f"{','.join(models)!r}: a list of distinct names from "
                              f"{', '.join(known)} with mujoco and one reduced model",
                              argument="models")
        self.gated_pairs                       # noqa: B018  (the gate's names, checked)
        for name in ("duration", "sample_period", "dt", "reduced_step", "control_period"):
            value = getattr(self, name)
            if value is None and name == "control_period":
                continue                       # open loop, or a law of the mechanism's own
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name}={value!r}: must be a finite number > 0",
                                  argument=name)
        # MuJoCo's setup: the integrator with the plant's drive model, and an explicit
        # integrator's stability on the armature poles.
        try:
            MujocoSetup(timestep=self.dt, integrator=self.integrator, drive=self.plant_setup.drive)
        except ArgumentError as exc:
            raise ConfigError(str(exc), argument=exc.argument) from None
        if self.plant_setup.drive == "current-ode":
            check_stability(m.plant.drives, self.params, self.integrator, self.dt)
        if self.sample_period > self.duration:
            raise ConfigError(f"{self.sample_period!r}: the comparison sample period must not "
                              f"exceed duration={self.duration!r}", argument="sample_period",
                              alternatives=("duration",))
        period, pname = self._hold
        _multiple(self.duration, "duration", period, pname)
        _multiple(self.sample_period, "sample_period", period, pname)
        _multiple(period, pname, self.dt, "dt (MuJoCo's coarse timestep)", blame="dt",
                  alternatives=(pname,))
        finest = self.dt / 2 ** (self.levels - 1)
        _multiple(period, pname, finest, f"dt (its finest level, dt/2^{self.levels - 1})",
                  blame="dt", alternatives=("levels",))
        # The reduced models run at reduced_step and half of it: an integer number of
        # reduced steps per period makes both whole.
        _multiple(period, pname, self.reduced_step, "the reduced models' step, reduced_step",
                  blame="reduced_step", alternatives=(pname,))
        if self.duration / finest > MAX_STEPS:
            raise ConfigError(f"{self.duration!r} s at MuJoCo's finest step {finest!r} s is "
                              f"{self.duration / finest:.3g} steps per case; at most "
                              f"{MAX_STEPS:.0e}", argument="duration")
        if self.sensor_model is not None:
            check_delay(self.sensor_model.delay, period, self.duration)
        samples = self.samples + 1
        if samples > MAX_SAMPLES:
            raise ConfigError(f"{self.duration!r} s at sample_period {self.sample_period!r} s "
                              f"is {samples:.3g} samples per case; at most {MAX_SAMPLES:.0e} "
                              "(raise the sample period or shorten the duration)",
                              argument="duration")
        # Each chunk holds every model's trajectories at every level (the states,
        # inputs, residual and conditioning, 8 bytes each); output feedback adds one
        # full-state run per model.
        cols = len(m.state_names) + len(m.inputs) + 2
        extra = len(models) if self.feedback == "observer" else 0
        chunk = min(self.chunk_size or n_cases, n_cases)
        nbytes = chunk * samples * 8 * cols * (self.levels + 2 * (len(models) - 1) + extra)
        if nbytes > MAX_CHUNK_BYTES:
            raise ConfigError(f"{self.duration!r} s: a chunk of {chunk} cases would hold "
                              f"{nbytes / 2**30:.1f} GiB of trajectories (at most 4 GiB); "
                              "shorten the duration or lower the chunk size",
                              argument="duration")

    @property
    def _hold(self) -> tuple[float, str]:
        """(the hold period of the runs, the field it comes from)."""
        m = self.mechanism
        period = control_period_of(m, self.params, self.control_period)
        if period is None:
            return float(self.sample_period), "sample_period"
        return period, "control_period" if m.control is not None else "the control period"

    def preflight(self) -> "SweepConfig":
        """The rules that build something, before anything is written: the MuJoCo model
        compiles (and a drive's callback is built, once), the design exists, the sensors
        observe it, every case of a CSV assembles and starts healthy, the region lays out.
        Returns the configuration."""
        m = self.mechanism
        mujoco_model(m, self.params, MujocoSetup(self.dt, self.integrator,
                                                 self.plant_setup.drive))
        design = self.design
        if self.sensor_model is not None:
            check_observable(m, design, self.sensor_model.sensors)
        if self.ics is not None:
            for k, row in enumerate(self.ics):   # name the first case that cannot start
                try:
                    why = start_of(m, self.params, row[None, :]).failure[0]
                except ArgumentError as exc:
                    raise ConfigError(f"case {k}: {exc}", argument="ics") from None
                if why:
                    raise ConfigError(f"case {k}: its initial state already fails ({why})",
                                      argument="ics")
            return self
        try:
            shift, _, _ = self.reference_shift
        except (ArgumentError, ValueError, np.linalg.LinAlgError) as exc:
            raise ConfigError(f"the reference cannot be assembled: {exc}", argument="params",
                              alternatives=("key",)) from None
        if shift > START_SHIFT_BOUND and not self.assemble:
            raise ConfigError(f"{self._reference_text()}; that is more than the bound "
                              f"{START_SHIFT_BOUND:g} rad or m: correct the reference, or run "
                              "from the assembled start (--assemble)",
                              argument="key" if m.hints.reference not in ("", "qpos0")
                              else "mjcf" if m.hints.source else "params")
        # The region's cases, sampled as the run will: each must close its loops (a case
        # whose start already fails its check is a case of the run, flagged, not refused).
        try:
            start_of(m, self.params, self.initial_values()[1])
        except ArgumentError as exc:
            raise ConfigError(f"the region holds a start that cannot be assembled: {exc}",
                              argument="params", alternatives=("region",)) from None
        except (ValueError, KeyError) as exc:          # a region that cannot be laid out
            raise ConfigError(str(exc), argument="params") from None
        return self

    @cached_property
    def reference_shift(self) -> tuple[float, str, float]:
        """The reference's own opening: (the largest move of a dependent coordinate the
        assembly makes there, that coordinate, max |F(q)| at the reference)."""
        m = self.mechanism
        q, qd, xa = self.nominal
        base = np.concatenate([q, qd, xa])[[m.column[n] for n in m.independent_names]]
        shift, coordinate = start_shift(m, q, start_of(m, self.params, base[None]).reported)
        opening = 0.0
        if m.system().m:
            nm = numeric_model(m)
            F = nm.constraints(q[None], m.model.parameter_vector(self.params))
            opening = float(np.max(np.abs(F)))
        return float(shift[0]), str(coordinate[0]), opening

    def _reference_text(self) -> str:
        m = self.mechanism
        shift, coordinate, opening = self.reference_shift
        ref = m.hints.reference or "the nominal state"
        return (f"the reference {ref!r} leaves the loops open by {opening:.3g} (max |F(q)|, "
                f"the constraints' units), and the assembly moves {coordinate} by "
                f"{shift:.3g} {m.variable(coordinate).unit} to close them; MuJoCo's own run "
                f"{'of the file ' if m.hints.source else ''}from {ref!r} starts with a "
                "closing transient of that size")

    # -- what the configuration derives ------------------------------------------------
    def initial_values(self) -> tuple[np.ndarray, np.ndarray]:
        """The cases: their deviations (cases x region axes: sampled from the region, or a
        CSV's rows less the nominal state) and their absolute initial values (cases x
        ``independent_names``)."""
        m = self.mechanism
        q, qd, xa = self.nominal
        base = np.concatenate([q, qd, xa])[[m.column[n] for n in m.independent_names]]
        axes = self.region
        columns = [m.independent_names.index(m.variable(a.name).name) for a in axes]
        if self.ics is not None:
            x = np.asarray(self.ics, dtype=float)
            return x[:, columns] - base[columns], x
        region = sweep.Region(tuple(a.half_width for a in axes),
                              below=tuple(a.low for a in axes)
                              if any(a.below is not None for a in axes) else None)
        deviations = sweep.sample(region, self.cases, self.sampler, self.seed)
        x = np.tile(base, (len(deviations), 1))
        for k, col in enumerate(columns):
            x[:, col] = base[col] + deviations[:, k]
        return deviations, x

    @property
    def mujoco_timesteps(self) -> list[float]:
        return [self.dt / 2**k for k in range(self.levels)]

    @property
    def reduced_models(self) -> list[str]:
        return [x for x in self.models if x not in MUJOCO_MODELS]

    @property
    def gated_pairs(self) -> list[str]:
        """The pair keys `gate` names (ConfigError when it names a pair the run lacks)."""
        keys = self.pair_keys
        named = {"exact": [pair_key(REFERENCE_MODEL, "redundant")],
                 "forms": [pair_key("redundant", "multipliers")],
                 "file": [pair_key("mujoco_file", "redundant")], "all": keys}
        if self.gate is None:
            return [k for k in named["exact"] if k in keys]
        out = []
        if not self.gate:
            raise ConfigError("no pair named; valid: " + ", ".join([*GATES, *keys]),
                              argument="gate")
        for name in self.gate:
            if name not in named and "~" not in name:
                raise ConfigError(f"{name!r}: neither a gate ({', '.join(GATES)}) nor a pair "
                                  f"of this run ({', '.join(keys)})", argument="gate")
            wanted = named.get(name, [name])
            missing = [k for k in wanted if k not in keys]
            if missing:
                raise ConfigError(f"{name!r}: this run has no pair {', '.join(missing)}; "
                                  f"valid: {', '.join([*GATES, *keys])}", argument="gate")
            out += [k for k in wanted if k not in out]
        return out

    @property
    def pair_keys(self) -> list[str]:
        keys = ([pair_key(REFERENCE_MODEL, x) for x in self.reduced_models]
                if REFERENCE_MODEL in self.models else [])
        if "mujoco_file" in self.models and "redundant" in self.models:
            keys.append(pair_key("mujoco_file", "redundant"))
        if "redundant" in self.models and "multipliers" in self.models:
            keys.append(pair_key("redundant", "multipliers"))
        return keys

    @property
    def plant_setup(self) -> PlantSetup:
        return self.mechanism.plant_setups[self.plant]

    @property
    def plant_description(self) -> str:
        """What MuJoCo's runs are, in words: the setup's description, or, when the run
        overrides its integrator or timestep, those as run and the setup's other
        settings (the one description every report line takes)."""
        s = self.plant_setup
        if self.integrator == s.integrator and self.dt == s.dt:
            return s.description
        return (f"{self.integrator.upper()} at dt = {self.dt:g} s (and its halvings), given "
                f"in place of the setup `{s.name}`'s {s.integrator.upper()} at {s.dt:g} s"
                + (f"; {s.settings}" if s.settings else ""))

    @cached_property
    def refsafe_lines(self) -> dict[str, list[str]]:
        """MuJoCo's refsafe at work, one line per equality whose solref time constant it
        raises: at the accurate setup's coarsest level (``accurate``) and at the file's
        own timestep (``file``)."""
        m = self.mechanism
        out = {"accurate": [], "file": []}
        if not m.has_mujoco or "mujoco" not in self.models:
            return out
        runs = [("accurate", "the accurate setup", self.mujoco_setups[0])]
        if self.file_setups:
            runs.append(("file", "the file's settings", self.file_setups[0]))
        for key, label, setup in runs:
            for name, given, used in refsafe_raises(mujoco_model(m, self.params, setup)):
                out[key].append(f"MuJoCo's refsafe runs equality {name!r}'s solref time "
                                f"constant {given:g} s as {used:g} s (2 timesteps) at {label} "
                                f"(dt = {setup.timestep:g} s); each finer level halves that "
                                "floor")
        return out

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
        """The ``mujoco_file`` model's setups (a mechanism with a file setup): its file's
        timestep and the levels halving it, at the file's own solref and solver."""
        fp = self.mechanism.plant.file_setup
        if fp is None or "mujoco_file" not in self.models:
            return []
        return [MujocoSetup(timestep=fp.dt / 2**k, integrator=fp.integrator, drive=fp.drive,
                            tie_solref=False) for k in range(fp.levels)]

    @property
    def mujoco_order(self) -> float:
        # The integrator's nominal order, capped by what the model's actuators allow
        # (PlantSpec.order_cap: an imported filterexact or actearly activation; an
        # actrange caps it per case from its first switch, outcomes.first_order_from).
        return self.mechanism.plant.order_of(self.mujoco_setups[0].integrator)

    @property
    def reduced_params(self):
        """The reduced models' parameters: the true ones with the injected error, if any."""
        return self.perturb.apply(self.params)

    @cached_property
    def design(self):
        """The controller's design (None for an open-loop mechanism or one with a law of
        its own)."""
        return design_for(self.mechanism, self.params, self)

    @property
    def law(self):
        """The state-feedback law every model runs under (None: open loop)."""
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
        return nominal(self.mechanism, self.params, self.point)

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
        return scheme_for(self.mechanism, model, self.reduced_params, self.reduced_step,
                          true_params=self.params)

    def reduced_first_steps(self, model: str) -> tuple[float, float] | None:
        """The first, cheaper pair of steps of reduced model `model`, ``(4h/3, h)`` with h
        the reduced step: a case whose own error estimate from it serves the allowance
        (:func:`harness.pipeline.steps.reduced_runs`) keeps it, any other is refined to
        ``(h, h/2)``. None when the sweep has no MuJoCo model to serve, or 4h/3 is not a
        whole part of the hold period, or the model's scheme is not classical RK4 at
        both (ETDRK4's error estimates are poor) with its stiffness at 4h/3 within
        :data:`~reduced_model.simulation.RK4_FIRST`."""
        if "mujoco" not in self.models or self.feedback != "state":
            return None     # (an observer's law follows the cases of its chunk, all of them)
        coarse = 4.0 * self.reduced_step / 3.0
        k = whole_ratio(self.period, coarse)
        if k is None or k < 1:
            return None
        if self.reduced_scheme(model) != "rk4":
            return None
        stiff = max(runner(self.mechanism, model, p).stiffness(coarse)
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
            out.append(f"only {self.samples} samples over the horizon (duration "
                       f"{self.duration:g} s / sample period {self.sample_period:g} s): the error "
                       f"estimates are taken at the samples and can miss the error between "
                       f"them; at least {MIN_SAMPLES} are advised")
        out += self.refsafe_lines["accurate"] + self.refsafe_lines["file"]
        if self.ics is None:
            try:
                moved = self.reference_shift[0] > START_SHIFT_SILENT
            except (ArgumentError, ValueError, np.linalg.LinAlgError):   # preflight names it
                moved = False
            if moved:
                out.append(f"the start was assembled: {self._reference_text()}")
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
            "reduced_order": REDUCED_ORDER, "models": list(self.models),
            "tolerance": dict(self.tolerance), "gate": self.gated_pairs,
            "assemble": self.assemble})
        out.update(m.option_values)
        out.update({"integrator": self.integrator, "plant": self.plant,
                    "motor": self.plant_setup.drive, "perturb": self.perturb.as_dict(),
                    "feedback": self.feedback,
                    "region": {a.name: a.half_width for a in self.region},
                    "floors": dict(m.defaults.compared)})
        if self.file_setups:
            fp = m.plant.file_setup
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

    def design_settings(self) -> dict:
        """What a study of the closed loop alone (a region of attraction) depends on: the
        design, the plant, the steps, the parameters (not the sweep's cases or horizon)."""
        d = self.as_dict()
        return {"design": {k: v for k, v in d.items() if k not in SWEEP_ONLY},
                "parameters": self.params.as_dict()}
