"""The `harness` command: params, simulate, design, audit, validate, ...

``--mechanism NAME`` picks the mechanism (default ``ballbeam``, whose closed-loop
pipeline this module drives); any other goes to :mod:`harness.mechanism_cli`.
"""

from __future__ import annotations

import argparse
import json
import sys

from reduced_model import params as P

from . import options as opt
from .options import CLIError

MODELS_SIMULATE = ("redundant", "multipliers", "linearized", "mujoco")


EXIT_CODES = ("exit codes: 0 success (validate: every MuJoCo/redundant case consistent, "
              "up to the failure where both fail alike, or same_failure: both failing "
              "alike by the first sample); 1 validate: some case differs or only one "
              "side fails; 2 bad input (one line naming the argument; nothing written); "
              "130 interrupted by SIGINT/SIGTERM (the files cover the finished cases)")


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line, like every other bad input (exit 2)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("epilog", EXIT_CODES)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="harness",
        description="Validate reduced models of the Ball-and-Beam stand against MuJoCo.")
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                        help="import MODULE first (it registers more mechanisms)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("params", help="print a parameter set")
    opt.add_parameter_options(p)
    p.add_argument("--toml", action="store_true", help="print as TOML, ready to edit and feed back")

    p = sub.add_parser("simulate", help="one run of one model")
    opt.add_parameter_options(p)
    opt.add_design_options(p)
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
    opt.add_parameter_options(p)
    opt.add_design_options(p)
    p.add_argument("--ball", choices=("paper", "rolling"), default="paper",
                   help="ball model: paper (the paper's kinetic energy (10)) or rolling (paper)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")

    p = sub.add_parser("audit", help="the paper's printed formulas against the derivation")
    opt.add_parameter_options(p)
    p.add_argument("--json", action="store_true", help="print JSON to stdout")

    from . import bench, power_cli, roa_cli, sensors_cli, validate_cli, view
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


def _peek(argv: list[str], option: str) -> list[str]:
    """Every value of `option` in argv (``--opt V`` or ``--opt=V``), before parsing."""
    out = []
    for k, arg in enumerate(argv):
        if arg == option and k + 1 < len(argv):
            out.append(argv[k + 1])
        elif arg.startswith(option + "="):
            out.append(arg.split("=", 1)[1])
    return out


def _cmd_params(args) -> int:
    params = opt.load_params(args)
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
    params = opt.load_params(args)
    x5 = opt.parse_ic(args.ic)
    if args.sample > args.duration:
        raise CLIError("--sample", f"{args.sample!r}: must not exceed --duration="
                                   f"{args.duration!r}")
    if args.duration / args.sample > 1e6 or args.duration / args.control_period > 1e7:
        raise CLIError("--duration", f"{args.duration!r} s at --sample {args.sample!r} s is "
                                     f"{args.duration / args.sample:.3g} samples; at most 1e6 "
                                     "samples and 1e7 control periods")
    choice = opt.design_choice(args)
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
    params = opt.load_params(args)
    d = design_json(params, opt.design_choice(args), ball=args.ball)
    if args.json:
        json.dump(d, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(design_text(d))
    return 0


def _cmd_audit(args) -> int:
    from reduced_model.linear_design import EquilibriumError

    from .audit_report import audit_text, run_audit
    params = opt.load_params(args)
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


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), "harness")
    import importlib

    from .mechanisms import get_mechanism
    for module in _peek(argv, "--plugin"):
        try:
            importlib.import_module(module)
        except ImportError as exc:
            print(f"harness {command}: error: argument --plugin: {module!r}: cannot import "
                  f"({exc})", file=sys.stderr)
            return 2
    names = _peek(argv, "--mechanism")
    if names and names[-1] != "ballbeam":
        try:
            mechanism = get_mechanism(names[-1])
        except ValueError as exc:
            print(f"harness {command}: error: argument --mechanism: {exc}", file=sys.stderr)
            return 2
        if not mechanism.dedicated:
            from . import mechanism_cli
            return mechanism_cli.main(mechanism, argv)
    parser = _parser()
    args = parser.parse_args(argv)
    handlers = {"params": _cmd_params, "simulate": _cmd_simulate, "design": _cmd_design,
                "audit": _cmd_audit}
    from . import bench, power_cli, roa_cli, sensors_cli, validate_cli, view
    handlers["sensors"] = sensors_cli.run
    handlers["validate"] = validate_cli.run
    handlers["power"] = power_cli.run
    handlers["roa"] = roa_cli.run
    handlers["view"] = view.run
    handlers["bench"] = bench.run
    from .mechanism_cli import list_mechanisms
    handlers["mechanisms"] = lambda a: list_mechanisms(a.json)
    return opt.run_command(args.command, handlers[args.command], args)


if __name__ == "__main__":
    sys.exit(main())
