r"""`harness validate --mechanism NAME` for any mechanism without a command line of
its own (every one but the Ball-and-Beam, :mod:`harness.mechanisms.ballbeam`):
MuJoCo against the engine's two forms over a region of initial states, open loop
or under the mechanism's control law (its controller hook), held alike on every
model.

The same verdict as the Ball-and-Beam's (:mod:`harness.comparison`): MuJoCo runs at
``dt, dt/2, ...`` (nominal order p of the setup, 2 for RK4 with the loop
constraints' time constant tied to 2 dt), each reduced model (classical RK4,
order 4) at ``h`` and ``h/2``; :math:`\varepsilon = (x_{fine} - x_{coarse})/(2^p - 1)`
estimates each side's error, and a pair is ``consistent`` on a case when, for
every compared variable, the largest discrepancy over the horizon is within
:math:`F_s \max|\varepsilon_a| + 2\max|\varepsilon_b| + \tau_v` (Roache's safety
factor, 3 for two levels, 1.25 for three or more; :math:`\tau_v` the
mechanism's floors). Also reported per case: the discrepancy with both sides
extrapolated to zero step (for MuJoCo, the bias its soft constraints leave as
dt -> 0 plus what the extrapolation misses), and MuJoCo's observed order of
approach to the redundant model extrapolated to zero step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import runs as mr
from . import sweep
from .comparison import (PairMetrics, Verdict, chunks, compare_pair, concatenate, levels_disagree,
                         observed_orders, running_samples, safety_factor, self_error)
from .mechanisms.base import Mechanism, Trajectories

__all__ = ["Verdict", "SweepConfig", "SweepResult", "CasesRun", "run", "run_cases",
           "MODELS"]

MODELS = ("mujoco", "redundant", "multipliers")
#: Below this many samples over the horizon the error estimates, taken pointwise at
#: the samples, can miss the error between them: a probe saw 4 samples over 0.2 s
#: give `differs` where 20 gave `consistent`, with observed orders down to -0.6.
MIN_SAMPLES = 20


@dataclass(frozen=True)
class SweepConfig(sweep.LevelsAndPairs):
    mechanism: Mechanism
    params: object
    params_label: str
    cases: int = 32
    sampler: str = "sobol"
    seed: int = 0
    duration: float | None = None
    sample_period: float | None = None
    dt: float | None = None
    levels: int = 2
    reduced_step: float | None = None
    models: tuple = MODELS
    nthread: int = 0
    #: Cases per task on an executor (0: all in one); results do not depend on it.
    chunk_size: int = 0

    def __post_init__(self):
        m = self.mechanism
        for name, default in (("duration", m.duration), ("sample_period", m.sample_period),
                              ("dt", m.dt), ("reduced_step", m.reduced_step)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)

    def as_dict(self) -> dict:
        m = self.mechanism
        return {"mechanism": m.name, "params": self.params_label, "cases": self.cases,
                "sampler": self.sampler, "seed": self.seed, "duration": self.duration,
                "sample_period": self.sample_period, "dt": self.dt, "levels": self.levels,
                "mujoco_timesteps": self.mujoco_timesteps, "mujoco_integrator":
                m.mujoco_integrator, "mujoco_order": m.mujoco_order,
                "reduced_steps": [self.reduced_step, self.reduced_step / 2],
                "reduced_order": mr.REDUCED_ORDER, "models": list(self.models),
                "region": {a.name: a.half_width for a in self.region},
                **({"region_below": {a.name: a.low for a in self.region}}
                   if any(a.below is not None for a in self.region) else {}),
                "floors": dict(m.compared), "control_period": self.control_period}

    @property
    def samples(self) -> int:
        """Samples over the horizon, after t = 0."""
        return int(round(self.duration / self.sample_period))

    def warnings(self) -> list[str]:
        """What makes this configuration's verdicts less trustworthy than they look."""
        out = []
        if self.samples < MIN_SAMPLES:
            out.append(f"only {self.samples} samples over the horizon (--duration "
                       f"{self.duration:g} / --sample {self.sample_period:g}): the error "
                       f"estimates are taken at the samples and can miss the error between "
                       f"them; at least {MIN_SAMPLES} are advised")
        return out

    @property
    def region(self):
        """The sweep region's axes (the mechanism's default for these parameters)."""
        return self.mechanism.region_axes(self.params)

    @property
    def control_period(self) -> float | None:
        """The control law's period (s), None when open loop."""
        law = mr.control_law(self.mechanism, self.params)
        return None if law is None else float(law.control_period)


@dataclass
class SweepResult:
    config: SweepConfig
    deviations: np.ndarray                  # cases x len(region)
    initial: np.ndarray                     # cases x state_names
    t: np.ndarray
    finest: dict[str, Trajectories]         # model -> finest run
    errors: dict[str, np.ndarray]           # model -> error estimate of its finest run
    pairs: dict[str, PairMetrics] = field(default_factory=dict)
    orders: np.ndarray | None = None
    timings: dict = field(default_factory=dict)
    typical: int = 0


@dataclass
class CasesRun:
    """Every model at every level on some cases (:func:`run_cases`)."""

    finest: dict[str, Trajectories]         # model -> its finest run
    errors: dict[str, np.ndarray]           # model -> error estimate of that run
    pairs: dict[str, PairMetrics]
    orders: np.ndarray | None               # MuJoCo's observed order per case
    timings: dict[str, float]               # model -> seconds


def _initial_states(config: SweepConfig, deviations: np.ndarray) -> np.ndarray:
    m, p = config.mechanism, config.params
    q0, v0, x0 = m.nominal_state(p)
    n = m.n_independent
    qi = np.tile(q0[:n], (len(deviations), 1))
    vi = np.tile(v0[:n], (len(deviations), 1))
    xi = np.tile(x0, (len(deviations), 1))
    names = [c.name for c in m.coordinates[:n]]
    rates = [r.name for r in m.rates[:n]]
    acts = [a.name for a in m.actuator_states]
    for k, axis in enumerate(config.region):
        if axis.name in names:
            qi[:, names.index(axis.name)] += deviations[:, k]
        elif axis.name in rates:
            vi[:, rates.index(axis.name)] += deviations[:, k]
        elif axis.name in acts:
            xi[:, acts.index(axis.name)] += deviations[:, k]
        else:
            raise ValueError(f"{m.name}: region axis {axis.name!r} is not an independent "
                             f"coordinate, rate or actuator state "
                             f"({', '.join(names + rates + acts)})")
    return mr.assemble(m, p, qi, vi, actuators=xi)


def run_cases(config: SweepConfig, z0: np.ndarray, reporter=None) -> CasesRun:
    """Every model at every level on the cases `z0` (batch x state): the finest runs,
    the error estimates, the pair metrics and MuJoCo's observed orders. Row-wise: a
    case's results do not depend on the batch it runs in, so any chunking and any
    executor give the same numbers. `reporter(stage, fraction)` hears progress."""
    m = config.mechanism
    steps = {"mujoco": sum(2**k for k in range(config.levels))}
    steps.update({r: 0.3 * 3 for r in config.reduced_models})
    total = sum(steps.values())
    done = [0.0]

    def stage(weight):
        if reporter is None:
            return None
        start = done[0]
        done[0] += weight
        return lambda f: reporter("sweep", (start + weight * f) / total)

    runs, timings = {}, {}
    if "mujoco" in config.models:
        t0 = time.perf_counter()
        runs["mujoco"] = [mr.simulate_mujoco(m, config.params, z0, duration=config.duration,
                                             sample_period=config.sample_period, dt=dt,
                                             nthread=config.nthread,
                                             progress=stage(2.0**k))
                          for k, dt in enumerate(config.mujoco_timesteps)]
        timings["mujoco"] = time.perf_counter() - t0
    for name in config.reduced_models:
        t0 = time.perf_counter()
        runs[name] = [mr.simulate_reduced(m, name, config.params, z0, duration=config.duration,
                                          sample_period=config.sample_period, step=h,
                                          progress=stage(0.3 * (1 + k)))
                      for k, h in enumerate((config.reduced_step, config.reduced_step / 2))]
        timings[name] = time.perf_counter() - t0
    errors = {}
    for name, levels in runs.items():
        order = m.mujoco_order if name == "mujoco" else mr.REDUCED_ORDER
        errors[name] = self_error(levels, order)
    finest = {name: levels[-1] for name, levels in runs.items()}
    pairs = {}
    for key in config.pair_keys:
        a, b = key.split("~")
        fs = safety_factor(config.levels) if a == "mujoco" else safety_factor(2)
        pairs[key] = compare_pair(
            finest[a].z, finest[b].z, errors[a], errors[b],
            columns={name: m.column[name] for name in m.compared}, floors=m.compared,
            t=finest[a].t, fs=fs, running=running_samples(runs[a]) & running_samples(runs[b]),
            fail_a=finest[a].failure.astype(str), fail_b=finest[b].failure.astype(str),
            failed_at_a=finest[a].failed_at, failed_at_b=finest[b].failed_at,
            undecided=levels_disagree(runs[a]) | levels_disagree(runs[b]))
    orders = None
    if "mujoco" in runs and "redundant" in runs:
        scales = m.order_scales_for(config.params)
        # Over the samples both are running (a failed run is frozen), as the verdict.
        orders = observed_orders([r.z for r in runs["mujoco"]],
                                 finest["redundant"].z + errors["redundant"],
                                 [m.column[c] for c in scales],
                                 np.array(list(scales.values()), dtype=float),
                                 running_samples(runs["mujoco"])
                                 & running_samples(runs["redundant"]))
    return CasesRun(finest=finest, errors=errors, pairs=pairs, orders=orders, timings=timings)


def _concat_trajectories(parts: list[Trajectories]) -> Trajectories:
    first = parts[0]
    return Trajectories(model=first.model, t=first.t,
                        z=np.concatenate([p.z for p in parts]),
                        residual=np.concatenate([p.residual for p in parts]),
                        failure=np.concatenate([p.failure for p in parts]),
                        failed_at=np.concatenate([p.failed_at for p in parts]),
                        steps=first.steps)


def run(config: SweepConfig, reporter=None, *, executor=None) -> SweepResult:
    """The whole sweep: in this process (MuJoCo's batch uses `nthread` threads), or in
    chunks of `config.chunk_size` cases on `executor` (a process pool, Dask). The
    results are the same whatever the executor and the chunking."""
    from . import executors
    t_start = time.perf_counter()
    axes = config.region
    region = sweep.Region(tuple(a.half_width for a in axes),
                          below=tuple(a.low for a in axes)
                          if any(a.below is not None for a in axes) else None)
    deviations = sweep.sample(region, config.cases, config.sampler, config.seed)
    z0 = _initial_states(config, deviations)
    scale = np.asarray(region.half_widths)
    norm = np.linalg.norm(deviations / scale, axis=1)
    typical = int(np.argsort(norm, kind="stable")[(len(norm) - 1) // 2])
    size = config.chunk_size or len(z0)
    pieces = chunks(len(z0), size)
    if executor is None and len(pieces) == 1:
        parts = [run_cases(config, z0, reporter)]
    else:
        futures = [executors.submit(executor, run_cases, config, z0[ids]) for ids in pieces]
        parts = []
        for k, fut in enumerate(futures):
            parts.append(fut.result())
            if reporter is not None:
                reporter("sweep", (k + 1) / len(futures))
    finest = {name: _concat_trajectories([p.finest[name] for p in parts])
              for name in parts[0].finest}
    errors = {name: np.concatenate([p.errors[name] for p in parts]) for name in finest}
    t = next(iter(finest.values())).t
    result = SweepResult(config=config, deviations=deviations, initial=finest[
        next(iter(finest))].z[:, 0], t=t, finest=finest, errors=errors, typical=typical)
    for key in parts[0].pairs:
        result.pairs[key] = concatenate([p.pairs[key] for p in parts])
    if parts[0].orders is not None:
        result.orders = np.concatenate([p.orders for p in parts])
    timings = {name: sum(p.timings[name] for p in parts) for name in parts[0].timings}
    timings["total"] = time.perf_counter() - t_start
    result.timings = timings
    return result


def exit_code(result: SweepResult) -> int:
    pr = result.pairs.get("mujoco~redundant")
    if pr is None:
        return 0
    return 0 if pr.agrees().all() else 1
