"""The exact model of the xArm hand with its shipped dry friction, from rest, in both forms.

    python examples/dry_friction_xarm.py [CTRL ...]

Derives mjcf/menagerie/ufactory_xarm7/hand_friction.xml (six hinges with frictionloss 1 N m
on a one-freedom chain, every joint limited to 0..0.85 rad, all on the lower limit at qpos0),
holds ``fingers_actuator`` at each CTRL (default 150) and integrates the exact model with
its friction and limits (reduced_model.dry_friction) for 0.5 s at the accurate setup's step
(2.5e-4 s), both forms; prints the breakaway generalized force sum_j F_j |dq_j/dq_ind| at
qpos0, the events (time, kind, row and direction), the final coordinates, the friction's
work and the final mode (sliding, stuck and held-limit rows).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from reduced_model.dry_friction import (FrictionRow, FrictionRows, FrictionStepper,
                                        integrate_friction)
from reduced_model.mjcf import derive_mjcf
from reduced_model.numeric import NumericModel
from reduced_model.unilateral import UnilateralLimit

HAND = Path(__file__).resolve().parents[1] / "mjcf/menagerie/ufactory_xarm7/hand_friction.xml"


def main(ctrls) -> None:
    dm = derive_mjcf(HAND)
    nm = NumericModel(dm.system)
    p = dm.parameters
    rows = FrictionRows(
        nm, [FrictionRow(f.kind, f.name, f.value, f.bound) for f in dm.frictions],
        [UnilateralLimit(lim.kind, lim.name, lim.value, lim.range[0] + lim.margin,
                         lim.range[1] - lim.margin) for lim in dm.limits])
    q0 = np.asarray(dm.reference.coordinates, float)
    # dq/dq_ind of every coordinate at qpos0 (one independent coordinate: [1; B]).
    B = nm.dependent_velocity_matrix(q0[None], p)[0]
    dq = dict(zip(dm.system.coordinates, np.concatenate([[1.0], B[:, 0]])))
    print("coordinates", [str(c) for c in dm.system.coordinates])
    print("breakaway generalized force at qpos0:",
          float(sum(f.bound * abs(dq[f.value]) for f in dm.frictions)))
    h = 2e-3 / 8
    for form in ("redundant", "multipliers"):
        mf = form == "multipliers"
        rhs = ((lambda z, u: nm.multiplier_rhs(z, u, p)) if mf
               else (lambda z, u: nm.redundant_rhs(z, u, p)))
        dim = len(nm.multiplier_state_order if mf else nm.state_order)
        st = FrictionStepper(nm, p, rows, multiplier_form=mf, rhs=rhs, linear=np.zeros(dim),
                             h=h)
        z0 = np.concatenate([q0[None], np.zeros((1, dm.system.n + len(dm.system.actuator_states)))],
                            axis=1)
        z0 = nm.to_multiplier_state(z0, p) if mf else z0
        for ctrl in ctrls:
            res = integrate_friction(st, z0, lambda t, z: np.full((len(z), 1), ctrl),
                                     duration=0.5, control_period=h, substeps=1,
                                     sample_period=0.05)
            print(f"{form}, ctrl {ctrl:g}:")
            for e in res.extra["events"][0]:
                print(f"  {e.time:.9f} s  {e.kind:8s} {e.limit} {e.side}")
            print("  final q", res.z[0, -1, nm.layout.coords])
            print("  friction work", res.extra["friction_work"][0], "J; mode",
                  res.extra["modes"][0])


if __name__ == "__main__":
    main([float(a) for a in sys.argv[1:]] or [150.0])
