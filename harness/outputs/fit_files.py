"""The run directory of `harness fit`: fit.json (the ``--json`` document), fit.md (the
report) and fit.png (the record against the model at the start and after the fit, and
the residuals in units of each column's sigma)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..studies.fit import FitResult  # noqa: E402

__all__ = ["write_fit", "fit_text"]


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.6g}"


def _g(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def fit_text(res: FitResult) -> str:
    """The estimates' table (what the terminal and fit.md show): the standard error, and
    its parts: for independent errors (white), and the systematic floor."""
    lines = [f"{'parameter':<14} {'start':>12} {'estimate':>14} {'std':>11} {'std/|value|':>11}"
             f" {'std white':>10} {'floor':>10}"]
    for e in res.parameters:
        rel = "-" if e.std is None or e.value == 0 else f"{e.std / abs(e.value):.3g}"
        lines.append(f"{e.name:<14} {e.start:>12.6g} {e.value:>14.8g} {_fmt(e.std):>11} {rel:>11}"
                     f" {_g(e.std_white):>10} {_g(e.systematic_floor):>10}")
    lines.append("")
    lines.append(f"{'start state':<14} {'record/nominal':>14} {'estimate':>14} {'std':>11}")
    for e in res.initial:
        std = "held" if e.held else _fmt(e.std)
        lines.append(f"{e.name:<14} {e.start:>14.6g} {e.value:>14.8g} {std:>11}  {e.unit}")
    lines.append("")
    lines.append(f"std: {res.std_method}")
    return "\n".join(lines)


def _uncertainty(res: FitResult) -> str:
    """How the standard errors were formed (fit.md's paragraph)."""
    out = [f"Standard errors (`{res.std_method}`): {res.std_method_description}."]
    if res.widened:
        out.append("Counted as fewer independent samples (their residuals' lag-one "
                   "autocorrelation is significant, above 4/sqrt(N)): "
                   + ", ".join(f"{c} {res.effective_samples[c]:.3g} of {res.samples}"
                               for c in res.widened) + ".")
    else:
        out.append("The residuals of every column are white (lag-one autocorrelation "
                   "within 4/sqrt(N) of zero): a 95 % interval is the estimate +- 1.96 std, "
                   "if the model is the right one.")
    sy = res.systematic
    if sy is None:
        if res.correlated_residuals:
            out.append("No companion record was given (`--richardson`): a bias the "
                       "residuals cannot show, such as a simulated record's own step error, "
                       "is not in these standard errors.")
    else:
        out.append(f"Systematic floor: Richardson's estimate of the record's own step error "
                   f"from `{sy['data']}` (its step {sy['step_ratio']:g} times the record's, "
                   f"order {sy['order']:g}; the record is the {sy['record_level']} level"
                   + ("; the companion's inputs differ, so its run was first brought to "
                      "the record's inputs by the fitted model" if sy['inputs_corrected']
                      else "") + "), pushed through (J^T J)^-1 J^T: the shift it causes in "
                   "each estimate (`systematic_shift`, estimate - truth; its magnitude the "
                   "floor), added in quadrature. Its part the fit cannot absorb, over the "
                   "residual (1 for a right estimate on a noise-free record): "
                   + ", ".join(f"{c} {_g(v)}" for c, v in sy["residual_ratio"].items()) + ".")
        if res.overstated_floor:
            out.append("**The estimate overstates the record's error in "
                       + ", ".join(res.overstated_floor) + "**: the companion is not in its "
                       "integrator's asymptotic range there; the floor is conservative (a "
                       "companion at a finer step is not).")
    return " ".join(out)


def _report(res: FitResult) -> str:
    names = [e.name for e in res.parameters]
    corr = ["| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for name, row in zip(names, res.correlation):
        corr.append(f"| {name} | " + " | ".join("-" if not np.isfinite(v) else f"{v:+.3f}"
                                                for v in row) + " |")
    sig = ", ".join(f"{c} {v:.3g} ({'given' if res.sigma_given[c] else 'estimated'}), residual "
                    f"RMS {res.rms[c]:.3g}" for c, v in res.sigma.items())
    ident = ("every chosen parameter is separable by this record" if not res.unidentifiable
             else "the record cannot separate " + "; ".join(" and ".join(g) for g in res.groups)
             + ": no standard error is given for " + ", ".join(res.unidentifiable))
    white = ("" if not res.correlated_residuals else
             "**The residuals of " + ", ".join(f"{c} (lag-one autocorrelation "
                                                f"{res.autocorrelation[c]:.2f})"
                                                for c in res.correlated_residuals)
             + " are not white**: there the record differs from the model by more than "
             "independent noise (a model's or an integrator's error); the standard errors "
             "count those columns as fewer independent samples (below).")
    return "\n".join([
        f"# fit: {res.mechanism}, {res.model} model", "",
        f"Data: `{res.source}` ({res.samples} samples; columns {', '.join(res.sigma)}), the "
        "inputs replayed as recorded (held over each sample period).", "",
        f"Levenberg-Marquardt on the forward sensitivities (complex step): {res.iterations} "
        f"iterations, {'converged' if res.converged else 'NOT converged'}, {res.runs} runs of "
        f"the model at step {res.step:g} s ({res.scheme}), {res.wall:.1f} s.", "",
        "```", fit_text(res), "```", "",
        "Standard errors from the Fisher information at the optimum (Gauss-Newton, "
        "Cramér-Rao; `std white`): a 95 % interval would be the estimate +- 1.96 std white, "
        "if the record's errors were independent with the sigmas below and the model the "
        "right one.", "",
        f"Sigmas: {sig}.", "", white, "", _uncertainty(res), "",
        "## Correlations of the estimates", "", *corr, "",
        "## Identifiability", "",
        f"{ident}. Singular values of the unit-scaled weighted Jacobian (parameters and the "
        "start's fitted states): " + ", ".join(f"{s:.3g}" for s in res.singular_values) + ".",
        "", "![the record and the model](fit.png)", ""])


def _figure(res: FitResult, path: Path) -> None:
    cols = list(res.measured)
    fig, axes = plt.subplots(2, len(cols), figsize=(4.2 * len(cols), 6), squeeze=False,
                             sharex=True)
    for j, c in enumerate(cols):
        ax = axes[0, j]
        ax.plot(res.t, res.measured[c], ".", ms=2, color="0.5", label="record")
        if c in res.started:
            ax.plot(res.t, res.started[c], "--", color="tab:orange", lw=1, label="start")
        ax.plot(res.t, res.fitted[c], color="tab:blue", lw=1.2, label="fitted")
        ax.set_title(c)
        axes[1, j].plot(res.t, (res.measured[c] - res.fitted[c]) / res.sigma[c], lw=0.6,
                        color="tab:blue")
        axes[1, j].set_ylabel(f"residual / sigma ({res.sigma[c]:.2g})")
        axes[1, j].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_fit(res: FitResult, out: Path, document: dict) -> None:
    """fit.json, fit.md and fit.png into `out` (an existing directory)."""
    (out / "fit.json").write_text(json.dumps(document, indent=1) + "\n")
    (out / "fit.md").write_text(_report(res))
    _figure(res, out / "fit.png")
