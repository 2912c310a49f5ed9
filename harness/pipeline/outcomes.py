"""How each case of a run ends, and how well a closed loop performs: typed per-case records.

Outcomes per case and model (:class:`~harness.outcome.Outcome`):

* ``converged``: a closed loop within its settle band (``ControlSpec.settle``) of the
  equilibrium at the horizon; ``unsettled``: healthy and closer than at the start, not
  yet within; ``diverged``: no closer to the equilibrium than at the start (a failure);
* ``completed``: an open-loop run (or one under a law of the mechanism's own, with no
  equilibrium to settle at) that ran to the horizon;
* failures: the mechanism's own (``left_beam``, ``fell``, ...), ``nan``,
  ``mujoco_warning``, ``near_singular`` (condition (3) below the mechanism's bound, on
  any model alike) and ``drifted`` (a reduced run off its own constraints beyond the
  tolerance of :func:`harness.runs.drift_tolerance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..comparison import FRICTION_EVENT_KINDS, CaseArrays
from ..outcome import HEALTHY, Outcome, detail_of, label_of
from ..trajectories import Trajectories

__all__ = ["CaseOutcomes", "Performance", "case_outcomes", "outcomes_of", "performance"]


@dataclass
class CaseOutcomes(CaseArrays):
    """How each case of one model's run ends (see :class:`Outcome`)."""

    outcome: np.ndarray          # object array of outcome labels
    final_distance: np.ndarray   # max_k |x_k - x_eq,k| / band_k at the horizon (NaN open loop)
    settling_time: np.ndarray    # s; NaN unless converged
    saturated: np.ndarray        # an input reached its limit
    max_residual: np.ndarray     # max_t |F(q)|
    failed_at: np.ndarray        # s; NaN when healthy
    min_conditioning: np.ndarray  # min_t sigma_min/sigma_max of dF/dq_d, condition (3)
    t_min_conditioning: np.ndarray
    #: What failed, beyond the outcome's label: the part of the failure's reason after
    #: ':' (the limit, contact or MuJoCo warning by name), '' when none.
    failure_detail: np.ndarray | None = None
    #: A mechanism with limits (None otherwise): per case the number of limit events
    #: (the exact model's impacts; MuJoCo's entries into a limit: the two that match one
    #: to one), the first one's time (s, NaN when none), the largest penetration past the
    #: exact bound over every event, a start beyond a limit's included (the limit's
    #: unit; round-off for the exact model) and the first one's jump of the limit's rate
    #: (d value/dt after less before).
    limit_events: np.ndarray | None = None
    first_event_time: np.ndarray | None = None
    max_penetration: np.ndarray | None = None
    velocity_jump: np.ndarray | None = None
    #: A mechanism with dry friction (None otherwise): per case the exact model's
    #: friction events (stick, slip, reversal: :mod:`reduced_model.dry_friction`; zero for
    #: MuJoCo, whose friction is regularized) and the first one's time (s, NaN when none).
    friction_events: np.ndarray | None = None
    first_friction_time: np.ndarray | None = None

    def failure_labels(self) -> np.ndarray:
        """The failure per case ('' when none), as the verdict rules take it."""
        return np.where(np.isin(self.outcome.astype(str), HEALTHY), "",
                        self.outcome).astype(object)


def case_outcomes(tr: Trajectories, *, band: dict | None, columns: dict, point: np.ndarray | None,
                  limits: tuple[np.ndarray, np.ndarray] | None,
                  friction: bool = False) -> CaseOutcomes:
    """Per case: converged/unsettled/diverged of a closed loop (`band`: state -> settle
    band, `columns` their columns, `point` the equilibrium's values there), completed
    otherwise, or the run's failure; and whether an input hit its `limits` (lo, hi)."""
    z = tr.z
    n = z.shape[0]
    if band:
        cols = [columns[k] for k in band]
        dev = np.abs(z[:, :, cols] - point[None, None, :]) / np.array(list(band.values()))
        dist = dev.max(axis=2)                     # cases x samples
        final = dist[:, -1]
        healthy = np.where(final <= 1.0, Outcome.CONVERGED.value,
                           np.where(final < dist[:, 0], Outcome.UNSETTLED.value,
                                    Outcome.DIVERGED.value))
    else:
        dist = None
        final = np.full(n, np.nan)
        healthy = np.full(n, Outcome.COMPLETED.value, dtype=object)
    outcome = np.where(tr.failure != "", tr.failure, healthy).astype(object)
    detail = np.array([detail_of(o) for o in outcome], dtype=object)
    outcome = np.array([label_of(o) for o in outcome], dtype=object)
    if dist is not None:
        inside = dist <= 1.0
        # Settling: the first sample after which the state stays within the band.
        tail_ok = np.flip(np.logical_and.accumulate(np.flip(inside, axis=1), axis=1), axis=1)
        first = np.argmax(tail_ok, axis=1)
        settled = tail_ok[np.arange(len(first)), first]
        settling = np.where(settled & (outcome == Outcome.CONVERGED.value), tr.t[first], np.nan)
    else:
        settling = np.full(n, np.nan)
    if limits is not None and tr.u.shape[-1]:
        lo, hi = (np.asarray(x, dtype=float) for x in limits)
        finite = np.isfinite(lo) & np.isfinite(hi)
        tol = 1e-12 * np.where(finite, np.maximum(np.abs(lo), np.abs(hi)), 0.0)
        saturated = np.any((tr.u >= hi - tol) | (tr.u <= lo + tol), axis=(1, 2))
    else:
        saturated = np.zeros(n, dtype=bool)
    cond = np.where(np.isfinite(tr.conditioning), tr.conditioning, np.inf)
    kmin = np.argmin(cond, axis=1)
    smallest = cond[np.arange(n), kmin]
    t_smallest = tr.t[kmin]
    if tr.checked_conditioning is not None:
        # A check between samples saw less (the one that failed a case frozen at its
        # last healthy state, say): report that, at the failure's time.
        finer = tr.checked_conditioning < smallest
        smallest = np.where(finer, tr.checked_conditioning, smallest)
        t_smallest = np.where(finer & np.isfinite(tr.failed_at), tr.failed_at, t_smallest)
    ev = _event_columns(tr.events, friction, n)
    return CaseOutcomes(outcome=outcome, final_distance=final, settling_time=settling,
                        saturated=saturated, max_residual=np.nanmax(np.abs(tr.residual), axis=1),
                        failed_at=tr.failed_at, min_conditioning=smallest,
                        t_min_conditioning=t_smallest, failure_detail=detail, **ev)


def _event_columns(events, friction: bool = False, n: int = 0) -> dict:
    """The per-case event fields of :class:`CaseOutcomes` from ``Trajectories.events``
    (`friction`: the mechanism has dry friction; `n` the cases)."""
    if events is None:
        if not friction:
            return {}
        return {"friction_events": np.zeros(n, dtype=int),
                "first_friction_time": np.full(n, np.nan)}
    n = len(events)
    count, first, pen, jump = np.zeros(n, dtype=int), np.full(n, np.nan), np.zeros(n), \
        np.full(n, np.nan)
    for b, case in enumerate(events):
        kept = [e for e in case if e[3] in ("impact", "entry")]
        count[b] = len(kept)
        if kept:
            first[b], jump[b] = kept[0][0], kept[0][4]
        # The largest penetration of any event, a start beyond a limit's included.
        pen[b] = max((e[5] for e in case), default=0.0)
    out = {"limit_events": count, "first_event_time": first, "max_penetration": pen,
           "velocity_jump": jump}
    if friction:
        fcount, ffirst = np.zeros(n, dtype=int), np.full(n, np.nan)
        for b, case in enumerate(events):
            kept = [e for e in case if e[3] in FRICTION_EVENT_KINDS]
            fcount[b] = len(kept)
            if kept:
                ffirst[b] = kept[0][0]
        out.update(friction_events=fcount, first_friction_time=ffirst)
    return out


def outcomes_of(config, tr: Trajectories, design) -> CaseOutcomes:
    """Per case, how a run of a sweep `config` (a :class:`~harness.pipeline.config.SweepConfig`)
    ends under `design` (None open loop): within the mechanism's settle band of the
    design's equilibrium, and whether an input met the law's limits."""
    m = config.mechanism
    spec = m.control
    band = dict(spec.settle) if spec is not None else None
    point = None if band is None else np.array([design.point.get(k, 0.0) for k in band])
    law = design.law if design is not None else config.law
    lo, hi = getattr(law, "lo", None), getattr(law, "hi", None)
    limits = None if lo is None or hi is None else (lo, hi)
    return case_outcomes(tr, band=band, columns=m.column, point=point, limits=limits,
                         friction=getattr(m.model, "friction", None) is not None)


@dataclass
class Performance(CaseArrays):
    """A closed loop's performance per case (see :func:`performance`)."""

    lq_cost: np.ndarray
    effort: np.ndarray           # (input unit)^2 s
    overshoot: np.ndarray        # in the unit of the first controlled state
    converged: np.ndarray
    settling_time: np.ndarray    # s


def performance(tr: Trajectories, outcome: CaseOutcomes, columns: np.ndarray,
                reference: np.ndarray, u0: np.ndarray, q_weights: np.ndarray,
                r_weights: np.ndarray) -> Performance:
    """Per case: LQ cost, control effort and overshoot of a run.

    LQ cost: the design's own x^T W_x x + (u - u0)^T W_u (u - u0) over the controlled
    states (`columns` of the reported state, `reference` their equilibrium values),
    integrated over the horizon by the trapezoidal rule on the samples (the input as
    held from each sample: a sampled estimate of the integral, the same for every
    feedback). Effort: the same for sum (u - u0)^2. Overshoot: how far the first
    controlled state passes beyond its reference on the side opposite its first
    deviation (0 when it never does)."""
    dx = tr.z[:, :, columns] - reference[None, None, :]
    du = tr.u - u0
    running = (np.einsum("bsk,k->bs", dx * dx, q_weights)
               + np.einsum("bsk,k->bs", du * du, r_weights))
    cost = np.trapezoid(running, tr.t, axis=1)
    effort = np.trapezoid(np.sum(du * du, axis=2), tr.t, axis=1)
    d0 = dx[:, :, 0]
    moved = np.abs(d0) > 0
    first = np.argmax(moved, axis=1)
    side = np.sign(d0[np.arange(len(d0)), first])
    overshoot = np.maximum(0.0, np.max(-side[:, None] * d0, axis=1))
    return Performance(lq_cost=cost, effort=effort, overshoot=overshoot,
                       converged=outcome.outcome == Outcome.CONVERGED.value,
                       settling_time=outcome.settling_time)
