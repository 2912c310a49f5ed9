r"""How two models are compared, case by case: the verdict rules every mechanism's
`validate` shares, and the typed per-case records they produce.

A pair (a, b) is compared over the samples where both are still running (a failed
run is frozen at its failure). Per compared variable v it is ``consistent`` when
the largest discrepancy over those samples is within

.. math:: F_s \max_t|\varepsilon_a| + 2\max_t|\varepsilon_b| + \tau_v ,

:math:`\varepsilon` each side's Richardson error estimate, :math:`F_s` Roache's
safety factor (:func:`safety_factor`) and :math:`\tau_v` the mechanism's floor;
``differs`` otherwise. Failures (:func:`failure_verdicts`) then override that, and
a case whose timestep levels disagree on failing is never consistent.

Every record here is a :class:`CaseArrays`: per-case arrays (first axis: cases)
that a sweep concatenates over its chunks and scatters into case order.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, fields
from typing import Mapping

import numpy as np

__all__ = ["Verdict", "AGREE", "CaseArrays", "VariableMetrics", "PairMetrics", "compare_pair",
           "safety_factor", "allowance", "richardson_error", "self_error", "running_samples",
           "levels_disagree", "failure_verdicts", "chunks", "concatenate", "scatter",
           "observed_orders", "pair_key", "pair_models", "REFERENCE_MODEL", "worst_by_unit",
           "EVENT_WINDOW_STEPS", "EVENT_TIME_STEPS", "EVENT_JUMP_REL", "event_window",
           "first_event_after",
           "events_agree", "windowed_samples", "limit_event_warning",
           "FRICTION_EVENT_KINDS"]


class Verdict(str, enum.Enum):
    """A pair's verdict on one case. When exactly one side fails, the verdict is that
    failure's label instead (the mechanism's: ``left_beam``, ``fell``, ``nan``, ...),
    so verdict arrays hold plain strings: these values or a failure label."""

    CONSISTENT = "consistent"
    DIFFERS = "differs"
    SAME_FAILURE = "same_failure"


#: The verdicts under which a pair agrees on a case.
AGREE = (Verdict.CONSISTENT.value, Verdict.SAME_FAILURE.value)

#: The model every reduced model is compared with first: MuJoCo at the accurate settings.
REFERENCE_MODEL = "mujoco"

#: Around each event of the exact model (a limit's impact, release or contact) the
#: samples within this many MuJoCo steps (of the pair's coarsest MuJoCo level) are left
#: out of the verdict's comparison (not of a tolerance's): MuJoCo's soft limit acts over
#: its solref time constant tau = 4 steps at the accurate settings, and across it its
#: step is first order. At the accurate damping ratio zeta = 30 (LIMIT_DAMPRATIO) the
#: limit's fast mode decays at about 2/tau, so 40 steps = 10 tau leave e^-20 of it; the
#: slow mode (rate omega/(2 zeta), lasting ~2 zeta^2 tau = 1800 tau) carries the creep
#: out of the limit at ~1/(4 zeta^2) = 2.8e-4 of the impact velocity, which no window
#: covers: after the first event MuJoCo's error estimate is taken at order 1 instead.
EVENT_WINDOW_STEPS = 40
#: MuJoCo's entry into a limit must come within this many of its own (finest) steps of
#: the exact model's impact: the soft limit starts pushing at the exact bound, so the two
#: differ by MuJoCo's error on the approach over |gdot| (the crank-rocker: 1.5e-9 rad at
#: 4 rad/s, 4e-10 s) and the linear interpolation of the entry within its step
#: (dt^2 |gdd| / (8 |gdot|), ~1e-8 s): measured 0.5e-9..7.3e-9 s. The detection itself is
#: exact to a step (g changes sign over the step found), so one step bounds the honest
#: error and a second covers an approach error shifting the crossing into the
#: neighbouring step. Not derived per event (stated); the boundary is tested.
EVENT_TIME_STEPS = 2
#: MuJoCo's velocity jump (its limit's rate EVENT_WINDOW_STEPS steps after the entry
#: less the rate at the step before it) must be within this fraction of the exact
#: plastic impact's (an unresolved entry, too near the run's end, NaN: never within).
#: The model difference at zeta = 30 is the creep, ~2.8e-4 of the jump (measured
#: 0.8e-4..3.3e-4 on the crank-rocker), and the jump MuJoCo reads 40 steps on also
#: carries the motion over those 40 steps under the other forces (the exact rate after
#: the impact is not sampled then); 5 % is a stated bound two orders above the
#: measured figures, not derived; at damping ratio 1 (restitution ~0.12) it fails.
EVENT_JUMP_REL = 0.05


def pair_key(a: str, b: str) -> str:
    """The key of the pair (a, b) in every result and file: ``a~b``."""
    return f"{a}~{b}"


def pair_models(key: str) -> tuple[str, str]:
    """The two models of a pair `key` (:func:`pair_key`)."""
    a, b = key.split("~")
    return a, b


def worst_by_unit(values: Mapping[str, float | None], units: Mapping[str, str]
                  ) -> dict[str, tuple[str, float]]:
    """Per unit, the variable of `values` (name -> a discrepancy) with the largest one and
    that value, in the order the units first appear; a headline names these, never the
    first column. Missing and non-finite values are passed over (a unit with none of its
    own is left out)."""
    out: dict[str, tuple[str, float]] = {}
    for name, value in values.items():
        if value is None or not np.isfinite(value):
            continue
        unit = units[name]
        if unit not in out or value > out[unit][1]:
            out[unit] = (name, float(value))
    order = list(dict.fromkeys(units[n] for n in values))
    return {u: out[u] for u in order if u in out}


class CaseArrays:
    """Mixin of a dataclass whose fields are per-case arrays (first axis: cases), or
    dicts of them, or nested records, or None (see :func:`concatenate`, :func:`scatter`)."""


def _map(fn, record):
    if record is None:
        return None
    if isinstance(record, dict):
        return {k: _map(fn, v) for k, v in record.items()}
    if isinstance(record, CaseArrays):
        return type(record)(**{f.name: _map(fn, getattr(record, f.name))
                               for f in fields(record)})
    return fn(record)


def concatenate(parts: list):
    """The records (or dicts, or arrays) of consecutive chunks, as one."""
    first = parts[0]
    if first is None:
        return None
    if isinstance(first, dict):
        return {k: concatenate([p[k] for p in parts]) for k in first}
    if isinstance(first, CaseArrays):
        return type(first)(**{f.name: concatenate([getattr(p, f.name) for p in parts])
                              for f in fields(first)})
    return np.concatenate(parts)


def scatter(record, n: int, order: np.ndarray):
    """`record`'s rows placed at case ids `order` of `n` cases; the cases not in it
    (an interrupted sweep) hold '' (text), NaN (floats) or 0."""
    def place(vals):
        full = np.empty((n,) + vals.shape[1:], dtype=vals.dtype)
        if vals.dtype == object or vals.dtype.kind in "US":
            full[:] = ""
        elif np.issubdtype(vals.dtype, np.floating):
            full[:] = np.nan
        else:
            full[:] = 0
        full[order] = vals
        return full
    return _map(place, record)


@dataclass
class VariableMetrics(CaseArrays):
    """One compared variable of one pair, per case, over the samples both run. The
    field names are the stems of cases.csv's columns (``max_theta``, ...)."""

    max: np.ndarray          # max_t |a - b|
    t_max: np.ndarray        # the time of that maximum, s
    rms: np.ndarray          # RMS of a - b
    extrap_max: np.ndarray   # max_t |(a + eps_a) - (b + eps_b)|: both extrapolated to zero step
    numerr_a: np.ndarray     # max_t |eps_a|, a's error estimate
    numerr_b: np.ndarray     # max_t |eps_b|
    allowance: np.ndarray    # Fs numerr_a + 2 numerr_b + floor


@dataclass
class PairMetrics(CaseArrays):
    """A model pair's comparison, per case."""

    verdict: np.ndarray                   # object array of str: a Verdict or a failure label
    failed_side: np.ndarray               # 'a' or 'b' when only that side failed, else ''
    variables: dict[str, VariableMetrics]
    #: Where one side converges and the other does not (mechanisms with an outcome).
    disagree_on_convergence: np.ndarray | None = None
    #: A mechanism with limits (None otherwise): per compared variable the largest
    #: discrepancy over every sample both run, the event window NOT applied: what a
    #: tolerance is checked against (a tolerance is no error estimate, so nothing is
    #: left out of it).
    tolerance_max: dict[str, np.ndarray] | None = None
    #: A MuJoCo pair of a mechanism with limits (None otherwise): per case whether its
    #: entries match the exact model's impacts (:func:`events_agree`).
    events_ok: np.ndarray | None = None

    def agrees(self) -> np.ndarray:
        return np.isin(self.verdict.astype(str), AGREE)

    def aggregates(self, idx: np.ndarray) -> dict:
        """The pair over the cases `idx`, as summary.json reports it: verdict counts,
        the cases where only one side fails, and per variable the raw discrepancy's max
        (and its case), median, the extrapolated discrepancy's max and each side's
        largest error estimate, over the compared cases (both healthy, or both failing
        alike and compared up to the failure; all of `idx` when none is)."""
        verdict = self.verdict[idx].astype(str)
        kinds, counts = np.unique(verdict, return_counts=True)
        ok = np.isin(verdict, [Verdict.CONSISTENT.value, Verdict.DIFFERS.value])
        sel = idx[ok] if ok.any() else idx
        agg = {"verdicts": {str(v): int(c) for v, c in zip(kinds, counts)},
               "cases": int(len(idx))}
        if self.disagree_on_convergence is not None:
            agg["disagree_on_convergence"] = int(np.sum(self.disagree_on_convergence[idx]))
        # Cases where one side fails and the other does not ("a" the pair's first model).
        agg["failed_only"] = {side: int(np.sum(self.failed_side[idx] == side)) for side in "ab"}
        for name, v in self.variables.items():
            raw = v.max[sel]
            agg[name] = {
                "max_raw": float(raw.max()) if raw.size else None,
                "case_max_raw": int(sel[np.argmax(raw)]) if raw.size else None,
                "median_raw": float(np.median(raw)) if raw.size else None,
                "max_extrapolated": float(v.extrap_max[sel].max()) if raw.size else None,
                "max_numerical_error_a": float(v.numerr_a[sel].max()) if raw.size else None,
                "max_numerical_error_b": float(v.numerr_b[sel].max()) if raw.size else None,
            }
        return agg

    def columns(self) -> dict[str, np.ndarray]:
        """Every array under its flat name (``verdict``, ``max_theta``, ...)."""
        out = {"verdict": self.verdict, "failed_side": self.failed_side}
        for name, v in self.variables.items():
            out.update({f"{f.name}_{name}": getattr(v, f.name) for f in fields(v)})
        if self.disagree_on_convergence is not None:
            out["disagree_on_convergence"] = self.disagree_on_convergence
        return out


def safety_factor(levels: int) -> float:
    """Roache's GCI safety factor: 3 for two levels, 1.25 when the order is observed."""
    return 3.0 if levels <= 2 else 1.25


def allowance(error_a, error_b, fs: float, floor=0.0):
    r"""The verdict's allowance :math:`F_s\,|\varepsilon_a| + 2\,|\varepsilon_b| + \tau` of
    a pair's error estimates (their largest magnitudes), safety factor `fs` and floor."""
    return fs * error_a + 2.0 * error_b + floor


def richardson_error(coarse: np.ndarray, fine: np.ndarray, order: float, *,
                     ratio: float = 2.0, level: str = "fine") -> np.ndarray:
    r"""Richardson's estimate of a run's error from two runs at steps ``h`` (`coarse`) and
    ``h/ratio`` (`fine`) of an integration of order p. With :math:`x_h = x_0 + C h^p`,
    :math:`d = x_{h/r} - x_h` and :math:`\rho = r^p`: the fine run's error is
    :math:`d/(\rho - 1)`, the coarse run's :math:`d\,\rho/(\rho - 1)` (`level`), each
    signed as the correction :math:`x_0 - x` (the verdict uses their magnitudes)."""
    d = fine - coarse
    rho = ratio**order
    if level == "fine":
        return d / (rho - 1.0)
    if level == "coarse":
        return d * rho / (rho - 1.0)
    raise ValueError(f"level={level!r}: valid levels fine, coarse")


def self_error(runs, order: float) -> np.ndarray:
    """:func:`richardson_error` of a model's finest run from its two finest levels
    (`runs`, each with ``z``; steps halving)."""
    return richardson_error(runs[-2].z, runs[-1].z, order)


def running_samples(runs) -> np.ndarray:
    """Cases x samples: True before the first failure of any of a model's levels
    (`runs`, each with ``t`` and ``failed_at``, NaN when healthy).

    A failed case is frozen at its failure state; after that its samples (and any
    error estimate built from them) are no longer the model's physics. Until then
    they are, so a pair is compared over the samples both sides are still running."""
    first = np.fmin.reduce([r.failed_at for r in runs])
    first = np.where(np.isnan(first), np.inf, first)
    return runs[-1].t[None, :] < first[:, None]


def levels_disagree(runs) -> np.ndarray:
    """Per case: some timestep level of a model failed and another did not, so the
    step decides the outcome and the error estimate is not a model's physics."""
    failed = np.array([~np.isnan(r.failed_at) for r in runs])
    return failed.any(axis=0) & ~failed.all(axis=0)


def failure_verdicts(verdict, fa, fb, ta, tb, count, slack) -> np.ndarray:
    """Apply the failure rules to `verdict` (per case, from the trajectories) in place;
    `fa`, `fb` the failure labels ('' healthy), `ta`, `tb` their times, `count` the
    samples compared. Returns the failed side per case ('a', 'b' or '').

    Both fail alike: the trajectories up to the first failure decide (two models that
    agree on the way to the same failure are consistent); only when there is nothing
    to compare (a failure by the first sample) is the case same_failure. Either way
    the failures must come within `slack` (a sample period) of each other: each side
    notices at its next check, and a failure at once on one side and late on the
    other differs. Different failures differ; one side failing gives that failure."""
    failed_a, failed_b = fa != "", fb != ""
    both = failed_a & failed_b
    same = both & (fa == fb)
    verdict[same & (count < 2)] = Verdict.SAME_FAILURE.value
    verdict[same & (np.abs(ta - tb) > slack)] = Verdict.DIFFERS.value
    verdict[both & ~same] = Verdict.DIFFERS.value
    side = np.full(len(verdict), "", dtype=object)
    for mask, label, f in ((failed_a & ~failed_b, "a", fa), (failed_b & ~failed_a, "b", fb)):
        verdict[mask] = f[mask]
        side[mask] = label
    return side


def compare_pair(za, zb, ea, eb, *, columns: Mapping[str, int], floors: Mapping[str, float],
                 t: np.ndarray, fs: float, running: np.ndarray, fail_a, fail_b, failed_at_a,
                 failed_at_b, undecided: np.ndarray | None = None) -> PairMetrics:
    """The comparison of pair (a, b) from their finest trajectories `za`, `zb`
    (cases x samples x states) and error estimates `ea`, `eb`, over the samples where
    both are `running` (cases x samples); `columns` name -> state column of each
    compared variable, `floors` its floor; `fail_*` the failure labels per case ('' when
    healthy) and `failed_at_*` their times; `undecided` the cases whose levels
    disagree on failing (never consistent)."""
    count = running.sum(axis=1)
    consistent = np.ones(za.shape[0], dtype=bool)
    variables = {}
    for name, k in columns.items():
        d = np.where(running, za[:, :, k] - zb[:, :, k], 0.0)
        ea_k = np.where(running, ea[:, :, k], 0.0)
        eb_k = np.where(running, eb[:, :, k], 0.0)
        absd = np.abs(d)
        numerr_a, numerr_b = np.abs(ea_k).max(axis=1), np.abs(eb_k).max(axis=1)
        v = VariableMetrics(
            max=absd.max(axis=1), t_max=t[np.argmax(absd, axis=1)],
            rms=np.sqrt(np.sum(d * d, axis=1) / np.maximum(count, 1)),
            extrap_max=np.abs(d + ea_k - eb_k).max(axis=1), numerr_a=numerr_a,
            numerr_b=numerr_b, allowance=allowance(numerr_a, numerr_b, fs, floors[name]))
        consistent &= v.max <= v.allowance
        variables[name] = v
    verdict = np.where(consistent, Verdict.CONSISTENT.value, Verdict.DIFFERS.value).astype(object)
    slack = (t[1] - t[0]) * (1 + 1e-9) if len(t) > 1 else 0.0
    side = failure_verdicts(verdict, np.asarray(fail_a, dtype=object),
                            np.asarray(fail_b, dtype=object), failed_at_a, failed_at_b, count,
                            slack)
    if undecided is not None:
        verdict[undecided & np.isin(verdict.astype(str), AGREE)] = Verdict.DIFFERS.value
    return PairMetrics(verdict=verdict, failed_side=side, variables=variables)


#: The exact model's dry-friction events (reduced_model.dry_friction): the samples
#: around them are left out as around a limit's impact, and MuJoCo's error after the
#: first is taken at order 1 (its regularized friction switches across them, its step is
#: first order there); MuJoCo has no such events to match (its friction is smooth).
FRICTION_EVENT_KINDS = ("stick", "slip", "reversal")


def _impacts(case) -> list:
    """The events where MuJoCo's soft limit starts or stops acting: the exact model's
    impacts, releases and contacts made without an impulse (a start on a limit); and the
    exact model's friction events (FRICTION_EVENT_KINDS), where MuJoCo's regularized
    friction switches."""
    return [e for e in case if e[3] in ("impact", "release", "contact") + FRICTION_EVENT_KINDS]


def event_window(t: np.ndarray, events, width: float) -> np.ndarray:
    """Cases x samples: True within `width` (s) of an impact, release or contact (or a
    friction event) of the exact model's `events` (:attr:`Trajectories.events`)."""
    out = np.zeros((len(events), len(t)), dtype=bool)
    for b, case in enumerate(events):
        for e in _impacts(case):
            out[b] |= np.abs(t - e[0]) <= width
    return out


def first_event_after(t: np.ndarray, events, width: float) -> np.ndarray:
    """Cases x samples: True from `width` (s) before the exact model's first impact,
    release, contact or friction event on (MuJoCo's step is first order from there)."""
    out = np.zeros((len(events), len(t)), dtype=bool)
    for b, case in enumerate(events):
        hits = _impacts(case)
        if hits:
            out[b] = t >= hits[0][0] - width
    return out


def limit_event_warning(events, study: str) -> str | None:
    """A warning for a study other than validate (`study`: tune, power, roa, fit) whose
    exact runs meet a limit (`events`, :attr:`Trajectories.events`): it compares without
    validate's event window and order-1 estimate. None when no case meets one."""
    if events is None:
        return None
    hit = sum(1 for case in events if _impacts(case))
    if not hit:
        return None
    return (f"{hit} of {len(events)} cases meet a joint or tendon limit (the exact model's "
            f"impacts, releases or contacts): {study} compares them without validate's event "
            "window and order-1 error estimate, so its figures there carry MuJoCo's "
            "first-order soft limit")


def windowed_samples(both: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Cases x samples: the samples `both` models run, less those `near` an exact
    event; a case whose every compared sample lies near an event keeps all of `both`
    (its verdict is then on the unwindowed samples: never vacuously consistent)."""
    out = both & ~near
    empty = ~out.any(axis=1) & both.any(axis=1)
    out[empty] = both[empty]
    return out


def _rate_after(event, delay: float) -> float:
    """An exact impact's rate change `delay` after it (its tuple's 7th element, when
    recorded for that delay), else its instantaneous jump."""
    after = event[6] if len(event) > 6 else {}
    for d, jump in after.items():
        if abs(d - delay) <= 1e-9 * delay:
            return jump
    return event[4]


def events_agree(exact, mujoco, dt: float) -> np.ndarray:
    """Per case: MuJoCo's entries (`mujoco`, :class:`harness.plant.LimitMonitor`) match
    the exact model's impacts one to one (exact contacts and their MuJoCo counterparts
    left out), each on the same limit and side within
    EVENT_TIME_STEPS steps `dt`, and with its velocity jump within EVENT_JUMP_REL of the
    exact one over the same delay (EVENT_WINDOW_STEPS steps `dt`: the exact rate change
    recorded then, else the instantaneous jump)."""
    out = np.ones(len(exact), dtype=bool)
    for b, (ex, mj) in enumerate(zip(exact, mujoco)):
        hits = [e for e in ex if e[3] == "impact"]
        # An exact contact made without an impulse (a start on a limit, at rest) is no
        # entry to match; MuJoCo's entry on the same row within the time tolerance of it
        # is its counterpart (its soft limit settling from the start), left out too.
        contacts = [(e[0], e[1], e[2]) for e in ex if e[3] == "contact"]
        mj = [f for f in mj if f[3] == "entry" and not any((c[1], c[2]) == (f[1], f[2])
                                       and abs(c[0] - f[0]) <= EVENT_TIME_STEPS * dt
                                       for c in contacts)]
        if len(hits) != len(mj):
            out[b] = False
            continue
        for e, f in zip(hits, mj):
            out[b] &= (e[1], e[2]) == (f[1], f[2])
            out[b] &= abs(e[0] - f[0]) <= EVENT_TIME_STEPS * dt
            # MuJoCo's jump is measured EVENT_WINDOW_STEPS of its steps after its entry:
            # against the exact rate change over the same delay when the exact run
            # recorded it (Event.rates_after), else the instantaneous jump. NaN (an
            # unresolved entry) compares False: not matched.
            exact_jump = _rate_after(e, EVENT_WINDOW_STEPS * dt)
            out[b] &= bool(abs(exact_jump - f[4]) <= EVENT_JUMP_REL * abs(e[4]))
    return out


def chunks(n: int, size: int) -> list[np.ndarray]:
    """Case ids 0..n-1 in consecutive chunks of `size` (0: one chunk)."""
    size = size or max(n, 1)
    return [np.arange(s, min(s + size, n)) for s in range(0, n, size)]


def observed_orders(levels_z: list[np.ndarray], ref_z: np.ndarray, columns: list[int],
                    scales: np.ndarray, running: np.ndarray) -> np.ndarray:
    """MuJoCo's observed order per case from its levels' trajectories `levels_z` (dt,
    dt/2, ...): from three or more, its own, log2(|x_h - x_h/2| / |x_h/2 - x_h/4|);
    from two, its order of approach to `ref_z` (the redundant model extrapolated to zero
    step, whose own remaining error is far below MuJoCo's, so it does not bend the
    order). The norm is the RMS over the `running` samples (cases x samples) of the
    state `columns`, each divided by its scale, so variables of other units weigh alike."""
    def norm(dz):
        sq = np.where(running, np.sum((dz[:, :, columns] / scales) ** 2, axis=2), 0.0)
        return np.sqrt(np.sum(sq, axis=1) / np.maximum(running.sum(axis=1), 1))
    if len(levels_z) >= 3:
        e1, e2 = norm(levels_z[-2] - levels_z[-3]), norm(levels_z[-1] - levels_z[-2])
    else:
        e1, e2 = norm(levels_z[-2] - ref_z), norm(levels_z[-1] - ref_z)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log2(e1 / e2)
