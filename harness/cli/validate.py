"""`harness validate`: MuJoCo against the reduced models over many initial states."""

from __future__ import annotations

import json
import sys

from ..forms import all_models
from . import common
from .console import Progress, StopFlag

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("validate", help="MuJoCo against the reduced models over many initial states",
                       description="Run every case on MuJoCo (two timesteps) and the reduced "
                                   "models under the same law, and say where they agree.")
    common.add_sweep_options(p, mechanism)
    names = all_models(mechanism)
    p.add_argument("--models", default=None, metavar="LIST",
                   help=f"comma-separated, from {','.join(names)} (all; mujoco required)")
    p.add_argument("--perturb", metavar="SPEC",
                   help="give the reduced models (only) a modified parameter set: a comma list "
                        "of name*factor or name=value, names as in `harness params --toml`, "
                        "e.g. m*1.001")
    common.add_feedback_options(p, mechanism)
    common.add_verdict_options(p, mechanism)
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the chunks on a Dask distributed cluster (extra 'distributed')")
    p.add_argument("--log-cases", choices=("worst", "all"), default="worst",
                   help="cases whose trajectories go to run.mcap / run.rrd: the worst few per "
                        "pair and a typical one (default), or all")
    p.add_argument("--no-logs", action="store_true", help="write no run.mcap / run.rrd")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/<run-id>)")
    p.add_argument("--json", action="store_true",
                   help="print summary.json (without its timing keys) to stdout")
    p.add_argument("--junit", metavar="FILE",
                   help="also write JUnit XML: one testcase per case and pair, the failing ones "
                        "with their figures (for a CI server)")


def run(args, mechanism) -> int:
    from ..api.commands import validate_run
    from ..outputs.report import console_table

    def warn(text):
        print(f"harness validate: {text}", file=sys.stderr)
    # The flag armed around the study alone: a signal before or after it exits 130 at once.
    outcome = validate_run(args, mechanism, reporter=Progress(), stopping=StopFlag, warn=warn)
    config, result, summary, run_dir = (outcome.config, outcome.result, outcome.summary,
                                        outcome.run_dir)
    interrupted, loggers = outcome.interrupted, outcome.logged
    if summary is None:
        print(f"harness validate: interrupted before any case finished; {run_dir}/ holds the "
              "logs only", file=sys.stderr)
        return 130
    if args.json:
        json.dump(summary, sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print(console_table(summary, config.mechanism))
        print(f"wall time {result.timings['total']:.1f} s; run written to {run_dir}/ "
              f"(report.md, summary.json, cases.csv{', run.mcap, run.rrd' if loggers else ''}"
              f"{', output_feedback.png' if config.feedback == 'observer' else ''})")
    if args.json:                # the table printed them; JSON on stdout: say so on stderr
        for warning in result.outcome_warnings():
            print(f"harness validate: warning: {warning}", file=sys.stderr)
    if interrupted:
        print(f"harness validate: interrupted; {summary['cases_finished']} of {config.cases} "
              "cases finished and reported", file=sys.stderr)
        return 130
    return result.exit_code
