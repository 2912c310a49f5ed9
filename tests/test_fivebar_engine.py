"""The five-bar manipulator at the engine level: the engine's two forms against an
independent minimal-coordinate reference, its equilibria against closed-form statics,
and mjcf/fivebar.xml against the engine.

The reference (tests/references/fivebar.py) shares no code with the engine: Lagrange's
equations in (theta1, theta4) with the loop solved in closed form for P, rod energies
from end velocities (the engine uses angles, centres and m l^2/12), derived by sympy
and integrated by DOP853. The dynamics tests use a deliberately asymmetric parameter
set (every length and mass different), which a swapped l2/l3 or m1/m4 cannot pass;
the MJCF is the default preset's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from references import fivebar as R
from reduced_model.mechanisms import fivebar as fb
from reduced_model.integrators import integrate_zoh
from reduced_model.linear_design import find_equilibrium
from reduced_model.numeric import NumericModel
from reduced_model.parameters import ParameterError

ASYM = fb.PRESETS["dextar"].replace(a=0.09, l1=0.11, l2=0.095, l3=0.105, l4=0.1, m1=0.07,
                                    m2=0.05, m3=0.045, m4=0.09, mp=0.03, J0=2.5e-4, b0=1.5e-3)
PA = fb.parameter_vector(ASYM)
TARGET = (0.0, 0.15)
SYM = {str(s): s for s in fb.fivebar_system().coordinates + fb.fivebar_system().actuator_states
       + fb.fivebar_system().inputs}
MJCF = Path(__file__).resolve().parents[1] / "mjcf" / "fivebar.xml"

#: Open-loop cases around the holding point at TARGET: (d theta1, d theta4), (theta1_dot,
#: theta4_dot), current offsets, voltage offsets. Chosen to stay far from both
#: singularities over 0.1 s (checked in the test: both measures >= 0.45 on the path).
CASES = (((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.3, -0.2)),
         ((-0.05, 0.05), (-1.0, 1.0), (-0.1, 0.1), (0.2, 0.2)),
         ((0.05, 0.05), (1.0, 1.5), (0.05, 0.1), (-0.3, 0.1)))
TIMES = np.linspace(0.0, 0.1, 11)
COMPARED = [0, 1, 4, 5, 6, 7]       # theta1, theta4, theta1_dot, theta4_dot, i1, i2


@pytest.fixture(scope="module")
def nm():
    return NumericModel(fb.fivebar_system())


def _states_on_loop(params, n, seed):
    """n configurations on the nominal branches (random targets in a well-conditioned
    band of the workspace) with random independent rates and currents."""
    rng = np.random.default_rng(seed)
    targets = np.stack([rng.uniform(-0.04, 0.04, n), rng.uniform(0.12, 0.17, n)], axis=1)
    q = fb.inverse_kinematics(params, targets)
    return q, rng.uniform(-3, 3, (n, 2)), rng.uniform(-1, 1, (n, 2))


# -- parameters and closed-form geometry ------------------------------------------------
def test_parameters_are_checked():
    base = fb.PRESETS[fb.DEFAULT_PRESET]
    for change, text in ((dict(l3=0.0), "l3=0.0: must be > 0"), (dict(mp=-1.0), "mp=-1.0"),
                         (dict(J0=0.0), "J0=0.0"), (dict(g=float("nan")), "finite"),
                         (dict(a=1.0), "a=1.0: the loop closes only"), (dict(k2="x"), "real")):
        with pytest.raises(ParameterError, match=text):
            base.replace(**change)
    assert [f[0] for f in fb.FiveBarParameters.field_table()] == list(fb.PARAM_NAMES) == [
        "a", "l1", "l2", "l3", "l4", "m1", "m2", "m3", "m4", "mp", "J0", "b0", "La", "Ra", "k1",
        "k2", "g"]
    assert set(fb.PRESETS) == set(fb.PRESET_PROVENANCE) == set(fb.DEFAULT_TARGETS)


def test_closed_form_geometry(nm):
    """Inverse kinematics, forward assembly and the reference's own closed form agree, put
    P on the target, close the engine's F(q) = 0, and pick the nominal modes; the
    singularity measures vanish where they should; the default targets are well inside."""
    q, _, _ = _states_on_loop(ASYM, 50, seed=1)
    t2, t3 = fb.forward_assembly(ASYM, q[:, 0], q[:, 1])
    assert np.abs(np.stack([t2, t3], axis=1) - q[:, 2:]).max() < 1e-13
    ref = np.array([R.dependent_angles(ASYM.as_dict(), s) for s in q[:, :2]])
    assert np.abs(ref - q[:, 2:]).max() < 1e-13
    assert np.abs(nm.constraints(q, PA)).max() < 1e-16
    t1, t4, t2, t3 = q.T
    assert np.all(np.sin(t2 - t1) < 0) and np.all(np.sin(t3 - t4) > 0)   # elbows outward
    P = fb.end_effector(ASYM, q)
    B = np.stack([-ASYM.a / 2 + ASYM.l1 * np.cos(t1), ASYM.l1 * np.sin(t1)], axis=1)
    D = np.stack([ASYM.a / 2 + ASYM.l4 * np.cos(t4), ASYM.l4 * np.sin(t4)], axis=1)
    assert np.all((D - B)[:, 0] * (P - B)[:, 1] - (D - B)[:, 1] * (P - B)[:, 0] > 0)
    for name, target in fb.DEFAULT_TARGETS.items():
        qt = fb.inverse_kinematics(fb.PRESETS[name], np.array(target))
        assert np.abs(fb.end_effector(fb.PRESETS[name], qt) - target).max() < 1e-16
        c = fb.conditioning(fb.PRESETS[name], qt)
        assert c.type1 > 0.65 and c.type2 > 0.65
    with pytest.raises(ValueError, match=r"target=\[0.0, 0.5\]: outside the workspace"):
        fb.inverse_kinematics(ASYM, np.array([[0.0, 0.15], [0.0, 0.5]]))
    # Type 2: distal links collinear (P on the segment between B and D: |BD| = l2 + l3).
    qs = np.array([0.0, 0.0, 0.0, np.pi])
    assert fb.conditioning(ASYM, qs).type2 < 1e-15
    # Type 1: arm 1 stretched (theta2 = theta1), then arm 2 folded (theta3 = theta4 + pi).
    assert fb.conditioning(ASYM, np.array([1.2, 1.0, 1.2, 2.0])).type1 < 1e-15
    assert fb.conditioning(ASYM, np.array([1.9, 1.0, 0.5, 1.0 + np.pi])).type1 < 1e-15


# -- mass matrices and energies ---------------------------------------------------------
def test_mass_matrices_and_energies_against_the_reference(nm):
    """At 40 random states on the loop: Shulgin's M*(q) and S^T M S (S = [I; B], the
    multiplier form's 4 x 4 mass matrix reduced by the engine's dependent-velocity matrix)
    equal the reference's minimal-coordinate M(s) to round-off (a few ulp of entries
    ~1e-3 kg m^2: 1e-13 relative), and so do T and Pi."""
    q, v, _ = _states_on_loop(ASYM, 40, seed=2)
    Ms = nm.shulgin_mass(q, PA)
    Bq = nm.dependent_velocity_matrix(q, PA)
    S = np.concatenate([np.broadcast_to(np.eye(2), Bq.shape), Bq], axis=1)
    Mp = np.swapaxes(S, 1, 2) @ nm.full_mass(q, PA) @ S
    z = np.concatenate([q, v, np.zeros_like(v)], axis=1)
    T, Pi = nm.energy_parts(z, PA)
    for k in range(len(q)):
        Mr = R.mass_matrix(ASYM.as_dict(), q[k, :2])
        scale = np.abs(Mr).max()
        assert np.abs(Ms[k] - Mr).max() <= 1e-13 * scale
        assert np.abs(Mp[k] - Mr).max() <= 1e-13 * scale
        Tr, Pir = R.energies(ASYM.as_dict(), q[k, :2], v[k])
        assert T[k] == pytest.approx(Tr, rel=1e-13)
        assert Pi[k] == pytest.approx(Pir, rel=1e-13)


# -- statics ----------------------------------------------------------------------------
@pytest.mark.parametrize("target", [(0.0, 0.15), (0.025, 0.13)])
def test_find_equilibrium_gives_the_closed_form_statics(target):
    """The engine's find_equilibrium (Newton at 30 digits on Shulgin's forcing, F and the
    circuits, theta1 and theta4 fixed) equals the virtual-work statics of
    holding_equilibrium (minimal coordinates, NumPy) to round-off; and at that rest point
    the reference's accelerations and current rates vanish (a third derivation)."""
    hold = fb.holding_equilibrium(ASYM, target)
    s = fb.fivebar_system()
    eq = find_equilibrium(
        s, PA, fixed={SYM["theta1"]: hold.q[0], SYM["theta4"]: hold.q[1]},
        guess={SYM["theta2"]: hold.q[2] + 0.02, SYM["theta3"]: hold.q[3] - 0.02,
               SYM["i1"]: 0.0, SYM["i2"]: 0.0, SYM["e1"]: 0.0, SYM["e2"]: 0.0})
    got = lambda *names: np.array([eq[SYM[n]] for n in names])  # noqa: E731
    assert np.abs(got("theta2", "theta3") - hold.q[2:]).max() < 1e-14
    scale = np.abs(hold.currents).max()
    assert np.abs(got("i1", "i2") - hold.currents).max() < 1e-13 * scale
    assert np.abs(got("e1", "e2") - hold.voltages).max() < 1e-13 * ASYM.Ra * scale
    dy = R.rhs(ASYM.as_dict(), np.r_[hold.q[:2], 0.0, 0.0, hold.currents], hold.voltages)
    # Accelerations: gravity torques ~0.1 N m over inertias ~2e-3 kg m^2 give ~50 rad/s^2
    # when unbalanced; balanced, round-off leaves ~1e-13 rad/s^2.
    assert np.abs(dy[2:4]).max() < 1e-11 and np.abs(dy[4:]).max() < 1e-12


# -- the compiled kernels -----------------------------------------------------------------
def test_kernels_equal_the_numpy_path(nm):
    """The numba kernels the harness's sweeps run against the NumPy path at 100 states on
    the loop: bit for bit (one program, reduced_model.rhs_program; the five-bar's
    expressions use only + - * /, sin and cos)."""
    from reduced_model.fast_kernels import kernels_for
    kernels = kernels_for(nm.system, nm.state_order)
    if kernels is None:
        pytest.skip("numba is not importable: there is no kernel path to compare")
    q, v, i = _states_on_loop(ASYM, 100, seed=4)
    z = np.concatenate([q, v, i], axis=1)
    u = np.random.default_rng(4).uniform(-2, 2, (len(z), 2))
    red = np.empty_like(z)
    kernels.redundant_rhs(z, u, PA, red)
    zm = nm.to_multiplier_state(z, PA)
    mul = np.empty_like(zm)
    kernels.multiplier_rhs(zm, u, PA, mul)
    assert np.all(np.isfinite(red)) and np.all(np.isfinite(mul))
    assert np.array_equal(red, nm.redundant_rhs(z, u, PA))
    assert np.array_equal(mul, nm.multiplier_rhs(zm, u, PA))


# -- open-loop dynamics against the reference -----------------------------------------
@pytest.fixture(scope="module")
def open_loop_cases():
    hold = fb.holding_equilibrium(ASYM, TARGET)
    z0, y0, e = [], [], []
    for dq, w, di, de in CASES:
        s = hold.q[:2] + np.array(dq)
        t2, t3 = fb.forward_assembly(ASYM, s[0], s[1])
        z0.append(np.r_[s, t2, t3, w, hold.currents + di])
        y0.append(np.r_[s, w, hold.currents + di])
        e.append(hold.voltages + np.array(de))
    y0, e = np.array(y0), np.array(e)
    return np.array(z0), e, R.simulate(ASYM.as_dict(), y0, e, TIMES)


def _digits(y, ref):
    """Significant digits per compared component: -log10 of the largest error over the
    samples and cases, each relative to that case's range of the component."""
    err = np.abs(y - ref).max(axis=1) / np.abs(ref).max(axis=1)
    return -np.log10(err.max(axis=0))


def _engine(nm, form, z0, e, step):
    if form == "redundant":
        rhs, lin, z = (lambda z, u: nm.redundant_rhs(z, u, PA)), nm.linear_coefficients(PA), z0
    else:
        rhs = lambda z, u: nm.multiplier_rhs(z, u, PA)  # noqa: E731
        lin, z = nm.linear_coefficients(PA, multiplier_form=True), nm.to_multiplier_state(z0, PA)
    res = integrate_zoh(rhs, lin, z, lambda t, z: e, duration=0.1, control_period=0.01,
                        substeps=int(round(0.01 / step)), sample_period=0.01)
    assert not any(res.failure)
    return res.z


def test_reference_is_converged(open_loop_cases):
    """The reference's own error: DOP853 at rtol 1e-13 against 3e-14, relative to each
    component's range (measured 1.2e-15 in angles, 5e-14 in rates, 1.0e-12 in currents),
    well below the engine's at its step; and the cases stay far from singularities."""
    z0, e, ref = open_loop_cases
    tight = R.simulate(ASYM.as_dict(), ref[:, 0], e, TIMES, rtol=3e-14)
    d = _digits(ref, tight)
    print("reference digits (rtol 1e-13 vs 3e-14)", np.round(d, 2))
    assert np.all(d[:2] >= 14.5) and np.all(d[2:4] >= 12.8) and np.all(d[4:] >= 11.6)
    for case in ref:
        q = np.concatenate([case[:, :2], [R.dependent_angles(ASYM.as_dict(), s)
                                          for s in case[:, :2]]], axis=1)
        c = fb.conditioning(ASYM, q)
        assert c.type1.min() > 0.45 and c.type2.min() > 0.45


@pytest.mark.parametrize("form", ["redundant",
                                  # The second form against the same reference: slow tier
                                  # (the quick tier's budget); the forms are also checked
                                  # against each other in the quick tier.
                                  pytest.param("multipliers", marks=pytest.mark.slow)])
def test_open_loop_against_the_reference(nm, open_loop_cases, form, record_property):
    """Both engine forms over 0.1 s under held voltages, ETDRK4 at h = 25 us (exact on
    the armature pole -Ra/La = -1000 1/s, classical RK4 on the mechanics), against the
    reference in theta1, theta4, their rates and the currents.

    RK4's global error is O(h^4): measured 2.4e-12 (angles), 1.1e-10 (rates) and 1.4e-11
    (currents) relative at 50 us and 16x less at 25 us (observed order 3.98), so at 25 us
    the engine gives >= 12.3 digits in the angles, >= 11.1 in the rates and >= 11.8 in
    the currents (the reference's own error, 1.0e-12 in the currents, is part of that);
    the bounds below leave 0.3 digit. The redundant form is also run at 50 us to check
    the order itself. The dependent angles the redundant form integrates (by B(q)) match
    the reference's closed form at every sample to 12 digits."""
    z0, e, ref = open_loop_cases
    z = _engine(nm, form, z0, e, 2.5e-5)
    d = _digits(z[:, :, COMPARED], ref)
    record_property("digits", d.tolist())
    print(form, "digits theta1 theta4 | rates | currents:", np.round(d, 2))
    assert np.all(d[:2] >= 12.0) and np.all(d[2:4] >= 10.8) and np.all(d[4:] >= 11.5)
    dep = np.array([[R.dependent_angles(ASYM.as_dict(), s) for s in case[:, :2]] for case in ref])
    assert np.abs(z[:, :, 2:4] - dep).max() < 1e-12
    if form == "redundant":
        coarse = _engine(nm, form, z0, e, 5e-5)
        e1 = np.abs(coarse[:, :, [0, 1]] - ref[:, :, :2]).max()
        e2 = np.abs(z[:, :, [0, 1]] - ref[:, :, :2]).max()
        order = np.log2(e1 / e2)
        print("observed order (angles, 50 us -> 25 us):", round(order, 2))
        assert 3.6 < order < 4.4


# -- the MJCF ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mj():
    import mujoco
    return mujoco, mujoco.MjModel.from_xml_path(str(MJCF))


def _mj_state(model, q, qd):
    """qpos, qvel of the MJCF from the engine's coordinates and all four rates (the
    documented mapping: motor joints absolute, elbows relative)."""
    qpos, qvel = np.zeros(model.nq), np.zeros(model.nv)
    t1, t4, t2, t3 = q
    w1, w4, w2, w3 = qd
    for name, pos, vel in (("theta1", t1, w1), ("elbow_B", t2 - t1, w2 - w1),
                           ("theta4", t4, w4), ("elbow_D", t3 - t4, w3 - w4)):
        qpos[model.joint(name).qposadr[0]] = pos
        qvel[model.joint(name).dofadr[0]] = vel
    return qpos, qvel


def test_mjcf_loads_anywhere_and_is_the_default_preset(mj, tmp_path, monkeypatch):
    """The file loads on its own from any working directory (no includes, no assets), and
    every number in it is the default preset's: lengths, masses, the payload merged into
    link 2, armature J0, damping b0, the dcmotors, gravity, qpos0 and the hold keyframe."""
    mujoco, _ = mj
    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_path(str(MJCF))
    pr = fb.PRESETS[fb.DEFAULT_PRESET]
    assert (model.nq, model.nv, model.nu, model.na, model.neq) == (4, 4, 2, 2, 1)
    assert model.eq_type[0] == mujoco.mjtEq.mjEQ_CONNECT
    assert model.eq_objtype[0] == mujoco.mjtObj.mjOBJ_SITE
    assert np.array_equal(model.opt.gravity, [0.0, -pr.g, 0.0])
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert np.array_equal(model.jnt_axis, np.tile([0.0, 0.0, 1.0], (4, 1)))
    for joint, length in (("theta1", pr.l1), ("elbow_B", pr.l2), ("theta4", pr.l4),
                          ("elbow_D", pr.l3)):
        body = model.body(int(model.joint(joint).bodyid[0]))
        site = {"theta1": "B", "elbow_B": "P2", "theta4": "D", "elbow_D": "P3"}[joint]
        assert np.array_equal(model.site(site).pos, [length, 0.0, 0.0])
        assert model.site(site).bodyid[0] == body.id
    for motor in ("theta1", "theta4"):
        dof = model.joint(motor).dofadr[0]
        assert model.dof_armature[dof] == pr.J0 and model.dof_damping[dof] == pr.b0
    for elbow in ("elbow_B", "elbow_D"):
        dof = model.joint(elbow).dofadr[0]
        assert model.dof_armature[dof] == 0.0 and model.dof_damping[dof] == 0.0
    xc = (pr.m2 * pr.l2 / 2 + pr.mp * pr.l2) / (pr.m2 + pr.mp)
    izz2 = pr.m2 * pr.l2**2 / 12 + pr.m2 * (pr.l2 / 2 - xc) ** 2 + pr.mp * (pr.l2 - xc) ** 2
    for body, mass, com, izz in (("link1", pr.m1, pr.l1 / 2, pr.m1 * pr.l1**2 / 12),
                                 ("link2", pr.m2 + pr.mp, xc, izz2),
                                 ("link3", pr.m3, pr.l3 / 2, pr.m3 * pr.l3**2 / 12),
                                 ("link4", pr.m4, pr.l4 / 2, pr.m4 * pr.l4**2 / 12)):
        b = model.body(body)
        assert b.mass[0] == pytest.approx(mass, rel=1e-15)
        assert b.ipos == pytest.approx([com, 0.0, 0.0], rel=1e-15, abs=1e-18)
        assert b.inertia[2] == pytest.approx(izz, rel=1e-14)
    for k, motor in enumerate(("motor1", "motor2")):
        act = model.actuator(motor)
        assert act.dyntype[0] == mujoco.mjtDyn.mjDYN_DCMOTOR
        assert model.joint(int(act.trnid[0])).name == ("theta1", "theta4")[k]
        # Compiled dcmotor: gainprm = (R, K = sqrt(Kt Ke), ...), dynprm[0] = L/R.
        assert act.gainprm[0] == pr.Ra
        assert act.gainprm[1] == pytest.approx(np.sqrt(pr.k1 * pr.k2), rel=1e-15)
        assert act.dynprm[0] == pytest.approx(pr.La / pr.Ra, rel=1e-15)
    for body, values in fb.link_inertials(pr).items():
        b = model.body(body)
        assert values == pytest.approx((b.mass[0], b.ipos[0], b.inertia[2]), rel=1e-14)
    hold = fb.holding_equilibrium(pr, fb.DEFAULT_TARGETS[fb.DEFAULT_PRESET])
    qpos, _ = _mj_state(model, hold.q, np.zeros(4))
    helper = fb.mjcf_joint_values(hold.q)
    assert [model.joint(k).name for k in range(model.njnt)] == list(fb.MJCF_JOINTS)
    assert all(qpos[model.joint(n).qposadr[0]] == v for n, v in helper.items())
    assert np.abs(model.qpos0 - qpos).max() < 1e-15
    key = model.key("hold")
    assert np.abs(key.qpos - qpos).max() < 1e-15
    assert np.abs(key.act - hold.currents).max() < 1e-15
    assert np.abs(key.ctrl - hold.voltages).max() < 1e-15


def test_mjcf_loop_closes_at_qpos0_and_the_hold_holds(mj):
    """MuJoCo's own kinematics at qpos0: P2 = P3 = the default target to round-off. From
    the "hold" keyframe (holding currents and voltages) the robot stays put for 0.2 s: the
    dcmotor's torque sign, gravity's direction and the statics agree (measured drift 3e-9
    rad, the soft loop's own settling; with the signs reversed it moves 1.2 rad)."""
    mujoco, model = mj
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    gap = data.site("P2").xpos - data.site("P3").xpos
    assert np.abs(gap).max() < 1e-16
    assert np.abs(data.site("P2").xpos[:2] - fb.DEFAULT_TARGETS[fb.DEFAULT_PRESET]).max() < 1e-16
    mujoco.mj_resetDataKeyframe(model, data, model.key("hold").id)
    q0 = data.qpos.copy()
    while data.time < 0.2:
        mujoco.mj_step(model, data)
    assert np.abs(data.qpos - q0).max() < 1e-5


def test_mjcf_energies_equal_the_engines(mj, nm):
    """At 20 random states on the loop (dependent rates from the engine's B(q)), MuJoCo's
    kinetic energy (energy flag on, mj_forward: energy[1] = qvel' M qvel / 2, armature
    included) equals the engine's T to 1e-12 relative, and its potential energy equals
    the engine's Pi up to one constant (zero here: both are sum m g y with the base on
    y = 0) to 1e-12 of Pi's scale."""
    mujoco, model = mj
    pr = fb.PRESETS[fb.DEFAULT_PRESET]
    pv = fb.parameter_vector(pr)
    model = mujoco.MjModel.from_xml_path(str(MJCF))
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    data = mujoco.MjData(model)
    q, v, i = _states_on_loop(pr, 20, seed=5)
    z = np.concatenate([q, v, i], axis=1)
    w = nm.all_velocities(z, pv)                   # theta1_dot, theta4_dot, theta2_dot, theta3_dot
    T, Pi = nm.energy_parts(z, pv)
    offsets = []
    for k in range(len(q)):
        data.qpos[:], data.qvel[:] = _mj_state(model, q[k], w[k][[0, 1, 2, 3]])
        mujoco.mj_forward(model, data)
        gap = data.site("P2").xpos - data.site("P3").xpos
        assert np.abs(gap).max() < 1e-15
        assert data.energy[1] == pytest.approx(T[k], rel=1e-12)
        offsets.append(data.energy[0] - Pi[k])
    assert np.ptp(offsets) < 1e-12 * np.abs(Pi).max()
    assert abs(np.mean(offsets)) < 1e-12 * np.abs(Pi).max()
