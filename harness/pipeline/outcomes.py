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

__all__ = ["CaseOutcomes", "Performance", "case_outcomes", "clamp_activity", "clamp_switched",
           "first_order_from", "kink_error", "outcomes_of", "performance", "range_reached",
           "range_switched", "ranged_rates"]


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
    #: s: the first sample at which an actuator state with a range (an activation's
    #: actrange) sat at a bound, NaN when none did; and that state's actuator ('').
    act_range_at: np.ndarray | None = None
    act_range_actuator: np.ndarray | None = None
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
    #: A model with force clamps (``ModelSpec.clamps``): per case the time a clamp was
    #: active (s, the samples' left sums up to the failure or the horizon), how often a
    #: clamp switched on or off between samples, and which clamps were active ('|'-joined).
    clamped_time: np.ndarray | None = None
    clamp_crossings: np.ndarray | None = None
    clamped_by: np.ndarray | None = None

    def failure_labels(self) -> np.ndarray:
        """The failure per case ('' when none), as the verdict rules take it."""
        return np.where(np.isin(self.outcome.astype(str), HEALTHY), "",
                        self.outcome).astype(object)


def _held_at_bound(tr: Trajectories, col: int, lo: float, hi: float, rate=None) -> np.ndarray:
    """Cases x samples: ranged state `col` sits at a bound of [lo, hi] and is held there.
    With `rate` (``(a, u) -> rate`` on cases x samples, `u` cases x samples x inputs):
    exactly at the bound (the exact model sets it there at its located switch, MuJoCo
    clamps it there) with its rate under the input held from that sample on pointing
    strictly out (so an approach that only tends to the bound, rate 0 there, does not
    count); without, at the bound to 1e-12 relative."""
    a = np.real(np.asarray(tr.z[:, :, col]))
    if rate is None:
        tol = 1e-12 * max(1.0, abs(lo), abs(hi))
        return (a <= lo + tol) | (a >= hi - tol)
    with np.errstate(invalid="ignore"):
        r = np.broadcast_to(np.real(rate(a, np.real(np.asarray(tr.u)))), a.shape)
        return ((a == lo) & (r < 0)) | ((a == hi) & (r > 0))


def range_reached(tr: Trajectories, ranged, rates=None) -> tuple[np.ndarray, np.ndarray]:
    """Per case, the first sample time at which a state of `ranged` ((column, lo, hi,
    label) each) sat at a bound of its range and was held there (:func:`_held_at_bound`,
    `rates` per entry of `ranged`, or None), NaN when none; and the label ('' when
    none)."""
    n = tr.z.shape[0]
    at, who = np.full(n, np.nan), np.full(n, "", dtype=object)
    for j, (col, lo, hi, label) in enumerate(ranged):
        hit = _held_at_bound(tr, col, lo, hi, None if rates is None else rates[j])
        first = np.argmax(hit, axis=1)
        t = np.where(hit.any(axis=1), tr.t[first], np.nan)
        earlier = np.isfinite(t) & ~(at <= t)
        at, who = np.where(earlier, t, at), np.where(earlier, label, who)
    return at, who


def ranged_rates(config) -> list | None:
    """Per ranged actuator state of the mechanism (:func:`ranged_states`' order), its
    rate ``(a, u) -> rate`` at the configuration's parameters (a ranged rate depends on
    its state, the inputs and parameters only: ConstrainedSystem), or None when the
    mechanism has no ranges."""
    import sympy as sp
    m = config.mechanism
    s = m.system()
    if not s.actuator_ranges:
        return None
    values = dict(zip(s.parameters, np.asarray(m.model.parameter_vector(config.params),
                                               dtype=float)))
    out = []
    for x, rate, r in zip(s.actuator_states, s.actuator_rates, s.actuator_ranges):
        if r is None:
            continue
        f = sp.lambdify((x, *s.inputs), sp.sympify(rate).subs(values), "numpy")
        out.append(lambda a, u, f=f: f(a, *np.moveaxis(u, -1, 0)))
    return out


def case_outcomes(tr: Trajectories, *, band: dict | None, columns: dict, point: np.ndarray | None,
                  limits: tuple[np.ndarray, np.ndarray] | None, ranged=(),
                  rates=None, friction: bool = False) -> CaseOutcomes:
    """Per case: converged/unsettled/diverged of a closed loop (`band`: state -> settle
    band, `columns` their columns, `point` the equilibrium's values there), completed
    otherwise, or the run's failure; whether an input hit its `limits` (lo, hi); and
    when a ranged actuator state first reached its range (`ranged`: :func:`range_reached`)."""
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
                        t_min_conditioning=t_smallest, failure_detail=detail, **ev,
                        **dict(zip(("act_range_at", "act_range_actuator"),
                                   range_reached(tr, ranged, rates) if ranged
                                   else (None, None))))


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
    ranged = ranged_states(m)
    out = case_outcomes(tr, band=band, columns=m.column, point=point, limits=limits,
                        ranged=ranged, rates=ranged_rates(config) if ranged else None,
                        friction=getattr(m.model, "friction", None) is not None)
    if m.model.clamps is not None:
        out.clamped_time, out.clamp_crossings, out.clamped_by = clamp_activity(
            tr, m.model.clamps(config.params, tr.z.reshape(-1, tr.z.shape[-1])).reshape(
                tr.z.shape[0], tr.z.shape[1], -1), m.model.clamp_names)
    return out


def range_switched(config, runs) -> np.ndarray | None:
    """Per case, the index of MuJoCo's first sample at which one of the mechanism's
    ranged actuator states (:func:`ranged_states`) sat at a bound in any of a model's
    `runs` (its timestep levels, on one sample grid; at the bound to 1e-12), up to
    a run's failure; the number of samples where none did. None for a mechanism without
    ranges. From there on MuJoCo's steps have clamped act inside a step (its order is 1
    there): see :func:`first_order_from`."""
    ranged = ranged_states(config.mechanism)
    if not ranged:
        return None
    cases, n = runs[-1].z.shape[:2]
    first = np.full(cases, n, dtype=int)
    for tr in runs:
        t = np.asarray(tr.t, dtype=float)
        failed = np.where(np.isnan(tr.failed_at), np.inf, tr.failed_at)
        alive = t[None, :] <= failed[:, None]
        for col, lo, hi, _ in ranged:
            # At the bound to 1e-12 (no rate: conservative, an approach to the bound
            # counts too, as first order from there is the looser estimate).
            hit = _held_at_bound(tr, col, lo, hi) & alive
            first = np.minimum(first, np.where(hit.any(axis=1), np.argmax(hit, axis=1), n))
    return first


def first_order_from(error: np.ndarray, levels, switched_from: np.ndarray | None, *,
                     level: str = "fine") -> np.ndarray:
    """A model's Richardson estimate `error` (at its nominal order, from its `levels`,
    each with ``z``, steps halving) replaced per case from the sample `switched_from` on
    (:func:`range_switched`) by the first-order one (Richardson with p = 1: for the
    finest level (`level` 'fine') the two finest levels' difference x_h/2 - x_h, for the
    coarse one (the file's own step, `levels` [h, h/2]) twice it), signed as `error`.
    Before a case's first switch the nominal estimate stands. (The limits branch's
    ``first_event_after`` mask and the clamp branch's ``kink_error`` do the same from
    their own first switch.)"""
    if switched_from is None or np.all(switched_from >= error.shape[1]):
        return error
    from ..comparison import richardson_error
    if level == "fine":
        first_order = richardson_error(levels[-2].z, levels[-1].z, 1.0)
    elif level == "coarse":
        first_order = richardson_error(levels[0].z, levels[1].z, 1.0, level="coarse")
    else:
        raise ValueError(f"level={level!r}: valid levels fine, coarse")
    after = np.arange(error.shape[1])[None, :] >= np.asarray(switched_from)[:, None]
    return np.where(after[:, :, None], first_order, error)


def ranged_states(m) -> list[tuple[int, float, float, str]]:
    """(column, lo, hi, actuator) of each actuator state of mechanism `m` with a range."""
    ranges = m.system().actuator_ranges
    if not ranges:
        return []
    return [(m.column[v.name], r[0], r[1], v.actuator or v.name)
            for v, r in zip(m.actuator_states, ranges) if r is not None]


def clamp_switched(config, runs) -> np.ndarray | None:
    """Per case, the first sample after a force clamp of the mechanism
    (``ModelSpec.clamps``) switched on or off in any of a model's `runs` (its timestep
    levels, on one sample grid): the index k of the first sample interval (k-1, k] over
    which one did, up to a run's failure; the number of samples where none did. None for
    a mechanism without clamps. From there on MuJoCo's steps have straddled a kink: see
    :func:`kink_error`."""
    m = config.mechanism
    if m.model.clamps is None:
        return None
    cases, n = runs[-1].z.shape[:2]
    first = np.full(cases, n, dtype=int)
    for tr in runs:
        z = np.real(tr.z)
        active = m.model.clamps(config.params, z.reshape(-1, z.shape[-1])).reshape(
            z.shape[0], z.shape[1], -1)
        t = np.asarray(tr.t, dtype=float)
        failed = np.where(np.isnan(tr.failed_at), np.inf, tr.failed_at)
        alive = t[None, :] <= failed[:, None]
        switch = ((active[:, 1:] != active[:, :-1]).any(axis=2)
                  & alive[:, 1:] & alive[:, :-1])                      # cases x (n - 1)
        first = np.minimum(first, np.where(switch.any(axis=1),
                                           np.argmax(switch, axis=1) + 1, n))
    return first


def kink_error(error: np.ndarray, levels, switched_from: np.ndarray | None, *,
               level: str = "fine") -> np.ndarray:
    """MuJoCo's error estimate for the verdict, `error` (Richardson at its nominal order p
    from its `levels`, each with ``z``, steps halving) replaced from the sample
    `switched_from` on (per case, :func:`clamp_switched`) by the first-order one: MuJoCo
    clamps inside its step, so a step straddling a kink has a local error of order h^2
    whose coefficient depends on where in the step the kink falls, and a halving does not
    scale it by 2^-p. For the finest level (`level` 'fine') that is the levels' whole
    difference |x_h - x_h/2| (Richardson with p = 1: 2^p - 1 times the nominal estimate),
    with three levels or more the larger of the two finest consecutive differences at
    each sample (one difference can pass through zero where the error does not); for the
    coarse level (the file's own step, from `levels` [h, h/2]) 2 |x_h - x_h/2|. Before a
    case's first switch the nominal estimate stands. Magnitudes from the switch on (the
    verdict takes magnitudes); the raw `error` is what the other uses (a step check, an
    envelope) keep."""
    if switched_from is None or np.all(switched_from >= error.shape[1]):
        return error
    z = [np.asarray(r.z) for r in levels]
    if level == "fine":
        first_order = np.abs(z[-1] - z[-2])
        if len(z) >= 3:
            first_order = np.maximum(first_order, np.abs(z[-2] - z[-3]))
    elif level == "coarse":
        first_order = 2.0 * np.abs(z[1] - z[0])
    else:
        raise ValueError(f"level={level!r}: valid levels fine, coarse")
    after = np.arange(error.shape[1])[None, :] >= np.asarray(switched_from)[:, None]
    return np.where(after[:, :, None], first_order, error)


def clamp_activity(tr: Trajectories, active: np.ndarray, names) -> tuple:
    """Per case, from `active` (cases x samples x clamps, at the samples of `tr`): the
    time any clamp was active (each sample's state held to the next sample: the
    resolution is the sample period), the number of switches of every clamp between
    consecutive samples, and the active clamps' names; only samples up to a failure
    count (a failed run is frozen after it)."""
    t = np.asarray(tr.t, dtype=float)
    dt = np.diff(t)
    failed = np.where(np.isnan(tr.failed_at), np.inf, tr.failed_at)
    alive = t[None, :] <= failed[:, None]                    # cases x samples
    active = active & alive[:, :, None]
    anyon = active.any(axis=2)
    time = (anyon[:, :-1] * dt[None, :]).sum(axis=1) if len(t) > 1 else np.zeros(len(anyon))
    both = alive[:, 1:] & alive[:, :-1]
    switches = ((active[:, 1:] != active[:, :-1]) & both[:, :, None]).sum(axis=(1, 2))
    by = np.array(["|".join(n for n, on in zip(names, row) if on) for row in active.any(axis=1)],
                  dtype=object)
    return time, switches.astype(int), by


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
