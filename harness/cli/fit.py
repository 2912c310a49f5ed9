"""`harness fit`: a mechanism's reduced-model parameters from a recorded trajectory."""

from __future__ import annotations

import json
import sys

from ..forms import reduced_models
from . import common
from .options import positive_float

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser(
        "fit", help="fit parameters of the reduced model to a recorded trajectory",
        description="Levenberg-Marquardt on the forward sensitivities: the chosen parameters "
                    "and the start's state, with standard errors, correlations and what the "
                    "record cannot separate. The record's inputs are replayed.")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    p.add_argument("--data", required=True, metavar="FILE",
                   help="a CSV (header t, any state variables, the inputs "
                        + ",".join(mechanism.inputs) + ") or a run's run.mcap")
    p.add_argument("--parameters", required=True, metavar="NAME,..",
                   help="the parameters to fit (from `harness params --toml`; a+b scales a "
                        "group together)")
    p.add_argument("--model", choices=reduced_models(mechanism), default="redundant",
                   help="the reduced model fitted (redundant)")
    p.add_argument("--noise", metavar="NAME=STD,..",
                   help="the measured columns' noise standard deviations, in their units "
                        "(unlisted ones are estimated from the fit's residuals)")
    p.add_argument("--hold", metavar="NAME,..", default=None,
                   help="start states kept instead of fitted: at the record's first sample "
                        "where measured, else coordinates at the nominal state's and rates "
                        "and actuator states at 0 (default: the actuator states the record "
                        "does not measure)")
    p.add_argument("--case", type=int, default=None, metavar="N",
                   help="with an MCAP: the kept case (default the first)")
    p.add_argument("--source", default="mujoco", metavar="MODEL",
                   help="with an MCAP: whose trajectory (mujoco)")
    p.add_argument("--step", type=positive_float("--step"), default=None, metavar="S",
                   help="the model's step (the largest divisor of the sample period not above "
                        f"{mechanism.default_plant.reduced_step:g} s)")
    p.add_argument("--richardson", metavar="FILE", default=None,
                   help="the same motion recorded at another step (a CSV or run.mcap, as "
                        "--data): Richardson's estimate of the record's own step error from "
                        "the two gives the standard errors a systematic floor")
    p.add_argument("--richardson-ratio", type=positive_float("--richardson-ratio"),
                   default=None, metavar="R",
                   help="with --richardson: its step over the record's (default 0.5: "
                        "recorded at half the record's step, the robust choice; 2: at twice "
                        "it, as validate's coarse level beside the fine one it stores)")
    p.add_argument("--richardson-order", type=positive_float("--richardson-order"),
                   default=None, metavar="P",
                   help="with --richardson: the integrator's order of convergence (the "
                        f"mechanism's MuJoCo plant's, "
                        f"{mechanism.plant.order_of(mechanism.default_plant.integrator):g})")
    p.add_argument("--max-iterations", type=int, default=40, metavar="N",
                   help="Levenberg-Marquardt iterations, 1..1000 (40)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/fit-<time>)")
    p.add_argument("--json", action="store_true", help="print fit.json to stdout")


def run(args, mechanism) -> int:
    from ..api.commands import fit_run
    from ..outputs.fit_files import fit_text

    def warn(text):
        print(f"harness fit: {text}", file=sys.stderr)

    def progress(it, cost, lam):
        print(f"harness fit: iteration {it}: chi^2 {cost:.6g}", file=sys.stderr, flush=True)
    res, rec, doc, out = fit_run(args, mechanism, warn=warn, progress=progress)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"mechanism: {mechanism.name}  model: {args.model}  data: {rec.source} "
              f"({res.samples} samples)")
        print(fit_text(res))
        if res.unidentifiable:
            print("the record cannot separate: " + "; ".join(" and ".join(g) for g in res.groups))
        print(f"{res.iterations} iterations, {'converged' if res.converged else 'NOT converged'}"
              f", {res.runs} runs, {res.wall:.1f} s; report {out / 'fit.md'}")
    return 0 if res.converged else 1
