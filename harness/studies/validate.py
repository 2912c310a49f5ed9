r"""`harness validate`: MuJoCo against the reduced models over a region of initial states,
for any mechanism, open loop or under its closed loop, held alike on every model.

Numerical error is measured, not assumed:

* MuJoCo runs at ``dt, dt/2, ...`` (``levels``). With integration of order p,
  :math:`x_h = x_0 + C h^p + O(h^{p+1})`, so :math:`\varepsilon = (x_{h/2} - x_h)/(2^p - 1)`
  estimates the error of the finest run and :math:`x_{h/2} + \varepsilon` is the
  Richardson extrapolation to zero timestep, with p the setup's nominal order (2 for
  RK4, whose loop constraints' time constant is tied to 2 dt; 1 for the first-order
  integrators). The observed order is reported: from three or more levels, MuJoCo's
  own; from two, the rate at which MuJoCo approaches the redundant reduced model
  (extrapolated to zero step itself).
* Each reduced model runs at two steps (classical RK4 while they are within RK4's
  accurate range on the actuators' poles, ETDRK4 beyond it; order 4 either way), and its
  error is estimated the same way: first at ``(4h/3, h)``, a case refined to ``(h, h/2)``
  where that estimate does not serve MuJoCo's allowance
  (:mod:`harness.pipeline.steps`).
* ``perturb`` gives the reduced models (only) a modified parameter set: an injected
  model error, to measure what the verdict can see (``harness power``).

A pair's verdict per case follows :mod:`harness.comparison`; each model's outcome per
case :mod:`harness.pipeline.outcomes`.

The sweep runs in chunks of cases (:func:`run_chunk`, one MuJoCo batch and one batch
per reduced model each) through :mod:`harness.scheduler`, on any
``concurrent.futures.Executor``. A chunk returns small per-case records and the
trajectories of its own candidates for keeping (its worst cases per pair, and the
run's typical case if it holds it); the sweep keeps only the running global worst of
them in memory. Results do not depend on the executor or the chunking: every
per-case computation is row-wise and bit-reproducible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..comparison import (AGREE, EVENT_WINDOW_STEPS, CaseArrays, PairMetrics, Verdict, chunks,
                          concatenate, event_window, events_agree, first_event_after,
                          windowed_samples,
                          levels_disagree, observed_orders, pair_models, richardson_error,
                          running_samples, safety_factor, scatter, self_error)
from ..control import observer_law
from ..outcome import MESSAGES, Outcome
from ..pipeline.cases import Prepared, prepare
from ..pipeline.config import SweepConfig
from ..pipeline.levels import mujoco_levels, mujoco_start, reduced_levels
from ..pipeline.outcomes import CaseOutcomes, Performance, outcomes_of, performance
from ..pipeline.steps import forms_agree, reduced_runs, refine
from ..pipeline import verdicts
from ..pipeline.warmup import warm_up
from ..scheduler import Schedule, Task, run_tasks
from .file_settings import FileSettingsFindings, file_settings_findings

__all__ = ["ChunkResult", "ValidationResult", "run_chunk", "run_validation", "ApproachLevels",
           "order_method"]


@dataclass
class ApproachLevels(CaseArrays):
    """RMS discrepancies behind the observed order, per case, for each order variable:
    `mujoco[v]` each MuJoCo level's against the redundant model extrapolated to zero
    step (cases x levels), `redundant[v]` that model's own error estimate (cases)."""

    mujoco: dict[str, np.ndarray]
    redundant: dict[str, np.ndarray]


@dataclass
class ChunkResult:
    """Every model's records on the cases `ids` of one chunk."""

    ids: np.ndarray
    initial: np.ndarray                            # cases x state_names
    outcomes: dict[str, CaseOutcomes]
    pairs: dict[str, PairMetrics]
    envelopes: dict
    orders: np.ndarray | None
    rms_levels: ApproachLevels | None
    kept: dict                                     # case -> model -> {t, z, u, residual}
    t: np.ndarray
    timings: dict
    performance: dict
    #: Each MuJoCo model's levels against the redundant model extrapolated to zero step:
    #: model -> compared variable -> cases x levels, the largest |d| over the samples both
    #: run (a mechanism with a file plant: its work-precision lines), else empty.
    level_errors: dict = field(default_factory=dict)
    #: Per reduced model, the cases at (h, h/2): refined from its first pair of steps
    #: (reduced_runs), or all of them without one.
    refined: dict = field(default_factory=dict)


def order_method(levels: int) -> str:
    if levels >= 3:
        return "MuJoCo's own levels: log2(|x_h - x_h/2| / |x_h/2 - x_h/4|)"
    return ("approach to the redundant model extrapolated to zero step: "
            "log2(|x_h - x_red| / |x_h/2 - x_red|)")


def _laws(config: SweepConfig, prepared: Prepared, ids: np.ndarray):
    """(the law every model runs under, the full-state law): with observer feedback one
    observer per run (it resets at t = 0), its noise streams those of the cases `ids`."""
    state = config.law
    if config.feedback != "observer":
        return state, state
    return (observer_law(config.mechanism, config.params, prepared.design, prepared.observer,
                         ids, config.duration), state)


def run_chunk(config: SweepConfig, prepared: Prepared, ids: np.ndarray, x: np.ndarray,
              progress=None, attempt: int = 0) -> ChunkResult:
    """Every model on the cases `ids` (absolute initial values `x`); records and candidates.

    Runs in a worker process under an executor, or inline. `progress(fraction)` is told
    how far the chunk is. `attempt` numbers resubmissions: it changes nothing in the
    result, but gives a retried task a key of its own (Dask caches a failed task under
    its arguments)."""
    m = config.mechanism
    design = prepared.design
    law, full_state = _laws(config, prepared, ids)
    start = mujoco_start(config, x)
    # Relative cost of each stage, by steps taken: MuJoCo's levels double, and so do the
    # reduced models' (whose step is a fraction `share` of MuJoCo's cost).
    mj_cost = [2.0**k for k in range(config.levels)]
    share = 0.04     # measured on the stand: one reduced model costs ~3.5 % of MuJoCo's two levels
    reduced = config.reduced_models
    reference = mj_cost[0] + share * len(reduced) if config.feedback == "observer" else 0.0
    file_setups = config.file_setups
    file_cost = [config.dt / s.timestep for s in file_setups]
    total = sum(mj_cost) + 3.0 * share * len(reduced) + reference + sum(file_cost)

    def stage(begin, weight):
        return None if progress is None else (lambda f: progress((begin + weight * f) / total))

    timings = {}
    t0 = time.perf_counter()
    runs_ = {"mujoco": mujoco_levels(config, law, start,
                                     lambda k: stage(sum(mj_cost[:k]), mj_cost[k]))}
    timings["mujoco"] = time.perf_counter() - t0
    file_levels = []
    if file_setups:
        # MuJoCo at the file's own settings: its pair compares the file's own timestep
        # (level 0); the finer levels give its error estimate and work-precision line.
        t0 = time.perf_counter()
        begin = sum(mj_cost) + 3.0 * share * len(reduced) + reference
        file_levels = mujoco_levels(
            config, law, start, lambda k: stage(begin + sum(file_cost[:k]), file_cost[k]),
            setups=file_setups)
        runs_["mujoco_file"] = [file_levels[1], file_levels[0]]     # [-1]: the file's own
        timings["mujoco_file"] = time.perf_counter() - t0
    params_r = config.reduced_params
    errors = {"mujoco": self_error(runs_["mujoco"], config.mujoco_order)}
    mj_running = running_samples(runs_["mujoco"])
    reduced_ = {}
    for j, name in enumerate(reduced):
        t0 = time.perf_counter()
        begin = sum(mj_cost) + 3.0 * share * j
        reduced_[name] = reduced_runs(config, name, params_r, x, law, errors["mujoco"],
                                      mj_running,
                                      lambda k, s=begin: stage(s + share * k, share * (k + 1)))
        timings[name] = time.perf_counter() - t0
    if "redundant" in reduced_ and "multipliers" in reduced_:
        # The exact forms check each other's error estimates.
        t0 = time.perf_counter()
        reduced_["multipliers"] = refine(
            config, "multipliers", params_r, x, law, reduced_["multipliers"],
            ~forms_agree(config, reduced_["redundant"], reduced_["multipliers"]))
        timings["multipliers"] += time.perf_counter() - t0
    for name, rr in reduced_.items():
        runs_[name], errors[name] = rr.levels, rr.error
    refined = {name: rr.refined for name, rr in reduced_.items()}
    t = runs_["mujoco"][-1].t
    outcomes = {name: outcomes_of(config, r[-1], design) for name, r in runs_.items()}
    perf = {}
    if config.feedback == "observer":
        # The same cases under full-state feedback, each model at its coarsest level, for
        # the cost of reading fewer sensors.
        t0 = time.perf_counter()
        begin = sum(mj_cost) + 3.0 * share * len(reduced)
        state_runs = {"mujoco": mujoco_levels(config, full_state, start,
                                              lambda k: stage(begin, mj_cost[0]), levels=1)[0]}
        for j, name in enumerate(reduced):
            state_runs[name] = reduced_levels(
                config, name, params_r, x, full_state,
                lambda k, s=begin + mj_cost[0] + share * j: stage(s, share), levels=1)[0]
        timings["full_state_reference"] = time.perf_counter() - t0
        lw = design.law
        for name, r in runs_.items():
            sr = state_runs[name]
            perf[name] = {
                fb: performance(tr, outcomes_of(config, tr, design), lw.columns, lw.reference,
                                lw.u0, design.q_weights, design.r_weights)
                for fb, tr in (("observer", r[0]), ("state", sr))}
    if file_levels:
        # The error of the coarse level, the file's own.
        errors["mujoco_file"] = richardson_error(file_levels[0].z, file_levels[1].z,
                                                 file_setups[0].order, level="coarse")
    running = {name: running_samples(r) for name, r in runs_.items()}
    # The exact model's limit events (a mechanism with limits): MuJoCo's soft limit is
    # first order across an event, so its error estimate after the first event is
    # Richardson's at order 1, the samples near each event are left out, and its
    # entries must match the exact impacts (limit_events_agree).
    # Any exact form's events (the redundant's when it runs): the forms locate them alike.
    exact_events = next((runs_[f][-1].events for f in ("redundant", "multipliers")
                         if f in runs_), None)
    mj_steps = {"mujoco": [s.timestep for s in config.mujoco_setups],
                "mujoco_file": [s.timestep for s in config.file_setups][:2][::-1]}
    near_event, events_ok = {}, {}
    if exact_events is not None:
        for name in ("mujoco", "mujoco_file"):
            if name not in runs_:
                continue
            coarse = max(mj_steps[name])
            near_event[name] = event_window(t, exact_events, EVENT_WINDOW_STEPS * coarse)
            after = first_event_after(t, exact_events, EVENT_WINDOW_STEPS * coarse)
            lv = runs_[name]
            if name == "mujoco":
                first_order = richardson_error(lv[-2].z, lv[-1].z, 1.0)
            else:
                first_order = richardson_error(file_levels[0].z, file_levels[1].z, 1.0,
                                               level="coarse")
            errors[name] = np.where(after[:, :, None], first_order, errors[name])
            # The compared run's own step: the accurate setup's finest, the file's own.
            own_dt = min(mj_steps[name]) if name == "mujoco" else max(mj_steps[name])
            events_ok[name] = events_agree(exact_events, lv[-1].events, own_dt)
    pairs, envelopes = {}, {}
    for key in config.pair_keys:
        a, b = pair_models(key)
        fs = safety_factor(config.levels) if a == "mujoco" else safety_factor(2)
        both = unwindowed = running[a] & running[b]
        if a in near_event:
            both = windowed_samples(both, near_event[a])
        # A case whose levels disagree on failing is decided by the step: never consistent.
        pairs[key] = verdicts.compare_models(
            config, runs_[a][-1], runs_[b][-1], outcomes[a], outcomes[b], errors[a], errors[b],
            fs, both, levels_disagree(runs_[a]) | levels_disagree(runs_[b]))
        if a in near_event:
            # A tolerance is checked over every sample (it is no error estimate).
            dz = np.abs(runs_[a][-1].z - runs_[b][-1].z)
            pairs[key].tolerance_max = {
                v: np.where(unwindowed, dz[:, :, m.column[v]], 0.0).max(axis=1)
                for v in m.defaults.compared}
        if a in events_ok:
            # MuJoCo's events must match the exact model's (time, jump): else it differs,
            # and a pair held to the tolerance does not pass.
            v = pairs[key].verdict
            v[~events_ok[a] & np.isin(v.astype(str), AGREE)] = Verdict.DIFFERS.value
            pairs[key].events_ok = events_ok[a]
        d = np.where(both[:, :, None], np.abs(runs_[a][-1].z - runs_[b][-1].z), 0.0)
        envelopes[key] = {"max": d.max(axis=0), "sum": d.sum(axis=0), "count": both.sum(axis=0)}
    mj_err = np.where(running["mujoco"][:, :, None], np.abs(errors["mujoco"]), 0.0)
    envelopes["mujoco_numerical_error"] = {"max": mj_err.max(axis=0), "sum": mj_err.sum(axis=0),
                                           "count": running["mujoco"].sum(axis=0)}
    orders = rms_levels = None
    if "redundant" in runs_:
        ref = runs_["redundant"][-1].z
        both = running["mujoco"] & running["redundant"]
        scales = prepared.scales
        orders = observed_orders([r.z for r in runs_["mujoco"]], ref + errors["redundant"],
                                 [m.column[v] for v in scales],
                                 np.array(list(scales.values()), dtype=float), both)

        def rms(dz):
            return np.sqrt(np.sum(np.where(both, dz, 0.0) ** 2, axis=1)
                           / np.maximum(both.sum(axis=1), 1))
        rms_levels = ApproachLevels(mujoco={}, redundant={})
        for name in scales:
            k = m.column[name]
            rms_levels.mujoco[name] = np.array(
                [rms(r.z[:, :, k] - ref[:, :, k]) for r in runs_["mujoco"]]).T
            rms_levels.redundant[name] = rms(errors["redundant"][:, :, k])
    level_errors = {}
    if file_levels and "redundant" in runs_:
        ref = runs_["redundant"][-1].z + errors["redundant"]
        for name, levels_ in (("mujoco", runs_["mujoco"]), ("mujoco_file", file_levels)):
            both = running_samples(levels_) & running["redundant"]
            level_errors[name] = {
                v: np.stack([np.where(both, np.abs(r.z[:, :, m.column[v]] - ref[:, :, m.column[v]]),
                                      0.0).max(axis=1) for r in levels_], axis=1)
                for v in m.defaults.compared}
    # Candidates to keep: the chunk's worst per pair, and the run's typical case.
    if config.keep_all:
        keep = np.arange(len(ids))
    else:
        keep = set()
        for pr in pairs.values():
            worst = np.argsort(-pr.variables[m.worst_by].max, kind="stable")
            keep.update(worst[:verdicts.KEEP_WORST].tolist())
        keep.update(np.flatnonzero(np.asarray(ids) == prepared.typical).tolist())
        keep = np.array(sorted(keep), dtype=int)
    kept = {int(ids[c]): {name: {"t": t, "z": r[-1].z[c], "u": r[-1].u[c],
                                 "residual": r[-1].residual[c]}
                          for name, r in runs_.items()} for c in keep}
    return ChunkResult(ids=np.asarray(ids), initial=start, outcomes=outcomes, pairs=pairs,
                       envelopes=envelopes, orders=orders, rms_levels=rms_levels, kept=kept,
                       t=t, timings=timings, performance=perf, level_errors=level_errors,
                       refined=refined)


# ----------------------------------------------------------------------------- the sweep
@dataclass
class ValidationResult:
    config: SweepConfig
    prepared: Prepared
    deviations: np.ndarray                       # cases x region axes
    initial: np.ndarray | None = None            # cases x state_names
    outcomes: dict[str, CaseOutcomes] = field(default_factory=dict)   # by model
    pairs: dict[str, PairMetrics] = field(default_factory=dict)       # by "a~b"
    envelopes: dict = field(default_factory=dict)
    orders: np.ndarray | None = None
    order_method: str = ""
    rms_levels: ApproachLevels | None = None
    kept: dict = field(default_factory=dict)     # case -> model -> trajectory
    t: np.ndarray | None = None
    done: np.ndarray | None = None               # cases finished (all, unless interrupted)
    retries: int = 0
    timings: dict = field(default_factory=dict)
    performance: dict[str, dict[str, Performance]] = field(default_factory=dict)
    level_errors: dict = field(default_factory=dict)    # see ChunkResult.level_errors
    refined: dict = field(default_factory=dict)         # see ChunkResult.refined
    #: A mechanism with a file setup: what the run says of MuJoCo at the file's settings.
    file_settings: FileSettingsFindings | None = None

    @property
    def finished(self) -> np.ndarray:
        return np.flatnonzero(self.done)

    def kept_cases(self) -> dict[str, list[int]]:
        """The cases the run keeps: the worst few per pair, and one typical case."""
        cfg = self.config
        return verdicts.kept_cases(self.kept, self.pairs, cfg.mechanism.worst_by, self.typical,
                                   cfg.keep_all)

    @property
    def exit_code(self) -> int:
        """0 when every finished case of every gated pair passes (``verdicts.passes``),
        else 1."""
        return verdicts.exit_code(self.pairs, self.finished, self.config.gated_pairs,
                                  self.config.tolerance)

    def performance_summary(self) -> dict:
        """Per model, output against full-state feedback over the finished cases: region of
        attraction share (converged), medians of settling time, overshoot, effort, LQ cost,
        and the median per-case ratio of the LQ costs (observer / full state)."""
        idx = self.finished
        out = {}

        def med(values):
            # Cases that failed (NaN states) have no cost: medians over the others.
            values = values[np.isfinite(values)]
            return float(np.median(values)) if values.size else None
        for name, by_fb in self.performance.items():
            row = {}
            for fb, perf in by_fb.items():
                conv = perf.converged[idx].astype(bool)
                row[fb] = {"roa_share": float(conv.mean()) if idx.size else None,
                           "median_settling_time": med(perf.settling_time[idx]),
                           "median_overshoot": med(perf.overshoot[idx]),
                           "median_effort": med(perf.effort[idx]),
                           "median_lq_cost": med(perf.lq_cost[idx])}
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = by_fb["observer"].lq_cost[idx] / by_fb["state"].lq_cost[idx]
            row["median_lq_cost_ratio"] = med(ratio)
            finite = ratio[np.isfinite(ratio)]
            row["max_lq_cost_ratio"] = float(finite.max()) if finite.size else None
            row["cases_with_cost"] = int(finite.size)
            out[name] = row
        return out

    def outcome_warnings(self) -> list[str]:
        """What the run's outcomes say about the verdicts: cases that came near a singularity
        of the constraints (condition (3)), reduced runs that drifted off them."""
        out = []
        idx = self.finished                     # the finished cases' ids
        m = self.config.mechanism
        for kind in (Outcome.NEAR_SINGULAR, Outcome.DRIFTED):
            what = MESSAGES[kind].format(bound=m.model.singular_bound)
            hits = {name: np.flatnonzero(o.outcome[idx] == kind.value)
                    for name, o in self.outcomes.items()}
            hits = {k: v for k, v in hits.items() if v.size}
            if hits:
                first = min(int(v[0]) for v in hits.values())
                counts = ", ".join(f"{k} {v.size}" for k, v in hits.items())
                out.append(f"cases {what} ({counts} cases; the first is case {int(idx[first])})")
        outside = m.plant.outside_model
        ended = {name: np.flatnonzero(np.isin(o.outcome[idx], outside))
                 for name, o in self.outcomes.items()} if outside else {}
        ended = {k: v for k, v in ended.items() if v.size}
        if ended:
            counts = ", ".join(f"{k} {v.size}" for k, v in ended.items())
            out.append(f"cases reached what the derived model does not describe "
                       f"({'/'.join(outside)}; {counts} cases): their verdicts hold up "
                       "to that moment only; case_health.csv names the element and the time")
        return out

    @property
    def typical(self) -> int:
        return self.prepared.typical

    @property
    def design(self):
        return self.prepared.design


def run_validation(config: SweepConfig, reporter=None, *, executor=None, on_chunk=None,
                   max_retries: int = 2, stop=None, respawn=None, lost_worker_retries=None,
                   worker_progress=None) -> ValidationResult:
    """Run the sweep in chunks (:mod:`harness.scheduler`); `on_chunk(result_so_far, chunk)`
    sees each finished chunk; `stop()` returning True ends the sweep early (the result then
    covers the finished chunks)."""
    t_start = time.perf_counter()
    prepared, deviations, x_all = prepare(config)
    result = ValidationResult(config=config, prepared=prepared, deviations=deviations,
                              order_method=order_method(config.levels))
    n = len(deviations)
    if not warm_up(executor, config, prepared) and respawn is not None:
        executor = respawn()
    parts: list[ChunkResult] = []
    best: dict[str, list] = {}       # pair -> [(max, case)], the running worst
    envelopes: dict[str, dict] = {}
    worst_by = config.mechanism.worst_by

    def absorb(task, part: ChunkResult):
        if not config.keep_all:
            # Only the kept trajectories stay in memory (and reach the logs): the running
            # worst few per pair, and the typical case.
            for key, pr in part.pairs.items():
                rows = best.setdefault(key, [])
                rows.extend((float(pr.variables[worst_by].max[k]), int(c))
                            for k, c in enumerate(part.ids) if int(c) in part.kept)
                rows.sort(key=lambda sc: (-sc[0], sc[1]))
                del rows[verdicts.KEEP_WORST:]
            keep = {c for rows in best.values() for _, c in rows} | {prepared.typical}
            for p in parts + [part]:
                for c in [c for c in p.kept if c not in keep]:
                    del p.kept[c]
        for key, env in part.envelopes.items():
            acc = envelopes.setdefault(key, {"max": env["max"], "sum": np.zeros_like(env["sum"]),
                                             "count": np.zeros_like(env["count"])})
            acc["max"] = np.maximum(acc["max"], env["max"])
            acc["sum"] = acc["sum"] + env["sum"]
            acc["count"] = acc["count"] + env["count"]
        part.envelopes = {}
        parts.append(part)
        if on_chunk is not None:
            on_chunk(result, part)

    tasks = [Task(int(ids[0]), run_chunk, (config, prepared, ids, x_all[ids]), len(ids))
             for ids in chunks(n, config.chunk_size)]
    schedule = Schedule()
    try:
        run_tasks(tasks, absorb, executor=executor,
                  reporter=None if reporter is None else (lambda f: reporter("sweep", f)),
                  stop=stop, respawn=respawn, lost_worker_retries=lost_worker_retries,
                  worker_progress=worker_progress, max_retries=max_retries,
                  schedule=schedule)
    finally:
        result.retries = schedule.retries
        _merge(result, parts, n, envelopes)
        if result.done.any():
            result.file_settings = file_settings_findings(result)
        result.timings["total"] = time.perf_counter() - t_start
    return result


def _merge(result: ValidationResult, parts: list[ChunkResult], n: int, envelopes: dict) -> None:
    result.done = np.zeros(n, dtype=bool)
    if not parts:
        return
    order = np.concatenate([p.ids for p in parts])
    result.done[order] = True

    def merged(get):
        return scatter(concatenate([get(p) for p in parts]), n, order)
    result.initial = merged(lambda p: p.initial)
    result.outcomes = merged(lambda p: p.outcomes)
    result.pairs = merged(lambda p: p.pairs)
    result.performance = merged(lambda p: p.performance) if parts[0].performance else {}
    result.level_errors = merged(lambda p: p.level_errors) if parts[0].level_errors else {}
    result.refined = merged(lambda p: p.refined)
    if parts[0].orders is not None:
        result.orders = merged(lambda p: p.orders)
        result.rms_levels = merged(lambda p: p.rms_levels)
    for key, env in envelopes.items():
        # The mean over the cases still running at each sample (a failed one is frozen).
        count = np.maximum(env["count"], 1)[:, None]
        result.envelopes[key] = {"max": env["max"], "mean": env["sum"] / count}
    result.t = parts[0].t
    for p in parts:
        result.kept.update(p.kept)
        for k, v in p.timings.items():
            result.timings[k] = result.timings.get(k, 0.0) + v
