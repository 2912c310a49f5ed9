"""PNG figures of a validation run (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from ...comparison import Verdict  # noqa: E402
from . import initial_states  # noqa: E402
from .validate import COMPARED, Outcome, ValidationResult  # noqa: E402

__all__ = ["write_all", "influential_coordinates"]

_OUTCOME_COLORS = {"converged": "tab:green", "unsettled": "tab:olive", "diverged": "tab:orange", "left_beam": "tab:red",
                   "nan": "black", "mujoco_warning": "tab:purple"}


def influential_coordinates(deviations: np.ndarray, values: np.ndarray) -> tuple[int, int]:
    """The two IC coordinates whose rank correlation with `values` is largest."""
    scores = []
    for k in range(deviations.shape[1]):
        col = deviations[:, k]
        if np.ptp(col) == 0 or np.ptp(values) == 0:
            scores.append(0.0)
            continue
        rho = spearmanr(col, values).statistic
        scores.append(0.0 if not np.isfinite(rho) else abs(rho))
    order = np.argsort(scores)[::-1]
    return int(order[0]), int(order[1])


def _label(k: int) -> str:
    return f"{initial_states.DEVIATION_NAMES[k]} [{initial_states.UNITS[k]}]"


def _discrepancy(result: ValidationResult, key: str, path: Path) -> None:
    idx = result.finished
    pr = result.pairs[key]
    values = np.log10(np.maximum(pr.variables["theta"].max[idx], 1e-16))
    dev = result.deviations[idx]
    i, j = influential_coordinates(dev, values)
    fig, ax = plt.subplots(figsize=(6.4, 5))
    sc = ax.scatter(dev[:, i], dev[:, j], c=values, cmap="viridis", s=28, edgecolors="none")
    bad = pr.verdict[idx] != Verdict.CONSISTENT.value
    ax.scatter(dev[bad, i], dev[bad, j], facecolors="none", edgecolors="tab:red", s=60,
               linewidths=1.0, label="not consistent")
    fig.colorbar(sc, ax=ax, label="log10 max |d theta| [rad]")
    ax.set_xlabel(_label(i))
    ax.set_ylabel(_label(j))
    ax.set_title(f"{key}: discrepancy over the initial-condition region", fontsize=10)
    if bad.any():
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _envelopes(result: ValidationResult, path: Path) -> None:
    t = result.t
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    for ax, name in zip(axes, ("r", "theta")):
        k = COMPARED[name]
        for key, env in result.envelopes.items():
            if not key.startswith("mujoco~"):
                continue
            line, = ax.semilogy(t, np.maximum(env["max"][:, k], 1e-16), label=f"{key} max")
            ax.semilogy(t, np.maximum(env["mean"][:, k], 1e-16), "--", lw=0.8,
                        color=line.get_color(), label=f"{key} mean")
        env = result.envelopes["mujoco_numerical_error"]
        ax.semilogy(t, np.maximum(env["max"][:, k], 1e-16), "k:",
                    label="MuJoCo numerical error, max")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"|d {name}| [{'m' if name == 'r' else 'rad'}]")
        ax.set_title(f"error envelope of {name} over all cases")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _error_vs_timestep(result: ValidationResult, path: Path) -> None:
    cfg = result.config
    idx = result.finished
    dts = np.array(cfg.mujoco_timesteps)
    hs = np.array([cfg.reduced_step, cfg.reduced_step / 2])
    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    for ax, name in zip(axes, ("r", "theta", "alpha")):
        rms = result.rms_levels.mujoco[name][idx]            # cases x levels
        med = np.median(rms, axis=0)
        ax.loglog(dts, med, "o-", label="MuJoCo vs redundant, median")
        ax.loglog(dts, rms.max(axis=0), "s-", label="max over cases")
        ax.loglog(dts, med[0] * dts / dts[0], "k:", label="slope 1")
        own = np.median(result.rms_levels.redundant[name][idx])
        ax.loglog(hs, [16 * own, own], "^-", label="redundant model's own error")
        ax.set_xlabel("timestep [s]")
        ax.set_ylabel(f"RMS error of {name}")
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _region_of_attraction(result: ValidationResult, path: Path) -> None:
    idx = result.finished
    models = list(result.outcomes)
    dev = result.deviations[idx]
    converged = np.array([result.outcomes[m].outcome[idx] == Outcome.CONVERGED.value
                          for m in models], float)
    score = converged.mean(axis=0)
    if np.ptp(score):
        i, j = influential_coordinates(dev, score)
    else:
        i, j = 2, 0    # theta - theta_eq against r - r0 when everything converges alike
    fig, axes = plt.subplots(1, len(models), figsize=(3.6 * len(models), 3.6), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, models):
        outcome = result.outcomes[name].outcome[idx].astype(str)
        for kind, color in _OUTCOME_COLORS.items():
            sel = outcome == kind
            if sel.any():
                ax.scatter(dev[sel, i], dev[sel, j], s=14, c=color, label=f"{kind} ({sel.sum()})")
        if name != "mujoco" and "mujoco" in result.outcomes:
            # Where this model's closed loop and MuJoCo's end differently.
            apart = outcome != result.outcomes["mujoco"].outcome[idx].astype(str)
            if apart.any():
                ax.scatter(dev[apart, i], dev[apart, j], s=60, facecolors="none",
                           edgecolors="black", linewidths=0.9,
                           label=f"outcome differs from MuJoCo ({apart.sum()})")
        ax.set_title(name)
        ax.set_xlabel(_label(i))
        ax.legend(fontsize=7, loc="best")
    axes[0].set_ylabel(_label(j))
    fig.suptitle("region of attraction: closed-loop outcome per initial state")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(result: ValidationResult, run_dir: Path) -> list[str]:
    names = []
    run_dir = Path(run_dir)
    for key in result.pairs:
        if key.startswith("mujoco~"):
            name = f"discrepancy_{key.replace('~', '_vs_')}.png"
            _discrepancy(result, key, run_dir / name)
            names.append(name)
    if result.envelopes:
        _envelopes(result, run_dir / "error_envelopes.png")
        names.append("error_envelopes.png")
    if result.rms_levels is not None:
        _error_vs_timestep(result, run_dir / "error_vs_timestep.png")
        names.append("error_vs_timestep.png")
    _region_of_attraction(result, run_dir / "region_of_attraction.png")
    names.append("region_of_attraction.png")
    if result.performance:
        _output_feedback(result, run_dir / "output_feedback.png")
        names.append("output_feedback.png")
    return names


def _output_feedback(result: ValidationResult, path: Path) -> None:
    """Per model: LQ cost per case under observer vs full-state feedback, and its CDF ratio."""
    idx = result.finished
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    # Models that agree draw on top of each other: decreasing sizes, hollow markers and
    # dash patterns keep every one visible.
    styles = [("o", 60, "-"), ("s", 34, "--"), ("^", 16, ":"), ("D", 8, "-.")]
    for (name, by_fb), (marker, size, dash) in zip(result.performance.items(), styles * 4):
        js = by_fb["state"].lq_cost[idx]
        jo = by_fb["observer"].lq_cost[idx]
        ax1.scatter(js, jo, s=size, marker=marker, facecolors="none", linewidths=1.1,
                    edgecolors=f"C{list(result.performance).index(name)}", label=name)
        ratio = np.sort(jo / js)
        ax2.step(ratio, np.arange(1, ratio.size + 1) / ratio.size, where="post", label=name,
                 linestyle=dash, lw=1.6)
    lim = [min(ax1.get_xlim()[0], ax1.get_ylim()[0]), max(ax1.get_xlim()[1], ax1.get_ylim()[1])]
    ax1.plot(lim, lim, "k:", lw=0.8, label="equal cost")
    ax1.set(xscale="log", yscale="log", xlabel="LQ cost, full-state feedback",
            ylabel="LQ cost, observer feedback",
            title=f"{result.observer.kind} from {', '.join(result.observer.sensor_model.sensors)}")
    ax2.set(xscale="log", xlabel="LQ cost ratio observer / full state", ylabel="share of cases",
            title="what reading fewer sensors costs, per case")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
