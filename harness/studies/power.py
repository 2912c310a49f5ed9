r"""`harness power`: how small a model error the validate verdict sees, for any mechanism.

For each parameter and each sign, the reduced model is given the relative error
:math:`\epsilon` (factor :math:`1 \pm \epsilon`), MuJoCo keeps the true parameters, and
the share of cases the MuJoCo/redundant verdict flags (anything but ``consistent`` or
``same_failure``) is measured over the validate sweep. The threshold is the smallest
:math:`\epsilon` flagged in at least ``share`` of the cases. ``method="sensitivity"``
(the default) predicts it from the linear model of the forward sensitivities and
confirms it by two evaluations (:mod:`harness.studies.power_linear`);
``method="bisection"`` finds it by bisection on a log scale between the points of a
fixed ladder (0.01 %, 0.1 %, 1 %, 10 %), whose shares are reported either way.

Only the reduced models change between evaluations, so MuJoCo runs once (at every
level, in chunks) and each evaluation is one task: the redundant model at its two steps
over all cases, compared with the stored MuJoCo trajectories by the same rule as
`harness validate`. The flagged share is assumed monotone in :math:`\epsilon` between
ladder points (it is, wherever the discrepancy grows with the error, which first-order
sensitivity makes so for small errors). Every round of evaluations runs through
:mod:`harness.scheduler` (retries after a lost worker, progress, and a clean stop that
keeps the brackets found so far).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from reduced_model.errors import ArgumentError

from ..comparison import chunks, concatenate, running_samples, safety_factor, self_error
from ..outcome import HEALTHY
from ..perturb import PerturbationError, parameter_changes
from ..pipeline.cases import Prepared, prepare
from ..pipeline.config import MAX_CHUNK_BYTES, SweepConfig
from ..pipeline.levels import mujoco_levels, mujoco_start, reduced_at
from ..pipeline.outcomes import (clamp_switched, first_order_from, kink_error, outcomes_of,
                                 range_switched)
from ..pipeline.steps import reduced_runs
from ..pipeline.verdicts import compare_models
from ..pipeline.warmup import warm_up
from ..scheduler import Schedule, Task, run_tasks
from ..trajectories import Trajectories

__all__ = ["LADDER", "METHODS", "PowerConfig", "PowerResult", "run_power", "default_parameters",
           "check_parameter", "SMALLEST", "LARGEST"]

#: Relative errors at which the flagged share is always reported.
LADDER = (1e-4, 1e-3, 1e-2, 1e-1)
#: Search range beyond the ladder (relative errors).
SMALLEST, LARGEST = 1e-7, 0.5


def default_parameters(mechanism) -> tuple[str, ...]:
    """Every physical parameter (the controller's own, like a voltage limit, aside) and
    the declaration's groups (``k1+k2``)."""
    own = set(mechanism.control.controller_parameters) if mechanism.control else set()
    return tuple(n for n in mechanism.parameter_names if n not in own) + tuple(
        mechanism.defaults.parameter_groups)


def check_parameter(mechanism, name: str) -> None:
    unknown = [n for n in name.split("+") if n not in mechanism.parameter_names]
    if unknown or not name:
        raise PerturbationError(f"{name!r}: unknown parameter; valid names "
                                f"{', '.join(mechanism.parameter_names)}, or a+b for a group",
                                argument="parameters")


#: How the thresholds are found: from the linear model of the forward sensitivities,
#: confirmed by two evaluations each (:mod:`harness.studies.power_linear`), or by
#: bisection over evaluations alone.
METHODS = ("sensitivity", "bisection")


@dataclass(frozen=True)
class PowerConfig:
    """A power study: the validate sweep it measures (MuJoCo and the redundant model), the
    parameters (or ``a+b`` groups), the share of cases that must be flagged, the
    bisection's halvings, the method. Its rules are checked as it is built (ArgumentError
    naming the field)."""

    validate: SweepConfig
    parameters: tuple[str, ...]
    share: float = 0.95
    iterations: int = 4          # bisection halvings of a decade on the log scale
    method: str = "sensitivity"

    def __post_init__(self):
        vc, m = self.validate, self.validate.mechanism
        if self.method not in METHODS:
            raise ArgumentError(f"method={self.method!r}: valid methods {', '.join(METHODS)}",
                                argument="method")
        if not self.parameters:
            raise ArgumentError("no parameter named", argument="parameters")
        for name in self.parameters:
            check_parameter(m, name)
        if len(set(self.parameters)) != len(self.parameters):
            raise ArgumentError(f"{','.join(self.parameters)!r}: a parameter is named twice",
                                argument="parameters")
        if not (np.isfinite(self.share) and 0 < self.share <= 1):
            raise ArgumentError(f"{self.share!r}: must lie in (0, 1]", argument="share")
        if not 1 <= self.iterations <= 10:
            raise ArgumentError(f"{self.iterations}: must lie in 1..10", argument="iterations")
        # One evaluation holds the redundant model's two levels over every case, and the
        # MuJoCo reference travels with each task (states, inputs, residual, conditioning).
        samples = vc.samples + 1
        cols = len(m.state_names) + len(m.inputs) + 2
        nbytes = vc.cases * samples * cols * 8 * 4
        if nbytes > MAX_CHUNK_BYTES:
            raise ArgumentError(f"{vc.cases} cases x {samples} samples would hold "
                                f"{nbytes / 2**30:.1f} GiB per evaluation (at most 4 GiB); "
                                "fewer cases or a shorter duration", argument="cases")
        if self.method == "sensitivity" and vc.feedback == "observer":
            raise ArgumentError("sensitivity: the observer's law carries no derivative; use "
                                "the bisection method with observer feedback",
                                argument="method")
        if (self.method == "sensitivity" and vc.law is not None
                and not hasattr(vc.law, "jacobian")):
            raise ArgumentError(f"sensitivity: {m.name}'s own law has no jacobian(t, z), so "
                                "its derivative is unknown; use the bisection method",
                                argument="method")

    def as_dict(self) -> dict:
        return {"parameters": list(self.parameters), "share": self.share,
                "iterations": self.iterations, "ladder": list(LADDER),
                "resolution_factor": 10 ** (1 / 2**self.iterations), "method": self.method}


@dataclass
class PowerResult:
    config: PowerConfig
    thresholds: dict = field(default_factory=dict)   # param -> {"+": rel|None, "-": ...}
    ladder: dict = field(default_factory=dict)       # param -> sign -> {eps: share}
    evaluations: dict = field(default_factory=dict)  # param -> sign -> {eps: share}
    true_model_flagged: int = 0
    mujoco_failures: int = 0
    cases: int = 0
    timings: dict = field(default_factory=dict)
    interrupted: bool = False
    retries: int = 0
    #: The sensitivity method's linear prediction and its confirmation: param -> sign ->
    #: {"predicted": eps or None, "share_at": share flagged there, "share_at_half": at
    #: half of it, "confirmed": both as predicted}.
    confirmation: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        def key(e):
            return f"{e:g}"
        return {p: {"+": self.thresholds[p]["+"], "-": self.thresholds[p]["-"],
                    "ladder": {s: {key(e): self.ladder[p][s].get(e) for e in LADDER}
                               for s in "+-"}}
                for p in self.config.parameters if p in self.thresholds}


# ----------------------------------------------------------------------------- tasks
def _mujoco_chunk(config: SweepConfig, prepared: Prepared, x: np.ndarray, progress=None,
                  attempt: int = 0) -> dict:
    """MuJoCo's finest trajectories, error estimate and outcomes on one chunk."""
    runs_ = mujoco_levels(config, config.law, mujoco_start(config, x))
    # The raw estimate (the exact model's step check), first order from a case's first
    # sample at an actrange on (first_order_from: MuJoCo's own order there), and the
    # verdict's, as validate takes it (kink_error from a case's first clamp switch on).
    err = first_order_from(self_error(runs_, config.mujoco_order), runs_,
                           range_switched(config, runs_))
    return {"tr": runs_[-1], "err": err,
            "verdict_err": kink_error(err, runs_, clamp_switched(config, runs_)),
            "outcome": outcomes_of(config, runs_[-1], prepared.design),
            "running": running_samples(runs_)}


def _flagged(config: SweepConfig, prepared: Prepared, x: np.ndarray, mj: dict, params
             ) -> np.ndarray:
    """Per case: does the MuJoCo/redundant verdict flag the model with `params`?

    Without ``mj["reduced_error"]`` the model runs as validate runs it (its steps chosen
    per case from its own error estimate, :func:`~harness.studies.validate.reduced_runs`).
    With it (the sensitivity method's confirmations) the model runs once per case, at
    the finer step of the pair the true model kept there (``mj["reduced_refined"]``:
    h/2 where it was refined, else h; the run whose trajectory a validate compares), and
    takes the true model's own error estimate: a relative parameter error eps changes
    that estimate by O(eps) of itself, and the estimate is at most a quarter of the
    allowance, so the verdict is the validate rule's to within eps/4 of the allowance,
    at a fraction of the cost of its two runs. (The coarser step with the estimate
    carried to it is cheaper still but is not the validate rule where the current
    matters: on the five-bar it missed La's threshold.)"""
    own = mj.get("reduced_error")
    if own is None:
        rr = reduced_runs(config, "redundant", params, x, config.law, mj["err"], mj["running"])
        runs_, own = rr.levels, rr.error
    else:
        refined = mj.get("reduced_refined")
        first = config.reduced_first_steps("redundant")
        fine = config.reduced_step / 2
        steps = (np.full(len(x), fine) if refined is None or first is None
                 else np.where(refined, fine, first[1]))
        runs_ = [reduced_at(config, "redundant", params, x, config.law, steps)]
    ob = outcomes_of(config, runs_[-1], prepared.design)
    pr = compare_models(config, mj["tr"], runs_[-1], mj["outcome"], ob, mj["verdict_err"], own,
                        safety_factor(config.levels), mj["running"] & running_samples(runs_),
                        None)
    return ~pr.agrees()


def _evaluate(config, prepared, x, mj, name, sign, eps, progress=None, attempt: int = 0
              ) -> tuple:
    factor = 1.0 + eps if sign == "+" else 1.0 - eps
    if name is None:
        params = config.params
    else:
        try:
            params = parameter_changes(name, factor).apply(config.params)
        except PerturbationError:
            return name, sign, eps, float("nan")     # no such mechanism (an invalid set)
    flagged = _flagged(config, prepared, x, mj, params)
    return name, sign, eps, float(np.mean(flagged)) if name is not None else int(flagged.sum())


# ----------------------------------------------------------------------------- study
def _merge_mujoco(parts: list[dict]) -> dict:
    tr = Trajectories.concatenated([p["tr"] for p in parts])
    return {"tr": tr, "err": np.concatenate([p["err"] for p in parts]),
            "verdict_err": np.concatenate([p["verdict_err"] for p in parts]),
            "running": np.concatenate([p["running"] for p in parts]),
            "outcome": concatenate([p["outcome"] for p in parts])}


def run_power(config: PowerConfig, *, executor=None, reporter=None, stop=None, respawn=None,
              lost_worker_retries=None) -> PowerResult:
    """The power study; `reporter(stage, fraction)` hears progress; `stop()` true ends it
    with the brackets found so far (``interrupted``)."""
    vc = config.validate
    t0 = time.perf_counter()
    prepared, _, x = prepare(vc)
    result = PowerResult(config=config, cases=len(x))
    warm_up(executor, vc, prepared, ["redundant"])
    schedule = Schedule()
    parts = {}
    tasks = [Task(int(ids[0]), _mujoco_chunk, (vc, prepared, x[ids]), len(ids))
             for ids in chunks(len(x), vc.chunk_size)]
    run_tasks(tasks, lambda task, part: parts.__setitem__(task.key, part), executor=executor,
              reporter=None if reporter is None else (lambda f: reporter("MuJoCo reference", f)),
              stop=stop, respawn=respawn, lost_worker_retries=lost_worker_retries,
              schedule=schedule)
    result.timings["mujoco"] = time.perf_counter() - t0
    if schedule.stopped:
        result.interrupted, result.retries = True, schedule.retries
        result.timings["total"] = time.perf_counter() - t0
        return result
    mj = _merge_mujoco([parts[k] for k in sorted(parts)])
    evals = {p: {"+": {}, "-": {}} for p in config.parameters}
    done_count = [0]
    # Ladder, extension and bisection are rounds; each round's evaluations run at once.
    expected = [len(config.parameters) * 2 * (len(LADDER) + config.iterations + 2) + 1
                if config.method == "bisection" else 4 * len(config.parameters)]

    def run_round(points, reference=None):
        """Evaluate `points` against `reference` (default the MuJoCo reference `mj`; the
        sensitivity method's adds the true model's error estimate, which makes every
        evaluation a single run at the finer step)."""
        out = {}
        ref = mj if reference is None else reference
        tasks = [Task(k, _evaluate, (vc, prepared, x, ref, n, s, e), 1)
                 for k, (n, s, e) in enumerate(points)]

        def take(task, value):
            out[task.key] = value
            done_count[0] += 1
            if reporter:
                reporter("model errors", min(1.0, done_count[0] / expected[0]))
        run_tasks(tasks, take, executor=schedule.executor or executor, stop=stop,
                  respawn=respawn, lost_worker_retries=lost_worker_retries, schedule=schedule)
        return [out[k] for k in sorted(out)]

    t1 = time.perf_counter()
    # Cases where MuJoCo fails (diverges, leaves the chute): counted and reported. A model
    # error there is still flagged by the trajectories up to the failure, unless the case
    # fails by the first sample (then 'same_failure', never flagged).
    result.mujoco_failures = int(np.sum(~np.isin(mj["outcome"].outcome.astype(str), HEALTHY)))
    if config.method == "sensitivity":
        _by_sensitivity(config, result, prepared, x, mj, evals, run_round, schedule,
                        executor=executor, reporter=reporter, stop=stop, respawn=respawn,
                        lost_worker_retries=lost_worker_retries)
        result.interrupted, result.retries = schedule.stopped, schedule.retries
        result.timings["model_errors"] = time.perf_counter() - t1
        result.timings["evaluations"] = done_count[0]
        result.timings["total"] = time.perf_counter() - t0
        return result
    first = run_round([(None, "+", 0.0)])
    if first:
        result.true_model_flagged = int(first[0][3])
    for name, sign, eps, share in run_round([(n, s, e) for n in config.parameters
                                             for s in "+-" for e in LADDER]):
        evals[name][sign][eps] = share

    brackets = _search(config, [(n, s) for n in config.parameters for s in "+-"], evals,
                       run_round, schedule, step=10.0)
    for name in config.parameters:
        result.thresholds[name] = {}
        result.ladder[name] = {}
        for sign in "+-":
            lo, hi = brackets[(name, sign)]
            result.thresholds[name][sign] = hi
            result.ladder[name][sign] = {e: evals[name][sign][e] for e in LADDER
                                         if e in evals[name][sign]}
    result.evaluations = evals
    result.interrupted = schedule.stopped
    result.retries = schedule.retries
    result.timings["model_errors"] = time.perf_counter() - t1
    result.timings["evaluations"] = done_count[0]
    result.timings["total"] = time.perf_counter() - t0
    return result


def _search(config: PowerConfig, keys, evals, run_round, schedule, step: float) -> dict:
    """Brackets (lo, hi) of each (parameter, sign) in `keys` from its evaluations so far:
    extended by factors of `step` (10 near the ladder, up to LARGEST, down to SMALLEST)
    until the share is crossed, then bisected on a log scale ``config.iterations`` times."""
    def passes(v):
        return v == v and v >= config.share    # NaN (invalid set) never passes

    brackets = {key: _bracket(evals[key[0]][key[1]], passes) for key in keys}
    while not schedule.stopped:
        extend = []
        for (name, sign), (lo, hi) in brackets.items():
            if hi is None and lo is not None and lo < LARGEST:
                extend.append((name, sign, min(LARGEST, lo * step if lo < 0.05 else LARGEST)))
            elif lo is None and hi is not None and hi > SMALLEST:
                extend.append((name, sign, max(SMALLEST, hi / step)))
        extend = [(n, s, e) for n, s, e in extend if e not in evals[n][s]]
        if not extend:
            break
        for name, sign, eps, share in run_round(extend):
            evals[name][sign][eps] = share
            brackets[(name, sign)] = _bracket(evals[name][sign], passes)
    for _ in range(config.iterations):
        if schedule.stopped:
            break
        points = [(n, s, math.sqrt(lo * hi)) for (n, s), (lo, hi) in brackets.items()
                  if lo is not None and hi is not None]
        if not points:
            break
        for name, sign, eps, share in run_round(points):
            evals[name][sign][eps] = share
            brackets[(name, sign)] = _bracket(evals[name][sign], passes)
    return brackets


def _by_sensitivity(config: PowerConfig, result: PowerResult, prepared, x, mj, evals,
                    run_round, schedule, **scheduling) -> None:
    """The thresholds from the linear model (:mod:`harness.studies.power_linear`), each
    confirmed by an evaluation at it and one at half of it."""
    from . import power_linear as lin
    vc = config.validate
    t0 = time.perf_counter()
    margins = lin.nominal_margins(vc, prepared, x, mj)
    result.true_model_flagged = int(margins.flagged.sum())
    mj = dict(mj, reduced_error=margins.reduced_error, reduced_refined=margins.refined)
    result.timings["true_model"] = time.perf_counter() - t0
    # One task per parameter (its complex-step run over every case); the groups' own.
    # First one sample of one case here: numba compiles the complex kernel once (about
    # 10 s on a new machine) and the workers then load it from its cache.
    t0 = time.perf_counter()
    lin.sensitivity_chunk(replace(vc, duration=vc.sample_period), x[:1], config.parameters[:1])
    sens = {}
    reporter = scheduling.pop("reporter")
    executor = scheduling.pop("executor")
    tasks = [Task(k, lin.sensitivity_chunk, (vc, x, (name,)), 1)
             for k, name in enumerate(config.parameters)]
    run_tasks(tasks, lambda task, part: sens.update(part),
              executor=schedule.executor or executor,
              reporter=None if reporter is None else (lambda f: reporter("sensitivities", f)),
              schedule=schedule, **scheduling)
    result.timings["sensitivities"] = time.perf_counter() - t0
    if schedule.stopped:
        return
    predicted = {}
    for name in config.parameters:
        result.thresholds[name], result.ladder[name] = {}, {}
        for sign in "+-":
            eps_c = lin.case_thresholds(margins, sens[name], sign)
            predicted[(name, sign)] = lin.predicted_threshold(eps_c, config.share, LARGEST)
            # The ladder's shares from the linear model (a prediction; the evaluations
            # below are the measured points).
            result.ladder[name][sign] = {e: lin.predicted_share(eps_c, e) for e in LADDER}
            result.thresholds[name][sign] = predicted[(name, sign)]
    points = [(n, s, e * f) for (n, s), e in predicted.items() if e is not None
              for f in (1.0, 0.5)]
    t0 = time.perf_counter()
    for name, sign, eps, share in run_round(points, mj):
        evals[name][sign][eps] = share
    result.timings["confirmations"] = time.perf_counter() - t0
    unconfirmed = []
    for (name, sign), e in predicted.items():
        at = evals[name][sign].get(e) if e is not None else None
        half = evals[name][sign].get(e * 0.5) if e is not None else None
        ok = (e is not None and at is not None and half is not None
              and at >= config.share > half)
        result.confirmation.setdefault(name, {})[sign] = {
            "predicted": e, "share_at": at, "share_at_half": half, "confirmed": ok}
        if e is not None and not ok:
            unconfirmed.append((name, sign))
    if unconfirmed and not schedule.stopped:
        # Where the linear model misjudges (a parameter that enters at second order
        # there), the evaluations decide: bisection from the two points already measured.
        for key, (lo, hi) in _search(config, unconfirmed, evals,
                                     lambda pts: run_round(pts, mj), schedule,
                                     step=2.0).items():
            result.thresholds[key[0]][key[1]] = hi
            result.confirmation[key[0]][key[1]]["measured"] = hi
    result.evaluations = evals


def _bracket(points: dict, passes) -> tuple:
    """(largest eps that fails below the smallest that passes, smallest that passes)."""
    ok = sorted(e for e, v in points.items() if passes(v))
    hi = ok[0] if ok else None
    below = [e for e, v in points.items() if not passes(v) and (hi is None or e < hi)]
    lo = max(below) if below else None
    return lo, hi
