"""The Ball-and-Beam stand: declared here in full; its command line runs its own pipeline.

The declaration says everything the generic runners (:mod:`harness.runs`)
need: the state table with the armature current as an actuator state, the LQR
of the paper's section 5 under the voltage limit as the controller hook (1 ms
zero-order hold), the ball leaving the chute as the failure check, the MuJoCo
model with its armature-current callback, and the mapping of a reduced state to
MuJoCo's (the lever's hinge, which closes the loop, and the rolling ball's spin
are not engine coordinates). The generic runners reproduce the closed-loop
pipeline's runs of the stand bit for bit (tests/test_ballbeam_mechanism.py).

Its ``commands`` hook (:mod:`.cli`) sends every subcommand to the stand's own
pipeline in this package (:mod:`.validate`, :mod:`.plant`, the ``design``/``audit``/
``power``/``roa``/``sensors``/``view``/``bench`` commands), which adds what the
generic one does not have: output feedback through an observer, the closed
loop's performance figures, the LQ cost, the textbook linearized-constraint model,
the legacy dcmotor plant, the power of the verdict and regions of attraction.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from reduced_model import ballbeam as bb
from reduced_model import params as P

from ..base import Mechanism, RegionAxis, Role, StateVariable

#: Reported columns (coordinates, rates, actuator state) -> the paper's x1..x6 order
#: (r, r_dot, theta, theta_dot, i, alpha) of reduced_model.ballbeam.STATE_NAMES.
_PAPER = np.array([0, 3, 1, 4, 6, 2])

CONTROL_PERIOD = 1e-3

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


def paper_state(z: np.ndarray) -> np.ndarray:
    """The paper's state (batch x 6) from reported columns (batch x 7)."""
    return z[:, _PAPER]


@lru_cache(maxsize=8)
def _design(params: P.StandParameters):
    from reduced_model.stand_control import design
    return design(params, "zero")


@dataclass(frozen=True)
class StandLaw:
    """The validate default's law, e = clip(e* - K (x - x*), -e_max, e_max), on reported
    columns, held over 1 ms."""

    lqr: object
    control_period: float = CONTROL_PERIOD

    def __call__(self, t: float, z: np.ndarray) -> np.ndarray:
        return self.lqr(t, paper_state(z))


def _controller(params: P.StandParameters) -> StandLaw:
    from reduced_model.stand_control import LQRController
    eq, des = _design(params)
    return StandLaw(LQRController(eq, des.K, params.voltage_limit))


def _nominal(params: P.StandParameters):
    eq, _ = _design(params)
    return (np.array([eq.r, eq.theta, eq.alpha]), np.zeros(3), np.array([eq.i]))


def _left_beam(params: P.StandParameters, z: np.ndarray) -> np.ndarray:
    r = z[:, 0]
    return np.where((r < 0) | (r > params.L), "left_beam", "").astype(object)


def _build_model(params: P.StandParameters, timestep: float, integrator: str = "RK4"):
    from .mujoco_model import SimOptions, build_model
    return build_model(params, SimOptions(timestep=timestep, integrator=integrator.lower()))


def _mujoco_state(params: P.StandParameters, model, z: np.ndarray):
    from .plant import mujoco_initial_state
    return mujoco_initial_state(params, model, paper_state(z))


def _region(params: P.StandParameters) -> tuple[RegionAxis, ...]:
    """The default sweep region (.initial_states.default_region): it scales with the
    chute and reaches from the equilibrium toward both of its ends unequally."""
    from .initial_states import default_region
    eq, _ = _design(params)
    box = default_region(params, eq.r)
    return tuple(RegionAxis(name, high, below=low) for name, high, low in
                 zip(("r", "r_dot", "theta", "theta_dot", "i"), box.half_widths, box.below))


def order_scales(params: P.StandParameters, reach: float | None = None) -> dict[str, float]:
    """MuJoCo's observed order from the mechanical variables, each in units of its
    deviations' size: the region's `reach` in r (default: the default region's), 0.1 rad
    of the wheel, the chute's d/L of that. Not the armature current: its error is
    dominated by its fast transients, whose convergence follows another rate."""
    reach = _region(params)[0].half_width if reach is None else reach
    return {"r": max(reach, 1e-3), "theta": 0.1, "alpha": 0.1 * params.d / params.L}


def _view_case(run_dir, case, models, groups, dest) -> float:
    from .view_case import view_case
    return view_case(run_dir, case, models, groups, dest)


def _commands(argv: list[str]) -> int:
    from .cli import main
    return main(argv)


MECHANISM = Mechanism(
    name="ballbeam",
    title="Ball-and-Beam stand (Krasinskiy): chute, lever, drive wheel, DC motor; LQR",
    parameters=P.StandParameters,
    presets=P.PRESETS,
    default_preset=P.DEFAULT_PRESET,
    provenance=P.PRESET_PROVENANCE,
    system=lambda: bb.stand_system("paper", "exact"),
    parameter_vector=lambda params: bb.parameter_vector(params, "paper"),
    coordinates=(
        StateVariable("r", "m", Role.COORDINATE, "r", True, "ball along the chute"),
        StateVariable("theta", "rad", Role.COORDINATE, "theta", True, "drive-wheel angle"),
        StateVariable("alpha", "rad", Role.COORDINATE, "alpha", False, "chute angle"),
    ),
    rates=(
        StateVariable("r_dot", "m/s", Role.RATE, "r", True),
        StateVariable("theta_dot", "rad/s", Role.RATE, "theta", True),
        StateVariable("alpha_dot", "rad/s", Role.RATE, "alpha", False),
    ),
    actuator_states=(
        StateVariable("i", "A", Role.ACTUATOR, doc="armature current", actuator="motor"),
    ),
    nominal=_nominal, build_model=_build_model, mujoco_state=_mujoco_state,
    controller=_controller, actuators=("motor",), failure=_left_beam,
    region=_region, compared=FLOORS, order_scales=order_scales, view_case=_view_case,
    duration=2.0, sample_period=5e-3, dt=1.25e-4, mujoco_integrator="RK4", mujoco_order=2.0,
    reduced_step=6.25e-5, commands=_commands,
    notes="closed loop (LQR, voltage limit, 1 ms zero-order hold); the armature current i "
          "is an actuator state (A); see harness validate --help",
)
