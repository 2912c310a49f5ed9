"""The reduced models' runs in a sweep: compiled stretches of control periods, and the pair
of steps each case keeps (harness.pipeline.steps.reduced_runs)."""

from __future__ import annotations

import numpy as np
import pytest

from harness.comparison import self_error
from harness.forms import REDUCED_ORDER
from harness.mechanisms import get_mechanism
from harness.pipeline.cases import prepare
from harness.pipeline.config import SweepConfig
from harness.pipeline.levels import reduced_levels
from harness.pipeline.steps import reduced_runs
from reduced_model.mechanisms.ballbeam import PRESETS
from reduced_model.simulation import FormRunner

STAND = get_mechanism("ballbeam")
#: Cases of the default 64-case Sobol sweep: 7 and 40 leave the chute at 1.359 s and
#: 0.574 s, inside a compiled stretch (50 periods: 0.05 s); the others stay healthy.
CASES = [7, 40, 0, 1, 2, 3]
FIELDS = ("z", "u", "residual", "conditioning", "failed_at", "checked_conditioning",
          "own_residual")


@pytest.fixture(scope="module")
def stand():
    config = SweepConfig(mechanism=STAND, params=PRESETS["quanser"], params_label="quanser",
                         cases=64, duration=2.0)
    _, _, x = prepare(config)
    return config, x[CASES]


def _same(a, b) -> None:
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert list(a.failure) == list(b.failure)


@pytest.mark.parametrize("model", ["redundant", "multipliers", "linearized"])
def test_stretches_are_the_period_loop_bit_for_bit(stand, model, monkeypatch):
    """The law inside the compiled stretch and the check after it give the per-period
    loop's runs exactly: states, inputs, records, and the cases that leave the chute
    mid-stretch frozen at the same state at the same time."""
    config, x = stand
    h = config.reduced_step
    fast = reduced_levels(config, model, config.params, x, config.law, steps=(h,))[0]
    # (The textbook model holds the ball where the exact ones lose it.)
    lost = [] if model == "linearized" else ["left_beam", "left_beam"]
    assert [f for f in fast.failure if f] == lost
    monkeypatch.setattr(FormRunner, "interval_kernel", lambda self, law: None)
    _same(fast, reduced_levels(config, model, config.params, x, config.law, steps=(h,))[0])


def test_refined_cases_are_the_pair_h_h2_bit_for_bit(stand):
    """A case refined from the first pair holds exactly the runs at (h, h/2) and their
    Richardson estimate: a MuJoCo error estimate of zero serves nothing, so every case is
    refined."""
    config, x = stand
    mj_err = np.zeros((len(x), config.samples + 1, len(STAND.state_names)))
    mj_running = np.ones(mj_err.shape[:2], dtype=bool)
    rr = reduced_runs(config, "redundant", config.params, x, config.law, mj_err, mj_running)
    assert rr.refined.all()
    old = reduced_levels(config, "redundant", config.params, x, config.law)
    for new, ref in zip(rr.levels, old):
        _same(new, ref)
    assert np.array_equal(rr.error, self_error(old, REDUCED_ORDER))


def test_a_large_allowance_keeps_the_first_pair(stand):
    """Against a MuJoCo error a million times the reduced one, only the cases whose runs
    failed (their failure times are decided at the step) leave the first pair; the
    others keep (4h/3, h) and its estimate, (x_h - x_4h/3) / ((4/3)^4 - 1)."""
    config, x = stand
    h = config.reduced_step
    first = config.reduced_first_steps("redundant")
    assert first == pytest.approx((4 * h / 3, h), rel=1e-12)
    mj_err = np.full((len(x), config.samples + 1, len(STAND.state_names)), 1.0)
    mj_running = np.ones(mj_err.shape[:2], dtype=bool)
    rr = reduced_runs(config, "redundant", config.params, x, config.law, mj_err, mj_running)
    assert rr.refined.tolist() == [True, True, False, False, False, False]
    coarse, fine = reduced_levels(config, "redundant", config.params, x[2:], config.law,
                                  steps=first)
    kept = ~rr.refined
    _same(rr.levels[0].rows(kept), coarse)
    _same(rr.levels[1].rows(kept), fine)
    assert np.array_equal(rr.error[kept], (fine.z - coarse.z) / ((4 / 3) ** 4 - 1))


def test_first_pair_estimate_tracks_the_true_error(stand):
    """The Richardson estimate from the first pair (83.3 and 62.5 us: RK4 at 1.20 and 0.90
    of the armature pole) against the true error of the 62.5 us run (RK4 at 7.8 us, whose
    own error is 8^4 times smaller): the ratio is near 1 in the mechanical variables and
    near 2 in the current, whose transients are not yet asymptotic at 83.3 us (measured
    over 32 cases x 2 s: theta 0.91..2.2, i 1.94..1.95, r 0.48..2.8). The bounds 0.4..4
    are what the serve rule relies on: an estimate much too small would let a case keep
    a step its error does not serve."""
    config, x = stand
    h = config.reduced_step
    x = x[2:]
    coarse, fine = reduced_levels(config, "redundant", config.params, x, config.law,
                                  steps=(4 * h / 3, h))
    truth = reduced_levels(config, "redundant", config.params, x, config.law,
                           steps=(h / 8,))[0]
    est = (fine.z - coarse.z) / ((4 / 3) ** 4 - 1)
    for name in ("r", "theta", "alpha", "i"):
        k = STAND.column[name]
        true = np.abs(fine.z[:, :, k] - truth.z[:, :, k]).max(axis=1)
        ratio = np.abs(est[:, :, k]).max(axis=1) / true
        assert np.all((ratio > 0.4) & (ratio < 4.0)), (name, ratio)
