"""The files of a `harness roa` study: roa.json (its keys are a contract), roa.md,
roa.png. The header and the table are rendered from the JSON document, so a later run's
report shows a stored study the same way."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import sweep
from ..comparison import REFERENCE_MODEL, pair_key
from ..studies.roa import RoaResult
from .encoding import model_color

__all__ = ["roa_doc", "roa_header", "roa_table", "write_roa"]


def roa_doc(result: RoaResult) -> dict:
    """roa.json's document of a study."""
    doc = result.as_json()
    doc["settings"] = result.config.validate.design_settings()
    doc["timing"] = {"seconds": result.timings, "evaluations": result.evaluations}
    return doc


def roa_header(doc: dict) -> str:
    """The study in one paragraph: plane, rays, bisection, horizon, plant, cost."""
    plane, scales, pole = doc["plane"], doc["scales"], doc["slowest_pole"]
    return (f"Mechanism `{doc['mechanism']}`; plane {plane[0]}, {plane[1]} (deviations from "
            f"the equilibrium; s = 1 is the validate region's edge: {scales[0]:.4g}, "
            f"{scales[1]:.4g}); {len(doc['rays'])} rays; bisection to {doc['tolerance']:g} in "
            f"s; horizon {doc['horizon']:.3g} s = 10 / {abs(pole[0]):.3g} 1/s (slowest "
            f"closed-loop pole {pole[0]:.3g}{pole[1]:+.3g}j); plant "
            f"`{doc['settings']['design']['plant']}`; {doc['timing']['evaluations']} runs in "
            f"{doc['timing']['seconds']['total']:.0f} s."
            + (" **Interrupted: the boundaries are the brackets found so far.**"
               if doc["interrupted"] else ""))


def roa_table(doc: dict) -> list[str]:
    """Each model's region as Markdown rows (also the console's)."""
    lines = ["| model | area | rays capped | rays not monotone | symmetric difference vs "
             "MuJoCo | rays disagreeing with MuJoCo |", "|---|---|---|---|---|---|"]
    for model in doc.get("model_order", doc["models"]):
        d = doc["models"][model]
        dis = doc["disagreement"].get(pair_key(REFERENCE_MODEL, model))
        share = ("" if dis is None or dis["symmetric_difference_share"] is None
                 else f"{100 * dis['symmetric_difference_share']:.3g} %")
        rays = "" if dis is None else (", ".join(map(str, dis["rays_disagreeing"])) or "none")
        lines.append(f"| {model} | {d['area']:.4g} | {sum(d['capped'])} | "
                     f"{', '.join(map(str, d['not_monotone_rays'])) or 'none'} | {share} | "
                     f"{rays} |")
    return lines


def _figure(result: RoaResult, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cfg = result.config
    a, b = cfg.axes
    vc = cfg.validate
    m = vc.mechanism
    fig, ax = plt.subplots(figsize=(7, 6))
    axes = vc.region
    region = sweep.Region(tuple(x.half_width for x in axes),
                          below=tuple(x.low for x in axes))
    cases = sweep.sample(region, m.defaults.cases, vc.sampler, vc.seed)
    ax.scatter(cases[:, a], cases[:, b], s=8, c="0.6", label=f"validate cases ({len(cases)})",
               zorder=1)
    cap = np.column_stack([result.cap * result.scales[0] * np.cos(result.angles),
                           result.cap * result.scales[1] * np.sin(result.angles)])
    ax.plot(*np.vstack([cap, cap[:1]]).T, ls=":", c="0.4", lw=1,
            label="search limit (a start that already fails / --s-max)")
    if result.singular is not None and np.isfinite(result.singular[2]).any():
        X, Y, C = result.singular
        bound = m.model.singular_bound
        if np.nanmin(C) < bound < np.nanmax(C):
            ax.contour(X, Y, C, levels=[bound], colors="tab:purple", linewidths=1.5)
            ax.plot([], [], c="tab:purple", label=f"condition (3) = {bound:g}: near the "
                                                  "singular set (shaded inside)")
            ax.contourf(X, Y, C, levels=[0, bound], colors=["tab:purple"], alpha=0.12)
    for model in result.radius:
        pts = result.boundary_points(model)
        pts = np.vstack([pts, pts[:1]])
        # MuJoCo wide and underneath, the reduced models dashed on top: where they agree
        # the dashes run inside MuJoCo's line.
        rgb = tuple(c / 255 for c in model_color(model))
        ax.plot(pts[:, 0], pts[:, 1], marker=".", ms=4, c=rgb,
                lw=4 if model == "mujoco" else 1.5, alpha=0.45 if model == "mujoco" else 1.0,
                label=f"{model} (area {result.area(model):.3g})",
                zorder=2 if model == "mujoco" else 3, ls="-" if model == "mujoco" else "--")
    ax.set_xlabel(f"{axes[a].title} [{m.variable(axes[a].name).unit}]")
    ax.set_ylabel(f"{axes[b].title} [{m.variable(axes[b].name).unit}]")
    ax.set_title(f"{m.name}: region of attraction along {len(result.angles)} rays "
                 f"(horizon {result.horizon:.3g} s)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_roa(result: RoaResult, out: Path) -> dict:
    """roa.json, roa.png and roa.md of a study into `out`; returns the document."""
    doc = roa_doc(result)
    out.mkdir(parents=True, exist_ok=True)
    (out / "roa.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    _figure(result, out / "roa.png")
    md = ["# Region of attraction", "", roa_header(doc), ""] + roa_table(doc) + [
          "", "![roa](roa.png)", ""]
    (out / "roa.md").write_text("\n".join(md))
    return doc
