"""`harness validate`: MuJoCo against the reduced models over many initial states."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

from ..forms import all_models, runner
from ..mechanisms import DEFAULT_MECHANISM
from ..plant import mujoco_log
from . import common
from .console import Progress, StopFlag, make_pool, run_dir_for, staging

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


def _warm_models(config) -> None:
    """Generate (first run) or load the reduced models' code in the parent, so the
    workers find it cached instead of each deriving it at once."""
    for name in config.reduced_models:
        runner(config.mechanism, name, config.params).period_kernel()


def _check_junit(path: str | None) -> None:
    """Before the run: a --junit file must be writable where it is named."""
    if path is None:
        return
    target = Path(path)
    if target.is_dir():
        raise common.CLIError("--junit", f"{path!r}: is a directory; name the XML file")
    if not target.parent.is_dir():
        raise common.CLIError("--junit", f"{path!r}: no directory {str(target.parent)!r}")
    if not os.access(target.parent, os.W_OK):
        raise common.CLIError("--junit", f"{path!r}: directory not writable")


def run(args, mechanism) -> int:
    _check_junit(args.junit)
    config = common.sweep_config(args, mechanism)
    stem = (f"csv-{Path(config.ics_label).stem}" if config.ics is not None
            else f"{config.sampler}{config.seed}")
    if mechanism.name != DEFAULT_MECHANISM:
        stem = f"{mechanism.name}-{stem}"
    run_dir = run_dir_for(args, stem)
    for warning in config.warnings():       # also in summary.json
        print(f"harness validate: warning: {warning}", file=sys.stderr)
    _warm_models(config)
    tmp, finish = staging(run_dir, "--out" if args.out else "logs/")
    with mujoco_log(tmp / "MUJOCO_LOG.TXT"):       # the workers inherit the route
        try:
            pool = make_pool(args, config)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return _run(args, config, run_dir, tmp, finish, pool)


def _run(args, config, run_dir, tmp, finish, pool) -> int:
    from ..outputs.cases import CaseTable
    from ..outputs.mcap import McapLog
    from ..outputs.report import console_table
    from ..outputs.rerun import RerunLog
    from ..outputs.run_files import write_run
    from ..studies.validate import run_validation
    tables = {}
    loggers = []
    try:
        if not args.no_logs:
            loggers = [McapLog(tmp / "run.mcap", config.mechanism, config.params, config.models,
                               config.as_dict(), config.pair_keys),
                       RerunLog(tmp / "run.rrd", config.mechanism, config.params,
                                config.models)]
    except BaseException:
        pool.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
        raise

    def on_chunk(result, part):
        if "cases" not in tables:
            tables["cases"] = CaseTable(tmp, config, result.deviations)
        tables["cases"].write_part(part)
        for log in loggers:
            log.write_chunk(part)

    progress = Progress()
    try:
        with StopFlag() as stop:
            result = run_validation(config, reporter=progress, executor=pool.executor,
                                    on_chunk=on_chunk, stop=stop, respawn=pool.respawn,
                                    lost_worker_retries=pool.lost_worker_retries,
                                    worker_progress=pool.progress)
        interrupted = stop.signal is not None or not result.done.all()
        progress.close()
        kept = result.kept_cases() if result.kept else {}
        for log in loggers:
            log.close(kept=kept, interrupted=interrupted)
        summary = (write_run(result, tmp, table=tables.get("cases"), interrupted=interrupted)
                   if result.done.any() else None)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        pool.shutdown()
    finish()
    if summary is not None and args.junit:
        from ..outputs.junit import write_junit
        write_junit(run_dir, Path(args.junit))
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

