"""PNG figures of a validation run (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from . import sweep  # noqa: E402
from .validate import COMPARED, ValidationResult  # noqa: E402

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
    return f"{sweep.DEVIATION_NAMES[k]} [{sweep.UNITS[k]}]"


def _discrepancy(result: ValidationResult, key: str, path: Path) -> None:
    pr = result.pairs[key]
    values = np.log10(np.maximum(pr["max_theta"], 1e-16))
    i, j = influential_coordinates(result.deviations, values)
    fig, ax = plt.subplots(figsize=(6.4, 5))
    sc = ax.scatter(result.deviations[:, i], result.deviations[:, j], c=values, cmap="viridis",
                    s=28, edgecolors="none")
    bad = pr["verdict"] != "consistent"
    ax.scatter(result.deviations[bad, i], result.deviations[bad, j], facecolors="none",
               edgecolors="tab:red", s=60, linewidths=1.0, label="not consistent")
    fig.colorbar(sc, ax=ax, label="log10 max |d theta| [rad]")
    ax.set_xlabel(_label(i))
    ax.set_ylabel(_label(j))
    ax.set_title(f"{key}: discrepancy over the initial-condition region")
    if bad.any():
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _envelopes(result: ValidationResult, path: Path) -> None:
    mj = result.runs["mujoco"]
    t = mj[-1].t
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    eps = np.abs(mj[-1].z - mj[-2].z)
    for ax, (name, k) in zip(axes, (("r", COMPARED["r"]), ("theta", COMPARED["theta"]))):
        for key in result.pairs:
            if not key.startswith("mujoco~"):
                continue
            other = result.runs[key.split("~")[1]][-1].z
            d = np.abs(mj[-1].z[:, :, k] - other[:, :, k])
            ax.semilogy(t, np.maximum(d.max(axis=0), 1e-16), label=f"{key} max over cases")
            ax.semilogy(t, np.maximum(np.median(d, axis=0), 1e-16), "--", lw=0.8,
                        label=f"{key} median")
        ax.semilogy(t, np.maximum(eps[:, :, k].max(axis=0), 1e-16), "k:",
                    label="MuJoCo numerical error (max)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"|d {name}| [{'m' if name == 'r' else 'rad'}]")
        ax.set_title(f"error envelope of {name}")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _error_vs_timestep(result: ValidationResult, path: Path) -> None:
    cfg = result.config
    mj = result.runs["mujoco"]
    ref = result.runs["redundant"][-1].z
    dts = np.array(cfg.mujoco_timesteps)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    for ax, name in zip(axes, ("r", "theta", "alpha")):
        k = COMPARED[name]
        rms = np.array([np.sqrt(np.mean((run.z[:, :, k] - ref[:, :, k]) ** 2, axis=1)) for run in mj])
        ax.loglog(dts, np.median(rms, axis=1), "o-", label="MuJoCo vs redundant, median")
        ax.loglog(dts, rms.max(axis=1), "s-", label="max over cases")
        guide = np.median(rms, axis=1)[0] * dts / dts[0]
        ax.loglog(dts, guide, "k:", label="slope 1")
        red = result.runs["redundant"]
        hs = np.array([cfg.reduced_step, cfg.reduced_step / 2])
        err_fine = np.sqrt(np.mean((red[-1].z[:, :, k] - red[-2].z[:, :, k]) ** 2, axis=1)) / 15
        ax.loglog(hs, [16 * np.median(err_fine), np.median(err_fine)], "^-",
                  label="redundant model's own error (ETDRK4)")
        ax.set_xlabel("timestep [s]")
        ax.set_ylabel(f"RMS error of {name}")
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _region_of_attraction(result: ValidationResult, path: Path) -> None:
    models = list(result.outcomes)
    converged = np.array([result.outcomes[m]["outcome"] == "converged" for m in models], float)
    spread = converged.std(axis=0) + converged.mean(axis=0) * 1e-3
    i, j = influential_coordinates(result.deviations, spread) if np.ptp(spread) else (2, 0)
    fig, axes = plt.subplots(1, len(models), figsize=(3.6 * len(models), 3.6), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, models):
        outcome = result.outcomes[name]["outcome"].astype(str)
        for kind, color in _OUTCOME_COLORS.items():
            sel = outcome == kind
            if sel.any():
                ax.scatter(result.deviations[sel, i], result.deviations[sel, j], s=14, c=color,
                           label=f"{kind} ({sel.sum()})")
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
    if "mujoco" in result.runs and len(result.runs["mujoco"]) >= 2:
        _envelopes(result, run_dir / "error_envelopes.png")
        names.append("error_envelopes.png")
        if "redundant" in result.runs:
            _error_vs_timestep(result, run_dir / "error_vs_timestep.png")
            names.append("error_vs_timestep.png")
    _region_of_attraction(result, run_dir / "region_of_attraction.png")
    names.append("region_of_attraction.png")
    return names
