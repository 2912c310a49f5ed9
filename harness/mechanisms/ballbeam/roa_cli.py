"""`harness roa`: arguments, progress, the run directory (roa.json, roa.md, roa.png)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from ... import options as opt
from ... import sweep
from ...console import DEFAULT_LOGS, study_dir
from ...options import CLIError
from . import initial_states
from . import options as stand_opt
from . import validate_cli
from .roa import PLANE_COORDINATES, RoaConfig, RoaResult, run_roa
from .validate import MODEL_NAMES

_COLOURS = {"mujoco": "black", "redundant": "tab:blue", "multipliers": "tab:green",
            "linearized": "tab:red"}


def add_parser(sub) -> None:
    p = sub.add_parser(
        "roa", help="region of attraction of each model's closed loop, along rays",
        description="Along rays in a plane of initial deviations, the largest amplitude from "
                    "which each model's closed loop (the validate LQR law, voltage limit and "
                    "control period) still converges, by bisection.")
    stand_opt.add_parameter_options(p)
    stand_opt.add_design_options(p)
    validate_cli.add_plant_options(p)
    p.add_argument("--ball", choices=("paper", "rolling"), default="paper",
                   help="ball model: paper (the paper's kinetic energy (10)) or rolling (paper)")
    p.add_argument("--plane", default="r,theta", metavar="A,B",
                   help=f"two deviation coordinates from {','.join(PLANE_COORDINATES)} "
                        "(r,theta); the others start at the equilibrium")
    p.add_argument("--rays", type=int, default=32, metavar="N", help="rays, 4..1024 (32)")
    p.add_argument("--models", default=",".join(MODEL_NAMES), metavar="LIST",
                   help=f"comma-separated, from {','.join(MODEL_NAMES)} (all)")
    p.add_argument("--tolerance", type=float, default=0.02, metavar="S",
                   help="bisection tolerance in units of the validate region's half-widths, "
                        "(0, 0.5] (0.02)")
    p.add_argument("--s-max", type=float, default=3.0, metavar="S",
                   help="largest amplitude searched, in half-widths, (0, 20] (3)")
    p.add_argument("--horizon", type=opt.positive_float("--horizon"), default=None, metavar="S",
                   help="simulated time per case, s (default 10 / |Re| of the slowest "
                        "closed-loop pole)")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="local worker processes (0: one per CPU; 1: run inline)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/roa-<time>)")
    p.add_argument("--json", action="store_true", help="print roa.json to stdout")


def _config(args) -> RoaConfig:
    plane = tuple(c.strip() for c in args.plane.split(","))
    if len(plane) != 2 or len(set(plane)) != 2 or any(c not in PLANE_COORDINATES for c in plane):
        raise CLIError("--plane", f"{args.plane!r}: two distinct names from "
                                  f"{', '.join(PLANE_COORDINATES)}")
    if not 4 <= args.rays <= 1024:
        raise CLIError("--rays", f"{args.rays}: must lie in 4..1024")
    if not (math.isfinite(args.tolerance) and 0 < args.tolerance <= 0.5):
        raise CLIError("--tolerance", f"{args.tolerance!r}: must lie in (0, 0.5]")
    if not (math.isfinite(args.s_max) and 0 < args.s_max <= 20):
        raise CLIError("--s-max", f"{args.s_max!r}: must lie in (0, 20]")
    if args.horizon is not None and args.horizon > 600:
        raise CLIError("--horizon", f"{args.horizon!r}: at most 600 s")
    # The validate configuration the study shares (design, plant, steps); sweep-only
    # options at their defaults.
    ns = argparse.Namespace(**vars(args))
    for key, value in (("cases", None), ("sampler", "sobol"), ("seed", 0), ("ics", None),
                       ("duration", 2.0), ("levels", 2), ("control_period", 1e-3),
                       ("sample", 5e-3), ("chunk_size", 0)):
        setattr(ns, key, value)
    vc = validate_cli._config(ns)
    # The largest batch is the segment check: 3 points per ray, over the horizon.
    horizon = args.horizon or 60.0      # the pole-based horizon is a few seconds
    samples = int(round(horizon / vc.sample_period)) + 1
    nbytes = 3 * args.rays * samples * 8 * 8
    if nbytes > validate_cli.MAX_CHUNK_BYTES:
        raise CLIError("--rays" if args.horizon is None else "--horizon",
                       f"{args.rays} rays x {samples} samples would hold "
                       f"{nbytes / 2**30:.1f} GiB in one batch (at most 4 GiB)")
    return RoaConfig(validate=vc, plane=plane, rays=args.rays, tolerance=args.tolerance,
                     s_max=args.s_max, horizon=args.horizon)


def _figure(result: RoaResult, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cfg = result.config
    a, b = cfg.axes
    fig, ax = plt.subplots(figsize=(7, 6))
    vc = cfg.validate
    region = initial_states.default_region(vc.params, vc.r0)
    cases = sweep.sample(region, vc.cases, vc.sampler, vc.seed)
    ax.scatter(cases[:, a], cases[:, b], s=8, c="0.6", label=f"validate cases ({len(cases)})",
               zorder=1)
    cap = np.column_stack([result.cap * result.scales[0] * np.cos(result.angles),
                           result.cap * result.scales[1] * np.sin(result.angles)])
    ax.plot(*np.vstack([cap, cap[:1]]).T, ls=":", c="0.4", lw=1,
            label="search limit (chute ends / --s-max)")
    for m in result.radius:
        pts = result.boundary_points(m)
        pts = np.vstack([pts, pts[:1]])
        # MuJoCo wide and underneath, the reduced models dashed on top: where they agree
        # the dashes run inside MuJoCo's line.
        ax.plot(pts[:, 0], pts[:, 1], marker=".", ms=4, c=_COLOURS.get(m),
                lw=4 if m == "mujoco" else 1.5, alpha=0.45 if m == "mujoco" else 1.0,
                label=f"{m} (area {result.area(m):.3g})", zorder=2 if m == "mujoco" else 3,
                ls="-" if m == "mujoco" else "--")
    units = dict(zip(PLANE_COORDINATES, initial_states.UNITS))
    ax.set_xlabel(f"{initial_states.DEVIATION_NAMES[a]} [{units[cfg.plane[0]]}]")
    ax.set_ylabel(f"{initial_states.DEVIATION_NAMES[b]} [{units[cfg.plane[1]]}]")
    ax.set_title(f"region of attraction along {len(result.angles)} rays "
                 f"(horizon {result.horizon:.3g} s)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(result: RoaResult, doc: dict) -> list[str]:
    lines = ["| model | area | rays capped | rays not monotone | symmetric difference vs "
             "MuJoCo | rays disagreeing with MuJoCo |", "|---|---|---|---|---|---|"]
    for m, d in doc["models"].items():
        dis = doc["disagreement"].get(f"mujoco~{m}")
        share = "" if dis is None else f"{100 * dis['symmetric_difference_share']:.3g} %"
        rays = "" if dis is None else (", ".join(map(str, dis["rays_disagreeing"])) or "none")
        lines.append(f"| {m} | {d['area']:.4g} | {sum(d['capped'])} | "
                     f"{', '.join(map(str, d['not_monotone_rays'])) or 'none'} | {share} | "
                     f"{rays} |")
    return lines


def settings(config: RoaConfig) -> dict:
    d = config.validate.as_dict()
    keys = ("params", "equilibrium", "r0", "q", "r", "dt", "control_period", "sample_period",
            "reduced_steps", "ball", "integrator", "plant", "motor")
    return {"design": {k: d[k] for k in keys}, "parameters": config.validate.params.as_dict()}


def write(result: RoaResult, out: Path) -> dict:
    doc = result.as_json()
    doc["settings"] = settings(result.config)
    doc["timing"] = {"seconds": result.timings, "evaluations": result.evaluations}
    out.mkdir(parents=True, exist_ok=True)
    (out / "roa.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    _figure(result, out / "roa.png")
    cfg = result.config
    md = ["# Region of attraction", "",
          f"Plane {cfg.plane[0]}, {cfg.plane[1]} (deviations from the equilibrium; s = 1 is the "
          f"validate region's edge: {result.scales[0]:.4g}, {result.scales[1]:.4g}); "
          f"{cfg.rays} rays; bisection to {cfg.tolerance:g} in s; horizon "
          f"{result.horizon:.3g} s = 10 / {abs(result.slowest_pole.real):.3g} 1/s (slowest "
          f"closed-loop pole {result.slowest_pole.real:.3g}{result.slowest_pole.imag:+.3g}j); "
          f"plant `{cfg.validate.plant}`; {result.evaluations} runs in "
          f"{result.timings['total']:.0f} s.", ""] + markdown(result, doc) + [
          "", "![roa](roa.png)", ""]
    (out / "roa.md").write_text("\n".join(md))
    return doc


def latest(config, logs: Path = DEFAULT_LOGS):
    """The newest roa study in `logs` with the same design and plant as a validate config."""
    want = json.loads(json.dumps(settings(RoaConfig(validate=config))))
    for path in sorted(logs.glob("roa-*/roa.json"), reverse=True):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if doc.get("settings") == want:
            try:
                md = path.with_name("roa.md").read_text().splitlines()
                rows = [line for line in md if line.startswith("|")]
                return path.parent, md[2], rows
            except (OSError, IndexError):   # an unfinished study: never fail a run for it
                continue
    return None


def run(args) -> int:
    config = _config(args)
    out = study_dir(args, "roa")
    result = validate_cli.run_study(args, config.validate, run_roa, config, "roa")
    doc = write(result, out)
    if args.json:
        json.dump({k: doc[k] for k in ("plane", "rays", "models", "disagreement", "horizon",
                                       "scales", "tolerance")}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(markdown(result, doc)))
        print(f"{result.evaluations} runs in {result.timings['total']:.0f} s; written to {out}/ "
              "(roa.md, roa.json, roa.png)")
    return 0
