r"""`harness power`: how small a model error the validate verdict sees.

For each parameter and each sign, the reduced model is given the relative error
:math:`\epsilon` (factor :math:`1 \pm \epsilon`), MuJoCo keeps the true
parameters, and the share of cases the MuJoCo/redundant verdict flags (anything
but ``consistent`` or ``same_failure``) is measured over the validate sweep. The
threshold is the smallest :math:`\epsilon` flagged in at least ``share`` of the
cases, found by bisection on a log scale between the points of a fixed ladder
(0.01 %, 0.1 %, 1 %, 10 %), which is also reported.

Only the reduced models change between evaluations, so MuJoCo runs once (at
every level, in chunks on the executor) and each evaluation is one task: the
redundant model at its two steps over all cases, compared with the stored MuJoCo
trajectories by the same rule as `harness validate`. The flagged share is
assumed monotone in :math:`\epsilon` between ladder points (it is, wherever the
discrepancy grows with the error, which first-order sensitivity makes so for
small errors).
"""

from __future__ import annotations

import math
import time
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from reduced_model.params import StandParameters
from reduced_model.stand import assemble_states
from reduced_model.stand_control import LQRController

from ... import executors
from ...comparison import chunks, concatenate, running_samples, safety_factor
from .perturb import PARAMETER_NAMES, Change, Perturbation, PerturbationError
from .validate import (FAILURES, Design, ValidateConfig, _compare, _outcome, mujoco_error,
                       mujoco_levels, prepare, reduced_error, reduced_levels, warm_up)

__all__ = ["LADDER", "DEFAULT_PARAMETERS", "PowerConfig", "PowerResult", "run_power",
           "parameter_changes"]

#: Relative errors at which the flagged share is always reported.
LADDER = (1e-4, 1e-3, 1e-2, 1e-1)
#: Search range beyond the ladder (relative errors).
SMALLEST, LARGEST = 1e-7, 0.5
#: Every physical parameter (the voltage limit is the controller's, not the
#: plant's), and k1+k2 together (one motor constant, as a data sheet gives it).
DEFAULT_PARAMETERS = tuple(n for n in PARAMETER_NAMES if n != "voltage_limit") + ("k1+k2",)


def parameter_changes(name: str, factor: float) -> Perturbation:
    """The perturbation scaling parameter `name` (or a `a+b` group) by `factor`."""
    return Perturbation(tuple(Change(n, "*", factor) for n in name.split("+")))


def check_parameter(name: str) -> None:
    unknown = [n for n in name.split("+") if n not in PARAMETER_NAMES]
    if unknown or not name:
        raise PerturbationError(f"{name!r}: unknown parameter; valid names "
                                f"{', '.join(PARAMETER_NAMES)}, or a+b for a group")


@dataclass(frozen=True)
class PowerConfig:
    validate: ValidateConfig
    parameters: tuple[str, ...] = DEFAULT_PARAMETERS
    share: float = 0.95
    iterations: int = 4          # bisection halvings of a decade on the log scale

    def as_dict(self) -> dict:
        return {"parameters": list(self.parameters), "share": self.share,
                "iterations": self.iterations, "ladder": list(LADDER),
                "resolution_factor": 10 ** (1 / 2**self.iterations)}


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

    def as_json(self) -> dict:
        def key(e):
            return f"{e:g}"
        return {p: {"+": self.thresholds[p]["+"], "-": self.thresholds[p]["-"],
                    "ladder": {s: {key(e): self.ladder[p][s][e] for e in LADDER}
                               for s in "+-"}}
                for p in self.config.parameters}


# ----------------------------------------------------------------------------- tasks
def _mujoco_chunk(config: ValidateConfig, design_: Design, x5: np.ndarray) -> dict:
    """MuJoCo's finest trajectories, error estimate and outcomes on one chunk."""
    p = config.params
    controller = LQRController(design_.equilibrium, design_.K, p.voltage_limit)
    runs = mujoco_levels(config, controller, assemble_states(p, x5))
    return {"z": runs[-1].z, "err": mujoco_error(config, runs),
            "outcome": _outcome(runs[-1], design_.equilibrium.state, p), "t": runs[-1].t,
            "running": running_samples(runs)}


def _flagged(config: ValidateConfig, design_: Design, x5: np.ndarray, mj: dict,
             params: StandParameters) -> np.ndarray:
    """Per case: does the MuJoCo/redundant verdict flag the model with `params`?"""
    controller = LQRController(design_.equilibrium, design_.K, config.params.voltage_limit)
    runs = reduced_levels(config, "redundant", params, x5, controller)
    ob = _outcome(runs[-1], design_.equilibrium.state, config.params)
    pr = _compare(mj["z"], runs[-1].z, mj["err"], reduced_error(runs), mj["outcome"], ob,
                  mj["t"], safety_factor(config.levels), mj["running"] & running_samples(runs))
    return ~pr.agrees()


def _evaluate(config, design_, x5, mj, name, sign, eps) -> tuple:
    factor = 1.0 + eps if sign == "+" else 1.0 - eps
    if name is None:
        params = config.params
    else:
        try:
            params = parameter_changes(name, factor).apply(config.params)
        except PerturbationError:
            return name, sign, eps, float("nan")     # e.g. d >= l: no such stand
    flagged = _flagged(config, design_, x5, mj, params)
    return name, sign, eps, float(np.mean(flagged)) if name is not None else int(flagged.sum())


# ----------------------------------------------------------------------------- study
def _merge_mujoco(parts: list[dict]) -> dict:
    out = {"z": np.concatenate([p["z"] for p in parts]),
           "err": np.concatenate([p["err"] for p in parts]), "t": parts[0]["t"],
           "running": np.concatenate([p["running"] for p in parts]),
           "outcome": concatenate([p["outcome"] for p in parts])}
    return out


def run_power(config: PowerConfig, *, executor: Executor | None = None,
              reporter=None) -> PowerResult:
    """The power study; `reporter(stage, fraction)` hears progress."""
    vc = config.validate
    t0 = time.perf_counter()
    prepared = prepare(vc)
    x5 = prepared.equilibrium.state[:5] + prepared.deviations
    design_ = Design(prepared.equilibrium, prepared.K, prepared.region.half_widths[0]
                     if prepared.region else 0.1, prepared.typical)
    result = PowerResult(config=config, cases=len(x5))
    warm_up(executor, vc, design_, ["redundant"])

    def submit(fn, *args):
        return executors.submit(executor, fn, *args)

    pieces = chunks(len(x5), vc.chunk_size)
    futures = [submit(_mujoco_chunk, vc, design_, x5[ids]) for ids in pieces]
    parts = []
    for k, f in enumerate(futures):
        parts.append(f.result())
        if reporter:
            reporter("MuJoCo reference", (k + 1) / len(futures))
    mj = _merge_mujoco(parts)
    result.timings["mujoco"] = time.perf_counter() - t0

    evals = {p: {"+": {}, "-": {}} for p in config.parameters}
    done_count = [0]
    # Ladder, extension and bisection are rounds; each round's evaluations run at once.
    expected = [len(config.parameters) * 2 * (len(LADDER) + config.iterations + 2) + 1]

    def run_round(points):
        fs = [submit(_evaluate, vc, design_, x5, mj, n, s, e) for n, s, e in points]
        out = []
        for f in fs:
            out.append(f.result())
            done_count[0] += 1
            if reporter:
                reporter("model errors", min(1.0, done_count[0] / expected[0]))
        return out

    t1 = time.perf_counter()
    (_, _, _, true_flagged), = run_round([(None, "+", 0.0)])
    result.true_model_flagged = int(true_flagged)
    # Cases where MuJoCo fails (diverges, leaves the chute): counted and reported. A
    # model error there is still flagged by the trajectories up to the failure, unless
    # the case fails by the first sample (then 'same_failure', never flagged).
    result.mujoco_failures = int(np.sum(np.isin(mj["outcome"].outcome.astype(str), FAILURES)))
    for name, sign, eps, share in run_round([(n, s, e) for n in config.parameters
                                             for s in "+-" for e in LADDER]):
        evals[name][sign][eps] = share

    def passes(v):
        return v == v and v >= config.share    # NaN (invalid set) never passes

    # Brackets (lo fails, hi passes) on the log scale; extend beyond the ladder if needed.
    brackets = {}
    for name in config.parameters:
        for sign in "+-":
            brackets[(name, sign)] = _bracket(evals[name][sign], passes)
    while True:
        extend = []
        for (name, sign), (lo, hi) in brackets.items():
            if hi is None and lo is not None and lo < LARGEST:
                extend.append((name, sign, min(LARGEST, lo * 10 if lo < 0.05 else LARGEST)))
            elif lo is None and hi is not None and hi > SMALLEST:
                extend.append((name, sign, max(SMALLEST, hi / 10)))
        extend = [(n, s, e) for n, s, e in extend if e not in evals[n][s]]
        if not extend:
            break
        for name, sign, eps, share in run_round(extend):
            evals[name][sign][eps] = share
            brackets[(name, sign)] = _bracket(evals[name][sign], passes)
    for _ in range(config.iterations):
        points = [(n, s, math.sqrt(lo * hi)) for (n, s), (lo, hi) in brackets.items()
                  if lo is not None and hi is not None]
        if not points:
            break
        for name, sign, eps, share in run_round(points):
            evals[name][sign][eps] = share
            brackets[(name, sign)] = _bracket(evals[name][sign], passes)
    for name in config.parameters:
        result.thresholds[name] = {}
        result.ladder[name] = {}
        for sign in "+-":
            lo, hi = brackets[(name, sign)]
            result.thresholds[name][sign] = hi
            result.ladder[name][sign] = {e: evals[name][sign][e] for e in LADDER}
    result.evaluations = evals
    result.timings["model_errors"] = time.perf_counter() - t1
    result.timings["evaluations"] = done_count[0]
    result.timings["total"] = time.perf_counter() - t0
    return result


def _bracket(points: dict, passes) -> tuple:
    """(largest eps that fails below the smallest that passes, smallest that passes)."""
    ok = sorted(e for e, v in points.items() if passes(v))
    hi = ok[0] if ok else None
    below = [e for e, v in points.items() if not passes(v) and (hi is None or e < hi)]
    lo = max(below) if below else None
    return lo, hi


#: The configuration keys a power table depends on (models and perturbation aside).
SETTING_KEYS = ("params", "equilibrium", "r0", "q", "r", "cases", "sampler", "seed", "ics",
                "duration", "dt", "levels", "mujoco_timesteps", "control_period",
                "sample_period", "reduced_steps", "ball", "integrator", "plant", "motor")


def settings(config: ValidateConfig) -> dict:
    """What makes two sweeps' power tables interchangeable: the sweep and the stand."""
    d = config.as_dict()
    return {"sweep": {k: d[k] for k in SETTING_KEYS}, "parameters": config.params.as_dict()}
