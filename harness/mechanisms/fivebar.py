"""The planar five-bar parallel manipulator (5R, DexTAR proportions): a declaration.

What is the five-bar's own: its engine statement and geometry
(:mod:`reduced_model.mechanisms.fivebar`: T, Pi, F, Q, the two armature circuits, the closed-form
assembly, inverse kinematics and singularity measures, the presets), its MJCF
(``mjcf/fivebar.xml``: one site-form ``connect`` closes the loop at P), and here: the
state table (the distal links' absolute angles are chains of MuJoCo's relative elbow
hinges), the LQR holding P at a target (``--target X,Y``) by the paper's method with
both motors, and the region of the independent states around it.

State vector (the reported columns):

=====  ===========  ===========================================  ======
col.   name         meaning                                      unit
=====  ===========  ===========================================  ======
0      theta1       proximal link 1 at A (motor 1), from +x      rad
1      theta4       proximal link 4 at E (motor 2), from +x      rad
2      theta2       distal link 2 from B, absolute (dependent)   rad
3      theta3       distal link 3 from D, absolute (dependent)   rad
4..7   *_dot        their rates (theta2_dot, theta3_dot dep.)    rad/s
8, 9   i1, i2       armature currents of motors 1 and 2          A
=====  ===========  ===========================================  ======

MuJoCo: theta1 and theta4 are the motor joints' qpos; theta2 = theta1 + elbow_B and
theta3 = theta4 + elbow_D (the elbows are hinges relative to the proximal links);
i1, i2 the activations of actuators motor1, motor2, whose ctrl are e1, e2.
"""

from __future__ import annotations

import math

import numpy as np

from reduced_model.mechanisms import fivebar as fb

from .base import (CasesLayout, ControlSpec, DCDrive, EquilibriumProblem, Mechanism, ModelSpec,
                   Option, OutputHints, PlantSpec, RegionAxis, Role, SetpointError,
                   StateVariable, SweepDefaults, dc_plants, mjcf_file)

#: Supply limit of each motor (V): a 24 V servo amplifier, assumed like the motors.
VOLTAGE_LIMIT = 24.0
#: A target is refused where either singularity measure (type 1: an arm stretched or
#: folded; type 2: the distal links collinear, condition (3)) is below this.
TARGET_MARGIN = 0.05
#: Bryson's-rule tolerances of the LQR (rad, rad/s, A) and of the voltages (V). The
#: currents are left loose and the voltages tight: the armature pole (Ra/La = 1000 1/s)
#: is already fast against the 1 ms hold, and pushing it further (tolerances 1 A, 6 V put
#: it at -3150 1/s) makes the sampled loop unstable (ZOH spectral radius 1.33). With
#: these the closed loop's slowest pole is -105 1/s, its fastest -983 1/s, and the ZOH
#: loop's spectral radius 0.89.
TOLERANCES = {"theta1": 0.01, "theta4": 0.01, "theta1_dot": 1.0, "theta4_dot": 1.0,
              "i1": 10.0, "i2": 10.0}
VOLTAGE_TOLERANCE = 2.0
#: Converged: every deviation within these of the equilibrium at the horizon.
SETTLE = {"theta1": 2e-3, "theta4": 2e-3, "theta1_dot": 2e-2, "theta4_dot": 2e-2,
          "i1": 5e-2, "i2": 5e-2}
CONTROL_PERIOD = 1e-3
#: Floors of the allowance (rad, A): about 1/20 of the smallest model error to detect
#: (a 0.05 % mass error moves the angles by ~1e-7 rad over the horizon), well above
#: round-off.
FLOORS = {"theta1": 1e-9, "theta4": 1e-9, "theta2": 1e-9, "theta3": 1e-9,
          "i1": 1e-8, "i2": 1e-8}


def _preset_of(params: fb.FiveBarParameters) -> str | None:
    return next((k for k, v in fb.PRESETS.items() if v == params), None)


def default_target(params: fb.FiveBarParameters) -> tuple[float, float]:
    """A preset's documented target; for other parameters, the point on the symmetry
    line x = 0 farthest from both kinds of singularity (a scan of 400 heights)."""
    name = _preset_of(params)
    if name is not None:
        return fb.DEFAULT_TARGETS[name]
    best, target = -1.0, None
    reach = min(params.l1 + params.l2, params.l3 + params.l4)
    for y in np.linspace(1e-3, reach, 400):
        try:
            q = fb.inverse_kinematics(params, (0.0, y))
        except ValueError:
            continue
        c = fb.conditioning(params, q)
        score = min(float(c.type1), float(c.type2))
        if score > best:
            best, target = score, (0.0, float(y))
    if target is None:
        raise ValueError("no target on the symmetry line is reachable; give --target X,Y")
    return target


def _target(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        x, y = (float(v) for v in parts)
    except ValueError:
        raise ValueError(f"{text!r}: expected X,Y (m), two numbers") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{text!r}: must be finite")
    return (x, y)


def _equilibrium(params: fb.FiveBarParameters, setpoint) -> EquilibriumProblem:
    """P held at the target at rest: theta1, theta4 from the inverse kinematics (the
    nominal working and assembly modes); theta2, theta3, the currents and the voltages
    solved by the engine, from the statics' closed form as the guess."""
    target = setpoint.get("target") or default_target(params)
    try:
        hold = fb.holding_equilibrium(params, target)
    except ValueError as exc:
        raise SetpointError(str(exc)) from None
    c = fb.conditioning(params, hold.q)
    if min(float(c.type1), float(c.type2)) < TARGET_MARGIN:
        raise SetpointError(f"target={list(target)!r}: too close to a singularity "
                            f"(type 1 {float(c.type1):.3g}, type 2 {float(c.type2):.3g}; "
                            f"both must be >= {TARGET_MARGIN})")
    t1, t4, t2, t3 = (float(v) for v in hold.q)

    def check(values) -> str:
        off = max(abs(values["theta2"] - t2), abs(values["theta3"] - t3))
        return "" if off < 1e-6 else (f"target={list(target)!r}: the equilibrium found is on "
                                      "another branch of the loop")
    return EquilibriumProblem(
        fixed={"theta1": t1, "theta4": t4},
        guess={"theta2": t2, "theta3": t3, "i1": float(hold.currents[0]),
               "i2": float(hold.currents[1]), "e1": float(hold.voltages[0]),
               "e2": float(hold.voltages[1])},
        label=f"P at {tuple(round(v, 6) for v in target)}", check=check,
        setpoint={"target": (float(target[0]), float(target[1]))})


CONTROL = ControlSpec(
    equilibrium=_equilibrium, tolerances=TOLERANCES,
    input_tolerances={"e1": VOLTAGE_TOLERANCE, "e2": VOLTAGE_TOLERANCE},
    limits=lambda p: {"e1": (-VOLTAGE_LIMIT, VOLTAGE_LIMIT),
                      "e2": (-VOLTAGE_LIMIT, VOLTAGE_LIMIT)},
    control_period=CONTROL_PERIOD, settle=SETTLE,
    options=(Option("target", "where the LQR holds the end-effector P, X,Y in m (default: "
                              "the preset's, (0, 0.15) for dextar)", None, parse=_target,
                    metavar="X,Y"),),
    # A 0.2 V rms disturbance on each supply; the motor encoders: 4096 counts a turn.
    input_noise={"e1": 0.2, "e2": 0.2},
    sensor_quantization={"theta1": 2 * math.pi / 4096, "theta4": 2 * math.pi / 4096},
    sensors=("theta1", "theta4"),
)


def _region(params: fb.FiveBarParameters, point) -> tuple[RegionAxis, ...]:
    """Around the target: each motor angle +-0.1 rad (P moves about 1.5 cm), +-1 rad/s,
    +-0.3 A; every corner of it stays well clear of both singularities at the default
    target (type-2 measure above 0.4)."""
    return (RegionAxis("theta1", 0.1, label="theta1 - theta1*"),
            RegionAxis("theta4", 0.1, label="theta4 - theta4*"),
            RegionAxis("theta1_dot", 1.0), RegionAxis("theta4_dot", 1.0),
            RegionAxis("i1", 0.3, label="i1 - i1*"), RegionAxis("i2", 0.3, label="i2 - i2*"))


def _mjcf_spec(params: fb.FiveBarParameters):
    """mjcf/fivebar.xml with `params` applied through MjSpec: base, link frames at the
    nominal configuration of the default target (so qpos0 closes the loop), inertials
    (the payload merged into link 2), rotor inertia and friction, gravity. The harness
    sets the timestep, integrator, solref and the motors (harness.drives)."""
    import mujoco
    p = params
    spec = mujoco.MjSpec.from_file(str(mjcf_file("fivebar")))
    spec.option.gravity = [0.0, -p.g, 0.0]
    try:
        t1, t4, t2, t3 = fb.inverse_kinematics(p, default_target(p))
    except ValueError:
        t1, t4, t2, t3 = (math.pi / 2,) * 4
    frames = {"link1": ((-p.a / 2, 0.0), t1, "theta1"), "link2": ((p.l1, 0.0), t2 - t1, "elbow_B"),
              "link4": ((p.a / 2, 0.0), t4, "theta4"), "link3": ((p.l4, 0.0), t3 - t4, "elbow_D")}
    inertials = fb.link_inertials(p)
    lengths = {"link1": p.l1, "link2": p.l2, "link3": p.l3, "link4": p.l4}
    for name, ((x, y), angle, joint) in frames.items():
        body = spec.body(name)
        body.pos = [x, y, 0.0]
        body.alt.euler = [0.0, 0.0, angle]
        spec.joint(joint).ref = angle
        mass, centre, izz = inertials[name]
        body.mass = max(mass, 1e-6)
        body.ipos = [centre, 0.0, 0.0]
        izz = max(izz, 1e-12)
        body.inertia = [izz / 2, izz / 2, izz]
        geom = spec.geom(name)
        z = list(geom.fromto)[2]
        geom.fromto = [0.0, 0.0, z, lengths[name], 0.0, z]
    spec.geom("payload").pos = [p.l2, 0.0, list(spec.geom("payload").pos)[2]]
    spec.site("B").pos = [p.l1, 0.0, 0.0]
    spec.site("D").pos = [p.l4, 0.0, 0.0]
    spec.site("P2").pos = [p.l2, 0.0, 0.0]
    spec.site("P3").pos = [p.l3, 0.0, 0.0]
    spec.site("A").pos = [-p.a / 2, 0.0, 0.0]
    spec.site("E").pos = [p.a / 2, 0.0, 0.0]
    for joint in ("theta1", "theta4"):
        spec.joint(joint).armature = p.J0
        spec.joint(joint).damping = [p.b0, 0.0, 0.0]
    # The keyframe holds the file's own preset; for other parameters it would not.
    for key in list(spec.keys):
        spec.delete(key)
    return spec


def _constants(p: fb.FiveBarParameters):
    return (p.La, p.Ra, p.k1, p.k2)


MECHANISM = Mechanism(
    name="fivebar",
    title="planar five-bar parallel manipulator (5R, DexTAR proportions): two DC drives, "
          "one loop closed at the end-effector; LQR holding P at a target",
    model=ModelSpec(
        parameters=fb.FiveBarParameters, presets=fb.PRESETS, default_preset=fb.DEFAULT_PRESET,
        provenance=fb.PRESET_PROVENANCE, system=fb.fivebar_system,
        parameter_vector=fb.parameter_vector,
        coordinates=(
            StateVariable("theta1", "rad", Role.COORDINATE, "theta1", True,
                          "proximal link 1 (motor 1)"),
            StateVariable("theta4", "rad", Role.COORDINATE, "theta4", True,
                          "proximal link 4 (motor 2)"),
            StateVariable("theta2", "rad", Role.COORDINATE, ("theta1", "elbow_B"), False,
                          "distal link 2, absolute"),
            StateVariable("theta3", "rad", Role.COORDINATE, ("theta4", "elbow_D"), False,
                          "distal link 3, absolute"),
        ),
        rates=(
            StateVariable("theta1_dot", "rad/s", Role.RATE, "theta1", True),
            StateVariable("theta4_dot", "rad/s", Role.RATE, "theta4", True),
            StateVariable("theta2_dot", "rad/s", Role.RATE, ("theta1", "elbow_B"), False),
            StateVariable("theta3_dot", "rad/s", Role.RATE, ("theta4", "elbow_D"), False),
        ),
        actuator_states=(
            StateVariable("i1", "A", Role.ACTUATOR, doc="armature current of motor 1",
                          actuator="motor1"),
            StateVariable("i2", "A", Role.ACTUATOR, doc="armature current of motor 2",
                          actuator="motor2"),
        ),
        # The loop closed in closed form on the nominal assembly mode (P above BD).
        assembly=lambda params, qi: np.column_stack(fb.forward_assembly(params, qi[:, 0],
                                                                        qi[:, 1]))),
    plant=PlantSpec(
        mjcf_spec=_mjcf_spec, setups=dc_plants(1.25e-4, 6.25e-5),
        drives=(DCDrive("motor1", _constants, lambda p: VOLTAGE_LIMIT),
                DCDrive("motor2", _constants, lambda p: VOLTAGE_LIMIT)),
        actuators=("motor1", "motor2"),
        # The LQR's rate feedback is strong: at solref = 2 dt the constraint's fast mode
        # leaves MuJoCo's velocities an O(dt) error that the loop turns into a first-order
        # error of the angles (error ratios 2.0 per halving over dt = 1.25e-4..3e-5 s). At
        # 6 dt the worst case of 16 halves its error by 3.9-4.2 from dt = 1.25e-4 s on (4:
        # 2.1 in the transient; 8: a larger O(dt^2) bias and 3.7).
        solref_steps=6.0),
    defaults=SweepDefaults(
        region=_region, compared=FLOORS,
        order_scales={"theta1": 0.1, "theta4": 0.1, "theta2": 0.1, "theta3": 0.1},
        rank_by="theta2", duration=1.0, sample_period=5e-3, cases=128),
    hints=OutputHints(
        cases_layout=CasesLayout.PER_PAIR, log_root="fivebar",
        notes="closed loop (LQR on both motors, +-24 V, 1 ms zero-order hold); the armature "
              "currents i1, i2 are actuator states (A); type-2 singularities fail a case as "
              "near_singular on every model"),
    control=CONTROL,
)
