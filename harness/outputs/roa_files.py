"""The files of a `harness roa` study: roa.json (its keys are a contract), roa.md,
roa.png. The header and the table are rendered from the JSON document, so a later run's
report shows a stored study the same way."""

from __future__ import annotations

import json
import textwrap
from collections import Counter
from pathlib import Path

import numpy as np

from .. import sweep
from ..comparison import REFERENCE_MODEL, pair_key
from ..studies.roa import S_MAX, RoaResult
from .encoding import model_color

__all__ = ["roa_doc", "roa_header", "roa_table", "roa_bound_note", "roa_title", "write_roa"]


def roa_doc(result: RoaResult) -> dict:
    """roa.json's document of a study."""
    doc = result.as_json()
    doc["settings"] = result.config.validate.design_settings()
    doc["timing"] = {"seconds": result.timings, "evaluations": result.evaluations,
                     "levels": result.levels}
    return doc


def _lower_bound(d: dict) -> bool:
    """Whether a model's area is a lower bound (a document of an earlier release, which
    does not say, is taken at its word)."""
    return bool(d.get("area_is_lower_bound", False))


def roa_bound_note(doc: dict) -> str | None:
    """The sentence saying which areas are lower bounds, and on how many rays, or None
    when every ray of every model met its boundary or a physical limit."""
    parts = []
    for model in doc.get("model_order", doc["models"]):
        d = doc["models"][model]
        if _lower_bound(d):
            capped = len(d.get("capped_rays", []))
            parts.append(f"{model} at least {d['area']:.4g} ({capped} of "
                         f"{len(doc['rays'])} rays capped)")
    if not parts:
        return None
    further = (f"; --s-max up to {S_MAX:g} searches further" if doc["s_max"] < S_MAX
               else "")
    return (f"Some regions still converge at the widest search, s = {doc['s_max']:g}, on "
            "some rays: their areas are lower bounds, " + "; ".join(parts) + further + ".")


def roa_header(doc: dict) -> str:
    """The study in one paragraph: plane, rays, search and bisection, horizon, plant, cost;
    which areas are lower bounds."""
    plane, scales, pole = doc["plane"], doc["scales"], doc["slowest_pole"]
    search = (f"search from s = {doc['first_reach']:g}, widened up to s = {doc['s_max']:g} "
              "while a model converges; " if "s_max" in doc else "")
    note = roa_bound_note(doc)
    return (f"Mechanism `{doc['mechanism']}`; plane {plane[0]}, {plane[1]} (deviations from "
            f"the equilibrium; s = 1 is the validate region's edge: {scales[0]:.4g}, "
            f"{scales[1]:.4g}); {len(doc['rays'])} rays; {search}bisection to "
            f"{doc['tolerance']:g} in s; horizon {doc['horizon']:.3g} s = 10 / "
            f"{abs(pole[0]):.3g} 1/s (slowest closed-loop pole {pole[0]:.3g}{pole[1]:+.3g}j); "
            f"plant `{doc['settings']['design']['plant']}`; {doc['timing']['evaluations']} "
            f"runs in {doc['timing']['seconds']['total']:.0f} s."
            + (f" **{note}**" if note else "")
            + (" **Interrupted: the boundaries are the brackets found so far.**"
               if doc["interrupted"] else ""))


def _limits(d: dict) -> str:
    """The rays a model converges up to a physical limit on: their count, by reason."""
    reasons = Counter(d["limited_rays"].values())
    if not reasons:
        return "0"
    return f"{sum(reasons.values())} (" + ", ".join(
        f"{why} {n}" for why, n in sorted(reasons.items())) + ")"


def roa_table(doc: dict) -> list[str]:
    """Each model's region as Markdown rows (also the console's)."""
    lines = ["| model | area | rays capped (converging at --s-max) | rays converging up to a "
             "physical limit | rays not monotone | symmetric difference vs MuJoCo | rays "
             "disagreeing with MuJoCo |", "|---|---|---|---|---|---|---|"]
    for model in doc.get("model_order", doc["models"]):
        d = doc["models"][model]
        dis = doc["disagreement"].get(pair_key(REFERENCE_MODEL, model))
        share = ("" if dis is None or dis["symmetric_difference_share"] is None
                 else f"{100 * dis['symmetric_difference_share']:.3g} %")
        rays = "" if dis is None else (", ".join(map(str, dis["rays_disagreeing"])) or "none")
        area = (f"at least {d['area']:.4g}" if _lower_bound(d) else f"{d['area']:.4g}")
        if "capped_rays" in d:
            capped, limited = str(len(d["capped_rays"])), _limits(d)
        else:           # an earlier release's document: capped counted either kind
            capped, limited = f"{sum(d['capped'])} (either kind)", "not recorded"
        lines.append(f"| {model} | {area} | {capped} | {limited} | "
                     f"{', '.join(map(str, d['not_monotone_rays'])) or 'none'} | {share} | "
                     f"{rays} |")
    return lines


def roa_title(result: RoaResult, width: int) -> str:
    """roa.png's title, wrapped to `width` characters: what was searched, and how many
    rays are capped (any model's) where a region reaches beyond the search."""
    s_max = result.config.s_max
    capped = len({k for model in result.radius for k in result.capped_rays(model)})
    text = (f"{result.config.validate.mechanism.name}: region of attraction along "
            f"{len(result.angles)} rays (horizon {result.horizon:.3g} s, searched up to "
            f"s = {s_max:g})")
    if capped:
        rays = "1 ray still converges" if capped == 1 else f"{capped} rays still converge"
        text += f"; capped: {rays} at s = {s_max:g}, the areas are lower bounds"
    return textwrap.fill(text, width=width)


def _figure(result: RoaResult):
    """roa.png's figure (not saved): the validate cases, the search limit, the singular
    curve, each model's boundary, the capped rays."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cfg = result.config
    a, b = cfg.axes
    vc = cfg.validate
    m = vc.mechanism
    fig, ax = plt.subplots(figsize=(9, 6), layout="constrained")
    axes = vc.region
    region = sweep.Region(tuple(x.half_width for x in axes),
                          below=tuple(x.low for x in axes))
    cases = sweep.sample(region, m.defaults.cases, vc.sampler, vc.seed)
    ax.scatter(cases[:, a], cases[:, b], s=8, c="0.6", label=f"validate cases ({len(cases)})",
               zorder=1)
    cap = np.column_stack([result.cap * result.scales[0] * np.cos(result.angles),
                           result.cap * result.scales[1] * np.sin(result.angles)])
    ax.plot(*np.vstack([cap, cap[:1]]).T, ls=":", c="0.4", lw=1,
            label="where the search ended (a start that already fails,\n--s-max, or "
                  "every model failing before)")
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
    capped = sorted({k for model in result.radius for k in result.capped_rays(model)})
    if capped:
        pts = np.column_stack([result.cap * result.scales[0] * np.cos(result.angles),
                               result.cap * result.scales[1] * np.sin(result.angles)])[capped]
        ax.scatter(pts[:, 0], pts[:, 1], marker="^", s=36, facecolors="none",
                   edgecolors="k", zorder=4,
                   label=f"capped: still converging at s = {cfg.s_max:g} ({len(capped)} rays)")
    ax.set_xlabel(f"{axes[a].title} [{m.variable(axes[a].name).unit}]")
    ax.set_ylabel(f"{axes[b].title} [{m.variable(axes[b].name).unit}]")
    # The title over the whole figure (the legend sits right of the axes), wrapped to its
    # width: at most 0.62 em a character at 10 pt (DejaVu Sans averages 0.55).
    fig.suptitle(roa_title(result, int(fig.get_figwidth() * 72 / (0.62 * 10))),
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _save_figure(result: RoaResult, path: Path) -> None:
    import matplotlib.pyplot as plt
    fig = _figure(result)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_roa(result: RoaResult, out: Path) -> dict:
    """roa.json, roa.png and roa.md of a study into `out`; returns the document."""
    doc = roa_doc(result)
    out.mkdir(parents=True, exist_ok=True)
    (out / "roa.json").write_text(json.dumps(doc, indent=2, sort_keys=True))
    _save_figure(result, out / "roa.png")
    md = ["# Region of attraction", "", roa_header(doc), ""] + roa_table(doc) + [
          "", "![roa](roa.png)", ""]
    (out / "roa.md").write_text("\n".join(md))
    return doc
