"""`harness tune --mjcf FILE --tolerance TOL`: the cheapest MuJoCo settings of your file that
keep its motion within TOL of the exact model on every case, written as FILE.tuned.xml."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from .. import sweep
from ..plant import mujoco_log
from ..tolerance import DEFAULT_TOLERANCE
from . import common
from .console import study_dir
from .options import CLIError, positive_float

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    from ..studies.tune import DEFAULT_LOOP_TOLERANCE, GRID_DIVISORS, INTEGRATORS
    p = sub.add_parser(
        "tune", help="the cheapest MuJoCo settings of your MJCF that meet a tolerance",
        description="Search timestep (sample period / k, k in "
                    f"{', '.join(map(str, GRID_DIVISORS))}), integrator, the equalities' "
                    "solref/solimp and the solver's tolerance and iterations for the cheapest "
                    "settings (per-step cost plus per-iteration cost x the candidate's own "
                    "solver iterations, x steps) whose discrepancy from the exact model stays "
                    "within --tolerance on "
                    "every case; write FILE.tuned.xml and re-validate it.")
    defaults = ", ".join(f"{u} {t:g}" for u, t in DEFAULT_TOLERANCE.items())
    p.add_argument("--tolerance", dest="tolerance_spec", metavar="TOL|UNIT=TOL|NAME=TOL,..",
                   help="the largest discrepancy from the exact model you accept, as validate's "
                        f"--tolerance (default per unit: {defaults})")
    p.add_argument("--loop-tolerance", type=positive_float("--loop-tolerance"),
                   default=DEFAULT_LOOP_TOLERANCE, metavar="M",
                   help="the largest opening of the loops, max |F(q)| in m "
                        f"({DEFAULT_LOOP_TOLERANCE:g})")
    p.add_argument("--integrators", metavar="LIST", default=",".join(INTEGRATORS),
                   help=f"the integrators searched ({','.join(INTEGRATORS)})")
    p.add_argument("--write", metavar="PATH",
                   help="where the tuned file goes (FILE.tuned.xml beside FILE)")
    p.add_argument("--cases", type=int, default=None, metavar="N",
                   help=f"number of cases ({mechanism.defaults.cases})")
    p.add_argument("--sampler", choices=sweep.SAMPLERS, default="sobol",
                   help="sampling of the region (sobol)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the sampler (0)")
    p.add_argument("--duration", type=positive_float("--duration"), default=None, metavar="S",
                   help=f"simulated time per case, s ({mechanism.defaults.duration:g})")
    p.add_argument("--sample", type=positive_float("--sample"), default=None, metavar="S",
                   help="comparison sample period, s; the timestep grid divides it "
                        f"({mechanism.defaults.sample_period:g})")
    p.add_argument("--assemble", action="store_true",
                   help="run from the start the assembly closes even when it moves the "
                        "reference by more than 1e-3 (rad or m)")
    p.add_argument("--no-revalidate", action="store_true",
                   help="skip validate's run of the tuned file (the check that it meets TOL)")
    p.add_argument("--out", metavar="DIR", help="report directory (default logs/tune-<time>)")
    p.add_argument("--json", action="store_true", help="print tune.json to stdout")
    p.set_defaults(plant=None, integrator=None, dt=None, reduced_step=None, levels=2,
                   workers=1, chunk_size=0, ics=None, params=None, preset=None)


def _integrators(text: str) -> tuple[str, ...]:
    from ..studies.tune import INTEGRATORS
    names = tuple(t.strip().lower() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in INTEGRATORS]
    if bad or not names:
        raise CLIError("--integrators", f"{text!r}: choose from {', '.join(INTEGRATORS)}")
    return names


def _write_target(args) -> Path:
    src = Path(args.mjcf)
    target = Path(args.write) if args.write else src.with_name(src.stem + ".tuned.xml")
    if target.resolve() == src.resolve():
        raise CLIError("--write", f"{str(target)!r}: is the file being tuned; name another")
    if target.is_dir() or not target.parent.is_dir():
        raise CLIError("--write", f"{str(target)!r}: not a file in an existing directory")
    return target


def run(args, mechanism) -> int:
    from ..outputs.tune_files import tune_text, write_tune
    from ..studies.tune import tune
    if not getattr(args, "mjcf", None):
        raise CLIError("--mjcf", "`harness tune` tunes an MJCF of your own: give --mjcf FILE.xml")
    integrators = _integrators(args.integrators)
    if not math.isfinite(args.loop_tolerance):
        raise CLIError("--loop-tolerance", f"{args.loop_tolerance}: must be finite")
    target = _write_target(args)
    config = common.sweep_config(args, mechanism, models=("mujoco", "mujoco_file",
                                                          "redundant"))
    from . import mjcf_options
    imported = mjcf_options(args.argv)
    import_options = {}
    if imported.get("key"):
        import_options["key"] = imported["key"]
    if imported.get("independent"):
        import_options["independent"] = tuple(
            t.strip() for t in imported["independent"].split(",") if t.strip())
    if imported.get("ctrl"):
        import_options["ctrl"] = common.parse_assignments(imported["ctrl"], "--ctrl", None,
                                                          sign=True)
    if imported.get("region"):
        import_options["region"] = common.parse_assignments(imported["region"], "--region",
                                                            None, sign=True)
    for warning in config.warnings():
        print(f"harness tune: warning: {warning}", file=sys.stderr)
    existed = args.out is not None and Path(args.out).exists()
    made = [p for p in (Path(args.out) if args.out else Path("logs/x")).parents
            if not p.exists()]
    out = study_dir(args, "tune")
    counted = [0]

    def progress(e):
        counted[0] += 1
        if counted[0] % 25 == 0 and sys.stderr.isatty():
            print(f"harness tune: {counted[0]} settings run", file=sys.stderr, flush=True)
    try:
        # MuJoCo's warnings (the unstable candidates') go to the report's MUJOCO_LOG.TXT,
        # not the terminal: the report names every unstable setting itself.
        with mujoco_log(out / "MUJOCO_LOG.TXT"):
            import mujoco
            log = mujoco.MjLogConfig.get()
            log.logto_console = False
            log.set()
            res = tune(config, import_options=import_options,
                       loop_tolerance=args.loop_tolerance, write=target,
                       integrators=integrators, revalidate=not args.no_revalidate,
                       progress=progress)
    except BaseException:
        # Bad input found by the study (an equality the text does not hold): nothing
        # left behind, not even the report directory made for it.
        for d in ([] if existed else [out]) + made:
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        raise
    doc = res.as_dict()
    doc["run_dir"] = str(out)
    write_tune(res, out, doc)
    if args.json:
        json.dump(doc, sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    if res.chosen is None:
        print(f"harness tune: {res.headline}", file=sys.stderr)
        return 1
    if not args.json:
        print(tune_text(res))
        print()
        print(res.diff, end="")
        print(f"wall time {res.wall:.1f} s, {len(res.evaluations)} settings run; tuned file "
              f"{res.tuned_mjcf}; report {out}/ (tune.md, tune.png, tune.json"
              f"{', MUJOCO_LOG.TXT' if (out / 'MUJOCO_LOG.TXT').exists() else ''})")
    if res.revalidation is not None and not res.revalidation["meets"]:
        print("harness tune: the tuned file does not meet the tolerance when re-validated",
              file=sys.stderr)
        return 1
    return 0
