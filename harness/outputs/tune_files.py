"""The run directory of `harness tune`: tune.json (the ``--json`` document), tune.md (the
headline, the front's table, the neighbour, the settings named unstable, the diff and the
re-validation) and tune.png (the Pareto front of cost against discrepancy, one line per
integrator, the tolerance and the chosen settings marked)."""

from __future__ import annotations

import json
from pathlib import Path

from ..studies.tune import TuneResult

__all__ = ["write_tune", "front_table", "front_points", "tune_text"]


def _g(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def front_table(res: TuneResult) -> str:
    """One line per integrator and front point: timestep, solref, solimp (dmin, dmax),
    the solver's tolerance and iteration cap, its mean iterations per step, cost, worst
    discrepancy (named), loop opening, status."""
    lines = [f"{'integrator':<13}{'dt (s)':>10} {'solref':>9} {'solimp':>15} "
             f"{'solver':>10} {'iter/step':>9} "
             f"{'cost (s/s)':>11} {'worst':>10} {'in':<10} {'loop (m)':>9} {'ratio':>7}  status"]
    for integ, rows in res.front.items():
        for e in rows:
            s = e.settings
            lines.append(f"{integ:<13}{s.timestep:>10.4g} {s.solref[0]:>9.4g} "
                         f"{f'{s.solimp[0]:g},{s.solimp[1]:g}':>15} "
                         f"{f'{s.solver_tolerance:g}/{s.iterations}':>10} "
                         f"{e.solver_iterations:>9.3g} {e.cost:>11.3g} "
                         f"{_g(e.worst_value):>10} {e.worst_variable:<10} "
                         f"{_g(e.loop_opening):>9} {_g(e.ratio):>7}  {e.status}")
    return "\n".join(lines)


def front_points(res: TuneResult) -> dict:
    """Per integrator, the (cost, ratio) points tune.png plots: the front's, on the axes
    it is built on (ratio: the worst |d| over its tolerance, the loops' opening over the
    loop tolerance included; a point at ratio 0 cannot be drawn on a log axis)."""
    return {integ: [(e.cost, e.ratio) for e in rows if e.ratio > 0]
            for integ, rows in res.front.items()}


def tune_text(res: TuneResult, full: bool = False) -> str:
    """What the terminal shows (and tune.md holds, `full`: every setting named, with its
    diff)."""
    names = res.equality_names
    out = [res.headline, "", "the Pareto front (per integrator, each setting that does better "
                             "than every cheaper one in ratio, the worst |d| / tolerance with the loops' "
                             "opening / loop tolerance; solver: tolerance/iterations, iter/step: "
                             "its mean solver iterations per step):", front_table(res)]
    if res.chosen is not None:
        c = res.chosen
        out.append("")
        out.append(f"chosen: {c.settings.describe(names)}")
        out.append(f"  cost {c.cost:.3g} s per simulated s (model: {c.settings.integrator} "
                   f"{res.base_cost.get(c.settings.integrator, float('nan')):.3g} s per step "
                   f"+ {c.solver_iterations:.3g} solver iterations x "
                   f"{res.per_iteration_cost:.3g} s"
                   + (" x 4 solves" if c.settings.integrator == "rk4" else "")
                   + f", x {1 / c.settings.timestep:g} steps; "
                   f"{res.cost_source}); measured wall time "
                   f"{_g(res.wall_s_per_simulated_s)} s per simulated s, one core")
        out.append("  worst discrepancy: " + "; ".join(
            f"{d['max']:.3g} {u} in {d['variable']} (tolerance {d['tolerance']:g})"
            for u, d in res.discrepancy_by_unit(c).items())
            + f"; loops open by {c.loop_opening:.3g} m (tolerance {res.loop_tolerance:g}); "
              f"margin {c.margin:.0%}, set by {res.binds(c)}")
        if c.refsafe:
            out.append("  MuJoCo's refsafe raises (an equality kept at the file's own solref): "
                       + "; ".join(c.refsafe))
        out.append(f"  {res.cheaper_than_accurate:.3g}x cheaper than the harness's accurate "
                   f"settings (RK4 at the file's dt / 8: {res.accurate_cost:.3g} s per "
                   "simulated s)")
        t = res.solver_check
        if t is not None:
            change = (t.worst_value - c.worst_value) / c.worst_value if c.worst_value else 0.0
            out.append(f"  with the solver at tolerance {t.settings.solver_tolerance:g}, "
                       f"{t.settings.iterations} iterations: {_g(t.worst_value)} "
                       f"{res.units[t.worst_variable]} ({change:+.1%}): "
                       + ("the file's solver settings are not what sets the discrepancy"
                          if abs(change) < 0.01 else "the solver's settings matter here"))
        n = res.neighbour
        if n is not None:
            out.append(f"  cheapest rejected neighbour: {n.settings.describe(names)}: {n.status}, "
                       f"{_g(n.worst_value)} {res.units[n.worst_variable]} in "
                       f"{n.worst_variable} (case {n.worst_case}), loops open by "
                       f"{_g(n.loop_opening)} m, cost {n.cost:.3g}")
        elif not res.neighbours:
            out.append("  cheapest rejected neighbour: none; no neighbour on the grid (the "
                       "chosen setting is at every grid edge)")
        else:
            out.append("  cheapest rejected neighbour: none; every neighbour on the grid meets "
                       "the tolerance too (the grid's end bounds the search)")
    bad = res.unstable
    if bad:
        out.append("")
        out.append(f"settings where MuJoCo is unstable or a case fails alone ({len(bad)}):")
        for e in bad:
            out.append(f"  {e.settings.describe(names)}: {e.status}")
    loops = [e for e in res.evaluations if e.status == "loop open"]
    if loops and full:
        out.append(f"settings within the tolerance whose loops open beyond "
                   f"{res.loop_tolerance:g} m ({len(loops)}):")
        out += [f"  {e.settings.describe(names)}: {e.loop_opening:.3g} m" for e in loops]
    elif loops:
        out.append(f"settings within the tolerance whose loops open beyond "
                   f"{res.loop_tolerance:g} m: {len(loops)} (each named in tune.md), e.g. "
                   f"{loops[0].settings.describe(names)} ({loops[0].loop_opening:.3g} m)")
    out.append("refsafe " + ("on: no solref below 2 timesteps is searched (MuJoCo would run it "
                             "as 2 timesteps) except under discrete, whose ladder goes below "
                             "(there refsafe leaves equality rows as authored); the tuned "
                             "file writes the value that runs"
                             if res.refsafe_on else
                             "disabled in the file: solref below 2 timesteps searched too"))
    if res.revalidation is not None:
        r = res.revalidation
        out.append("")
        out.append(f"re-validated: `{r['command']}` (the tuned file at its own settings, the "
                   f"same {r['cases']} cases and samples): {r['passing']} of {r['cases']} pass "
                   "(within the tolerance, no side failing alone, as validate's exit code), worst " + "; ".join(
                       f"{d['max']:.3g} {u} in {d['variable']}" for u, d in
                       r["discrepancy"].items())
                   + f", loops open by {r['loop_opening']:.3g} m: "
                   + ("meets the tolerance" if r["meets"] else "DOES NOT meet the tolerance"))
    for w in res.warnings:
        out.append(f"warning: {w}")
    return "\n".join(out)


def _figure(res: TuneResult, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for integ, pts in front_points(res).items():
        if pts:
            ax.loglog(*zip(*pts), "o-", label=integ)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="tolerance (ratio 1)")
    if res.chosen is not None and res.chosen.ratio > 0:
        ax.loglog([res.chosen.cost], [res.chosen.ratio], "*", ms=16, color="crimson",
                  label="chosen")
    ax.axvline(res.accurate_cost, color="grey", ls=":", lw=1, label="accurate settings' cost")
    ax.set_xlabel("cost (s of one core per simulated s: per-step cost x steps)")
    ax.set_ylabel("worst |d| / tolerance (loops' opening / loop tolerance included)")
    ax.set_title(f"{Path(res.mjcf).name}: the Pareto front per integrator", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_tune(res: TuneResult, out: Path, doc: dict) -> None:
    """tune.json, tune.md, tune.png into `out`."""
    out = Path(out)
    (out / "tune.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    md = ["# harness tune", "", "```", tune_text(res, full=True), "```"]
    if res.diff:
        md += ["", "## The tuned file", "", "```diff", res.diff.rstrip("\n"), "```"]
    (out / "tune.md").write_text("\n".join(md) + "\n")
    _figure(res, out / "tune.png")
