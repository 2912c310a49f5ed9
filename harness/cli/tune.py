"""`harness tune --mjcf FILE --tolerance TOL`: the cheapest MuJoCo settings of your file that
keep its motion within TOL of the exact model on every case, written as FILE.tuned.xml."""

from __future__ import annotations

import json
import sys

from .. import sweep
from ..api.commands import TUNE_FIXED
from ..tolerance import DEFAULT_TOLERANCE
from .options import positive_float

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
    p.set_defaults(**TUNE_FIXED)


def run(args, mechanism) -> int:
    from ..api.commands import tune_exit_code, tune_import_options, tune_run
    from ..outputs.tune_files import tune_text
    from . import mjcf_options
    import_options = tune_import_options(mjcf_options(args.argv))
    counted = [0]

    def progress(e):
        counted[0] += 1
        if counted[0] % 25 == 0 and sys.stderr.isatty():
            print(f"harness tune: {counted[0]} settings run", file=sys.stderr, flush=True)

    def warn(text):
        print(f"harness tune: {text}", file=sys.stderr)
    res, doc, out = tune_run(args, mechanism, import_options=import_options, warn=warn,
                             progress=progress)
    if args.json:
        json.dump(doc, sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    if res.chosen is None:
        print(f"harness tune: {res.headline}", file=sys.stderr)
        return tune_exit_code(res)
    if not args.json:
        print(tune_text(res))
        print()
        print(res.diff, end="")
        print(f"wall time {res.wall:.1f} s, {len(res.evaluations)} settings run; tuned file "
              f"{res.tuned_mjcf}"
              + (f" (with {', '.join(res.tuned_files[1:])})" if res.tuned_files[1:] else "")
              + f"; report {out}/ (tune.md, tune.png, tune.json"
              f"{', MUJOCO_LOG.TXT' if (out / 'MUJOCO_LOG.TXT').exists() else ''})")
    if tune_exit_code(res):
        print("harness tune: the tuned file does not meet the tolerance when re-validated",
              file=sys.stderr)
    return tune_exit_code(res)
