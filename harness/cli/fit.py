"""`harness fit`: a mechanism's reduced-model parameters from a recorded trajectory."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..forms import reduced_models
from . import common
from .console import staging, study_dir
from .options import CLIError, positive_float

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
                        f"mechanism's MuJoCo plant's, {mechanism.default_plant.order:g})")
    p.add_argument("--max-iterations", type=int, default=40, metavar="N",
                   help="Levenberg-Marquardt iterations, 1..1000 (40)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/fit-<time>)")
    p.add_argument("--json", action="store_true", help="print fit.json to stdout")


def run(args, mechanism) -> int:
    from ..recorded import RecordingError, read_recording
    from ..studies.fit import FitError, fit
    from ..outputs.fit_files import fit_text, write_fit
    params = common.load_params(args, mechanism)
    if not 1 <= args.max_iterations <= 1000:
        raise CLIError("--max-iterations", f"{args.max_iterations}: must lie in 1..1000")
    if Path(args.data).suffix.lower() != ".mcap":
        for flag, value, default in (("--case", args.case, None), ("--source", args.source,
                                                                   "mujoco")):
            if value != default:
                raise CLIError(flag, f"{value!r}: applies to a run's MCAP only; {args.data!r} "
                                     "is read as CSV")
    try:
        rec = read_recording(args.data, mechanism, case=args.case, model=args.source)
    except RecordingError as exc:
        raise CLIError(exc.argument, str(exc)) from None
    companion = None
    if args.richardson is None:
        for flag, value in (("--richardson-ratio", args.richardson_ratio),
                            ("--richardson-order", args.richardson_order)):
            if value is not None:
                raise CLIError(flag, f"{value:g}: applies with --richardson FILE only")
    else:
        from ..studies.fit import Companion
        mcap = Path(args.richardson).suffix.lower() == ".mcap"
        try:
            other = read_recording(args.richardson, mechanism,
                                   case=args.case if mcap else None,
                                   model=args.source if mcap else "mujoco")
        except RecordingError as exc:
            raise CLIError("--richardson", str(exc)) from None
        companion = Companion(other, 0.5 if args.richardson_ratio is None
                              else args.richardson_ratio,
                              mechanism.default_plant.order if args.richardson_order is None
                              else args.richardson_order)
    noise = common.parse_assignments(args.noise, "--noise", list(rec.measured), positive=True)
    if companion is not None and noise:
        print("harness fit: warning: --richardson with --noise: the companion's difference "
              "from the record is taken for the step's alone, so the record's noise enters "
              "the systematic floor (4/3 of its own effect at ratio 0.5); the companion is "
              "meant for a noise-free simulated record", file=sys.stderr)
    hold = None
    if args.hold is not None:
        hold = tuple(h.strip() for h in args.hold.split(",") if h.strip())
    names = [n.strip() for n in args.parameters.split(",")]
    period = rec.period
    control = mechanism.control.control_period if mechanism.control is not None else None
    if control is not None and period > control * (1 + 1e-9):
        print(f"harness fit: warning: the record's sample period {period:g} s is longer than "
              f"the control period {control:g} s: its inputs are replayed held over each "
              "sample, which only approximates what drove the motion", file=sys.stderr)
    if args.step is not None:
        from reduced_model.integrators import steps_per
        try:
            steps_per(period, args.step, outer_name="the record's sample period",
                      inner_name="--step")
        except ValueError as exc:
            raise CLIError("--step", str(exc)) from None

    def progress(it, cost, lam):
        print(f"harness fit: iteration {it}: chi^2 {cost:.6g}", file=sys.stderr, flush=True)
    # The run directory before the fit (an unwritable place is refused now, not after
    # it), removed again if the fit refuses its data.
    existed = args.out is not None and Path(args.out).exists()
    out = study_dir(args, "fit")
    try:
        res = fit(mechanism, params, rec, names, model=args.model, step=args.step,
                  noise=noise, hold=hold, max_iterations=args.max_iterations,
                  progress=progress, companion=companion)
    except FitError as exc:
        if not existed:
            out.rmdir()
        raise CLIError(exc.argument, str(exc)) from None
    doc = res.as_json()
    for c in res.correlated_residuals:
        print(f"harness fit: warning: the residuals of {c} are not white (lag-one "
              f"autocorrelation {res.autocorrelation[c]:.2f}): the record differs from the "
              "model by more than independent noise; its standard errors count it as "
              f"{res.effective_samples[c]:.3g} effective samples of {res.samples}"
              + ("" if companion is not None else
                 ", and a bias the residuals cannot show (a simulated record's step "
                 "error) is not in them: give --richardson FILE"), file=sys.stderr)
    for c in res.overstated_floor:
        print(f"harness fit: warning: --richardson: its estimate of the record's error in "
              f"{c} is {res.systematic['residual_ratio'][c]:.3g} times the residual the fit "
              "leaves (equal for a right estimate): the companion is not in its "
              "integrator's asymptotic range, and the systematic floor overstates (a "
              "companion at a finer step does not)", file=sys.stderr)
    tmp, finish = staging(out, "--out")
    doc["run_dir"] = str(out)
    write_fit(res, tmp, doc)
    finish()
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
