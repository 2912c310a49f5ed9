"""`harness power`: argument checking, progress, the run directory and the table."""

from __future__ import annotations

import json
import sys

from . import common
from .console import Progress, StopFlag

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    from ..studies.power import default_parameters
    p = sub.add_parser(
        "power", help="the smallest model error the validate verdict flags, per parameter",
        description="For each parameter and sign, the smallest relative error in the reduced "
                    "model (MuJoCo keeps the true parameters) that the MuJoCo/redundant verdict "
                    "of the validate sweep flags in at least --share of the cases: predicted "
                    "from the forward sensitivities and confirmed by two evaluations each "
                    "(--method sensitivity), or by bisection on a log scale; plus the share "
                    "flagged at 0.01, 0.1, 1 and 10 %%.")
    common.add_sweep_options(p, mechanism)
    p.add_argument("--parameters", metavar="a,b,..",
                   help="parameters to study, names as in `harness params --toml`, a+b for a "
                        f"group (default: {','.join(default_parameters(mechanism))})")
    p.add_argument("--share", type=float, default=0.95, metavar="F",
                   help="share of cases that must be flagged, in (0, 1] (0.95)")
    p.add_argument("--method", choices=("sensitivity", "bisection"), default="sensitivity",
                   help="sensitivity (default): each threshold predicted from the forward "
                        "sensitivities (one complex-step run per parameter) and confirmed by "
                        "an evaluation at it and at half of it; bisection: evaluations alone")
    p.add_argument("--iterations", type=int, default=4, metavar="K",
                   help="bisection halvings of a decade on the log scale, 1..10 (4: within a "
                        "factor 10^(1/16) = 1.155)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/power-<time>)")
    p.add_argument("--json", action="store_true",
                   help='print {param: {"+": rel, "-": rel, "ladder": {...}}} to stdout')


def run(args, mechanism) -> int:
    """The study, with MuJoCo's log (if it warns) in the study's directory."""
    from ..api.commands import power_run, unconfirmed_thresholds
    from ..outputs.power_files import power_table
    # The flag armed around the study alone: a signal before or after it exits 130 at once.
    outcome = power_run(args, mechanism, reporter=Progress(label="power"), stopping=StopFlag)
    result, doc, out = outcome.result, outcome.doc, outcome.out
    if args.json:
        json.dump(doc["power"], sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print("\n".join(power_table(doc)))
        print(f"{result.timings.get('evaluations', 0)} evaluations in "
              f"{result.timings['total']:.0f} s; written to {out}/ (power.md, power.json, "
              "power.png)")
    if result.interrupted:
        print("harness power: interrupted; the files hold the brackets found so far",
              file=sys.stderr)
        return 130
    unconfirmed = unconfirmed_thresholds(result)
    if unconfirmed:
        print("harness power: the linear prediction missed "
              f"{', '.join(unconfirmed)} (a parameter entering beyond first order there); "
              "their thresholds are measured by bisection from it (power.md)", file=sys.stderr)
    return 0
