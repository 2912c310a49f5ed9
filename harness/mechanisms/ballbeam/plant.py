"""The MuJoCo plant: state mapping, assembly of initial states, batched closed-loop runs.

State mapping (by named access; documented once here)::

    reduced state (paper x1..x6)        MuJoCo
    ----------------------------        -------------------------------------
    0  r          [m]                   qpos[joint "r"]
    1  r_dot      [m/s]                 qvel[joint "r"]
    2  theta      [rad]                 qpos[joint "theta"]
    3  theta_dot  [rad/s]               qvel[joint "theta"]
    4  i          [A]                   act[actuator "motor"]
    5  alpha      [rad]                 qpos[joint "alpha"]
    (not in the reduced state)          qpos/qvel[joint "lever"]: lever angle relative to the
                                        crank, closing the loop; qpos/qvel[joint "spin"]
                                        (rolling ball): -r/R, -r_dot/R
    drive voltage e [V]                 ctrl[actuator "motor"]
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from reduced_model import ballbeam as bb
from reduced_model.integrators import steps_per
from reduced_model.params import StandParameters
from reduced_model.stand import StandTrajectories, assemble_states

from .mujoco_model import SimOptions, build_model

__all__ = ["StateMap", "mujoco_initial_state", "simulate_mujoco", "run_mujoco_single"]

_WARNING_NAMES = [w.name for w in sorted(mujoco.mjtWarning.__members__.values(), key=int)
                  if w.name != "mjNWARNING"]


@dataclass(frozen=True)
class StateMap:
    """qpos/qvel/act addresses of the reduced state's entries in one model."""

    r: int
    theta: int
    alpha: int
    lever: int
    spin: int | None
    v_r: int
    v_theta: int
    v_alpha: int
    v_lever: int
    v_spin: int | None
    act: int

    @classmethod
    def of(cls, model: mujoco.MjModel) -> "StateMap":
        def jq(name):
            return int(model.joint(name).qposadr[0])
        def jv(name):
            return int(model.joint(name).dofadr[0])
        has_spin = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "spin") >= 0
        return cls(r=jq("r"), theta=jq("theta"), alpha=jq("alpha"), lever=jq("lever"),
                   spin=jq("spin") if has_spin else None, v_r=jv("r"), v_theta=jv("theta"),
                   v_alpha=jv("alpha"), v_lever=jv("lever"),
                   v_spin=jv("spin") if has_spin else None,
                   act=int(model.actuator("motor").actadr[0]) if model.nu else -1)

    def reduced(self, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray) -> np.ndarray:
        """batch x 6 reduced states from batch rows of qpos, qvel, act."""
        z = np.empty((qpos.shape[0], 6))
        z[:, 0] = qpos[:, self.r]
        z[:, 1] = qvel[:, self.v_r]
        z[:, 2] = qpos[:, self.theta]
        z[:, 3] = qvel[:, self.v_theta]
        z[:, 4] = act[:, self.act] if self.act >= 0 else 0.0
        z[:, 5] = qpos[:, self.alpha]
        return z


def mujoco_initial_state(params: StandParameters, model: mujoco.MjModel, z6: np.ndarray):
    """qpos, qvel, act (batch rows) of full reduced states on the constraint manifold.

    The lever angle and its rate close the loop exactly: with D = A - B,
    world lever angle phi = atan2(D_z, D_x) = pi/2 + theta + lever, and
    phi_dot = (D_x D_z' - D_z D_x') / l^2.
    """
    z6 = np.atleast_2d(z6)
    sm = StateMap.of(model)
    r, rd, th, thd, i, al = z6.T
    ald = bb.dependent_velocity_coefficient(params, th, al) * thd
    A = bb.chute_tip(params, al)
    B = bb.crank_pin(params, th)
    D = A - B
    vA = params.L * ald[:, None] * np.column_stack([-np.sin(al), np.cos(al)])
    vB = params.d * thd[:, None] * np.column_stack([-np.sin(th), np.cos(th)])
    dD = vA - vB
    phi = np.arctan2(D[:, 1], D[:, 0])
    phid = (D[:, 0] * dD[:, 1] - D[:, 1] * dD[:, 0]) / np.sum(D * D, axis=1)
    n = z6.shape[0]
    qpos = np.zeros((n, model.nq))
    qvel = np.zeros((n, model.nv))
    act = np.zeros((n, model.na))
    qpos[:, sm.r], qvel[:, sm.v_r] = r, rd
    qpos[:, sm.theta], qvel[:, sm.v_theta] = th, thd
    qpos[:, sm.alpha], qvel[:, sm.v_alpha] = al, ald
    qpos[:, sm.lever] = phi - np.pi / 2 - th
    qvel[:, sm.v_lever] = phid - thd
    if sm.spin is not None:
        qpos[:, sm.spin] = -r / params.R
        qvel[:, sm.v_spin] = -rd / params.R
    if model.na:
        act[:, sm.act] = i
    return qpos, qvel, act


def simulate_mujoco(params: StandParameters, z0: np.ndarray, controller, *, duration: float,
                    control_period: float, sample_period: float,
                    options: SimOptions = SimOptions(), nthread: int = 0,
                    model: mujoco.MjModel | None = None, progress=None) -> StandTrajectories:
    """Run a batch of initial states (batch x 6) on ``mujoco.batch.Batch``.

    The controller ``(t, z) -> e`` (batch x 1) is called between control periods
    on the reduced states of the whole batch and held (zero-order hold) over
    ``control_period / timestep`` substeps. A case that produces NaN, raises a
    MuJoCo warning or loses the ball is frozen and marked; the others go on.
    """
    model = model or build_model(params, options)
    substeps = steps_per(control_period, model.opt.timestep, outer_name="control_period",
                         inner_name="dt")
    periods = steps_per(duration, control_period, outer_name="duration",
                        inner_name="control_period")
    per_sample = steps_per(sample_period, control_period, outer_name="sample",
                           inner_name="control_period")
    sm = StateMap.of(model)
    z0 = np.atleast_2d(z0)
    n = z0.shape[0]
    sim = mjbatch.Batch(model, n, nthread=nthread)
    qpos, qvel, act, ctrl = sim.bind("qpos"), sim.bind("qvel"), sim.bind("act"), sim.bind("ctrl")
    q0, v0, a0 = mujoco_initial_state(params, model, z0)
    qpos[:], qvel[:] = q0, v0
    if model.na:
        act[:] = a0
    sensors = SensorReader.of(model, sim, controller, control_period)
    step_kwargs = {}
    if sensors is not None:
        # Sensors describe the state the controller acts on, not the one a substep before.
        step_kwargs = {"stage": mujoco.mjtStage.mjSTAGE_VEL}
        sim.forward()
    nsample = periods // per_sample + 1
    Z = np.empty((n, nsample, 6))
    E = np.empty((n, nsample))
    failure = np.full(n, "", dtype=object)
    failed_at = np.full(n, np.nan)
    alive = np.ones(n, dtype=bool)
    z = sm.reduced(qpos, qvel, act)
    Z[:, 0] = z
    def control(t, z):
        if sensors is None:
            return np.asarray(controller(t, z), dtype=float)
        return np.asarray(controller(t, z, measured=sensors.read(act)), dtype=float)

    for k in range(periods):
        t = k * control_period
        u = control(t, z)
        if k % per_sample == 0:
            E[:, k // per_sample] = u[:, 0]
        if model.nu:
            ctrl[:] = u
        if alive.any():
            sim.step(alive if not alive.all() else None, substeps, **step_kwargs)
        z = sm.reduced(qpos, qvel, act)
        if (k + 1) % per_sample == 0 or k + 1 == periods:
            # Health checks once per sample period (not per control period): they
            # cost as much as the physics of a small batch.
            _mark_failures(sim, z, alive, failure, failed_at, (k + 1) * control_period,
                           params.L)
        if (k + 1) % per_sample == 0:
            Z[:, (k + 1) // per_sample] = z
        if progress is not None and (k + 1) % max(1, periods // 100) == 0:
            progress((k + 1) / periods)
    E[:, -1] = control(duration, z)[:, 0]
    residual = bb.constraint_residual(params, Z[..., 2], Z[..., 5])
    return StandTrajectories(model="mujoco", t=np.arange(nsample) * sample_period, z=Z, e=E,
                             residual=residual, failure=failure, failed_at=failed_at,
                             steps=periods * substeps)


class SensorReader:
    """The true readings of an output-feedback controller's sensors, from MuJoCo.

    Joint sensors come from ``sensordata`` (``jointpos``/``jointvel`` of
    mjcf/ballbeam.xml), delayed by MuJoCo itself when the model was built with a
    sensor delay (``SimOptions.sensor_delay``: MuJoCo's history buffer, read at
    t - delay). The armature current has no MuJoCo sensor: it is the motor's
    activation, delayed here by the same number of control periods. Noise and
    quantization are the controller's (the same sensor model on every model).
    """

    def __init__(self, names, sensordata, columns, act_column, delay_periods):
        self.names = names
        self.sensordata = sensordata
        self.columns = columns
        self.act_column = act_column
        self.delay = delay_periods
        self._current = []

    @classmethod
    def of(cls, model, sim, controller, control_period):
        names = getattr(controller, "sensors", None)
        if not names:
            return None
        columns = {}
        for s in names:
            if s == "i":
                continue
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, s) < 0:
                raise ValueError(f"sensor {s!r}: the MuJoCo model has no such sensor")
            columns[s] = int(model.sensor(s).adr[0])
        act_column = int(model.actuator("motor").actadr[0]) if "i" in names else -1
        delay = int(round(float(model.sensor_delay.max(initial=0.0)) / control_period))
        wanted = getattr(controller, "delay", delay)
        if wanted != delay:
            raise ValueError(f"the MuJoCo model delays its sensors by {delay} control periods, "
                             f"the controller's sensor model by {wanted}: build the model with "
                             "SimOptions(sensor_delay=...) of the same sensor model")
        return cls(tuple(names), sim.bind("sensordata"), columns, act_column, delay)

    def read(self, act) -> np.ndarray:
        out = np.empty((self.sensordata.shape[0], len(self.names)))
        for j, s in enumerate(self.names):
            if s == "i":
                self._current.append(np.array(act[:, self.act_column]))
                out[:, j] = (self._current.pop(0) if len(self._current) > self.delay
                             else 0.0)
            else:
                out[:, j] = self.sensordata[:, self.columns[s]]
        return out


def _mark_failures(sim, z, alive, failure, failed_at, t, length) -> None:
    """Freeze and label cases that produced NaN, a MuJoCo warning, or lost the ball."""
    warned = sim.warning[:, :, 1].sum(axis=1) > 0
    bad = alive & (~np.all(np.isfinite(z), axis=1) | warned | (z[:, 0] < 0) | (z[:, 0] > length))
    for idx in np.flatnonzero(bad):
        if not np.all(np.isfinite(z[idx])):
            failure[idx] = "nan"
        elif warned[idx]:
            names = [_WARNING_NAMES[w] for w in np.flatnonzero(sim.warning[idx, :, 1])]
            failure[idx] = "mujoco_warning:" + "+".join(names)
        else:
            failure[idx] = "left_beam"
    failed_at[bad] = t
    alive &= ~bad


def run_mujoco_single(params, x5, controller, *, duration, sample, control_period, plant_args,
                      sensor_model=None):
    """`harness simulate --model mujoco`: one run, same record as the reduced models."""
    from ...options import CLIError
    from .mujoco_model import ModelError
    from .simulate import RunRecord
    from .validate_cli import plant_choice
    setup, integrator, dt, _ = plant_choice(plant_args, params)
    try:
        sensors = {} if sensor_model is None else {
            "sensor_delay": sensor_model.delay, "sensor_noise": tuple(sensor_model.noise.items())}
        options = SimOptions(timestep=dt, integrator=integrator, ball=plant_args.ball,
                             motor=setup.motor, **sensors)
        model = build_model(params, options)
    except ModelError as exc:
        raise CLIError("--plant" if "motor=" in str(exc) else "--params", str(exc)) from None
    try:
        z0 = assemble_states(params, x5[None, :])
    except ValueError as exc:
        raise CLIError("--ic", str(exc)) from None
    try:
        tr = simulate_mujoco(params, z0, controller, duration=duration,
                             control_period=control_period, sample_period=sample,
                             options=options, model=model)
    except ValueError as exc:
        raise CLIError("--duration/--sample/--control-period/--dt", str(exc)) from None
    failure = str(tr.failure[0])
    warnings = [failure.split(":", 1)[1]] if failure.startswith("mujoco_warning") else []
    return RunRecord(model="mujoco", t=tr.t, z=tr.z[0], e=tr.e[0],
                     residual=np.abs(tr.residual[0]), failure=failure, warnings=warnings)
