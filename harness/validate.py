r"""`harness validate`: MuJoCo against the reduced models over a region of initial states.

Every case runs under the same LQR law, control period (zero-order hold) and
voltage limit on every model. Numerical error is measured, not assumed:

* MuJoCo runs at ``dt, dt/2, ...`` (``levels``). With first-order integration,
  :math:`x_h = x_0 + C h + O(h^2)`, so :math:`\varepsilon = (x_{h/2} - x_h)/(2^p - 1)`
  estimates the error of the finest run and :math:`x_{h/2} + \varepsilon` is the
  Richardson extrapolation to zero timestep (p = nominal order 1). The observed
  order is reported: from three or more levels, MuJoCo's own; from two, the
  rate at which MuJoCo approaches the redundant reduced model.
* Each reduced model runs at two steps, ``h`` and ``h/2`` (ETDRK4, order 4), and
  its error is estimated the same way.

Verdict of a model pair, per case, with both closed loops converged:
``consistent`` when, for each of r, theta, alpha and i, the largest raw
discrepancy over the horizon is within the allowance

.. math:: F_s \max_t|\varepsilon_{mj}| + 2\max_t|\varepsilon_{red}| + \tau_v ,

Roache's grid-convergence index with safety factor :math:`F_s = 3` for a
two-level study (1.25 with three or more levels); :data:`FLOORS` are far below
any physical effect. ``differs`` otherwise. A safety factor is needed because
MuJoCo's dcmotor is pre-asymptotic at practical timesteps: with dt >> La/Ra
(69 us for the Quanser figures) each voltage step's current transient is
applied as its end-of-step value, an impulse error ~k2 (Delta i) La/Ra that does
not scale with dt until dt < La/Ra (measured: the Richardson-extrapolated
mechanical discrepancy is 0.73 of epsilon at dt = 0.25 ms, 0.18 at 31 us).
Outcomes per model: ``converged``, ``unsettled`` (healthy and approaching,
not yet within the band at the horizon), and the failures ``diverged`` (no
closer to the equilibrium than at the start), ``left_beam``, ``nan``,
``mujoco_warning``. When both sides fail the same way the case is
``same_failure`` (they agree on the outcome, counted apart); when one side
fails, the verdict is that failure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reduced_model.params import StandParameters
from reduced_model.stand import StandModel, StandTrajectories, assemble_states
from reduced_model.stand_control import LQRController, design

from . import sweep
from .mujoco_model import NOMINAL_ORDER, SimOptions, build_model
from .plant import simulate_mujoco

__all__ = ["ValidateConfig", "ValidationResult", "run_validation", "COMPARED", "FLOORS",
           "MODEL_NAMES"]

MODEL_NAMES = ("mujoco", "redundant", "multipliers", "linearized")
#: Compared variables: name -> index in the paper-order state.
COMPARED = {"r": 0, "theta": 2, "alpha": 5, "i": 4}
#: Absolute floors of the allowance (m, rad, rad, A): 1 um of ball travel, 1 urad.
FLOORS = {"r": 1e-6, "theta": 1e-6, "alpha": 1e-6, "i": 1e-5}
#: Convergence: every deviation within these at the end of the horizon
#: (r - r0 [m], r_dot [m/s], theta - theta_eq [rad], theta_dot [rad/s], i - i0 [A]).
CONVERGED_WITHIN = np.array([2e-3, 2e-2, 4e-2, 0.5, 0.1])
REDUCED_ORDER = 4


@dataclass(frozen=True)
class ValidateConfig:
    params: StandParameters
    params_label: str
    equilibrium: str = "zero"
    r0: float | None = None
    q: tuple | None = None
    r: float | None = None
    cases: int = 256
    sampler: str = "sobol"
    seed: int = 0
    ics: np.ndarray | None = None          # absolute (r, rdot, theta, thetadot, i), from CSV
    ics_label: str | None = None
    duration: float = 4.0
    dt: float = 5e-4
    levels: int = 2
    control_period: float = 1e-3
    sample_period: float = 5e-3
    reduced_step: float = 5e-4
    models: tuple = MODEL_NAMES
    ball: str = "paper"
    integrator: str = "euler"
    nthread: int = 0

    @property
    def mujoco_timesteps(self) -> list[float]:
        return [self.dt / 2**k for k in range(self.levels)]

    def as_dict(self) -> dict:
        return {"params": self.params_label, "equilibrium": self.equilibrium, "r0": self.r0,
                "q": None if self.q is None else list(self.q), "r": self.r,
                "cases": int(self.cases), "sampler": self.sampler if self.ics is None else "csv",
                "seed": self.seed, "ics": self.ics_label, "duration": self.duration,
                "dt": self.dt, "levels": self.levels, "mujoco_timesteps": self.mujoco_timesteps,
                "control_period": self.control_period, "sample_period": self.sample_period,
                "reduced_steps": [self.reduced_step, self.reduced_step / 2],
                "models": list(self.models), "ball": self.ball, "integrator": self.integrator}


@dataclass
class ValidationResult:
    config: ValidateConfig
    equilibrium: object
    K: np.ndarray
    region: sweep.Region | None
    deviations: np.ndarray                      # cases x 5
    initial: np.ndarray                         # cases x 6 (exact-constraint assembly)
    runs: dict = field(default_factory=dict)    # model -> list of StandTrajectories per level
    outcomes: dict = field(default_factory=dict)  # model -> dict of per-case arrays
    pairs: dict = field(default_factory=dict)   # "a~b" -> dict of per-case arrays
    orders: np.ndarray | None = None            # per case observed MuJoCo order
    order_method: str = ""
    timings: dict = field(default_factory=dict)


def _finest(runs: list[StandTrajectories]) -> StandTrajectories:
    return runs[-1]


FAILURES = ("diverged", "left_beam", "nan", "mujoco_warning")


def _outcome(tr: StandTrajectories, eq_state: np.ndarray, params: StandParameters) -> dict:
    """Per case: converged (within CONVERGED_WITHIN at the end), unsettled (healthy,
    closer than at the start but not yet within), or a failure: diverged (no closer
    than at the start), left_beam, nan, mujoco_warning."""
    z = tr.z
    dev = np.abs(z[:, :, :5] - eq_state[None, None, :5]) / CONVERGED_WITHIN
    dist = dev.max(axis=2)                         # cases x samples
    final = dist[:, -1]
    healthy = np.where(final <= 1.0, "converged",
                       np.where(final < dist[:, 0], "unsettled", "diverged"))
    outcome = np.where(tr.failure != "", tr.failure, healthy).astype(object)
    outcome = np.array([o.split(":")[0] for o in outcome], dtype=object)
    inside = dist <= 1.0
    # Settling: the first sample after which the state stays within the band.
    tail_ok = np.flip(np.logical_and.accumulate(np.flip(inside, axis=1), axis=1), axis=1)
    first = np.argmax(tail_ok, axis=1)
    settled = tail_ok[np.arange(len(first)), first]
    settling = np.where(settled & (outcome == "converged"), tr.t[first], np.nan)
    saturated = np.any(np.abs(tr.e) >= params.voltage_limit * (1 - 1e-12), axis=1)
    return {"outcome": outcome, "final_distance": final, "settling_time": settling,
            "saturated": saturated, "max_residual": np.nanmax(np.abs(tr.residual), axis=1),
            "failure": tr.failure, "failed_at": tr.failed_at}


def _self_error(runs: list[StandTrajectories], order: float) -> np.ndarray:
    """Richardson error estimate of the finest run: (x_fine - x_coarse) / (2^p - 1)."""
    return (runs[-1].z - runs[-2].z) / (2.0**order - 1.0)


def safety_factor(levels: int) -> float:
    """Roache's GCI safety factor: 3 for two levels, 1.25 when the order is observed."""
    return 3.0 if levels <= 2 else 1.25


def _compare(a_runs, b_runs, a_err, b_err, oa, ob, t, fs):
    """Per-case metrics of pair (a, b); a is the reference side carrying a_err."""
    za, zb = _finest(a_runs).z, _finest(b_runs).z
    out = {}
    consistent = np.ones(za.shape[0], dtype=bool)
    for name, k in COMPARED.items():
        d = za[:, :, k] - zb[:, :, k]
        ea = a_err[:, :, k] if a_err is not None else 0.0
        eb = b_err[:, :, k]
        ext = d + ea                                   # a extrapolated to zero step
        absd = np.abs(d)
        out[f"max_{name}"] = absd.max(axis=1)
        out[f"t_max_{name}"] = t[np.argmax(absd, axis=1)]
        out[f"rms_{name}"] = np.sqrt(np.mean(d * d, axis=1))
        out[f"extrap_max_{name}"] = np.abs(ext).max(axis=1)
        err_a = np.abs(ea).max(axis=1) if a_err is not None else np.zeros(len(d))
        err_b = np.abs(eb).max(axis=1)
        out[f"numerr_a_{name}"] = err_a
        out[f"numerr_b_{name}"] = err_b
        allowance = fs * err_a + 2.0 * err_b + FLOORS[name]
        out[f"allowance_{name}"] = allowance
        consistent &= out[f"max_{name}"] <= allowance
    fa = np.isin(oa["outcome"], FAILURES)
    fb = np.isin(ob["outcome"], FAILURES)
    verdict = np.where(consistent, "consistent", "differs").astype(object)
    side = np.full(len(verdict), "", dtype=object)
    both = fa & fb
    same = both & (oa["outcome"] == ob["outcome"])
    verdict[same] = "same_failure"
    verdict[both & ~same] = "differs"
    only_a = fa & ~fb
    only_b = fb & ~fa
    verdict[only_a] = oa["outcome"][only_a]
    side[only_a] = "a"
    verdict[only_b] = ob["outcome"][only_b]
    side[only_b] = "b"
    out["verdict"] = verdict
    out["failed_side"] = side
    out["disagree_on_convergence"] = (oa["outcome"] == "converged") != (ob["outcome"] == "converged")
    return out


def _observed_orders(mj_runs, ref_run, scales) -> tuple[np.ndarray, str]:
    # The mechanical variables only: the armature current's error is dominated by
    # its fast transient, which converges faster than first order.
    idx = [COMPARED["r"], COMPARED["theta"], COMPARED["alpha"]]
    def norm(dz):
        return np.sqrt(np.mean(np.sum((dz[:, :, idx] / scales) ** 2, axis=2), axis=1))
    if len(mj_runs) >= 3:
        e1 = norm(mj_runs[-2].z - mj_runs[-3].z)
        e2 = norm(mj_runs[-1].z - mj_runs[-2].z)
        method = "MuJoCo's own levels: log2(|x_h - x_h/2| / |x_h/2 - x_h/4|)"
    else:
        e1 = norm(mj_runs[-2].z - ref_run.z)
        e2 = norm(mj_runs[-1].z - ref_run.z)
        method = "approach to the redundant model: log2(|x_h - x_red| / |x_h/2 - x_red|)"
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log2(e1 / e2), method


class _Stage:
    """Progress of one stage of the sweep, forwarded to a reporter."""

    def __init__(self, reporter, name, weight_done, weight):
        self.reporter, self.name, self.done, self.weight = reporter, name, weight_done, weight

    def __call__(self, fraction):
        if self.reporter is not None:
            self.reporter(self.name, self.done + self.weight * fraction)


def run_validation(config: ValidateConfig, reporter=None) -> ValidationResult:
    """Run every model on every case; `reporter(stage, fraction_of_all)` is told progress."""
    p = config.params
    t_start = time.perf_counter()
    eq, des = design(p, config.equilibrium, config.r0,
                     q_weights=None if config.q is None else np.asarray(config.q),
                     r_weight=config.r, ball=config.ball)
    controller = LQRController(eq, des.K, p.voltage_limit)
    if config.ics is not None:
        x5 = np.asarray(config.ics, dtype=float)
        region = None
        deviations = x5 - eq.state[:5]
    else:
        region = sweep.default_region(p, eq.r)
        deviations = sweep.sample(region, config.cases, config.sampler, config.seed)
        x5 = eq.state[:5] + deviations
    initial = assemble_states(p, x5)
    result = ValidationResult(config=config, equilibrium=eq, K=des.K, region=region,
                              deviations=deviations, initial=initial)
    # Work weights: MuJoCo levels cost 1, 2, 4..; each reduced model ~ 3 (two levels).
    reduced = [m for m in config.models if m != "mujoco"]
    weights = {f"mujoco dt={dt:.3g}": 2.0**k for k, dt in enumerate(config.mujoco_timesteps)}
    for m in reduced:
        weights[m] = 3.0
    total = sum(weights.values())
    done = 0.0
    timings = {}
    mj_runs = []
    for k, dt in enumerate(config.mujoco_timesteps):
        stage = f"mujoco dt={dt:.3g}"
        t0 = time.perf_counter()
        options = SimOptions(timestep=dt, integrator=config.integrator, ball=config.ball)
        mj_runs.append(simulate_mujoco(
            p, initial, controller, duration=config.duration,
            control_period=config.control_period, sample_period=config.sample_period,
            options=options, nthread=config.nthread,
            progress=_Stage(reporter, stage, done / total, weights[stage] / total)))
        timings[stage] = time.perf_counter() - t0
        done += weights[stage]
    result.runs["mujoco"] = mj_runs
    substeps = int(round(config.control_period / config.reduced_step))
    for name in reduced:
        model = StandModel(name, p, ball=config.ball)
        z0 = model.assemble(x5)
        t0 = time.perf_counter()
        runs = []
        for level, sub in enumerate((substeps, 2 * substeps)):
            w = weights[name] * (1 if level == 0 else 2) / 3
            runs.append(model.simulate(z0, controller, duration=config.duration,
                                       control_period=config.control_period, substeps=sub,
                                       sample_period=config.sample_period,
                                       progress=_Stage(reporter, name, done / total, w / total)))
            done += w
        timings[name] = time.perf_counter() - t0
        result.runs[name] = runs
    for name, runs in result.runs.items():
        result.outcomes[name] = _outcome(_finest(runs), eq.state, p)
    t = mj_runs[-1].t
    order = NOMINAL_ORDER[config.integrator]
    mj_err = _self_error(mj_runs, order)
    red_err = {m: _self_error(result.runs[m], REDUCED_ORDER) for m in reduced}
    fs = safety_factor(config.levels)
    for name in reduced:
        result.pairs[f"mujoco~{name}"] = _compare(mj_runs, result.runs[name], mj_err,
                                                  red_err[name], result.outcomes["mujoco"],
                                                  result.outcomes[name], t, fs)
    if "redundant" in reduced and "multipliers" in reduced:
        result.pairs["redundant~multipliers"] = _compare(
            result.runs["redundant"], result.runs["multipliers"], red_err["redundant"],
            red_err["multipliers"], result.outcomes["redundant"], result.outcomes["multipliers"],
            t, safety_factor(2))
    if "redundant" in reduced:
        scales = np.array([max(region.half_widths[0], 1e-3) if region else 0.1,
                           0.1, 0.1 * p.d / p.L])
        result.orders, result.order_method = _observed_orders(mj_runs, _finest(result.runs["redundant"]), scales)
    timings["total"] = time.perf_counter() - t_start
    result.timings = timings
    return result


def pair_summary(result: ValidationResult, key: str) -> dict:
    """Aggregates of one model pair over all cases."""
    pr = result.pairs[key]
    verdicts, counts = np.unique(pr["verdict"].astype(str), return_counts=True)
    # Discrepancies over the cases both sides finished healthy; all cases when none did.
    ok = np.isin(pr["verdict"], ["consistent", "differs"])
    agg = {"verdicts": {str(v): int(c) for v, c in zip(verdicts, counts)},
           "cases": int(len(pr["verdict"])),
           "disagree_on_convergence": int(np.sum(pr["disagree_on_convergence"]))}
    for name in COMPARED:
        sel = ok if ok.any() else np.ones_like(ok)
        raw = pr[f"max_{name}"][sel]
        ext = pr[f"extrap_max_{name}"][sel]
        agg[name] = {
            "max_raw": float(raw.max()) if raw.size else None,
            "case_max_raw": int(np.flatnonzero(sel)[np.argmax(raw)]) if raw.size else None,
            "median_raw": float(np.median(raw)) if raw.size else None,
            "max_extrapolated": float(ext.max()) if ext.size else None,
            "max_numerical_error_a": float(pr[f"numerr_a_{name}"][sel].max()) if raw.size else None,
            "max_numerical_error_b": float(pr[f"numerr_b_{name}"][sel].max()) if raw.size else None,
        }
    return agg


def exit_code(result: ValidationResult) -> int:
    key = "mujoco~redundant"
    if key not in result.pairs:
        return 0
    verdict = result.pairs[key]["verdict"]
    return 0 if np.all(np.isin(verdict, ["consistent", "same_failure"])) else 1
