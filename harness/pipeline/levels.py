"""Every model of a sweep on a batch of cases at its steps: MuJoCo at its timestep levels
(:func:`mujoco_levels`), a reduced model at its steps (:func:`reduced_levels`, or each
case at its own step, :func:`reduced_at`), from the cases' absolute initial values."""

from __future__ import annotations

import numpy as np

from ..comparison import EVENT_WINDOW_STEPS
from ..plant import simulate_mujoco
from ..runs import simulate_reduced, start_of
from ..trajectories import Trajectories
from .config import SweepConfig

__all__ = ["mujoco_levels", "reduced_levels", "reduced_at", "mujoco_start", "event_probes"]


def _no_progress(level: int):
    return None


def mujoco_start(config: SweepConfig, x: np.ndarray) -> np.ndarray:
    """MuJoCo's start (reported columns, on the mechanism's constraints) of absolute
    initial values `x` (rows x independent_names)."""
    return start_of(config.mechanism, config.params, x).reported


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


def event_probes(config: SweepConfig) -> tuple:
    """The delays after an exact impact at which its rate change is recorded for a
    mechanism with limits (none otherwise): where each MuJoCo model compared with it
    measures its jump, EVENT_WINDOW_STEPS of its own step after its entry (the accurate
    setup's finest step, the file's own)."""
    if config.mechanism.model.limits is None:
        return ()
    dts = [min(s.timestep for s in config.mujoco_setups)]
    if config.file_setups:
        dts.append(config.file_setups[0].timestep)
    return tuple(EVENT_WINDOW_STEPS * dt for dt in dts)


def reduced_levels(config: SweepConfig, model: str, params, x: np.ndarray, law,
                   progress_for=_no_progress, levels: int = 2,
                   steps: tuple[float, ...] | None = None) -> list[Trajectories]:
    """Reduced model `model` with `params` from absolute initial values `x` at its two
    steps, h and h/2 (or the first `levels`, or `steps`). A case whose start already fails
    this model's check (a perturbed chute shorter than the start) has failed at t = 0: it
    is frozen there, so the case is flagged, not refused."""
    scheme = config.reduced_scheme(model)
    start = start_of(config.mechanism, params, x, model=model)
    off = start.failure != ""
    out = []
    if steps is None:
        steps = (config.reduced_step, config.reduced_step / 2)[:levels]
    for k, h in enumerate(steps):
        tr = simulate_reduced(config.mechanism, model, params, start.z0,
                              duration=config.duration, sample_period=config.sample_period,
                              step=h, scheme=scheme, law=law, progress=progress_for(k),
                              event_probes=event_probes(config))
        if off.any():
            tr.z[off] = tr.z[off, :1]
            tr.u[off] = tr.u[off, :1]
            tr.residual[off] = tr.residual[off, :1]
            tr.conditioning[off] = tr.conditioning[off, :1]
            if tr.checked_conditioning is not None:
                tr.checked_conditioning[off] = tr.conditioning[off, 0]
            tr.failure[off] = start.failure[off]
            tr.failed_at[off] = 0.0
        out.append(tr)
    return out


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
            out = tr.per_case(lambda name, a: np.empty((len(x),) + a.shape[1:], dtype=a.dtype))
        out = out.spliced(rows, tr)
    return out
