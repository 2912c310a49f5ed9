"""The Ball-and-Beam stand: declared here, run by its own closed-loop pipeline.

The stand has a controller (the LQR of the paper's section 5 under a voltage
limit), an actuator state (the armature current) and a MuJoCo plant with a C
callback, which :mod:`harness.validate`, :mod:`harness.plant` and the
``design``/``audit``/``power``/``roa``/``view``/``bench`` commands handle;
``dedicated=True`` sends every subcommand there. The state table below is the
one those modules use (:data:`reduced_model.ballbeam.STATE_NAMES`).
"""

from __future__ import annotations

from reduced_model import ballbeam as bb
from reduced_model import params as P

from .base import Mechanism, Role, StateVariable

_UNITS = dict(zip(bb.STATE_NAMES, bb.STATE_UNITS))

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
    # The sweep region scales with the chute and the equilibrium (harness.sweep.default_region);
    # the compared variables and floors are harness.validate's COMPARED and FLOORS.
    duration=2.0, sample_period=5e-3, dt=1.25e-4, mujoco_integrator="RK4", mujoco_order=2.0,
    reduced_step=6.25e-5, dedicated=True,
    notes="closed loop (LQR, voltage limit, 1 ms zero-order hold); the armature current i "
          "is an actuator state (A); see harness validate --help",
)
