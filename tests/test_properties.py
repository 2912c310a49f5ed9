"""Properties the verdict's arithmetic must have for every input, not just the stand's:
Richardson's estimate, the "a multiple of" rule, the case sampler, the pair keys.

Each property is an identity of exact arithmetic; the tolerances are float round-off of
the few operations involved (a relative 1e-9 covers the cancellation in ``fine - coarse``
over the magnitudes drawn here)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.comparison import pair_key, pair_models, richardson_error
from harness.sweep import SAMPLERS, Region, sample
from reduced_model.integrators import whole_ratio

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@given(x0=finite, c=finite.filter(lambda c: abs(c) > 1e-3),
       h=st.floats(min_value=1e-4, max_value=1e-1), order=st.sampled_from([1.0, 2.0, 4.0]),
       ratio=st.sampled_from([2.0, 3.0]))
def test_richardson_is_exact_on_a_pure_power_error(x0, c, h, order, ratio):
    """With x_h = x0 + C h^p exactly, the estimate is each run's correction x0 - x:
    a run plus its estimate is the exact solution."""
    coarse, fine = x0 + c * h**order, x0 + c * (h / ratio)**order
    scale = abs(x0) + abs(c) * h**order
    est_fine = richardson_error(np.array(coarse), np.array(fine), order, ratio=ratio)
    est_coarse = richardson_error(np.array(coarse), np.array(fine), order, ratio=ratio,
                                  level="coarse")
    # Round-off in fine - coarse is ~1e-16 * scale, amplified by 1 / (rho - 1) <= 1.
    assert math.isclose(fine + est_fine, x0, rel_tol=1e-9, abs_tol=1e-13 * scale)
    assert math.isclose(coarse + est_coarse, x0, rel_tol=1e-9, abs_tol=1e-12 * scale)


@given(k=st.integers(min_value=0, max_value=10**6),
       digits=st.integers(min_value=1, max_value=6), mantissa=st.integers(1, 999))
def test_a_decimal_multiple_is_whole_and_a_half_step_is_not(k, digits, mantissa):
    """A period written in decimal (mantissa * 10^-digits) and k of it, also written in
    decimal: their float ratio is k to round-off, and k + 1/2 of it is never whole."""
    period = float(f"{mantissa}e-{digits}")
    outer = float(repr(k * period))
    assert whole_ratio(outer, period) == k
    assert whole_ratio((k + 0.5) * period, period) is None


@given(widths=st.lists(st.floats(min_value=1e-6, max_value=1e3), min_size=1, max_size=5),
       below_share=st.floats(min_value=0.0, max_value=1.0),
       n=st.integers(min_value=1, max_value=300), sampler=st.sampled_from(SAMPLERS),
       seed=st.integers(min_value=0, max_value=2**31))
@settings(deadline=None)        # scipy's Sobol' set-up dominates the first call
def test_every_sampled_start_lies_in_the_region_and_repeats_by_seed(widths, below_share, n,
                                                                     sampler, seed):
    """n starts of the box [-below, +half_widths], each inside it (round-off of the
    affine map from the unit cube), and the same ones again for the same seed."""
    region = Region(tuple(widths), below=tuple(below_share * w for w in widths))
    cases = sample(region, n, sampler, seed)
    lo, hi = region.bounds()
    tol = 1e-12 * np.maximum(np.abs(lo), np.abs(hi))
    assert cases.shape == (n, len(widths))
    assert np.all(cases >= lo - tol) and np.all(cases <= hi + tol)
    np.testing.assert_array_equal(cases, sample(region, n, sampler, seed))


@given(a=st.from_regex(r"[a-z_]{1,12}", fullmatch=True),
       b=st.from_regex(r"[a-z_]{1,12}", fullmatch=True))
def test_a_pair_key_names_its_two_models(a, b):
    assert pair_models(pair_key(a, b)) == (a, b)
