"""The engine's statement of a mechanism derived from its MJCF file (reduced_model.mjcf).

Independent references: the hand-written systems of the stand
(reduced_model.mechanisms.ballbeam) and of Andrews' squeezer
(reduced_model.mechanisms.andrews), and MuJoCo's own kinematics and dynamics (mj_kinematics
via mj_forward, mj_fullM, qfrc_passive/qfrc_bias/qfrc_actuator, the equality rows'
efc_pos/efc_J), which the derivation itself never calls.

Tolerances. Both sides of every comparison evaluate the same mathematical quantities in
double precision from the same numbers, through different formulas and orders of
operations, so they agree to round-off: a few ulp of the largest term per operation, times
the depth of the computation (tens of operations), times the conditioning of the
eliminations involved (dF/dq_d, sigma_min/sigma_max >= 0.05 here, for M* and f*). RTOL =
1e-12 relative to the largest entry of the compared array leaves a margin of 100 or more over
the measured agreement (1e-17 .. 7e-15) while staying below the smallest modelling difference
these tests meet (mjcf/ballbeam.xml as written, whose chute inertia is rounded to 5 digits:
2e-11).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import sympy as sp

from reduced_model.mechanisms import andrews as an
from reduced_model.mechanisms import ballbeam as bb
from reduced_model.constrained_system import ConstraintConditionError
from reduced_model.drives import DCMotor
from reduced_model.mjcf import (IndependentChoiceError, UnsupportedModelError,
                                derive_mjcf, load_model, shulgin_terms)
from reduced_model.mjcf import vectors as vec
from reduced_model.mjcf.trigpoly import BASE, TrigPoly
from reduced_model.numeric import NumericModel
from reduced_model.mechanisms.ballbeam import PAPER_BALL_FRAME_INERTIA, PRESETS

ROOT = Path(__file__).resolve().parents[1]
MJCF = ROOT / "mjcf"
MENAGERIE = MJCF / "menagerie"

#: See the module docstring: round-off with a margin of ~100.
RTOL = 1e-12


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(np.abs(a).max(), np.abs(b).max(), 1e-300)
    return float(np.abs(a - b).max() / scale)


def _value(expr, dm) -> float:
    """A parameter expression's value in double precision (as generated code computes it)."""
    return float(sp.lambdify(dm.system.parameters, expr, "math")(*dm.parameters))


# =====================================================================================
# MuJoCo as the independent check
# =====================================================================================

def _mujoco_state(dm, model, data, q, w, x, u):
    qpos, qvel = dm.to_mujoco(q[None, :], w[None, :])
    data.qpos[:] = qpos[0]
    data.qvel[:] = qvel[0]
    if model.na:
        data.act[:] = x
    for k, a in enumerate(dm.actuators):
        data.ctrl[a.ctrladr] = u[k]
    mujoco.mj_forward(model, data)


def compare_with_mujoco(source, *, samples=4, spread=0.6, velocity=2.0, ctrl=0.5, seed=0,
                        **kwargs):
    """The largest relative differences, over random states, between the derived model and
    MuJoCo: body frames (xpos, xmat), mass matrix (mj_fullM), forces at zero velocity and
    control (qfrc_passive - qfrc_bias + qfrc_actuator: gravity, springs, the actuators'
    position bias) and at random velocities and controls (damping, Coriolis, actuators
    too), and the kept constraint rows (efc_pos, efc_J of the equality rows). Both sides
    clamp the actuator forces (forcerange, actuatorfrcrange: the exact model as MuJoCo
    does, tests/test_mjcf_clamp.py); controls go through DerivedModel.clamp_inputs on
    ours."""
    dm = derive_mjcf(source, **kwargs)
    model = load_model(source)
    data = mujoco.MjData(model)
    nm = dm.numeric()
    rng = np.random.default_rng(seed)
    N = len(dm.coordinates)
    k_act = len(dm.system.actuator_states)
    errors = dict.fromkeys(("xpos", "xmat", "M", "h0", "h", "F", "J"), 0.0)
    dofs = [c.dofadr for c in dm.coordinates]
    for _ in range(samples):
        q = dm.reference.coordinates + rng.uniform(-spread, spread, N)
        w = rng.uniform(-velocity, velocity, N)
        x = rng.uniform(-1.0, 1.0, k_act)
        u = rng.uniform(-ctrl, ctrl, len(dm.system.inputs))
        uc = dm.clamp_inputs(u[None, :])[0]
        # zero velocity, zero actuator state and control: gravity, springs, the actuators'
        # position-dependent bias
        _mujoco_state(dm, model, data, q, 0 * w, 0 * x, 0 * u)
        pos, mat = dm.body_poses(q[None, :])
        errors["xpos"] = max(errors["xpos"], np.abs(pos[0] - data.xpos).max())
        errors["xmat"] = max(errors["xmat"], np.abs(mat[0] - data.xmat.reshape(-1, 3, 3)).max())
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        Mn = nm.full_mass(q[None, :], dm.parameters)[0]
        errors["M"] = max(errors["M"], _rel(Mn, M[np.ix_(dofs, dofs)]))
        h0 = nm.full_forcing(q[None, :], 0 * w[None, :], 0 * x[None, :], 0 * uc[None, :],
                             dm.parameters)[0]
        errors["h0"] = max(errors["h0"], _rel(h0, (data.qfrc_passive - data.qfrc_bias
                                                   + data.qfrc_actuator)[dofs]))
        # the rows kept, against MuJoCo's equality rows
        F = nm.constraints(q[None, :], dm.parameters)[0]
        J = nm.constraint_jacobian(q[None, :], dm.parameters)[0]
        eq_rows: dict[int, list[int]] = {}
        for r in range(data.nefc):
            if data.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY:
                eq_rows.setdefault(int(data.efc_id[r]), []).append(r)
        efc_J = data.efc_J.reshape(data.nefc, model.nv)
        for k, row in enumerate(dm.constraint_rows):
            r = eq_rows[row.eq_id][row.row]
            value, jac = data.efc_pos[r], efc_J[r, dofs]
            if row.label.startswith("rot_"):
                continue     # compared in test_weld_rotation_rows
            errors["F"] = max(errors["F"], abs(F[k] - value))
            errors["J"] = max(errors["J"], _rel(J[k], jac))
        # velocities, actuator states and controls: everything MuJoCo applies but the
        # constraint forces (a DC motor's force uses its next current: checked apart)
        dc = any(a.kind == "dcmotor" for a in dm.actuators)
        _mujoco_state(dm, model, data, q, w, 0 * x if dc else x, u)
        h = nm.full_forcing(q[None, :], w[None, :], (0 * x if dc else x)[None, :], uc[None, :],
                            dm.parameters)[0]
        applied = data.qfrc_passive - data.qfrc_bias + (0 if dc else data.qfrc_actuator)
        if dc:
            h = nm.full_forcing(q[None, :], w[None, :], 0 * x[None, :], 0 * uc[None, :],
                                dm.parameters)[0]
        errors["h"] = max(errors["h"], _rel(h, applied[dofs]))
    return dm, errors


# =====================================================================================
# 1. The Ball-and-Beam stand: the MJCF file and the hand-written model
# =====================================================================================

def _ballbeam_spec(params):
    """mjcf/ballbeam.xml with the parameter set's numbers written exactly (the file rounds
    the chute's inertia to 5 digits, 1.5087e-05 for m_b L^2/12 = 1.50875e-05, and
    the reduced model has no separate inertia for it), the way the harness's own builder
    sets them; the structure is the file's."""
    p = params
    spec = mujoco.MjSpec.from_file(str(MJCF / "ballbeam.xml"))
    beam = spec.body("beam")
    beam.mass, beam.ipos = p.beam_mass, [p.L / 2, 0, 0]
    beam.inertia = [1e-10, p.beam_mass * p.L**2 / 12, p.beam_mass * p.L**2 / 12]
    spec.site("A").pos = [p.L, 0, 0]
    spec.body("ball").mass = p.m
    spec.body("ball").inertia = [PAPER_BALL_FRAME_INERTIA] * 3
    spec.joint("r").armature = p.J / p.R**2
    spec.body("wheel").pos = [p.L - p.d, 0, -p.l]
    spec.body("wheel").inertia = [p.J0 / 2, p.J0, p.J0 / 2]
    spec.joint("theta").damping = [p.b0, 0.0, 0.0]
    lever = spec.body("lever")
    lever.pos, lever.ipos, lever.mass = [p.d, 0, 0], [0, 0, p.l / 2], p.lever_mass
    lever.inertia = [p.lever_mass * p.l**2 / 12] * 2 + [1e-10]
    spec.site("A_lever").pos = [0, 0, p.l]
    spec.option.gravity = [0, 0, -p.g]
    spec.actuator("motor").set_to_dcmotor(motorconst=[p.k1, p.k2], resistance=p.Ra,
                                          inductance=[p.La, 0.0])
    return spec


def _ballbeam_states(params, dm, nm, rng, count):
    """States on the manifold: r, theta, rates and current drawn; alpha on the assembly
    branch through (0, 0) (the hand-written model's closed form); the lever's angle from
    the same geometry, then both closed by Newton on the MJCF model's constraints."""
    p = params
    r = rng.uniform(0.05, 0.95 * p.L, count)
    theta = rng.uniform(-0.6, 0.6, count)
    alpha = bb.chute_angle_closed_form(p, theta)
    gap = bb.chute_tip(p, alpha) - bb.crank_pin(p, theta)
    lever = np.arctan2(-gap[:, 0], gap[:, 1]) - theta     # hinges turn about -y
    value = {"r": r, "theta": theta, "alpha": alpha, "lever": lever}
    q = np.stack([value[c.joint] for c in dm.coordinates], axis=1)
    q, residual = nm.close_constraints(q, dm.parameters)
    assert residual.max() < 1e-15
    ia = [c.joint for c in dm.coordinates].index("alpha")
    # The same branch: Newton moved alpha by round-off only.
    assert np.abs(q[:, ia] - alpha).max() < 1e-12
    v = np.stack([rng.uniform(-0.5, 0.5, count), rng.uniform(-5, 5, count)], axis=1)
    return q, np.stack([r, theta, q[:, ia]], axis=1), v, rng.uniform(-2, 2, (count, 1)), \
        rng.uniform(-10, 10, (count, 1))


@pytest.fixture(scope="module")
def ballbeam_pair():
    p = PRESETS["quanser"]
    dm = derive_mjcf(_ballbeam_spec(p), independent=("r", "theta"))
    hand = bb.stand_system("paper", "exact")
    return p, dm, dm.numeric(), NumericModel(hand), bb.parameter_vector(p, "paper")


def test_ballbeam_shulgin_form_equals_hand_written(ballbeam_pair):
    p, dm, nm, hn, ph = ballbeam_pair
    assert [c.joint for c in dm.coordinates] == ["r", "theta", "alpha", "lever"]
    assert [d.row.label for d in dm.dropped_rows] == ["y"]     # hinges about -y: y row zero
    q, qh, v, i, e = _ballbeam_states(p, dm, nm, np.random.default_rng(7), 16)
    Ms, fs, B = shulgin_terms(nm, q, v, i, e, dm.parameters)
    assert _rel(Ms, hn.shulgin_mass(qh, ph)) < RTOL
    assert _rel(fs, hn.shulgin_forcing(qh, v, i, e, ph)) < RTOL
    ia = dm.dependent.index("alpha")
    assert _rel(B[:, ia, :], hn.dependent_velocity_matrix(qh, ph)[:, 0, :]) < RTOL
    # the armature circuit: the dcmotor became the hand-written model's DC motor
    (act,) = dm.actuators
    assert act.kind == "dcmotor" and isinstance(act.motor, DCMotor)
    w = np.concatenate([v, np.einsum("bij,bj->bi", B, v)], axis=1)
    wh = np.concatenate([v, np.einsum("bj,bj->b", B[:, ia, :], v)[:, None]], axis=1)
    assert _rel(nm.actuator_rates_full(q, w, i, e, dm.parameters),
                hn.actuator_rates_full(qh, wh, i, e, ph)) < RTOL


def test_ballbeam_file_as_written_differs_only_by_its_rounded_inertia(ballbeam_pair):
    # mjcf/ballbeam.xml itself (chute inertia 1.5087e-05 instead of 1.50875e-05, lever
    # pivot at 0.4001 instead of L - d): same structure, so the same generated code.
    p, dm_exact, nm, hn, ph = ballbeam_pair
    dm = derive_mjcf(MJCF / "ballbeam.xml", independent=("r", "theta"))
    assert dm.system.fingerprint() == dm_exact.system.fingerprint()
    q, qh, v, i, e = _ballbeam_states(p, dm, nm, np.random.default_rng(8), 8)
    Ms, fs, _ = shulgin_terms(nm, q, v, i, e, dm.parameters)
    err = _rel(Ms, hn.shulgin_mass(qh, ph))
    assert 1e-12 < err < 1e-6


def test_ballbeam_motor_and_file_settings(ballbeam_pair):
    p, dm, nm, hn, ph = ballbeam_pair
    (act,) = dm.actuators
    # MuJoCo's dcmotor: K = sqrt(Kt Ke) for torque and back-EMF, La = (L/R) R.
    assert _value(act.motor.La, dm) == pytest.approx(p.La, rel=4e-16)
    assert _value(act.motor.k1, dm) == _value(act.motor.k2, dm) == p.k1
    assert act.ctrlrange == (-10.0, 10.0) and act.forcerange is None
    s = dm.settings
    assert (s.timestep, s.integrator) == (0.0005, "mjINT_IMPLICITFAST")
    assert s.equality_solref["loop"] == (0.001, 1.0)
    assert dm.contacts.enabled is False


# =====================================================================================
# 2. Andrews' squeezer: the same coordinates as the hand-written model
# =====================================================================================

def test_andrews_equals_hand_written_system():
    dm = derive_mjcf(MJCF / "andrews.xml", independent=("beta",))
    assert [d.row.label for d in dm.dropped_rows] == ["z", "z", "z"]
    assert [d.row.equality for d in dm.dropped_rows] == ["loop_P3", "loop_P4", "loop_P6"]
    assert all(d.ratio == 0.0 for d in dm.dropped_rows)
    nm = dm.numeric()
    hand = an.andrews_system()
    hn = NumericModel(hand)
    ph = an.parameter_vector(an.PRESETS["testset"])
    names = [c.joint for c in dm.coordinates]
    perm = [names.index(str(q)) for q in hand.coordinates]     # ours, in the hand's order
    rng = np.random.default_rng(11)
    qh = np.array(an.CONSISTENT_INITIAL_ANGLES) + rng.normal(0, 0.5, (16, 7))
    wh = rng.normal(0, 100, (16, 7))
    q, w = np.empty_like(qh), np.empty_like(wh)
    q[:, perm], w[:, perm] = qh, wh
    none = np.zeros((16, 0))
    M = nm.full_mass(q, dm.parameters)[:, perm][:, :, perm]
    assert _rel(M, hn.full_mass(qh, ph)) < RTOL
    # spring (spatial tendon) and motor torque (the general actuator's bias, ctrl = 0)
    h = nm.full_forcing(q, w, none, np.zeros((16, 1)), dm.parameters)[:, perm]
    assert _rel(h, hn.full_forcing(qh, wh, none, none, ph)) < RTOL
    assert _rel(nm.constraints(q, dm.parameters), hn.constraints(qh, ph)) < RTOL
    J = nm.constraint_jacobian(q, dm.parameters)[:, :, perm]
    assert _rel(J, hn.constraint_jacobian(qh, ph)) < RTOL
    # and the potential energy itself
    E = nm.energy(q, w, dm.parameters)
    assert _rel(E, hn.energy(qh, wh, ph)) < RTOL


def test_andrews_reference_keyframe_and_tendon():
    dm = derive_mjcf(MJCF / "andrews.xml", reference="testset_t0", independent=("beta",))
    assert dm.reference.name == "testset_t0"
    assert dm.reference.residual < 1e-15          # the test set's consistent initial values
    (spring,) = dm.tendons
    assert spring.kind == "spatial" and spring.path == ("D", "C") and "spring" in spring.roles
    with pytest.raises(ValueError, match="reference='nope': no such keyframe"):
        derive_mjcf(MJCF / "andrews.xml", reference="nope")


# =====================================================================================
# 3. Against MuJoCo itself, on small models covering what is supported
# =====================================================================================

SPATIAL = """
<mujoco model="spatial">
  <option gravity="0.3 -1.2 -9.81"/>
  <worldbody>
    <site name="anchor" pos="0.31 0.05 -0.42"/>
    <body name="a" pos="0.1 0.2 0.3" quat="0.9 0.1 -0.3 0.2">
      <joint name="ja" type="hinge" axis="0.3 0.5 0.8" pos="0.01 -0.02 0.03" damping="0.3"
             armature="0.01" stiffness="2 0.5 0.1" springref="0.2"/>
      <inertial pos="0.1 0.02 -0.03" quat="0.8 0.2 0.1 -0.3" mass="1.3"
                diaginertia="0.02 0.03 0.04"/>
      <body name="b" pos="0.3 -0.1 0.05" euler="0.3 -0.2 0.5">
        <joint name="jb" type="hinge" axis="1 0 0" ref="0.3"/>
        <joint name="sb" type="slide" axis="0.2 0.9 -0.1" damping="0.5 0 0.2" ref="0.05"/>
        <inertial pos="0.05 0.1 0.02" mass="0.7" diaginertia="0.01 0.012 0.015"/>
        <site name="sb_site" pos="0.02 0.03 0.2"/>
        <body name="c" pos="0.0 0.25 0.0" quat="0 0 0 1" gravcomp="0.4">
          <joint name="jc" type="hinge" axis="0 0 1" pos="0 0 0.1"/>
          <inertial pos="0.1 0 0" mass="0.4" diaginertia="0.003 0.004 0.005"/>
          <site name="tip" pos="0.2 0.01 -0.02"/>
        </body>
      </body>
    </body>
    <body name="d" pos="-0.3 0 0">
      <joint name="jd" type="slide" axis="0 0 1" stiffness="10" springref="0.1" armature="0.2"/>
      <joint name="je" type="hinge" axis="0 1 0" pos="0.05 0 0"/>
      <inertial pos="0 0.1 0" mass="0.9" diaginertia="0.01 0.02 0.03"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="spring" stiffness="40" springlength="0.3" damping="0.7">
      <site site="anchor"/><site site="sb_site"/><site site="tip"/>
    </spatial>
    <fixed name="fx" armature="0.03" damping="0.2">
      <joint joint="ja" coef="0.5"/><joint joint="jc" coef="-1.5"/>
    </fixed>
  </tendon>
  <equality>
    <joint name="couple" joint1="je" joint2="jb" polycoef="0.1 0.7 0.2 -0.1 0.05"/>
  </equality>
  <actuator>
    <motor name="m1" joint="ja" gear="2.5" ctrlrange="-0.2 0.2"/>
    <position name="pos" joint="sb" kp="30" kv="2" gear="1.5"/>
    <general name="gen" tendon="fx" gaintype="affine" gainprm="1.2 0.3 -0.2" biastype="affine"
             biasprm="0.1 -2 -0.5" damping="0.3" armature="0.02" gear="0.8"/>
    <velocity name="vel" joint="jd" kv="4"/>
  </actuator>
</mujoco>
"""

#: A planar loop (hinges about y) closed by a body-form weld onto a slide: the weld's
#: rot_x and rot_z rows vanish in the plane and are dropped.
PLANAR_WELD = """
<mujoco model="planar_weld">
  <worldbody>
    <body name="l1" pos="0 0 0">
      <joint name="h1" type="hinge" axis="0 1 0" damping="0.05"/>
      <inertial pos="0.1 0 0" mass="0.5" diaginertia="1e-3 2e-3 1e-3"/>
      <body name="l2" pos="0.2 0 0" euler="0 0.4 0">
        <joint name="h2" type="hinge" axis="0 1 0"/>
        <inertial pos="0.1 0 0.01" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
        <body name="l3" pos="0.2 0 0">
          <joint name="h3" type="hinge" axis="0 1 0" stiffness="3" springref="-0.2"/>
          <inertial pos="0.05 0 0" mass="0.2" diaginertia="1e-4 2e-4 1.5e-4"/>
        </body>
      </body>
    </body>
    <body name="s" pos="0.35 0 -0.3" euler="0 -0.9 0">
      <joint name="sl" type="slide" axis="1 0 0" armature="0.1"/>
      <inertial pos="0 0 0" mass="0.4" diaginertia="1e-3 1e-3 1e-3"/>
      <body name="s2" pos="0.1 0 0">
        <joint name="h4" type="hinge" axis="0 1 0"/>
        <inertial pos="0.02 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="w" body1="l3" body2="s2" torquescale="0.5"/>
  </equality>
  <actuator>
    <general name="drive" joint="h1" gainprm="2" biastype="affine" biasprm="0.3 -1 -0.1"/>
  </actuator>
</mujoco>
"""

#: A spatial loop closed by a site-form weld: every row of the weld is active.
SPATIAL_WELD = """
<mujoco model="spatial_weld">
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="a" pos="0 0 0">
      <joint name="a1" type="hinge" axis="0 1 0"/>
      <joint name="a2" type="hinge" axis="1 0 0"/>
      <inertial pos="0 0 0.2" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="ab" pos="0 0 0.4">
        <joint name="a3" type="slide" axis="1 0 0"/>
        <joint name="a4" type="slide" axis="0 0 1"/>
        <inertial pos="0.1 0 0" mass="0.5" diaginertia="0.01 0.01 0.01"/>
        <site name="sab" pos="0.15 0.05 0.02" quat="0.9 0.3 0.1 0.2"/>
      </body>
    </body>
    <body name="b" pos="0.3 0 0.1" quat="0.7 0.1 0.7 0.1">
      <joint name="b1" type="hinge" axis="0 1 0"/>
      <joint name="b2" type="slide" axis="0 1 0"/>
      <inertial pos="0 0 0.2" mass="1" diaginertia="0.01 0.02 0.03"/>
      <body name="bc" pos="0 0 0.3">
        <joint name="b3" type="hinge" axis="0 0 1"/>
        <inertial pos="0.05 0 0" mass="0.2" diaginertia="0.002 0.002 0.002"/>
        <site name="sb" pos="0.05 -0.1 0.2" quat="0.5 0.5 0.5 0.5"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="w" site1="sab" site2="sb"/>
  </equality>
</mujoco>
"""

#: A tendon equality between a spatial and a fixed tendon, and a site-form connect.
TENDON_EQ = """
<mujoco model="tendon_eq">
  <worldbody>
    <site name="o" pos="0 0 0.5"/>
    <body name="a" pos="0 0 0">
      <joint name="a1" type="hinge" axis="0 1 0"/>
      <inertial pos="0.1 0 0" mass="0.5" diaginertia="1e-3 2e-3 1e-3"/>
      <body name="a2b" pos="0.3 0 0">
        <joint name="a2" type="hinge" axis="0 1 0"/>
        <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/>
        <site name="at" pos="0.25 0 0"/>
      </body>
    </body>
    <body name="b" pos="0.6 0 0">
      <joint name="b1" type="hinge" axis="0 1 0"/>
      <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
      <site name="bt" pos="0.2 0 0.1"/>
      <body name="c" pos="0.1 0 0">
        <joint name="c1" type="slide" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="reach"><site site="o"/><site site="at"/></spatial>
    <fixed name="lin"><joint joint="c1" coef="2"/><joint joint="b1" coef="0.5"/></fixed>
  </tendon>
  <equality>
    <tendon name="te" tendon1="reach" tendon2="lin" polycoef="0 1.5 0.3 0 0"/>
    <connect name="c" site1="at" site2="bt"/>
  </equality>
</mujoco>
"""


@pytest.mark.parametrize("xml", [SPATIAL, PLANAR_WELD, SPATIAL_WELD, TENDON_EQ],
                         ids=["spatial", "planar_weld", "spatial_weld", "tendon_eq"])
def test_derived_dynamics_equal_mujoco(xml):
    dm, err = compare_with_mujoco(xml, spread=0.3 if "weld" in xml else 0.6)
    # Positions and rotations in m and unitless: a few ulp of O(1) quantities.
    assert err["xpos"] < 1e-14 and err["xmat"] < 1e-14, err
    for key in ("M", "h0", "h", "J"):
        assert err[key] < RTOL, (key, err)
    assert err["F"] < 1e-14, err


def test_planar_weld_drops_its_out_of_plane_rotation_rows():
    dm = derive_mjcf(PLANAR_WELD)
    assert sorted(d.row.label for d in dm.dropped_rows) == ["rot_x", "rot_z", "y"]
    assert dm.system.m == 3


def _weld_quaternion(model, data):
    """MuJoCo's q = conj(q_b2 s2) (q_b1 s1) of the site weld 'w', from its own quaternions."""
    q1, q2, conj, out = (np.zeros(4) for _ in range(4))
    s1, s2 = model.site("sab"), model.site("sb")
    mujoco.mju_mulQuat(q1, data.xquat[s1.bodyid[0]], model.site_quat[s1.id])
    mujoco.mju_mulQuat(q2, data.xquat[s2.bodyid[0]], model.site_quat[s2.id])
    mujoco.mju_negQuat(conj, q2)
    mujoco.mju_mulQuat(out, conj, q1)
    return out


def test_weld_rotation_rows():
    """Our rotation rows are torquescale axial(E - E^T)/4 = MuJoCo's torquescale vec(q)
    times w = cos(angle/2) (E = R2^T R1 R_rel, q = (w, vec) its quaternion): equal up to that
    factor everywhere, and equal with their Jacobians where the weld holds."""
    model = load_model(SPATIAL_WELD)
    data = mujoco.MjData(model)
    dm = derive_mjcf(model)
    nm = dm.numeric()
    rot = [k for k, r in enumerate(dm.constraint_rows) if r.label.startswith("rot_")]
    assert len(rot) == 3 and not dm.dropped_rows
    rng = np.random.default_rng(5)
    for _ in range(4):
        q = dm.reference.coordinates + rng.uniform(-0.3, 0.3, len(dm.coordinates))
        data.qpos[:] = dm.to_mujoco(q[None, :])[0][0]
        mujoco.mj_forward(model, data)
        rows = [r for r in range(data.nefc)
                if data.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY]
        w = _weld_quaternion(model, data)[0]
        F = nm.constraints(q[None, :], dm.parameters)[0]
        assert np.abs(F[rot] - w * data.efc_pos[rows[3:6]]).max() < 1e-15
    # On the manifold (w = 1) the rows and their Jacobians are MuJoCo's: the planar body
    # weld holds at qpos0 (MuJoCo's compiler sets relpose there); close it near qpos0.
    model = load_model(PLANAR_WELD)
    data = mujoco.MjData(model)
    dm = derive_mjcf(model)
    nm = dm.numeric()
    (rot,) = [k for k, r in enumerate(dm.constraint_rows) if r.label.startswith("rot_")]
    dofs = [c.dofadr for c in dm.coordinates]
    start = np.tile(dm.reference.coordinates, (3, 1))
    start[:, :dm.system.n] += rng.uniform(-0.2, 0.2, (3, dm.system.n))
    qc, res = nm.close_constraints(start, dm.parameters)
    assert res.max() < 1e-14
    for k in range(3):
        data.qpos[:] = dm.to_mujoco(qc[k:k + 1])[0][0]
        mujoco.mj_forward(model, data)
        rows = [r for r in range(data.nefc)
                if data.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY]
        efc_J = data.efc_J.reshape(data.nefc, model.nv)
        row = dm.constraint_rows[rot]
        J = nm.constraint_jacobian(qc[k:k + 1], dm.parameters)[0]
        assert _rel(J[rot], efc_J[rows[row.row], dofs]) < RTOL


def test_dcmotor_maps_motorconst_resistance_inductance_as_mujoco():
    """dcmotor with Kt != Ke: MuJoCo uses K = sqrt(Kt Ke) for torque and back-EMF and
    integrates L di/dt = V - R i - K gear qdot; with inductance 0 the current is
    algebraic, force (K/R) V - (K^2/R) gear qdot."""
    xml = """
    <mujoco model="motors">
      <worldbody>
        <body name="a"><joint name="ja" type="hinge" axis="0 1 0" damping="0.01"/>
          <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
          <body name="b" pos="0.2 0 0"><joint name="jb" type="hinge" axis="0 1 0"/>
            <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/></body></body>
      </worldbody>
      <equality><joint joint1="jb" joint2="ja" polycoef="0 -0.5 0 0 0"/></equality>
      <actuator>
        <dcmotor name="dc" joint="ja" gear="3" resistance="1.7" motorconst="0.04 0.09"
                 inductance="0.002 0" ctrlrange="-12 12"/>
        <dcmotor name="dc0" joint="jb" resistance="2.2" motorconst="0.05 0.05"/>
      </actuator>
    </mujoco>"""
    dm = derive_mjcf(xml)
    kinds = {a.name: a.kind for a in dm.actuators}
    assert kinds == {"dc": "dcmotor", "dc0": "dcmotor-algebraic"}
    model = load_model(xml)
    data = mujoco.MjData(model)
    nm = dm.numeric()
    rng = np.random.default_rng(2)
    for _ in range(4):
        q = rng.uniform(-1, 1, 2)
        w = rng.uniform(-3, 3, 2)
        i = rng.uniform(-1, 1, 1)
        u = rng.uniform(-10, 10, 2)
        _mujoco_state(dm, model, data, q, w, i, u)
        rate = nm.actuator_rates_full(q[None], w[None], i[None], u[None], dm.parameters)[0]
        assert _rel(rate, data.act_dot) < RTOL
        # the algebraic one's force, on jb, is MuJoCo's qfrc_actuator there
        h = nm.full_forcing(q[None], w[None], 0 * i[None], np.array([[0.0, u[1]]]),
                            dm.parameters)[0]
        data.ctrl[0] = 0.0
        data.act[:] = 0.0
        mujoco.mj_forward(model, data)
        jb = [c.joint for c in dm.coordinates].index("jb")
        applied = data.qfrc_passive - data.qfrc_bias
        f_dc0 = data.actuator_force[1] * model.actuator_gear[1, 0]
        expect = applied[model.joint("jb").dofadr[0]] + f_dc0
        assert h[jb] == pytest.approx(expect, rel=1e-12, abs=1e-15)
    dc = dm.actuators[0].motor
    assert _value(dc.k1, dm) == pytest.approx(3 * np.sqrt(0.04 * 0.09), rel=4e-16)
    assert _value(dc.La, dm) == pytest.approx(0.002, rel=4e-16)


def test_harness_dc_motor_form():
    """The harness's own DC motor (general, dyntype user, dynprm = (La, Ra, k1), fixed gain
    k2; harness/native/armature_current.c): the current is the
    activation, its rate (e - Ra i - k1 l')/La with e clamped, the torque gear k2 i. Checked
    against MuJoCo with the same rate as a Python callback."""
    spec = mujoco.MjSpec.from_string("""
    <mujoco model="harness_motor"><worldbody>
      <body name="a"><joint name="ja" type="hinge" axis="0 1 0"/>
        <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
        <body name="b" pos="0.2 0 0"><joint name="jb" type="hinge" axis="0 1 0"/>
          <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/></body></body>
    </worldbody>
    <equality><joint joint1="jb" joint2="ja" polycoef="0.1 2 0 0 0"/></equality>
    <actuator><general name="motor" joint="ja" gear="2" ctrlrange="-5 5"/></actuator></mujoco>""")
    act = spec.actuator("motor")
    act.dyntype = mujoco.mjtDyn.mjDYN_USER
    act.dynprm = [1.8e-4, 2.6, 0.53] + [0.0] * 7
    act.gainprm = [0.55] + [0.0] * 9
    act.actearly = 0
    model = spec.compile()
    dm = derive_mjcf(model)
    (info,) = dm.actuators
    assert info.kind == "harness-dcmotor" and info.current is not None

    def current_dot(m, d, k):
        e = min(max(d.ctrl[k], m.actuator_ctrlrange[k, 0]), m.actuator_ctrlrange[k, 1])
        La, Ra, k1 = m.actuator_dynprm[k, :3]
        return (e - Ra * d.act[0] - k1 * d.actuator_velocity[k]) / La

    data = mujoco.MjData(model)
    nm = dm.numeric()
    from harness import native
    mujoco.set_mjcb_act_dyn(current_dot)
    try:
        for u in (3.0, 7.5):       # 7.5 is clamped to 5 on both sides
            q, w, i = np.array([0.2, 0.5]), np.array([1.5, 3.0]), np.array([0.4])
            _mujoco_state(dm, model, data, q, w, i, [u])
            uc = dm.clamp_inputs([[u]])
            rate = nm.actuator_rates_full(q[None], w[None], i[None], uc, dm.parameters)[0]
            assert _rel(rate, data.act_dot) < RTOL
            h = nm.full_forcing(q[None], w[None], i[None], uc, dm.parameters)[0]
            dofs = [c.dofadr for c in dm.coordinates]
            assert _rel(h, (data.qfrc_passive - data.qfrc_bias + data.qfrc_actuator)[dofs]) < RTOL
    finally:       # give the process back the harness's C callback, if it had set it
        mujoco.set_mjcb_act_dyn(native._installed[1] if native._installed else None)


def test_numbers_reach_the_code_unchanged():
    dm = derive_mjcf(SPATIAL)
    s = dm.system
    exprs = [s.kinetic_energy, s.potential_energy, *s.constraints, *s.forces.values()]
    assert not set().union(*(e.atoms(sp.Float) for e in exprs))    # no Float to print
    values = {str(p.symbol): p.value for p in dm.parameter_info}
    model = load_model(SPATIAL)
    # the model's own numbers are parameters bit for bit
    assert values["damping_ja"] == model.dof_damping[model.joint("ja").dofadr[0]]
    # stiffness="2 0.5 0.1": the exact integer 2 is written as 2, the others as parameters
    assert "stiffness_ja" not in values
    assert values["stiffness2_ja"] == 0.5 and values["stiffness3_ja"] == 0.1
    assert values["springref_ja"] == model.qpos_spring[model.joint("ja").qposadr[0]]
    assert values["polycoef1_couple"] == 0.7
    assert list(dm.parameters) == [p.value for p in dm.parameter_info]


def test_symbol_names_are_sanitized():
    xml = """
    <mujoco><worldbody>
      <body name="a"><joint name="q" type="hinge" axis="0 1 0"/>
        <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
        <body name="b" pos="0.2 0 0"><joint name="sin" type="hinge" axis="0 1 0"/>
          <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/>
          <body name="c" pos="0.2 0 0"><joint name="_x.1" type="slide" axis="1 0 0"/>
            <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/>
            <body name="d" pos="0.2 0 0"><joint name="lambda" type="hinge" axis="0 1 0"/>
              <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/></body>
          </body></body></body>
    </worldbody>
    <equality><joint joint1="lambda" joint2="q"/></equality></mujoco>"""
    dm = derive_mjcf(xml)
    names = {j: str(s) for j, s in dm.joint_symbols.items()}
    assert names == {"q": "q_", "sin": "sin_", "_x.1": "x_1", "lambda": "lambda_"}
    for n in names.values():
        assert n.isidentifier() and not n.startswith("_")
    dm.numeric()       # the engine accepts them and generates code


# =====================================================================================
# 4. Unsupported elements: one line naming each
# =====================================================================================

LOOP_WITH = """
<mujoco model="loop"><worldbody>
  <body name="a"><joint name="ja" type="hinge" axis="0 1 0" {JA}/>
    <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
    <body name="b" pos="0.2 0 0"><joint name="jb" {JB}/>
      <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/>
      <site name="tip" pos="0.2 0 0"/></body></body>
  <body name="c" pos="0.3 0 0"><joint name="jc" type="hinge" axis="0 1 0"/>
    <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
    <geom name="cyl" type="cylinder" size="0.02 0.05" pos="0.1 0 0.1" contype="0" conaffinity="0"/>
    <site name="side" pos="0.1 0 0.15"/>
    <site name="ctip" pos="0.15 0 0"/></body>
</worldbody>
<equality><connect name="close" site1="tip" site2="ctip"/></equality>
{EXTRA}
</mujoco>"""


def _loop(ja="", jb='type="hinge" axis="0 1 0"', extra=""):
    return LOOP_WITH.replace("{JA}", ja).replace("{JB}", jb).replace("{EXTRA}", extra)


@pytest.mark.parametrize("xml, fragment", [
    (_loop(jb='type="ball"'), "joint 'jb' (index 1): a ball joint in the mechanism"),
    (_loop(extra='<tendon><spatial name="wrap" stiffness="10"><site site="tip"/>'
                 '<geom geom="cyl" sidesite="side"/><site site="ctip"/></spatial></tendon>'),
     "tendon 'wrap' (index 0): a path through mjWRAP_CYLINDER"),
    (_loop(extra='<actuator><muscle name="mu" joint="ja" lengthrange="-1 1"/>'
                 '</actuator>'),
     "actuator 'mu' (index 0): dyntype mjDYN_MUSCLE"),
    (_loop(extra='<actuator><motor name="push" site="tip"/></actuator>'),
     "actuator 'push' (index 0): transmission mjTRN_SITE"),
    (_loop(extra='<actuator><general name="late" joint="ja" nsample="4" delay="0.004"/>'
                 '</actuator>'), "actuator 'late' (index 0): delay=0.004 s"),
    (_loop(extra='<actuator><general name="buf" joint="ja" nsample="4"/></actuator>'),
     "actuator 'buf' (index 0): nsample=4 (a control history buffer)"),
    (_loop(extra='<actuator><general name="f0" joint="ja" dyntype="filter" dynprm="0"/>'
                 '</actuator>'), "actuator 'f0' (index 0): dyntype filter with time constant "
                                 "dynprm[0]=0.0 (must be > 0)"),
    (_loop(ja='damping="0.1 0.2 0"'), "joint 'ja' (index 0): damping with a quadratic term"),
])
def test_unsupported_elements_name_themselves_in_one_line(xml, fragment):
    with pytest.raises(UnsupportedModelError) as info:
        derive_mjcf(xml)
    message = str(info.value)
    assert fragment in message and "is not supported" in message and "\n" not in message


def test_joint_and_tendon_frictionloss_become_the_exact_models_dry_friction_rows():
    # No longer refused: each frictionloss is a dry-friction row of the exact model on
    # the joint's coordinate or the tendon's length, with MuJoCo's own bound.
    xml = _loop(ja='frictionloss="0.1"',
                extra='<tendon><fixed name="pair" frictionloss="0.3"><joint joint="ja" coef="1"/>'
                      '<joint joint="jb" coef="0.5"/></fixed></tendon>')
    dm = derive_mjcf(xml)
    by = {(f.kind, f.name): f for f in dm.frictions}
    assert set(by) == {("joint", "ja"), ("tendon", "pair")}
    assert by["joint", "ja"].bound == 0.1 and by["tendon", "pair"].bound == 0.3
    assert by["joint", "ja"].value == dm.joint_symbols["ja"]
    # The tendon's value is its length: coef-weighted joint coordinates (the coefficients
    # are parameters of the system, at the file's values).
    qa, qb = dm.joint_symbols["ja"], dm.joint_symbols["jb"]
    length = by["tendon", "pair"].value.subs(dict(zip(dm.system.parameters, dm.parameters)))
    assert sp.simplify(length - (qa + qb / 2)) == 0
    assert "dry friction on joint 'ja': frictionloss 0.1" in dm.report()
    # Disabled friction loss (or constraints) leaves no rows, as MuJoCo applies none.
    off = xml.replace("<worldbody>", '<option><flag frictionloss="disable"/></option><worldbody>', 1)
    assert derive_mjcf(off).frictions == ()


def test_flex_is_refused_in_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)      # MuJoCo logs the flex's compile warning to MUJOCO_LOG.TXT
    xml = """
    <mujoco model="flexy"><worldbody>
      <flexcomp name="sheet" type="grid" count="2 2 1" spacing="0.1 0.1 0.1" dim="2" mass="0.1"/>
      <body name="a"><joint name="ja" type="hinge" axis="0 1 0"/>
        <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/></body>
    </worldbody></mujoco>"""
    with pytest.raises(UnsupportedModelError) as info:
        derive_mjcf(xml)
    assert "flex 'sheet' (index 0): a flex" in str(info.value) and "\n" not in str(info.value)


def test_a_free_body_coupled_to_nothing_is_left_out_and_reported():
    xml = _loop().replace("</worldbody>", """<body name="box" pos="1 0 0.5"><freejoint name="free"/>
        <geom name="box" type="box" size="0.05 0.05 0.05" mass="0.2"/></body></worldbody>""")
    dm = derive_mjcf(xml)
    assert sorted(c.joint for c in dm.coordinates) == ["ja", "jb", "jc"]
    assert any("'box'" in e and "left out" in e for e in dm.excluded)
    # the mechanism's coordinates still map into MuJoCo's qpos (the free body at its qpos0)
    qpos, qvel = dm.to_mujoco(dm.reference.coordinates[None, :])
    assert qpos.shape == (1, 10) and qvel.shape == (1, 9)


# =====================================================================================
# 5. Redundant rows and condition (3)
# =====================================================================================

FOUR_BAR = """
<mujoco model="four_bar"><worldbody>
  <body name="crank"><joint name="crank" type="hinge" axis="0 1 0"/>
    <inertial pos="0.05 0 0" mass="0.2" diaginertia="1e-4 2e-4 1.5e-4"/>
    <body name="coupler" pos="0.1 0 0"><joint name="coupler" type="hinge" axis="0 1 0"/>
      <inertial pos="0.15 0 0" mass="0.3" diaginertia="3e-4 6e-4 3e-4"/>
      <site name="end" pos="0.3 0 0"/></body></body>
  <body name="rocker" pos="0.35 0 -0.2" euler="0 -1.3 0">
    <joint name="rocker" type="hinge" axis="0 1 0"/>
    <inertial pos="0.1 0 0" mass="0.2" diaginertia="2e-4 3e-4 2e-4"/>
    <body name="tip" pos="0.2 0 0"><joint name="slider" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/></body></body>
</worldbody>
<equality><connect name="pin" body1="coupler" body2="tip" anchor="0.3 0 0"/></equality>
<actuator><motor name="torque" joint="crank"/></actuator>
</mujoco>"""


def test_planar_loop_reports_its_redundant_row_and_satisfies_condition_3():
    dm = derive_mjcf(FOUR_BAR)
    (dropped,) = dm.dropped_rows
    assert (dropped.row.equality, dropped.row.label) == ("pin", "y")
    assert "zero" in dropped.reason or dropped.ratio <= dm.rank_tolerance
    assert dm.system.m == 2 and dm.system.n == 2
    # condition (3) at the reference, and the actuated crank kept independent
    assert dm.condition > 1e-3 and "crank" in dm.independent
    model = load_model(FOUR_BAR)
    nm = dm.numeric()
    J = nm.constraint_jacobian(dm.reference.coordinates[None, :], dm.parameters)[0]
    sv = np.linalg.svd(J[:, dm.system.n:], compute_uv=False)
    assert sv[-1] / sv[0] > 1e-3
    assert dm.reference.residual < 1e-15          # body form: satisfied at qpos0 by MuJoCo's
    assert model.nq == 4                          # compiler's second anchor


def test_a_choice_violating_condition_3_is_refused_naming_it():
    # At qpos0 the crank and the coupler are collinear (a toggle position): their columns
    # of dF/dq are parallel, so they cannot both be dependent there.
    dm = derive_mjcf(FOUR_BAR, independent=("crank", "slider"))
    assert dm.independent_choice == "user" and dm.condition > 1e-3
    with pytest.raises(IndependentChoiceError) as info:
        derive_mjcf(FOUR_BAR, independent=("rocker", "slider"))
    message = str(info.value)
    assert "independent=('rocker', 'slider')" in message and "condition (3) fails" in message
    assert "dependent (crank, coupler)" in message and "\n" not in message
    assert isinstance(info.value, ConstraintConditionError)
    with pytest.raises(IndependentChoiceError, match="3 names, but the model has 2"):
        derive_mjcf(FOUR_BAR, independent=("crank", "slider", "rocker"))
    with pytest.raises(ValueError, match="'nope' not coordinates"):
        derive_mjcf(FOUR_BAR, independent=("crank", "nope"))


def test_rank_tolerance_decides_nearly_planar_rows():
    # Tilt the rocker by 1e-6 rad about x: the pin's y row is no longer exactly zero. At
    # the default (round-off) tolerance it is kept, a third constraint row; with
    # rank_tol=1e-4 it is dropped, and its pivot ratio says how nearly redundant it was.
    tilted = FOUR_BAR.replace('euler="0 -1.3 0"', 'euler="1e-6 -1.3 0"')
    dm = derive_mjcf(tilted)
    assert dm.system.m == 3 and not dm.dropped_rows
    dm = derive_mjcf(tilted, rank_tol=1e-4)
    (dropped,) = dm.dropped_rows
    assert dropped.row.label == "y" and 0 < dropped.ratio < 1e-4 and dm.system.m == 2


# =====================================================================================
# 6. MuJoCo Menagerie models (mjcf/menagerie/, meshes stripped)
# =====================================================================================

MENAGERIE_MODELS = {
    "robotiq_2f85": ("2f85.xml", "2f85.original.xml"),
    "ufactory_xarm7": ("hand.xml", "hand.original.xml"),
}


@pytest.mark.parametrize("name", sorted(MENAGERIE_MODELS))
def test_menagerie_copy_keeps_license_and_explicit_inertias(name):
    folder = MENAGERIE / name
    copy, original = MENAGERIE_MODELS[name]
    for required in ("LICENSE", "README.md", copy, original):
        assert (folder / required).is_file(), required
    readme = (folder / "README.md").read_text()
    assert re.search(r"\b[0-9a-f]{40}\b", readme)      # the source commit
    # Every body that moves on a joint has an explicit <inertial> in the original, so
    # stripping the meshes leaves its mass and inertia as they were.
    root = ET.parse(folder / original).getroot()
    for body in root.iter("body"):
        if body.find("joint") is not None:
            assert body.find("inertial") is not None, body.get("name")
    stripped = mujoco.MjModel.from_xml_path(str(folder / copy))
    assert stripped.nmesh == 0
    for body in root.iter("body"):
        inertial = body.find("inertial")
        if inertial is not None:
            assert stripped.body(body.get("name")).mass[0] == float(inertial.get("mass"))


def test_the_xarm_hand_with_friction_is_the_stripped_copy_with_the_originals_frictionloss():
    # hand_friction.xml = hand.xml + the original's frictionloss="1" on the joint default:
    # compiled, the two differ in dof_frictionloss alone, which is the original's.
    folder = MENAGERIE / "ufactory_xarm7"
    plain = mujoco.MjModel.from_xml_path(str(folder / "hand.xml"))
    fric = mujoco.MjModel.from_xml_path(str(folder / "hand_friction.xml"))
    root = ET.parse(folder / "hand.original.xml").getroot()
    original = [j for j in root.iter("joint") if j.get("frictionloss") is not None]
    assert [j.get("frictionloss") for j in original] == ["1"]
    np.testing.assert_array_equal(fric.dof_frictionloss, np.ones(plain.nv))
    for name in ("dof_armature", "dof_damping", "jnt_range", "jnt_stiffness", "body_mass",
                 "body_inertia", "eq_data", "actuator_gainprm", "actuator_biasprm"):
        np.testing.assert_array_equal(getattr(fric, name), getattr(plain, name), err_msg=name)
    dm = derive_mjcf(folder / "hand_friction.xml")
    assert sorted((f.kind, f.name, f.bound) for f in dm.frictions) == sorted(
        ("joint", c.joint, 1.0) for c in dm.coordinates)


@pytest.mark.parametrize("name", sorted(MENAGERIE_MODELS))
def test_menagerie_model_derives_and_matches_mujoco_mass_matrix(name):
    path = MENAGERIE / name / MENAGERIE_MODELS[name][0]
    dm = derive_mjcf(path)
    model = load_model(path)
    data = mujoco.MjData(model)
    nm = dm.numeric()
    # assembled configurations near the reference, inside the joint ranges
    rng = np.random.default_rng(4)
    n = dm.system.n
    q0 = np.tile(dm.reference.coordinates, (4, 1))
    q0[:, :n] += rng.uniform(0.05, 0.3, (4, n))
    q, residual = nm.close_constraints(q0, dm.parameters)
    assert residual.max() < 1e-14
    dofs = [c.dofadr for c in dm.coordinates]
    for k in range(4):
        data.qpos[:] = dm.to_mujoco(q[k:k + 1])[0][0]
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        assert _rel(nm.full_mass(q[k:k + 1], dm.parameters)[0], M[np.ix_(dofs, dofs)]) < RTOL
        # the loops are closed in MuJoCo's kinematics too
        eq = [r for r in range(data.nefc)
              if data.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY]
        assert np.abs(data.efc_pos[eq]).max() < 1e-12
    # what the harness must watch: every joint is limited; the actuator's forcerange is
    # clamped in the exact model (and reported when active)
    assert {lim.name for lim in dm.limits} == {c.joint for c in dm.coordinates}
    assert [f.kind for f in dm.force_limits] == ["actuator"]
    assert dm.contacts.enabled and dm.contacts.candidate_pairs


# =====================================================================================
# 7. The trigonometric polynomials
# =====================================================================================

def test_rotations_about_one_axis_compose_their_angles():
    """A vector turned about one (tilted) axis by two hinges in turn is turned by the sum
    of their angles: the cross terms (frequencies +-(1, 0), +-(0, 1), +-(1, -1)) cancel
    at round-off and are pruned, leaving only the part along the axis and the
    frequencies +-(1, 1), and the values are Rodrigues' formula with numpy's cos/sin of
    the sum. Tolerance: both sides take a handful of operations on O(1) numbers, so they
    agree to a few ulp (measured 2e-16); 1e-14 leaves a margin of ~50."""
    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    v0 = rng.normal(size=3)
    v = vec.rotate(vec.rotate(vec.const(v0), axis, 1, 1.0), axis, BASE, 1.0)
    both = 1 + BASE                     # frequency 1 in each of the two hinges
    for component in v:
        assert set(component.terms) == {(0, 0), (both, 0), (-both, 0)}
    phi = rng.uniform(-np.pi, np.pi, (16, 2))
    angle = phi.sum(axis=1)[:, None]
    expect = (v0 * np.cos(angle) + np.cross(axis, v0) * np.sin(angle)
              + axis * (axis @ v0) * (1 - np.cos(angle)))
    no_slides = np.zeros((16, 0))
    for k in range(3):
        assert np.abs(v[k].evaluate(phi, no_slides) - expect[:, k]).max() < 1e-14


def test_trig_poly_gradient_against_central_differences():
    """f = x(phi) s + y(phi) s^2 / 2 (x, y of a vector turned by two hinges, s a slide):
    the exact gradient against central differences with step h = 1e-5. Their error is
    h^2/6 |f'''| plus the rounding of f, eps |f| / h, each below 1e-10 for an f whose
    derivatives are O(1..10) (measured 2e-11); 1e-8 leaves a margin of 100 or more and
    still sees any wrong factor of a frequency or an exponent (an O(1) error)."""
    rng = np.random.default_rng(4)
    tilted = rng.normal(size=3)
    tilted /= np.linalg.norm(tilted)
    v = vec.rotate(vec.rotate(vec.const(rng.normal(size=3)), tilted, 1, 1.0),
                   np.array([0.0, 1.0, 0.0]), BASE, -1.0)
    f = (TrigPoly().accumulate_product(v[0], TrigPoly.constant(1.0).shifted(0, 1))
         .accumulate_product(v[1], TrigPoly.constant(0.5).shifted(0, 2)).prune())
    h = 1e-5
    for _ in range(4):
        point = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-1.5, 1.5, 1)])
        exact = np.concatenate(f.gradient(point[:2], point[2:]))
        for k in range(3):
            up, down = point + h * np.eye(3)[k], point - h * np.eye(3)[k]
            fd = (f.evaluate(up[None, :2], up[None, 2:])[0]
                  - f.evaluate(down[None, :2], down[None, 2:])[0]) / (2 * h)
            assert abs(fd - exact[k]) < 1e-8, (k, fd, exact[k])


# =====================================================================================
# The cold derivation of a 12-joint, 2-loop model
# =====================================================================================

def twelve_joint_two_loop_xml() -> str:
    """A synthetic planar mechanism: 11 hinges and a slide in three chains, two loops
    closed by body-form 3-D connects, springs, damping, gravity, a spatial tendon spring,
    a motor and the harness's DC motor form."""
    def chain(prefix, base, links, slide_after=None, extra=""):
        xml, close = "", ""
        for k, (length, angle) in enumerate(links):
            pos = base if k == 0 else f"{links[k - 1][0]} 0 0"
            xml += (f'<body name="{prefix}{k + 1}" pos="{pos}" euler="0 {angle} 0">'
                    f'<joint name="{prefix}{k + 1}" type="hinge" axis="0 -1 0" damping="0.01"/>'
                    f'<inertial pos="{length / 2} 0 0.01" mass="{0.1 + 0.05 * k}" '
                    f'diaginertia="1e-4 {2e-4 + 1e-5 * k} 1.5e-4"/>')
            if k == 1:
                xml += f'<site name="{prefix}mid" pos="0.1 0 0.02"/>'
            close += "</body>"
        if slide_after is not None:
            xml += (f'<body name="{prefix}s" pos="{links[-1][0]} 0 0"><joint name="{prefix}s" '
                    'type="slide" axis="1 0 0" stiffness="50" springref="0.01"/>'
                    '<inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/></body>')
        return xml + extra + close
    a = chain("a", "0 0 0", [(0.2, 0.3), (0.25, -0.2), (0.2, 0.4), (0.15, -0.5)], slide_after=True)
    b = chain("b", "0.6 0 0", [(0.2, 1.2), (0.25, 0.9), (0.2, 0.7)],
              extra='<site name="btip" pos="0.2 0 0"/>')
    c = chain("c", "-0.3 0 0", [(0.2, 0.9), (0.2, -0.3), (0.15, -0.6), (0.1, -0.8)])
    return f"""<mujoco model="twelve">
  <option gravity="0 0 -9.81"/>
  <worldbody><site name="ground" pos="0.2 0 0.4"/>{a}{b}{c}</worldbody>
  <tendon><spatial name="spring" stiffness="20" springlength="0.3">
    <site site="ground"/><site site="btip"/></spatial></tendon>
  <equality><connect name="loop_ab" body1="as" body2="b3" anchor="0.05 0 0"/>
            <connect name="loop_ca" body1="c4" body2="a2" anchor="0.1 0 0"/></equality>
  <actuator><motor name="drive" joint="a1"/>
    <general name="dc" joint="c1" dyntype="user" dynprm="1.8e-4 2.6 0.5" gainprm="0.5"
             ctrlrange="-10 10"/></actuator>
</mujoco>"""


def test_twelve_joint_model_structure():
    dm = derive_mjcf(twelve_joint_two_loop_xml())
    assert len(dm.coordinates) == 12 and dm.system.m == 4 and dm.system.n == 8
    assert [d.row.label for d in dm.dropped_rows] == ["y", "y"]
    assert dm.reference.residual < 1e-15 and dm.system.shulgin == "projected"
    assert {a.kind for a in dm.actuators} == {"affine", "harness-dcmotor"}


_COLD = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    t0 = time.perf_counter()
    from reduced_model.mjcf import derive_mjcf
    t1 = time.perf_counter()
    dm = derive_mjcf(Path(sys.argv[1]).read_text())
    t2 = time.perf_counter()
    dm.numeric()
    t3 = time.perf_counter()
    print(t1 - t0, t2 - t1, t3 - t2)
""")


@pytest.mark.slow
def test_twelve_joint_two_loop_model_derives_and_generates_cold_within_60_s(tmp_path):
    """Slow tier (~15-20 s): a new interpreter with an empty code cache derives the model
    and generates and compiles the engine's code (NumericModel) from nothing, which the
    quick tier's warm cache never does."""
    env = dict(os.environ, REDUCED_MODEL_CACHE=str(tmp_path / "cache"))
    xml = tmp_path / "twelve.xml"
    xml.write_text(twelve_joint_two_loop_xml())
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _COLD, str(xml)],
                         env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    wall = time.perf_counter() - start
    imports, derive, generate = (float(x) for x in out.stdout.split())
    print(f"cold: imports {imports:.1f} s, derivation {derive:.2f} s, code generation "
          f"{generate:.1f} s, process {wall:.1f} s")
    assert derive + generate < 60.0
