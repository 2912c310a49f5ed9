r"""`harness power --method sensitivity`: the verdict's power from the linear model.

A reduced model with the relative error :math:`\epsilon` in one parameter differs from
MuJoCo by

.. math:: d(\epsilon) = d_0 + \epsilon\,S + O(\epsilon^2), \qquad S = \partial z/\partial\epsilon,

:math:`d_0` the true model's discrepancy and :math:`S` the run's forward sensitivity
(:func:`harness.runs.sensitivities`: one complex-step run of the same program per
parameter, the controller's gain held as in every validate). The verdict flags a case
when, in some compared variable, :math:`\max_t |d(\epsilon)|` exceeds the case's
allowance :math:`a` (Fs times MuJoCo's error estimate, plus twice the reduced model's,
plus the floor; the validate rule). :math:`\max_t |d_0 + \epsilon S|` is convex in
:math:`\epsilon`, so a case consistent at 0 stays consistent up to

.. math:: \epsilon_c = \min_{v,\,t} \frac{a_v - \operatorname{sign}(S)\,d_0}{|S|}

and is flagged beyond it. The share flagged at :math:`\epsilon` is the fraction of cases
with :math:`\epsilon_c < \epsilon`; the smallest :math:`\epsilon` flagged in ``share`` of
them is an order statistic of the :math:`\epsilon_c`, no bisection. A case the true model
already fails (a failure on one side) is flagged at every :math:`\epsilon`; one that
fails alike by the first sample (``same_failure``) never is.

The prediction is then confirmed by the validate rule itself: one evaluation of the
perturbed model (both of its steps, over every case) at the predicted threshold, which
must flag at least ``share`` of the cases, and one at half of it, which must not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..comparison import Verdict, running_samples, safety_factor
from ..pipeline.config import SweepConfig
from ..pipeline.outcomes import outcomes_of
from ..pipeline.steps import reduced_runs
from ..pipeline.verdicts import compare_models
from ..runs import parameter_directions, sensitivities, start_of

__all__ = ["Margins", "nominal_margins", "sensitivity_chunk", "case_thresholds",
           "predicted_share", "predicted_threshold", "ABOVE"]

#: The predicted threshold is evaluated this much above the order statistic, so that
#: the case at the boundary is flagged (the linear model is far finer than this).
ABOVE = 1.01


@dataclass
class Margins:
    """The true model against MuJoCo, per case: what the linear prediction starts from."""

    d0: dict           # variable -> cases x samples: redundant (finest) - MuJoCo (finest)
    allowance: dict    # variable -> cases
    running: np.ndarray  # cases x samples: both sides still running
    flagged: np.ndarray  # cases: the true model is flagged (a failure, or differs)
    never: np.ndarray    # cases: both fail alike by the first sample (never flagged)
    reduced_error: np.ndarray  # the true model's own error estimate (cases x samples x states)
    #: cases: the true model's steps were refined to (h, h/2) (pipeline.steps.reduced_runs); a
    #: confirmation compares the perturbed model at the finer step of the same pair.
    refined: np.ndarray | None = None


def nominal_margins(config: SweepConfig, prepared, x: np.ndarray, mj: dict) -> Margins:
    """The true redundant model (both steps, chosen per case as validate chooses them)
    against the MuJoCo reference `mj`."""
    m = config.mechanism
    rr = reduced_runs(config, "redundant", config.params, x, config.law, mj["err"],
                      mj["running"])
    runs_ = rr.levels
    ob = outcomes_of(config, runs_[-1], prepared.design)
    running = mj["running"] & running_samples(runs_)
    own = rr.error
    # the verdict's MuJoCo estimate (kink_error's where a clamp switched), as validate's
    pr = compare_models(config, mj["tr"], runs_[-1], mj["outcome"], ob,
                        mj.get("verdict_err", mj["err"]), own,
                        safety_factor(config.levels), running, None)
    verdict = pr.verdict.astype(str)
    d0 = {v: runs_[-1].z[:, :, m.column[v]] - mj["tr"].z[:, :, m.column[v]]
          for v in m.defaults.compared}
    return Margins(d0=d0, allowance={v: pr.variables[v].allowance for v in m.defaults.compared},
                   running=running, flagged=~pr.agrees(),
                   never=verdict == Verdict.SAME_FAILURE.value, reduced_error=own,
                   refined=rr.refined)


def sensitivity_chunk(config: SweepConfig, x: np.ndarray, names: tuple[str, ...],
                      progress=None, attempt: int = 0) -> dict:
    """Per parameter (or ``a+b`` group) of `names`: d(compared variables)/d(eps) of the
    redundant model over the cases `x` (variable -> cases x samples)."""
    m = config.mechanism
    z0 = start_of(m, config.params, x).z0
    dirs = parameter_directions(m, config.params, names)
    out = {}
    for k, name in enumerate(names):
        # At the coarser of the model's two steps: the prediction needs S to a fraction
        # of a per cent (the confirmations decide), RK4 gives it to ~1e-9 there.
        S = sensitivities(m, "redundant", config.params, z0, {name: dirs[name]},
                               duration=config.duration, sample_period=config.sample_period,
                               step=config.reduced_step,
                               scheme=config.reduced_scheme("redundant"), law=config.law)[name]
        out[name] = {v: S[:, :, m.column[v]] for v in m.defaults.compared}
        if progress is not None:
            progress((k + 1) / len(names))
    return out


def case_thresholds(margins: Margins, S: dict, sign: str) -> np.ndarray:
    """Per case, the relative error (of `sign`) beyond which the linear model flags it:
    0 where the true model is flagged already, inf where it never is."""
    n = len(margins.flagged)
    eps = np.full(n, np.inf)
    s = 1.0 if sign == "+" else -1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        for v, d0 in margins.d0.items():
            slope = s * S[v]
            a = margins.allowance[v][:, None]
            bound = (a - np.sign(slope) * d0) / np.abs(slope)
            bound = np.where(margins.running & (slope != 0) & np.isfinite(bound), bound, np.inf)
            eps = np.minimum(eps, np.maximum(bound.min(axis=1), 0.0))
    eps[margins.flagged] = 0.0
    eps[margins.never] = np.inf
    return eps


def predicted_share(eps_c: np.ndarray, eps: float) -> float:
    """The share of cases the linear model flags at relative error `eps`."""
    return float(np.mean(eps_c < eps))


def predicted_threshold(eps_c: np.ndarray, share: float, largest: float) -> float | None:
    """The smallest relative error the linear model flags in `share` of the cases (just
    above the order statistic), or None beyond `largest`."""
    k = max(1, math.ceil(share * len(eps_c) - 1e-9))
    value = float(np.sort(eps_c)[k - 1]) * ABOVE
    if not np.isfinite(value) or value > largest:
        return None
    return max(value, 1e-300)
