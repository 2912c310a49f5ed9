"""MuJoCo as a plant of any mechanism: its model for a setup, the state mapping, and
batched closed-loop (or held-input) runs on ``mujoco.batch.Batch``.

State mapping (by named access, from the declaration's state table,
:mod:`harness.mechanisms.state_map`): each coordinate's joint holds it in ``qpos`` and
its rate in ``qvel``; each actuator state is its actuator's ``act``; each input is its
actuator's ``ctrl``. A mechanism whose MJCF has joints the engine does not (a hinge
closing the loop, a ball's spin) maps a reported state to MuJoCo's itself
(``PlantSpec.mujoco_state``).

A run's health is checked after every control period (or, when the declaration says
so, once per sample period: the checks cost as much as the physics of a small batch):
NaN, a MuJoCo warning (named), the mechanism's failure check, and condition (3)
falling below ``ModelSpec.singular_bound``. A failed case is frozen where MuJoCo
noticed it; the others go on.

A mechanism with limits (``ModelSpec.limits``) is stepped one MuJoCo step at a time and
its limits watched at every step (:class:`LimitMonitor`): when a limit's distance to the
exact model's bound turns negative (MuJoCo's limit row is then active and pushing), the
entry time (interpolated linearly between the two steps), the largest penetration and
the velocity jump (the limit's rate :data:`~harness.comparison.EVENT_WINDOW_STEPS`
steps after the entry less its rate at the step before it, the limit not yet acting)
are recorded as the run's events. An entry within that many steps of the run's end (or
of its case's failure) has no measured jump: it is unresolved, its jump NaN, and it
matches no exact impact (:func:`~harness.comparison.events_agree`).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reduced_model.integrators import steps_per, whole_ratio
from reduced_model.unilateral import AT_REST, ON_LIMIT, start_outside

from . import drives as dr
from .mechanisms.base import NOMINAL_ORDER, Mechanism, ModelError, PlantSetup
from .mechanisms.state_map import addresses, ids_of
from .outcome import Outcome, failure_label
from .comparison import EVENT_WINDOW_STEPS
from .forms import limit_rows
from .runs import HealthCheck, checked_inputs, constraint_measures, event_array
from .trajectories import Trajectories

__all__ = ["MujocoSetup", "mujoco_model", "mujoco_state", "simulate_mujoco", "setup_of",
           "SensorReader", "mujoco_log", "refsafe_raises"]

#: Where this process (and the workers it starts, which inherit the environment) writes
#: MuJoCo's log: a file's path, or "" for none. MuJoCo's own default is MUJOCO_LOG.TXT in
#: the working directory; a study routes it into its run directory instead.
LOG_ENV = "HARNESS_MUJOCO_LOG"


def _apply_log_route() -> None:
    route = os.environ.get(LOG_ENV)
    if route is None:
        return
    import mujoco
    config = mujoco.MjLogConfig.get()
    config.logto_file = bool(route)
    if route:
        config.logfile = route
    config.set()


@contextlib.contextmanager
def mujoco_log(path: str | Path | None):
    """MuJoCo's log (its warnings: an unstable simulation, a bad constraint) into `path`
    while the block runs, in this process and in workers started inside it; None writes
    no file (MuJoCo still prints its warnings on stderr). Restored afterwards."""
    import mujoco
    before_env = os.environ.get(LOG_ENV)
    before = mujoco.MjLogConfig.get()
    os.environ[LOG_ENV] = str(Path(path).resolve()) if path is not None else ""
    try:
        _apply_log_route()
        yield
    finally:
        if before_env is None:
            os.environ.pop(LOG_ENV, None)
        else:
            os.environ[LOG_ENV] = before_env
        before.set()


_apply_log_route()          # a worker process: the route its parent set


@dataclass(frozen=True)
class MujocoSetup:
    """How MuJoCo runs: timestep, integrator, the drives' model (for a mechanism with DC
    drives), every sensor's delay (MuJoCo's history buffer; a multiple of the timestep)
    and noise record (MuJoCo's ``sensor_noise`` attribute; the harness applies noise),
    and whether the loops' solref time constant is tied to the timestep
    (``PlantSpec.solref_steps`` dt, 2 by default; else the file's)."""

    timestep: float
    integrator: str = "rk4"
    drive: str | None = None
    sensor_delay: float = 0.0
    sensor_noise: tuple = ()
    tie_solref: bool = True

    def __post_init__(self):
        object.__setattr__(self, "integrator", self.integrator.lower())
        if not (np.isfinite(self.timestep) and self.timestep > 0):
            raise ModelError(f"dt={self.timestep!r}: the timestep must be > 0 s", argument="dt")
        if self.integrator not in NOMINAL_ORDER:
            raise ModelError(f"integrator={self.integrator!r}: valid integrators "
                             f"{', '.join(NOMINAL_ORDER)}", argument="integrator")
        if self.drive is not None:
            if self.drive not in dr.DRIVE_MODELS:
                raise ModelError(f"motor={self.drive!r}: valid motor models "
                                 f"{', '.join(dr.DRIVE_MODELS)}", argument="drive")
            valid = dr.DRIVE_INTEGRATORS[self.drive]
            if self.integrator not in valid:
                why = (" (RK4 mishandles the dcmotor's inductance)"
                       if self.integrator == "rk4" else
                       " (the drives under discrete are not validated)"
                       if self.integrator == "discrete" else "")
                raise ModelError(f"integrator={self.integrator!r}: with the {self.drive} motor "
                                 f"valid integrators are {', '.join(valid)}" + why,
                                 argument="integrator")
        if self.sensor_delay and not (self.sensor_delay > 0 and whole_ratio(
                self.sensor_delay, self.timestep)):
            raise ModelError(f"delay={self.sensor_delay!r}: must be a positive multiple of the "
                             f"timestep dt={self.timestep!r}", argument="delay")

    @property
    def order(self) -> float:
        return NOMINAL_ORDER[self.integrator]


def setup_of(plant: PlantSetup, timestep: float | None = None,
             integrator: str | None = None, **kw) -> MujocoSetup:
    """The MujocoSetup of a named plant, at `timestep` and `integrator` if given."""
    kw.setdefault("tie_solref", plant.tie_solref)
    return MujocoSetup(timestep=timestep or plant.dt, integrator=integrator or plant.integrator,
                       drive=plant.drive, **kw)


def mujoco_model(mechanism: Mechanism, params, setup):
    """The compiled MuJoCo model of `mechanism` with `params` for `setup` (a MujocoSetup,
    or a PlantSetup at its own steps); installs the armature-current callback when a
    drive needs it."""
    import mujoco
    if isinstance(setup, PlantSetup):
        setup = setup_of(setup)
    plant = mechanism.plant
    if plant.user_dynamics:
        dr.install_callback()
    if plant.mjcf_spec is None:
        if plant.build_model is None:
            raise ModelError(f"{mechanism.name}: no MuJoCo model", argument="mechanism")
        try:
            return plant.build_model(params, setup.timestep, setup.integrator.upper())
        except ModelError:
            raise
        except ValueError as exc:
            raise ModelError("MuJoCo refuses this parameter set: "
                             f"{' '.join(str(exc).split())}") from None
    spec = plant.mjcf_spec(params)
    spec.option.timestep = setup.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{setup.integrator.upper()}")
    if setup.tie_solref:
        for eq in spec.equalities:
            eq.solref = [plant.solref_steps * setup.timestep, 1.0]
        if plant.accurate_spec is not None:
            plant.accurate_spec(spec, setup.timestep)
    if plant.drives:
        dr.apply_drives(spec, plant.drives, params, setup.drive or "current-ode")
        if (setup.drive or "current-ode") == "current-ode":
            dr.install_callback()
    noise = dict(setup.sensor_noise)
    for sensor in spec.sensors:
        sensor.noise = float(noise.get(sensor.name, 0.0))
        if setup.sensor_delay:
            nsample = int(round(setup.sensor_delay / setup.timestep))
            sensor.nsample = nsample
            sensor.delay = nsample * setup.timestep
    try:
        return spec.compile()
    except ValueError as exc:
        raise ModelError(f"MuJoCo refuses this parameter set: {' '.join(str(exc).split())}"
                         ) from None


def refsafe_raises(model) -> list[tuple[str, float, float]]:
    """The equalities whose solref time constant MuJoCo's ``refsafe`` raises at the model's
    timestep h: (name, the authored time constant, max(it, 2 h) used), for each with
    0 < solref[0] < 2 h. None are raised with the flag disabled, or under the discrete
    integrator, which leaves equality rows as authored (MuJoCo's option-flag-refsafe)."""
    import mujoco
    h = float(model.opt.timestep)
    if (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_REFSAFE
            or model.opt.integrator == getattr(mujoco.mjtIntegrator, "mjINT_DISCRETE", -1)):
        return []
    out = []
    for k in range(model.neq):
        tc = float(model.eq_solref[k, 0])
        if 0 < tc < 2 * h:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, k) or f"#{k}"
            out.append((name, tc, 2 * h))
    return out


def mujoco_state(mechanism: Mechanism, params, model, z: np.ndarray):
    """qpos, qvel, act (batch rows) of reported states `z`: the mechanism's own mapping
    when it has one, else the state table's (:class:`StateMap`)."""
    if mechanism.plant.mujoco_state is not None:
        return mechanism.plant.mujoco_state(params, model, z)
    n = z.shape[0]
    qpos = np.tile(model.qpos0, (n, 1))
    qvel = np.zeros((n, model.nv))
    act = np.zeros((n, model.na))
    addresses(mechanism, model).write(z, qpos, qvel, act)
    return qpos, qvel, act


_WARNINGS: list = []


def _warning_names() -> list[str]:
    if not _WARNINGS:
        import mujoco
        _WARNINGS.extend(w.name for w in sorted(mujoco.mjtWarning.__members__.values(), key=int)
                         if w.name != "mjNWARNING")
    return _WARNINGS


class SensorReader:
    """The true readings of an output-feedback law's sensors (its ``sensors`` attribute),
    from MuJoCo.

    A sensor named like a state with a sensor of that name in the MJCF is read from
    ``sensordata`` (delayed by MuJoCo itself when the model was built with a sensor
    delay, :class:`MujocoSetup`); any other (an armature current, say) is that column
    of the reported state, delayed here by the same number of control periods. Noise
    and quantization are the law's (the same sensor model on every model)."""

    def __init__(self, names, sensordata, columns, state_columns, delay_periods):
        self.names = names
        self.sensordata = sensordata
        self.columns = columns
        self.state_columns = state_columns
        self.delay = delay_periods
        self._held = []

    @classmethod
    def of(cls, mechanism: Mechanism, model, sim, law, control_period):
        import mujoco
        names = getattr(law, "sensors", None)
        if not names:
            return None
        columns, state_columns = {}, {}
        for s in names:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, s) >= 0:
                columns[s] = int(model.sensor(s).adr[0])
            elif s in mechanism.column:
                state_columns[s] = mechanism.column[s]
            else:
                raise ModelError(f"sensor {s!r}: neither a sensor of the MJCF nor a state",
                                 argument="sensors")
        delay = int(round(float(model.sensor_delay.max(initial=0.0)) / control_period))
        wanted = getattr(law, "delay", delay)
        if columns and wanted != delay:
            raise ModelError(f"the MuJoCo model delays its sensors by {delay} control periods, "
                             f"the law's sensor model by {wanted}: build the model with "
                             "MujocoSetup(sensor_delay=...) of the same sensor model",
                             argument="delay")
        return cls(tuple(names), sim.bind("sensordata"), columns, state_columns, wanted)

    def read(self, z: np.ndarray) -> np.ndarray:
        out = np.empty((z.shape[0], len(self.names)))
        held = np.array([z[:, self.state_columns[s]] for s in self.names
                         if s in self.state_columns]).T if self.state_columns else None
        if held is not None:
            self._held.append(held)
            held = self._held.pop(0) if len(self._held) > self.delay else np.zeros_like(held)
        k = 0
        for j, s in enumerate(self.names):
            if s in self.state_columns:
                out[:, j] = held[:, k]
                k += 1
            else:
                out[:, j] = self.sensordata[:, self.columns[s]]
        return out


def simulate_mujoco(mechanism: Mechanism, params, start: np.ndarray, *, duration: float,
                    sample_period: float, setup: MujocoSetup, law=None, nthread: int = 0,
                    model=None, progress=None) -> Trajectories:
    """Run reported initial states `start` (batch x state_names, on the constraints) on
    MuJoCo. Under `law` the inputs' ``ctrl`` is set from MuJoCo's own state at the start
    of every control period and held; without one they stay zero and the sample period
    is the period."""
    import mujoco
    from mujoco import batch as mjbatch
    model = model if model is not None else mujoco_model(mechanism, params, setup)
    where = addresses(mechanism, model)
    start = np.atleast_2d(np.asarray(start, dtype=float))
    n = start.shape[0]
    period = law.control_period if law is not None else sample_period
    substeps = steps_per(period, model.opt.timestep,
                         outer_name="control_period" if law else "sample_period", inner_name="dt")
    per_sample = steps_per(sample_period, period, outer_name="sample_period",
                           inner_name="control_period")
    periods = steps_per(duration, period, outer_name="duration", inner_name="control_period")
    sim = mjbatch.Batch(model, n, nthread=nthread)
    qpos, qvel, act = sim.bind("qpos"), sim.bind("qvel"), sim.bind("act")
    nu = len(mechanism.inputs)
    if law is not None and nu:
        inputs = ids_of(model, mujoco.mjtObj.mjOBJ_ACTUATOR, mechanism.plant.actuators,
                        "actuator", mechanism)
        ctrl = sim.bind("ctrl")
    q0, v0, a0 = mujoco_state(mechanism, params, model, start)
    qpos[:], qvel[:] = q0, v0
    if model.na:
        act[:] = a0
    sensors = SensorReader.of(mechanism, model, sim, law, period) if law is not None else None
    step_kwargs = {}
    if sensors is not None:
        # Sensors describe the state the law acts on, not the one a substep before.
        step_kwargs = {"stage": mujoco.mjtStage.mjSTAGE_VEL}
        sim.forward()

    def state():
        return where.read(qpos, qvel, act)

    def control(t, z):
        if law is None:
            return np.zeros((n, nu))
        u = law(t, z) if sensors is None else law(t, z, measured=sensors.read(z))
        return checked_inputs(u, n, nu, mechanism.name)

    nsample = periods // per_sample + 1
    Z = np.empty((n, nsample, start.shape[1]))
    U = np.empty((n, nsample, nu))
    failure = np.full(n, "", dtype=object)
    failed_at = np.full(n, np.nan)
    alive = np.ones(n, dtype=bool)
    z = state()
    Z[:, 0] = z
    health = HealthCheck(mechanism, params)
    every_period = mechanism.plant.check_every == "period"
    monitor = LimitMonitor.of(mechanism, params, z, float(model.opt.timestep))
    if monitor is not None:
        out = monitor.outside != ""
        failure[out], failed_at[out], alive[out] = monitor.outside[out], 0.0, False
    for k in range(periods):
        u = control(k * period, z)
        if k % per_sample == 0:
            U[:, k // per_sample] = u
        if law is not None and nu:
            full = np.array(ctrl)
            full[:, inputs] = u
            ctrl[:] = full
        if alive.any():
            if monitor is None:
                sim.step(alive if not alive.all() else None, substeps, **step_kwargs)
            else:
                for j in range(substeps):
                    sim.step(alive if not alive.all() else None, 1, **step_kwargs)
                    monitor.after_step(state(), (k * substeps + j + 1) * model.opt.timestep,
                                       alive)
        z = state()
        if every_period or (k + 1) % per_sample == 0 or k + 1 == periods:
            _mark_failures(sim, z, alive, failure, failed_at, (k + 1) * period, health)
        if (k + 1) % per_sample == 0:
            Z[:, (k + 1) // per_sample] = z
        if progress is not None and (k + 1) % max(1, periods // 100) == 0:
            progress((k + 1) / periods)
    U[:, -1] = control(duration, z)
    residual, conditioning = constraint_measures(mechanism, params, Z)
    return Trajectories(model="mujoco", t=np.arange(nsample) * sample_period, z=Z, u=U,
                        residual=residual, failure=failure, failed_at=failed_at,
                        conditioning=conditioning, steps=periods * substeps,
                        events=None if monitor is None else monitor.events())


class LimitMonitor:
    """MuJoCo's limit events, watched at every step of a run (module docstring): per
    case, a tuple of (time, limit, side, 'entry', jump, penetration) per entry."""

    def __init__(self, rows, p, z0: np.ndarray, timestep: float):
        self.rows, self.p, self.dt = rows, p, timestep
        self.nc = rows.numeric.system.n + rows.numeric.system.m
        g0 = self._g(z0)
        self.rates = self._rates(z0)
        n = len(z0)
        self._events: list[list] = [[] for _ in range(n)]
        self._pending: list = []        # (case, event index, time to measure the rate at)
        # A row with g0 <= ON_LIMIT starts on its limit, as the exact model counts it
        # (round-off can put g0 at +1e-15 on a limit): no entry is seen on its first
        # step; one moving in (rate inward beyond AT_REST) is entered at t = 0, the
        # exact model's impact at t = 0.
        on = g0 <= ON_LIMIT
        inward = on & (g0 >= -ON_LIMIT) & (self.rates * rows.sign < -AT_REST)
        window = EVENT_WINDOW_STEPS * self.dt
        for b, r in zip(*np.nonzero(inward)):
            self._events[b].append([0.0, rows.names[r], rows.side[r], "entry",
                                    -float(self.rates[b, r]), 0.0, r])
            self._pending.append((b, len(self._events[b]) - 1, window))
        self.g = np.where(on, np.minimum(g0, 0.0), g0)
        # A start beyond a limit (more than round-off): the case fails at t = 0 with the
        # exact model's label, its violation recorded as an 'outside' event.
        self.outside = start_outside(g0, rows)
        for b in np.flatnonzero(self.outside != ""):
            r = int(np.argmin(g0[b]))
            self._events[b].append([0.0, rows.names[r], rows.side[r], "outside", 0.0,
                                    float(-g0[b, r]), r])

    @classmethod
    def of(cls, mechanism: Mechanism, params, z0, timestep: float):
        rows = limit_rows(mechanism, "redundant", params)
        if rows is None:
            return None
        p = np.asarray(mechanism.model.parameter_vector(params), dtype=float)
        return cls(rows, p, z0, timestep)

    def _g(self, z):
        return self.rows.g(z[:, :self.nc], self.p)

    def _rates(self, z):
        q, w = z[:, :self.nc], z[:, self.nc:2 * self.nc]
        return np.einsum("brj,bj->br", self.rows.gradient(q, self.p), w) * self.rows.sign

    def after_step(self, z: np.ndarray, t: float, alive: np.ndarray) -> None:
        g = self._g(z)
        rates = self._rates(z)
        entered = (self.g > 0) & (g <= 0) & alive[:, None]
        window = EVENT_WINDOW_STEPS * self.dt
        for b, r in zip(*np.nonzero(entered)):
            frac = self.g[b, r] / (self.g[b, r] - g[b, r])
            te = t - self.dt + frac * self.dt
            last = [e for e in self._events[b] if e[6] == r]
            if last and te - last[-1][0] <= window:
                continue        # a re-entry within the window is the same event
            # The rate before: at the step before the entry (the limit not yet acting).
            self._events[b].append([te, self.rows.names[r], self.rows.side[r], "entry",
                                    -float(self.rates[b, r]), 0.0, r])
            self._pending.append((b, len(self._events[b]) - 1, te + window))
        self.rates = np.where(alive[:, None], rates, self.rates)
        keep = []
        for b, i, when in self._pending:
            if not alive[b]:
                # The case stopped (failed) before the window closed: unresolved.
                self._events[b][i][4] = float("nan")
            elif t >= when:
                self._events[b][i][4] += float(rates[b, self._events[b][i][6]])
            else:
                keep.append((b, i, when))
        self._pending = keep
        pen = np.where(alive[:, None], -g, 0.0)
        for b in range(len(g)):
            for e in self._events[b]:
                e[5] = max(e[5], float(pen[b, e[6]]))
        self.g = np.where(alive[:, None], g, self.g)

    def events(self) -> np.ndarray:
        """The events per case; an entry whose jump was never measured (the run or the
        case ended within the window after it) has its jump NaN: unresolved."""
        for b, i, _ in self._pending:
            self._events[b][i][4] = float("nan")
        self._pending = []
        return event_array([[tuple(e[:6]) for e in case] for case in self._events])


def _mark_failures(sim, z, alive, failure, failed_at, t, health) -> None:
    """Freeze and label cases that produced NaN, a MuJoCo warning, or failed the
    mechanism's checks."""
    warned = sim.warning[:, :, 1].sum(axis=1) > 0
    finite = np.all(np.isfinite(z), axis=1)
    reason = np.full(len(z), "", dtype=object)
    ok = alive & finite & ~warned
    if ok.any():
        reason[ok] = health(z[ok])
    bad = alive & (~finite | warned | (reason != ""))
    names = _warning_names()
    for idx in np.flatnonzero(bad):
        if not finite[idx]:
            failure[idx] = Outcome.NAN.value
        elif warned[idx]:
            failure[idx] = failure_label(Outcome.MUJOCO_WARNING, "+".join(
                names[w] for w in np.flatnonzero(sim.warning[idx, :, 1])))
        else:
            failure[idx] = reason[idx]
    failed_at[bad] = t
    alive &= ~bad
