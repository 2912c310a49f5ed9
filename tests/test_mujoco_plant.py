"""The MJCF stand and the batched MuJoCo plant (harness/plant.py, harness/drives.py)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from helpers import stand as sh
from helpers.cli import run_cli
from harness import control, runs
from harness.forms import columns_of, numeric_model, runner
from harness.mechanisms import ModelError, get_mechanism
from harness.mechanisms.base import mjcf_file
from harness.mechanisms.state_map import addresses
from harness.plant import MujocoSetup, mujoco_model, simulate_mujoco
from reduced_model.control import HeldInputs
from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
STAND = get_mechanism("ballbeam")
#: The legacy setup: MuJoCo's own dcmotor actuator under Euler.
DCMOTOR = dict(drive="dcmotor", integrator="euler")
#: Reported columns (r, theta, alpha, r_dot, theta_dot, alpha_dot, i) of the paper's order.
PAPER = [0, 3, 1, 4, 6, 2]


def build(params=P, ball="paper", timestep=1.25e-4, integrator="rk4", drive="current-ode", **kw):
    return mujoco_model(STAND.configured({"ball": ball}), params,
                        MujocoSetup(timestep, integrator, drive, **kw))


def reported(z6):
    """Reported states from paper-order ones (alpha_dot from the loop, by B)."""
    z6 = np.atleast_2d(z6)
    z0 = np.column_stack([z6[:, [0, 2, 5]], z6[:, [1, 3]], z6[:, [4]]])
    return columns_of(numeric_model(STAND), z0[:, None, :],
                      STAND.model.parameter_vector(P), False)[:, 0]


def mujoco_initial_state(params, model, z6, ball="paper"):
    m = STAND.configured({"ball": ball})
    return m.plant.mujoco_state(params, model, reported(z6))


def read(model, data):
    """The reported state of one MjData."""
    return addresses(STAND, model).read(data.qpos[None], data.qvel[None], data.act[None])[0]


def simulate(z6, law, *, duration, sample_period, setup=MujocoSetup(1.25e-4, "rk4", "current-ode"),
             nthread=0):
    tr = simulate_mujoco(STAND, P, reported(z6), duration=duration, sample_period=sample_period,
                         setup=setup, law=law, nthread=nthread)
    return tr


def reference(z6, law, substeps, duration=0.5, sample_period=0.01):
    """The redundant reduced model in reported columns, `substeps` steps per 1 ms."""
    h = 1e-3 / substeps
    z0 = np.column_stack([z6[:, [0, 2, 5]], z6[:, [1, 3]], z6[:, [4]]])
    scheme = runner(STAND, "redundant", P).integrator_for(h)
    return runs.simulate_reduced(STAND, "redundant", P, z0, duration=duration,
                                 sample_period=sample_period, step=h, scheme=scheme, law=law).z


def test_base_file_loads_on_its_own():
    model = mujoco.MjModel.from_xml_path(str(mjcf_file("ballbeam")))
    assert (model.nq, model.nv, model.nu, model.na, model.neq) == (4, 4, 1, 1, 1)


@pytest.mark.parametrize("ball,counts", [("paper", (4, 4, 1, 1, 1)), ("rolling", (5, 5, 1, 1, 2))])
def test_model_dimensions_and_names(ball, counts):
    model = build(ball=ball)
    assert (model.nq, model.nv, model.nu, model.na, model.neq) == counts
    for objtype, count in ((mujoco.mjtObj.mjOBJ_BODY, model.nbody), (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                           (mujoco.mjtObj.mjOBJ_SITE, model.nsite), (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
                           (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu), (mujoco.mjtObj.mjOBJ_EQUALITY, model.neq)):
        start = 1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0   # body 0 is the world
        for k in range(start, count):
            assert mujoco.mj_id2name(model, objtype, k), f"unnamed {objtype.name} {k}"
    # solref of every equality follows the timestep (2 dt), for any dt.
    model = build(ball=ball, timestep=2.5e-4, integrator="euler")
    np.testing.assert_array_equal(model.eq_solref[:, 0], 5e-4)


def test_parameters_reach_the_model():
    p = PRESETS["michigan"].replace(beam_mass=0.05, lever_mass=0.02)
    model = build(p)
    assert model.body("beam").mass[0] == 0.05 and model.body("lever").mass[0] == 0.02
    assert model.body("wheel").pos.tolist() == [p.L - p.d, 0, -p.l]
    assert model.dof_armature[model.joint("r").dofadr[0]] == pytest.approx(p.J / p.R**2)
    assert model.opt.gravity[2] == -p.g
    assert model.actuator("motor").ctrlrange.tolist() == [-p.voltage_limit, p.voltage_limit]


def test_unrepresentable_motor_is_rejected():
    with pytest.raises(ModelError, match="k1 must equal k2"):
        build(P.replace(k1=P.k2 * 1.1), timestep=5e-4, **DCMOTOR)
    with pytest.raises(ModelError, match="integrator"):
        MujocoSetup(1e-4, integrator="RK4", drive="dcmotor")
    with pytest.raises(ModelError, match="integrator"):
        MujocoSetup(1e-4, integrator="implicitfast", drive="current-ode")
    # The user-dynamics current has separate constants: k1 != k2 is representable.
    model = build(P.replace(k1=P.k2 * 1.1))
    assert model.actuator("motor").dynprm[2] == pytest.approx(P.k2 * 1.1)
    assert model.actuator("motor").gainprm[0] == P.k2


def test_current_rate_is_the_armature_circuit():
    """The C callback's act_dot is (e - Ra i - k1 w)/La with e clamped to the voltage
    limit, and the torque is k2 i with the current of the step's start (actearly off).
    Computed here from the state by hand; equal to round-off (1e-12 relative)."""
    p = P.replace(k1=0.6, k2=0.5)
    model = build(p)
    data = mujoco.MjData(model)
    act, v_theta = int(model.actuator("motor").actadr[0]), int(model.joint("theta").dofadr[0])
    q, v, a = mujoco_initial_state(p, model, sh.assemble(p, [[0.2, 0, 0.1, 2.0, 0.3]]))
    for e in (2.0, -3.5, 25.0, -40.0):          # the last two beyond the 10 V limit
        data.qpos[:], data.qvel[:], data.act[:] = q[0], v[0], a[0]
        data.ctrl[:] = e
        mujoco.mj_forward(model, data)
        e_held = np.clip(e, -p.voltage_limit, p.voltage_limit)
        expected = (e_held - p.Ra * 0.3 - p.k1 * 2.0) / p.La
        assert data.act_dot[act] == pytest.approx(expected, rel=1e-12)
        assert data.qfrc_actuator[v_theta] == pytest.approx(p.k2 * 0.3, rel=1e-12)


@pytest.mark.parametrize("ball", ["paper", "rolling"])
def test_assembled_state_closes_the_loop(ball):
    model = build(ball=ball)
    z = sh.assemble(P, [[0.1, 0.2, 0.4, -3.0, 0.1], [0.4, -0.1, -0.5, 5.0, -0.2]])
    q, v, a = mujoco_initial_state(P, model, z, ball)
    data = mujoco.MjData(model)
    for k in range(2):
        data.qpos[:], data.qvel[:], data.act[:] = q[k], v[k], a[k]
        mujoco.mj_forward(model, data)
        gap = data.site("A").xpos - data.site("A_lever").xpos
        F = np.dot(data.site("A").xpos - data.site("B").xpos,
                   data.site("A").xpos - data.site("B").xpos) - P.l**2
        assert abs(F) < 1e-12 and np.abs(gap).max() < 1e-13
        assert np.abs(data.efc_vel[:data.nefc]).max() < 1e-12     # velocities consistent
        assert read(model, data)[PAPER] == pytest.approx(z[k], abs=1e-15)
    # A ball beyond the chute's end is the stand's failure from the start.
    assert runs.HealthCheck(STAND, P)(reported(sh.assemble(P, [[0.5, 0, 0, 0, 0]])))[0] == \
        "left_beam"


def _lqr():
    return control.design(STAND, P).law


def test_batch_equals_plain_loop_bit_for_bit_and_repeats():
    # The default plant: RK4 with the C callback for the current, 8 steps per period.
    z0 = sh.assemble(P, [[0.1, 0, 0.1, 0, 0], [0.3, 0.1, -0.2, 1, 0.2], [0.2, 0, 0, 0, 0]])
    law = _lqr()
    kw = dict(duration=0.2, sample_period=1e-3)
    a = simulate(z0, law, nthread=2, **kw)
    b = simulate(z0, law, nthread=1, **kw)
    np.testing.assert_array_equal(a.z, b.z)
    # Reference: one MjData per case, mj_step in a Python loop, same law.
    model = build()
    q, v, act = mujoco_initial_state(P, model, z0)
    for k in range(len(z0)):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:], data.act[:] = q[k], v[k], act[k]
        for n in range(200):
            z = read(model, data)
            np.testing.assert_array_equal(z, a.z[k, n])
            data.ctrl[:] = law(0.0, z[None])[0]
            for _ in range(8):
                mujoco.mj_step(model, data)


def test_motor_current_obeys_armature_circuit_exactly():
    """Held e: over each step i_{n+1} = i_inf + (i_n - i_inf) exp(-h Ra/La),
    i_inf = (e - k1 theta_dot_n)/Ra: the closed-form solution of (14) with the
    wheel speed of the step's start held (MuJoCo integrates the current exactly)."""
    model = build(timestep=5e-4, **DCMOTOR)
    data = mujoco.MjData(model)
    act, v_theta = int(model.actuator("motor").actadr[0]), int(model.joint("theta").dofadr[0])
    q, v, a = mujoco_initial_state(P, model, sh.assemble(P, [[0.2, 0, 0.1, 2.0, 0.3]]))
    data.qpos[:], data.qvel[:], data.act[:] = q[0], v[0], a[0]
    e = 2.0
    data.ctrl[:] = e
    decay = np.exp(-model.opt.timestep * P.Ra / P.La)
    for _ in range(400):
        i0, w0 = data.act[act], data.qvel[v_theta]
        mujoco.mj_step(model, data)
        i_inf = (e - P.k1 * w0) / P.Ra
        assert data.act[act] == pytest.approx(i_inf + (i0 - i_inf) * decay, abs=1e-14)
        # Torque on the wheel is k2 i with the end-of-step current.
        assert data.qfrc_actuator[v_theta] == pytest.approx(P.k2 * data.act[act], rel=1e-14)


def test_legacy_dcmotor_converges_to_reduced_model_at_first_order():
    """Held 0.3 V, paper ball, dcmotor + Euler: RMS error over 0.5 s against the reduced model
    (ETDRK4 at h = 0.125 ms, error < 1e-9, i.e. exact here).

    Observed RMS errors (r [m], theta [rad], alpha [rad]; worst of three states):
    dt 1e-3: 4.2e-5, 1.3e-3, 8.0e-5; 5e-4: 2.1e-5, 6.7e-4, 4.0e-5;
    2.5e-4: 1.0e-5, 3.3e-4, 2.0e-5; 1.25e-4: 5.1e-6, 1.6e-4, 9.7e-6:
    observed order 1.00 +- 0.01 at every halving.
    """
    z0 = sh.assemble(P, [[0.2, 0, 0.05, 0, 0], [0.3, 0.1, -0.2, 2, 0], [0.25, -0.1, 0.1, -1, 0.1]])
    ctrl = HeldInputs(np.array([0.3]), 1e-3)
    ref = reference(z0, ctrl, 8)
    errors = []
    dts = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
    for dt in dts:
        tr = simulate(z0, ctrl, duration=0.5, sample_period=0.01,
                      setup=MujocoSetup(dt, "euler", "dcmotor"))
        assert (tr.failure == "").all()
        errors.append(np.sqrt(np.mean((tr.z - ref) ** 2, axis=1))[:, [0, 1, 2]])
    errors = np.array(errors)                       # level x case x (r, theta, alpha)
    orders = np.log2(errors[:-1] / errors[1:])
    msg = "\n".join(f"dt={dt:.3g}: {e.max(axis=0)}" for dt, e in zip(dts, errors))
    # Euler is first order; 0.3 is the band the harness allows around the nominal order.
    assert np.all(np.abs(orders - 1.0) < 0.3), f"orders {orders}\nerrors\n{msg}"
    # Error constant: theta error / dt = 1.3 rad/s observed; 2 bounds it at every level.
    assert np.all(errors[:, :, 1].max(axis=1) < 2.0 * np.array(dts)), msg


def test_default_plant_converges_to_reduced_model_at_second_order():
    """Held 0.3 V and under LQR, RK4 with the current as a user-dynamics state: RMS
    error over 0.5 s against the reduced model (ETDRK4 at 128 steps per ms).

    Second order, not RK4's fourth: the loop constraint's solref time constant is
    2 dt, so its softness is O(dt^2). Observed (worst of three states) at 125 /
    62.5 / 31.25 us: under LQR theta 1.2e-7 / 3.4e-8 / 8.7e-9 rad, r 2.3e-9 /
    6.3e-10 / 1.6e-10 m; open loop r 1.3e-9 / 3.3e-10 / 8.1e-11 m.
    Open loop, theta's error is ~1e-11 rad, the reference's own accuracy (64 vs 128
    steps differ by 3e-10), so there only r and alpha are checked.
    """
    z0 = sh.assemble(P, [[0.2, 0, 0.05, 0, 0], [0.3, 0.1, -0.2, 2, 0], [0.25, -0.1, 0.1, -1, 0.1]])
    for ctrl, columns in ((HeldInputs(np.array([0.3]), 1e-3), [0, 2]), (_lqr(), [0, 1, 2])):
        ref = reference(z0, ctrl, 128)
        errors = []
        for dt in (1.25e-4, 6.25e-5, 3.125e-5):
            tr = simulate(z0, ctrl, duration=0.5, sample_period=0.01,
                          setup=MujocoSetup(dt, "rk4", "current-ode"))
            errors.append(np.sqrt(np.mean((tr.z - ref) ** 2, axis=1))[:, columns])
        errors = np.array(errors)
        orders = np.log2(errors[:-1] / errors[1:])
        # Observed: 1.78-2.05 from 125 to 62.5 us (the fast swing of the second
        # state is still pre-asymptotic there), 1.96-2.00 from 62.5 to 31.25 us.
        assert np.all(np.abs(orders[0] - 2.0) < 0.3), orders
        assert np.all(np.abs(orders[1] - 2.0) < 0.1), orders
    # At the default 125 us the theta error under LQR stays below 1e-6 rad.
    assert errors[0, :, 1].max() < 1e-6, errors[0]


def test_energy_is_conserved_with_damping_off_and_motor_open():
    """Euler is first order: the energy error is O(dt). Observed max |E - E0| over 2 s:
    1.26e-4 J (dt 1e-3), 6.28e-5 J (5e-4), 3.14e-5 J (2.5e-4), of a 1.7e-2 J kinetic energy."""
    p = P.replace(b0=0.0, beam_mass=0.05, lever_mass=0.02)
    drifts = []
    for dt in (5e-4, 2.5e-4):
        spec = STAND.plant.mjcf_spec(p)
        spec.delete(spec.actuator("motor"))            # the motor open: no drive at all
        spec.option.timestep = dt
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        for eq in spec.equalities:
            eq.solref = [2 * dt, 1.0]
        spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        model = spec.compile()
        data = mujoco.MjData(model)
        q, v, _ = mujoco_initial_state(p, model, sh.assemble(p, [[0.1, 0.3, 0.3, -4.0, 0.0]]))
        data.qpos[:], data.qvel[:] = q[0], v[0]
        mujoco.mj_forward(model, data)
        E0 = data.energy.sum()
        drift = 0.0
        for _ in range(int(round(2.0 / dt))):
            mujoco.mj_step(model, data)
            drift = max(drift, abs(data.energy.sum() - E0))
        drifts.append(drift)
    assert drifts[0] < 1e-4                       # 0.6 % of the kinetic energy at dt 0.5 ms
    assert drifts[0] / drifts[1] == pytest.approx(2.0, rel=0.1)   # first order


def test_failures_are_marked_and_others_go_on():
    z0 = sh.assemble(P, [[0.4, 0.5, 0.0, 0, 0], [0.2, 0, 0, 0, 0]])
    tr = simulate(z0, HeldInputs(np.array([0.0]), 1e-3), duration=0.3, sample_period=0.01)
    assert tr.failure[0] == "left_beam" and 0 < tr.failed_at[0] < 0.3
    assert tr.failure[1] == "" and np.isnan(tr.failed_at[1])
    assert tr.z[1, -1, 0] != tr.z[1, 0, 0]         # the healthy case kept moving


def test_simulate_command_runs_mujoco():
    res = run_cli("simulate", "--model", "mujoco", "--ic", "r=0.25,theta=0.05", "--duration",
                  "0.3", "--sample", "0.01", "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["model"] == "mujoco" and len(d["t"]) == 31
    # The loop residual |F| of MuJoCo's state: soft constraint, ~dt^2 (mujoco4.md).
    assert 0 < max(d["residual"]) < 1e-5
    # The stand's keys stay (e, rdot, thetadot, warnings) beside the generic ones.
    assert {"e", "rdot", "thetadot", "warnings", "exit_code", "versions"} <= set(d)
    res = run_cli("simulate", "--model", "mujoco", "--ic", "r=0.25", "--dt", "0.003")
    assert res.returncode == 2 and "--dt" in res.stderr


def test_callback_builds_from_source_and_fails_clearly_without_a_compiler(tmp_path, monkeypatch,
                                                                          capsys):
    """The C callback compiles on a fresh cache (as on a new machine) and works; with no
    compiler the error says what is missing and what to do, and the CLI exits 2."""
    from harness import cli, native
    original = native._installed
    try:
        monkeypatch.setattr(native, "library_path", lambda: tmp_path / "cb.so")
        native._installed = None
        native.install()
        assert (tmp_path / "cb.so").exists()
        model = build()
        data = mujoco.MjData(model)
        data.ctrl[:] = 1.3
        mujoco.mj_forward(model, data)
        assert data.act_dot[0] == pytest.approx(1.3 / P.La, rel=1e-12)   # i = w = 0

        monkeypatch.setattr(native, "library_path", lambda: tmp_path / "absent.so")
        monkeypatch.setattr(native, "_compiler", lambda: None)
        native._installed = None
        with pytest.raises(native.NativeBuildError, match="needs a C compiler"):
            native.install()
        with pytest.raises(ModelError, match="dcmotor-euler"):
            build()
        capsys.readouterr()
        code = cli.main(["simulate", "--model", "mujoco", "--ic", "r=0.25", "--duration", "0.01"])
        err = capsys.readouterr().err
        assert code == 2 and "--plant" in err and "C compiler" in err
        assert len(err.strip().splitlines()) == 1
    finally:
        native._installed = original
        if original is not None:
            mujoco.set_mjcb_act_dyn(original[1])
