"""Andrews' squeezing mechanism (Hairer & Wanner; CWI/Bari IVP test set, `andrews`).

Open loop: the motor torque ``mom`` is constant. The engine's statement is
:mod:`reduced_model.mechanisms.andrews`; the MuJoCo model is ``mjcf/andrews.xml``, whose
numbers :func:`mjcf_spec` replaces by those of the parameter set. The
coordinates are the test set's, under its names; MuJoCo's joints carry the same
names and their qpos are those angles directly.
"""

from __future__ import annotations

import numpy as np

from reduced_model.mechanisms import andrews as an

from .base import (Mechanism, ModelSpec, OutputHints, PlantSetup, PlantSpec, RegionAxis, Role,
                   StateVariable, SweepDefaults, mjcf_file)

_DOCS = {
    "beta": "crank 1 about O", "Theta": "rod 2 relative to crank 1",
    "gamma": "body 3 about B", "Phi": "body 4 relative to body 5",
    "delta": "body 5 about A", "Omega": "body 6 relative to body 7",
    "epsilon": "body 7 about A",
}


def mjcf_path():
    return mjcf_file("andrews")


def mjcf_spec(params: an.AndrewsParameters):
    """mjcf/andrews.xml with `params` applied through MjSpec (the harness sets the timestep,
    the integrator and the loops' solref, tied to the step: solref = 2 dt, the smallest
    MuJoCo's refsafe allows, so their softness vanishes as dt -> 0)."""
    import mujoco
    p = params
    spec = mujoco.MjSpec.from_file(str(mjcf_path()))

    def body(name, pos, mass, inertia, com):
        b = spec.body(name)
        if pos is not None:
            b.pos = [pos[0], pos[1], 0.0]
        b.mass = mass
        b.ipos = [com[0], com[1], 0.0]
        b.inertia = [inertia / 2, inertia / 2, inertia]

    body("crank1", (0.0, 0.0), p.m1, p.i1, (p.ra, 0.0))
    body("rod2", (p.rr, 0.0), p.m2, p.i2, (-p.da, 0.0))
    body("body3", (p.xb, p.yb), p.m3, p.i3, (p.sb, -p.sa))
    body("body5", (p.xa, p.ya), p.m5, p.i5, (p.ta, p.tb))
    body("body4", (p.zt, 0.0), p.m4, p.i4, (0.0, -(p.e - p.ea)))
    body("body7", (p.xa, p.ya), p.m7, p.i7, (p.ub, -p.ua))
    body("body6", (0.0, -p.u), p.m6, p.i6, (p.zf - p.fa, 0.0))
    for name, xy in (("P2", (-p.d, 0.0)), ("P3", (0.0, -p.ss)), ("D", (p.sd, -p.sc)),
                     ("P4", (0.0, -p.e)), ("P6", (p.zf, 0.0)), ("A", (p.xa, p.ya)),
                     ("B", (p.xb, p.yb)), ("C", (p.xc, p.yc))):
        spec.site(name).pos = [xy[0], xy[1], 0.0]
    tendon = spec.tendon("spring")
    tendon.stiffness = [p.c0, 0.0, 0.0]     # MuJoCo 4: polynomial coefficients
    tendon.springlength = [p.l0, p.l0]
    act = spec.actuator("mom")
    bias = list(act.biasprm)
    bias[0] = p.mom
    act.biasprm = bias
    return spec


def nominal(params: an.AndrewsParameters):
    """The test set's consistent initial state (at rest); for other parameters the
    dependent angles are re-closed by :func:`harness.runs.assemble`."""
    return np.array(an.CONSISTENT_INITIAL_ANGLES), np.zeros(7)


MECHANISM = Mechanism(
    name="andrews",
    title="Andrews' squeezing mechanism (Hairer & Wanner; CWI IVP test set): 7 bodies, "
          "6 constraints, open loop",
    model=ModelSpec(
        parameters=an.AndrewsParameters, presets=an.PRESETS, default_preset=an.DEFAULT_PRESET,
        provenance=an.PRESET_PROVENANCE, system=an.andrews_system,
        parameter_vector=an.parameter_vector,
        coordinates=tuple(StateVariable(c, "rad", Role.COORDINATE, c, c == "beta", _DOCS[c])
                          for c in an.COORDINATES),
        rates=tuple(StateVariable(f"{c}_dot", "rad/s", Role.RATE, c, c == "beta")
                    for c in an.COORDINATES),
        nominal=nominal),
    plant=PlantSpec(
        mjcf_spec=mjcf_spec,
        setups=(PlantSetup("rk4", "rk4", 5e-6, 1e-6, "RK4 at the mechanism's steps"),)),
    defaults=SweepDefaults(
        # The crank's start: +-0.2 rad about the test set's angle, up to +-100 rad/s.
        region=(RegionAxis("beta", 0.2), RegionAxis("beta_dot", 100.0)),
        compared={c: 1e-10 for c in an.COORDINATES},
        duration=0.03, sample_period=1e-4, cases=32),
    hints=OutputHints(notes="open loop: constant motor torque mom, spring c0/l0, no gravity"),
)
