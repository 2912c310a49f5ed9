"""What a competent user would write without this project, doing validate's work.

The same work as ``harness validate`` at its settings: every case on MuJoCo at
dt and dt/2 and on each reduced model at two accuracy levels, under the same
LQR law with a zero-order hold per control period. The user has the equations
of motion as NumPy functions (we hand them the project's generated NumPy
right-hand side, no compiled kernels: writing those by hand is the modelling,
not the orchestration this baseline measures) and MuJoCo's Python API.

* MuJoCo: one ``MjData`` per case stepped with ``mj_step`` in a Python loop, the
  LQR evaluated in NumPy once per control period (the textbook loop).
* Reduced models, the faster of two plain integrations per model:

  - ``solve_ivp`` (LSODA and DOP853; whichever is faster) case by case, one
    call per control period (the input jumps there), at rtol 1e-9 / 1e-10 and
    atol 1e-12 (the two accuracy levels);
  - classical RK4 vectorized over all cases in NumPy at the harness's own two
    steps (h, h/2), the harness's own scheme there (StandModel.integrator_for).

Each part is timed on a subset (cases, horizon) and scaled per case and per
simulated second: every part's cost is affine in both with no start-up worth
counting (no pool, no code generation), so the scaling favours the baseline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.integrate import solve_ivp

from reduced_model.stand import StandModel
from reduced_model.stand_control import LQRController

from .mujoco_model import SimOptions, build_model
from .plant import StateMap, mujoco_initial_state
from .validate import ValidateConfig, prepare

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


def mujoco_loop(config: ValidateConfig, ctrl, x5: np.ndarray, duration: float) -> float:
    """Wall seconds: each case in its own MjData at every timestep level, Python loop."""
    periods = int(round(duration / config.control_period))
    t0 = time.perf_counter()
    for dt in config.mujoco_timesteps:
        model = build_model(config.params, SimOptions(timestep=dt, integrator=config.integrator,
                                                      motor=config.motor))
        sm = StateMap.of(model)
        q, v, a = mujoco_initial_state(config.params, model,
                                       StandModel("redundant", config.params).assemble(x5))
        sub = int(round(config.control_period / dt))
        for k in range(len(x5)):
            data = mujoco.MjData(model)
            data.qpos[:], data.qvel[:], data.act[:] = q[k], v[k], a[k]
            for _ in range(periods):
                z = sm.reduced(data.qpos[None], data.qvel[None], data.act[None])
                data.ctrl[:] = ctrl(0.0, z)[0]
                for _ in range(sub):
                    mujoco.mj_step(model, data)
    return time.perf_counter() - t0


def solve_ivp_loop(config: ValidateConfig, ctrl, name: str, x5: np.ndarray, duration: float,
                   method: str) -> float:
    """Wall seconds: `method` case by case, one call per control period, two tolerances."""
    model = StandModel(name, config.params)
    z0 = model.internal_state(model.assemble(x5))
    periods = int(round(duration / config.control_period))
    t0 = time.perf_counter()
    for rtol, atol in SOLVE_IVP_TOLERANCES:
        for k in range(len(x5)):
            z = z0[k].copy()
            for _ in range(periods):
                u = ctrl(0.0, z[None, :6])
                sol = solve_ivp(lambda t, y: model.rhs(y[None, :], u)[0],
                                (0.0, config.control_period), z, method=method, rtol=rtol,
                                atol=atol)
                z = sol.y[:, -1]
    return time.perf_counter() - t0


def rk4_vectorized(config: ValidateConfig, ctrl, name: str, x5: np.ndarray,
                   duration: float) -> float:
    """Wall seconds: classical RK4 over all cases at once, at steps h and h/2."""
    model = StandModel(name, config.params)
    z0 = model.internal_state(model.assemble(x5))
    periods = int(round(duration / config.control_period))
    base = int(round(config.control_period / config.reduced_step))
    t0 = time.perf_counter()
    for sub in (base, 2 * base):
        h = config.control_period / sub
        z = z0.copy()
        for _ in range(periods):
            u = ctrl(0.0, z[:, :6])
            for _ in range(sub):
                k1 = model.rhs(z, u)
                k2 = model.rhs(z + 0.5 * h * k1, u)
                k3 = model.rhs(z + 0.5 * h * k2, u)
                k4 = model.rhs(z + h * k3, u)
                z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return time.perf_counter() - t0


def measure_baseline(config: ValidateConfig, *, mujoco_cases: int = 2,
                     mujoco_duration: float = 0.25, ivp_cases: int = 1,
                     ivp_duration: float = 0.02, rk4_duration: float = 0.1,
                     progress=None) -> BaselineFigures:
    """Time every part on a subset of `config`'s cases; figures per case-second."""
    prep = prepare(replace(config, duration=max(mujoco_duration, ivp_duration, rk4_duration)))
    x5_all = prep.equilibrium.state[:5] + prep.deviations
    ctrl = LQRController(prep.equilibrium, prep.K, config.params.voltage_limit)

    def say(text):
        if progress is not None:
            progress(text)
    say(f"baseline: MuJoCo, {mujoco_cases} cases x {mujoco_duration} s in a Python loop")
    mj = mujoco_loop(config, ctrl, x5_all[:mujoco_cases], mujoco_duration) / (
        mujoco_cases * mujoco_duration)
    ivp, rk4, best = {}, {}, {}
    for name in config.reduced_models:
        ivp[name] = {}
        for method in ("LSODA", "DOP853"):
            say(f"baseline: {name}, solve_ivp {method}, {ivp_cases} case x {ivp_duration} s")
            ivp[name][method] = solve_ivp_loop(config, ctrl, name, x5_all[:ivp_cases],
                                               ivp_duration, method) / (ivp_cases * ivp_duration)
        say(f"baseline: {name}, NumPy RK4 over {len(x5_all)} cases x {rk4_duration} s")
        rk4[name] = rk4_vectorized(config, ctrl, name, x5_all, rk4_duration) / (
            len(x5_all) * rk4_duration)
        fastest = min(ivp[name], key=ivp[name].get)
        best[name] = (("rk4_vectorized", rk4[name]) if rk4[name] <= ivp[name][fastest]
                      else (f"solve_ivp_{fastest}", ivp[name][fastest]))
    return BaselineFigures(mujoco=mj, reduced=best, solve_ivp=ivp, rk4_vectorized=rk4,
                           rk4_cases=len(x5_all))
