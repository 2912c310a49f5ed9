"""`harness roa`: arguments, progress, the run directory (roa.json, roa.md, roa.png)."""

from __future__ import annotations

import json
import sys

from ..forms import reduced_models
from ..studies.roa import FIRST_REACH, S_MAX
from . import common
from ..api.commands import ROA_JSON_KEYS, plane_default as _plane_default
from .console import Progress, StopFlag
from .options import positive_float

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser(
        "roa", help="region of attraction of each model's closed loop, along rays",
        description="Along rays in a plane of initial deviations, the largest amplitude from "
                    "which each model's closed loop (the validate law, input limits and "
                    "control period) still converges: the search widens on its own up to "
                    "--s-max, then bisects.")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    common.add_design_options(p, mechanism)
    common.add_plant_options(p, mechanism)
    region = mechanism.defaults.region
    axes = ([a.name for a in region] if not callable(region)
            else list(mechanism.independent_names))
    p.add_argument("--plane", default=None, metavar="A,B",
                   help=f"two region axes from {','.join(axes)} (default "
                        f"{_plane_default(mechanism)}); the others start at the equilibrium")
    p.add_argument("--rays", type=int, default=32, metavar="N", help="rays, 4..1024 (32)")
    names = ("mujoco",) + reduced_models(mechanism)
    p.add_argument("--models", default=None, metavar="LIST",
                   help=f"comma-separated, from {','.join(names)} (all)")
    p.add_argument("--tolerance", type=float, default=0.02, metavar="S",
                   help="bisection tolerance in units of the region's half-widths, (0, 0.5] "
                        "(0.02)")
    p.add_argument("--s-max", type=float, default=S_MAX, metavar="S",
                   help=f"the widest amplitude searched, in half-widths, (0, {S_MAX:g}] "
                        f"(default {S_MAX:g}): each ray's search starts at "
                        f"{FIRST_REACH:g} and doubles while a model still converges "
                        "there, until it fails, the start meets a physical limit (the loop "
                        "cannot close, condition (3) near-singular, the mechanism's own "
                        "limit) or S; a ray still converging at S is reported as capped "
                        "and the area as a lower bound")
    p.add_argument("--horizon", type=positive_float("--horizon"), default=None, metavar="S",
                   help="simulated time per case, s (default 10 / |Re| of the slowest "
                        "closed-loop pole)")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="local worker processes (0: one per CPU; 1: run inline)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/roa-<time>)")
    p.add_argument("--json", action="store_true", help="print roa.json to stdout")


def run(args, mechanism) -> int:
    from ..api.commands import roa_run
    from ..outputs.roa_files import roa_bound_note, roa_table
    # The flag armed around the study alone: a signal before or after it exits 130 at once.
    outcome = roa_run(args, mechanism, reporter=Progress(label="roa"), stopping=StopFlag)
    result, doc, out = outcome.result, outcome.doc, outcome.out
    if args.json:
        json.dump({k: doc[k] for k in ROA_JSON_KEYS}, sys.stdout,
                  indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(roa_table(doc)))
        note = roa_bound_note(doc)
        if note:
            print(note)
        print(f"{result.evaluations} runs in {result.timings['total']:.0f} s; written to {out}/ "
              "(roa.md, roa.json, roa.png)")
    if result.interrupted:
        print("harness roa: interrupted; the files hold the brackets found so far",
              file=sys.stderr)
        return 130
    return 0
