"""PNG figures of a validate run, for any mechanism (matplotlib, Agg backend).

* ``discrepancy_<pair>.png``: each MuJoCo pair's discrepancy (the ranking variable's)
  over the initial-state region, in its two most influential coordinates;
* ``error_envelopes.png``: the largest and mean discrepancy over time, per pair, with
  MuJoCo's own error estimate;
* ``error_vs_timestep.png``: MuJoCo's approach to the redundant model per level;
* ``region_of_attraction.png``: each model's closed-loop outcome per initial state;
* ``conditioning.png``: condition (3) over the region, where a singularity is near;
* ``output_feedback.png``: observer against full-state feedback, per case;
* ``trajectories.png``: the typical case's trajectories and each pair's discrepancy.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from ..comparison import REFERENCE_MODEL, Verdict, pair_models, worst_by_unit  # noqa: E402
from ..outcome import Outcome  # noqa: E402
from ..pipeline.verdicts import GATED_PAIR  # noqa: E402
from ..mechanisms.base import Role  # noqa: E402
from .encoding import model_color  # noqa: E402

__all__ = ["write_all", "influential_coordinates", "scatter_axes", "error_vs_timestep_figure"]

_OUTCOME_COLORS = {Outcome.CONVERGED.value: "tab:green", Outcome.UNSETTLED.value: "tab:olive",
                   Outcome.COMPLETED.value: "tab:blue", Outcome.DIVERGED.value: "tab:orange",
                   Outcome.NAN.value: "black", Outcome.MUJOCO_WARNING.value: "tab:purple",
                   Outcome.NEAR_SINGULAR.value: "tab:brown", Outcome.DRIFTED.value: "tab:pink"}


def _rgb(model):
    return tuple(c / 255 for c in model_color(model))


def influential_coordinates(deviations: np.ndarray, values: np.ndarray,
                            candidates: list[int] | None = None) -> tuple[int, int]:
    """The two region axes (of `candidates`, default all) whose rank correlation with
    `values` is largest."""
    candidates = list(range(deviations.shape[1])) if candidates is None else list(candidates)
    scores = []
    for k in candidates:
        col = deviations[:, k]
        if np.ptp(col) == 0 or np.ptp(values) == 0:
            scores.append(0.0)
            continue
        rho = spearmanr(col, values).statistic
        scores.append(0.0 if not np.isfinite(rho) else abs(rho))
    order = np.argsort(scores, kind="stable")[::-1]
    return candidates[int(order[0])], candidates[int(order[min(1, len(order) - 1)])]


def scatter_axes(result, values: np.ndarray) -> tuple[int, int]:
    """The two region axes a scatter over the initial-state region shows `values` on:
    the most influential two coordinates when the region has two or more (not a
    coordinate against its own rate), else the most influential two axes."""
    m = result.config.mechanism
    axes = [k for k, a in enumerate(result.config.region)
            if m.variable(a.name).role == Role.COORDINATE]
    return influential_coordinates(result.deviations[result.finished], values,
                                   axes if len(axes) >= 2 else None)


def _label(result, k: int) -> str:
    axis = result.config.region[k]
    return f"{axis.title} [{result.config.mechanism.variable(axis.name).unit}]"


def _discrepancy(result, key: str, path: Path) -> None:
    idx = result.finished
    pr = result.pairs[key]
    m = result.config.mechanism
    # The pair's worst variable (in the first unit), not the declaration's first column.
    worst = worst_by_unit({v: float(np.nanmax(pr.variables[v].max[idx])) for v in pr.variables},
                          {v: m.variable(v).unit for v in pr.variables})
    var = next(iter(worst.values()))[0] if worst else m.worst_by
    values = np.log10(np.maximum(pr.variables[var].max[idx], 1e-16))
    dev = result.deviations[idx]
    i, j = scatter_axes(result, values)
    fig, ax = plt.subplots(figsize=(6.4, 5))
    sc = ax.scatter(dev[:, i], dev[:, j], c=values, cmap="viridis", s=28, edgecolors="none")
    bad = pr.verdict[idx] != Verdict.CONSISTENT.value
    ax.scatter(dev[bad, i], dev[bad, j], facecolors="none", edgecolors="tab:red", s=60,
               linewidths=1.0, label="not consistent")
    fig.colorbar(sc, ax=ax, label=f"log10 max |d {var}| [{m.variable(var).unit}]")
    ax.set_xlabel(_label(result, i))
    ax.set_ylabel(_label(result, j))
    ax.set_title(f"{key}: discrepancy over the initial-condition region", fontsize=10)
    if bad.any():
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _envelopes(result, path: Path) -> None:
    t = result.t
    m = result.config.mechanism
    names = list(dict.fromkeys([m.worst_by] + list(m.defaults.compared)))[:2]
    fig, axes = plt.subplots(1, len(names), figsize=(5.5 * len(names), 4.2), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[0], names):
        k = m.column[name]
        for key in result.pairs:
            if pair_models(key)[0] != REFERENCE_MODEL:
                continue
            env = result.envelopes[key]
            line, = ax.semilogy(t, np.maximum(env["max"][:, k], 1e-16), label=f"{key} max",
                                color=_rgb(pair_models(key)[1]))
            ax.semilogy(t, np.maximum(env["mean"][:, k], 1e-16), "--", lw=0.8,
                        color=line.get_color(), label=f"{key} mean")
        env = result.envelopes["mujoco_numerical_error"]
        ax.semilogy(t, np.maximum(env["max"][:, k], 1e-16), "k:",
                    label="MuJoCo numerical error, max")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"|d {name}| [{m.variable(name).unit}]")
        ax.set_title(f"error envelope of {name} over all cases")
        _plain_log_labels(ax)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plain_log_labels(ax) -> None:
    """At most six labelled decades and no minor ticks on the error axis, which spans
    ten decades or more (MuJoCo's error down to the reduced model's own): the default
    locator's thousands of tick artists made this figure cost seconds."""
    from matplotlib import ticker
    ax.yaxis.set_major_locator(ticker.LogLocator(numticks=6))
    ax.yaxis.set_minor_locator(ticker.NullLocator())


def _timestep_ticks(ax, steps) -> None:
    """The timestep axis labelled at the steps run, at most one label per factor 1.5 and
    slanted: the axis spans a decade or less, where the default log locator labels its
    minor ticks and their texts run into each other."""
    from matplotlib import ticker
    kept = []
    for h in sorted({float(f"{h:.3g}") for h in steps}):
        if not kept or h / kept[-1] >= 1.5:
            kept.append(h)
    ax.xaxis.set_major_locator(ticker.FixedLocator(kept))
    ax.xaxis.set_minor_locator(ticker.NullLocator())
    ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda x, _: f"{x:.3g}"))
    ax.tick_params(axis="x", labelrotation=40, labelsize=8)


def _error_vs_timestep(result, path: Path) -> None:
    fig = error_vs_timestep_figure(result)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def error_vs_timestep_figure(result):
    """MuJoCo's RMS error against the timestep per compared variable (the figure of
    ``error_vs_timestep.png``), open for the caller to save or inspect."""
    cfg = result.config
    idx = result.finished
    dts = np.array(cfg.mujoco_timesteps)
    hs = np.array([cfg.reduced_step, cfg.reduced_step / 2])
    names = list(result.rms_levels.mujoco)
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names):
        # Floored at 1e-16 like the envelopes: a run that fails by its first sample on
        # every model has nothing but zeros to put on a log axis.
        rms = np.maximum(result.rms_levels.mujoco[name][idx], 1e-16)     # cases x levels
        med = np.median(rms, axis=0)
        ax.loglog(dts, med, "o-", label="MuJoCo vs redundant, median")
        ax.loglog(dts, rms.max(axis=0), "s-", label="max over cases")
        ax.loglog(dts, med[0] * (dts / dts[0]) ** cfg.mujoco_order, "k:",
                  label=f"slope {cfg.mujoco_order:g}")
        own = max(float(np.median(result.rms_levels.redundant[name][idx])), 1e-16)
        ax.loglog(hs, [16 * own, own], "^-", label="redundant model's own error")
        ax.set_xlabel("timestep [s]")
        ax.set_ylabel(f"RMS error of {name}")
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
        _plain_log_labels(ax)
        _timestep_ticks(ax, [*dts, *hs])
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def _region_of_attraction(result, path: Path) -> None:
    idx = result.finished
    models = list(result.outcomes)
    dev = result.deviations[idx]
    converged = np.array([result.outcomes[m].outcome[idx] == Outcome.CONVERGED.value
                          for m in models], float)
    score = converged.mean(axis=0)
    axes_names = [a.name for a in result.config.region]
    if np.ptp(score):
        i, j = influential_coordinates(dev, score)
    else:
        i, j = 0, min(1, len(axes_names) - 1)
    fig, axes = plt.subplots(1, len(models), figsize=(3.6 * len(models), 3.6), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, models):
        outcome = result.outcomes[name].outcome[idx].astype(str)
        for kind in dict.fromkeys(list(_OUTCOME_COLORS) + sorted(set(outcome))):
            sel = outcome == kind
            if sel.any():
                ax.scatter(dev[sel, i], dev[sel, j], s=14, c=_OUTCOME_COLORS.get(kind, "tab:red"),
                           label=f"{kind} ({sel.sum()})")
        if name != "mujoco" and "mujoco" in result.outcomes:
            apart = outcome != result.outcomes["mujoco"].outcome[idx].astype(str)
            if apart.any():
                ax.scatter(dev[apart, i], dev[apart, j], s=60, facecolors="none",
                           edgecolors="black", linewidths=0.9,
                           label=f"outcome differs from MuJoCo ({apart.sum()})")
        ax.set_title(name)
        ax.set_xlabel(_label(result, i))
        ax.legend(fontsize=7, loc="best")
    axes[0].set_ylabel(_label(result, j))
    fig.suptitle("region of attraction: closed-loop outcome per initial state")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _conditioning(result, path: Path) -> None:
    """Condition (3) over the region: the smallest sigma_min/sigma_max of dF/dq_d over
    each case's run on MuJoCo, and where the models part (not consistent)."""
    idx = result.finished
    m = result.config.mechanism
    dev = result.deviations[idx]
    cond = result.outcomes["mujoco"].min_conditioning[idx]
    values = np.log10(np.maximum(cond, 1e-16))
    i, j = scatter_axes(result, values)
    fig, ax = plt.subplots(figsize=(6.4, 5))
    sc = ax.scatter(dev[:, i], dev[:, j], c=values, cmap="magma", s=28, edgecolors="none")
    fig.colorbar(sc, ax=ax, label="log10 min sigma_min/sigma_max of dF/dq_d (condition (3))")
    near = cond < m.model.singular_bound
    if near.any():
        ax.scatter(dev[near, i], dev[near, j], marker="x", c="tab:blue", s=40,
                   label=f"near singular (< {m.model.singular_bound:g}): {near.sum()}")
    pr = result.pairs.get(GATED_PAIR)
    if pr is not None:
        bad = ~pr.agrees()[idx]
        if bad.any():
            ax.scatter(dev[bad, i], dev[bad, j], facecolors="none", edgecolors="tab:red",
                       s=70, linewidths=1.0, label=f"{GATED_PAIR} not agreeing: {bad.sum()}")
    ax.set_xlabel(_label(result, i))
    ax.set_ylabel(_label(result, j))
    ax.set_title("condition (3) over the region, and where the models part", fontsize=10)
    if near.any() or (pr is not None and (~pr.agrees()[idx]).any()):
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _output_feedback(result, path: Path) -> None:
    """Per model: LQ cost per case under observer vs full-state feedback, and the CDF of
    their ratio."""
    idx = result.finished
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    # Models that agree draw on top of each other: decreasing sizes, hollow markers and
    # dash patterns keep every one visible.
    styles = [("o", 60, "-"), ("s", 34, "--"), ("^", 16, ":"), ("D", 8, "-.")]
    for (name, by_fb), (marker, size, dash) in zip(result.performance.items(), styles * 4):
        js = by_fb["state"].lq_cost[idx]
        jo = by_fb["observer"].lq_cost[idx]
        ax1.scatter(js, jo, s=size, marker=marker, facecolors="none", linewidths=1.1,
                    edgecolors=_rgb(name), label=name)
        ratio = np.sort(jo / js)
        ax2.step(ratio, np.arange(1, ratio.size + 1) / ratio.size, where="post", label=name,
                 linestyle=dash, lw=1.6, color=_rgb(name))
    lim = [min(ax1.get_xlim()[0], ax1.get_ylim()[0]), max(ax1.get_xlim()[1], ax1.get_ylim()[1])]
    ax1.plot(lim, lim, "k:", lw=0.8, label="equal cost")
    obs = result.prepared.observer
    ax1.set(xscale="log", yscale="log", xlabel="LQ cost, full-state feedback",
            ylabel="LQ cost, observer feedback",
            title=f"{obs.kind} from {', '.join(obs.sensor_model.sensors)}")
    ax2.set(xscale="log", xlabel="LQ cost ratio observer / full state", ylabel="share of cases",
            title="what reading fewer sensors costs, per case")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _trajectories(result, path: Path) -> None:
    """The typical case: every model's compared variables, and each pair's discrepancy
    with MuJoCo's error estimate dotted."""
    m = result.config.mechanism
    c = result.typical
    kept = result.kept.get(c)
    if kept is None:
        return
    names = list(m.defaults.compared)
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 1.9 * len(names) + 1), sharex=True,
                             squeeze=False)
    for row, name in enumerate(names):
        k = m.column[name]
        for model, tr in kept.items():
            axes[row, 0].plot(tr["t"], tr["z"][:, k], color=_rgb(model), lw=1.2,
                              ls="-" if model == "mujoco" else "--", label=model)
        axes[row, 0].set_ylabel(f"{name} [{m.variable(name).unit}]")
        for key in result.pairs:
            a, b = pair_models(key)
            if a in kept and b in kept:
                d = np.abs(kept[a]["z"][:, k] - kept[b]["z"][:, k])
                axes[row, 1].semilogy(kept[a]["t"], np.maximum(d, 1e-18), lw=1, label=key)
        _plain_log_labels(axes[row, 1])
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7)
    axes[0, 0].set_title(f"{m.name}: typical case {c}")
    axes[0, 1].set_title("|discrepancy| of each pair")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(result, run_dir: Path) -> list[str]:
    names = []
    run_dir = Path(run_dir)
    m = result.config.mechanism
    idx = result.finished
    if not idx.size:
        return names
    for key in result.pairs:
        if pair_models(key)[0] == REFERENCE_MODEL:
            name = f"discrepancy_{key.replace('~', '_vs_')}.png"
            _discrepancy(result, key, run_dir / name)
            names.append(name)
    if result.envelopes:
        _envelopes(result, run_dir / "error_envelopes.png")
        names.append("error_envelopes.png")
    if result.rms_levels is not None:
        _error_vs_timestep(result, run_dir / "error_vs_timestep.png")
        names.append("error_vs_timestep.png")
    if result.level_errors:
        if _work_precision(result, run_dir / "work_precision.png"):
            names.append("work_precision.png")
    if m.control is not None:
        _region_of_attraction(result, run_dir / "region_of_attraction.png")
        names.append("region_of_attraction.png")
    if m.system().m and "mujoco" in result.outcomes:
        _conditioning(result, run_dir / "conditioning.png")
        names.append("conditioning.png")
    if result.performance:
        _output_feedback(result, run_dir / "output_feedback.png")
        names.append("output_feedback.png")
    if result.typical in result.kept:
        _trajectories(result, run_dir / "trajectories.png")
        names.append("trajectories.png")
    return names


def _work_precision(result, path: Path) -> bool:
    """MuJoCo's discrepancy from the exact model against its steps per simulated second:
    at the file's own solref (the ``mujoco_file`` levels) and at the harness's accurate
    setup (solref tied to dt)."""
    found = result.file_settings
    if found is None or not found.lines:
        return False
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    units = list(dict.fromkeys(line.unit for line in found.lines))
    styles = {"file": "o-", "accurate": "s--"}
    for line in found.lines:
        y = np.maximum(np.asarray(line.max_discrepancy, dtype=float), 1e-18)
        ax.loglog(line.steps_per_second, y, styles.get(line.setup, "^-"),
                  label=f"{line.setup}, worst in {line.unit} ({line.variable} at the coarsest; "
                  + ", ".join(f"{h:g}" for h in line.timesteps) + " s)")
    ax.set_xlabel("MuJoCo steps per simulated second")
    ax.set_ylabel(f"max |d| vs exact [{', '.join(units)}]")
    ax.set_title("work-precision: file settings vs accurate", fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
