"""What `harness bench` shows: the throughput figures and the memory fit as text, and
MuJoCo's work-precision diagram."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..studies.precision import PrecisionRow

__all__ = ["throughput_text", "memory_text", "precision_text", "precision_figure"]


def throughput_text(out: dict) -> list[str]:
    """`harness bench`'s figures (:func:`harness.studies.bench.measure_throughput`)."""
    lines = [f"mechanism {out['mechanism']}; cores: {out['cores']}; raw mj_step "
             f"{out['mujoco_step_cost_us']:.2f} us; machine limit "
             f"{out['machine_limit_steps_per_s']:,.0f} steps/s",
             f"MuJoCo in the sweep: {out['mujoco_steps_per_s_in_sweep']:,.0f} steps/s = "
             f"{out['mujoco_fraction_of_limit']:.2f} of the limit",
             "reduced models: " + ", ".join(f"{m} {v:,.0f} case-s/s"
                                            for m, v in out["reduced_case_seconds_per_s"].items())
             + f"; reduced side / MuJoCo side wall time = {out['reduced_over_mujoco_wall']:.2f}"]
    b = out["baseline"]
    lines.append(f"validate (in-process sweep): {out['validate_case_seconds_per_wall_s']:.1f} "
                 "case-seconds per wall second")
    lines.append("plain baseline per case-second, one core: MuJoCo loop "
                 f"{b['mujoco_s_per_case_second']:.3f} s; "
                 + ", ".join(f"{m} {r['s_per_case_second']:.3f} s ({r['method']})"
                             for m, r in b["reduced"].items()))
    f = out["fixed_costs_s"]
    lines.append("fixed costs: " + ", ".join(f"{k.replace('_', ' ')} {v:.2f} s"
                                             for k, v in f.items()))
    e = out["validate_end_to_end"]
    lines.append(f"whole harness validate ({e['cases']} cases x {e['duration']} s, new process, "
                 f"files written): {e['wall_s']:.1f} s = {e['s_per_case']:.3f} s per case; the "
                 f"baseline on {out['cores']} cores (perfect scaling): {b['s_per_case']:.3f} s "
                 f"per case; validate is {out['speedup_over_baseline_per_case']:.2f}x faster "
                 "per case")
    if "scaling" in out:
        for key in ("cases", "duration"):
            rows = ", ".join(f"{r[key]:g}: {r['s_per_case_second'] * 1e3:.2f} ms"
                             for r in out["scaling"][key])
            fit = out["scaling"][f"{key}_affine_fit"]
            lines.append(f"scaling in {key} (wall per case-second): {rows}; affine fit "
                         f"{fit['fixed_s']:.2f} s + {fit['s_per_case_second'] * 1e3:.1f} ms per "
                         f"case-second, max residual {fit['max_relative_residual']:.1%}")
    return lines


def memory_text(out: dict) -> list[str]:
    """`harness bench --memory`'s rows and fit (:func:`harness.studies.bench.measure_memory`)."""
    lines = [f"{r['cases']:>7} cases x {r['duration']} s: peak PSS {r['peak_pss_mib']:.0f} MiB "
             f"(summed RSS {r['peak_rss_mib']:.0f} MiB), {r['wall_s']:.1f} s"
             for r in out["memory"]]
    pss, wall, e = out["pss_affine_fit"], out["wall_affine_fit"], out["extrapolated_1e5_cases"]
    lines.append(f"affine fit: {pss['fixed_mib']:.0f} MiB + {pss['kib_per_case']:.2f} KiB per "
                 f"case; {wall['fixed_s']:.1f} s + {wall['s_per_case'] * 1e3:.1f} ms per case; at "
                 f"1e5 cases: {e['peak_pss_mib']:.0f} MiB, {e['wall_s'] / 3600:.2f} h")
    return lines


def precision_text(rows: list[PrecisionRow], ref: PrecisionRow, mechanism, cases: int,
                   duration: float, path: Path) -> list[str]:
    """The work-precision table, costs relative to the row `ref`."""
    var = mechanism.worst_by
    base = ref.cost
    lines = [f"MuJoCo work-precision: {cases} cases x {duration} s; error = max |{var} - "
             f"reference| (redundant model, RK4 at 128 steps per period); cost relative to "
             f"{ref.setup} at {ref.dt * 1e6:g} us, measured in this run",
             f"{'setup':<34} {'dt [us]':>8} {'err ' + var:>12} {'order':>6} {'cost':>7}"]
    for r in rows:
        order = "" if r.observed_order is None else f"{r.observed_order:.2f}"
        err = "NaN" if r.failed else f"{r.errors[var]:.2e}"
        lines.append(f"{r.setup:<34} {r.dt * 1e6:>8.4g} {err:>12} {order:>6} "
                     f"{r.cost / base:>6.1f}x")
    lines.append(f"figure written to {path}")
    return lines


def precision_figure(rows: list[PrecisionRow], path: Path, mechanism) -> None:
    """MuJoCo's work-precision diagram: error against cost, per setup."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    var = mechanism.worst_by
    fig, ax = plt.subplots(figsize=(7.5, 5))
    markers = "osD^v"
    for k, label in enumerate(dict.fromkeys(r.setup for r in rows)):
        sel = [r for r in rows if r.setup == label and np.isfinite(r.errors[var])]
        if not sel:
            continue
        x = [r.cost for r in sel]
        y = [r.errors[var] for r in sel]
        orders = [r.observed_order for r in sel if r.observed_order is not None]
        # The order over the finest two halvings: the asymptotic one (a step near RK4's
        # stability limit gives no order worth quoting).
        tail = orders[-2:]
        span = f"observed order {min(tail):.2f}-{max(tail):.2f}" if tail else ""
        ax.loglog(x, y, marker=markers[k % len(markers)], label=f"{label}; {span}")
        for r in sel:
            ax.annotate(f"{r.dt * 1e6:.4g}", (r.cost, r.errors[var]), fontsize=7,
                        textcoords="offset points", xytext=(4, 3))
    ax.set_xlabel("wall seconds per simulated case-second (one thread)")
    ax.set_ylabel(f"max |{var} - reference| [{mechanism.variable(var).unit}]")
    ax.set_title(f"MuJoCo work-precision, {mechanism.name} (labels: dt in us)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
