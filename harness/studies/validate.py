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
  where that estimate does not serve MuJoCo's allowance (:func:`reduced_runs`).
* ``perturb`` gives the reduced models (only) a modified parameter set: an injected
  model error, to measure what the verdict can see (``harness power``).

A pair's verdict per case follows :mod:`harness.comparison`; each model's outcome per
case :mod:`harness.studies.outcomes`.

The sweep runs in chunks of cases (:func:`run_chunk`, one MuJoCo batch and one batch
per reduced model each) through :mod:`harness.scheduler`, on any
``concurrent.futures.Executor``. A chunk returns small per-case records and the
trajectories of its own candidates for keeping (its worst cases per pair, and the
run's typical case if it holds it); the sweep keeps only the running global worst of
them in memory. Results do not depend on the executor or the chunking: every
per-case computation is row-wise and bit-reproducible.
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import BrokenExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from reduced_model.simulation import RK4_FIRST

from .. import runs, sweep
from ..comparison import (CaseArrays, PairMetrics, chunks, compare_pair, concatenate,
                          levels_disagree, observed_orders, running_samples, safety_factor,
                          scatter, self_error)
from ..mechanisms.base import Trajectories
from ..plant import simulate_mujoco
from ..scheduler import Schedule, Task, run_tasks
from .config import SweepConfig
from .outcomes import CaseOutcomes, Outcome, Performance, case_outcomes, performance

__all__ = ["Prepared", "ChunkResult", "ValidationResult", "prepare", "run_chunk",
           "run_validation", "mujoco_levels", "reduced_levels", "reduced_runs", "reduced_at",
           "serves", "refine", "forms_agree", "ReducedRuns", "SERVE_SHARE", "kept_cases",
           "exit_code", "warm_up", "KEEP_WORST", "ApproachLevels", "performance_summary",
           "order_method"]

#: Candidates a chunk keeps per model pair (largest discrepancy of `rank_by`).
KEEP_WORST = 3


@dataclass
class ApproachLevels(CaseArrays):
    """RMS discrepancies behind the observed order, per case, for each order variable:
    `mujoco[v]` each MuJoCo level's against the redundant model extrapolated to zero
    step (cases x levels), `redundant[v]` that model's own error estimate (cases)."""

    mujoco: dict[str, np.ndarray]
    redundant: dict[str, np.ndarray]


@dataclass(frozen=True)
class Prepared:
    """What every chunk needs besides its cases (picklable): the design (None open loop),
    the observer design, the typical case, the order scales."""

    design: object
    observer: object
    typical: int
    scales: dict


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


def _no_progress(level: int):
    return None


def initial_states(config: SweepConfig, x: np.ndarray, model: str = "redundant") -> np.ndarray:
    """Redundant-form states of `model` from absolute initial values (rows x
    independent_names)."""
    m = config.mechanism
    n = m.n_independent
    return runs.assemble(m, config.params, x[:, :n], x[:, n:2 * n], x[:, 2 * n:], model=model)


def reported(config: SweepConfig, z0: np.ndarray, model: str = "redundant") -> np.ndarray:
    nm = runs.numeric_model(config.mechanism, model)
    return runs.columns_of(nm, z0[:, None, :], config.mechanism.parameter_vector(config.params),
                           False)[:, 0]


def mujoco_levels(config: SweepConfig, law, start: np.ndarray, progress_for=_no_progress,
                  levels: int | None = None, setups=None) -> list[Trajectories]:
    """MuJoCo (true parameters) on reported states `start` at every timestep level (or the
    first `levels`) of `setups` (default the sweep's); `progress_for(level)` gives each
    level's progress callback."""
    setups = config.mujoco_setups if setups is None else setups
    return [simulate_mujoco(config.mechanism, config.params, start,
                            duration=config.duration, sample_period=config.sample_period,
                            setup=setup, law=law, nthread=config.nthread,
                            progress=progress_for(k))
            for k, setup in enumerate(setups[:levels])]


def reduced_levels(config: SweepConfig, model: str, params, x: np.ndarray, law,
                   progress_for=_no_progress, levels: int = 2,
                   steps: tuple[float, ...] | None = None) -> list[Trajectories]:
    """Reduced model `model` with `params` from absolute initial values `x` at its two
    steps, h and h/2 (or the first `levels`, or `steps`). A case whose start already fails this
    model's check (a perturbed chute shorter than the start) has failed at t = 0: it is
    frozen there, so the case is flagged, not refused."""
    m = config.mechanism
    scheme = config.reduced_scheme(model)
    z0 = initial_states(replace(config, params=params), x, model)
    start = reported(replace(config, params=params), z0, model)
    off = runs.HealthCheck(m, params)(start) != ""
    out = []
    if steps is None:
        steps = (config.reduced_step, config.reduced_step / 2)[:levels]
    for k, h in enumerate(steps):
        tr = runs.simulate_reduced(m, model, params, z0, duration=config.duration,
                                   sample_period=config.sample_period, step=h, scheme=scheme,
                                   law=law, progress=progress_for(k))
        if off.any():
            reason = runs.HealthCheck(m, params)(start[off])
            tr.z[off] = tr.z[off, :1]
            tr.u[off] = tr.u[off, :1]
            tr.residual[off] = tr.residual[off, :1]
            tr.conditioning[off] = tr.conditioning[off, :1]
            if tr.checked_conditioning is not None:
                tr.checked_conditioning[off] = tr.conditioning[off, 0]
            tr.failure[off] = reason
            tr.failed_at[off] = 0.0
        out.append(tr)
    return out


#: The share of an allowance's measured part, Fs eps_mujoco + 2 eps, that a reduced
#: model's own 2 eps may take for a case to keep the model's first pair of steps:
#: metrology's test-uncertainty ratio of 4:1, the reference four times finer than what
#: it checks. The floor is left out: it guards the verdict where the estimates vanish,
#: and counted in, it would let the reference's error grow to a third of it whatever
#: MuJoCo's error (a discrepancy of the current at a fine MuJoCo step would then be the
#: reduced model's own).
SERVE_SHARE = 0.25


@dataclass
class ReducedRuns:
    """A reduced model on the cases of a chunk: its two levels (each case at the pair of
    steps it kept), the error estimate of the finer level (cases x samples x states)
    and the cases at ``(h, h/2)`` (refined, or all of them without a first pair)."""

    levels: list[Trajectories]
    error: np.ndarray
    refined: np.ndarray


#: The per-case fields of a Trajectories (first axis: cases; the last two may be None).
CASE_FIELDS = ("z", "u", "residual", "failure", "failed_at", "conditioning", "own_residual",
               "checked_conditioning")


def _per_case(tr: Trajectories, fn) -> Trajectories:
    """`tr` with `fn` applied to each of its per-case fields (None stays None)."""
    return replace(tr, **{f: None if getattr(tr, f) is None else fn(f, getattr(tr, f))
                          for f in CASE_FIELDS})


def _splice(base: Trajectories, rows: np.ndarray, other: Trajectories) -> Trajectories:
    """`base` with the cases `rows` (a mask) taken from `other` (those cases only)."""
    def put(name, a):
        a = a.copy()
        a[rows] = getattr(other, name)
        return a
    return _per_case(base, put)


def _rows(tr: Trajectories, rows: np.ndarray) -> Trajectories:
    """The cases `rows` (a mask) of `tr`."""
    return _per_case(tr, lambda name, a: a[rows])


def serves(config: SweepConfig, levels: list[Trajectories], error: np.ndarray,
           mj_err: np.ndarray, mj_running: np.ndarray) -> np.ndarray:
    """Per case: does a reduced model's own error estimate `error` serve the allowance of
    its verdict against MuJoCo (error estimate `mj_err`, running samples `mj_running`)?
    Its 2 eps may take at most :data:`SERVE_SHARE` of Fs eps_mujoco + 2 eps on every
    compared variable (or stay within a thousandth of the floor: round-off), and none of
    its levels may have failed (failure times are decided at the step)."""
    m = config.mechanism
    fs = safety_factor(config.levels)
    both = mj_running & running_samples(levels)
    ok = np.isnan(np.fmin.reduce([tr.failed_at for tr in levels]))
    for name, floor in m.compared.items():
        k = m.column[name]
        own = np.where(both, np.abs(error[:, :, k]), 0.0).max(axis=1)
        mj = np.where(both, np.abs(mj_err[:, :, k]), 0.0).max(axis=1)
        ok &= (2.0 * own <= SERVE_SHARE * (fs * mj + 2.0 * own)) | (own <= 1e-3 * floor)
    return ok


def reduced_runs(config: SweepConfig, model: str, params, x: np.ndarray, law,
                 mj_err: np.ndarray | None = None, mj_running: np.ndarray | None = None,
                 progress_for=_no_progress) -> ReducedRuns:
    """Reduced model `model` at steps chosen from its own error estimate against the
    allowance it serves: every case first at the cheaper pair
    :meth:`~harness.studies.config.SweepConfig.reduced_first_steps` ``(4h/3, h)``; a case
    whose estimate from it does not :func:`serves` MuJoCo's allowance (`mj_err`,
    `mj_running`: MuJoCo's error estimate and running samples on the same cases) is
    :func:`refine`-d to ``(h, h/2)``: the same runs, bit for bit, as without the first
    pair. Without MuJoCo's estimate, or without a first pair, every case runs at
    ``(h, h/2)``."""
    first = None if mj_err is None else config.reduced_first_steps(model)
    if first is not None and runs.runner(config.mechanism, model, params).stiffness(
            first[0]) > RK4_FIRST:
        first = None        # a perturbed model (power) stiffer than the true one
    if first is None:
        levels = reduced_levels(config, model, params, x, law, progress_for)
        return ReducedRuns(levels, self_error(levels, runs.REDUCED_ORDER),
                           np.ones(len(x), dtype=bool))
    levels = reduced_levels(config, model, params, x, law, progress_for, steps=first)
    ratio = first[0] / first[1]
    error = (levels[1].z - levels[0].z) / (ratio**runs.REDUCED_ORDER - 1.0)
    rr = ReducedRuns(levels, error, np.zeros(len(x), dtype=bool))
    return refine(config, model, params, x, law, rr,
                  ~serves(config, levels, error, mj_err, mj_running))


def refine(config: SweepConfig, model: str, params, x: np.ndarray, law, rr: ReducedRuns,
           cases: np.ndarray) -> ReducedRuns:
    """`rr` with the `cases` (a mask) not yet refined taken to ``(h, h/2)``: their run at
    h (the finer of the first pair) becomes the coarser level, and one run at h/2 the
    finer."""
    new = cases & ~rr.refined
    if not new.any():
        return rr
    h = config.reduced_step
    fine = reduced_levels(config, model, params, x[new], law, steps=(h / 2,))[0]
    h_run = _rows(rr.levels[1], new)
    error = rr.error.copy()
    error[new] = self_error([h_run, fine], runs.REDUCED_ORDER)
    return ReducedRuns([_splice(rr.levels[0], new, h_run), _splice(rr.levels[1], new, fine)],
                       error, rr.refined | new)


def forms_agree(config: SweepConfig, a: ReducedRuns, b: ReducedRuns) -> np.ndarray:
    """Per case: do two exact forms of the same physics (the redundant and the multiplier
    form) differ by no more than their error estimates allow, Fs (eps_a + eps_b) on every
    compared variable (Fs the two-level safety factor; a thousandth of the floor above
    round-off)? Where they do not, an estimate is too small: the form whose estimate is
    the less reliable (the multiplier form's, from the first pair) is refined."""
    m = config.mechanism
    fs = safety_factor(2)
    both = running_samples(a.levels) & running_samples(b.levels)
    ok = np.ones(len(both), dtype=bool)
    for name, floor in m.compared.items():
        k = m.column[name]

        def peak(v):
            return np.where(both, np.abs(v), 0.0).max(axis=1)
        d = peak(a.levels[-1].z[:, :, k] - b.levels[-1].z[:, :, k])
        ok &= d <= fs * (peak(a.error[:, :, k]) + peak(b.error[:, :, k])) + 1e-3 * floor
    return ok


def reduced_at(config: SweepConfig, model: str, params, x: np.ndarray, law,
               steps: np.ndarray) -> Trajectories:
    """Reduced model `model` once, each case at its own step ``steps[case]``."""
    out = None
    for h in np.unique(steps):
        rows = steps == h
        tr = reduced_levels(config, model, params, x[rows], law, steps=(float(h),))[0]
        if rows.all():
            return tr
        if out is None:     # every case's arrays, to be filled group by group
            out = _per_case(tr, lambda name, a: np.empty((len(x),) + a.shape[1:],
                                                         dtype=a.dtype))
        out = _splice(out, rows, tr)
    return out


def _outcomes(config: SweepConfig, tr: Trajectories, design) -> CaseOutcomes:
    m = config.mechanism
    spec = m.control
    band = dict(spec.settle) if spec is not None else None
    point = None if band is None else np.array([design.point.get(k, 0.0) for k in band])
    limits = None if design is None else (design.law.lo, design.law.hi)
    return case_outcomes(tr, band=band, columns=m.column, point=point, limits=limits)


def _compare(config: SweepConfig, a, b, oa: CaseOutcomes, ob: CaseOutcomes, ea, eb, fs,
             running, undecided) -> PairMetrics:
    m = config.mechanism
    pr = compare_pair(a.z, b.z, ea, eb, columns={v: m.column[v] for v in m.compared},
                      floors=m.compared, t=a.t, fs=fs, running=running,
                      fail_a=oa.failure_labels(), fail_b=ob.failure_labels(),
                      failed_at_a=oa.failed_at, failed_at_b=ob.failed_at, undecided=undecided)
    if m.control is not None:
        pr.disagree_on_convergence = ((oa.outcome == Outcome.CONVERGED.value)
                                      != (ob.outcome == Outcome.CONVERGED.value))
    return pr


def _laws(config: SweepConfig, prepared: Prepared, ids: np.ndarray):
    """(the law every model runs under, the full-state law): with observer feedback one
    observer per run (it resets at t = 0), its noise streams those of the cases `ids`."""
    state = config.law
    if config.feedback != "observer":
        return state, state
    from ..control import observer_law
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
    start = reported(config, initial_states(config, x))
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
    outcomes = {name: _outcomes(config, r[-1], design) for name, r in runs_.items()}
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
                fb: performance(tr, _outcomes(config, tr, design), lw.columns, lw.reference,
                                lw.u0, design.q_weights, design.r_weights)
                for fb, tr in (("observer", r[0]), ("state", sr))}
    if file_levels:
        # The error of the coarse (the file's own) level: x - x_0 = (x_1 - x_0) 2^p/(2^p - 1).
        p_file = file_setups[0].order
        errors["mujoco_file"] = ((file_levels[1].z - file_levels[0].z)
                                 * 2.0**p_file / (2.0**p_file - 1.0))
    running = {name: running_samples(r) for name, r in runs_.items()}
    pairs, envelopes = {}, {}
    for key in config.pair_keys:
        a, b = key.split("~")
        fs = safety_factor(config.levels) if a == "mujoco" else safety_factor(2)
        both = running[a] & running[b]
        # A case whose levels disagree on failing is decided by the step: never consistent.
        pairs[key] = _compare(config, runs_[a][-1], runs_[b][-1], outcomes[a], outcomes[b],
                              errors[a], errors[b], fs, both,
                              levels_disagree(runs_[a]) | levels_disagree(runs_[b]))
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
                for v in m.compared}
    # Candidates to keep: the chunk's worst per pair, and the run's typical case.
    if config.keep_all:
        keep = np.arange(len(ids))
    else:
        keep = set()
        for pr in pairs.values():
            keep.update(np.argsort(-pr.variables[m.worst_by].max, kind="stable")[:KEEP_WORST]
                        .tolist())
        keep.update(np.flatnonzero(np.asarray(ids) == prepared.typical).tolist())
        keep = np.array(sorted(keep), dtype=int)
    kept = {int(ids[c]): {name: {"t": t, "z": r[-1].z[c], "u": r[-1].u[c],
                                 "residual": r[-1].residual[c]}
                          for name, r in runs_.items()} for c in keep}
    return ChunkResult(ids=np.asarray(ids), initial=start, outcomes=outcomes, pairs=pairs,
                       envelopes=envelopes, orders=orders, rms_levels=rms_levels, kept=kept,
                       t=t, timings=timings, performance=perf, level_errors=level_errors,
                       refined=refined)


def compile_reduced(config: SweepConfig, prepared: Prepared, name: str, progress=None,
                    attempt: int = 0) -> str:
    """One control period of reduced model `name` on one case: in the worker this runs
    on, it compiles that model's kernel (first run) or loads it from numba's cache."""
    short = replace(config, duration=config.period, sample_period=config.period)
    x = np.concatenate(config.nominal)[None, :]
    x = x[:, _independent_columns(config)]
    reduced_levels(short, name, config.params, x, config.law, levels=1)
    return name


def _independent_columns(config: SweepConfig) -> list[int]:
    m = config.mechanism
    return [m.column[n] for n in m.independent_names]


def warm_up(executor, config: SweepConfig, prepared: Prepared, models=None) -> bool:
    """Before a sweep on a pool of workers: compile the reduced models' kernels (of
    `models`, default all of the config's) one per task, and wait. On a first run the
    workers then share the compile work (numba's on-disk cache hands each kernel to the
    others) instead of every worker compiling every kernel at once; with warm caches it
    only loads them. Says so when it compiles. Returns False when a worker died and
    broke the pool (the caller respawns it); any other failure is left to the sweep."""
    models = [m for m in (config.reduced_models if models is None else models) if m != "mujoco"]
    if executor is None or not models:
        return True
    cold = [m for m in models
            if not runs.runner(config.mechanism, m, config.params).kernel_compiled()]
    if cold:
        print(f"harness: compiling the reduced models' kernels ({', '.join(cold)}; numba, "
              "first run on this machine, shared among the workers)", file=sys.stderr,
              flush=True)
    try:
        for f in [executor.submit(compile_reduced, config, prepared, m) for m in models]:
            f.result()
    except BrokenExecutor:
        return False
    except Exception:
        pass
    return True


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

    @property
    def finished(self) -> np.ndarray:
        return np.flatnonzero(self.done)

    @property
    def typical(self) -> int:
        return self.prepared.typical

    @property
    def design(self):
        return self.prepared.design


def prepare(config: SweepConfig) -> tuple[Prepared, np.ndarray, np.ndarray]:
    """Design the controller and lay out the cases (no simulation yet): the prepared
    record, the deviations (cases x region axes, or of the CSV's rows from the nominal
    state) and the absolute initial values (cases x independent_names)."""
    m = config.mechanism
    q, qd, xa = config.nominal
    base = np.concatenate([q, qd, xa])[_independent_columns(config)]
    axes = config.region
    if config.ics is not None:
        x = np.asarray(config.ics, dtype=float)
        deviations = x[:, [m.independent_names.index(m.variable(a.name).name) for a in axes]] \
            - base[[m.independent_names.index(m.variable(a.name).name) for a in axes]]
        scale = np.maximum(np.ptp(deviations, 0), 1e-12)
    else:
        region = sweep.Region(tuple(a.half_width for a in axes),
                              below=tuple(a.low for a in axes)
                              if any(a.below is not None for a in axes) else None)
        deviations = sweep.sample(region, config.cases, config.sampler, config.seed)
        x = np.tile(base, (len(deviations), 1))
        for k, axis in enumerate(axes):
            col = m.independent_names.index(m.variable(axis.name).name)
            x[:, col] = base[col] + deviations[:, k]
        scale = np.asarray(region.half_widths)
    # The typical case: the median distance from the nominal state, in units of the
    # region (known before any run, so the choice does not depend on the chunking).
    norm = np.linalg.norm(deviations / scale, axis=1)
    typical = int(np.argsort(norm, kind="stable")[(len(norm) - 1) // 2])
    observer = None
    if config.feedback == "observer":
        from ..control import observer_design
        observer = observer_design(m, config.design, config.sensor_model, config.observer)
    prepared = Prepared(design=config.design, observer=observer, typical=typical,
                        scales=m.order_scales_for(config.params, axes))
    return prepared, deviations, x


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
                del rows[KEEP_WORST:]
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


def kept_cases(result: ValidationResult) -> dict[str, list[int]]:
    """The cases a run keeps: the worst few per MuJoCo pair, and one typical case."""
    if result.config.keep_all:
        return {"all": sorted(result.kept)}
    out = {}
    candidates = np.array(sorted(result.kept), dtype=int)
    worst_by = result.config.mechanism.worst_by
    for key, pr in result.pairs.items():
        vals = pr.variables[worst_by].max[candidates]
        out[f"worst {key}"] = candidates[np.argsort(-vals, kind="stable")[:KEEP_WORST]].tolist()
    if result.typical in result.kept:
        out["typical"] = [int(result.typical)]
    return out


def performance_summary(result: ValidationResult) -> dict:
    """Per model, output against full-state feedback over the finished cases: region of
    attraction share (converged), medians of settling time, overshoot, effort, LQ cost,
    and the median per-case ratio of the LQ costs (observer / full state)."""
    idx = result.finished
    out = {}

    def med(values):
        # Cases that failed (NaN states) have no cost: medians over the others.
        values = values[np.isfinite(values)]
        return float(np.median(values)) if values.size else None
    for name, by_fb in result.performance.items():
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


def outcome_warnings(result: ValidationResult) -> list[str]:
    """What the run's outcomes say about the verdicts: cases that came near a singularity
    of the constraints (condition (3)), reduced runs that drifted off them."""
    out = []
    idx = result.finished                     # the finished cases' ids
    m = result.config.mechanism
    for kind, what in ((Outcome.NEAR_SINGULAR.value,
                        f"came near a singularity of the constraints (condition (3), "
                        f"sigma_min/sigma_max of dF/dq_d below {m.singular_bound:g}): there "
                        "the dependent coordinates are not functions of the independent "
                        "ones, and no model's verdict is a statement about the mechanism"),
                       (Outcome.DRIFTED.value,
                        "drifted off the constraints beyond the tolerance (a reduced "
                        "model's own |F(q)|): refine --reduced-step")):
        hits = {name: np.flatnonzero(o.outcome[idx] == kind)
                for name, o in result.outcomes.items()}
        hits = {k: v for k, v in hits.items() if v.size}
        if hits:
            first = min(int(v[0]) for v in hits.values())
            counts = ", ".join(f"{k} {v.size}" for k, v in hits.items())
            out.append(f"cases {what} ({counts} cases; the first is case {int(idx[first])})")
    ended = {name: np.flatnonzero(np.isin(o.outcome[idx], m.outside_model))
             for name, o in result.outcomes.items()} if m.outside_model else {}
    ended = {k: v for k, v in ended.items() if v.size}
    if ended:
        counts = ", ".join(f"{k} {v.size}" for k, v in ended.items())
        out.append(f"cases reached what the derived model does not describe "
                   f"({'/'.join(m.outside_model)}; {counts} cases): their verdicts hold up "
                   "to that moment only; case_health.csv names the element and the time")
    return out


def exit_code(result: ValidationResult) -> int:
    key = "mujoco~redundant"
    if key not in result.pairs:
        return 0
    return 0 if np.all(result.pairs[key].agrees()[result.finished]) else 1
