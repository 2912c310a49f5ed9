"""The Ball-and-Beam's command line: params, simulate, design, audit, sensors,
validate, power, roa, view, bench, mechanisms (`harness ...` with ``--mechanism
ballbeam``, the default). Its closed-loop studies run its own pipeline
(:mod:`.validate`, :mod:`.plant`, ...); the generic one serves every other mechanism.
"""

from __future__ import annotations

import argparse
import json
import sys

from reduced_model import params as P

from ... import options as opt
from ...options import CLIError, Parser
from . import options as stand_opt

MODELS_SIMULATE = ("redundant", "multipliers", "linearized", "mujoco")


def _parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="harness",
        description="Validate reduced models of the Ball-and-Beam stand against MuJoCo.")
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                        help="import MODULE first (it registers more mechanisms)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("params", help="print a parameter set")
    stand_opt.add_parameter_options(p)
    p.add_argument("--toml", action="store_true", help="print as TOML, ready to edit and feed back")

    p = sub.add_parser("simulate", help="one run of one model")
    stand_opt.add_parameter_options(p)
    stand_opt.add_design_options(p)
    p.add_argument("--model", choices=MODELS_SIMULATE, default="redundant",
                   help="which model to run (redundant)")
    p.add_argument("--ic", required=True, metavar="r=..,theta=..",
                   help="initial state: r, theta[, rdot, thetadot, i]; alpha from the constraint")
    p.add_argument("--voltage", type=float, metavar="V",
                   help="held drive voltage (open loop); without it the LQR law runs")
    p.add_argument("--duration", type=opt.positive_float("--duration"), default=2.0, metavar="S",
                   help="simulated time, s (2)")
    p.add_argument("--sample", type=opt.positive_float("--sample"), default=0.01, metavar="S",
                   help="output sample period, s (0.01)")
    p.add_argument("--control-period", type=opt.positive_float("--control-period"),
                   default=1e-3, metavar="S", help="zero-order-hold period (default 1 ms)")
    p.add_argument("--ball", choices=("paper", "rolling"), default="paper",
                   help="ball model: paper (the paper's kinetic energy (10)) or rolling (paper)")
    from .validate_cli import add_plant_options
    add_plant_options(p, reduced=False)
    from .sensors_cli import add_feedback_options
    add_feedback_options(p, seed=True)
    p.add_argument("--json", action="store_true", help="print JSON to stdout")

    p = sub.add_parser("design", help="equilibrium, first approximation, controllability, LQR")
    stand_opt.add_parameter_options(p)
    stand_opt.add_design_options(p)
    p.add_argument("--ball", choices=("paper", "rolling"), default="paper",
                   help="ball model: paper (the paper's kinetic energy (10)) or rolling (paper)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")

    p = sub.add_parser("audit", help="the paper's printed formulas against the derivation")
    stand_opt.add_parameter_options(p)
    p.add_argument("--json", action="store_true", help="print JSON to stdout")

    from ... import view
    from . import bench, power_cli, roa_cli, sensors_cli, validate_cli
    sensors_cli.add_parser(sub)
    validate_cli.add_parser(sub)
    power_cli.add_parser(sub)
    roa_cli.add_parser(sub)
    view.add_parser(sub)
    bench.add_parser(sub)
    p = sub.add_parser("mechanisms", help="list the mechanisms (--mechanism NAME)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")
    for name, p in sub.choices.items():
        p.add_argument("--mechanism", default="ballbeam", metavar="NAME",
                       help="the mechanism (ballbeam; see `harness mechanisms`)")
        p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                       help="import MODULE first (it registers more mechanisms)")
    return parser


def _cmd_params(args) -> int:
    params = stand_opt.load_params(args)
    if args.toml:
        preset = None if args.params else (args.preset or P.DEFAULT_PRESET)
        sys.stdout.write(P.parameters_to_toml(params, preset=preset))
        return 0
    name = args.params or args.preset or P.DEFAULT_PRESET
    print(f"parameter set: {name}")
    if not args.params:
        print(f"provenance: {P.PRESET_PROVENANCE[name]}")
    for field, symbol, unit, doc in P.StandParameters.field_table():
        print(f"  {field:<14} {getattr(params, field):<14.6g} {unit:<10} {symbol}: {doc}")
    return 0


def _cmd_simulate(args) -> int:
    from .simulate import format_table, make_controller, run_reduced
    params = stand_opt.load_params(args)
    x5 = stand_opt.parse_ic(args.ic)
    if args.sample > args.duration:
        raise CLIError("--sample", f"{args.sample!r}: must not exceed --duration="
                                   f"{args.duration!r}")
    if args.duration / args.sample > 1e6 or args.duration / args.control_period > 1e7:
        raise CLIError("--duration", f"{args.duration!r} s at --sample {args.sample!r} s is "
                                     f"{args.duration / args.sample:.3g} samples; at most 1e6 "
                                     "samples and 1e7 control periods")
    choice = stand_opt.design_choice(args)
    from .sensors_cli import sensor_model_from
    if args.seed and args.feedback == "state":
        raise CLIError("--seed", f"{args.seed}: seeds the sensor noise, which only "
                                 "--feedback observer has")
    sensor_model = sensor_model_from(args, args.control_period)
    controller, _ = make_controller(params, args.voltage, choice, ball=args.ball,
                                    sensor_model=sensor_model,
                                    observer=args.observer or "kalman",
                                    control_period=args.control_period, duration=args.duration)
    if args.model == "mujoco":
        from .plant import run_mujoco_single
        rec = run_mujoco_single(params, x5, controller, duration=args.duration,
                                sample=args.sample, control_period=args.control_period,
                                plant_args=args, sensor_model=sensor_model)
    else:
        rec = run_reduced(args.model, params, x5, controller, duration=args.duration,
                          sample=args.sample, control_period=args.control_period, ball=args.ball)
    if sensor_model is not None:
        rec.estimate = controller.at(rec.t)
    if args.json:
        json.dump(rec.as_json(params), sys.stdout)
        sys.stdout.write("\n")
    else:
        every = max(1, len(rec.t) // 40)
        print(format_table(rec, every))
    return 0


def _cmd_design(args) -> int:
    from .design_report import design_json, design_text
    params = stand_opt.load_params(args)
    d = design_json(params, stand_opt.design_choice(args), ball=args.ball)
    if args.json:
        json.dump(d, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(design_text(d))
    return 0


def _cmd_audit(args) -> int:
    from reduced_model.linear_design import EquilibriumError

    from .audit_report import audit_text, run_audit
    params = stand_opt.load_params(args)
    try:
        rows = run_audit(params)
    except EquilibriumError as exc:
        raise CLIError("--params" if args.params else "--preset",
                       " ".join(str(exc).split())) from None
    if args.json:
        json.dump({"rows": rows}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(audit_text(rows))
    return 0


def main(argv: list[str]) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    handlers = {"params": _cmd_params, "simulate": _cmd_simulate, "design": _cmd_design,
                "audit": _cmd_audit}
    from ... import view
    from . import bench, power_cli, roa_cli, sensors_cli, validate_cli
    handlers["sensors"] = sensors_cli.run
    handlers["validate"] = validate_cli.run
    handlers["power"] = power_cli.run
    handlers["roa"] = roa_cli.run
    handlers["view"] = view.run
    handlers["bench"] = bench.run
    from ...commands import list_mechanisms
    handlers["mechanisms"] = lambda a: list_mechanisms(a.json)
    return opt.run_command(args.command, handlers[args.command], args)

