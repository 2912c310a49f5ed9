"""`harness bench`: throughput of a mechanism's validate sweep against the machine's limit
and a plain baseline (:mod:`harness.studies.bench`); with --precision MuJoCo's
work-precision diagram (:mod:`harness.studies.precision`); with --memory the peak memory
of whole runs."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..mechanisms import DEFAULT_MECHANISM
from ..pipeline.config import ConfigError
from ..api.reading import load_params, params_label, require
from . import common
from .options import CLIError

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("bench", help="throughput against the machine's limit and a plain baseline")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    p.add_argument("--cases", type=int, default=None, metavar="N",
                   help=f"sweep size ({mechanism.defaults.cases}; with --precision 8)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help=f"horizon, s ({mechanism.defaults.duration:g}; with --precision half of "
                        "it)")
    p.add_argument("--baseline-cases", type=int, default=2, metavar="N",
                   help="cases of the plain baseline's MuJoCo loop (2)")
    p.add_argument("--baseline-duration", type=float, default=None, metavar="S",
                   help="horizon of the plain baseline's MuJoCo loop (an eighth of the "
                        "sweep's; compared per case-second)")
    p.add_argument("--no-scaling", action="store_true", help="skip the scaling measurements")
    p.add_argument("--precision", action="store_true",
                   help="instead: MuJoCo's work-precision diagram (error against a reference "
                        "vs cost per simulated second, per setup and timestep)")
    p.add_argument("--figure", metavar="FILE.png", default=None,
                   help="where --precision writes its figure (docs/work_precision.png for the "
                        "default mechanism, docs/work_precision_<name>.png otherwise)")
    p.add_argument("--memory", metavar="N,N,..", default=None,
                   help="instead: peak memory (PSS, whole process tree) of `harness validate "
                        "--cases N --duration S` as new processes, with an affine fit in N")
    p.add_argument("--memory-duration", type=float, default=None, metavar="S",
                   help="horizon of the --memory runs (a quarter of the default horizon)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def _check(args) -> None:
    for name, value, lo, hi in (("--cases", args.cases, 1, 100_000),
                                ("--baseline-cases", args.baseline_cases, 1, 64)):
        if value is not None and not lo <= value <= hi:
            raise CLIError(name, f"{value}: must lie in {lo}..{hi}")
    for name, value in (("--duration", args.duration),
                        ("--baseline-duration", args.baseline_duration),
                        ("--memory-duration", args.memory_duration)):
        if value is not None and not (np.isfinite(value) and 0 < value <= 60):
            raise CLIError(name, f"{value!r}: must lie in (0, 60] s")


def _memory_cases(text: str) -> list[int]:
    try:
        cases = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CLIError("--memory", f"{text!r}: expected case counts N,N,.. (integers)") from None
    if len(cases) < 2 or any(not 1 <= n <= 100_000 for n in cases) or len(set(cases)) < 2:
        raise CLIError("--memory", f"{text!r}: give at least two different case counts in "
                                   "1..100000")
    return cases


def _print(out: dict, lines: list[str], as_json: bool) -> int:
    if as_json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(lines))
    return 0


def _say(text: str) -> None:
    print(f"bench: {text}", file=sys.stderr)


def _run_precision(args, mechanism, params, label) -> int:
    from ..outputs.bench_files import precision_figure, precision_text
    from ..studies.bench import bench_config
    from ..studies.precision import work_precision
    cases = 8 if args.cases is None else args.cases
    duration = mechanism.defaults.duration / 2 if args.duration is None else args.duration
    config = replace(bench_config(mechanism, params, label, cases, duration, 1),
                     nthread=1).preflight()
    rows = work_precision(config)
    default = ("docs/work_precision.png" if mechanism.name == DEFAULT_MECHANISM
               else f"docs/work_precision_{mechanism.name}.png")
    path = Path(args.figure or default)
    path.parent.mkdir(parents=True, exist_ok=True)
    precision_figure(rows, path, mechanism)
    # Costs relative to the legacy setup at its own timestep (dcmotor + Euler at 500 us for
    # the stand), else to the first row.
    legacy = [p for p in mechanism.plant_setups.values() if p.drive == "dcmotor"]
    ref = next((r for r in rows for p in legacy if r.motor == "dcmotor"
                and r.integrator == p.integrator and abs(r.dt - p.dt) < 1e-12), rows[0])
    out = {"mechanism": mechanism.name, "cases": cases, "duration": duration,
           "figure": str(path), "rows": [r.as_dict() for r in rows],
           "cost_unit": "wall s per simulated case-second, one thread",
           "reference": "redundant model, RK4 at 128 steps per period"}
    return _print(out, precision_text(rows, ref, mechanism, cases, duration, path), args.json)


def run(args, mechanism) -> int:
    from ..outputs.bench_files import memory_text, throughput_text
    from ..outputs.run_files import write_run
    from ..studies.bench import bench_config, cores, measure_memory, measure_throughput
    require(mechanism, "mujoco", "bench")
    _check(args)
    params = load_params(args, mechanism)
    label = params_label(args, mechanism)
    if args.memory is not None:
        cases = _memory_cases(args.memory)
        duration = args.memory_duration or mechanism.defaults.duration / 4
        # The runs' rules before any is started (each is a validate of its own).
        try:
            bench_config(mechanism, params, label, max(cases), duration, cores()).preflight()
        except ConfigError as exc:
            if exc.argument in ("duration", "sample_period") and args.memory_duration:
                raise CLIError("--memory-duration", str(exc)) from None
            raise
        out = measure_memory(mechanism, cases, duration, say=_say)
        return _print(out, memory_text(out), args.json)
    if args.precision:
        return _run_precision(args, mechanism, params, label)
    cases = mechanism.defaults.cases if args.cases is None else args.cases
    duration = mechanism.defaults.duration if args.duration is None else args.duration
    # The sweep's rules and what it builds, before anything is measured.
    bench_config(mechanism, params, label, cases, duration, cores()).preflight()
    out = measure_throughput(
        mechanism, params, label, cases=cases, duration=duration,
        write_files=lambda result, path: write_run(result, path, table=None),
        baseline_cases=args.baseline_cases, baseline_duration=args.baseline_duration,
        scaling=not args.no_scaling, say=_say)
    return _print(out, throughput_text(out), args.json)
