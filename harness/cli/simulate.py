"""`harness simulate`: one run of one model, under the mechanism's closed loop or with its
inputs held (`--inputs e1=V,e2=V`)."""

from __future__ import annotations

import json
import sys

from ..api.commands import sample_default as _sample_default
from ..forms import reduced_models
from . import common
from .options import positive_float

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("simulate", help="one run of one model (held inputs, or the mechanism's "
                                        "closed loop)")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    common.add_design_options(p, mechanism)
    models = reduced_models(mechanism) + (("mujoco",) if mechanism.has_mujoco else ())
    p.add_argument("--model", choices=models, default="redundant",
                   help="which model to run (redundant)")
    settable = [v.name for v in mechanism.coordinates + mechanism.rates if v.independent] + [
        v.name for v in mechanism.actuator_states]
    p.add_argument("--ic", metavar="NAME=V,..", action="append",
                   help="initial values of " + ", ".join(settable) + " (unlisted "
                        "coordinates from the nominal state, rates and actuator states 0; "
                        "the dependent coordinates and rates from the constraints on the "
                        "nominal branch)")
    if mechanism.inputs:
        p.add_argument("--inputs", metavar="NAME=V,..", default=None,
                       help="hold the inputs (" + ", ".join(mechanism.inputs) + ") at these "
                            "values, open loop, instead of the controller (unlisted ones at 0)")
    if len(mechanism.inputs) == 1:
        p.add_argument("--voltage", type=float, metavar="V", default=None,
                       help=f"hold the input {mechanism.inputs[0]} at V (as --inputs "
                            f"{mechanism.inputs[0]}=V)")
    p.add_argument("--duration", type=positive_float("--duration"), default=None, metavar="S",
                   help=f"simulated time, s ({mechanism.defaults.duration:g})")
    p.add_argument("--sample", type=positive_float("--sample"), default=None, metavar="S",
                   help=f"output sample period, s "
                        f"({_sample_default(mechanism):g})")
    p.add_argument("--step", type=positive_float("--step"), default=None, metavar="S",
                   help=f"a reduced model's step ({mechanism.default_plant.reduced_step / 2:g}: "
                        "the finer of validate's two); MuJoCo's is --dt")
    if mechanism.control is not None:
        p.add_argument("--control-period", type=positive_float("--control-period"),
                       default=None, metavar="S",
                       help=f"zero-order-hold period, s ({mechanism.control.control_period:g})")
    if mechanism.has_mujoco:
        common.add_plant_options(p, mechanism, reduced=False)
    common.add_feedback_options(p, mechanism, seed=True)
    p.add_argument("--csv", metavar="FILE",
                   help="also write the run as CSV (t, every state variable, the inputs): "
                        "what `harness fit --data` reads")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def run(args, mechanism) -> int:
    from ..api.commands import simulate_run
    rec, params, model, step = simulate_run(args, mechanism)
    for warning in rec.warnings:
        print(f"harness simulate: warning: {warning}", file=sys.stderr)
    if args.json:
        json.dump(rec.as_json(mechanism, params), sys.stdout)
        sys.stdout.write("\n")
        return 0
    names = [c.name for c in mechanism.coordinates]
    print(f"mechanism: {mechanism.name}  model: {model}  step: {step:g} s"
          + (f"  failure: {rec.failure}" if rec.failure else ""))
    print(f"{'t [s]':>10} " + " ".join(f"{nm:>12}" for nm in names)
          + "".join(f" {nm:>9}" for nm in mechanism.inputs) + f" {'|F(q)|':>10}")
    every = max(1, len(rec.t) // 40)
    for k in range(0, len(rec.t), every):
        print(f"{rec.t[k]:10.5f} " + " ".join(f"{v:12.7f}" for v in rec.z[k, :len(names)])
              + "".join(f" {v:9.4f}" for v in rec.u[k]) + f" {rec.residual[k]:10.2e}")
    return 0
