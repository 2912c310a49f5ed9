"""What a competent user would write without this project, doing validate's work, for any
mechanism.

The same work as ``harness validate`` at its settings: every case on MuJoCo at dt and
dt/2 and on each reduced model at two accuracy levels, under the same law with a
zero-order hold per period. The user has the equations of motion as NumPy functions
(we hand them the project's generated NumPy right-hand side, no compiled kernels:
writing those by hand is the modelling, not the orchestration this baseline measures)
and MuJoCo's Python API.

* MuJoCo: one ``MjData`` per case stepped with ``mj_step`` in a Python loop, the law
  evaluated in NumPy once per period (the textbook loop).
* Reduced models, the faster of two plain integrations per model:

  - ``solve_ivp`` (LSODA and DOP853; whichever is faster) case by case, one call per
    period (the input jumps there), at rtol 1e-9 / 1e-10 and atol 1e-12 (the two
    accuracy levels);
  - classical RK4 vectorized over all cases in NumPy at the harness's own two steps
    (the model's first pair (4h/3, h) where it has one, else (h, h/2)).

Each part is timed on a subset (cases, horizon) and scaled per case and per simulated
second: every part's cost is affine in both with no start-up worth counting (no pool,
no code generation), so the scaling favours the baseline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.integrate import solve_ivp

from ..forms import columns_of, runner
from ..mechanisms.state_map import addresses
from ..pipeline.cases import prepare
from ..pipeline.config import SweepConfig
from ..plant import mujoco_model, mujoco_state
from ..runs import start_of

__all__ = ["BaselineFigures", "measure_baseline"]

SOLVE_IVP_TOLERANCES = ((1e-9, 1e-12), (1e-10, 1e-12))


@dataclass(frozen=True)
class BaselineFigures:
    """Seconds per case-second (wall, one core) of each part of the baseline."""

    mujoco: float
    reduced: dict            # model -> (method, s per case-second)
    solve_ivp: dict          # model -> {method: s per case-second}
    rk4_vectorized: dict     # model -> s per case-second (over `rk4_cases` cases)
    rk4_cases: int

    @property
    def total(self) -> float:
        return self.mujoco + sum(v for _, v in self.reduced.values())

    def as_dict(self) -> dict:
        return {"mujoco_s_per_case_second": self.mujoco,
                "reduced": {m: {"method": k, "s_per_case_second": v}
                            for m, (k, v) in self.reduced.items()},
                "solve_ivp_s_per_case_second": self.solve_ivp,
                "rk4_vectorized_s_per_case_second": self.rk4_vectorized,
                "rk4_cases": self.rk4_cases, "total_s_per_case_second": self.total}


def _law(config: SweepConfig):
    law = config.law
    nu = len(config.mechanism.inputs)
    if law is None:
        return (lambda t, z: np.zeros((np.atleast_2d(z).shape[0], nu))), config.sample_period
    return law, law.control_period


def mujoco_loop(config: SweepConfig, x: np.ndarray, duration: float) -> float:
    """Wall seconds: each case in its own MjData at every timestep level, Python loop."""
    m = config.mechanism
    law, period = _law(config)
    periods = int(round(duration / period))
    start = start_of(m, config.params, x).reported
    t0 = time.perf_counter()
    for setup in config.mujoco_setups:
        model = mujoco_model(m, config.params, setup)
        where = addresses(m, model)
        q, v, a = mujoco_state(m, config.params, model, start)
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in m.plant.actuators]
        sub = int(round(period / setup.timestep))
        for k in range(len(x)):
            data = mujoco.MjData(model)
            data.qpos[:], data.qvel[:] = q[k], v[k]
            if model.na:
                data.act[:] = a[k]
            for j in range(periods):
                z = where.read(data.qpos[None], data.qvel[None], data.act[None])
                u = law(j * period, z)[0]
                for i, aid in enumerate(ids):
                    data.ctrl[aid] = u[i]
                for _ in range(sub):
                    mujoco.mj_step(model, data)
    return time.perf_counter() - t0


def solve_ivp_loop(config: SweepConfig, name: str, x: np.ndarray, duration: float,
                   method: str) -> float:
    """Wall seconds: `method` case by case, one call per period, two tolerances."""
    law, period = _law(config)
    run = runner(config.mechanism, name, config.params)
    nm, p = run.numeric, run.p
    z0 = run.internal_state(start_of(config.mechanism, config.params, x, model=name).z0)
    periods = int(round(duration / period))
    t0 = time.perf_counter()
    for rtol, atol in SOLVE_IVP_TOLERANCES:
        for k in range(len(x)):
            z = z0[k].copy()
            for j in range(periods):
                cols = columns_of(nm, z[None, None, :], p, run.multiplier_form)[:, 0]
                u = law(j * period, cols)
                sol = solve_ivp(lambda t, y: run.rhs(y[None, :], u)[0], (0.0, period), z,
                                method=method, rtol=rtol, atol=atol)
                z = sol.y[:, -1]
    return time.perf_counter() - t0


def rk4_vectorized(config: SweepConfig, name: str, x: np.ndarray, duration: float) -> float:
    """Wall seconds: classical RK4 over all cases at once, at the harness's own steps: the
    model's first pair (4h/3, h) where it has one (the few cases validate refines aside),
    else h and h/2."""
    law, period = _law(config)
    run = runner(config.mechanism, name, config.params)
    nm, p = run.numeric, run.p
    z0 = run.internal_state(start_of(config.mechanism, config.params, x, model=name).z0)
    periods = int(round(duration / period))
    steps = config.reduced_first_steps(name) or (config.reduced_step, config.reduced_step / 2)
    t0 = time.perf_counter()
    for step in steps:
        sub = int(round(period / step))
        h = period / sub
        z = z0.copy()
        for j in range(periods):
            u = law(j * period, columns_of(nm, z[:, None, :], p, run.multiplier_form)[:, 0])
            for _ in range(sub):
                # The runner's RK4 step (a ranged actuator state's projected one too).
                z = run.step(z, u, h, scheme="rk4")
    return time.perf_counter() - t0


def measure_baseline(config: SweepConfig, *, mujoco_cases: int = 2,
                     mujoco_duration: float = 0.25, ivp_cases: int = 1,
                     ivp_duration: float | None = None, rk4_duration: float | None = None,
                     progress=None) -> BaselineFigures:
    """Time every part on a subset of `config`'s cases; figures per case-second."""
    _, period = _law(config)
    ivp_duration = ivp_duration or max(period, 0.02 * config.duration)
    rk4_duration = rk4_duration or max(period, 0.05 * config.duration)
    ivp_duration = period * max(1, round(ivp_duration / period))
    rk4_duration = period * max(1, round(rk4_duration / period))
    mujoco_duration = period * max(1, round(mujoco_duration / period))
    _, _, x_all = prepare(config)

    def say(text):
        if progress is not None:
            progress(text)
    say(f"baseline: MuJoCo, {mujoco_cases} cases x {mujoco_duration:g} s in a Python loop")
    mj = mujoco_loop(config, x_all[:mujoco_cases], mujoco_duration) / (
        mujoco_cases * mujoco_duration)
    ivp, rk4, best = {}, {}, {}
    for name in config.reduced_models:
        ivp[name] = {}
        for method in ("LSODA", "DOP853"):
            say(f"baseline: {name}, solve_ivp {method}, {ivp_cases} case x {ivp_duration:g} s")
            ivp[name][method] = solve_ivp_loop(config, name, x_all[:ivp_cases], ivp_duration,
                                               method) / (ivp_cases * ivp_duration)
        say(f"baseline: {name}, NumPy RK4 over {len(x_all)} cases x {rk4_duration:g} s")
        rk4[name] = rk4_vectorized(config, name, x_all, rk4_duration) / (
            len(x_all) * rk4_duration)
        fastest = min(ivp[name], key=ivp[name].get)
        best[name] = (("rk4_vectorized", rk4[name]) if rk4[name] <= ivp[name][fastest]
                      else (f"solve_ivp_{fastest}", ivp[name][fastest]))
    return BaselineFigures(mujoco=mj, reduced=best, solve_ivp=ivp, rk4_vectorized=rk4,
                           rk4_cases=len(x_all))
