"""Files of a validation run: report.md, summary.json, cases.csv, params.toml, figures."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import fields
from pathlib import Path

import numpy as np

from reduced_model.params import parameters_to_toml

from ...comparison import safety_factor
from ...outputs import versions
from . import initial_states
from .mujoco_model import NOMINAL_ORDER, PLANTS
from .validate import (FLOORS, ValidationResult, exit_code, kept_cases, pair_summary,
                       performance_summary, reduced_integrators)

__all__ = ["write_run", "summary_dict", "console_table"]

def _clean(value):
    """JSON-safe: NaN -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def summary_dict(result: ValidationResult, *, interrupted: bool = False) -> dict:
    cfg = result.config
    idx = result.finished
    outcomes = {}
    for name, o in result.outcomes.items():
        oc = o.outcome[idx]
        kinds, counts = np.unique(oc.astype(str), return_counts=True)
        settle = o.settling_time[idx]
        outcomes[name] = {"counts": {str(k): int(c) for k, c in zip(kinds, counts)},
                          "region_of_attraction_fraction": float(np.mean(oc == "converged")),
                          "saturated_cases": int(np.sum(o.saturated[idx])),
                          "max_residual": float(np.max(o.max_residual[idx])),
                          "median_settling_time": float(np.nanmedian(settle))
                          if np.any(np.isfinite(settle)) else None}
    orders = result.orders[idx] if result.orders is not None else None
    finite = orders[np.isfinite(orders)] if orders is not None else np.array([])
    return _clean({
        "configuration": cfg.as_dict(),
        "parameters": cfg.params.as_dict(),
        "versions": versions(),
        "equilibrium": result.equilibrium.as_dict(),
        "K": result.K.tolist(),
        "reduced_integrators": reduced_integrators(cfg),
        "region_half_widths": None if result.region is None else list(result.region.half_widths),
        "region_bounds": None if result.region is None else
        dict(zip(("low", "high"), (b.tolist() for b in result.region.bounds()))),
        "region_coordinates": list(initial_states.DEVIATION_NAMES),
        "outcomes": outcomes,
        "pairs": {key: pair_summary(result, key) for key in result.pairs},
        "observed_order": {"method": result.order_method,
                           "median": float(np.median(finite)) if finite.size else None,
                           "min": float(finite.min()) if finite.size else None,
                           "max": float(finite.max()) if finite.size else None,
                           "nominal": NOMINAL_ORDER[cfg.integrator],
                           "within_0.2_of_nominal": int(np.sum(
                               np.abs(finite - NOMINAL_ORDER[cfg.integrator]) <= 0.2)),
                           "cases": int(finite.size)},
        "verdict_rule": {"safety_factor": safety_factor(cfg.levels),
                         "allowance": "Fs*max|eps_mujoco| + 2*max|eps_reduced| + floor",
                         "floors": dict(FLOORS)},
        "plant": {"name": cfg.plant, "motor": cfg.motor, "integrator": cfg.integrator,
                  "description": PLANTS[cfg.plant].description,
                  "legacy": cfg.plant == "dcmotor-euler"},
        "perturbation": None if not cfg.perturb else {
            **cfg.perturb.as_dict(), "relative": cfg.perturb.relative(cfg.params),
            "reduced_parameters": cfg.reduced_params.as_dict()},
        "kept_cases": kept_cases(result) if result.kept else {},
        **({"output_feedback": _output_feedback(result)} if result.observer is not None else {}),
        "cases_finished": int(len(idx)),
        "chunk_retries": int(result.retries),
        "exit_code": 130 if interrupted else exit_code(result),
        "interrupted": interrupted,
    })


def _part_rows(part: dict, pair_keys: list[str]):
    """Rows of one finished chunk, case by case (then pair by pair): the order of
    cases.csv, which therefore does not depend on how the sweep was chunked."""
    x0 = part["initial"]
    for local, case in enumerate(part["ids"]):
        for key in pair_keys:
            pr = part["pairs"][key]
            a, b = key.split("~")
            oa, ob = part["outcomes"][a], part["outcomes"][b]
            row = {"case": int(case), "pair": key,
                   "r0": x0[local, 0], "rdot0": x0[local, 1], "theta0": x0[local, 2],
                   "thetadot0": x0[local, 3], "i0": x0[local, 4], "alpha0": x0[local, 5],
                   "verdict": pr.verdict[local], "failed_side": pr.failed_side[local],
                   "outcome_a": oa.outcome[local], "outcome_b": ob.outcome[local]}
            for name, v in pr.variables.items():
                for metric in fields(v):
                    row[f"{metric.name}_{name}"] = getattr(v, metric.name)[local]
            for side, o in (("a", oa), ("b", ob)):
                row[f"final_distance_{side}"] = o.final_distance[local]
                row[f"settling_time_{side}"] = o.settling_time[local]
                row[f"max_residual_{side}"] = o.max_residual[local]
                row[f"saturated_{side}"] = bool(o.saturated[local])
            row["observed_order"] = part["orders"][local] if part["orders"] is not None else ""
            yield row


def _fmt(value):
    if isinstance(value, (float, np.floating)):
        return "" if not np.isfinite(value) else repr(float(value))
    return str(value)


class CaseTable:
    """cases.csv, streamed: one file per finished chunk, joined in case order at the end."""

    def __init__(self, run_dir: Path, pair_keys: list[str]):
        self.dir = Path(run_dir) / ".cases"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.pair_keys = list(pair_keys)
        self.header = None

    def write_part(self, part: dict) -> None:
        rows = _part_rows(part, self.pair_keys)
        path = self.dir / f"{int(part['ids'][0]):010d}.csv"
        with path.open("w", newline="") as fh:
            writer = None
            for row in rows:
                if writer is None:
                    self.header = list(row)
                    writer = csv.DictWriter(fh, fieldnames=self.header)
                writer.writerow({k: _fmt(v) for k, v in row.items()})

    def finish(self, dest: Path) -> None:
        with Path(dest).open("w", newline="") as out:
            if self.header:
                csv.writer(out).writerow(self.header)
            for path in sorted(self.dir.glob("*.csv")):
                with path.open() as fh:
                    shutil.copyfileobj(fh, out)
                path.unlink()
        self.dir.rmdir()


def _g(value, spec=".3g") -> str:
    return "n/a" if value is None else format(value, spec)


def console_table(summary: dict) -> str:
    lines = [f"{'pair':<24} {'cases':>5}  {'verdicts':<44} {'max |dr| m':>10} {'max |dth| rad':>13}"
             f" {'extrap dth':>10}"]
    for key, agg in summary["pairs"].items():
        verdicts = ", ".join(f"{k} {v}" for k, v in sorted(agg["verdicts"].items()))
        r, th = agg["r"], agg["theta"]
        lines.append(f"{key:<24} {agg['cases']:>5}  {verdicts:<44} {_g(r['max_raw']):>10} "
                     f"{_g(th['max_raw']):>13} {_g(th['max_extrapolated']):>10}")
    order = summary["observed_order"]
    if order["median"] is not None:
        lines.append(f"observed MuJoCo order: median {order['median']:.3f} "
                     f"(min {order['min']:.3f}, max {order['max']:.3f}; nominal "
                     f"{order['nominal']:g})")
    if summary.get("perturbation"):
        lines.append(f"reduced models perturbed: {summary['perturbation']['spec']} "
                     "(MuJoCo keeps the true parameters)")
    roa = ", ".join(f"{m} {o['region_of_attraction_fraction']:.0%}"
                    for m, o in summary["outcomes"].items())
    lines.append(f"converged (region of attraction share of the sampled region): {roa}")
    fb = summary.get("output_feedback")
    if fb is not None:
        ratios = ", ".join(f"{m} {_g(row['median_lq_cost_ratio'])}"
                           for m, row in fb["models"].items())
        lines.append(f"output feedback ({fb['observer']} from {', '.join(fb['sensors'])}): "
                     f"median per-case LQ cost ratio to full-state feedback: {ratios}"
                     + ("; quantized readings: verdicts compare runs that round differently "
                        "(report.md)" if _quantized(summary) else ""))
    return "\n".join(lines)


def _output_feedback(result: ValidationResult) -> dict:
    obs = result.observer
    kal = obs.kalman
    return {"observer": obs.kind, "sensors": list(obs.sensor_model.sensors),
            "sensor_model": obs.sensor_model.as_dict(),
            "observability_margin": obs.observability.margin,
            "observer_rate_per_period": obs.rate,
            "observer_time_constant": float(-obs.control_period / np.log(obs.rate)),
            "kalman_gain": kal.L.tolist(),
            "models": performance_summary(result)}


def _sensor_text(sm: dict) -> str:
    """'r: noise 0.0005, theta: step 0.001534' (units of each sensor), or 'exact'."""
    parts = []
    for s in sm["sensors"]:
        bits = ([f"noise sd {sm['noise'][s]:.4g}"] if sm["noise"][s] else []) + (
            [f"step {sm['quantization'][s]:.4g}"] if sm["quantization"][s] else [])
        parts.append(f"{s}: {', '.join(bits) if bits else 'exact'}")
    return "; ".join(parts)


def _quantized(summary: dict) -> bool:
    sm = summary.get("configuration", {}).get("sensors")
    return bool(sm) and any(sm["quantization"].values())


def _feedback_section(summary: dict) -> list[str]:
    fb = summary.get("output_feedback")
    if fb is None:
        return []
    sm = fb["sensor_model"]
    article = "an" if fb["observer"][0] in "aeiou" else "a"
    lines = ["## Output feedback", "",
             f"The LQR acted on {article} **{fb['observer']}** observer's estimate from the "
             f"sensors {', '.join(fb['sensors'])} ({_sensor_text(sm)}; delay {sm['delay']:g} s; "
             f"{sm['model']}). Observability margin {fb['observability_margin']:.3g}"
             f" (`harness sensors`); the design's error contracts by {fb['observer_rate_per_period']:.5f} "
             f"per period (time constant {fb['observer_time_constant']:.3g} s). Against the same "
             "cases under full-state feedback (each model at its coarsest step):", "",
             "| model | feedback | region of attraction | median settling [s] | median overshoot [m] "
             "| median effort [V^2 s] | median LQ cost | median cost ratio |",
             "|---|---|---|---|---|---|---|---|"]
    def g(v):
        return "-" if v is None else f"{v:.3g}"
    for name, row in fb["models"].items():
        for kind in ("observer", "state"):
            r = row[kind]
            ratio = g(row["median_lq_cost_ratio"]) if kind == "observer" else "1"
            lines.append(f"| {name} | {kind} | {r['roa_share']:.1%} | "
                         f"{g(r['median_settling_time'])} | {g(r['median_overshoot'])} | "
                         f"{g(r['median_effort'])} | {g(r['median_lq_cost'])} | {ratio} |")
    lines += ["", "Medians over the cases; the cost ratio is the median of the per-case ratios "
              "(observer / full state); regions of attraction here are at the coarsest step, "
              "the outcome counts above at the finest."]
    if any(sm["quantization"].values()):
        lines += ["", "Quantization is on: two runs whose states differ by less than one count "
                  "can round a reading differently, so the verdicts compare trajectories that "
                  "no longer depend smoothly on the step (`differs` at about one count times "
                  "the gain is expected), and the observed order and error estimates of "
                  "\"Numerical error\" do not measure integration error. Rerun with "
                  "`--quantization theta=0` (and `--noise r=0`) for verdicts on the physics.", ""]
    else:
        lines += [""]
    return lines


def _report_md(result: ValidationResult, summary: dict, figures: list[str]) -> str:
    cfg = summary["configuration"]
    eq = summary["equilibrium"]
    lines = ["# Validation run", "",
             "MuJoCo against the reduced models of the Ball-and-Beam stand, under one LQR law.",
             "" if not summary["interrupted"] else "**The run was interrupted; the figures "
             "below cover the cases finished before the interruption.**", "",
             "## What was run", "",
             f"- parameters: `{cfg['params']}` (see `params.toml`); ball `{cfg['ball']}`",
             f"- equilibrium `{cfg['equilibrium']}`: r0 = {eq['r']:.4g} m, theta = "
             f"{eq['theta']:.4g} rad, i0 = {eq['i']:.4g} A, e0 = {eq['e']:.4g} V",
             f"- {cfg['cases']} cases ({cfg['sampler']}, seed {cfg['seed']}), horizon "
             f"{cfg['duration']} s, control period {cfg['control_period']} s (zero-order hold)",
             f"- MuJoCo plant `{cfg['plant']}`: {summary['plant']['description']}"
             + (" **(legacy setup: verdicts are coarse)**" if summary["plant"]["legacy"] else ""),
             f"- MuJoCo ({cfg['integrator']}, motor `{cfg['motor']}`) at dt = "
             + ", ".join(f"{dt:.4g}" for dt in cfg["mujoco_timesteps"]) + " s; reduced models "
             "(" + ", ".join(f"{m} {k}" for m, k in summary["reduced_integrators"].items())
             + ") at h = " + ", ".join(f"{h:.4g}" for h in cfg["reduced_steps"]) + " s",
             f"- models: {', '.join(cfg['models'])}", ""]
    pert = summary.get("perturbation")
    if pert:
        rel = ", ".join(f"{k} {v:+.3g}" for k, v in pert["relative"].items())
        lines += [f"**Injected model error**: the reduced models run with `{pert['spec']}` "
                  f"(relative change {rel}); MuJoCo and the controller keep the true "
                  "parameters.", ""]
    if summary["region_half_widths"]:
        bounds = summary["region_bounds"]
        lines += ["Sampled region (deviations from the equilibrium, lowest and highest):", "",
                  "| | " + " | ".join(summary["region_coordinates"]) + " |",
                  "|" + "---|" * 6,
                  "| low | " + " | ".join(f"{v:.4g}" for v in bounds["low"]) + " |",
                  "| high | " + " | ".join(f"{v:.4g}" for v in bounds["high"]) + " |", ""]
    lines += ["## Verdicts", "",
              "A pair is `consistent` when every compared variable's largest discrepancy is "
              f"within Fs = {summary['verdict_rule']['safety_factor']} times MuJoCo's measured "
              "numerical error (Richardson, two timesteps) plus twice the reduced model's, plus "
              "a floor (" + ", ".join(f"{k} {v:g}" for k, v in
                                      summary["verdict_rule"]["floors"].items())
              + "; Roache's grid-convergence index). Where a side fails (the ball leaves "
              "the chute, ...), the pair is compared up to the first failure; both failing "
              "alike with nothing to compare (by the first sample) is `same_failure`.", "",
              "| pair | verdicts | max raw dr [m] | max raw dtheta [rad] | max raw dalpha [rad] | "
              "max raw di [A] | extrapolated dtheta [rad] | MuJoCo num. err. dtheta |",
              "|---|---|---|---|---|---|---|---|"]
    for key, agg in summary["pairs"].items():
        v = ", ".join(f"{k} {n}" for k, n in sorted(agg["verdicts"].items()))
        lines.append(f"| {key} | {v} | {_g(agg['r']['max_raw'])} | {_g(agg['theta']['max_raw'])}"
                     f" | {_g(agg['alpha']['max_raw'])} | {_g(agg['i']['max_raw'])} | "
                     f"{_g(agg['theta']['max_extrapolated'])} | "
                     f"{_g(agg['theta']['max_numerical_error_a'])} |")
    order = summary["observed_order"]
    lines += ["", "## Numerical error", ""]
    if _quantized(summary):
        lines += ["**Quantized sensors: the figures below are not integration errors** (see "
                  "\"Output feedback\").", ""]
    lines += [f"Observed MuJoCo order ({order['method']}): median {order['median']:.3f}, "
              f"range {order['min']:.3f} .. {order['max']:.3f} (nominal {order['nominal']:g}; "
              f"{order['within_0.2_of_nominal']} of {order['cases']} cases within 0.2 of it)."
              if order["median"] is not None else "Observed order: not available.", ""]
    if pert and cfg["levels"] <= 2:
        lines += ["With an injected model error the rate of approach to the (perturbed) "
                  "redundant model measures the model error, not MuJoCo's convergence; run "
                  "`--levels 3` for MuJoCo's own order.", ""]
    if "mujoco~redundant" in summary["pairs"]:
        agg = summary["pairs"]["mujoco~redundant"]
        ratio = agg["theta"]["max_numerical_error_b"] / max(agg["theta"]["max_numerical_error_a"],
                                                            1e-300)
        lines.append(f"The redundant model's own integration error on theta is {ratio:.2g} "
                     "of MuJoCo's.")
    lines += ["", "## Region of attraction", ""]
    for name, o in summary["outcomes"].items():
        counts = ", ".join(f"{k} {n}" for k, n in sorted(o["counts"].items()))
        lines.append(f"- {name}: {o['region_of_attraction_fraction']:.1%} of the sampled region "
                     f"converges ({counts}); {o['saturated_cases']} cases saturate the voltage; "
                     f"max |F(q)| = {o['max_residual']:.3g} m^2")
    for key, agg in summary["pairs"].items():
        if agg["disagree_on_convergence"]:
            lines.append(f"- {key}: the two disagree on convergence in "
                         f"{agg['disagree_on_convergence']} cases")
        a, b = key.split("~")
        for side, lost, kept in (("a", a, b), ("b", b, a)):
            n = agg.get("failed_only", {}).get(side, 0)
            if n:
                lines.append(f"- {key}: {lost} fails in {n} cases where {kept} does not"
                             + (f" (a controller judged on {kept} would be trusted where the "
                                "stand fails)" if lost == "mujoco" else ""))
    lines += ["", "## Worst cases", ""]
    idx = result.finished
    for key, pr in result.pairs.items():
        theta = pr.variables["theta"]
        worst = idx[np.argsort(-theta.max[idx], kind="stable")[:5]]
        lines.append(f"**{key}** (largest theta discrepancy):")
        lines.append("")
        lines.append("| case | r(0) | theta(0) | theta_dot(0) | verdict | max dtheta | at t [s] | "
                     "max dr |")
        lines.append("|---|---|---|---|---|---|---|---|")
        for c in worst:
            x0 = result.initial[c]
            lines.append(f"| {c} | {x0[0]:.4g} | {x0[2]:.4g} | {x0[3]:.4g} | {pr.verdict[c]} | "
                         f"{theta.max[c]:.3g} | {theta.t_max[c]:.3g} | "
                         f"{pr.variables['r'].max[c]:.3g} |")
        lines.append("")
    lines += _feedback_section(summary)
    if result.config.feedback == "observer":
        # Both studies are made under full-state feedback: they do not describe this run.
        lines += ["## Region of attraction along rays, power of the verdict", "",
                  "Not quoted: `harness roa` and `harness power` studies are made under "
                  "full-state feedback, and this run used output feedback.", ""]
    else:
        lines += _roa_section(result)
        lines += _power_section(result)
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures]
    lines += ["", f"Exit code: {summary['exit_code']} (0 when every MuJoCo/redundant case is "
              "consistent, compared up to the failure where both fail alike, or "
              "`same_failure`)."]
    return "\n".join(lines) + "\n"


def _roa_section(result: ValidationResult) -> list[str]:
    """The latest `harness roa` study for this run's design and plant, if there is one."""
    from .roa_cli import latest
    found = latest(result.config)
    if found is None:
        return ["## Region of attraction along rays", "",
                "No `harness roa` study for this design and plant yet; `harness roa` finds "
                "each model's boundary along rays in the (r, theta) plane.", ""]
    where, summary, rows = found
    return ["## Region of attraction along rays", "", f"From `{where}/roa.md`: {summary}", ""
            ] + rows + ["", f"![roa]({Path('..') / where.name / 'roa.png'})", ""]


def _power_section(result: ValidationResult) -> list[str]:
    """The latest `harness power` table made for this run's settings, if there is one."""
    from .power_cli import latest_table
    found = latest_table(result.config)
    if found is None:
        return ["## Power of the verdict", "",
                "No `harness power` study for these settings yet; run `harness power` with the "
                "same options to measure the smallest model error each parameter's verdict "
                "flags.", ""]
    where, rows = found
    return ["## Power of the verdict", "",
            f"From `{where}/power.md` (same sweep, plant and parameters): the smallest relative "
            "error in each reduced-model parameter that the MuJoCo/redundant verdict flags.", ""
            ] + rows + [""]


def write_run(result: ValidationResult, run_dir: Path, *, interrupted: bool = False,
              cases: CaseTable | None = None) -> dict:
    """Write the run's files into `run_dir` (which exists); `cases` holds the streamed
    cases.csv parts. Returns the summary."""
    from . import figures
    run_dir = Path(run_dir)
    (run_dir / "params.toml").write_text(parameters_to_toml(result.config.params))
    if cases is not None:
        cases.finish(run_dir / "cases.csv")
    names = figures.write_all(result, run_dir)
    summary = summary_dict(result, interrupted=interrupted)
    timing = {"seconds": result.timings}
    with (run_dir / "summary.json").open("w") as fh:
        json.dump({**summary, "timing": timing}, fh, indent=2, sort_keys=True)
    (run_dir / "report.md").write_text(_report_md(result, summary, names))
    return summary
