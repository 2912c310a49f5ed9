"""Actuator dynamics of an imported MJCF: activations of dyntype integrator, filter and
filterexact as actuator states of the exact model, actrange as a projected ODE, actearly,
and the refusals of what the exact model does not carry (delay, nsample, muscle).

Independent references: MuJoCo's own ``act_dot`` and ``actuator_force`` at random states
(which the derivation never calls), and closed forms: a filtered position servo on a
slide with no gravity is the linear ODE x' = v, v' = (kp a - kp x - kv v)/M,
a' = (u - a)/tau, solved by the matrix exponential of its augmented 4 x 4 system
(scipy.linalg.expm); an integrated-velocity servo (intvelocity) whose activation a' = u
reaches its actrange is that linear ODE up to t* = (hi - a0)/u and the 3 x 3 one with
a = hi after it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import scipy.linalg as sl
import sympy as sp
from helpers.cli import run_cli

from reduced_model.mjcf import UnsupportedModelError, derive_mjcf, load_model
from reduced_model.simulation import FormRunner

ROOT = Path(__file__).resolve().parents[1]
FILTERED_SERVO = ROOT / "mjcf" / "examples" / "filtered_servo.xml"
#: Round-off with a margin of ~100 (as tests/test_mjcf_import.py: both sides evaluate the
#: same quantities from the same doubles through different formulas).
RTOL = 1e-12


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(np.abs(a).max(), np.abs(b).max(), 1e-300)
    return float(np.abs(a - b).max() / scale)


# =====================================================================================
# 1. Per element: the activation's rate and the force against MuJoCo
# =====================================================================================

#: A hinge loop closed by a connect, with one actuator of each dynamics the importer
#: takes, on joints and on a fixed tendon, and a keyframe that sets their act.
ACTUATED = """
<mujoco model="actdyn">
  <option gravity="0 0 -9.81" timestep="0.002"/>
  <worldbody>
    <body name="a"><joint name="ja" type="hinge" axis="0 1 0" damping="0.02"/>
      <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
      <body name="b" pos="0.2 0 0"><joint name="jb" type="hinge" axis="0 1 0"/>
        <inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-3 2e-3 1e-3"/>
        <site name="tip" pos="0.2 0 0"/></body></body>
    <body name="c" pos="0.3 0 0"><joint name="jc" type="hinge" axis="0 1 0"/>
      <inertial pos="0.1 0 0" mass="0.3" diaginertia="1e-3 2e-3 1e-3"/>
      <site name="ctip" pos="0.15 0 0"/></body>
  </worldbody>
  <equality><connect name="close" site1="tip" site2="ctip"/></equality>
  <tendon><fixed name="fx"><joint joint="ja" coef="0.5"/><joint joint="jc" coef="-1.2"/></fixed>
  </tendon>
  <actuator>
    <general name="flt" joint="ja" gear="1.5" dyntype="filter" dynprm="0.07" gainprm="2"
             biastype="affine" biasprm="0.1 -1 -0.2"/>
    <position name="pos" joint="jb" kp="3" kv="0.2" timeconst="0.05"/>
    <intvelocity name="iv" joint="jc" kp="2" kv="0.1" actrange="-1 1"/>
    <cylinder name="cyl" tendon="fx" timeconst="0.03" area="0.4" bias="0.2 -0.5 -0.1"/>
    <general name="aff" joint="ja" dyntype="filterexact" dynprm="0.2" gaintype="affine"
             gainprm="1 0.5 -0.3" actlimited="true" actrange="-2 3"/>
  </actuator>
  <keyframe><key name="home" qpos="0 0 0" act="0.1 -0.2 0.3 0.4 -0.5"/></keyframe>
</mujoco>
"""


def _set(dm, model, data, q, w, x, u):
    qpos, qvel = dm.to_mujoco(q[None, :], w[None, :])
    data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
    for k, a in enumerate(a for a in dm.actuators if a.state is not None):
        data.act[model.actuator_actadr[a.actuator_id]] = x[k]
    for k, a in enumerate(dm.actuators):
        data.ctrl[a.ctrladr] = u[k]
    mujoco.mj_forward(model, data)


def _forces(dm):
    """Each actuator's force as a function of (q, w, x, u), in actuator order."""
    s = dm.system
    args = ([c.symbol for c in dm.coordinates] + [c.velocity for c in dm.coordinates]
            + list(s.actuator_states) + list(s.inputs))
    values = dict(zip(s.parameters, dm.parameters))
    return [sp.lambdify(args, sp.sympify(a.force).subs(values), "numpy") for a in dm.actuators]


def test_activation_kinds_states_and_ranges_are_read_as_mujoco_compiles_them():
    dm = derive_mjcf(ACTUATED, reference="home")
    kinds = {a.name: a.kind for a in dm.actuators}
    assert kinds == {"flt": "filter", "pos": "filterexact", "iv": "integrator",
                     "cyl": "filter", "aff": "filterexact"}
    assert [str(x) for x in dm.system.actuator_states] == [
        "act_flt", "act_pos", "act_iv", "act_cyl", "act_aff"]
    assert dm.system.actuator_ranges == (None, None, (-1.0, 1.0), None, (-2.0, 3.0))
    # The keyframe's act is the reference's activation, actuator by actuator.
    assert list(dm.reference.actuator_states) == [0.1, -0.2, 0.3, 0.4, -0.5]
    # -1/tau of each filter is a parameter-only linear coefficient (ETDRK4's exact pole);
    # the integrator has none. Compared exactly: both are 1/tau of the same double.
    lin = dm.numeric().linear_coefficients(dm.parameters)[-5:]
    assert list(lin) == [-1 / 0.07, -1 / 0.05, 0.0, -1 / 0.03, -1 / 0.2]


def test_activation_rates_and_forces_equal_mujocos_at_random_states():
    dm = derive_mjcf(ACTUATED)
    model = load_model(ACTUATED)
    data = mujoco.MjData(model)
    nm = dm.numeric()
    forces = _forces(dm)
    rng = np.random.default_rng(5)
    dofs = [c.dofadr for c in dm.coordinates]
    for _ in range(6):
        q = dm.reference.coordinates + rng.uniform(-0.4, 0.4, 3)
        w = rng.uniform(-2, 2, 3)
        # Inside every actrange: there the projected rate is the raw one MuJoCo reports
        # (MuJoCo clamps act after its step, not act_dot).
        x = rng.uniform(-0.9, 0.9, 5)
        u = rng.uniform(-1, 1, 5)
        _set(dm, model, data, q, w, x, u)
        rate = nm.actuator_rates_full(q[None], w[None], x[None], u[None], dm.parameters)[0]
        assert _rel(rate, data.act_dot) < RTOL
        ours = [float(f(*q, *w, *x, *u)) for f in forces]
        assert _rel(ours, data.actuator_force) < RTOL
        h = nm.full_forcing(q[None], w[None], x[None], u[None], dm.parameters)[0]
        theirs = (data.qfrc_passive - data.qfrc_bias + data.qfrc_actuator)[dofs]
        assert _rel(h, theirs) < RTOL


def test_actearly_is_the_same_ode_and_mujocos_force_takes_the_next_steps_act():
    """actearly changes only MuJoCo's step: its force is gain * act_next + bias with
    act_next = act + dt act_dot (filter), act + (u - act)(1 - exp(-dt/tau))
    (filterexact), the exact model's force at that act: an O(dt) difference."""
    xml = ACTUATED.replace('dynprm="0.07"', 'dynprm="0.07" actearly="true"').replace(
        'dynprm="0.2"', 'dynprm="0.2" actearly="true"')
    dm = derive_mjcf(xml)
    assert [a.actearly for a in dm.actuators] == [True, False, False, False, True]
    assert dm.system.actuator_rates == derive_mjcf(ACTUATED).system.actuator_rates
    model = load_model(xml)
    data = mujoco.MjData(model)
    forces = _forces(dm)
    dt = model.opt.timestep
    q, w = dm.reference.coordinates + 0.1, np.array([0.5, -0.3, 0.2])
    x, u = np.array([0.3, -0.1, 0.2, 0.4, -0.6]), np.array([0.8, 0.2, -0.4, 0.5, 0.9])
    _set(dm, model, data, q, w, x, u)
    x_next = x.copy()
    x_next[0] = x[0] + dt * (u[0] - x[0]) / 0.07
    x_next[4] = x[4] + (u[4] - x[4]) * -np.expm1(-dt / 0.2)
    for k in (0, 4):
        assert float(forces[k](*q, *w, *x_next, *u)) == pytest.approx(
            data.actuator_force[k], rel=RTOL)
        # ... and not the force at the current act: the difference is gain * dt * rate.
        assert abs(float(forces[k](*q, *w, *x, *u)) - data.actuator_force[k]) > 1e-3


# =====================================================================================
# 2. Closed forms
# =====================================================================================

KP, KV, TAU, M = 10.0, 1.0, 0.1, 1.0


def _slides(actuator: str) -> str:
    """Two carts of total mass M = 1 kg held at equal travel (one coordinate, one row),
    no gravity, driven by `actuator` on the first."""
    return f"""
    <mujoco model="carts"><option gravity="0 0 0" timestep="0.002" integrator="RK4"/>
      <worldbody>
        <body name="a"><joint name="x1" type="slide" axis="1 0 0"/>
          <inertial pos="0 0 0" mass="0.6" diaginertia="1 1 1"/></body>
        <body name="b" pos="0 1 0"><joint name="x2" type="slide" axis="1 0 0"/>
          <inertial pos="0 0 0" mass="0.4" diaginertia="1 1 1"/></body>
      </worldbody>
      <equality><joint joint1="x2" joint2="x1" polycoef="0 1 0 0 0"/></equality>
      <actuator>{actuator}</actuator>
    </mujoco>"""


def _one_slide(dyntype: str, actearly: bool) -> str:
    """The same dynamics in MuJoCo with no constraint (so nothing soft): one 1 kg slide."""
    return f"""
    <mujoco><option gravity="0 0 0" integrator="RK4"/>
      <worldbody><body><joint name="x" type="slide" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>
      <actuator><general joint="x" dyntype="{dyntype}" dynprm="{TAU}" gainprm="{KP}"
        biastype="affine" biasprm="0 -{KP} -{KV}" actearly="{str(actearly).lower()}"/>
      </actuator></mujoco>"""


def _servo_closed_form(t: np.ndarray, u: float) -> np.ndarray:
    """(x, v, a) of the filtered servo from rest at times `t`: expm of the augmented
    linear system [x, v, a, 1]."""
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, :3] = [-KP / M, -KV / M, KP / M]
    A[2, 2], A[2, 3] = -1 / TAU, u / TAU
    return np.array([(sl.expm(A * tk) @ [0, 0, 0, 1.0])[:3] for tk in t])


def _exact_run(dm, u, h, duration, sample, locate=True, scheme="rk4"):
    runner = FormRunner(dm.numeric(), dm.parameters)
    runner.locate_switches = locate
    s = dm.system
    z0 = np.zeros((len(np.atleast_1d(u)), len(runner.numeric.state_order)))
    uu = np.asarray(u, dtype=float).reshape(-1, 1)
    res = runner.simulate(z0, lambda t, z: uu[:len(z)], duration=duration, control_period=h,
                          substeps=1, sample_period=sample, scheme=scheme)
    order = runner.numeric.state_order
    cols = [order.index(c) for c in (s.independent[0], s.independent_velocities[0],
                                     s.actuator_states[0])]
    return res.t, res.z[:, :, cols]


@pytest.mark.parametrize("shortcut", [
    f'<general name="s" joint="x1" dyntype="filter" dynprm="{TAU}" gainprm="{KP}" '
    f'biastype="affine" biasprm="0 -{KP} -{KV}"/>',
    f'<position name="s" joint="x1" kp="{KP}" kv="{KV}" timeconst="{TAU}"/>'],
    ids=["filter", "filterexact"])
def test_filtered_servo_follows_its_closed_form_to_rk4_step_error(shortcut):
    dm = derive_mjcf(_slides(shortcut))
    u = 0.05
    errors = []
    for h in (4e-3, 2e-3):
        t, z = _exact_run(dm, u, h, 1.0, 0.02)
        errors.append(np.abs(z[0] - _servo_closed_form(t, u)).max())
    # filter and filterexact are the same ODE in continuous time: the exact model is
    # that ODE, integrated by RK4 with the filter's pole -1/tau (h/tau = 0.04) inside
    # its accurate range. Its error is RK4's, fourth order: halving h divides it by 16
    # (measured 16.3); 4.1e-10 at 4 ms (measured; x2.5 margin) on a motion of 0.05 m.
    assert errors[0] / errors[1] == pytest.approx(16, rel=0.1)
    assert errors[0] < 1e-9


@pytest.mark.parametrize("dyntype, actearly, order", [
    ("filter", False, 4.0), ("filterexact", False, 1.0), ("filter", True, 1.0),
    ("filterexact", True, 1.0)])
def test_mujoco_converges_to_the_closed_form_at_the_order_the_harness_expects(
        dyntype, actearly, order):
    """MuJoCo's RK4 on the servo of one slide (nothing soft), against the closed form:
    the plain filter is RK4's fourth order; filterexact (its exact update takes RK4's
    averaged act_dot) and actearly (the force at act + dt act_dot) are first order, the
    cap the harness puts on such a model's nominal order (PlantSpec.order_cap)."""
    u, T = 0.05, 1.0
    exact = _servo_closed_form(np.array([T]), u)[0]
    model = load_model(_one_slide(dyntype, actearly))
    errors = []
    for dt in (4e-3, 2e-3, 1e-3):
        model.opt.timestep = dt
        data = mujoco.MjData(model)
        data.ctrl[0] = u
        for _ in range(round(T / dt)):
            mujoco.mj_step(model, data)
        errors.append(np.abs(np.r_[data.qpos[0], data.qvel[0], data.act[0]] - exact).max())
    observed = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Measured 4.002-4.005 (filter) and 0.997-1.000 (the others) over these halvings; 0.1 is
    # well inside the 0.2 band the harness judges an observed order by.
    assert np.all(np.abs(observed - order) < 0.1), observed


INTVEL_KP, INTVEL_KV, HI = 10.0, 2.0, 0.0314159


def _intvelocity_closed_form(T: float, u: float) -> np.ndarray:
    """(x, v, a) at T of the integrated-velocity servo from rest, a' = u until a = HI at
    t* = HI/u, then a = HI: expm of each piece's augmented linear system."""
    ts = HI / u
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, :3] = [-INTVEL_KP / M, -INTVEL_KV / M, INTVEL_KP / M]
    A[2, 3] = u
    if T <= ts:
        return (sl.expm(A * T) @ [0, 0, 0, 1.0])[:3]
    z = sl.expm(A * ts) @ [0, 0, 0, 1.0]
    B = np.array([[0, 1, 0], [-INTVEL_KP / M, -INTVEL_KV / M, INTVEL_KP * HI / M], [0, 0, 0]])
    y = sl.expm(B * (T - ts)) @ [z[0], z[1], 1.0]
    return np.array([y[0], y[1], HI])


@pytest.fixture(scope="module")
def intvelocity():
    return derive_mjcf(_slides(f'<intvelocity name="iv" joint="x1" kp="{INTVEL_KP}" '
                              f'kv="{INTVEL_KV}" actrange="-0.01 {HI}"/>'))


def test_a_clamped_integrator_follows_its_piecewise_closed_form(intvelocity):
    dm = intvelocity
    assert dm.system.actuator_ranges == ((-0.01, HI),)
    # Held inputs that put the switch t* = HI/u at different fractions of the step.
    us = np.array([0.1, 0.0981, 0.0913, 0.0877, 0.0805])
    T = 1.0
    exact = np.array([_intvelocity_closed_form(T, u) for u in us])
    worst = {}
    for locate in (True, False):
        worst[locate] = []
        for h in (1e-2, 5e-3, 2.5e-3):
            _, z = _exact_run(dm, us, h, T, T, locate=locate)
            worst[locate].append(np.abs(z[:, -1] - exact).max())
            # The activation sits exactly at its bound once it got there (it is set
            # there at the switch and its outward rate is zeroed).
            assert np.all(z[:, -1, 2] == HI)
    located, clipped = np.array(worst[True]), np.array(worst[False])
    # With the switch located the step across it is split there and RK4 keeps its fourth
    # order: measured 7.8e-10, 4.8e-11, 3.0e-12 (orders 4.01, 4.01) over five switch
    # positions; without, the step across is O(h^2) in the state, and how much of that
    # a run keeps depends on where in its step the switch falls (measured 4.7e-6,
    # 2.2e-7, 1.95e-7 here; over eleven positions, examples/actrange_switch_orders.py,
    # the worst case went 4.7e-6, 1.1e-6, 2.7e-7: order 2.0). So: within 0.1 h^2 (the
    # measured worst 0.047 h^2) and far above the located error at every step.
    assert np.all(np.abs(np.log2(located[:-1] / located[1:]) - 4) < 0.2), located
    assert located[0] < 2e-9
    hs = np.array([1e-2, 5e-3, 2.5e-3])
    assert np.all(clipped <= 0.1 * hs**2), clipped
    assert np.all(clipped > 1e3 * located), (clipped, located)


def _clamped_filter_closed_form(T: float, u: float, hi: float) -> np.ndarray:
    """(x, v, a) at T of the filtered servo from rest with a clamped at `hi` < u:
    a = u (1 - exp(-t/tau)) reaches hi at t* = -tau log(1 - hi/u), then stays."""
    ts = -TAU * np.log1p(-hi / u)
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, :3] = [-KP / M, -KV / M, KP / M]
    A[2, 2], A[2, 3] = -1 / TAU, u / TAU
    z = sl.expm(A * ts) @ [0, 0, 0, 1.0]
    B = np.array([[0, 1, 0], [-KP / M, -KV / M, KP * hi / M], [0, 0, 0]])
    y = sl.expm(B * (T - ts)) @ [z[0], z[1], 1.0]
    return np.array([y[0], y[1], hi])


@pytest.mark.parametrize("scheme", ["rk4", "etdrk4"])
def test_a_clamped_filter_follows_its_closed_form_on_either_scheme(scheme):
    """The located switch of a state with a linear part: ETDRK4's sub-steps take their
    coefficients per row (integrators.etdrk4_coefficients), RK4's are ETDRK4's with c = 0."""
    hi = 0.03
    dm = derive_mjcf(_slides(
        f'<general name="s" joint="x1" dyntype="filterexact" dynprm="{TAU}" gainprm="{KP}" '
        f'biastype="affine" biasprm="0 -{KP} -{KV}" actlimited="true" '
        f'actrange="-0.01 {hi}"/>'))
    us = np.array([0.05, 0.047, 0.043, 0.041, 0.038])
    exact = np.array([_clamped_filter_closed_form(1.0, u, hi) for u in us])
    errors = []
    for h in (1e-2, 5e-3, 2.5e-3):
        _, z = _exact_run(dm, us, h, 1.0, 1.0, scheme=scheme)
        errors.append(np.abs(z[:, -1] - exact).max())
    errors = np.array(errors)
    # Fourth order across the switch: measured 8.0e-9, 4.8e-10, 2.9e-11 (RK4: orders
    # 4.07, 4.03) and 1.6e-9, 1.0e-10, 6.3e-12 (ETDRK4, the pole -1/tau exact: 4.00,
    # 4.00); x3 over the coarsest as the bound.
    assert np.all(np.abs(np.log2(errors[:-1] / errors[1:]) - 4) < 0.2), errors
    assert errors[0] < 3 * (8.0e-9 if scheme == "rk4" else 1.6e-9)


def test_the_range_holds_and_leaves_with_the_input(intvelocity):
    """At the bound the rate points out (u > 0): held there; a negative input moves it
    away at once (a' = u < 0 is inward: not zeroed)."""
    dm = intvelocity
    runner = FormRunner(dm.numeric(), dm.parameters)
    order = [str(x) for x in runner.numeric.state_order]
    z = np.zeros((2, len(order)))
    z[:, order.index("act_iv")] = HI
    dz = runner.rhs(z, np.array([[0.3], [-0.3]]))
    assert dz[0, order.index("act_iv")] == 0.0 and dz[1, order.index("act_iv")] == -0.3


# -------------------------------------------------------------------------------------
# The projected stepper on its own: ramps a' = u clamped at a bound, whose double
# integral (x'' = sum of the activations) is piecewise cubic in t. RK4 (linear part 0)
# integrates a cubic exactly in one step, so with each switch located every sub-step
# is exact and the run equals the closed form to round-off (1e-14 on values of 1e-4
# to 1: ~100 ulps of the largest); a switch missed or clipped leaves O(h^2) (1e-6 here).
# -------------------------------------------------------------------------------------

STEP_H = 0.01


def _ramp(t, a0, u, bound):
    """(x, v, a) at `t` of x'' = a, a' = u from (0, 0, a0), a held at `bound` from t* =
    (bound - a0)/u on (u may be complex: the closed form of a complex step)."""
    if u == 0:
        return a0 * t**2 / 2, a0 * t, a0
    ts = (bound - a0) / u
    if t < ts.real:
        return a0 * t**2 / 2 + u * t**3 / 6, a0 * t + u * t**2 / 2, a0 + u * t
    xs, vs = a0 * ts**2 / 2 + u * ts**3 / 6, a0 * ts + u * ts**2 / 2
    d = t - ts
    return xs + vs * d + bound * d**2 / 2, vs + bound * d, bound


def _ramps_rhs(z, u):
    """z = (x, v, a1, a2): x'' = a1 + a2, a1' = u1, a2' = u2."""
    dz = np.zeros_like(z)
    dz[:, 0], dz[:, 1] = z[:, 1], z[:, 2] + z[:, 3]
    dz[:, 2], dz[:, 3] = u[:, 0], u[:, 1]
    return dz


def _ramps_stepper():
    from reduced_model.projection import ProjectedStepper
    return ProjectedStepper(_ramps_rhs, np.zeros(4), STEP_H, [2, 3], [(-0.5, 0.3), (-0.2, 0.4)])


def _ramps_closed_form(t, a0, u):
    """The closed form of _ramps_rhs's rows: x, v the sums of both ramps'."""
    r1, r2 = _ramp(t, a0[0], u[0], 0.3 if u[0].real > 0 else -0.5), \
        _ramp(t, a0[1], u[1], 0.4 if u[1].real > 0 else -0.2)
    return np.array([r1[0] + r2[0], r1[1] + r2[1], r1[2], r2[2]])


def _run(stepper, z, u, steps):
    for _ in range(steps):
        z = stepper.step(z, u)
    return z


def test_the_stepper_locates_a_lower_and_an_upper_crossing_and_two_in_one_step():
    # Row 0: a2 falls to its lower bound -0.2 at t* = 0.0162 s (inside the second
    # step); row 1: a1 rises to 0.3 at 0.0137 s and a2 falls to -0.2 at 0.0162 s, both
    # in the second step (two passes of one step); row 2 neither.
    u = np.array([[0.0, -0.2 / 0.0162], [0.3 / 0.0137, -0.2 / 0.0162], [1.0, 1.0]])
    z0 = np.zeros((3, 4))
    st = _ramps_stepper()
    z = _run(st, z0, u, 5)
    exact = np.array([_ramps_closed_form(5 * STEP_H, z0[r, 2:], u[r]) for r in range(3)])
    assert st.events == 3
    assert z[0, 3] == -0.2 and z[1, 2] == 0.3 and z[1, 3] == -0.2
    assert np.abs(z - exact).max() < 1e-14, np.abs(z - exact).max()


def test_a_state_on_its_bound_with_an_inward_rate_leaves_it_at_once():
    # a1 at 0.3 with u1 < 0, a2 at -0.2 with u2 > 0: both rates point inward, nothing is
    # zeroed or located; a = bound + u t exactly (RK4 of a ramp).
    u = np.array([[-2.0, 3.0]])
    z0 = np.array([[0.0, 0.0, 0.3, -0.2]])
    st = _ramps_stepper()
    z = _run(st, z0, u, 3)
    assert st.events == 0
    t = 3 * STEP_H
    x = 0.1 * t**2 / 2 + 1.0 * t**3 / 6        # x'' = (0.3 - 0.2) + (u1 + u2) t
    assert np.abs(z[0] - [x, 0.1 * t + 0.5 * t**2, 0.3 - 2 * t, -0.2 + 3 * t]).max() < 1e-15


def test_a_nan_row_leaves_the_other_rows_located_and_stays_nan():
    u = np.array([[0.3 / 0.0137, 0.0], [0.3 / 0.0137, 0.0]])
    z0 = np.zeros((2, 4))
    z0[1, 2] = np.nan
    st = _ramps_stepper()
    with np.errstate(all="raise"):
        z = _run(st, z0, u, 3)
    assert st.events == 1
    assert np.abs(z[0] - _ramps_closed_form(3 * STEP_H, z0[0, 2:], u[0])).max() < 1e-14
    assert np.isnan(z[1, 2])


def test_a_complex_step_run_is_located_on_its_real_part():
    """The complex-step derivative d z(T)/d u1 through a located switch equals the
    closed form's own complex step (exact in u: the closed form is analytic in it),
    and the real part the located run's; a complex run only clipped would be off by
    O(h^2) in both."""
    eps = 1e-20
    u = np.array([[0.3 / 0.0137 + 1j * eps, 0.0]])
    z0 = np.zeros((1, 4), dtype=complex)
    st = _ramps_stepper()
    z = _run(st, z0, u, 5)
    exact = _ramps_closed_form(5 * STEP_H, np.zeros(2), u[0])
    assert st.events == 1
    assert np.abs(z.real[0] - exact.real).max() < 1e-14
    # d x/d u1 = -(t*^2/2)(T - t*) ... of size 1e-5: to round-off of it.
    assert np.abs(z.imag[0] / eps - exact.imag / eps).max() < 1e-14, (z.imag / eps,
                                                                     exact.imag / eps)


def test_locate_stops_each_row_on_its_own_and_at_an_exact_root():
    """A batch takes the step evaluations of its slowest row, not more: the review's
    probe p8 (a ramp whose secant lands on the root at once, g = 0, beside a stiff
    filter) took 45 evaluations before rows stopped on their own."""
    from reduced_model.projection import ProjectedStepper
    tau = 0.01      # h/tau = 1: RK4's step map of the filter is monotone over the step

    def rhs(z, u):
        dz = np.zeros_like(z)
        dz[:, 0], dz[:, 1] = z[:, 1], z[:, 2] + z[:, 3]
        dz[:, 2], dz[:, 3] = (u[:, 0] - z[:, 2]) / tau, u[:, 1]
        return dz
    st = ProjectedStepper(rhs, np.zeros(4), STEP_H, [2, 3], [(-0.5, 0.5), (-0.2, 0.3)])
    calls = []
    step_rows = st._step_rows
    st._step_rows = lambda z, u, h, active=None: (calls.append(len(z)),
                                                  step_rows(z, u, h, active))[1]
    z = np.array([[0, 0, 0.0, 0.3 - 0.37 * STEP_H], [0, 0, 0.2, 0.0]])
    u = np.array([[0.0, 1.0], [0.9, 0.0]])
    args = (np.full(2, STEP_H), np.array([1, 0]), np.array([0.3, 0.5]), np.zeros((2, 2), bool))
    theta = st._locate(z, u, *args)
    batch = list(calls)
    # The ramp's g(theta) is linear: the first secant iterate is its root 0.37 (to
    # round-off), where the row stops; the filter's is the root of RK4's step map of
    # a' = (u - a)/tau, a(theta h) = u + (a0 - u) R(-theta h/tau) with R RK4's
    # stability polynomial, to round-off.
    from scipy.optimize import brentq

    def rk4_map(th):
        w = -th * STEP_H / tau
        return 0.9 + (0.2 - 0.9) * (1 + w + w**2 / 2 + w**3 / 6 + w**4 / 24) - 0.5
    assert theta[0] == pytest.approx(0.37, abs=1e-15)
    assert theta[1] == pytest.approx(brentq(rk4_map, 0.0, 1.0, xtol=1e-16), abs=1e-14)
    alone = []
    for r in (0, 1):
        calls.clear()
        st._locate(z[r:r + 1], u[r:r + 1], *(a[r:r + 1] for a in args))
        alone.append(len(calls))
    # The ramp alone: g(1) and one iterate; the batch: no more evaluations than its
    # slowest row, and the ramp's row is stepped in the first iterate only.
    assert alone[0] == 2
    assert len(batch) == max(alone)
    assert batch[:2] == [2, 2] and all(n == 1 for n in batch[2:])


# =====================================================================================
# 3. The harness: validate on the example, the keyframe's act, refusals
# =====================================================================================

@pytest.mark.parametrize("actuator, cap", [
    (f'<general name="s" joint="x1" dyntype="filter" dynprm="{TAU}" gainprm="{KP}"/>', None),
    (f'<general name="s" joint="x1" dyntype="integrator" gainprm="{KP}"/>', None),
    (f'<position name="s" joint="x1" kp="{KP}" timeconst="{TAU}"/>', 1.0),
    (f'<general name="s" joint="x1" dyntype="filter" dynprm="{TAU}" gainprm="{KP}" '
     'actearly="true"/>', 1.0),
    (f'<intvelocity name="s" joint="x1" kp="{KP}" actrange="-1 1"/>', None),
    ('<motor name="s" joint="x1"/>', None)])
def test_mujocos_nominal_order_is_capped_where_its_step_of_act_is_first_order(
        tmp_path, actuator, cap):
    """The cap of test_mujoco_converges_to_the_closed_form_at_the_order_the_harness_expects
    (filterexact, actearly), on the plant; RK4's nominal 2 is left to the plain filter,
    integrator and motor, and to a ranged activation: its cap is per case, from the
    first sample at the range (test_mujocos_error_estimate_is_first_order_from_...)."""
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    path = tmp_path / "m.xml"
    path.write_text(_slides(actuator))
    plant = mjcf_mechanism(path).plant
    assert plant.order_cap == cap
    assert plant.order_of("rk4") == (2.0 if cap is None else 1.0)
    assert plant.order_of("implicitfast") == 1.0


def _one_slide_intvelocity(us, T, sample, dts):
    """MuJoCo's RK4 on one 1 kg slide (nothing soft) with the clamped intvelocity of
    _intvelocity_closed_form, per held input of `us`, sampled every `sample` s: one
    level (t, z (cases x samples x (x, v, act)), failed_at) per timestep of `dts`."""
    from types import SimpleNamespace
    model = load_model(f"""
    <mujoco><option gravity="0 0 0" integrator="RK4"/>
      <worldbody><body><joint name="x" type="slide" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>
      <actuator><intvelocity joint="x" kp="{INTVEL_KP}" kv="{INTVEL_KV}"
        actrange="-0.01 {HI}"/></actuator></mujoco>""")
    n = round(T / sample) + 1
    levels = []
    for dt in dts:
        model.opt.timestep = dt
        z = np.zeros((len(us), n, 3))
        for c, u in enumerate(us):
            data = mujoco.MjData(model)
            data.ctrl[0] = u
            for k in range(1, n):
                for _ in range(round(sample / dt)):
                    mujoco.mj_step(model, data)
                z[c, k] = data.qpos[0], data.qvel[0], data.act[0]
        levels.append(SimpleNamespace(t=np.arange(n) * sample, z=z,
                                      failed_at=np.full(len(us), np.nan)))
    return levels


def test_mujocos_error_estimate_is_first_order_from_a_cases_first_sample_at_its_range():
    """MuJoCo at its actrange, isolated (one slide, nothing soft): it clamps act after
    its step, so from the first sample at the bound its self-convergence is first order
    (p4 of the review: 1.01, 1.00) and Richardson at RK4's nominal order 2 would
    underestimate its error 3x; a case that never reaches its range keeps the nominal
    estimate. Against the piecewise closed form."""
    from types import SimpleNamespace
    from harness.comparison import self_error
    from harness.pipeline.outcomes import first_order_from, range_switched
    us, T, sample = np.array([0.1, 0.0981, 0.02]), 1.0, 0.02
    levels = _one_slide_intvelocity(us, T, sample, (4e-3, 2e-3, 1e-3))
    mechanism = SimpleNamespace(
        system=lambda: SimpleNamespace(actuator_ranges=((-0.01, HI),)),
        actuator_states=[SimpleNamespace(name="act_x", actuator="iv")], column={"act_x": 2})
    # MuJoCo's self-convergence at T (dt 4, 2, 1, 0.5 ms; the fourth level here only):
    # first order on the cases at their range (measured 1.003-1.013), RK4's fourth on
    # the one that never gets there (3.98, 4.00); 0.1 as the order band's half.
    ends = [lv.z[:, -1] for lv in levels + _one_slide_intvelocity(us, T, sample, (5e-4,))]
    d = np.array([np.abs(ends[k + 1] - ends[k]).max(axis=1) for k in range(3)])
    observed = np.log2(d[:-1] / d[1:])
    assert np.all(np.abs(observed[:, :2] - 1) < 0.1), observed
    assert np.all(np.abs(observed[:, 2] - 4) < 0.1), observed
    switched = range_switched(SimpleNamespace(mechanism=mechanism), levels)
    # t* = HI/u = 0.314, 0.320, 1.57 s: the first samples at the bound are 0.32 s and
    # 0.34 s (indices 16, 17); the third never gets there (51: the number of samples).
    assert switched.tolist() == [16, 17, 51]
    nominal = self_error(levels, 2.0)
    estimate = first_order_from(nominal, levels, switched)
    t = levels[-1].t
    exact = np.array([[_intvelocity_closed_form(tk, u) if tk > 0 else np.zeros(3)
                       for tk in t] for u in us])
    true = np.abs(exact - levels[-1].z).max(axis=2)
    est, nom = np.abs(estimate).max(axis=2), np.abs(nominal).max(axis=2)
    for c in range(len(us)):
        after = np.arange(len(t)) >= switched[c]
        before = ~after
        before[0] = False
        # Before the switch: the nominal estimate, conservative (MuJoCo is fourth order
        # there, so Richardson at order 2 overstates it (2^4 - 1)/(2^2 - 1) = 5x:
        # measured 5.0-5.2x, 5e-14 m against 2.5e-13 m).
        assert np.array_equal(estimate[c, before], nominal[c, before])
        assert est[c, before].max() >= true[c, before].max()
        if after.any():
            # From it on: first order, the levels' difference is the error (measured
            # 0.996-1.002 of the true error, 1e-4 m, at every sample), where the nominal
            # estimate is a third of it (measured 0.332-0.334).
            assert np.all(est[c, after] >= 0.9 * true[c, after])
            assert np.all(est[c, after] <= 1.1 * true[c, after])
            assert np.all(nom[c, after] < 0.4 * true[c, after])


def test_params_lists_the_activations_in_the_state_table():
    res = run_cli("params", "--mjcf", FILTERED_SERVO)
    assert res.returncode == 0, res.stderr
    names = [ln.split()[1] for ln in res.stdout.splitlines() if ln.startswith("   ")]
    assert names[-2:] == ["act_servo", "act_push"]


@pytest.mark.slow
def test_validate_maps_act_and_mujoco_agrees_with_the_exact_model(tmp_path):
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", FILTERED_SERVO, "--ctrl", "servo=0.02,push=0.1",
                  "--cases", "4", "--duration", "0.5", "--workers", "1", "--no-logs",
                  "--seed", "3", "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 4}
    assert s["pairs"]["mujoco_file~redundant"]["verdicts"] == {"consistent": 4}
    # The two exact forms: the same projected ODE, the same located switch (measured
    # 3.5e-18 m apart; the bound 1e-12 is RK4's O(h^4) difference of two forms, as the
    # crank-rocker's 1e-10 on a motion 100x larger).
    assert s["pairs"]["redundant~multipliers"]["lead"]["max_raw"] < 1e-12
    # A filterexact servo and a clamped intvelocity: MuJoCo's nominal order here is 1
    # (order_cap), and its observed order sits there (measured 1.0002 on every case).
    order = s["observed_order"]
    assert order["nominal"] == 1.0 and order["within_0.2_of_nominal"] == 4
    with open(out / "case_health.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    header = list(rows[0])
    assert header[-2:] == ["act_range_at", "act_range_actuator"]
    assert header[:10] == ["case", "model", "outcome", "failed_at", "min_conditioning",
                           "t_min_conditioning", "max_residual", "failure_detail",
                           "start_shift", "start_shift_coordinate"]
    # push's act = 0.1 t reaches 0.0314 at t = 0.314 s: the first sample (every 0.02 s)
    # at the bound is 0.32 s, on every model.
    assert {(r["act_range_at"], r["act_range_actuator"]) for r in rows} == {("0.32", "push")}


def test_a_keyframes_act_is_the_cases_start_and_maps_onto_mujocos_act(tmp_path):
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    path = tmp_path / "keyed.xml"
    path.write_text(FILTERED_SERVO.read_text().replace(
        "</mujoco>", '  <keyframe><key name="set" qpos="0.01 0.01" act="0.015 0.02"/>'
                     "</keyframe>\n</mujoco>"))
    m = mjcf_mechanism(path, key="set")
    # validate's cases start at the nominal state: the keyframe's act (qpos0: zero).
    q, qd, x = m.nominal_state(m.preset())
    assert list(x) == [0.015, 0.02]
    assert list(mjcf_mechanism(FILTERED_SERVO).nominal_state(m.preset())[2]) == [0.0, 0.0]
    model = mujoco.MjModel.from_xml_path(str(path))
    z = np.concatenate([q, qd, [0.011, -0.007]])[None]
    _, _, act = m.plant.mujoco_state(m.preset(), model, z)
    assert list(act[0, model.actuator_actadr]) == [0.011, -0.007]
    # simulate starts its actuator states at 0 unless --ic sets them: set, they are
    # MuJoCo's act and the exact model's activation alike, and with ctrl equal to the
    # servo's activation and a zero push both hold.
    for model_name in ("redundant", "mujoco"):
        res = run_cli("simulate", "--mjcf", path, "--key", "set", "--model", model_name,
                      "--ctrl", "servo=0.015,push=0", "--ic", "act_servo=0.015,act_push=0.02",
                      "--duration", "0.02", "--sample", "0.01", "--json")
        assert res.returncode == 0, res.stderr
        doc = json.loads(res.stdout)
        assert doc["act_servo"][0] == 0.015 and doc["act_push"][0] == 0.02
        # a' = (u - a)/tau = 0 exactly and a' = u = 0: the same doubles throughout.
        assert doc["act_servo"][-1] == 0.015 and doc["act_push"][-1] == 0.02


def test_a_keyframes_act_beyond_its_actrange_starts_clamped_with_a_warning(tmp_path):
    """MuJoCo clamps act into actrange at its first step's end: the cases start at the
    clamped value (push's range is [-0.01, 0.0314]), and the run says so."""
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    path = tmp_path / "keyed.xml"
    path.write_text(FILTERED_SERVO.read_text().replace(
        "</mujoco>", '  <keyframe><key name="set" qpos="0.01 0.01" act="0.015 0.05"/>'
                     "</keyframe>\n</mujoco>"))
    m = mjcf_mechanism(path, key="set")
    assert list(m.nominal_state(m.preset())[2]) == [0.015, 0.0314]
    assert [w for w in m.hints.warnings if "actrange" in w] == [
        "act of push=0.05 at the reference is beyond its actrange [-0.01, 0.0314]: "
        "started at 0.0314, as MuJoCo clamps act (after its first step)"]
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_step(model, data)
    assert data.act[model.actuator_actadr[1]] == 0.0314


@pytest.mark.parametrize("attribute, fragment", [
    ('nsample="4" delay="0.004"', "actuator 'push' (index 1): delay=0.004 s"),
    ('nsample="4"', "actuator 'push' (index 1): nsample=4"),
])
def test_delay_and_nsample_are_refused_in_one_line_exit_2(tmp_path, attribute, fragment):
    path = tmp_path / "late.xml"
    path.write_text(FILTERED_SERVO.read_text().replace(
        '<intvelocity name="push"', f'<intvelocity name="push" {attribute}'))
    res = run_cli("validate", "--mjcf", path, "--out", tmp_path / "run")
    assert res.returncode == 2 and fragment in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_muscle_is_refused_in_one_line_exit_2(tmp_path):
    path = tmp_path / "muscle.xml"
    path.write_text(FILTERED_SERVO.read_text().replace(
        "</actuator>", '  <muscle name="mu" joint="lead" lengthrange="-1 1"/>\n  </actuator>'))
    res = run_cli("validate", "--mjcf", path, "--out", tmp_path / "run")
    assert res.returncode == 2 and "actuator 'mu' (index 2): dyntype mjDYN_MUSCLE" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_filter_of_zero_time_constant_is_refused():
    xml = _slides('<general name="f0" joint="x1" dyntype="filter" dynprm="0" gainprm="1"/>')
    with pytest.raises(UnsupportedModelError, match=r"actuator 'f0' \(index 0\): dyntype "
                       r"filter with time constant dynprm\[0\]=0.0 \(must be > 0\)"):
        derive_mjcf(xml)


def test_a_range_on_a_state_whose_rate_depends_on_other_states_is_refused(intvelocity):
    """The projected stepper's assumptions (leaving a bound needs no location; a
    step's end value shows any crossing) hold when a ranged state's rate depends on
    itself, the held inputs and parameters only: anything else is refused in one line."""
    import dataclasses
    s = intvelocity.system
    q = s.coordinates[0]
    with pytest.raises(ValueError, match=rf"ranged state act_iv depends on {q}\b"):
        dataclasses.replace(s, actuator_rates=(s.actuator_rates[0] + q,))
    # A state of its own and the inputs: accepted.
    a = s.actuator_states[0]
    assert dataclasses.replace(s, actuator_rates=(s.inputs[0] - a,)).actuator_ranges


@pytest.mark.parametrize("actuator, us", [
    (f'<intvelocity name="iv" joint="x1" kp="{INTVEL_KP}" kv="{INTVEL_KV}" '
     f'actrange="-0.01 {HI}"/>', [0.1, 0.07, 0.02]),
    (f'<general name="s" joint="x1" dyntype="filterexact" dynprm="{TAU}" gainprm="{KP}" '
     f'biastype="affine" biasprm="0 -{KP} -{KV}" actlimited="true" actrange="-0.01 {HI}"/>',
     [0.05, 0.047, 0.02])], ids=["intvelocity", "filterexact"])
def test_a_ranged_run_takes_the_compiled_period_and_equals_the_numpy_path(actuator, us,
                                                                          monkeypatch):
    """The compiled period, a state held at its bound run with its input set where its
    rate is zero (a' = u: u = 0; a' = (u - a)/tau: u = a) and set back, and the rows
    across a bound redone by the projected stepper: the same run as the NumPy path's,
    to round-off (the kernels evaluate the same expressions compiled: 1e-12 of the
    motion; measured 0.0, identical). Held inputs putting the switch inside the run
    (t* = 0.31, 0.45 s; 0.10, 0.11 s) and after it."""
    dm = derive_mjcf(_slides(actuator))
    us = np.array(us)
    runner = FormRunner(dm.numeric(), dm.parameters)
    if runner.period_kernel() is None:
        pytest.skip("no compiled kernels (numba) here")
    # The activation's own input holds it (it enters nothing else): the held shortcut,
    # on either form's state.
    assert runner._holding_inputs == (0,)
    assert FormRunner(dm.numeric(), dm.parameters, form="multipliers")._holding_inputs == (0,)
    _, compiled = _exact_run(dm, us, 5e-3, 1.0, 0.05)
    monkeypatch.setenv("REDUCED_MODEL_KERNELS", "0")
    assert FormRunner(dm.numeric(), dm.parameters).kernel_compiled()
    _, numpy_path = _exact_run(dm, us, 5e-3, 1.0, 0.05)
    assert np.all(compiled[:2, -1, 2] == HI) and compiled[2, -1, 2] < HI
    assert _rel(compiled, numpy_path) < 1e-12, _rel(compiled, numpy_path)


def test_the_runners_step_is_the_projected_one(intvelocity):
    """FormRunner.step (which the EKF's model and the baseline's RK4 take): a step
    across the bound ends on it, its switch located, and equals the piecewise closed
    form; the plain ETDRK4 of the (projected) rate overshoots it (its end state is
    not clipped)."""
    from reduced_model.integrators import ETDRK4
    dm = intvelocity
    runner = FormRunner(dm.numeric(), dm.parameters)
    order = [str(x) for x in runner.numeric.state_order]
    k = order.index("act_iv")
    h, u = 0.01, np.array([[0.5]])
    z = np.zeros((1, len(order)))
    z[0, k] = HI - 0.3 * h * 0.5                 # reaches HI 0.3 into the step
    stepped = runner.step(z, u, h, scheme="rk4")
    assert stepped[0, k] == HI
    plain = ETDRK4(runner.rhs, np.zeros_like(runner.linear), h).step(z, u)
    assert plain[0, k] > HI


def test_a_dc_motors_current_caps_mujocos_order_as_its_actearly_does(tmp_path):
    """MuJoCo forces actearly on a DC motor (its compiler refuses actearly = false), so
    its force takes the next step's current, an O(dt) change as an activation's: its
    RK4 self-converges at order 1 (one hinge, dt 2 ms ... 0.25 ms: measured 0.96,
    0.98), and the plant caps the order there (0.1 as the order band's half)."""
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    base = """<mujoco><option gravity="0 0 0" integrator="RK4"/>
      <worldbody><body><joint name="x" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 0.01"/></body></worldbody>
      <actuator><motor name="s" joint="x"/></actuator></mujoco>"""
    spec = mujoco.MjSpec.from_string(base)
    spec.actuator("s").set_to_dcmotor(motorconst=[0.1, 0.1], resistance=1.0,
                                      inductance=[0.01, 0.0])
    model = spec.compile()
    assert model.actuator_actearly[0]
    ends = []
    for dt in (2e-3, 1e-3, 5e-4, 2.5e-4):
        model.opt.timestep = dt
        data = mujoco.MjData(model)
        data.ctrl[0] = 1.0
        for _ in range(round(0.5 / dt)):
            mujoco.mj_step(model, data)
        ends.append(np.r_[data.qpos[0], data.qvel[0], data.act[0]])
    d = np.abs(np.diff(np.array(ends), axis=0)).max(axis=1)
    observed = np.log2(d[:-1] / d[1:])
    assert np.all(np.abs(observed - 1) < 0.1), observed
    # The harness on a closed loop (the two carts) driven by the same motor.
    carts = mujoco.MjSpec.from_string(_slides('<motor name="s" joint="x1"/>'))
    carts.actuator("s").set_to_dcmotor(motorconst=[0.1, 0.1], resistance=1.0,
                                       inductance=[0.01, 0.0])
    path = tmp_path / "dc.xml"
    path.write_text(carts.to_xml())
    info, = derive_mjcf(path.read_text()).actuators
    assert info.kind == "dcmotor" and info.actearly
    assert mjcf_mechanism(path).plant.order_cap == 1.0


def test_range_reached_counts_a_state_held_at_its_bound_not_an_approach(tmp_path):
    """act_range_at counts a state exactly at a bound with its rate pointing out: a
    filter whose target is its bound (u = hi) tends to it (within 1e-12 after ~28 tau,
    which the old 1e-12 test counted) with rate 0 there, never held by the range; a
    target beyond it is clamped at t* = -tau log(1 - hi/u); a state at the bound with
    the input pointing inward leaves it."""
    from types import SimpleNamespace
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    from harness.pipeline.outcomes import range_reached, ranged_rates, ranged_states
    hi = 0.03
    path = tmp_path / "f.xml"
    path.write_text(_slides(
        f'<general name="s" joint="x1" dyntype="filter" dynprm="{TAU}" gainprm="{KP}" '
        f'biastype="affine" biasprm="0 -{KP} -{KV}" actlimited="true" actrange="-1 {hi}"/>'))
    m = mjcf_mechanism(path)
    dm = derive_mjcf(path.read_text())
    us = np.array([hi, 0.05])
    t, z = _exact_run(dm, us, 0.01, 4.0, 0.1)
    assert abs(z[0, -1, 2] - hi) < 1e-12             # the approach, as close as that
    tr = SimpleNamespace(t=t, z=z, u=np.broadcast_to(us[:, None, None], z.shape[:2] + (1,)))
    (_, lo_, hi_, label), = ranged_states(m)
    rates = ranged_rates(SimpleNamespace(mechanism=m, params=m.preset()))
    at, who = range_reached(tr, [(2, lo_, hi_, label)], rates)
    # t* = -0.1 log(1 - 0.6) = 0.0916 s: the first sample at the bound is 0.1 s.
    assert np.isnan(at[0]) and who[0] == ""
    assert at[1] == pytest.approx(0.1) and who[1] == "s"
    # At the bound, input inward (u < hi): not held.
    inward = SimpleNamespace(t=t[:2], z=np.full((1, 2, 3), hi), u=np.full((1, 2, 1), 0.0))
    assert np.isnan(range_reached(inward, [(2, lo_, hi_, label)], rates)[0][0])
