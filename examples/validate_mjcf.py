"""Validate an MJCF of your own from Python, look at its worst cases, plot one, tune it.

    python examples/validate_mjcf.py [--mjcf FILE.xml] [--out DIR] [--figure case.png]
                                     [--tuned FILE.tuned.xml]

The default file is the harness's crank-rocker (mjcf/examples/crank_rocker.xml): one
independent joint (the crank), the loop closed by a connect equality. The run compares
MuJoCo, at the harness's accurate settings and at the file's own, with the exact reduced
models derived from the file; the worst cases are those with the largest discrepancy
relative to the allowance (what MuJoCo's own step error explains). The plot runs the worst
case of the gated pair (MuJoCo at the accurate settings against the redundant model) again
from its start on both (harness.simulate, whose MuJoCo runs the accurate settings) and
shows the angles and their difference. Last, harness.tune searches the file's MuJoCo
settings (timestep, integrator, the equalities' solref/solimp, the solver) for the cheapest
that keep every case of a small region within 1e-3 rad of the exact model, writes the tuned
file (FILE.tuned.xml beside the figure, or --tuned; an equality held in an <include>d file
is edited in a tuned copy of that file beside it) and re-validates it; the chosen settings
and the tuned file are printed. The tune runs a few cases over a short duration and two
integrators, to keep the example quick; `harness tune` searches all five.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import harness
import harness.testing

HERE = Path(__file__).resolve().parent
CRANK = HERE.parent / "mjcf" / "examples" / "crank_rocker.xml"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mjcf", default=str(CRANK))
    ap.add_argument("--independent", default="crank",
                    help="the file's independent joint(s), comma-separated (crank)")
    ap.add_argument("--out", default=None, help="run directory (default: keep no files)")
    ap.add_argument("--figure", default="worst_case.png")
    ap.add_argument("--cases", type=int, default=16)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--tuned", default=None,
                    help="the tuned file (default FILE.tuned.xml beside the figure)")
    opts = ap.parse_args()
    independent = tuple(opts.independent.split(","))

    # 1. The validation: a Run (summary.json as a dict, one row per case and pair).
    run = harness.validate(mjcf=opts.mjcf, independent=independent, cases=opts.cases,
                           duration=opts.duration, seed=1, workers=1,
                           out=opts.out, no_logs=opts.out is None)
    print(run)
    print(f"exit code {run.exit_code}; consistent: {run.consistent}; pairs: "
          f"{', '.join(run.pairs)}; gated: {', '.join(run.gated)}")

    # 2. Its worst cases: MuJoCo at the file's own settings against the exact model.
    pair = "mujoco_file~redundant" if "mujoco_file~redundant" in run.pairs else run.gated[0]
    print(f"worst cases of {pair} (max |d| in rad, allowance):")
    for row in run.worst(3, pair=pair):
        figures = ", ".join(f"{v} {row[f'max_{v}']:.3g} ({row[f'allowance_{v}']:.3g})"
                            for v in run.variables)
        print(f"  case {int(row['case'])}: {row['verdict']}; {figures}")
    try:
        harness.testing.assert_meets(run, "rad=1e-3", pairs=[pair])
        print(f"{pair} meets 1e-3 rad on every case")
    except AssertionError as exc:
        print(f"{pair} at 1e-3 rad: {str(exc).splitlines()[0]}")

    # 3. One case plotted: the gated pair's worst start run again on MuJoCo (accurate
    # settings, as simulate runs it) and on the exact model.
    worst = run.worst(1, pair=run.gated[0])[0]
    start = worst["start"]
    ic = {}
    for joint in independent:
        ic[joint] = start[f"{joint}0"]
        ic[f"{joint}_dot"] = start[f"{joint}_dot0"]
    common = dict(mjcf=opts.mjcf, independent=independent, ic=ic, duration=opts.duration)
    mujoco = harness.simulate(model="mujoco", **common)
    exact = harness.simulate(model="redundant", **common)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for v in run.variables:
        t = np.asarray(exact["t"])
        top.plot(t, exact[v], label=f"{v} (exact)")
        top.plot(mujoco["t"], mujoco[v], "--", label=f"{v} (MuJoCo)")
        n = min(len(t), len(mujoco["t"]))
        if np.allclose(t[:n], mujoco["t"][:n]):
            bottom.semilogy(t[:n], np.abs(np.subtract(mujoco[v][:n], exact[v][:n])) + 1e-16,
                            label=v)
    top.set_ylabel("angle [rad]")
    top.legend(fontsize=7, ncol=2)
    top.set_title(f"{Path(opts.mjcf).name}, {run.gated[0]}: case {int(worst['case'])} from "
                  + ", ".join(f"{k}={v:.4g}" for k, v in ic.items()), fontsize=8)
    bottom.set_ylabel("|MuJoCo - exact| [rad]")
    bottom.set_xlabel("t [s]")
    bottom.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(opts.figure, dpi=100)
    print(f"case {int(worst['case'])} plotted in {opts.figure}")

    # 4. The file tuned: the cheapest settings within 1e-3 rad on a small region (4 cases
    # over 0.4 s, RK4 and implicitfast), written and re-validated by tune itself.
    tuned_path = (Path(opts.tuned) if opts.tuned else
                  Path(opts.figure).resolve().with_name(Path(opts.mjcf).stem + ".tuned.xml"))
    with tempfile.TemporaryDirectory() as scratch:
        report = Path(opts.out) / "tune" if opts.out else Path(scratch) / "tune"
        tuned = harness.tune(mjcf=opts.mjcf, independent=independent, tolerance=1e-3,
                             cases=4, duration=0.4, seed=1,
                             integrators=("rk4", "implicitfast"), write=tuned_path,
                             out=report)
    doc = tuned.tune
    if tuned.tuned_mjcf is None:
        print(f"tune: no setting searched meets 1e-3 rad (exit code {tuned.exit_code})")
        return 0
    s = doc["settings"]
    print(f"tuned settings: {s['integrator']} at dt = {s['timestep']:g} s, solref "
          f"{' '.join(f'{v:g}' for v in s['solref'])}, solimp "
          f"{' '.join(f'{v:g}' for v in s['solimp'])}, solver tolerance "
          f"{s['solver_tolerance']:g}, {s['iterations']} iterations"
          + (f", per equality {s['per_equality']}" if s["per_equality"] else ""))
    worst = ", ".join(f"{d['variable']} {d['max']:.3g} {unit} (tolerance {d['tolerance']:g})"
                      for unit, d in doc["discrepancy"].items())
    print(f"  worst discrepancy {worst}; margin {doc['margin']:.0%} of it; cost "
          f"{doc['cost_s_per_simulated_s']:.3g} s per simulated s")
    print(f"tuned file {tuned.tuned_mjcf}"
          + (f" (with {', '.join(doc['tuned_files'][1:])})" if doc["tuned_files"][1:] else "")
          + f"; re-validated: {'meets' if doc['revalidation']['meets'] else 'fails'} 1e-3 rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
