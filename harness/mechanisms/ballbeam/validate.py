r"""`harness validate`: MuJoCo against the reduced models over a region of initial states.

Every case runs under the same LQR law, control period (zero-order hold) and
voltage limit on every model. Numerical error is measured, not assumed:

* MuJoCo runs at ``dt, dt/2, ...`` (``levels``). With integration of order p,
  :math:`x_h = x_0 + C h^p + O(h^{p+1})`, so :math:`\varepsilon = (x_{h/2} - x_h)/(2^p - 1)`
  estimates the error of the finest run and :math:`x_{h/2} + \varepsilon` is the
  Richardson extrapolation to zero timestep, with p the setup's nominal order
  (2 for the default ``rk4-current`` plant, whose soft loop constraint is
  O(dt^2); 1 for the legacy ``dcmotor-euler``). The observed order is reported:
  from three or more levels, MuJoCo's own; from two, the rate at which MuJoCo
  approaches the redundant reduced model (extrapolated to zero step itself).
* Each reduced model runs at two steps, ``h`` and ``h/2`` (classical RK4 while
  ``h`` is within RK4's accurate range on the armature pole, ETDRK4 beyond it;
  order 4 either way: :meth:`reduced_model.stand.StandModel.integrator_for`), and
  its error is estimated the same way. The extrapolated discrepancy of a pair
  compares both sides extrapolated to zero step.
* ``perturb`` gives the reduced models (only) a modified parameter set: an
  injected model error, to measure what the verdict can see (``harness power``).

Verdict of a model pair, per case: ``consistent`` when, for each of r, theta,
alpha and i, the largest raw discrepancy over the horizon is within the allowance

.. math:: F_s \max_t|\varepsilon_{mj}| + 2\max_t|\varepsilon_{red}| + \tau_v ,

Roache's grid-convergence index with safety factor :math:`F_s = 3` for a
two-level study (1.25 with three or more levels); :data:`FLOORS` are far below
what the error estimates leave (see the comment at FLOORS in the declaration,
:mod:`harness.mechanisms.ballbeam`). ``differs`` otherwise.
With the legacy dcmotor the safety factor matters most: with dt >> La/Ra (69 us
for the Quanser figures) each voltage step's current transient is applied as
its end-of-step value, an error that does not scale with dt until dt < La/Ra.

Outcomes per model: ``converged``, ``unsettled`` (healthy and approaching,
not yet within the band at the horizon), and the failures ``diverged`` (no
closer to the equilibrium than at the start), ``left_beam``, ``nan``,
``mujoco_warning``. A failed case is frozen at its failure, so a pair is
compared over the samples before the first failure of either side (any level):
when both sides fail the same way, their trajectories up to it decide between
``consistent`` and ``differs`` (two models agreeing on the way to the same
failure are consistent, if the failures come within a sample period of each
other; farther apart they differ); ``same_failure`` is left for a failure by the
first sample, when there is nothing to compare. When one side fails, the verdict
is that failure.

The sweep runs in chunks of cases (:func:`run_chunk`, one MuJoCo batch and one
batch per reduced model each), on any ``concurrent.futures.Executor``. A chunk
returns small per-case metrics and the trajectories of its own candidates for
keeping (its worst cases per pair, and the run's typical case if it holds it);
the sweep keeps only the running global worst of them in memory. Results do not depend on the executor or the chunking:
every per-case computation is row-wise and bit-reproducible.
"""

from __future__ import annotations

import enum
import sys
import time
from concurrent.futures import BrokenExecutor, Executor, Future
from dataclasses import dataclass, field, replace

import numpy as np

from reduced_model.estimation import SensorModel
from reduced_model.params import StandParameters
from reduced_model.stand import StandModel, StandTrajectories, assemble_states
from reduced_model.stand_control import LQRController, StandEquilibrium, design
from reduced_model.stand_observer import ObserverController, ObserverDesign, design_observer

from ... import sweep
from ...comparison import (CaseArrays, PairMetrics, chunks, compare_pair, concatenate,
                           levels_disagree, observed_orders, running_samples, safety_factor,
                           scatter, self_error)
from . import FLOORS, initial_states, order_scales
from .mujoco_model import DEFAULT_PLANT, NOMINAL_ORDER, PLANTS, SimOptions
from .perturb import Perturbation
from .plant import simulate_mujoco

__all__ = ["ValidateConfig", "ValidationResult", "run_validation", "run_chunk", "COMPARED",
           "FLOORS", "MODEL_NAMES", "Outcome", "CaseOutcomes", "Performance", "ApproachLevels",
           "pair_summary", "exit_code"]

MODEL_NAMES = ("mujoco", "redundant", "multipliers", "linearized")
#: Compared variables: name -> index in the paper-order state.
COMPARED = {"r": 0, "theta": 2, "alpha": 5, "i": 4}
#: Convergence: every deviation within these at the end of the horizon
#: (r - r0 [m], r_dot [m/s], theta - theta_eq [rad], theta_dot [rad/s], i - i0 [A]).
CONVERGED_WITHIN = np.array([2e-3, 2e-2, 4e-2, 0.5, 0.1])
REDUCED_ORDER = 4


class Outcome(str, enum.Enum):
    """A closed-loop run's end, per case and model."""

    CONVERGED = "converged"        # within CONVERGED_WITHIN of the equilibrium at the end
    UNSETTLED = "unsettled"        # healthy and closer than at the start, not yet within
    DIVERGED = "diverged"          # no closer to the equilibrium than at the start
    LEFT_BEAM = "left_beam"
    NAN = "nan"
    MUJOCO_WARNING = "mujoco_warning"


FAILURES = tuple(o.value for o in (Outcome.DIVERGED, Outcome.LEFT_BEAM, Outcome.NAN,
                                   Outcome.MUJOCO_WARNING))
#: Candidates a chunk keeps per model pair (largest theta discrepancy).
KEEP_WORST = 3


@dataclass(frozen=True)
class ValidateConfig(sweep.LevelsAndPairs):
    params: StandParameters
    params_label: str
    equilibrium: str = "zero"
    r0: float | None = None
    q: tuple | None = None
    r: float | None = None
    cases: int = 128
    sampler: str = "sobol"
    seed: int = 0
    ics: np.ndarray | None = None          # absolute (r, rdot, theta, thetadot, i), from CSV
    ics_label: str | None = None
    duration: float = 2.0
    dt: float = PLANTS[DEFAULT_PLANT].dt
    levels: int = 2
    control_period: float = 1e-3
    sample_period: float = 5e-3
    reduced_step: float = PLANTS[DEFAULT_PLANT].reduced_step
    models: tuple = MODEL_NAMES
    ball: str = "paper"
    integrator: str = PLANTS[DEFAULT_PLANT].integrator
    nthread: int = 1
    chunk_size: int = 128
    keep_all: bool = False
    plant: str = DEFAULT_PLANT
    motor: str = PLANTS[DEFAULT_PLANT].motor
    perturb: Perturbation = Perturbation()
    #: "state": the LQR reads the full state; "observer": it reads an observer's estimate
    #: from the sensors of `sensor_model` (see reduced_model.stand_observer).
    feedback: str = "state"
    sensor_model: SensorModel | None = None
    observer: str = "kalman"

    def __post_init__(self):
        if self.feedback not in ("state", "observer"):
            raise ValueError(f"feedback={self.feedback!r}: valid values state, observer")
        if self.feedback == "observer" and self.sensor_model is None:
            raise ValueError("feedback='observer' needs a sensor_model")

    @property
    def reduced_params(self) -> StandParameters:
        """The reduced models' parameters: the true ones with the injected error, if any."""
        return self.perturb.apply(self.params)

    @property
    def sim_options(self) -> list[SimOptions]:
        sensors = {}
        if self.feedback == "observer":
            sensors = {"sensor_delay": self.sensor_model.delay,
                       "sensor_noise": tuple(self.sensor_model.noise.items())}
        return [SimOptions(timestep=dt, integrator=self.integrator, ball=self.ball,
                           motor=self.motor, **sensors) for dt in self.mujoco_timesteps]

    def as_dict(self) -> dict:
        """The configuration as reported (independent of executor and chunking)."""
        return {"params": self.params_label, "equilibrium": self.equilibrium, "r0": self.r0,
                "q": None if self.q is None else list(self.q), "r": self.r,
                "cases": int(self.cases), "sampler": self.sampler if self.ics is None else "csv",
                "seed": self.seed, "ics": self.ics_label, "duration": self.duration,
                "dt": self.dt, "levels": self.levels, "mujoco_timesteps": self.mujoco_timesteps,
                "control_period": self.control_period, "sample_period": self.sample_period,
                "reduced_steps": [self.reduced_step, self.reduced_step / 2],
                "models": list(self.models), "ball": self.ball, "integrator": self.integrator,
                "plant": self.plant, "motor": self.motor, "perturb": self.perturb.as_dict(),
                "feedback": self.feedback,
                **({"observer": self.observer, "sensors": self.sensor_model.as_dict()}
                   if self.feedback == "observer" else {})}


# ----------------------------------------------------------------------------- one chunk
@dataclass
class CaseOutcomes(CaseArrays):
    """How each case of one model's run ends (see :class:`Outcome`)."""

    outcome: np.ndarray          # object array of Outcome values
    final_distance: np.ndarray   # max_k |x_k - x_eq,k| / CONVERGED_WITHIN_k at the horizon
    settling_time: np.ndarray    # s; NaN unless converged
    saturated: np.ndarray        # the voltage reached its limit
    max_residual: np.ndarray     # max_t |F(q)|
    failed_at: np.ndarray        # s; NaN when healthy

    def failure_labels(self) -> np.ndarray:
        """The failure per case ('' when none), as the verdict rules take it."""
        return np.where(np.isin(self.outcome, FAILURES), self.outcome, "").astype(object)


def _outcome(tr: StandTrajectories, eq_state: np.ndarray, params: StandParameters
             ) -> CaseOutcomes:
    """Per case: converged (within CONVERGED_WITHIN at the end), unsettled (healthy,
    closer than at the start but not yet within), or a failure: diverged (no closer
    than at the start), left_beam, nan, mujoco_warning."""
    z = tr.z
    dev = np.abs(z[:, :, :5] - eq_state[None, None, :5]) / CONVERGED_WITHIN
    dist = dev.max(axis=2)                         # cases x samples
    final = dist[:, -1]
    healthy = np.where(final <= 1.0, Outcome.CONVERGED.value,
                       np.where(final < dist[:, 0], Outcome.UNSETTLED.value,
                                Outcome.DIVERGED.value))
    outcome = np.where(tr.failure != "", tr.failure, healthy).astype(object)
    outcome = np.array([o.split(":")[0] for o in outcome], dtype=object)
    inside = dist <= 1.0
    # Settling: the first sample after which the state stays within the band.
    tail_ok = np.flip(np.logical_and.accumulate(np.flip(inside, axis=1), axis=1), axis=1)
    first = np.argmax(tail_ok, axis=1)
    settled = tail_ok[np.arange(len(first)), first]
    settling = np.where(settled & (outcome == Outcome.CONVERGED.value), tr.t[first], np.nan)
    saturated = np.any(np.abs(tr.e) >= params.voltage_limit * (1 - 1e-12), axis=1)
    return CaseOutcomes(outcome=outcome, final_distance=final, settling_time=settling,
                        saturated=saturated, max_residual=np.nanmax(np.abs(tr.residual), axis=1),
                        failed_at=tr.failed_at)


def _compare(za, zb, a_err, b_err, oa: CaseOutcomes, ob: CaseOutcomes, t, fs, running,
             undecided=None) -> PairMetrics:
    """Pair (a, b) from their finest trajectories, error estimates and outcomes, over
    the samples where both are `running` (cases x samples): the shared rules
    (:func:`harness.comparison.compare_pair`) on COMPARED with FLOORS, and where the
    two disagree on convergence."""
    pr = compare_pair(za, zb, a_err, b_err, columns=COMPARED, floors=FLOORS, t=t, fs=fs,
                      running=running, fail_a=oa.failure_labels(), fail_b=ob.failure_labels(),
                      failed_at_a=oa.failed_at, failed_at_b=ob.failed_at, undecided=undecided)
    pr.disagree_on_convergence = ((oa.outcome == Outcome.CONVERGED.value)
                                  != (ob.outcome == Outcome.CONVERGED.value))
    return pr


def _observed_orders(config: ValidateConfig, mj_runs, ref_z, region_r, running) -> np.ndarray:
    """MuJoCo's observed order per case (:func:`harness.comparison.observed_orders`) on
    the declaration's variables and scales (:func:`harness.mechanisms.ballbeam.order_scales`)
    for the region's reach `region_r` in r."""
    scales = order_scales(config.params, region_r)
    return observed_orders([r.z for r in mj_runs], ref_z, [COMPARED[v] for v in scales],
                           np.array(list(scales.values())), running)


def order_method(levels: int) -> str:
    if levels >= 3:
        return "MuJoCo's own levels: log2(|x_h - x_h/2| / |x_h/2 - x_h/4|)"
    return ("approach to the redundant model extrapolated to zero step: "
            "log2(|x_h - x_red| / |x_h/2 - x_red|)")


@dataclass(frozen=True)
class Design:
    """What every chunk needs from the control design (picklable)."""

    equilibrium: StandEquilibrium
    K: np.ndarray
    region_r: float
    typical: int = 0
    observer: ObserverDesign | None = None
    q_weights: np.ndarray | None = None
    r_weight: float = 0.0


def _no_progress(level: int):
    return None


def mujoco_levels(config: ValidateConfig, controller, initial: np.ndarray,
                  progress_for=_no_progress, levels: int | None = None
                  ) -> list[StandTrajectories]:
    """MuJoCo (true parameters) on `initial` (batch x 6) at every timestep level (or
    the first `levels`); `progress_for(level)` gives each level's progress callback."""
    options = config.sim_options[:levels]
    return [simulate_mujoco(config.params, initial, controller, duration=config.duration,
                            control_period=config.control_period,
                            sample_period=config.sample_period, options=o,
                            nthread=config.nthread, progress=progress_for(k))
            for k, o in enumerate(options)]


def reduced_levels(config: ValidateConfig, name: str, params: StandParameters, x5: np.ndarray,
                   controller, progress_for=_no_progress, levels: int = 2
                   ) -> list[StandTrajectories]:
    """A reduced model with `params` on `x5` (batch x 5) at its two steps, h and h/2
    (or the first `levels` of them)."""
    substeps = int(round(config.control_period / config.reduced_step))
    model = StandModel(name, params, ball=config.ball)
    # A perturbed chute (`--perturb L*0.9`) can be shorter than a case's start: that
    # model has lost the ball at t = 0. It runs from the chute's end and is then
    # frozen at its true start, failed at t = 0 (so the case is flagged, not refused).
    off = (x5[:, 0] < 0) | (x5[:, 0] > params.L)
    z0 = model.assemble(np.where(off[:, None] & (np.arange(5) == 0),
                                 np.clip(x5, 0.0, params.L), x5))
    scheme = reduced_scheme(config, name, model)
    runs = [model.simulate(z0, controller, duration=config.duration,
                           control_period=config.control_period, substeps=sub,
                           sample_period=config.sample_period, progress=progress_for(k),
                           integrator=scheme)
            for k, sub in enumerate((substeps, 2 * substeps)[:levels])]
    if off.any():
        for tr in runs:
            tr.z[off] = tr.z[off, :1]
            tr.z[off, :, 0] = x5[off, 0, None]
            tr.e[off] = tr.e[off, :1]
            tr.residual[off] = tr.residual[off, :1]
            tr.failure[off] = "left_beam"
            tr.failed_at[off] = 0.0
    return runs


def compile_reduced(config: ValidateConfig, design_: Design, name: str) -> str:
    """One sample period of reduced model `name` on one case: in the worker this runs
    on, it compiles that model's kernel (first run) or loads it from numba's cache."""
    controller = LQRController(design_.equilibrium, design_.K, config.params.voltage_limit)
    short = replace(config, duration=config.sample_period)
    reduced_levels(short, name, config.params, design_.equilibrium.state[None, :5], controller,
                   levels=1)
    return name


def warm_up(executor, config: ValidateConfig, design_: Design, models=None) -> bool:
    """Before a sweep on a pool of workers: compile the reduced models' kernels (of
    `models`, default all of the config's) one per task, and wait. On a first run the
    workers then share the compile work (numba's on-disk cache hands each kernel to
    the others) instead of every worker compiling every kernel at once; with warm
    caches it only loads them. Says so when it compiles. Returns False when a worker
    died and broke the pool (the caller respawns it); any other failure is left to the
    sweep, whose chunks meet it again with their retries."""
    models = [m for m in (config.reduced_models if models is None else models) if m != "mujoco"]
    if executor is None or not models:
        return True
    cold = [m for m in models
            if not StandModel(m, config.params, ball=config.ball).kernel_compiled()]
    if cold:
        print(f"harness: compiling the reduced models' kernels ({', '.join(cold)}; numba, "
              "first run on this machine, shared among the workers)", file=sys.stderr,
              flush=True)
    try:
        for f in [executor.submit(compile_reduced, config, design_, m) for m in models]:
            f.result()
    except BrokenExecutor:
        return False
    except Exception:
        pass
    return True


@dataclass
class Performance(CaseArrays):
    """A closed loop's performance per case (see :func:`_performance`)."""

    lq_cost: np.ndarray
    effort: np.ndarray           # V^2 s
    overshoot: np.ndarray        # m
    converged: np.ndarray
    settling_time: np.ndarray    # s


@dataclass
class ApproachLevels(CaseArrays):
    """RMS discrepancies behind the observed order, per case, for r, theta, alpha:
    `mujoco[v]` each MuJoCo level's against the redundant model extrapolated to zero
    step (cases x levels), `redundant[v]` that model's own error estimate (cases)."""

    mujoco: dict[str, np.ndarray]
    redundant: dict[str, np.ndarray]


def _performance(tr: StandTrajectories, outcome: CaseOutcomes, eq: StandEquilibrium,
                 q_weights: np.ndarray, r_weight: float) -> Performance:
    """Per case: LQ cost, control effort and overshoot of a run (coarsest level).

    LQ cost: the design's own x^T W_x x + W_u (e - e0)^2 integrated over the horizon
    by the trapezoidal rule on the comparison samples (x the five controlled
    deviations; the voltage as held from each sample, so between samples the noisy
    law's other periods are not counted: a sampled estimate of the integral, the
    same for both feedbacks). Effort: the same for (e - e0)^2, V^2 s. Overshoot: how
    far the ball passes beyond r0 on the side opposite its first deviation, m (0
    when it never does).
    """
    dx = tr.z[:, :, :5] - eq.state[None, None, :5]
    du = tr.e - eq.e
    running = np.einsum("bsk,k->bs", dx * dx, q_weights) + r_weight * du * du
    cost = np.trapezoid(running, tr.t, axis=1)
    effort = np.trapezoid(du * du, tr.t, axis=1)
    dr = dx[:, :, 0]
    moved = np.abs(dr) > 0
    first = np.argmax(moved, axis=1)                 # the first sample off r0
    side = np.sign(dr[np.arange(len(dr)), first])
    overshoot = np.maximum(0.0, np.max(-side[:, None] * dr, axis=1))
    return Performance(lq_cost=cost, effort=effort, overshoot=overshoot,
                       converged=outcome.outcome == Outcome.CONVERGED.value,
                       settling_time=outcome.settling_time)


def mujoco_error(config: ValidateConfig, runs: list[StandTrajectories]) -> np.ndarray:
    return self_error(runs, NOMINAL_ORDER[config.integrator])


#: Beyond this h * max|c| classical RK4 is close to its stability limit (2.785 on the
#: negative real axis): a perturbed model there runs ETDRK4 whatever the true one uses.
RK4_UNSTABLE = 2.5


def reduced_scheme(config: ValidateConfig, name: str, model: StandModel) -> str:
    """The scheme of reduced model `name` (built as `model`, maybe perturbed) at both of
    its steps: one scheme for both, or Richardson is meaningless, chosen at the coarse
    step from the true stand, so that an injected model error does not switch it (and
    the allowance with it) mid-study; ETDRK4 only when the perturbed model would take
    RK4 near its stability limit."""
    scheme = StandModel(name, config.params, ball=config.ball).integrator_for(config.reduced_step)
    if scheme == "rk4" and model.stiffness(config.reduced_step) > RK4_UNSTABLE:
        scheme = "etdrk4"
    return scheme


def reduced_integrators(config: ValidateConfig) -> dict[str, str]:
    """Model -> the scheme its two steps use ("rk4" or "etdrk4"), as reported."""
    return {m: reduced_scheme(config, m, StandModel(m, config.reduced_params, ball=config.ball))
            for m in config.reduced_models}


def reduced_error(runs: list[StandTrajectories]) -> np.ndarray:
    return self_error(runs, REDUCED_ORDER)


def run_chunk(config: ValidateConfig, design_: Design, ids: np.ndarray, x5: np.ndarray,
              progress=None, attempt: int = 0) -> dict:
    """Every model on the cases `ids` (initial states `x5`, absolute); metrics and candidates.

    Runs in a worker process under an executor, or inline. `progress(fraction)`
    is told how far the chunk is. `attempt` numbers resubmissions: it changes
    nothing in the result, but gives a retried task a key of its own (Dask
    caches a failed task under its arguments).
    """
    p = config.params
    eq = design_.equilibrium
    full_state = LQRController(eq, design_.K, p.voltage_limit)
    if config.feedback == "observer":
        # One observer per model run (it resets at t = 0); its noise streams are
        # those of the cases `ids`, whatever chunk they run in.
        controller = ObserverController(p, eq, design_.K, design_.observer, ids,
                                        config.duration, ball=config.ball)
    else:
        controller = full_state
    initial = assemble_states(p, x5)
    # Relative cost of each stage, by steps taken: MuJoCo's levels double, and so do
    # the reduced models' (whose step is a fraction `share` of MuJoCo's cost).
    mj_cost = [2.0**k for k in range(config.levels)]
    share = 0.08     # measured: one reduced model costs ~7 % of MuJoCo's two levels
    # Output feedback adds one full-state run per model (MuJoCo at its coarse level).
    reference = (mj_cost[0] + share * len(config.reduced_models)
                 if config.feedback == "observer" else 0.0)
    total = sum(mj_cost) + 3.0 * share * len(config.reduced_models) + reference

    def stage(start, weight):
        return None if progress is None else (lambda f: progress((start + weight * f) / total))

    timings = {}
    t0 = time.perf_counter()
    runs = {"mujoco": mujoco_levels(config, controller, initial,
                                    lambda k: stage(sum(mj_cost[:k]), mj_cost[k]))}
    timings["mujoco"] = time.perf_counter() - t0
    reduced_params = config.reduced_params
    for j, name in enumerate(config.reduced_models):
        t0 = time.perf_counter()
        start = sum(mj_cost) + 3.0 * share * j
        runs[name] = reduced_levels(config, name, reduced_params, x5, controller,
                                    lambda k, s=start: stage(s + share * k, share * (k + 1)))
        timings[name] = time.perf_counter() - t0
    t = runs["mujoco"][-1].t
    outcomes = {name: _outcome(r[-1], eq.state, p) for name, r in runs.items()}
    performance = {}
    if config.feedback == "observer":
        # The same cases under full-state feedback, each model at its coarsest level,
        # for the cost of reading fewer sensors.
        t0 = time.perf_counter()
        start = sum(mj_cost) + 3.0 * share * len(config.reduced_models)
        state_runs = {"mujoco": mujoco_levels(config, full_state, initial,
                                              lambda k: stage(start, mj_cost[0]), levels=1)[0]}
        for j, name in enumerate(config.reduced_models):
            state_runs[name] = reduced_levels(
                config, name, reduced_params, x5, full_state,
                lambda k, s=start + mj_cost[0] + share * j: stage(s, share), levels=1)[0]
        timings["full_state_reference"] = time.perf_counter() - t0
        for name, r in runs.items():
            sr = state_runs[name]
            performance[name] = {
                "observer": _performance(r[0], _outcome(r[0], eq.state, p), eq,
                                         design_.q_weights, design_.r_weight),
                "state": _performance(sr, _outcome(sr, eq.state, p), eq, design_.q_weights,
                                      design_.r_weight)}
    errors = {"mujoco": mujoco_error(config, runs["mujoco"])}
    errors.update({m: reduced_error(runs[m]) for m in config.reduced_models})
    running = {name: running_samples(r) for name, r in runs.items()}
    pairs, envelopes = {}, {}
    for key in config.pair_keys:
        a, b = key.split("~")
        fs = safety_factor(config.levels) if a == "mujoco" else safety_factor(2)
        both = running[a] & running[b]
        # A case whose levels disagree on failing is decided by the step: never consistent.
        pairs[key] = _compare(runs[a][-1].z, runs[b][-1].z, errors[a], errors[b],
                              outcomes[a], outcomes[b], t, fs, both,
                              undecided=levels_disagree(runs[a]) | levels_disagree(runs[b]))
        d = np.where(both[:, :, None], np.abs(runs[a][-1].z - runs[b][-1].z), 0.0)
        envelopes[key] = {"max": d.max(axis=0), "sum": d.sum(axis=0), "count": both.sum(axis=0)}
    mj_err = np.where(running["mujoco"][:, :, None], np.abs(errors["mujoco"]), 0.0)
    envelopes["mujoco_numerical_error"] = {"max": mj_err.max(axis=0), "sum": mj_err.sum(axis=0),
                                           "count": running["mujoco"].sum(axis=0)}
    orders = rms_levels = None
    if "redundant" in runs:
        ref = runs["redundant"][-1].z
        both = running["mujoco"] & running["redundant"]
        orders = _observed_orders(config, runs["mujoco"], ref + errors["redundant"],
                                  design_.region_r, both)
        def rms(dz):
            return np.sqrt(np.sum(np.where(both, dz, 0.0) ** 2, axis=1)
                           / np.maximum(both.sum(axis=1), 1))
        rms_levels = ApproachLevels(mujoco={}, redundant={})
        red = runs["redundant"]
        for name in ("r", "theta", "alpha"):
            k = COMPARED[name]
            rms_levels.mujoco[name] = np.array(
                [rms(r.z[:, :, k] - ref[:, :, k]) for r in runs["mujoco"]]).T  # cases x levels
            rms_levels.redundant[name] = rms(red[-1].z[:, :, k] - red[-2].z[:, :, k]) / 15.0
    # Candidates to keep: the chunk's worst per pair, and the run's typical case.
    if config.keep_all:
        keep = np.arange(len(ids))
    else:
        keep = set()
        for key, pr in pairs.items():
            keep.update(np.argsort(-pr.variables["theta"].max, kind="stable")[:KEEP_WORST]
                        .tolist())
        keep.update(np.flatnonzero(np.asarray(ids) == design_.typical).tolist())
        keep = np.array(sorted(keep))
    kept = {int(ids[c]): {name: {"t": t, "z": r[-1].z[c], "e": r[-1].e[c],
                                 "residual": r[-1].residual[c]}
                          for name, r in runs.items()} for c in keep}
    return {"ids": np.asarray(ids), "initial": initial, "outcomes": outcomes, "pairs": pairs,
            "envelopes": envelopes, "orders": orders, "rms_levels": rms_levels, "kept": kept,
            "t": t, "timings": timings, "performance": performance}


# ----------------------------------------------------------------------------- the sweep
@dataclass
class ValidationResult:
    config: ValidateConfig
    equilibrium: StandEquilibrium
    K: np.ndarray
    region: sweep.Region | None
    deviations: np.ndarray                       # cases x 5
    initial: np.ndarray | None = None            # cases x 6 (exact-constraint assembly)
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
    typical: int = 0
    timings: dict = field(default_factory=dict)
    observer: ObserverDesign | None = None
    performance: dict[str, dict[str, Performance]] = field(default_factory=dict)  # model, feedback
    q_weights: np.ndarray | None = None          # the LQR's weights (for the LQ cost)
    r_weight: float = 0.0

    @property
    def finished(self) -> np.ndarray:
        return np.flatnonzero(self.done)


def prepare(config: ValidateConfig) -> ValidationResult:
    """Design the controller and lay out the cases (no simulation yet)."""
    p = config.params
    eq, des = design(p, config.equilibrium, config.r0,
                     q_weights=None if config.q is None else np.asarray(config.q),
                     r_weight=config.r, ball=config.ball)
    if config.ics is not None:
        deviations = np.asarray(config.ics, dtype=float) - eq.state[:5]
        region = None
    else:
        region = initial_states.default_region(p, eq.r)
        deviations = sweep.sample(region, config.cases, config.sampler, config.seed)
    # The typical case: the median distance from the equilibrium, in units of the
    # region (known before any run, so the choice does not depend on the chunking).
    scale = np.asarray(region.half_widths) if region else np.maximum(np.ptp(deviations, 0), 1e-12)
    norm = np.linalg.norm(deviations / scale, axis=1)
    typical = int(np.argsort(norm, kind="stable")[(len(norm) - 1) // 2])
    observer = None
    if config.feedback == "observer":
        observer = design_observer(p, des, config.sensor_model, config.control_period,
                                   config.observer)
    result = ValidationResult(config=config, equilibrium=eq, K=des.K, region=region,
                              deviations=deviations, order_method=order_method(config.levels),
                              typical=typical, observer=observer)
    result.q_weights, result.r_weight = des.q_weights, des.r_weight
    return result


def run_validation(config: ValidateConfig, reporter=None, *, executor: Executor | None = None,
                   on_chunk=None, max_retries: int = 2, stop=None, respawn=None,
                   lost_worker_retries=None, worker_progress=None) -> ValidationResult:
    """Run the sweep in chunks; `on_chunk(result_so_far, chunk)` sees each finished chunk.

    Without an executor the chunks run inline. `reporter(stage, fraction)` is told
    progress; `stop()` returning True ends the sweep early (the result then covers
    the finished chunks). A chunk whose worker dies is resubmitted up to
    `max_retries` times; the retries are counted. A process pool whose worker was
    killed is broken as a whole: `respawn()` then gives a fresh executor, and every
    chunk that was in flight on the broken one is resubmitted there (and counted).
    `lost_worker_retries(future)` tells how often an executor that reruns tasks by
    itself (Dask, on a lost worker) had to rerun this one; those count too.
    `worker_progress()` returns the (chunk, fraction) reports of the workers since
    the last call, so progress moves within chunks too.
    """
    t_start = time.perf_counter()
    result = prepare(config)
    n = len(result.deviations)
    x5_all = result.equilibrium.state[:5] + result.deviations
    design_ = Design(result.equilibrium, result.K,
                     result.region.half_widths[0] if result.region else 0.1, result.typical,
                     observer=result.observer, q_weights=result.q_weights,
                     r_weight=result.r_weight)
    if not warm_up(executor, config, design_) and respawn is not None:
        executor = respawn()
    parts: list[dict] = []
    pieces = chunks(n, config.chunk_size)
    done_cases = 0

    in_chunk: dict[int, float] = {}      # first case of a running chunk -> fraction done
    completed: set[int] = set()
    shown = [0.0]

    def show(fraction):
        # Reports of running chunks arrive out of step with completions: never go back.
        if reporter is not None:
            shown[0] = max(shown[0], min(1.0, fraction))
            reporter("sweep", shown[0])

    def running() -> float:
        return sum(len_of[c] * f for c, f in in_chunk.items())

    len_of = {int(ids[0]): len(ids) for ids in pieces}

    def report(frac_of_chunk, chunk_len):
        show((done_cases + frac_of_chunk * chunk_len) / n)

    best: dict[str, list] = {}       # pair -> [(max_theta, case)], the running worst
    envelopes: dict[str, dict] = {}

    def absorb(part):
        nonlocal done_cases
        done_cases += len(part["ids"])
        first = int(part["ids"][0])
        completed.add(first)
        in_chunk.pop(first, None)
        show((done_cases + running()) / n)
        if not config.keep_all:
            # Only the kept trajectories stay in memory (and reach the logs): the
            # running worst few per pair, and the typical case. A chunk whose cases
            # set no new record adds no trajectory.
            for key, pr in part["pairs"].items():
                rows = best.setdefault(key, [])
                rows.extend((float(pr.variables["theta"].max[k]), int(c))
                            for k, c in enumerate(part["ids"]) if int(c) in part["kept"])
                rows.sort(key=lambda sc: (-sc[0], sc[1]))
                del rows[KEEP_WORST:]
            keep = {c for rows in best.values() for _, c in rows} | {design_.typical}
            for p in parts + [part]:
                for c in [c for c in p["kept"] if c not in keep]:
                    del p["kept"][c]
        # Running envelopes instead of one per chunk.
        for key, env in part.pop("envelopes").items():
            acc = envelopes.setdefault(key, {"max": env["max"], "sum": np.zeros_like(env["sum"]),
                                             "count": np.zeros_like(env["count"])})
            acc["max"] = np.maximum(acc["max"], env["max"])
            acc["sum"] = acc["sum"] + env["sum"]
            acc["count"] = acc["count"] + env["count"]
        parts.append(part)
        if on_chunk is not None:
            on_chunk(result, part)

    try:
        if executor is None:
            for ids in pieces:
                if stop is not None and stop():
                    break
                absorb(run_chunk(config, design_, ids, x5_all[ids],
                                 progress=lambda f, m=len(ids): report(f, m)))
        else:
            from ...executors import ChunkProgress

            def show_progress():
                if reporter is None or worker_progress is None:
                    return
                for chunk, fraction in worker_progress():
                    if chunk not in completed:     # a late report of a finished chunk
                        in_chunk[chunk] = max(in_chunk.get(chunk, 0.0), fraction)
                show((done_cases + running()) / n)

            futures: dict[Future, tuple[np.ndarray, int]] = {
                executor.submit(run_chunk, config, design_, ids, x5_all[ids],
                                ChunkProgress(int(ids[0]))): (ids, 0)
                for ids in pieces}
            from concurrent.futures import FIRST_COMPLETED, wait
            pending = set(futures)
            while pending:
                if stop is not None and stop():
                    for f in pending:
                        f.cancel()
                    break
                finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                show_progress()
                requeue = []     # chunks of a broken pool, to rerun on a fresh one
                for fut in finished:
                    ids, tries = futures.pop(fut)
                    try:
                        part = fut.result()
                    except Exception as exc:
                        if tries >= max_retries or not _lost_worker(exc):
                            raise            # a bug or bad input: rerunning would repeat it
                        if isinstance(exc, BrokenExecutor) and respawn is not None:
                            requeue.append((ids, tries))
                            continue
                        result.retries += 1
                        retry = executor.submit(run_chunk, config, design_, ids, x5_all[ids],
                                                ChunkProgress(int(ids[0])), tries + 1)
                        futures[retry] = (ids, tries + 1)
                        pending.add(retry)
                        continue
                    if lost_worker_retries is not None:
                        result.retries += lost_worker_retries(fut)
                    absorb(part)
                if requeue:
                    # Every future of a broken pool fails, except those already done:
                    # keep what finished, rerun the rest on a fresh pool.
                    for fut in list(pending):
                        ids, tries = futures.pop(fut)
                        if fut.done() and not fut.cancelled() and fut.exception() is None:
                            absorb(fut.result())
                        else:
                            requeue.append((ids, tries))
                    pending = set()
                    executor = respawn()
                    for ids, tries in sorted(requeue, key=lambda it: int(it[0][0])):
                        result.retries += 1
                        retry = executor.submit(run_chunk, config, design_, ids, x5_all[ids],
                                                ChunkProgress(int(ids[0])), tries + 1)
                        futures[retry] = (ids, tries + 1)
                        pending.add(retry)
    finally:
        _merge(result, parts, n, envelopes)
        result.timings["total"] = time.perf_counter() - t_start
    return result


def _lost_worker(exc: BaseException) -> bool:
    """Did the chunk fail because its worker was lost (killed, out of memory, cut off),
    rather than because of what it computed?"""
    return (isinstance(exc, (BrokenExecutor, ConnectionError, EOFError))
            or type(exc).__name__ in ("KilledWorker", "CommClosedError"))


def _merge(result: ValidationResult, parts: list[dict], n: int, envelopes: dict) -> None:
    result.done = np.zeros(n, dtype=bool)
    if not parts:
        return
    order = np.concatenate([p["ids"] for p in parts])
    result.done[order] = True

    def merged(get):
        return scatter(concatenate([get(p) for p in parts]), n, order)
    result.initial = merged(lambda p: p["initial"])
    result.outcomes = merged(lambda p: p["outcomes"])
    result.pairs = merged(lambda p: p["pairs"])
    result.performance = merged(lambda p: p.get("performance", {}))
    if parts[0]["orders"] is not None:
        result.orders = merged(lambda p: p["orders"])
        result.rms_levels = merged(lambda p: p["rms_levels"])
    for key, env in envelopes.items():
        # The mean over the cases still running at each sample (a failed one is frozen).
        count = np.maximum(env["count"], 1)[:, None]
        result.envelopes[key] = {"max": env["max"], "mean": env["sum"] / count}
    result.t = parts[0]["t"]
    for p in parts:
        result.kept.update(p["kept"])
        for k, v in p["timings"].items():
            result.timings[k] = result.timings.get(k, 0.0) + v


def pair_summary(result: ValidationResult, key: str) -> dict:
    """Aggregates of one model pair over the finished cases."""
    return result.pairs[key].aggregates(result.finished)


def kept_cases(result: ValidationResult) -> dict[str, list[int]]:
    """The cases a run keeps: the worst few per MuJoCo pair, and one typical case."""
    if result.config.keep_all:
        return {"all": sorted(result.kept)}
    out = {}
    candidates = np.array(sorted(result.kept))
    for key, pr in result.pairs.items():
        vals = pr.variables["theta"].max[candidates]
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
    for name, by_fb in result.performance.items():
        row = {}
        def med(values):
            # Cases that failed (NaN states) have no cost: medians over the others.
            values = values[np.isfinite(values)]
            return float(np.median(values)) if values.size else None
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


def exit_code(result: ValidationResult) -> int:
    key = "mujoco~redundant"
    if key not in result.pairs:
        return 0
    return 0 if np.all(result.pairs[key].agrees()[result.finished]) else 1
