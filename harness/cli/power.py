"""`harness power`: argument checking, progress, the run directory and the table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from . import common
from .console import Progress, StopFlag, make_pool, study_dir
from .options import CLIError

__all__ = ["add_parser", "run", "table"]


def _steps_text(cfg: dict) -> str:
    """The redundant model's steps as the report's header names them: its first pair, then
    the refined one where a case's own error does not serve the allowance."""
    fine = ", ".join(f"{h:.4g}" for h in cfg["reduced_steps"]) + " s"
    first = (cfg.get("reduced_first_steps") or {}).get("redundant")
    if not first:
        return fine
    return (", ".join(f"{h:.4g}" for h in first) + f" s first, then {fine} where a case's "
            "own error does not serve the allowance")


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


def _power_config(args, mechanism):
    from ..perturb import PerturbationError
    from ..studies.power import PowerConfig, check_parameter, default_parameters
    vc = common.sweep_config(args, mechanism, models=("mujoco", "redundant"))
    names = (tuple(n.strip() for n in args.parameters.split(",") if n.strip())
             if args.parameters else default_parameters(mechanism))
    if not names:
        raise CLIError("--parameters", f"{args.parameters!r}: no parameter named")
    for n in names:
        try:
            check_parameter(mechanism, n)
        except PerturbationError as exc:
            raise CLIError("--parameters", str(exc)) from None
    if len(set(names)) != len(names):
        raise CLIError("--parameters", f"{args.parameters!r}: a parameter is named twice")
    if not (np.isfinite(args.share) and 0 < args.share <= 1):
        raise CLIError("--share", f"{args.share!r}: must lie in (0, 1]")
    if not 1 <= args.iterations <= 10:
        raise CLIError("--iterations", f"{args.iterations}: must lie in 1..10")
    # One evaluation holds the redundant model's two levels over every case, and the
    # MuJoCo reference travels with each task (states, inputs, residual, conditioning).
    samples = int(round(vc.duration / vc.sample_period)) + 1
    cols = len(mechanism.state_names) + len(mechanism.inputs) + 2
    nbytes = vc.cases * samples * cols * 8 * 4
    if nbytes > common.MAX_CHUNK_BYTES:
        raise CLIError("--cases", f"{vc.cases} cases x {samples} samples would hold "
                                  f"{nbytes / 2**30:.1f} GiB per evaluation (at most 4 GiB); "
                                  "fewer cases or a shorter --duration")
    if args.method == "sensitivity" and vc.feedback == "observer":
        raise CLIError("--method", "sensitivity: the observer's law carries no derivative; "
                                   "use --method bisection with --feedback observer")
    if (args.method == "sensitivity" and vc.law is not None
            and not hasattr(vc.law, "jacobian")):
        raise CLIError("--method", f"sensitivity: {mechanism.name}'s own law has no "
                                   "jacobian(t, z), so its derivative is unknown; use "
                                   "--method bisection")
    return PowerConfig(validate=vc, parameters=names, share=args.share,
                       iterations=args.iterations, method=args.method)


def _pct(v) -> str:
    return "n/a" if v is None or v != v else f"{100 * v:.3g} %"


def _threshold(v) -> str:
    from ..studies.power import SMALLEST
    if not v:
        return "> 50 %"
    # At the search's lower end nothing failed below it: an upper bound only.
    return f"<= {_pct(v)}" if v <= SMALLEST else _pct(v)


def table(result) -> list[str]:
    """The power table as Markdown rows (also the console output)."""
    from ..studies.power import LADDER
    share = result.config.share
    head = ("| parameter | smallest flagged +err | smallest flagged -err | "
            + " | ".join(f"share at +-{100 * e:g} %" for e in LADDER) + " |")
    rows = [head, "|" + "---|" * (3 + len(LADDER))]
    for p in result.config.parameters:
        if p not in result.thresholds:
            continue
        th = result.thresholds[p]
        lad = result.ladder[p]
        rows.append(f"| {p} | {_threshold(th['+'])} | {_threshold(th['-'])} | "
                    + " | ".join(f"{_pct(lad['+'].get(e))} / {_pct(lad['-'].get(e))}"
                                 for e in LADDER) + " |")
    if result.confirmation:
        rows.append("")
        rows.append("Predicted from the forward sensitivities (the ladder's shares too) and "
                    "confirmed by the validate rule: share flagged at the threshold / at half "
                    "of it:")
        rows.append("")
        rows.append("| parameter | + at / at half | - at / at half | confirmed |")
        rows.append("|---|---|---|---|")
        for p in result.config.parameters:
            c = result.confirmation.get(p)
            if c is None:
                continue
            rows.append(f"| {p} | " + " | ".join(
                f"{_pct(c[s]['share_at'])} / {_pct(c[s]['share_at_half'])}" for s in "+-")
                + " | " + ", ".join(f"{s} yes" if c[s]["confirmed"] else
                                    f"{s} no, bisection: {_threshold(c[s].get('measured'))}"
                                    if "measured" in c[s] else f"{s} no"
                                    for s in "+-") + " |")
    rows.append("")
    rows.append(f"Flagged: the MuJoCo/redundant verdict is not `consistent` (nor "
                f"`same_failure`) in >= {share:.0%} of {result.cases} cases. True model "
                f"flagged in {result.true_model_flagged} of {result.cases} cases."
                + (f" MuJoCo fails in {result.mujoco_failures} cases; there the verdict "
                   "compares the trajectories up to the failure."
                   if result.mujoco_failures else "")
                + (" **Interrupted: the thresholds are the brackets found so far.**"
                   if result.interrupted else ""))
    return rows


def _figure(result, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [n for n in result.config.parameters if n in result.thresholds]
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7.5, 0.35 * len(names) + 1.6))
    for sign, off, colour in (("+", -0.18, "tab:red"), ("-", 0.18, "tab:blue")):
        vals = [result.thresholds[n][sign] for n in names]
        shown = [v if v else 0.5 for v in vals]
        bars = ax.barh(y + off, shown, height=0.34, color=colour,
                       label=f"{sign} error", alpha=0.85)
        for b, v in zip(bars, vals):
            if not v:
                b.set_hatch("//")
                b.set_alpha(0.3)
    ax.set_xscale("log")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlabel(f"smallest relative error flagged in >= {result.config.share:.0%} of cases "
                  "(hatched: > 50 %)")
    ax.set_xlim(1e-6, 1)
    ax.grid(axis="x", which="both", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{result.config.validate.mechanism.name}: what the MuJoCo/redundant verdict "
                 "sees", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(result, out: Path) -> dict:
    from ..studies.power import settings
    vc = result.config.validate
    doc = {"power": result.as_json(), "settings": settings(vc), "study": result.config.as_dict(),
           "true_model_flagged": result.true_model_flagged, "cases": result.cases,
           "mujoco_failures": result.mujoco_failures, "interrupted": result.interrupted,
           "confirmation": result.confirmation,
           "chunk_retries": result.retries, "mechanism": vc.mechanism.name,
           "evaluations": {p: {s: {repr(e): v for e, v in sorted(d.items())}
                               for s, d in signs.items()}
                           for p, signs in result.evaluations.items()},
           "timing": {"seconds": {k: v for k, v in result.timings.items() if k != "evaluations"},
                      "evaluations": result.timings.get("evaluations")}}
    out.mkdir(parents=True, exist_ok=True)
    (out / "power.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    if result.thresholds:
        _figure(result, out / "power.png")
    cfg = vc.as_dict()
    md = ["# Power of the validate verdict", "",
          f"Mechanism `{vc.mechanism.name}`; sweep: {cfg['cases']} cases ({cfg['sampler']}, "
          f"seed {cfg['seed']}) x {cfg['duration']} s, plant `{cfg['plant']}` at dt = "
          + ", ".join(f"{d:.4g}" for d in cfg["mujoco_timesteps"]) + " s, reduced steps "
          + _steps_text(cfg) + "; parameters "
          f"`{cfg['params']}`. "
          + (f"Bisection to a factor {result.config.as_dict()['resolution_factor']:.3g}."
             if result.config.method == "bisection" else
             "Thresholds from the linear model of the forward sensitivities, each confirmed by "
             "two evaluations."), ""] + table(result) + [
          "", "![power](power.png)", ""]
    (out / "power.md").write_text("\n".join(md))
    return doc


def run(args, mechanism) -> int:
    """The study, with MuJoCo's log (if it warns) in the study's directory."""
    from ..plant import mujoco_log
    config = _power_config(args, mechanism)
    out = study_dir(args, "power")
    with mujoco_log(out / "MUJOCO_LOG.TXT"):
        return _run(args, config, out)


def _run(args, config, out) -> int:
    from ..studies.power import run_power
    pool = make_pool(args, config.validate)
    progress = Progress(label="power")
    try:
        with StopFlag() as stop:
            result = run_power(config, executor=pool.executor, reporter=progress, stop=stop,
                               respawn=pool.respawn,
                               lost_worker_retries=pool.lost_worker_retries)
    finally:
        pool.shutdown()
        progress.close()
    doc = write(result, out)
    if args.json:
        json.dump(doc["power"], sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print("\n".join(table(result)))
        print(f"{result.timings.get('evaluations', 0)} evaluations in "
              f"{result.timings['total']:.0f} s; written to {out}/ (power.md, power.json, "
              "power.png)")
    if result.interrupted:
        print("harness power: interrupted; the files hold the brackets found so far",
              file=sys.stderr)
        return 130
    unconfirmed = [f"{p}{s}" for p, c in result.confirmation.items() for s in "+-"
                   if c[s]["predicted"] is not None and not c[s]["confirmed"]]
    if unconfirmed:
        print("harness power: the linear prediction missed "
              f"{', '.join(unconfirmed)} (a parameter entering beyond first order there); "
              "their thresholds are measured by bisection from it (power.md)", file=sys.stderr)
    return 0
