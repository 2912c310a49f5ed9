"""summary.json of a validate run, for any mechanism (its keys are a contract: added to,
never renamed), and the versions every run file records."""

from __future__ import annotations

import numpy as np

from ..comparison import safety_factor, worst_by_unit
from ..outcome import Outcome
from ..pipeline import verdicts
from ..pipeline.config import START_SHIFT_BOUND
from ..pipeline.steps import SERVE_SHARE
from ..runs import start_shift
from ..studies.validate import ValidationResult
from ..versions import versions

__all__ = ["summary", "clean", "failures_by_model", "pair_summary"]


def clean(value):
    """JSON-safe: NaN -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _stats(values: np.ndarray) -> dict:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"min": None, "median": None, "max": None}
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def failures_by_model(result: ValidationResult) -> dict[str, int]:
    idx = result.finished
    return {name: int(np.sum(o.failure_labels()[idx] != "")) for name, o in
            result.outcomes.items()}


def summary(result: ValidationResult, *, interrupted: bool = False,
            warnings: list[str] | None = None) -> dict:
    cfg = result.config
    m = cfg.mechanism
    idx = result.finished
    outcomes = {}
    for name, o in result.outcomes.items():
        oc = o.outcome[idx]
        kinds, counts = np.unique(oc.astype(str), return_counts=True)
        settle = o.settling_time[idx]
        roa = float(np.mean(oc == Outcome.CONVERGED.value)) if m.control is not None else None
        outcomes[name] = {"counts": {str(k): int(c) for k, c in zip(kinds, counts)},
                          "region_of_attraction_fraction": roa,
                          "saturated_cases": int(np.sum(o.saturated[idx])),
                          "max_residual": float(np.max(o.max_residual[idx])),
                          "median_settling_time": float(np.nanmedian(settle))
                          if np.any(np.isfinite(settle)) else None,
                          "min_conditioning": float(np.min(o.min_conditioning[idx])),
                          "near_singular_cases": int(np.sum(oc == Outcome.NEAR_SINGULAR.value)),
                          "drifted_cases": int(np.sum(oc == Outcome.DRIFTED.value))}
    orders = result.orders[idx] if result.orders is not None else None
    finite = orders[np.isfinite(orders)] if orders is not None else np.array([])
    d = result.design
    axes = cfg.region
    out = {
        "mechanism": m.name,
        "configuration": cfg.as_dict(),
        "parameters": cfg.params.as_dict(),
        "versions": versions(),
        "reduced_integrators": {name: cfg.reduced_scheme(name) for name in cfg.reduced_models},
        # Per reduced model: its first pair of steps and the cases at (h, h/2), refined
        # where its own error did not serve MuJoCo's allowance (or the exact forms'
        # estimates disagreed), or all of them without a first pair
        # (harness.pipeline.steps).
        "reduced_step_choice": {
            name: {"first": cfg.first_steps_list(name),
                   "refined": [cfg.reduced_step, cfg.reduced_step / 2],
                   "refined_cases": (int(np.sum(result.refined[name][idx]))
                                     if name in result.refined else 0),
                   "serve_share": SERVE_SHARE}
            for name in cfg.reduced_models},
        "region_half_widths": None if cfg.ics is not None else [a.half_width for a in axes],
        "region_bounds": None if cfg.ics is not None else
        {"low": [0.0 - a.low for a in axes], "high": [a.half_width for a in axes]},
        "region_coordinates": [a.title for a in axes],
        "outcomes": outcomes,
        "pairs": {key: pair_summary(result, key) for key in result.pairs},
        "gate": {"pairs": cfg.gated_pairs,
                 "rule": "a gated pair fails a case unless it agrees (consistent, or both "
                         "failing alike); a pair held to the tolerance (MuJoCo at a file's "
                         "own settings) unless neither side fails alone and every variable "
                         "stays within its tolerance; exit 1 when a gated pair fails a "
                         "finished case"},
        "tolerance": {name: {"value": tol, "unit": m.variable(name).unit}
                      for name, tol in cfg.tolerance.items()},
        "failures": failures_by_model(result),
        "max_constraint_residual": {name: float(np.nanmax(o.max_residual[idx]))
                                    for name, o in result.outcomes.items()},
        "condition_3": {"measure": ("|dF/dq_d| / |dF/dq| (one constraint)"
                                    if len(m.coordinates) - m.n_independent == 1 else
                                    "sigma_min/sigma_max of dF/dq_dependent")
                        + ", its smallest value over each run",
                        "bound": m.model.singular_bound,
                        "min": {name: float(np.min(o.min_conditioning[idx]))
                                for name, o in result.outcomes.items()}},
        "verdict_rule": {"safety_factor": safety_factor(cfg.levels),
                         "allowance": "Fs*max|eps_mujoco| + 2*max|eps_reduced| + floor",
                         "floors": dict(m.defaults.compared)},
        "plant": {"name": cfg.plant, "motor": cfg.plant_setup.drive,
                  "integrator": cfg.integrator, "description": cfg.plant_description,
                  "legacy": cfg.plant == "dcmotor-euler"},
        "perturbation": None if not cfg.perturb else {
            **cfg.perturb.as_dict(), "relative": cfg.perturb.relative(cfg.params),
            "reduced_parameters": cfg.reduced_params.as_dict()},
        "kept_cases": result.kept_cases() if result.kept else {},
        "typical_case": result.typical,
        "cases_finished": int(len(idx)),
        "chunk_retries": int(result.retries),
        "exit_code": 130 if interrupted else result.exit_code,
        "interrupted": interrupted,
        "warnings": list(m.hints.warnings) + list(
            warnings if warnings is not None else cfg.warnings() + result.outcome_warnings()),
        "observed_order": {**_stats(finite), "method": result.order_method,
                           "nominal": cfg.mujoco_order,
                           "within_0.2_of_nominal": int(np.sum(
                               np.abs(finite - cfg.mujoco_order) <= 0.2)),
                           "cases": int(finite.size)} if orders is not None else None,
    }
    if d is not None:
        out["equilibrium"] = {k: v for k, v in d.point.items()}
        out["setpoint"] = dict(d.setpoint)
        out["K"] = np.asarray(d.law.K).tolist()
    if result.prepared.observer is not None:
        out["output_feedback"] = _output_feedback(result)
    if result.file_settings is not None:
        out["file_settings"] = result.file_settings.as_dict()
    out["start_shift"] = _start_shift(result)
    if m.hints.source:
        out["imported"] = {"source": m.model.provenance.get(m.model.default_preset, ""),
                           "notes": m.hints.notes}
    if out["observed_order"] is None:
        del out["observed_order"]
    return clean(out)


def _start_shift(result: ValidationResult) -> dict:
    """How far the assembly moved the starts: at the reference itself (its own opening)
    and over the finished cases (from the reference with each case's offsets)."""
    cfg, idx, m = result.config, result.finished, result.config.mechanism
    out = {"bound": START_SHIFT_BOUND, "reference_name": m.hints.reference or None}
    if cfg.ics is None:
        shift, coordinate, opening = cfg.reference_shift
        out["reference"] = {"shift": shift, "coordinate": coordinate or None,
                            "loop_opening": opening}
    if result.initial is not None and len(idx):
        shift, coordinate = start_shift(m, cfg.nominal[0], result.initial[idx])
        k = int(np.argmax(shift))
        out["cases"] = {"max": float(shift[k]), "coordinate": coordinate[k] or None,
                        "case": int(idx[k])}
    return out


def pair_summary(result: ValidationResult, key: str) -> dict:
    """summary.json's record of pair `key`: its aggregates (``PairMetrics.aggregates``),
    the worst variable in each unit, and the gate's view: how many finished cases pass
    its testcase, whether it is gated, held to the tolerance, and how many cases stay
    within the tolerance."""
    cfg, idx = result.config, result.finished
    m = cfg.mechanism
    pr = result.pairs[key]
    agg = pr.aggregates(idx)
    units = {v: m.variable(v).unit for v in pr.variables}
    agg["by_unit"] = {unit: {"variable": var, "max_raw": value,
                             "case_max_raw": agg[var]["case_max_raw"],
                             "max_extrapolated": agg[var]["max_extrapolated"]}
                      for unit, (var, value) in worst_by_unit(
                          {v: agg[v]["max_raw"] for v in pr.variables}, units).items()}
    within = verdicts.within_tolerance(pr, cfg.tolerance)
    agg["within_tolerance"] = None if within is None else int(np.sum(within[idx]))
    agg["passes"] = int(np.sum(verdicts.passes(key, pr, cfg.tolerance)[idx]))
    agg["gated"] = key in cfg.gated_pairs
    agg["held_to_tolerance"] = verdicts.held_to_tolerance(key)
    return agg


def _output_feedback(result: ValidationResult) -> dict:
    obs = result.prepared.observer
    kal = obs.kalman
    return {"observer": obs.kind, "sensors": list(obs.sensor_model.sensors),
            "sensor_model": obs.sensor_model.as_dict(),
            "observability_margin": obs.observability.margin,
            "observer_rate_per_period": obs.rate,
            "observer_time_constant": float(-obs.control_period / np.log(obs.rate)),
            "kalman_gain": kal.L.tolist(),
            "models": result.performance_summary()}
