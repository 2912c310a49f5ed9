"""`harness bench --precision`: MuJoCo's work-precision diagram for this mechanism.

Each MuJoCo setup (motor model x integrator) runs the same closed-loop cases (the
default validate region's first Sobol cases, under the default LQR law with
zero-order hold at 1 ms) at a ladder of timesteps. Its error is the largest
deviation in theta (and r) from a reference: the redundant reduced model with
classical RK4 at 128 steps per control period (h = 7.8 us; 64 against 128 steps differ
by ~3e-9 rad, far below every setup's error here). Its cost is the wall time per
simulated case-second of the batched run on one thread, all setups measured in
the same process, one after another, so their ratios are comparable.
The observed order between successive timesteps is log2(e(dt) / e(dt/2)).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from reduced_model.params import PRESETS
from reduced_model.stand import StandModel, assemble_states
from reduced_model.stand_control import LQRController

from .mujoco_model import SimOptions, build_model
from .plant import simulate_mujoco
from .validate import ValidateConfig, prepare

__all__ = ["SETUPS", "PrecisionRow", "work_precision", "figure"]

CONTROL_PERIOD = 1e-3
REFERENCE_SUBSTEPS = 128

#: (label, motor, integrator, timesteps in s; all divide the 1 ms control period).
SETUPS = (
    ("dcmotor + Euler (legacy default)", "dcmotor", "euler",
     (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5)),
    ("dcmotor + implicitfast", "dcmotor", "implicitfast",
     (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5)),
    ("current ODE + Euler", "current-ode", "euler",
     (1.25e-4, 6.25e-5, 3.125e-5, 1.5625e-5)),
    ("current ODE + RK4 (default)", "current-ode", "rk4",
     (1 / 6000, 1 / 7000, 1.25e-4, 6.25e-5, 3.125e-5)),
)


@dataclass(frozen=True)
class PrecisionRow:
    setup: str
    motor: str
    integrator: str
    dt: float
    max_error_theta: float       # rad, over cases and samples
    max_error_r: float           # m
    cost: float                  # wall s per simulated case-second (one thread)
    observed_order: float | None  # from this dt to the next finer one
    failed: int                  # cases that failed (NaN: unstable step)


def work_precision(cases: int = 8, duration: float = 1.0, progress=None) -> list[PrecisionRow]:
    p = PRESETS["quanser"]
    config = ValidateConfig(params=p, params_label="quanser", cases=cases, duration=duration)
    prep = prepare(config)
    controller = LQRController(prep.equilibrium, prep.K, p.voltage_limit)
    x5 = prep.equilibrium.state[:5] + prep.deviations
    z0 = assemble_states(p, x5)
    ref = StandModel("redundant", p).simulate(
        z0, controller, duration=duration, control_period=CONTROL_PERIOD,
        substeps=REFERENCE_SUBSTEPS, sample_period=config.sample_period).z
    rows = []
    total = sum(len(s[3]) for s in SETUPS)
    for label, motor, integrator, dts in SETUPS:
        errors = []
        for dt in dts:
            options = SimOptions(timestep=dt, integrator=integrator, motor=motor)
            model = build_model(p, options)
            t0 = time.perf_counter()
            with np.errstate(all="ignore"):
                tr = simulate_mujoco(p, z0, controller, duration=duration,
                                     control_period=CONTROL_PERIOD,
                                     sample_period=config.sample_period, options=options,
                                     nthread=1, model=model)
            cost = (time.perf_counter() - t0) / (cases * duration)
            failed = int(np.sum(tr.failure != ""))
            d = np.abs(tr.z - ref)
            e_th = float(np.nanmax(d[..., 2])) if not failed else float("nan")
            e_r = float(np.nanmax(d[..., 0])) if not failed else float("nan")
            errors.append(e_th)
            rows.append(PrecisionRow(label, motor, integrator, dt, e_th, e_r, cost, None, failed))
            if progress:
                progress("work-precision", len(rows) / total)
        for k in range(len(dts) - 1):
            i = len(rows) - len(dts) + k
            e1, e2 = errors[k], errors[k + 1]
            ratio = dts[k] / dts[k + 1]
            order = (float(np.log(e1 / e2) / np.log(ratio))
                     if np.isfinite(e1) and np.isfinite(e2) and e2 > 0 else None)
            rows[i] = PrecisionRow(**{**rows[i].__dict__, "observed_order": order})
    return rows


def figure(rows: list[PrecisionRow], path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 5))
    markers = "osD^v"
    for k, label in enumerate(dict.fromkeys(r.setup for r in rows)):
        sel = [r for r in rows if r.setup == label and np.isfinite(r.max_error_theta)]
        if not sel:
            continue
        x = [r.cost for r in sel]
        y = [r.max_error_theta for r in sel]
        orders = [r.observed_order for r in sel if r.observed_order is not None]
        # The order over the finest two halvings: the asymptotic one (a step near
        # RK4's stability limit gives no order worth quoting).
        tail = orders[-2:]
        span = f"observed order {min(tail):.2f}-{max(tail):.2f}" if tail else ""
        ax.loglog(x, y, marker=markers[k % len(markers)], label=f"{label}; {span}")
        for r in sel:
            ax.annotate(f"{r.dt * 1e6:.4g}", (r.cost, r.max_error_theta), fontsize=7,
                        textcoords="offset points", xytext=(4, 3))
    ax.set_xlabel("wall seconds per simulated case-second (one thread)")
    ax.set_ylabel("max |theta - reference| [rad]")
    ax.set_title("MuJoCo work-precision, Ball-and-Beam under LQR (labels: dt in us)",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
