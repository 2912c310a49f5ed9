"""How a reduced model's steps are chosen, case by case, from its own error estimate
against the allowance it serves.

Every case first runs at the cheaper pair ``(4h/3, h)``
(:meth:`~harness.pipeline.config.SweepConfig.reduced_first_steps`). It keeps that pair
when the model's 2 eps takes at most :data:`SERVE_SHARE` of the measured part of its
verdict's allowance, ``Fs eps_mujoco + 2 eps``, on every compared variable
(:func:`serves`); any other case is refined to ``(h, h/2)`` (:func:`refine`), the same
runs, bit for bit, as without the first pair. The two exact forms then check each
other's estimates (:func:`forms_agree`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reduced_model.simulation import RK4_FIRST

from ..comparison import allowance, richardson_error, running_samples, safety_factor
from ..forms import REDUCED_ORDER, runner
from ..trajectories import Trajectories
from .config import SweepConfig
from .levels import reduced_levels

__all__ = ["SERVE_SHARE", "ReducedRuns", "serves", "reduced_runs", "refine", "forms_agree"]

#: The share of an allowance's measured part, Fs eps_mujoco + 2 eps, that a reduced
#: model's own 2 eps may take for a case to keep the model's first pair of steps:
#: metrology's test-uncertainty ratio of 4:1, the reference four times finer than what
#: it checks. The floor is left out: it guards the verdict where the estimates vanish,
#: and counted in, it would let the reference's error grow to a third of it whatever
#: MuJoCo's error (a discrepancy of the current at a fine MuJoCo step would then be the
#: reduced model's own).
SERVE_SHARE = 0.25


def _no_progress(level: int):
    return None


@dataclass
class ReducedRuns:
    """A reduced model on the cases of a chunk: its two levels (each case at the pair of
    steps it kept), the error estimate of the finer level (cases x samples x states)
    and the cases at ``(h, h/2)`` (refined, or all of them without a first pair)."""

    levels: list[Trajectories]
    error: np.ndarray
    refined: np.ndarray


def serves(config: SweepConfig, levels: list[Trajectories], error: np.ndarray,
           mj_err: np.ndarray, mj_running: np.ndarray) -> np.ndarray:
    """Per case: does a reduced model's own error estimate `error` serve the allowance of
    its verdict against MuJoCo (error estimate `mj_err`, running samples `mj_running`)?
    Its 2 eps may take at most :data:`SERVE_SHARE` of Fs eps_mujoco + 2 eps on every
    compared variable (or stay within a thousandth of the floor: round-off), and none of
    its levels may have failed (failure times are decided at the step)."""
    m = config.mechanism
    fs = safety_factor(config.levels)
    both = mj_running & running_samples(levels)
    ok = np.isnan(np.fmin.reduce([tr.failed_at for tr in levels]))
    for name, floor in m.defaults.compared.items():
        k = m.column[name]
        own = np.where(both, np.abs(error[:, :, k]), 0.0).max(axis=1)
        mj = np.where(both, np.abs(mj_err[:, :, k]), 0.0).max(axis=1)
        ok &= (2.0 * own <= SERVE_SHARE * allowance(mj, own, fs)) | (own <= 1e-3 * floor)
    return ok


def reduced_runs(config: SweepConfig, model: str, params, x: np.ndarray, law,
                 mj_err: np.ndarray | None = None, mj_running: np.ndarray | None = None,
                 progress_for=_no_progress) -> ReducedRuns:
    """Reduced model `model` at steps chosen from its own error estimate against the
    allowance it serves: every case first at the cheaper pair ``(4h/3, h)``; a case
    whose estimate from it does not :func:`serves` MuJoCo's allowance (`mj_err`,
    `mj_running`: MuJoCo's error estimate and running samples on the same cases) is
    :func:`refine`-d to ``(h, h/2)``. Without MuJoCo's estimate, or without a first
    pair, every case runs at ``(h, h/2)``."""
    first = None if mj_err is None else config.reduced_first_steps(model)
    if first is not None and runner(config.mechanism, model, params).stiffness(
            first[0]) > RK4_FIRST:
        first = None        # a perturbed model (power) stiffer than the true one
    if first is None:
        levels = reduced_levels(config, model, params, x, law, progress_for)
        return ReducedRuns(levels, richardson_error(levels[0].z, levels[1].z, REDUCED_ORDER),
                           np.ones(len(x), dtype=bool))
    levels = reduced_levels(config, model, params, x, law, progress_for, steps=first)
    error = richardson_error(levels[0].z, levels[1].z, REDUCED_ORDER, ratio=first[0] / first[1])
    rr = ReducedRuns(levels, error, np.zeros(len(x), dtype=bool))
    return refine(config, model, params, x, law, rr,
                  ~serves(config, levels, error, mj_err, mj_running))


def refine(config: SweepConfig, model: str, params, x: np.ndarray, law, rr: ReducedRuns,
           cases: np.ndarray) -> ReducedRuns:
    """`rr` with the `cases` (a mask) not yet refined taken to ``(h, h/2)``: their run at
    h (the finer of the first pair) becomes the coarser level, and one run at h/2 the
    finer."""
    new = cases & ~rr.refined
    if not new.any():
        return rr
    h = config.reduced_step
    fine = reduced_levels(config, model, params, x[new], law, steps=(h / 2,))[0]
    h_run = rr.levels[1].rows(new)
    error = rr.error.copy()
    error[new] = richardson_error(h_run.z, fine.z, REDUCED_ORDER)
    return ReducedRuns([rr.levels[0].spliced(new, h_run), rr.levels[1].spliced(new, fine)],
                       error, rr.refined | new)


def forms_agree(config: SweepConfig, a: ReducedRuns, b: ReducedRuns) -> np.ndarray:
    """Per case: do two exact forms of the same physics (the redundant and the multiplier
    form) differ by no more than their error estimates allow, Fs (eps_a + eps_b) on every
    compared variable (Fs the two-level safety factor; a thousandth of the floor above
    round-off)? Where they do not, an estimate is too small: the form whose estimate is
    the less reliable (the multiplier form's, from the first pair) is refined."""
    m = config.mechanism
    fs = safety_factor(2)
    both = running_samples(a.levels) & running_samples(b.levels)
    ok = np.ones(len(both), dtype=bool)
    for name, floor in m.defaults.compared.items():
        k = m.column[name]

        def peak(v):
            return np.where(both, np.abs(v), 0.0).max(axis=1)
        d = peak(a.levels[-1].z[:, :, k] - b.levels[-1].z[:, :, k])
        ok &= d <= fs * (peak(a.error[:, :, k]) + peak(b.error[:, :, k])) + 1e-3 * floor
    return ok
