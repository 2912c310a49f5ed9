r"""The DC motor with armature inductance in MuJoCo, for any mechanism and any number of
motors: the MuJoCo side of :mod:`reduced_model.drives`.

An MJCF file carries each motor as a stock ``<dcmotor>`` (so it opens on its own in
MuJoCo's viewer); the harness rebuilds the actuator through ``MjSpec`` for the drive
model of the plant it runs:

* ``current-ode`` (the accurate one): a ``general`` actuator with ``dyntype="user"``,
  whose activation is the armature current, gain k2, and whose rate
  :math:`(e - R_a i - k_1 \dot q)/L_a` one C function computes for every such
  actuator of every model in the process (``mjcb_act_dyn``,
  :mod:`harness.native`), reading each motor's own La, Ra, k1 from its ``dynprm``.
  MuJoCo integrates the current like any other state, so RK4 is consistent and
  k1 != k2 is representable.
* ``dcmotor`` (legacy): MuJoCo's own, with one motor constant (k1 must equal k2); its
  current update is an exponential with the speed held, exact only while dt << La/Ra,
  and RK4 mishandles it (first-order integrators only).
"""

from __future__ import annotations

from typing import Sequence

from .mechanisms.base import DCDrive, ModelError

__all__ = ["DRIVE_MODELS", "DRIVE_INTEGRATORS", "apply_drives", "install_callback",
           "stability_limit", "check_stability", "DriveError"]

DRIVE_MODELS = ("current-ode", "dcmotor")
#: MuJoCo integrators each drive model allows: RK4 integrates the dcmotor's inductance
#: state to first order only (mujoco4.md: 60 % of the steady current after 10 ms); the
#: user-dynamics current is an explicit ODE for RK4 and Euler. ``discrete`` is refused with
#: both (in one line): the drives' behaviour and order under it are not measured.
DRIVE_INTEGRATORS = {"current-ode": ("rk4", "euler"),
                     "dcmotor": ("euler", "implicitfast", "implicit")}
#: Real-axis stability limits of explicit integrators, in units of La/Ra.
_STABILITY = {"rk4": 2.785, "euler": 2.0}


class DriveError(ModelError):
    """A drive model or parameter set MuJoCo's model cannot represent (``argument``:
    ``drive``, the plant's motor model, or ``params``)."""

    default_argument = "drive"


def apply_drives(spec, drives: Sequence[DCDrive], params, model: str) -> None:
    """Rebuild every drive's actuator of `spec` as `model` (see the module docstring)."""
    import mujoco
    if model not in DRIVE_MODELS:
        raise DriveError(f"motor={model!r}: valid motor models {', '.join(DRIVE_MODELS)}",
                         argument="drive")
    for drive in drives:
        La, Ra, k1, k2 = (float(v) for v in drive.constants(params))
        act = spec.actuator(drive.actuator)
        if act is None:
            raise DriveError(f"actuator {drive.actuator!r}: not in the MJCF",
                             argument="mechanism")
        if model == "dcmotor":
            if k1 != k2:
                raise DriveError(
                    f"k1={k1!r}, k2={k2!r}: MuJoCo's dcmotor has one motor constant "
                    "(sqrt(Kt Ke) for both torque and back-EMF); k1 must equal k2",
                    argument="params")
            act.set_to_dcmotor(motorconst=[k1, k2], resistance=Ra, inductance=[La, 0.0])
        else:
            # Current as activation; rate from harness.native (armature_current.c),
            # torque k2 * i by MuJoCo's fixed gain, read at the start of each stage
            # (actearly off), so every RK4 stage sees a consistent state.
            act.dyntype = mujoco.mjtDyn.mjDYN_USER
            act.dynprm = [La, Ra, k1] + [0.0] * 7
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.gainprm = [k2] + [0.0] * 9
            act.biastype = mujoco.mjtBias.mjBIAS_NONE
            act.biasprm = [0.0] * 10
            act.actearly = 0
            act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
        limit = float(drive.limit(params))
        act.ctrlrange = [-limit, limit]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


def install_callback() -> None:
    """Build (once per machine) and set the armature-current callback (DriveError when no
    C compiler can build it)."""
    from .native import NativeBuildError, install
    try:
        install()
    except NativeBuildError as exc:
        raise DriveError(f"motor=current-ode: {exc}", argument="drive") from None


def stability_limit(drives: Sequence[DCDrive], params, integrator: str) -> float | None:
    """The largest stable timestep of an explicit `integrator` on the armature poles
    -Ra/La of `drives` (the current ODE's), or None when none limits it."""
    factor = _STABILITY.get(integrator)
    if factor is None or not drives:
        return None
    return min(factor * La / Ra for La, Ra, _, _ in (d.constants(params) for d in drives))


def check_stability(drives: Sequence[DCDrive], params, integrator: str, dt: float) -> None:
    """An explicit `integrator` at `dt` on the armature current of `drives`: DriveError
    when it is unstable (blaming ``dt``), or when no timestep a run can take would be
    stable (blaming ``params``)."""
    limit = stability_limit(drives, params, integrator)
    if limit is None:
        return
    if limit < 1e-7:
        raise DriveError(f"the armature poles -Ra/La need dt < {limit:.3g} s with "
                         f"{integrator}; use a legacy plant with MuJoCo's dcmotor",
                         argument="params")
    if dt >= limit:
        raise DriveError(f"{dt!r}: {integrator} on the armature current is unstable at dt >= "
                         f"{limit:.3g} s ({_STABILITY[integrator]:g} La/Ra); use a smaller "
                         "timestep or a legacy plant", argument="dt")

