"""The Ball-and-Beam stand (Krasinskiy): a declaration like every other mechanism's.

What is the stand's own: its engine statement (:mod:`reduced_model.mechanisms.ballbeam`:
T, Pi, F, Q, the armature circuit, the set points of the paper's section 5, its
parameters and presets, its paper audit), and here: the state table with the armature current
as an actuator state, the LQR of section 5 under the voltage limit (Bryson's rule,
1 ms zero-order hold), the default region (scaled with the chute), the ball leaving
the chute as its failure, the textbook linearized-constraint model as a variant, the
MJCF with its geometry and ball variants, and the mapping of a reduced state to
MuJoCo's (the lever's hinge, which closes the loop, and the rolling ball's spin are
not engine coordinates). Every study reaches it through this declaration alone.

State vector (the reported columns, and the paper's x1..x6 of ``harness design``):

=====  =========  ============================================  ======  ==========
col.   name       meaning                                       unit    paper
=====  =========  ============================================  ======  ==========
0      r          ball position along the chute, from O         m       x1
1      theta      drive-wheel angle (crank O1B from +x)         rad     x3
2      alpha      chute angle OA above the horizontal           rad     x6
3      r_dot      ball speed along the chute                    m/s     x2
4      theta_dot  drive-wheel angular speed                     rad/s   x4
5      alpha_dot  chute angular speed (dependent, from (7))     rad/s   -
6      i          armature current                              A       x5
=====  =========  ============================================  ======  ==========

MuJoCo: ``qpos``/``qvel`` of the joints of the same names, ``act`` of actuator
``motor`` (input e, its ``ctrl``); the lever's hinge ``lever`` and, for the rolling
ball, ``spin`` are set from the reduced state (:func:`_mujoco_state`).
"""

from __future__ import annotations

import math

import numpy as np

from reduced_model.mechanisms import ballbeam as bb

from .base import (CasesLayout, ControlSpec, DCDrive, EquilibriumProblem, Mechanism, ModelError,
                   ModelSpec, Option, OutputHints, PlantSpec, RegionAxis, Role, StateVariable,
                   SweepDefaults, Variant, dc_plants, mjcf_file)

#: Absolute floors of the allowance (m, rad, rad, A). The measured error
#: estimates carry the allowance; the floor only guards a case where they vanish
#: by accident (the two levels cross, or a variable is barely excited), so it
#: must sit well below the smallest model error the verdict is to see and well
#: above round-off. The smallest such effects, quietest case of 64 x 2 s between
#: exact reduced models: a 0.5 % La error moves theta by 1.9e-7 rad and i by
#: 3.3e-6 A, a 0.05 % m error r by 1.2e-7 m. The floors are about 1/20 of those:
#: theta 1e-8 rad, alpha d/L of it (1e-9), r 1e-9 m, i 1e-7 A; the same-physics
#: pair's extrapolated discrepancy is 2e-8 rad, 3e-10 m at the default settings.
FLOORS = {"r": 1e-9, "theta": 1e-8, "alpha": 1e-9, "i": 1e-7}

#: Bryson's-rule tolerances of the LQR: (r - r0 [m], r_dot [m/s], theta - theta_eq [rad],
#: theta_dot [rad/s], i - i0 [A]), and the voltage [V].
TOLERANCES = {"r": 0.01, "r_dot": 0.1, "theta": 0.2, "theta_dot": 10.0, "i": 2.0}
VOLTAGE_TOLERANCE = 3.0
#: Converged: every deviation within these of the equilibrium at the horizon.
SETTLE = {"r": 2e-3, "r_dot": 2e-2, "theta": 4e-2, "theta_dot": 0.5, "i": 0.1}
CONTROL_PERIOD = 1e-3
TINY_INERTIA = 1e-10   # kg m^2, about axes no hinge turns (planar mechanism)
WHEEL_MASS = 0.1       # kg; centred on its axis, so it has no effect on the dynamics


def _equilibrium(params: bb.StandParameters, setpoint) -> EquilibriumProblem:
    kind = setpoint.get("equilibrium") or "zero"
    fixed, guess, check = bb.equilibrium_conditions(params, kind, setpoint.get("r0"))
    return EquilibriumProblem(fixed=fixed, guess=guess, label=f"equilibrium {kind!r}",
                              check=check, setpoint={"equilibrium": kind, "r0": fixed["r"]})


def _r0(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text!r}: must be finite")
    return value


CONTROL = ControlSpec(
    equilibrium=_equilibrium,
    tolerances=TOLERANCES, input_tolerances={"e": VOLTAGE_TOLERANCE},
    limits=lambda p: {"e": (-p.voltage_limit, p.voltage_limit)},
    control_period=CONTROL_PERIOD, settle=SETTLE,
    options=(Option("equilibrium", "equilibrium to stabilize (default zero)", "zero",
                    choices=bb.EQUILIBRIA),
             Option("r0", "ball set point r0, m (default L/2)", None, parse=_r0, metavar="M")),
    controller_parameters=("voltage_limit",),
    # The observer's design assumes a 0.5 V rms disturbance held over each period; a
    # real stand reads the ball on a resistive strip (0.5 mm, an assumption stated in
    # the report) and the wheel with the Quanser 4096-count encoder.
    input_noise={"e": 0.5}, sensor_noise={"r": 5e-4},
    sensor_quantization={"theta": 2 * math.pi / 4096}, sensors=("r", "theta"),
    state_order=("r", "r_dot", "theta", "theta_dot", "i", "alpha"),
)


def _region(params: bb.StandParameters, point) -> tuple[RegionAxis, ...]:
    """Large deviations: the ball anywhere from 0.3 L short of r0 to the last 3 % of
    the chute, up to 0.1 L per second, the wheel up to 0.6 rad (far outside the
    textbook linearization alpha = d/L theta) at up to 4 rad/s, 0.3 A of current.

    The region reaches the boundary of the closed loop's region of attraction, which
    lies toward the chute's far end: there some cases lose the ball on MuJoCo and the
    exact models while the linearized-constraint model (whose region is larger,
    `harness roa`) holds it. Toward the hinge the closed loop recovers the ball from
    r = 0 on every model (`harness roa`), so the box stops at 0.3 L short of r0
    there: closer to the hinge the loop constraint carries little load, MuJoCo's
    O(dt^2) constraint bias no longer dominates its RK4 error, and its observed order
    would drift above 2 with nothing to learn about the region."""
    r0 = params.L / 2 if point is None else point["r"]
    low = max(min(0.3 * params.L, r0 - 0.1 * params.L), 0.02 * params.L)
    high = max(min(0.47 * params.L, 0.97 * params.L - r0), 0.02 * params.L)
    return (RegionAxis("r", high, below=low, label="r - r0"),
            RegionAxis("r_dot", 0.1 * params.L, label="r_dot"),
            RegionAxis("theta", 0.6, label="theta - theta_eq"),
            RegionAxis("theta_dot", 4.0, label="theta_dot"),
            RegionAxis("i", 0.3, label="i - i0"))


def order_scales(params: bb.StandParameters, region=()) -> dict[str, float]:
    """MuJoCo's observed order from the mechanical variables, each in units of its
    deviations' size: the region's reach in r, 0.1 rad of the wheel, the chute's d/L of
    that. Not the armature current: its error is dominated by its fast transients,
    whose convergence follows another rate."""
    reach = region[0].half_width if region else _region(params, None)[0].half_width
    return {"r": max(reach, 1e-3), "theta": 0.1, "alpha": 0.1 * params.d / params.L}


def _left_beam(params: bb.StandParameters, z: np.ndarray) -> np.ndarray:
    r = z[:, 0]
    return np.where((r < 0) | (r > params.L), "left_beam", "").astype(object)


def _mjcf_spec(params: bb.StandParameters, ball: str = "paper"):
    """mjcf/ballbeam.xml with `params` applied through MjSpec (never by copying XML): the
    geometry, masses and inertias, the ball variant. The harness sets the timestep,
    integrator, the loop's solref, the motor and the sensors (harness.plant)."""
    import mujoco
    p = params
    for name in ("beam_mass", "lever_mass"):
        if getattr(p, name) <= 0:
            raise ModelError(f"{name}=0.0: MuJoCo needs a moving body's mass > 0; give it a "
                             "small mass (the reduced model gets the same)")
    spec = mujoco.MjSpec.from_file(str(mjcf_file("ballbeam")))
    spec.option.gravity = [0.0, 0.0, -p.g]
    beam = spec.body("beam")
    beam.ipos = [p.L / 2, 0, 0]
    beam.mass = p.beam_mass
    I_beam = p.beam_mass * p.L**2 / 12
    beam.inertia = [TINY_INERTIA, I_beam, I_beam]
    chute = spec.geom("chute")
    chute.pos = [p.L / 2, 0, -(p.R + 0.005)]
    chute.size = [p.L / 2, 0.008, 0.005]
    spec.site("A").pos = [p.L, 0, 0]
    body = spec.body("ball")
    body.mass = p.m
    spec.geom("ball").size = [p.R, 0, 0]
    r_joint = spec.joint("r")
    if ball == "paper":
        # The paper's T (10): rolling inertia J/R^2 on the slide, no spin; the body turns
        # with the chute and needs a positive inertia, which the reduced model carries too.
        body.inertia = [bb.PAPER_BALL_FRAME_INERTIA] * 3
        r_joint.armature = p.J / p.R**2
    else:
        body.inertia = [p.J] * 3
        r_joint.armature = 0.0
        body.add_joint(name="spin", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0])
        spec.add_equality(name="rolling", type=mujoco.mjtEq.mjEQ_JOINT,
                          objtype=mujoco.mjtObj.mjOBJ_JOINT, name1="spin", name2="r",
                          data=[0.0, -1.0 / p.R] + [0.0] * 10)   # spin = -r / R
    wheel = spec.body("wheel")
    wheel.pos = [p.L - p.d, 0, -p.l]
    wheel.mass = WHEEL_MASS
    wheel.inertia = [p.J0 / 2, p.J0, p.J0 / 2]
    spec.joint("theta").damping = [p.b0, 0.0, 0.0]   # linear viscous term only
    spec.geom("wheel_disk").size = [1.2 * p.d, 0.004, 0]
    spec.geom("crank").fromto = [0, -0.005, 0, p.d, -0.005, 0]
    lever = spec.body("lever")
    lever.pos = [p.d, 0, 0]
    lever.ipos = [0, 0, p.l / 2]
    lever.mass = p.lever_mass
    I_lever = p.lever_mass * p.l**2 / 12
    lever.inertia = [I_lever, I_lever, TINY_INERTIA]
    spec.geom("lever_rod").fromto = [0, -0.01, 0, 0, -0.01, p.l]
    spec.site("A_lever").pos = [0, 0, p.l]
    return spec


def _mujoco_state(params: bb.StandParameters, model, z: np.ndarray):
    """qpos, qvel, act (batch rows) of reported states on the constraint manifold.

    The lever angle and its rate close the loop exactly: with D = A - B, the world
    lever angle phi = atan2(D_z, D_x) = pi/2 + theta + lever, and
    phi_dot = (D_x D_z' - D_z D_x') / l^2."""
    import mujoco
    z = np.atleast_2d(z)
    r, th, al, rd, thd, _, i = z.T
    # The chute's rate from the closed form of (7) (the engine's B agrees to round-off).
    ald = bb.dependent_velocity_coefficient(params, th, al) * thd
    A = bb.chute_tip(params, al)
    B = bb.crank_pin(params, th)
    D = A - B
    vA = params.L * ald[:, None] * np.column_stack([-np.sin(al), np.cos(al)])
    vB = params.d * thd[:, None] * np.column_stack([-np.sin(th), np.cos(th)])
    dD = vA - vB
    phi = np.arctan2(D[:, 1], D[:, 0])
    phid = (D[:, 0] * dD[:, 1] - D[:, 1] * dD[:, 0]) / np.sum(D * D, axis=1)
    n = z.shape[0]
    qpos, qvel, act = np.zeros((n, model.nq)), np.zeros((n, model.nv)), np.zeros((n, model.na))

    def adr(name):
        j = model.joint(name)
        return int(j.qposadr[0]), int(j.dofadr[0])
    for name, q, v in (("r", r, rd), ("theta", th, thd), ("alpha", al, ald),
                       ("lever", phi - np.pi / 2 - th, phid - thd)):
        a, b = adr(name)
        qpos[:, a], qvel[:, b] = q, v
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "spin") >= 0:
        a, b = adr("spin")
        qpos[:, a], qvel[:, b] = -r / params.R, -rd / params.R
    if model.na:
        act[:, int(model.actuator("motor").actadr[0])] = i
    return qpos, qvel, act


def _declare(ball: str = "paper") -> Mechanism:
    model = ModelSpec(
        parameters=bb.StandParameters, presets=bb.PRESETS, default_preset=bb.DEFAULT_PRESET,
        provenance=bb.PRESET_PROVENANCE,
        system=lambda: bb.stand_system(ball, "exact"),
        parameter_vector=lambda params: bb.parameter_vector(params, ball),
        coordinates=(
            StateVariable("r", "m", Role.COORDINATE, "r", True, "ball along the chute"),
            StateVariable("theta", "rad", Role.COORDINATE, "theta", True, "drive-wheel angle"),
            StateVariable("alpha", "rad", Role.COORDINATE, "alpha", False, "chute angle"),
        ),
        rates=(
            StateVariable("r_dot", "m/s", Role.RATE, "r", True, aliases=("rdot",)),
            StateVariable("theta_dot", "rad/s", Role.RATE, "theta", True,
                          aliases=("thetadot",)),
            StateVariable("alpha_dot", "rad/s", Role.RATE, "alpha", False,
                          aliases=("alphadot",)),
        ),
        actuator_states=(StateVariable("i", "A", Role.ACTUATOR, doc="armature current",
                                       actuator="motor"),),
        assembly=lambda params, qi: bb.chute_angle_closed_form(params, qi[:, 1])[:, None],
        residual=lambda params, q: bb.constraint_residual(params, q[:, 1], q[:, 2]),
        failure=_left_beam,
        variants={"linearized": Variant(
            system=lambda: bb.stand_system(ball, "linearized"),
            doc="the textbook linearized constraint alpha = (d/L) theta the paper criticizes",
            assembly=lambda params, qi: (params.d / params.L * qi[:, 1])[:, None],
            refine=False)},
        options=(Option("ball", "ball model: paper (the paper's kinetic energy (10)) or "
                                "rolling (paper)", "paper", choices=bb.BALL_SPIN_OPTIONS),),
        configure=lambda options: _declare(options.get("ball", "paper")),
        audit=bb.run_audit,
    )
    plant = PlantSpec(
        mjcf_spec=lambda params: _mjcf_spec(params, ball),
        setups=dc_plants(1.25e-4, 6.25e-5),
        drives=(DCDrive("motor", lambda p: (p.La, p.Ra, p.k1, p.k2),
                        lambda p: p.voltage_limit),),
        actuators=("motor",), mujoco_state=_mujoco_state,
        # The ball off the chute does not come back between samples: checking MuJoCo
        # once per 5 ms sample is enough, and cheaper than every 1 ms period.
        check_every="sample",
    )
    defaults = SweepDefaults(
        region=_region, compared=FLOORS, order_scales=order_scales, rank_by="theta",
        duration=2.0, sample_period=5e-3, simulate_sample_period=1e-2, cases=128,
        parameter_groups=("k1+k2",))
    hints = OutputHints(
        cases_layout=CasesLayout.PER_PAIR, log_root="stand",
        notes="closed loop (LQR, voltage limit, 1 ms zero-order hold); the armature current i "
              "is an actuator state (A)")
    return Mechanism(
        name="ballbeam",
        title="Ball-and-Beam stand (Krasinskiy): chute, lever, drive wheel, DC motor; LQR",
        model=model, plant=plant, defaults=defaults, hints=hints, control=CONTROL)


MECHANISM = _declare()
