"""`harness bench --precision`: MuJoCo's work-precision diagram for any mechanism.

Each MuJoCo setup (drive model x integrator) runs the same cases (the default
validate region's first Sobol cases, under the mechanism's law with its zero-order
hold) at a ladder of timesteps. Its error is the largest deviation of each compared
variable from a reference: the redundant reduced model with classical RK4 at 128 steps
per period (far below every setup's error). Its cost is the wall time per simulated
case-second of the batched run on one thread, all setups measured in the same process,
one after another, so their ratios are comparable. The observed order between
successive timesteps is log(e(dt) / e(dt')) / log(dt / dt').

Setups: with DC drives, MuJoCo's own dcmotor with Euler (the legacy default) and with
implicitfast, at the period over 1, 2, .., 16; the current as an ordinary state with
Euler at the default dt over 1..8 and with RK4 at the two coarsest divisors of the
period below RK4's stability limit on the armature poles, then the default dt over
1, 2, 4. Without drives: RK4, Euler and implicitfast at the default dt over 1..8.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..drives import stability_limit
from ..pipeline.cases import prepare
from ..pipeline.config import SweepConfig
from ..plant import MujocoSetup, mujoco_model, simulate_mujoco
from ..runs import simulate_reduced, start_of

__all__ = ["PrecisionRow", "setups", "work_precision"]

REFERENCE_SUBSTEPS = 128


@dataclass(frozen=True)
class PrecisionRow:
    setup: str
    motor: str | None
    integrator: str
    dt: float
    errors: dict                 # compared variable -> max |x - reference|
    cost: float                  # wall s per simulated case-second (one thread)
    observed_order: float | None  # from this dt to the next finer one
    failed: int                  # cases that failed (NaN: unstable step)
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        out = {"setup": self.setup, "motor": self.motor, "integrator": self.integrator,
               "dt": self.dt, "cost": self.cost, "observed_order": self.observed_order,
               "failed": self.failed}
        out.update({f"max_error_{k}": v for k, v in self.errors.items()})
        return out


def setups(config: SweepConfig) -> list[tuple[str, str | None, str, tuple[float, ...]]]:
    """(label, drive model, integrator, timesteps) of the diagram (see the module doc)."""
    m = config.mechanism
    period = config.period
    dt = config.plant_setup.dt if config.plant_setup.drive != "dcmotor" else m.default_plant.dt
    if m.plant.drives:
        limit = stability_limit(m.plant.drives, config.params, "rk4")
        n = int(np.floor(period / limit)) + 1
        rk4 = tuple(period / k for k in (n, n + 1) if period / k > dt) + (dt, dt / 2, dt / 4)
        euler_limit = stability_limit(m.plant.drives, config.params, "euler")
        return [("dcmotor + Euler (legacy default)", "dcmotor", "euler",
                 tuple(period / 2**k for k in range(5))),
                ("dcmotor + implicitfast", "dcmotor", "implicitfast",
                 tuple(period / 2**k for k in range(5))),
                ("current ODE + Euler", "current-ode", "euler",
                 tuple(d for d in (dt / 2**k for k in range(4)) if d < euler_limit)),
                ("current ODE + RK4 (default)", "current-ode", "rk4", rk4)]
    ladder = tuple(dt / 2**k for k in range(4))
    return [(f"{name}", None, name, ladder) for name in ("rk4", "euler", "implicitfast")]


def work_precision(config: SweepConfig, progress=None) -> list[PrecisionRow]:
    m = config.mechanism
    _, _, x = prepare(config)
    law = config.law
    period = config.period
    begin = start_of(m, config.params, x)
    start = begin.reported
    ref = simulate_reduced(m, "redundant", config.params, begin.z0,
                           duration=config.duration, sample_period=config.sample_period,
                           step=period / REFERENCE_SUBSTEPS, scheme="rk4", law=law).z
    rows = []
    plan = setups(config)
    total = sum(len(s[3]) for s in plan)
    for label, drive, integrator, dts in plan:
        errors = []
        for dt in dts:
            setup = MujocoSetup(timestep=dt, integrator=integrator, drive=drive)
            model = mujoco_model(m, config.params, setup)
            t0 = time.perf_counter()
            with np.errstate(all="ignore"):
                tr = simulate_mujoco(m, config.params, start, duration=config.duration,
                                     sample_period=config.sample_period, setup=setup, law=law,
                                     nthread=1, model=model)
            cost = (time.perf_counter() - t0) / (len(x) * config.duration)
            failed = int(np.sum(tr.failure != ""))
            d = np.abs(tr.z - ref)
            errs = {v: (float(np.nanmax(d[..., m.column[v]])) if not failed else float("nan"))
                    for v in m.defaults.compared}
            errors.append(errs[m.worst_by])
            rows.append(PrecisionRow(label, drive, integrator, dt, errs, cost, None, failed))
            if progress:
                progress("work-precision", len(rows) / total)
        for k in range(len(dts) - 1):
            i = len(rows) - len(dts) + k
            e1, e2 = errors[k], errors[k + 1]
            ratio = dts[k] / dts[k + 1]
            order = (float(np.log(e1 / e2) / np.log(ratio))
                     if np.isfinite(e1) and np.isfinite(e2) and e2 > 0 else None)
            rows[i] = replace(rows[i], observed_order=order)
    return rows
