"""report.md of a validate run, for any mechanism: what was run, the verdicts, the
numerical error, the closed loop's outcomes, condition (3), the worst cases, output
feedback, the latest roa and power studies of the same settings, the figures; and the
console's summary table."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..comparison import pair_models
from ..pipeline.store import studies
from ..pipeline.verdicts import GATED_PAIR
from ..tolerance import tolerance_text
from .power_files import power_table
from .roa_files import roa_header, roa_table

__all__ = ["report_md", "console_table", "reduced_steps_text"]


def reduced_steps_text(summary: dict, cfg: dict) -> str:
    """How the reduced models' steps were chosen, in words (:mod:`harness.pipeline.steps`)."""
    fine = ", ".join(f"{h:.4g}" for h in cfg["reduced_steps"]) + " s"
    choice = summary.get("reduced_step_choice") or {}
    firsts = {tuple(c["first"]) for c in choice.values() if c.get("first")}
    if not firsts:
        return f"at h = {fine}"
    first = ", ".join(f"{h:.4g}" for h in sorted(next(iter(firsts)), reverse=True)) + " s"
    cases = summary.get("cases_finished")
    counts = ", ".join(f"{name} {c['refined_cases']}" for name, c in choice.items())
    share = next(iter(choice.values()))["serve_share"]
    return (f"at h = {first} first, refined to {fine} where their own error took more than "
            f"{share:g} of MuJoCo's measured allowance, a level failed or the exact forms' "
            f"estimates disagreed ({counts} of {cases} cases)")


def _g(value, spec=".3g") -> str:
    return "n/a" if value is None else format(value, spec)


def _units(mechanism) -> list[str]:
    """The compared variables' units, in the order they first appear."""
    return list(dict.fromkeys(mechanism.variable(v).unit for v in mechanism.defaults.compared))


def _worst_cell(agg: dict, unit: str) -> str:
    """'0.00526 knee_R': a pair's worst discrepancy in `unit`, naming the variable."""
    worst = agg.get("by_unit", {}).get(unit)
    return "n/a" if worst is None else f"{_g(worst['max_raw'])} {worst['variable']}"


def _gate_cell(agg: dict) -> str:
    if not agg.get("gated"):
        return "-"
    return "pass" if agg.get("passes") == agg["cases"] else f"FAIL {agg['cases'] - agg['passes']}"


def console_table(summary: dict, mechanism) -> str:
    units = _units(mechanism)
    lines = [f"{'pair':<24} {'cases':>5}  {'verdicts':<36} "
             + " ".join(f"{'worst |d| [' + u + ']':<22} {'extrap [' + u + ']':>13}"
                        for u in units)
             + f" {'within tol':>10} {'gate':>6}"]
    for key, agg in summary["pairs"].items():
        verdicts = ", ".join(f"{k} {v}" for k, v in sorted(agg["verdicts"].items()))
        within = agg.get("within_tolerance")
        within = "n/a" if within is None else f"{within}/{agg['cases']}"
        cells = []
        for u in units:
            extrap = agg.get("by_unit", {}).get(u, {}).get("max_extrapolated")
            cells.append(f"{_worst_cell(agg, u):<22} {_g(extrap):>13}")
        lines.append(f"{key:<24} {agg['cases']:>5}  {verdicts:<36} " + " ".join(cells)
                     + f" {within:>10} {_gate_cell(agg):>6}")
    if summary.get("tolerance"):
        tol = {v: t["value"] for v, t in summary["tolerance"].items()}
        units_of = {v: t["unit"] for v, t in summary["tolerance"].items()}
        lines.append(f"tolerance: {tolerance_text(tol, units_of)}; gate: "
                     f"{', '.join(summary['gate']['pairs']) or 'none'} (exit 1 when a gated "
                     "pair fails a case; a pair held to the tolerance passes a case within it)")
    order = summary.get("observed_order")
    if order and order["median"] is not None:
        lines.append(f"observed MuJoCo order: median {order['median']:.3f} "
                     f"(min {order['min']:.3f}, max {order['max']:.3f}; nominal "
                     f"{order['nominal']:g})")
    if summary.get("perturbation"):
        lines.append(f"reduced models perturbed: {summary['perturbation']['spec']} "
                     "(MuJoCo keeps the true parameters; the observed order above is then "
                     "the rate of approach to the perturbed model, near 0 where the model "
                     "error dominates, not MuJoCo's convergence)")
    if mechanism.control is not None:
        roa = ", ".join(f"{m} {o['region_of_attraction_fraction']:.0%}"
                        for m, o in summary["outcomes"].items())
        lines.append(f"converged (region of attraction share of the sampled region): {roa}")
    near = {m: o["near_singular_cases"] for m, o in summary["outcomes"].items()
            if o["near_singular_cases"]}
    if near:
        lines.append("near a singularity of the constraints (condition (3) below "
                     f"{summary['condition_3']['bound']:g}): "
                     + ", ".join(f"{m} {n} cases" for m, n in near.items()))
    fb = summary.get("output_feedback")
    if fb is not None:
        ratios = ", ".join(f"{m} {_g(row['median_lq_cost_ratio'])}"
                           for m, row in fb["models"].items())
        lines.append(f"output feedback ({fb['observer']} from {', '.join(fb['sensors'])}): "
                     f"median per-case LQ cost ratio to full-state feedback: {ratios}"
                     + ("; quantized readings: verdicts compare runs that round differently "
                        "(report.md)" if _quantized(summary) else ""))
    for w in summary.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)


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
             f"{sm['model']}). Observability margin {fb['observability_margin']:.3g} "
             f"(`harness sensors`); the design's error contracts by "
             f"{fb['observer_rate_per_period']:.5f} per period (time constant "
             f"{fb['observer_time_constant']:.3g} s). Against the same cases under full-state "
             "feedback (each model at its coarsest step):", "",
             "| model | feedback | region of attraction | median settling [s] | median overshoot "
             "| median effort | median LQ cost | median cost ratio |",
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
                  "\"Numerical error\" do not measure integration error. Rerun with the "
                  "quantization (and noise) at 0 for verdicts on the physics.", ""]
    else:
        lines += [""]
    return lines


def _condition_section(result, summary: dict) -> list[str]:
    c3 = summary["condition_3"]
    lines = ["## Condition (3)", "",
             f"Condition (3) is watched as {c3['measure']}; a case below {c3['bound']:g} fails "
             "as `near_singular` on every model alike (there the dependent coordinates are "
             "ill-determined by the constraints and the redundant form's B(q) blows up). "
             "Smallest over the cases: "
             + ", ".join(f"{k} {_g(v)}" for k, v in c3["min"].items()) + "."]
    near = {k: o["near_singular_cases"] for k, o in summary["outcomes"].items()
            if o["near_singular_cases"]}
    if near:
        lines += ["", "**The region reaches a singularity**: "
                  + ", ".join(f"{k} {n} of {summary['cases_finished']} cases" for k, n in near.items())
                  + " came within the bound (`conditioning.png` shows where, with the cases "
                    "whose models part)."]
    drift = {k: o["drifted_cases"] for k, o in summary["outcomes"].items() if o["drifted_cases"]}
    if drift:
        lines += ["", "**Drift off the constraints**: " + ", ".join(
            f"{k} {n} cases" for k, n in drift.items()) + " drifted beyond the tolerance."]
    return lines + [""]


def report_md(result, summary: dict, figures: list[str], run_dir: Path) -> str:
    cfg = summary["configuration"]
    config = result.config
    m = config.mechanism
    lines = [f"# Validation run: {m.title}", "",
             "MuJoCo against the engine's reduced models"
             + (", open loop with its inputs held." if _held(config)
                else ", under one control law on every model." if m.closed_loop
                else ", open loop."),
             "" if not summary["interrupted"] else "**The run was interrupted; the figures "
             "below cover the cases finished before the interruption.**", "",
             "## What was run", "",
             f"- mechanism `{m.name}`; parameters: `{cfg['params']}` (see `params.toml`)"
             + "".join(f"; {k} `{v}`" for k, v in m.option_values.items())]
    if "equilibrium" in summary:
        eq = summary["equilibrium"]
        label = result.design.label or "the equilibrium"
        lines.append(f"- {label}: " + ", ".join(f"{k} = {v:.4g}" for k, v in eq.items()))
    lines += [f"- {cfg['cases']} cases ({cfg['sampler']}, seed {cfg['seed']}), horizon "
              f"{cfg['duration']} s"
              + (f", control period {cfg['control_period']} s (zero-order hold)"
                 if cfg.get("control_period") else ""),
              f"- MuJoCo plant `{cfg['plant']}`: {summary['plant']['description']}"
              + (" **(legacy setup: verdicts are coarse)**" if summary["plant"]["legacy"] else ""),
              f"- MuJoCo ({cfg['integrator']}"
              + (f", motor `{cfg['motor']}`" if cfg.get("motor") else "") + ") at dt = "
              + ", ".join(f"{dt:.4g}" for dt in cfg["mujoco_timesteps"]) + " s; reduced models ("
              + ", ".join(f"{k} {v}" for k, v in summary["reduced_integrators"].items())
              + ") " + reduced_steps_text(summary, cfg),
              f"- models: {', '.join(cfg['models'])}"
              + "".join(f"; {name}: {v.doc}" for name, v in m.model.variants.items()
                        if name in cfg["models"]), ""]
    pert = summary.get("perturbation")
    if pert:
        rel = ", ".join(f"{k} {v:+.3g}" for k, v in pert["relative"].items())
        lines += [f"**Injected model error**: the reduced models run with `{pert['spec']}` "
                  f"(relative change {rel}); MuJoCo and the controller keep the true "
                  "parameters.", ""]
    if summary["region_half_widths"]:
        bounds = summary["region_bounds"]
        n = len(summary["region_coordinates"])
        lines += ["Sampled region (deviations from the nominal state, lowest and highest):", "",
                  "| | " + " | ".join(summary["region_coordinates"]) + " |",
                  "|" + "---|" * (n + 1),
                  "| low | " + " | ".join(f"{v:.4g}" for v in bounds["low"]) + " |",
                  "| high | " + " | ".join(f"{v:.4g}" for v in bounds["high"]) + " |", ""]
    for w in summary.get("warnings", []):
        lines += [f"**Warning**: {w}.", ""]
    lines += _file_settings_section(summary)
    unit_list = _units(m)
    lines += ["## Verdicts", "",
              "A pair is `consistent` when every compared variable's largest discrepancy is "
              f"within Fs = {summary['verdict_rule']['safety_factor']} times MuJoCo's measured "
              "numerical error (Richardson, two timesteps) plus twice the reduced model's, plus "
              "a floor (" + ", ".join(f"{k} {v:g}" for k, v in
                                      summary["verdict_rule"]["floors"].items())
              + "; Roache's grid-convergence index). Where a side fails, the pair is compared "
              "up to the first failure; both failing alike with nothing to compare (by the "
              "first sample) is `same_failure`.", "",
              _gate_text(summary), "",
              "Each unit's worst compared variable (the largest discrepancy in that unit, "
              "named), its discrepancy extrapolated to zero step and the first model's "
              "numerical error estimate there:", "",
              "| pair | verdicts | within tolerance | gate | "
              + " | ".join(f"worst d [{u}] | extrapolated | num. err. (first model)"
                           for u in unit_list) + " |",
              "|---|---|---|---|" + "---|---|---|" * len(unit_list)]
    for key, agg in summary["pairs"].items():
        v = ", ".join(f"{k} {n}" for k, n in sorted(agg["verdicts"].items()))
        within = agg.get("within_tolerance")
        cells = []
        for u in unit_list:
            worst = agg.get("by_unit", {}).get(u)
            if worst is None:
                cells.append("n/a | n/a | n/a")
                continue
            var = worst["variable"]
            cells.append(f"{_g(worst['max_raw'])} ({var}) | {_g(worst['max_extrapolated'])} | "
                         f"{_g(agg[var]['max_numerical_error_a'])}")
        lines.append(f"| {key} | {v} | "
                     + ("n/a" if within is None else f"{within} of {agg['cases']}")
                     + f" | {_gate_cell(agg)} | " + " | ".join(cells) + " |")
    order = summary.get("observed_order")
    lines += ["", "## Numerical error", ""]
    if _quantized(summary):
        lines += ["**Quantized sensors: the figures below are not integration errors** (see "
                  "\"Output feedback\").", ""]
    if order:
        lines += [f"Observed MuJoCo order ({order['method']}): median {order['median']:.3f}, "
                  f"range {order['min']:.3f} .. {order['max']:.3f} (nominal "
                  f"{order['nominal']:g}; {order['within_0.2_of_nominal']} of {order['cases']} "
                  "cases within 0.2 of it)." if order["median"] is not None
                  else "Observed order: not available.", ""]
    if pert and cfg["levels"] <= 2:
        lines += ["With an injected model error the rate of approach to the (perturbed) "
                  "redundant model measures the model error, not MuJoCo's convergence; run "
                  "`--levels 3` for MuJoCo's own order.", ""]
    if GATED_PAIR in summary["pairs"]:
        pair = summary["pairs"][GATED_PAIR]
        for u, worst in pair.get("by_unit", {}).items():
            agg = pair[worst["variable"]]
            if agg["max_numerical_error_a"]:
                ratio = agg["max_numerical_error_b"] / max(agg["max_numerical_error_a"], 1e-300)
                lines.append(f"The redundant model's own integration error on "
                             f"{worst['variable']} (the worst in {u}) is {ratio:.2g} of "
                             "MuJoCo's.")
    lines += ["", "## Outcomes", ""]
    for name, o in summary["outcomes"].items():
        counts = ", ".join(f"{k} {n}" for k, n in sorted(o["counts"].items()))
        roa = (f"{o['region_of_attraction_fraction']:.1%} of the sampled region converges ("
               if o["region_of_attraction_fraction"] is not None else "(")
        lines.append(f"- {name}: {roa}{counts}); {o['saturated_cases']} cases saturate an "
                     f"input; max |F(q)| = {o['max_residual']:.3g}")
    for key, agg in summary["pairs"].items():
        if agg.get("disagree_on_convergence"):
            lines.append(f"- {key}: the two disagree on convergence in "
                         f"{agg['disagree_on_convergence']} cases")
        a, b = pair_models(key)
        for side, lost, kept in (("a", a, b), ("b", b, a)):
            n = agg.get("failed_only", {}).get(side, 0)
            if n:
                lines.append(f"- {key}: {lost} fails in {n} cases where {kept} does not"
                             + (f" (a controller judged on {kept} would be trusted where the "
                                "mechanism fails)" if lost == "mujoco" else ""))
    lines += [""] + _condition_section(result, summary)
    lines += ["## Worst cases", ""]
    idx = result.finished
    shown = [v.name for v in m.coordinates[:m.n_independent]]
    for key, pr in result.pairs.items():
        by_unit = summary["pairs"][key].get("by_unit") or {}
        rank = next(iter(by_unit.values()))["variable"] if by_unit else m.worst_by
        worst_var = pr.variables[rank]
        worst = idx[np.argsort(-worst_var.max[idx], kind="stable")[:5]]
        lines.append(f"**{key}** (largest {rank} discrepancy):")
        lines.append("")
        lines.append("| case | " + " | ".join(f"{s}(0)" for s in shown)
                     + f" | verdict | max d{rank} | at t [s] |")
        lines.append("|---|" + "---|" * (len(shown) + 3))
        for c in worst:
            x0 = result.initial[c]
            lines.append(f"| {c} | " + " | ".join(f"{x0[m.column[s]]:.4g}" for s in shown)
                         + f" | {pr.verdict[c]} | {worst_var.max[c]:.3g} | "
                         f"{worst_var.t_max[c]:.3g} |")
        lines.append("")
    lines += _feedback_section(summary)
    if m.control is not None:
        if config.feedback == "observer":
            # Both studies are made under full-state feedback: they do not describe this run.
            lines += ["## Region of attraction along rays, power of the verdict", "",
                      "Not quoted: `harness roa` and `harness power` studies are made under "
                      "full-state feedback, and this run used output feedback.", ""]
        else:
            lines += _roa_section(config, run_dir)
    if summary.get("imported"):
        # A file's model has no named parameters to perturb: its numbers are the file's.
        lines += ["## Power of the verdict", "",
                  "Not measured: `harness power` perturbs a declared mechanism's named "
                  "parameters, and an imported file has none of its own (it takes no `--mjcf`).",
                  ""]
    elif config.feedback != "observer":
        lines += _power_section(config)
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures]
    gated = ", ".join(f"`{k}`" for k in summary.get("gate", {}).get("pairs", [])) or "none"
    lines += ["", f"Exit code: {summary['exit_code']} (0 when every gated pair ({gated}) "
              "passes every case: it agrees, consistent or failing alike; a pair held to the "
              "tolerance stays within it)."]
    return "\n".join(lines) + "\n"


def _held(config) -> bool:
    from reduced_model.control import HeldInputs
    return config.design is None and isinstance(config.law, HeldInputs)


def _start_shift_lines(summary: dict) -> list[str]:
    """Where the runs started against the file's reference: the reference's own opening,
    and the largest move the assembly made over the cases."""
    found = summary.get("start_shift") or {}
    ref, cases = found.get("reference"), found.get("cases")
    if ref is None and cases is None:
        return []
    name = found.get("reference_name") or "the reference"
    text = []
    if ref is not None and ref["shift"] > 1e-9:
        text.append(f"The reference `{name}` does not close the loops (open by "
                    f"{ref['loop_opening']:.3g}): the assembly moves {ref['coordinate']} by "
                    f"{ref['shift']:.3g} to close them, so MuJoCo's own run of the file from "
                    f"`{name}` starts with a closing transient of that size; every run here "
                    "starts from the assembled state.")
    elif ref is not None:
        text.append(f"The reference `{name}` closes the loops (open by "
                    f"{ref['loop_opening']:.3g}).")
    if cases is not None and cases["coordinate"]:
        text.append(f"With each case's offsets the assembly moved a dependent coordinate by "
                    f"up to {cases['max']:.3g} ({cases['coordinate']}, case {cases['case']}; "
                    "per case in `case_health.csv`, `start_shift`).")
    return [" ".join(text), ""]


def _gate_text(summary: dict) -> str:
    """The gate and the tolerance in one paragraph."""
    tol = summary.get("tolerance") or {}
    text = tolerance_text({v: t["value"] for v, t in tol.items()},
                          {v: t["unit"] for v, t in tol.items()})
    gated = ", ".join(f"`{k}`" for k in summary.get("gate", {}).get("pairs", [])) or "none"
    return (f"The tolerance (`--tolerance`): {text or 'none'}; every pair reports the cases "
            "within it, and MuJoCo at a file's own settings is held to it (a `consistent` "
            "verdict there can sit beside a large discrepancy, since that setup's own step "
            f"error is large). Gated pairs (`--gate`; the exit code and JUnit failures): "
            f"{gated}.")


def _file_settings_section(summary: dict) -> list[str]:
    """An imported file's own settings against the accurate ones, in one sentence and a
    work-precision table (summary["file_settings"])."""
    found = summary.get("file_settings")
    lines = []
    if summary.get("imported"):
        lines += ["## The imported model", "", summary["imported"]["notes"] + ".", ""]
        lines += _start_shift_lines(summary)
    if not found:
        return lines
    lines += ["## MuJoCo at the file's settings", "", f"**{found['sentence']}**", "",
              f"- file settings (`mujoco_file`): {found['file_description']}; verdicts "
              + ", ".join(f"{k} {v}" for k, v in found["file_verdicts"].items()),
              f"- accurate settings (`mujoco`): {found['accurate_description']}; verdicts "
              + ", ".join(f"{k} {v}" for k, v in found["accurate_verdicts"].items()), "",
              "A `consistent` verdict of `mujoco_file~redundant` is the usual test at the file's "
              "own timestep: the discrepancy is within Fs times MuJoCo's step error there "
              "(Richardson on its first two levels), so that step error can hide a model error; "
              "the work-precision line below tells the two apart (a step error falls with dt, "
              "the solref's softness stays).", "",
              "Work-precision (per unit, the largest |d| of any compared variable of that unit "
              "against the exact model extrapolated to zero step, over every case and sample; "
              "the variable named is the worst at the coarsest step; `work_precision.png`):",
              "", "| setup | dt [s] | steps per s | max discrepancy |", "|---|---|---|---|"]
    for line in found["lines"]:
        unit = line.get("unit", found["unit"])
        for h, w, d in zip(line["timesteps"], line["steps_per_second"],
                           line["max_discrepancy"]):
            lines.append(f"| {line['setup']} | {h:.4g} | {w:.4g} | {_g(d)} {unit} "
                         f"({line.get('variable') or found['variable']}) |")
    return lines + [""]


def _rendered(kind: str, settings: dict, render):
    """(directory, render(doc)) of the latest study of `kind` made for `settings` that
    renders, or None: a study written in another format is passed over (for an older one
    that renders), never an error of the run."""
    for where, doc in studies(kind, settings):
        try:
            return where, render(doc)
        except (KeyError, TypeError, ValueError):
            continue
    return None


def _roa_section(config, run_dir: Path) -> list[str]:
    """The latest `harness roa` study for this run's design and plant, if there is one."""
    found = _rendered("roa", config.design_settings(),
                      lambda doc: (roa_header(doc), roa_table(doc)))
    if found is None:
        return ["## Region of attraction along rays", "",
                "No `harness roa` study for this design and plant yet; `harness roa` finds "
                "each model's boundary along rays in a plane of the region.", ""]
    where, (text, rows) = found
    # A path to the figure that works wherever the run and the study are.
    figure = os.path.relpath(Path(where).resolve() / "roa.png", Path(run_dir).resolve())
    return ["## Region of attraction along rays", "", f"From `{where}/roa.md`: {text}", ""
            ] + rows + ["", f"![roa]({figure})", ""]


def _power_section(config) -> list[str]:
    """The latest `harness power` table made for this run's settings, if there is one."""
    found = _rendered("power", config.settings(), power_table)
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
