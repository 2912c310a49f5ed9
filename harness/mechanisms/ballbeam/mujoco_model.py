"""The MuJoCo model of the stand, built from `mjcf/ballbeam.xml` for any parameter set.

The base file is edited through ``mujoco.MjSpec`` (never by copying XML): the
geometry, masses and inertias, the motor, the timestep and integrator, and the
ball variant. The loop-closure constraint's ``solref`` time constant is
``2 * timestep`` (the smallest MuJoCo's ``refsafe`` allows; mujoco4.md), with
the tight ``solimp`` of the base file.

Ball variants:

* ``paper``: slide joint ``r`` with armature J/R^2 and no spin joint: exactly
  the kinetic energy (10); the ball body keeps a tiny inertia
  (:data:`~reduced_model.params.PAPER_BALL_FRAME_INERTIA`), which the reduced
  model carries too;
* ``rolling``: a spin hinge coupled to the slide by ``spin = -r/R`` (equality
  ``rolling``), ball inertia J: rolling on the moving chute.

Motors (the armature circuit (14), :math:`L_a \\dot i = e - R_a i - k_1\\dot\\theta`,
torque :math:`k_2 i`; the current is the actuator's activation):

* ``current-ode`` (default): a ``general`` actuator with ``dyntype="user"``, gain
  k2 and the rate computed by the C callback of :mod:`harness.mechanisms.ballbeam.native` from
  ``dynprm = (La, Ra, k1)``. MuJoCo integrates the current like any other state,
  so RK4 is consistent and k1 != k2 is representable.
* ``dcmotor`` (legacy): MuJoCo's ``dcmotor`` with one constant
  :math:`K = \\sqrt{K_t K_e}` (k1 != k2 is rejected). Its current update is an
  exponential with the speed held, exact only while dt << La/Ra, and RK4
  mishandles it; allowed with the first-order integrators only.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco

from reduced_model.params import PAPER_BALL_FRAME_INERTIA, StandParameters

__all__ = ["SimOptions", "ModelError", "mjcf_path", "build_spec", "build_model", "INTEGRATORS",
           "MOTORS", "MOTOR_INTEGRATORS", "NOMINAL_ORDER", "PlantSetup", "PLANTS",
           "DEFAULT_PLANT"]

#: Integrators accepted.
INTEGRATORS = {"rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "euler": mujoco.mjtIntegrator.mjINT_EULER,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT}
MOTORS = ("current-ode", "dcmotor")
#: Integrators each motor model allows. RK4 integrates the dcmotor's inductance
#: state to first order only (mujoco4.md: 60 % of the steady current after 10 ms).
MOTOR_INTEGRATORS = {"current-ode": ("rk4", "euler"),
                     "dcmotor": ("euler", "implicitfast", "implicit")}

#: Nominal orders of convergence. With the dcmotor all three are first order.
#: Euler is the legacy default: against the reduced model it converges at a clean
#: first order (observed 0.92-0.96 from dt = 1 ms to 62.5 us under LQR), while
#: implicitfast's implicit treatment of the dcmotor's velocity derivative,
#: -K^2/R (1 - exp(-dt Ra/La)), changes its error constant across dt ~ La/Ra
#: (69 us here): its observed order wanders from 1.1 to 0.3 over the same range,
#: so Richardson extrapolation on it would be unreliable.
#:
#: RK4 with the current as an ordinary state is second order here, not fourth:
#: the loop closure's solref time constant is tied to 2 dt (the smallest refsafe
#: allows), so the constraint's softness, and with it the bias it leaves in the
#: trajectory, is O(dt^2) (measured: observed order 1.93-2.08 from 125/62.5 us
#: against the reduced model, 16 cases x 2 s under LQR).
NOMINAL_ORDER = {"rk4": 2.0, "implicitfast": 1.0, "euler": 1.0, "implicit": 1.0}


@dataclass(frozen=True)
class PlantSetup:
    """A named MuJoCo setup for `harness validate`: motor model, integrator and steps.

    ``dt`` is MuJoCo's coarse timestep (the levels halve it); ``reduced_step`` the
    reduced models' coarse step (they run at it and at half of it).
    """

    name: str
    motor: str
    integrator: str
    dt: float
    reduced_step: float
    description: str

    @property
    def order(self) -> float:
        return NOMINAL_ORDER[self.integrator]


#: The setups. ``rk4-current`` is the default: RK4 is stable on the armature
#: pole only below ~2.8 La/Ra = 193 us (NaN at 200 us), and 125 / 62.5 us is the
#: largest pair of control-period divisors that is in the asymptotic range
#: (observed order 1.93-2.08; at 142.9 / 71.4 us it scatters 2.1-3.8). The
#: reduced models take 16 / 32 steps per 1 ms period with classical RK4 (h times the
#: armature pole 0.90, within RK4's accurate range): their own error, 7e-11 rad in
#: theta over the default sweep, is far below MuJoCo's, so the reference of the
#: two-level observed order does not bend it (ETDRK4 at these steps: 4e-8 rad, half of
#: MuJoCo's in the quiet cases, which bent the order to 1.798).
PLANTS = {
    "rk4-current": PlantSetup(
        "rk4-current", "current-ode", "rk4", 1.25e-4, 6.25e-5,
        "RK4, armature current as an ordinary MuJoCo state (user dynamics, C callback); "
        "second order, asymptotic at the default steps"),
    "dcmotor-euler": PlantSetup(
        "dcmotor-euler", "dcmotor", "euler", 5e-4, 5e-4,
        "legacy: MuJoCo's dcmotor with Euler; the current is pre-asymptotic while "
        "dt >> La/Ra (69 us), so verdicts are coarse (allowance ~1e-3 rad)"),
}
DEFAULT_PLANT = "rk4-current"


TINY_INERTIA = 1e-10   # kg m^2, about axes no hinge turns (planar mechanism)
WHEEL_MASS = 0.1       # kg; centred on its axis, so it has no effect on the dynamics


class ModelError(ValueError):
    """A parameter set or option the MuJoCo model cannot represent."""


def mjcf_path() -> Path:
    env = os.environ.get("BALLBEAM_MJCF")
    if env:
        return Path(env)
    from ..base import mjcf_file
    return mjcf_file("ballbeam")


@dataclass(frozen=True)
class SimOptions:
    timestep: float = 1.25e-4
    integrator: str = "rk4"
    ball: str = "paper"
    motor: str = "current-ode"
    #: Delay of every sensor of mjcf/ballbeam.xml, s (MuJoCo's history buffer; a
    #: multiple of the timestep), and each sensor's noise standard deviation, kept in
    #: MuJoCo's ``sensor_noise`` as a record (MuJoCo does not apply it; the harness does).
    sensor_delay: float = 0.0
    sensor_noise: tuple = ()

    def __post_init__(self):
        if not (0 < self.timestep <= 2e-3):
            raise ModelError(f"dt={self.timestep!r}: the timestep must lie in (0, 2e-3] s")
        if self.motor not in MOTORS:
            raise ModelError(f"motor={self.motor!r}: valid motor models {', '.join(MOTORS)}")
        integrator = self.integrator.lower()
        if integrator not in MOTOR_INTEGRATORS[self.motor]:
            why = (" (RK4 mishandles the dcmotor's inductance)" if integrator == "rk4" else "")
            raise ModelError(f"integrator={self.integrator!r}: with the {self.motor} motor "
                             f"valid integrators are {', '.join(MOTOR_INTEGRATORS[self.motor])}"
                             + why)
        object.__setattr__(self, "integrator", integrator)
        if self.ball not in ("paper", "rolling"):
            raise ModelError(f"ball={self.ball!r}: valid variants paper, rolling")
        if self.sensor_delay:
            k = self.sensor_delay / self.timestep
            if not (self.sensor_delay > 0 and abs(k - round(k)) <= 1e-9 * max(1.0, k)):
                raise ModelError(f"delay={self.sensor_delay!r}: must be a positive multiple "
                                 f"of the timestep dt={self.timestep!r}")


def build_spec(params: StandParameters, options: SimOptions = SimOptions(), *,
               motor: bool = True) -> mujoco.MjSpec:
    """The stand's MjSpec for `params`; ``motor=False`` removes the actuator (open motor)."""
    if motor and options.motor == "dcmotor" and params.k1 != params.k2:
        raise ModelError(
            f"k1={params.k1!r}, k2={params.k2!r}: MuJoCo's dcmotor has one motor constant "
            "(sqrt(Kt Ke) for both torque and back-EMF); k1 must equal k2")
    p = params
    spec = mujoco.MjSpec.from_file(str(mjcf_path()))
    spec.option.timestep = options.timestep
    spec.option.integrator = INTEGRATORS[options.integrator]
    spec.option.gravity = [0.0, 0.0, -p.g]

    beam = spec.body("beam")
    beam.ipos = [p.L / 2, 0, 0]
    beam.mass = max(p.beam_mass, 0.0)
    I_beam = p.beam_mass * p.L**2 / 12
    beam.inertia = [TINY_INERTIA, I_beam, I_beam]
    if p.beam_mass <= 0:
        raise ModelError("beam_mass=0.0: MuJoCo needs a moving body's mass > 0; give the chute "
                         "a small mass (the reduced model gets the same)")
    chute = spec.geom("chute")
    chute.pos = [p.L / 2, 0, -(p.R + 0.005)]
    chute.size = [p.L / 2, 0.008, 0.005]
    spec.site("A").pos = [p.L, 0, 0]

    ball = spec.body("ball")
    ball.mass = p.m
    spec.geom("ball").size = [p.R, 0, 0]
    r_joint = spec.joint("r")
    if options.ball == "paper":
        ball.inertia = [PAPER_BALL_FRAME_INERTIA] * 3
        r_joint.armature = p.J / p.R**2
    else:
        ball.inertia = [p.J] * 3
        r_joint.armature = 0.0
        ball.add_joint(name="spin", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0])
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
    if p.lever_mass <= 0:
        raise ModelError("lever_mass=0.0: MuJoCo needs a moving body's mass > 0; give the lever "
                         "a small mass (the reduced model gets the same)")
    lever.pos = [p.d, 0, 0]
    lever.ipos = [0, 0, p.l / 2]
    lever.mass = p.lever_mass
    I_lever = p.lever_mass * p.l**2 / 12
    lever.inertia = [I_lever, I_lever, TINY_INERTIA]
    spec.geom("lever_rod").fromto = [0, -0.01, 0, 0, -0.01, p.l]
    spec.site("A_lever").pos = [0, 0, p.l]

    for eq in spec.equalities:
        eq.solref = [2 * options.timestep, 1.0]

    noise = dict(options.sensor_noise)
    for sensor in spec.sensors:
        sensor.noise = float(noise.get(sensor.name, 0.0))
        if options.sensor_delay:
            nsample = int(round(options.sensor_delay / options.timestep))
            sensor.nsample = nsample
            sensor.delay = nsample * options.timestep

    act = spec.actuator("motor")
    if not motor:
        spec.delete(act)
        return spec
    if options.motor == "dcmotor":
        act.set_to_dcmotor(motorconst=[p.k1, p.k2], resistance=p.Ra, inductance=[p.La, 0.0])
    else:
        # Current as activation; rate from .native (armature_current.c),
        # torque k2 * i by MuJoCo's fixed gain, read at the start of each stage
        # (actearly off), so every RK4 stage sees a consistent state.
        act.dyntype = mujoco.mjtDyn.mjDYN_USER
        act.dynprm = [p.La, p.Ra, p.k1] + [0.0] * 7
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm = [p.k2] + [0.0] * 9
        act.biastype = mujoco.mjtBias.mjBIAS_NONE
        act.biasprm = [0.0] * 10
        act.actearly = 0
        act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
    act.ctrlrange = [-p.voltage_limit, p.voltage_limit]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return spec


def build_model(params: StandParameters, options: SimOptions = SimOptions(), *,
                motor: bool = True) -> mujoco.MjModel:
    """The compiled model; installs the armature-current callback when it needs one."""
    if motor and options.motor == "current-ode":
        from .native import NativeBuildError, install
        try:
            install()
        except NativeBuildError as exc:
            raise ModelError(f"motor=current-ode: {exc}") from None
    return build_spec(params, options, motor=motor).compile()
