"""`harness compare RUN_A RUN_B`: the cases whose verdict changed, which left or entered
agreement, and whose discrepancy grew or shrank by more than --factor, from one stored run to
another. Exit 1 on a regression only (a case that left agreement, or a discrepancy grown by
more than --factor; ``--strict``: any verdict change too), 0 otherwise, 2 for runs that
cannot be compared (not the same sweep: the model's structure, the cases, the duration,
the controls or the region differ).

It reads the runs' files only: ``harness`` dispatches it before loading any mechanism, and
nothing here imports MuJoCo, numba, sympy or the native callback (a CI step that only
compares needs no compiler)."""

from __future__ import annotations

import json
import sys

from .options import positive_float

__all__ = ["add_parser", "run", "main"]

DESCRIPTION = (
    "Compare two stored validate runs case by case (each case and model pair). Exit 1 on a "
    "regression only: a case that left agreement (its verdict consistent or same_failure in "
    "RUN_A and anything else in RUN_B), or whose largest discrepancy in a variable grew by "
    "more than --factor. A case that entered agreement is an improvement: listed, exit 0. "
    "Discrepancies that shrank by more than --factor are listed too. This is a change of "
    "contract: before, any verdict change exited 1, an improvement included; --strict keeps "
    "that rule. Both runs must be the same sweep: the same model structure (bodies, joints, "
    "inertias, loops, actuators; a renamed or re-tuned copy of a file is the same model), "
    "cases, duration, controls and region (exit 2 naming what differs); the settings a "
    "comparison pins may differ (timestep, integrator, solref/solimp, solver, MuJoCo's "
    "version). Reads the runs' files only: needs neither MuJoCo's build nor a compiler.")

EPILOG = ("exit codes: 0 no regression; 1 a regression (with --strict: any verdict change or "
          "grown discrepancy); 2 bad input or runs of different sweeps (one line naming the "
          "argument and what differs)")


def add_parser(sub, mechanism=None) -> None:
    """The subcommand's parser; `mechanism` is not used (compare needs none). It takes
    ``--mechanism`` and ``--plugin`` as every subcommand does, and ignores both."""
    p = sub.add_parser(
        "compare", help="compare two stored validate runs case by case (exit 1 on a "
                        "regression)",
        description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("run_a", metavar="RUN_A", help="the reference run directory")
    p.add_argument("run_b", metavar="RUN_B", help="the run directory to check against it")
    p.add_argument("--factor", type=positive_float("--factor"), default=2.0, metavar="F",
                   help="growth (or shrinkage) of a case's largest discrepancy in a variable "
                        "that counts (> 1; default 2); a growth beyond it is a regression")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 on any verdict change (an improvement included) or grown "
                        "discrepancy: the rule before this release")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--mechanism", metavar="NAME",
                   help="ignored: compare reads the mechanism of each run from its files")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="ignored: compare loads no mechanism")


def _tag(c) -> str:
    return {"regression": " (regression: left agreement)",
            "improvement": " (improvement: entered agreement)"}.get(c.direction, "")


def run(args, mechanism=None) -> int:
    from ..api.commands import compare_run
    result = compare_run(args)
    for warning in result.warnings:
        print(f"harness compare: warning: {warning}", file=sys.stderr)
    if args.json:
        json.dump(result.as_json(), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return result.exit_code
    f = result.factor
    for c in result.changes:
        if c.kind == "verdict":
            print(f"case {c.case} {c.pair}: verdict {c.verdict_a} -> {c.verdict_b}{_tag(c)}")
        else:
            how = f"x{c.ratio:.3g}" if c.ratio is not None else "from 0"
            what = ("grew, regression" if c.kind == "grew" else "shrank")
            print(f"case {c.case} {c.pair}: max |d{c.variable}| {c.max_a:.3g} -> "
                  f"{c.max_b:.3g} ({how}: {what}; factor {f:g})")
    n_v = len(result.of("verdict"))
    print(f"{result.rows} (case, pair) rows compared: {n_v} verdicts changed, "
          f"{len(result.of('grew'))} discrepancies grew by more than {f:g}x, "
          f"{len(result.of('shrank'))} shrank by more than {f:g}x; "
          f"{len(result.improvements)} improvements, {len(result.regressions)} regressions"
          f"{' (--strict: every verdict change counts)' if result.strict else ''}")
    return result.exit_code


def main(argv: list[str]) -> int:
    """``harness ... compare ...`` on its own: parsed and run without a mechanism (the
    command line dispatches it before loading any, see :func:`harness.cli.main`)."""
    from .options import Parser, run_command
    parser = Parser(prog="harness")
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                        help="ignored by compare")
    add_parser(parser.add_subparsers(dest="command", metavar="SUBCOMMAND"))
    args = parser.parse_args(argv)
    args.argv = argv
    return run_command("compare", run, args)
