"""The files of a `harness power` study: power.json (its keys are a contract), the table
as Markdown (power.md, and the console's), power.png. The table is rendered from the
JSON document, so a later run's report shows a stored study the same way."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..studies.power import LADDER, SMALLEST, PowerResult

__all__ = ["power_doc", "power_table", "write_power"]


def power_doc(result: PowerResult) -> dict:
    """power.json's document of a study."""
    vc = result.config.validate
    return {"power": result.as_json(), "settings": vc.settings(), "study": result.config.as_dict(),
            "true_model_flagged": result.true_model_flagged, "cases": result.cases,
            "mujoco_failures": result.mujoco_failures, "interrupted": result.interrupted,
            "confirmation": result.confirmation,
            "chunk_retries": result.retries, "mechanism": vc.mechanism.name,
            "evaluations": {p: {s: {repr(e): v for e, v in sorted(d.items())}
                                for s, d in signs.items()}
                            for p, signs in result.evaluations.items()},
            "timing": {"seconds": {k: v for k, v in result.timings.items()
                                   if k != "evaluations"},
                       "evaluations": result.timings.get("evaluations")}}


def _pct(v) -> str:
    return "n/a" if v is None or v != v else f"{100 * v:.3g} %"


def _threshold(v) -> str:
    if not v:
        return "> 50 %"
    # At the search's lower end nothing failed below it: an upper bound only.
    return f"<= {_pct(v)}" if v <= SMALLEST else _pct(v)


def power_table(doc: dict) -> list[str]:
    """The power table of power.json's document as Markdown rows (also the console's)."""
    power, study = doc["power"], doc["study"]
    share = study["share"]
    cases = doc["cases"]
    head = ("| parameter | smallest flagged +err | smallest flagged -err | "
            + " | ".join(f"share at +-{100 * e:g} %" for e in LADDER) + " |")
    rows = [head, "|" + "---|" * (3 + len(LADDER))]
    for p in study["parameters"]:
        if p not in power:
            continue
        th = power[p]
        lad = th["ladder"]
        rows.append(f"| {p} | {_threshold(th['+'])} | {_threshold(th['-'])} | "
                    + " | ".join(f"{_pct(lad['+'].get(f'{e:g}'))} / "
                                 f"{_pct(lad['-'].get(f'{e:g}'))}" for e in LADDER) + " |")
    confirmation = doc.get("confirmation") or {}
    if confirmation:
        rows += ["", "Predicted from the forward sensitivities (the ladder's shares too) and "
                     "confirmed by the validate rule: share flagged at the threshold / at half "
                     "of it:", "", "| parameter | + at / at half | - at / at half | confirmed |",
                 "|---|---|---|---|"]
        for p in study["parameters"]:
            c = confirmation.get(p)
            if c is None:
                continue
            rows.append(f"| {p} | " + " | ".join(
                f"{_pct(c[s]['share_at'])} / {_pct(c[s]['share_at_half'])}" for s in "+-")
                + " | " + ", ".join(f"{s} yes" if c[s]["confirmed"] else
                                    f"{s} no, bisection: {_threshold(c[s].get('measured'))}"
                                    if "measured" in c[s] else f"{s} no"
                                    for s in "+-") + " |")
    failures = doc["mujoco_failures"]
    rows += ["", f"Flagged: the MuJoCo/redundant verdict is not `consistent` (nor "
                 f"`same_failure`) in >= {share:.0%} of {cases} cases. True model flagged in "
                 f"{doc['true_model_flagged']} of {cases} cases."
                 + (f" MuJoCo fails in {failures} cases; there the verdict compares the "
                    "trajectories up to the failure." if failures else "")
                 + (" **Interrupted: the thresholds are the brackets found so far.**"
                    if doc["interrupted"] else "")]
    return rows


def _figure(doc: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    power, study = doc["power"], doc["study"]
    names = [n for n in study["parameters"] if n in power]
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7.5, 0.35 * len(names) + 1.6))
    for sign, off, colour in (("+", -0.18, "tab:red"), ("-", 0.18, "tab:blue")):
        vals = [power[n][sign] for n in names]
        shown = [v if v else 0.5 for v in vals]
        bars = ax.barh(y + off, shown, height=0.34, color=colour,
                       label=f"{sign} error", alpha=0.85)
        for b, v in zip(bars, vals):
            if not v:
                b.set_hatch("//")
                b.set_alpha(0.3)
    ax.set_xscale("log")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlabel(f"smallest relative error flagged in >= {study['share']:.0%} of cases "
                  "(hatched: > 50 %)")
    ax.set_xlim(1e-6, 1)
    ax.grid(axis="x", which="both", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{doc['mechanism']}: what the MuJoCo/redundant verdict sees", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _steps_text(cfg: dict) -> str:
    """The redundant model's steps as the report's header names them: its first pair, then
    the refined one where a case's own error does not serve the allowance."""
    fine = ", ".join(f"{h:.4g}" for h in cfg["reduced_steps"]) + " s"
    first = (cfg.get("reduced_first_steps") or {}).get("redundant")
    if not first:
        return fine
    return (", ".join(f"{h:.4g}" for h in first) + f" s first, then {fine} where a case's "
            "own error does not serve the allowance")


def write_power(result: PowerResult, out: Path) -> dict:
    """power.json, power.png and power.md of a study into `out`; returns the document."""
    doc = power_doc(result)
    out.mkdir(parents=True, exist_ok=True)
    (out / "power.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    if result.thresholds:
        _figure(doc, out / "power.png")
    cfg = result.config.validate.as_dict()
    md = ["# Power of the validate verdict", "",
          f"Mechanism `{doc['mechanism']}`; sweep: {cfg['cases']} cases ({cfg['sampler']}, "
          f"seed {cfg['seed']}) x {cfg['duration']} s, plant `{cfg['plant']}` at dt = "
          + ", ".join(f"{d:.4g}" for d in cfg["mujoco_timesteps"]) + " s, reduced steps "
          + _steps_text(cfg) + f"; parameters `{cfg['params']}`. "
          + (f"Bisection to a factor {doc['study']['resolution_factor']:.3g}."
             if doc["study"]["method"] == "bisection" else
             "Thresholds from the linear model of the forward sensitivities, each confirmed by "
             "two evaluations."), ""] + power_table(doc) + ["", "![power](power.png)", ""]
    (out / "power.md").write_text("\n".join(md))
    return doc
