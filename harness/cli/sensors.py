"""`harness sensors`: which sensor subsets the controlled subsystem is observable from, at
one equilibrium (:mod:`harness.studies.sensors`), as JSON or a table."""

from __future__ import annotations

import json
import sys

from . import common

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("sensors", help="observability of the controlled subsystem per sensor set",
                       description="Which subsets of the sensors (the coordinates and actuator "
                                   "states; with --rates the velocities too) the controlled "
                                   "subsystem of the LQR design is observable from, at one "
                                   "equilibrium.")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    common.add_design_options(p, mechanism)
    p.add_argument("--rates", action="store_true", help="include the rates in the subsets")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def run(args, mechanism) -> int:
    from ..api.commands import sensors_run
    from ..studies.sensors import sensor_names
    design, doc = sensors_run(args, mechanism)
    names = sensor_names(mechanism, args.rates)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    lam = [complex(*e) for e in doc["eigenvalues"]]
    eq = {k: v for k, v in doc["equilibrium"].items() if k != "kind"}
    print(f"equilibrium {doc['equilibrium']['kind']}: "
          + ", ".join(f"{k}={v:.4g}" for k, v in eq.items()))
    print(f"states estimated: {', '.join(design.controlled)} (the subsystem the LQR is "
          "designed on; the dependent coordinates follow from the loop constraints)")
    print(f"test: {doc['method']}")
    labels = [f"{z.real:.4g}{z.imag:+.2g}j" if z.imag else f"{z.real:.4g}" for z in lam]
    print("modes (eigenvalues, 1/s): " + ", ".join(f"m{k + 1} = {v}" for k, v in enumerate(labels)))
    width = max(len(",".join(s["sensors"])) for s in doc["subsets"]) + 2
    print(f"{'sensors':<{width}} observable detectable margin    visibility of "
          + " ".join(f"{'m' + str(k + 1):<7}" for k in range(len(lam))))
    for s in doc["subsets"]:
        vis = " ".join(f"{v:<7.1e}" for v in s["visibility"])
        print(f"{','.join(s['sensors']):<{width}} {str(s['observable']):<10} "
              f"{str(s['detectable']):<10} {s['margin']:<9.2e} {vis}")
    print("smallest sets that suffice (observable): "
          + "; ".join(",".join(m) for m in doc["minimal"]))
    print("smallest detectable sets (unseen modes stable): "
          + "; ".join(",".join(m) for m in doc["minimal_detectable"]))
    print("units: " + ", ".join(f"{k} [{mechanism.variable(k).unit}]" for k in names))
    return 0
