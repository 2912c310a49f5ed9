"""`harness design`: the controller's design by the paper's method."""

from __future__ import annotations

import json
import sys

from . import common

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("design", help="equilibrium, first approximation, AG subsystem, "
                                      "controllability, LQR")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    common.add_design_options(p, mechanism)
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def run(args, mechanism) -> int:
    from ..api.commands import design_run
    from ..studies.design import design_text
    _, d = design_run(args, mechanism)
    if args.json:
        json.dump(d, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(design_text(d))
    return 0
