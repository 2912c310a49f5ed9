"""Force clamps in the exact model, as MuJoCo clamps them (issue 34, point 1).

MuJoCo's ``mj_fwdActuation`` clamps each actuator's force to its ``forcerange``, then
scales the actuator forces on a tendon by bound / total where their total leaves the
tendon's ``actuatorfrcrange``, then clamps the sum of the actuators' generalized forces
on a joint to the joint's ``actuatorfrcrange`` (``qfrc_actuator``; actuator damping is
passive, outside it). The derived model does the same (``Min``/``Max`` in its forces,
rendered as exact selections), and its integration locates every crossing of a clamp's
kink (reduced_model.integrators.located_step), so RK4 keeps its order through it.

Independent references: MuJoCo's ``actuator_force``/``qfrc_actuator`` at random states
(1e-12 relative: round-off of O(1) sums with a margin of ~100, as in
tests/test_mjcf_import.py), and the closed form of a saturating servo (a parabola while
the force is saturated, a harmonic motion while it is not, joined where |kp x| = F).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import sympy as sp
from helpers.cli import run_cli

from reduced_model.mjcf import derive_mjcf, load_model
from reduced_model.simulation import FormRunner

ROOT = Path(__file__).resolve().parent.parent
SERVO = ROOT / "mjcf" / "examples" / "clamped_servo.xml"
#: Round-off with a margin of ~100 (tests/test_mjcf_import.py).
RTOL = 1e-12

#: A four-bar-like loop carrying every clamp: a motor and a position servo with their own
#: forcerange on joint ja, whose actuatorfrcrange clamps their sum; two actuators on the
#: fixed tendon t, whose actuatorfrcrange scales them; gravity and a kv term (the
#: position servo's velocity bias, inside its clamp).
CLAMPS = """
<mujoco model="clamps"><option gravity="0 0 -9.81"/><worldbody>
  <body name="a"><joint name="ja" type="hinge" axis="0 1 0" actuatorfrcrange="-0.7 0.9"/>
    <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
    <body name="b" pos="0.2 0 0"><joint name="jb" type="hinge" axis="0 1 0"/>
      <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/>
      <site name="tip" pos="0.2 0 0"/></body></body>
  <body name="c" pos="0.3 0 0"><joint name="jc" type="hinge" axis="0 1 0"/>
    <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
    <site name="ctip" pos="0.15 0 0"/></body>
</worldbody>
<tendon><fixed name="t" actuatorfrcrange="-0.5 0.6">
  <joint joint="jb" coef="1"/><joint joint="jc" coef="-2"/></fixed></tendon>
<equality><connect name="close" site1="tip" site2="ctip"/></equality>
<actuator><motor name="m1" joint="ja" gear="2" forcerange="-0.4 0.4"/>
  <position name="p1" joint="ja" kp="3" gear="1.5" kv="0.2" forcerange="-1 1.3"/>
  <motor name="t1" tendon="t" gear="3"/>
  <position name="t2" tendon="t" kp="2" gear="0.5"/></actuator></mujoco>"""


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(a).max(), np.abs(b).max(), 1e-300))


def _set(dm, model, data, q, w, u):
    qpos, qvel = dm.to_mujoco(q[None, :], w[None, :])
    data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
    for k, a in enumerate(dm.actuators):
        data.ctrl[a.ctrladr] = u[k]
    mujoco.mj_forward(model, data)


@pytest.fixture(scope="module")
def clamps():
    return derive_mjcf(CLAMPS)


def test_every_clamp_equals_mujocos_at_random_states(clamps):
    """The forces, with every clamp, equal MuJoCo's qfrc_passive - qfrc_bias +
    qfrc_actuator to round-off, and each actuator's clamped force MuJoCo's actuator_force;
    each clamp is active at some states and not at others (both branches are checked)."""
    dm = clamps
    assert [(f.kind, f.name, f.range) for f in dm.force_limits] == [
        ("actuator", "m1", (-0.4, 0.4)), ("actuator", "p1", (-1.0, 1.3)),
        ("joint", "ja", (-0.7, 0.9)), ("tendon", "t", (-0.5, 0.6))]
    model = load_model(CLAMPS)
    data = mujoco.MjData(model)
    nm = dm.numeric()
    # Two kinks per clamp (each end), every one located in a run: Max/Min of the two
    # actuators' forces, of the tendon's total (its scale) and of the joint's sum.
    assert len(nm.kinks) == 8
    args = [c.symbol for c in dm.coordinates] + [c.velocity for c in dm.coordinates] + list(
        dm.system.inputs)
    values = dict(zip(dm.system.parameters, dm.parameters))
    unclamped = {f.name: sp.lambdify(args, f.value.subs(values), "math")
                 for f in dm.force_limits}
    rng = np.random.default_rng(7)
    N = len(dm.coordinates)
    dofs = [c.dofadr for c in dm.coordinates]
    active = {f.name: 0 for f in dm.force_limits}
    worst = 0.0
    samples = 60
    for _ in range(samples):
        q = dm.reference.coordinates + rng.uniform(-0.6, 0.6, N)
        w = rng.uniform(-2.0, 2.0, N)
        u = rng.uniform(-1.5, 1.5, len(dm.system.inputs))
        _set(dm, model, data, q, w, u)
        h = nm.full_forcing(q[None], w[None], np.zeros((1, 0)), u[None], dm.parameters)[0]
        worst = max(worst, _rel(h, (data.qfrc_passive - data.qfrc_bias
                                    + data.qfrc_actuator)[dofs]))
        for f in dm.force_limits:
            value = unclamped[f.name](*q, *w, *u)
            active[f.name] += not f.range[0] <= value <= f.range[1]
            if f.kind == "actuator":
                # the actuator's own clamp (neither is on the limited tendon)
                assert abs(np.clip(value, *f.range) - data.actuator_force[
                    dm.actuators[[a.name for a in dm.actuators].index(f.name)].actuator_id]
                    ) <= RTOL * max(1.0, abs(value))
    assert worst < RTOL, worst
    for name, count in active.items():
        assert 5 <= count <= samples - 5, (name, count)


@pytest.mark.parametrize("rng_", ["0 0.6", "-0.5 0"])
def test_a_tendon_actuatorfrcrange_with_a_zero_end_scales_as_mujoco(rng_):
    """MuJoCo compiles a tendon's actuatorfrcrange with a zero end and scales its
    actuator forces by 0 / total beyond it (to zero), unchanged on the range's side: the
    exact model's selection (Step) gives MuJoCo's forces to round-off (both sides of the
    zero end sampled) and adds its switching function to the kinks located in a run."""
    xml = CLAMPS.replace('actuatorfrcrange="-0.5 0.6"', f'actuatorfrcrange="{rng_}"')
    model = load_model(xml)
    assert tuple(model.tendon_actfrcrange[0]) == tuple(float(x) for x in rng_.split())
    dm = derive_mjcf(xml)
    nm = dm.numeric()
    assert len(nm.kinks) == 8      # still two per clamp: the zero end's is the total
    data = mujoco.MjData(model)
    limit = next(f for f in dm.force_limits if f.kind == "tendon")
    args = [c.symbol for c in dm.coordinates] + [c.velocity for c in dm.coordinates] + list(
        dm.system.inputs)
    total = sp.lambdify(args, limit.value.subs(dict(zip(dm.system.parameters, dm.parameters))),
                        "math")
    rng = np.random.default_rng(7)
    N = len(dm.coordinates)
    dofs = [c.dofadr for c in dm.coordinates]
    worst, beyond, samples = 0.0, 0, 60
    for _ in range(samples):
        q = dm.reference.coordinates + rng.uniform(-0.6, 0.6, N)
        w = rng.uniform(-2.0, 2.0, N)
        u = rng.uniform(-1.5, 1.5, len(dm.system.inputs))
        _set(dm, model, data, q, w, u)
        h = nm.full_forcing(q[None], w[None], np.zeros((1, 0)), u[None], dm.parameters)[0]
        worst = max(worst, _rel(h, (data.qfrc_passive - data.qfrc_bias
                                    + data.qfrc_actuator)[dofs]))
        value = total(*q, *w, *u)
        beyond += not limit.range[0] <= value <= limit.range[1]
    # round-off of the same sums (the selection picks MuJoCo's branch exactly)
    assert worst < RTOL, worst
    assert 5 <= beyond <= samples - 5, beyond


def test_a_joints_actuatorgravcomp_is_clamped_with_its_actuators():
    """MuJoCo adds the gravity compensation of a joint with actuatorgravcomp to its
    qfrc_actuator before the joint's actuatorfrcrange clamps it: the exact model's forces
    (that compensation in the clamped sum, out of the passive part) equal MuJoCo's to
    round-off, with the joint's clamp active at some of the states and not at others
    (before, the compensation stayed unclamped in the potential: 0.34 relative error)."""
    xml = CLAMPS.replace('actuatorfrcrange="-0.7 0.9"/>',
                         'actuatorfrcrange="-0.7 0.9" actuatorgravcomp="true"/>').replace(
                         '<body name="a">', '<body name="a" gravcomp="1">')
    model = load_model(xml)
    assert model.jnt_actgravcomp[0] and model.body_gravcomp[1] == 1.0
    dm = derive_mjcf(xml)
    nm = dm.numeric()
    data = mujoco.MjData(model)
    limit = next(f for f in dm.force_limits if f.kind == "joint")
    args = [c.symbol for c in dm.coordinates] + [c.velocity for c in dm.coordinates] + list(
        dm.system.inputs)
    total = sp.lambdify(args, limit.value.subs(dict(zip(dm.system.parameters, dm.parameters))),
                        "math")
    rng = np.random.default_rng(7)
    N = len(dm.coordinates)
    dofs = [c.dofadr for c in dm.coordinates]
    worst, beyond, samples = 0.0, 0, 60
    for _ in range(samples):
        q = dm.reference.coordinates + rng.uniform(-0.6, 0.6, N)
        w = rng.uniform(-2.0, 2.0, N)
        u = rng.uniform(-1.5, 1.5, len(dm.system.inputs))
        _set(dm, model, data, q, w, u)
        h = nm.full_forcing(q[None], w[None], np.zeros((1, 0)), u[None], dm.parameters)[0]
        worst = max(worst, _rel(h, (data.qfrc_passive - data.qfrc_bias
                                    + data.qfrc_actuator)[dofs]))
        # the clamped sum as MuJoCo's: qfrc_actuator at ja is it, clipped
        value = total(*q, *w, *u)
        ja = dofs[[c.joint for c in dm.coordinates].index("ja")]
        assert abs(np.clip(value, *limit.range) - data.qfrc_actuator[ja]) <= RTOL * max(
            1.0, abs(value))
        beyond += not limit.range[0] <= value <= limit.range[1]
    assert worst < RTOL, worst
    assert 5 <= beyond <= samples - 5, beyond


#: One slide driven by a motor (gear 2) and a position servo (kp 3), the joint's
#: actuatorfrcrange [-0.7, 0.9] clamping their sum; a twin slide tied to it by a joint
#: equality (the model's constraint row). No gravity.
TWO_ON_ONE = """
<mujoco model="two_on_one"><option gravity="0 0 0"/><worldbody>
  <body><joint name="x" type="slide" axis="1 0 0" actuatorfrcrange="-0.7 0.9"/>
    <inertial pos="0 0 0" mass="0.6" diaginertia="1e-3 1e-3 1e-3"/></body>
  <body pos="0 0.5 0"><joint name="y" type="slide" axis="1 0 0"/>
    <inertial pos="0 0 0" mass="0.4" diaginertia="1e-3 1e-3 1e-3"/></body></worldbody>
<equality><joint joint1="y" joint2="x" polycoef="0 1 0 0 0"/></equality>
<actuator><motor name="m" joint="x" gear="2"/><position name="p" joint="x" kp="3"/></actuator>
</mujoco>"""


@pytest.mark.parametrize("u_m, u_p, x", [(0.1, 0.0, 0.05), (0.4, 0.2, 0.0), (-0.3, -0.2, 0.1),
                                         (0.2, 0.1, 0.1)])
def test_a_joints_actuatorfrcrange_clamps_the_sum_of_two_actuators(u_m, u_p, x):
    """At rest: the generalized force on x is clip(2 u_m + 3 (u_p - x), -0.7, 0.9) (by
    hand), MuJoCo's qfrc_actuator, and the derived model's force."""
    dm = derive_mjcf(TWO_ON_ONE)
    model = load_model(TWO_ON_ONE)
    data = mujoco.MjData(model)
    q = np.full(len(dm.coordinates), x)          # y = x: the tie holds
    u = np.array([u_m if a.name == "m" else u_p for a in dm.actuators])
    _set(dm, model, data, q, 0 * q, u)
    by_hand = float(np.clip(2 * u_m + 3 * (u_p - x), -0.7, 0.9))
    k = [c.joint for c in dm.coordinates].index("x")
    assert abs(data.qfrc_actuator[dm.coordinates[k].dofadr] - by_hand) <= 1e-15
    h = dm.numeric().full_forcing(q[None], 0 * q[None], np.zeros((1, 0)), u[None],
                                  dm.parameters)[0]
    assert abs(h[k] - by_hand) <= 1e-15
    assert abs(h[1 - k]) == 0.0


#: TWO_ON_ONE with its actuators on a fixed tendon over x instead (the motor gear 2, the
#: servo kp 3, gear 0.5), the tendon's actuatorfrcrange [-0.5, 0.6] scaling them.
TENDON_ON_ONE = TWO_ON_ONE.replace(' actuatorfrcrange="-0.7 0.9"', '').replace(
    '<actuator><motor name="m" joint="x" gear="2"/><position name="p" joint="x" kp="3"/>'
    '</actuator>',
    '<tendon><fixed name="t" actuatorfrcrange="-0.5 0.6"><joint joint="x" coef="1"/></fixed>'
    '</tendon><actuator><motor name="m" tendon="t" gear="2"/>'
    '<position name="p" tendon="t" kp="3" gear="0.5"/></actuator>')


@pytest.mark.parametrize("xml, u, start", [
    # the joint's sum 2 u_m + 3 (u_p - x) = -3 x from x = 0.5 at rest: below -0.7, then
    # through the range and above 0.9 within 2 s (omega = 1.73 rad/s)
    (TWO_ON_ONE, {"m": 0.0, "p": 0.0}, (0.5, 0.0)),
    # the tendon's total 0.1 - 1.5 x from x = 0.6 at -1 m/s: scaled (below -0.5), then
    # through the range and above 0.6
    (TENDON_ON_ONE, {"m": 0.1, "p": 0.0}, (0.6, -1.0))], ids=["joint", "tendon"])
def test_a_run_through_a_joint_or_tendon_clamp_keeps_fourth_order(xml, u, start):
    """A run crossing each kink of a joint's actuatorfrcrange (or of a tendon's scaling)
    once: with the crossings located, RK4 converges to a fine run (h / 64) at order 4
    (measured at h = 10, 5, 2.5 ms: joint 5.2e-10, 3.3e-11, 2.1e-12; tendon 1.9e-10,
    1.2e-11, 7.8e-13; orders 3.95-4.01); without, the kink's O(h^2) local error stays
    (joint 1.6e-7, tendon 6.7e-8 at 2.5 ms)."""
    dm = derive_mjcf(xml)
    nm = dm.numeric()
    assert len(nm.kinks) == 2
    run = FormRunner(nm, dm.parameters)
    U = np.array([[u[a.name] for a in dm.actuators]])
    x0, v0 = start

    def go(substeps, locate=True):
        kinks = nm.kinks
        if not locate:
            nm.kinks = []
        try:
            return run.simulate(np.array([[x0, x0, v0]]), lambda t, z: np.repeat(U, len(z), 0),
                                duration=2.0, control_period=0.02, substeps=substeps,
                                sample_period=0.02, scheme="rk4").z[0]
        finally:
            nm.kinks = kinks
    ref = go(128)
    g = run.switching(ref, np.repeat(U, len(ref), 0))
    # each kink crossed once (its switching function changes sign once)
    assert np.count_nonzero(np.diff(np.sign(g), axis=0), axis=0).tolist() == [1, 1]
    errors = np.array([np.abs(go(k) - ref).max() for k in (2, 4, 8)])
    orders = np.log2(errors[:-1] / errors[1:])
    # RK4's order 4 (the reference's own error, C (h/64)^4, is below 1e-16)
    assert np.all(orders > 3.5), (errors, orders)
    # the unlocated kink's O(h^2) local error, 1e4 times the located run's at 2.5 ms
    assert np.abs(go(8, locate=False) - ref).max() > 1e3 * errors[-1], errors


def test_the_renderings_of_a_clamp_agree_bit_for_bit_and_its_complex_step_is_one_sided(clamps):
    """numba's per-row and NumPy's per-column renderings select the same operand of every
    clamp (bit for bit); a complex step through a clamp carries the derivative of the
    branch it selects: d(force)/d(bound) is 1 where the bound holds the force, 0 where it
    does not."""
    from reduced_model.fast_kernels import kernels_for
    dm = clamps
    nm = dm.numeric()
    rng = np.random.default_rng(3)
    N, n = len(dm.coordinates), dm.system.n
    q = dm.reference.coordinates + rng.uniform(-0.5, 0.5, (64, N))
    q, _ = nm.close_constraints(q, dm.parameters)
    z = np.concatenate([q, rng.uniform(-2, 2, (64, n))], axis=1)
    u = rng.uniform(-1.5, 1.5, (64, len(dm.system.inputs)))
    a = nm.redundant_rhs(z, u, dm.parameters)
    kern = kernels_for(dm.system, nm.state_order)
    if kern is not None:
        out = np.empty_like(z)
        kern.redundant_rhs(z, u, dm.parameters, out)
        assert np.array_equal(out, a)
        zm = nm.to_multiplier_state(z, dm.parameters)
        om = np.empty_like(zm)
        kern.multiplier_rhs(zm, u, dm.parameters, om)
        assert np.array_equal(om, nm.multiplier_rhs(zm, u, dm.parameters))
    # The servo: I x'' = clip(kp (u - x), -F, F), I = 1 kg; d x''/dx by a complex step.
    sd = derive_mjcf(SERVO, reference="away")
    snm = sd.numeric()
    order = [str(s) for s in snm.state_order]
    kx, k_acc = order.index("x_"), order.index("x__dot")
    for x, expect in ((-0.1, 0.0), (0.01, -40.0), (0.1, 0.0)):
        zs = np.array([[x, x, 0.0]], dtype=complex)
        zs[0, kx] += 1e-20j
        r = snm.redundant_rhs(zs, np.zeros((1, 1), dtype=complex), sd.parameters)
        # held at +-F beyond |x| = 0.025 m: no slope; inside, -kp/I
        assert r[0, k_acc].imag / 1e-20 == pytest.approx(expect, abs=1e-12), x
        assert r[0, k_acc].real == pytest.approx(float(np.clip(-40 * x, -1, 1)), rel=1e-15)
        ck = kernels_for(sd.system, snm.state_order, True)
        if ck is not None:
            # numba's complex rendering compares the real parts too: the same selection
            out = np.empty_like(zs)
            ck.redundant_rhs(zs, np.zeros((1, 1), dtype=complex),
                             sd.parameters.astype(complex), out)
            assert np.array_equal(out, r)
    # On the kink (kp x = F exactly) the selection takes one branch whole: the slope is
    # one of the two one-sided slopes, never a mixture (measured: the linear one).
    zs = np.array([[0.025, 0.025, 0.0]], dtype=complex)
    zs[0, kx] += 1e-20j
    r = snm.redundant_rhs(zs, np.zeros((1, 1), dtype=complex), sd.parameters)
    assert r[0, k_acc].imag / 1e-20 in (0.0, pytest.approx(-40.0, rel=1e-12))


def servo_closed_form(x0, v0, I, kp, F, times):
    """(x, v) at `times` of I x'' = clip(-kp x, -F, F) from (x0, v0) at t = 0, in closed
    form: a parabola while |kp x| > F (acceleration -+F/I), a harmonic motion
    (omega = sqrt(kp/I)) while |kp x| <= F, each phase ended at its exact crossing of
    |x| = F/kp (a quadratic's root, an arccos)."""
    c, w, acc = F / kp, np.sqrt(kp / I), F / I
    out = np.empty((len(times), 2))
    t, x, v, k = 0.0, x0, v0, 0
    while k < len(times):
        if x > c or (x == c and v > 0):            # held at -F until x = c again
            tau = (v + np.sqrt(v * v + 2 * acc * (x - c))) / acc

            def at(T, x=x, v=v):
                return x + v * T - acc * T * T / 2, v - acc * T
        elif x < -c or (x == -c and v < 0):        # held at +F until x = -c again
            tau = (-v + np.sqrt(v * v + 2 * acc * (-c - x))) / acc

            def at(T, x=x, v=v):
                return x + v * T + acc * T * T / 2, v + acc * T
        else:                                      # linear: x = A cos(w T - phi)
            A, phi = np.hypot(x, v / w), np.arctan2(v / w, x)
            tau = np.inf
            if A > c:
                for base in (np.arccos(c / A), np.arccos(-c / A)):
                    for th in (base, -base):
                        for m in range(-2, 4):
                            T = (th + 2 * np.pi * m + phi) / w
                            xe, ve = A * np.cos(w * T - phi), -A * w * np.sin(w * T - phi)
                            if 1e-12 < T < tau and xe * ve > 0:   # leaving the band
                                tau = T

            def at(T, x=x, v=v):
                return (x * np.cos(w * T) + v / w * np.sin(w * T),
                        -x * w * np.sin(w * T) + v * np.cos(w * T))
        while k < len(times) and times[k] <= t + tau:
            out[k] = at(times[k] - t)
            k += 1
        if not np.isfinite(tau):
            break
        x, v = at(tau)
        x, t = np.copysign(c, x), t + tau           # on the boundary, exactly
    return out


#: The servo's numbers (mjcf/examples/clamped_servo.xml): 1 kg, kp = 40 N/m, F = 1 N,
#: from x = 0.1 m at rest; over 2 s it saturates, swings and saturates again (four
#: crossings of |x| = 0.025 m).
X0, MASS, KP, F = 0.1, 1.0, 40.0, 1.0
PERIOD, DURATION = 0.02, 2.0


def _exact_servo(substeps, locate=True, control_period=PERIOD):
    dm = derive_mjcf(SERVO, reference="away")
    nm = dm.numeric()
    kinks = nm.kinks
    if not locate:
        nm.kinks = []
    try:
        run = FormRunner(nm, dm.parameters)
        res = run.simulate(np.array([[X0, X0, 0.0]]), lambda t, z: np.zeros((len(z), 1)),
                           duration=DURATION, control_period=control_period,
                           substeps=substeps, sample_period=control_period, scheme="rk4")
    finally:
        nm.kinks = kinks
    order = [str(s) for s in nm.state_order]
    return res.t, res.z[0][:, [order.index("x_"), order.index("x__dot")]]


def test_exact_servo_through_its_clamp_equals_the_closed_form_at_fourth_order():
    """With the crossings located, RK4 through the clamp converges to the closed form at
    order 4 (max |x error| 1.4e-7, 1.1e-8, 7.3e-10, 4.7e-11, 3.0e-12, 1.9e-13 m at h = 20,
    10, 5, 2.5, 1.25, 0.625 ms: orders 3.68, 3.88, 3.94, 3.98, 4.00); without, a step
    straddling the kink leaves an O(h^2) local error whose coefficient depends on where
    the kink falls in the step (2.4e-4 ... 5.8e-8 m, orders 3.89, 0.83, 6.37, -0.29,
    1.19): at 1.25 ms 1.3e-7 m, 4e4 times the located run's."""
    t, _ = _exact_servo(1)
    ref = servo_closed_form(X0, 0.0, MASS, KP, F, t)
    crossings = np.count_nonzero(np.diff(np.abs(KP * ref[:, 0]) > F))
    assert crossings == 4
    errors = [np.abs(_exact_servo(k)[1] - ref).max(axis=0) for k in (2, 4, 8, 16)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # RK4's order 4, less its pre-asymptotic approach at 10 ms (omega h = 0.063)
    assert np.all(orders > 3.5), orders
    # C h^4 with C ~ 5e-2 m/s^4 (the measured 1.1e-8 m at 10 ms), far above round-off
    assert errors[-1][0] < 1e-11, errors
    unlocated = np.abs(_exact_servo(16, locate=False)[1] - ref).max(axis=0)
    # the O(h^2) kink error at 1.25 ms, far above the located run's O(h^4)
    assert unlocated[0] > 1e3 * errors[-1][0], (unlocated, errors[-1])


def test_every_crossing_inside_one_long_control_period_is_located():
    """One control period over the whole run (2 s) holds the servo's four crossings, an
    even number, so the period's ends agree in every switching function's sign: compared
    after every step, each is still located and RK4 keeps order 4 (end state against the
    closed form at h = 10, 5, 2.5 ms: the 20 ms periods' errors, bit for bit; compared at
    the period's ends only, none was located: 4.2e-7, 8.2e-8, 4.0e-8 m at h = 1, 0.5,
    0.25 ms, orders 2.4 and 1.0)."""
    errors = []
    for h in (10e-3, 5e-3, 2.5e-3):
        t, z = _exact_servo(int(round(DURATION / h)), control_period=DURATION)
        assert t[-1] == DURATION
        errors.append(np.abs(z[-1] - servo_closed_form(X0, 0.0, MASS, KP, F, t)[-1]).max())
        # the same steps as in 20 ms periods (the controls are zero: only the location
        # could differ)
        per_period = _exact_servo(int(round(PERIOD / h)))[1][-1]
        assert np.array_equal(z[-1], per_period), (z[-1], per_period)
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # RK4's order 4, less its pre-asymptotic approach at 10 ms (omega h = 0.063)
    assert np.all(orders > 3.5), (errors, orders)


def _mujoco_servo(dt):
    """MuJoCo at the accurate setup's settings (RK4; the tie's solref 4 dt, damping
    ratio 1; solimp 0.9999; Newton at 1e-12) at step dt, sampled every PERIOD."""
    spec = mujoco.MjSpec.from_file(str(SERVO))
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.timestep = dt
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.tolerance = 1e-12
    for eq in spec.equalities:
        eq.solref = [4 * dt, 1.0]
        eq.solimp = [0.9999, 0.9999, 0.001, 0.5, 2.0]
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:] = [X0, X0]
    per = int(round(PERIOD / dt))
    out = [(data.qpos[0], data.qvel[0])]
    for _ in range(int(round(DURATION / PERIOD))):
        for _ in range(per):
            mujoco.mj_step(model, data)
        out.append((data.qpos[0], data.qvel[0]))
    return np.array(out)


def test_mujoco_converges_to_the_servos_closed_form_and_the_kink_estimate_bounds_it():
    """MuJoCo clamps the force inside its step: through a kink a step's error is O(dt^2)
    with a coefficient that depends on where in the step the kink falls, so the error
    falls at order 2 over a ladder of steps but not by 4 at every halving (measured max
    |x error| 1.04e-6, 4.18e-7, 8.17e-8, 4.02e-8, 4.66e-9, 5.39e-10, 4.59e-10 m at dt = 2
    ms ... 31.25 us: per-halving orders 1.32, 2.36, 1.02, 3.11, 3.11, 0.23).

    The verdict's estimate (kink_error: RK4's nominal p = 2 until the first switch, at
    0.4 s, then the first-order one) times the verdict's safety factor (Roache's: 3 from
    two levels, 1.25 from three) bounds MuJoCo's error as the verdict takes it, the
    maxima over time (harness.comparison.compare_pair), at every halving. With three
    levels, the larger of the two consecutive differences, it bounds it at every sample
    too (the error at most 0.85 of it, measured); from two levels it does not, per sample
    (27x at a sample where |x_h - x_h/2| passes through zero: dt = 0.5 ms)."""
    from harness.comparison import richardson_error, safety_factor
    from harness.pipeline.outcomes import kink_error
    t = np.arange(int(round(DURATION / PERIOD)) + 1) * PERIOD
    ref = servo_closed_form(X0, 0.0, MASS, KP, F, t)[:, 0]
    dts = 2e-3 / 2.0 ** np.arange(7)
    runs = [_mujoco_servo(dt)[:, :1] for dt in dts]        # x only: samples x 1
    errors = np.array([np.abs(r[:, 0] - ref).max() for r in runs])
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    # second order over the ladder (the tie's softness, solref 4 dt, and the kinks)
    assert 1.6 < slope < 2.6, (slope, errors)
    assert errors[-1] < 1e-9, errors

    class Level:                      # a level as kink_error takes it: z cases x samples x 1
        def __init__(self, x):
            self.z = x[None]

    def first_switch(levels):
        # clamp_switched's rule on the servo's clamp (|kp x| > F), any level
        k = [np.flatnonzero(np.diff(np.abs(KP * lv.z[0, :, 0]) > F)) for lv in levels]
        return np.array([min(int(kk[0]) + 1 if kk.size else len(t) for kk in k)])
    for n in (2, 3):
        fs = safety_factor(n)
        for j in range(n - 1, len(runs)):
            levels = [Level(r) for r in runs[j - n + 1:j + 1]]
            first = first_switch(levels)
            assert t[first[0]] == pytest.approx(0.4)
            nominal = richardson_error(levels[-2].z, levels[-1].z, 2.0)
            est = np.abs(kink_error(nominal, levels, first)[0, :, 0])
            err = np.abs(runs[j][:, 0] - ref)
            assert err.max() <= fs * est.max(), (n, dts[j], err.max(), est.max())
            if n == 3:
                # per sample, the first one (both exact) left out
                assert np.all(err[1:] <= fs * est[1:]), (dts[j], np.max(err[1:] / est[1:]))


def test_the_kink_estimate_starts_at_a_cases_first_switch():
    """kink_error keeps the nominal estimate on a case's samples before its first clamp
    switch and takes the first-order one from there: |x_h - x_h/2| (2^p - 1 times the
    nominal) from two levels, the larger consecutive difference from three, and
    2 |x_h - x_h/2| for the coarse level; a case without a switch keeps the nominal."""
    from harness.comparison import richardson_error
    from harness.pipeline.outcomes import kink_error

    class Level:
        def __init__(self, z):
            self.z = z
    rng = np.random.default_rng(3)
    z = [rng.normal(size=(2, 6, 1)) for _ in range(3)]
    levels = [Level(x) for x in z]
    nominal = richardson_error(z[1], z[2], 2.0)
    first = np.array([3, 6])                 # case 0 switches over (2, 3]; case 1 never
    out = kink_error(nominal, levels, first)
    assert np.array_equal(out[0, :3], nominal[0, :3]) and np.array_equal(out[1], nominal[1])
    assert np.array_equal(out[0, 3:], np.maximum(np.abs(z[2] - z[1]),
                                                 np.abs(z[1] - z[0]))[0, 3:])
    two = kink_error(nominal, levels[1:], first)
    assert np.allclose(np.abs(two[0, 3:]), 3.0 * np.abs(nominal[0, 3:]), rtol=1e-14)
    coarse = richardson_error(z[0], z[1], 2.0, level="coarse")
    out = kink_error(coarse, levels[:2], first, level="coarse")
    assert np.array_equal(out[0, 3:], 2.0 * np.abs(z[1] - z[0])[0, 3:])
    assert np.array_equal(out[0, :3], coarse[0, :3])


def test_linearization_on_a_kink_is_the_mean_of_its_one_sided_slopes():
    """The first approximation's symbolic Jacobian of Min/Max is sympy's Heaviside,
    1/2 at 0: at a state exactly on the servo's kink (kp x = F) the stiffness entry is
    the mean of the clamped (0) and the linear (-kp/I) branch; off the kink, the
    branch's own. It does not fail."""
    from reduced_model.linear_design import Equilibrium, linearize
    dm = derive_mjcf(SERVO, reference="away")
    nm = dm.numeric()
    order = [str(s) for s in nm.state_order]
    x = dm.system.independent[0]
    for xv, slope in ((F / KP, -KP / MASS / 2), (0.01, -KP / MASS), (0.05, 0.0)):
        eq = Equilibrium({x: xv, dm.system.dependent[0]: xv, **{u: 0.0 for u in
                                                                 dm.system.inputs}})
        lin = linearize(dm.system, dm.parameters, eq, nm.state_order)
        assert np.all(np.isfinite(lin.A))
        assert lin.A[order.index("x__dot"), order.index("x_")] == pytest.approx(
            slope, rel=1e-12), (xv, lin.A)


@pytest.mark.slow
def test_validate_runs_a_clamping_model_to_the_end(tmp_path):
    """`harness validate --mjcf clamped_servo.xml --key away`: every case saturates the
    servo from the start and crosses its clamp twice within 1 s; no case ends there
    (outcome completed on every model), MuJoCo's accurate setup is consistent on every
    case (exit 0), case_health.csv appends clamped_time, clamp_crossings and clamped_by
    after its published columns, and the run says so in a warning. 13-35 s on 2 cores."""
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", SERVO, "--key", "away", "--workers", "1",
                  "--no-logs", "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 32}
    with open(out / "case_health.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert reader.fieldnames == [
        "case", "model", "outcome", "failed_at", "min_conditioning", "t_min_conditioning",
        "max_residual", "failure_detail", "start_shift", "start_shift_coordinate",
        "clamped_time", "clamp_crossings", "clamped_by"]
    assert {r["outcome"] for r in rows} == {"completed"}
    for r in rows:
        # saturated from t = 0 to ~0.39 s and again from ~0.5 s (the closed form of the
        # middle case: 0.387 s, then 0.47 s of swing); the samples' 20 ms resolution
        assert 0.6 < float(r["clamped_time"]) < 1.0, r
        assert int(r["clamp_crossings"]) == 2 and r["clamped_by"] == "actuator:servo", r
    assert any("force clamp was active" in w for w in s["warnings"])


def test_a_tendon_actuatorfrcrange_without_zero_is_refused_in_one_line(tmp_path):
    """MuJoCo scales a tendon's actuator forces by bound / total: with a range that does
    not contain 0, a zero total would be scaled by bound / 0 (a zero end is no such
    range: test_a_tendon_actuatorfrcrange_with_a_zero_end_scales_as_mujoco). MuJoCo's compiler refuses
    such a range in a file (one line, exit 2); a compiled model edited to hold one is
    refused by the import, naming the tendon and the range."""
    xml = CLAMPS.replace('actuatorfrcrange="-0.5 0.6"', 'actuatorfrcrange="0.1 0.6"')
    path = tmp_path / "bad.xml"
    path.write_text(xml)
    res = run_cli("params", "--mjcf", path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "invalid actuatorfrcrange in tendon" in lines[0], res.stderr
    from reduced_model.mjcf import UnsupportedModelError
    model = load_model(CLAMPS)
    model.tendon_actfrcrange[0] = [0.1, 0.6]
    with pytest.raises(UnsupportedModelError, match=r"tendon 't' \(index 0\): "
                       r"actuatorfrcrange \[0.1, 0.6\] does not contain 0"):
        derive_mjcf(model)


def test_the_clamp_watch_takes_a_complex_trajectorys_real_part():
    """`_Watch.clamped` on a complex-step trajectory (sensitivities) takes the real part
    explicitly (no ComplexWarning, which this test makes an error) at the run's
    parameters: the servo's clamp (|kp x| > F, kp 40, F 1: |x| > 0.025 m) is active at
    x = 0.1 m and not at 0.01 m."""
    import warnings
    from harness.mechanisms.from_mjcf import _Watch
    dm = derive_mjcf(SERVO.read_text())
    watch = _Watch(dm, SERVO, np.zeros(len(dm.system.inputs)))
    z = np.array([[0.1, 0.1, 0.0, 0.0], [0.01, 0.01, 0.0, 0.0]]) + 1e-20j
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        active = watch.clamped(None, z)
    assert active[:, 0].tolist() == [True, False]


def test_a_non_finite_switching_value_stops_the_root_and_skips_the_split():
    """Illinois' iteration on a switching function that is NaN inside the step returns
    no root (a NaN lies on neither side), and the step is then taken whole: the located
    step equals the plain one bit for bit."""
    from reduced_model.integrators import _root, located_step
    assert _root(lambda c: float("nan"), -1.0, 1.0) is None
    assert abs(_root(lambda c: c - 0.3, -0.3, 0.7) - 0.3) < 1e-12   # a finite one is found

    def step(z, u, h):
        return z + h                          # dz/dt = 1

    def switching(z, u):
        x = z[:, :1]
        # a sign change over the step from 0 to 1, NaN strictly inside it
        return np.where((x > 0.0) & (x < 1.0), np.nan, x - 0.5)
    z = np.zeros((1, 1))
    out = located_step(z, np.zeros((1, 1)), 1.0, step, switching)
    assert out.tolist() == step(z, None, 1.0).tolist()


def test_a_long_period_located_in_blocks_of_steps_is_the_same_run(monkeypatch):
    """The located period keeps its states in blocks of steps (LOCATE_BLOCK numbers):
    blocks of two steps give the run of one block, bit for bit (the same steps, the same
    crossings located)."""
    import reduced_model.integrators as integrators
    whole = _exact_servo(200, control_period=DURATION)[1]
    monkeypatch.setattr(integrators, "LOCATE_BLOCK", 7)     # 2 steps of a 3-number row
    assert np.array_equal(_exact_servo(200, control_period=DURATION)[1], whole)
