"""`harness power`: argument checking, progress, the run directory and the table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ...console import DEFAULT_LOGS, study_dir
from ...options import CLIError
from . import validate_cli
from .perturb import PerturbationError
from .power import (DEFAULT_PARAMETERS, LADDER, SMALLEST, PowerConfig, PowerResult, check_parameter,
                    run_power, settings)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "power", help="the smallest model error the validate verdict flags, per parameter",
        description="For each parameter and sign, the smallest relative error in the reduced "
                    "model (MuJoCo keeps the true parameters) that the MuJoCo/redundant verdict "
                    "of the validate sweep flags in at least --share of the cases, by "
                    "bisection on a log scale; plus the share flagged at 0.01, 0.1, 1 and 10 %%.")
    validate_cli.add_sweep_options(p)
    p.add_argument("--parameters", metavar="a,b,..",
                   help="parameters to study, names as in `harness params --toml`, a+b for a "
                        f"group (default: {','.join(DEFAULT_PARAMETERS)})")
    p.add_argument("--share", type=float, default=0.95, metavar="F",
                   help="share of cases that must be flagged, in (0, 1] (0.95)")
    p.add_argument("--iterations", type=int, default=4, metavar="K",
                   help="bisection halvings of a decade on the log scale, 1..10 (4: within a "
                        "factor 10^(1/16) = 1.155)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/power-<time>)")
    p.add_argument("--json", action="store_true",
                   help='print {param: {"+": rel, "-": rel, "ladder": {...}}} to stdout')


def _power_config(args) -> PowerConfig:
    args.models = "mujoco,redundant"
    vc = validate_cli._config(args)
    names = (tuple(n.strip() for n in args.parameters.split(",") if n.strip())
             if args.parameters else DEFAULT_PARAMETERS)
    if not names:
        raise CLIError("--parameters", f"{args.parameters!r}: no parameter named")
    for n in names:
        try:
            check_parameter(n)
        except PerturbationError as exc:
            raise CLIError("--parameters", str(exc)) from None
    if len(set(names)) != len(names):
        raise CLIError("--parameters", f"{args.parameters!r}: a parameter is named twice")
    if not (np.isfinite(args.share) and 0 < args.share <= 1):
        raise CLIError("--share", f"{args.share!r}: must lie in (0, 1]")
    if not 1 <= args.iterations <= 10:
        raise CLIError("--iterations", f"{args.iterations}: must lie in 1..10")
    # One evaluation holds the redundant model's two levels over every case, and the
    # MuJoCo reference travels with each task (6 states, 8 bytes, 4 arrays).
    samples = int(round(vc.duration / vc.sample_period)) + 1
    nbytes = vc.cases * samples * 6 * 8 * 4
    if nbytes > validate_cli.MAX_CHUNK_BYTES:
        raise CLIError("--cases", f"{vc.cases} cases x {samples} samples would hold "
                                  f"{nbytes / 2**30:.1f} GiB per evaluation (at most 4 GiB); "
                                  "fewer cases or a shorter --duration")
    return PowerConfig(validate=vc, parameters=names, share=args.share,
                       iterations=args.iterations)


def _pct(v) -> str:
    return "n/a" if v is None or v != v else f"{100 * v:.3g} %"


def _threshold(v) -> str:
    if not v:
        return "> 50 %"
    # At the search's lower end nothing failed below it: an upper bound only.
    return f"<= {_pct(v)}" if v <= SMALLEST else _pct(v)


def table(result: PowerResult) -> list[str]:
    """The power table as Markdown rows (also the console output)."""
    share = result.config.share
    head = ("| parameter | smallest flagged +err | smallest flagged -err | "
            + " | ".join(f"share at +-{100 * e:g} %" for e in LADDER) + " |")
    rows = [head, "|" + "---|" * (3 + len(LADDER))]
    for p in result.config.parameters:
        th = result.thresholds[p]
        lad = result.ladder[p]
        rows.append(f"| {p} | {_threshold(th['+'])} | {_threshold(th['-'])} | "
                    + " | ".join(f"{_pct(lad['+'][e])} / {_pct(lad['-'][e])}" for e in LADDER)
                    + " |")
    rows.append("")
    rows.append(f"Flagged: the MuJoCo/redundant verdict is not `consistent` (nor "
                f"`same_failure`) in >= {share:.0%} of {result.cases} cases. True model "
                f"flagged in {result.true_model_flagged} of {result.cases} cases."
                + (f" MuJoCo fails in {result.mujoco_failures} cases; there the verdict "
                   "compares the trajectories up to the failure."
                   if result.mujoco_failures else ""))
    return rows


def _figure(result: PowerResult, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(result.config.parameters)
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
    ax.set_title("What the MuJoCo/redundant verdict sees", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(result: PowerResult, out: Path) -> dict:
    vc = result.config.validate
    doc = {"power": result.as_json(), "settings": settings(vc), "study": result.config.as_dict(),
           "true_model_flagged": result.true_model_flagged, "cases": result.cases,
           "mujoco_failures": result.mujoco_failures,
           "evaluations": {p: {s: {repr(e): v for e, v in sorted(d.items())}
                               for s, d in signs.items()}
                           for p, signs in result.evaluations.items()},
           "timing": {"seconds": {k: v for k, v in result.timings.items() if k != "evaluations"},
                      "evaluations": result.timings.get("evaluations")}}
    out.mkdir(parents=True, exist_ok=True)
    (out / "power.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    _figure(result, out / "power.png")
    cfg = vc.as_dict()
    md = ["# Power of the validate verdict", "",
          f"Sweep: {cfg['cases']} cases ({cfg['sampler']}, seed {cfg['seed']}) x "
          f"{cfg['duration']} s, plant `{cfg['plant']}` at dt = "
          + ", ".join(f"{d:.4g}" for d in cfg["mujoco_timesteps"]) + " s, reduced steps "
          + ", ".join(f"{h:.4g}" for h in cfg["reduced_steps"]) + " s; parameters "
          f"`{cfg['params']}`. Bisection to a factor "
          f"{result.config.as_dict()['resolution_factor']:.3g}.", ""] + table(result) + [
          "", "![power](power.png)", ""]
    (out / "power.md").write_text("\n".join(md))
    return doc


def latest_table(config, logs: Path = DEFAULT_LOGS) -> tuple[Path, list[str]] | None:
    """The newest power study in `logs` made for the same settings as `config`, if any."""
    want = settings(config)
    for path in sorted(logs.glob("power-*/power.json"), reverse=True):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if doc.get("settings") == json.loads(json.dumps(want)):
            try:
                md = path.with_name("power.md").read_text().splitlines()
            except OSError:          # an unfinished study: never fail a run for it
                continue
            start = next((k for k, line in enumerate(md) if line.startswith("| parameter")), None)
            if start is None:
                continue
            end = next((k for k in range(start, len(md)) if not md[k].startswith("|")), len(md))
            return path.parent, md[start:end + 2]
    return None


def run(args) -> int:
    config = _power_config(args)
    out = study_dir(args, "power")
    result = validate_cli.run_study(args, config.validate, run_power, config, "power")
    doc = write(result, out)
    if args.json:
        json.dump(doc["power"], sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print("\n".join(table(result)))
        print(f"{result.timings['evaluations']} evaluations in {result.timings['total']:.0f} s; "
              f"written to {out}/ (power.md, power.json, power.png)")
    return 0
