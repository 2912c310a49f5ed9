"""The files of a generic validate run (:mod:`harness.validate`): summary.json,
cases.csv, report.md, trajectories.png, and (with an MJCF) run.mcap and run.rrd
through :mod:`harness.logs`."""

from __future__ import annotations

import csv
import importlib.metadata
import json
import platform
from dataclasses import fields
from pathlib import Path

import numpy as np

from .comparison import safety_factor
from .validate import SweepResult, exit_code

__all__ = ["summary", "write_run", "versions"]

_PACKAGES = ("mujoco", "numpy", "scipy", "sympy", "control", "matplotlib")


def versions() -> dict:
    """Python's and the numerical packages' versions, as a run reports them."""
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _stats(values: np.ndarray) -> dict:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"min": None, "median": None, "max": None}
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def summary(result: SweepResult) -> dict:
    cfg, m = result.config, result.config.mechanism
    every = np.arange(len(result.deviations))
    pairs = {key: pr.aggregates(every) for key, pr in result.pairs.items()}
    out = {"mechanism": m.name, "configuration": cfg.as_dict(), "pairs": pairs,
           "failures": {name: int(np.sum(tr.failure != "")) for name, tr in
                        result.finest.items()},
           "max_constraint_residual": {name: float(np.nanmax(tr.residual)) for name, tr in
                                       result.finest.items()},
           "timings_s": result.timings, "typical_case": result.typical,
           "parameters": {f.name: getattr(cfg.params, f.name) for f in fields(cfg.params)},
           "versions": versions(),
           "verdict_rule": {"safety_factor": safety_factor(cfg.levels),
                            "allowance": "Fs*max|eps_mujoco| + 2*max|eps_reduced| + floor",
                            "floors": dict(m.compared)},
           "exit_code": exit_code(result), "warnings": cfg.warnings()}
    if result.orders is not None:
        out["observed_order"] = {**_stats(result.orders), "nominal": m.mujoco_order,
                                 "method": "MuJoCo's own levels" if cfg.levels >= 3 else
                                 "approach to the redundant model extrapolated to zero step"}
    return out


def write_run(result: SweepResult, run_dir: Path, *, logs: bool = True) -> dict:
    """summary.json, cases.csv, report.md, trajectories.png and (with `logs`, for a
    mechanism with an MJCF) run.mcap and run.rrd in `run_dir`."""
    run_dir.mkdir(parents=True, exist_ok=True)
    m = result.config.mechanism
    summ = summary(result)
    (run_dir / "summary.json").write_text(json.dumps(summ, indent=2) + "\n")
    with (run_dir / "cases.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        axes = [a.name for a in result.config.region]
        head = ["case"] + [f"d_{a}" for a in axes] + [f"{n}0" for n in m.state_names]
        for key in result.pairs:
            head += [f"{key}:verdict"] + [f"{key}:max_{c}" for c in m.compared]
        if result.orders is not None:
            head.append("observed_order")
        w.writerow(head)
        for c in range(len(result.deviations)):
            row = [c] + [repr(float(v)) for v in result.deviations[c]]
            row += [repr(float(v)) for v in result.initial[c]]
            for key, pr in result.pairs.items():
                row += [pr.verdict[c]] + [f"{pr.variables[n].max[c]:.6g}" for n in m.compared]
            if result.orders is not None:
                row.append(f"{result.orders[c]:.4f}")
            w.writerow(row)
    figures = _figures(result, run_dir)
    if logs and result.config.mechanism.build_model is not None:
        from .logs import KeptPoses, kept_cases, write_mcap, write_rrd
        kept = kept_cases(result)
        poses = KeptPoses(result, kept)
        write_mcap(result, run_dir / "run.mcap", kept, poses)
        write_rrd(result, run_dir / "run.rrd", poses)
        summ["kept_cases"] = kept
        (run_dir / "summary.json").write_text(json.dumps(summ, indent=2) + "\n")
    (run_dir / "report.md").write_text(_report(result, summ, figures))
    return summ


def _figures(result: SweepResult, run_dir: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    m = result.config.mechanism
    c = result.typical
    names = list(m.compared)
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 1.9 * len(names) + 1), sharex=True,
                             squeeze=False)
    colours = {"mujoco": "tab:red", "redundant": "tab:blue", "multipliers": "tab:green"}
    for row, name in enumerate(names):
        k = m.column[name]
        unit = next(v.unit for v in m.coordinates + m.rates + m.actuator_states
                    if v.name == name)
        for model, tr in result.finest.items():
            axes[row, 0].plot(result.t, tr.z[c, :, k], color=colours.get(model), lw=1.2,
                              ls="-" if model == "mujoco" else "--", label=model)
        axes[row, 0].set_ylabel(f"{name} [{unit}]")
        for key in result.pairs:
            a, b = key.split("~")
            d = np.abs(result.finest[a].z[c, :, k] - result.finest[b].z[c, :, k])
            axes[row, 1].semilogy(result.t, np.maximum(d, 1e-18), lw=1, label=key)
        if "mujoco" in result.errors:
            axes[row, 1].semilogy(result.t, np.maximum(np.abs(result.errors["mujoco"][c, :, k]),
                                                       1e-18), "k:", lw=1,
                                  label="MuJoCo's error estimate")
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7)
    axes[0, 0].set_title(f"{m.name}: typical case {c}")
    axes[0, 1].set_title("|discrepancy| of each pair")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(run_dir / "trajectories.png", dpi=110)
    plt.close(fig)
    return ["trajectories.png"]


def _report(result: SweepResult, summ: dict, figures: list[str]) -> str:
    cfg, m = result.config, result.config.mechanism
    lines = [f"# {m.title}", "",
             f"{cfg.cases} cases ({cfg.sampler}, seed {cfg.seed}) x {cfg.duration} s; region: "
             + ", ".join(f"{a.name} +-{a.half_width:g}" if a.below is None
                         else f"{a.name} -{a.below:g}..+{a.half_width:g}" for a in cfg.region)
             + " about the nominal state. MuJoCo "
             f"{m.mujoco_integrator} at " + ", ".join(f"{dt:g}" for dt in cfg.mujoco_timesteps)
             + f" s (nominal order {m.mujoco_order:g}); reduced models RK4 at "
             f"{cfg.reduced_step:g} and {cfg.reduced_step / 2:g} s. "
             + ("" if cfg.control_period is None else
                f"Closed loop: the mechanism's control law, held over {cfg.control_period:g} s "
                "periods, on every model. ")
             + f"{m.notes}.", "",
             "| pair | verdicts | variable | max raw | max extrapolated | max error est. a | "
             "max error est. b |", "|---|---|---|---|---|---|---|"]
    for key, entry in summ["pairs"].items():
        verdicts = ", ".join(f"{k} {v}" for k, v in entry["verdicts"].items())
        for j, name in enumerate(m.compared):
            e = entry[name]
            lines.append(f"| {key if j == 0 else ''} | {verdicts if j == 0 else ''} | {name} | "
                         f"{e['max_raw']:.3g} | {e['max_extrapolated']:.3g} | "
                         f"{e['max_numerical_error_a']:.3g} | {e['max_numerical_error_b']:.3g} |")
    if "observed_order" in summ:
        o = summ["observed_order"]
        lines += ["", f"MuJoCo's observed order ({o['method']}): {o['min']:.3g} .. "
                      f"{o['max']:.3g}, median {o['median']:.3g} (nominal {o['nominal']:g})."]
    lines += ["", "Max |F(q)| over the horizon: " + ", ".join(
        f"{k} {v:.2g}" for k, v in summ["max_constraint_residual"].items()) + ".", ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
