"""Forward sensitivities dz/dp by the complex step, and `harness power --method sensitivity`
built on them.

The reference is independent of the complex arithmetic: central differences of whole
real runs (the harness's own simulate_reduced, the real kernels) with the parameter
perturbed by 1 +- delta. Their error is delta^2 z'''/6 (truncation) plus about
eps_machine |z| / delta (round-off); where truncation dominates, halving delta must
divide the difference from the complex-step result by 4 exactly, which it can only do
if the complex step is exact to well below that truncation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.cli import run_cli

from harness import runs
from harness.forms import scheme_for
from harness.control import design
from harness.mechanisms import get_mechanism
from harness.perturb import Change, Perturbation


def _setup(name: str, cases: int = 3):
    m = get_mechanism(name)
    params = m.preset()
    law = design(m, params).law if m.control is not None else None
    q0, _, x0 = runs.nominal(m, params)
    n = m.n_independent
    rng = np.random.default_rng(1)
    qi = q0[:n] + rng.uniform(-0.02, 0.02, (cases, n))
    vi = rng.uniform(-0.1, 0.1, (cases, n))
    # The actuator states are given (as a sweep gives them), not re-derived from the
    # perturbed parameters' equilibrium.
    return m, params, law, qi, vi, np.tile(x0, (cases, 1))


def _runs(name, model, names, duration, step):
    m, params, law, qi, vi, x = _setup(name)
    scheme = scheme_for(m, model, params, step)
    kw = dict(duration=duration, sample_period=duration / 10, step=step, scheme=scheme, law=law)

    def run(p):
        z0 = runs.assemble(m, p, qi, vi, x)
        return runs.simulate_reduced(m, model, p, z0, **kw).z
    z0 = runs.assemble(m, params, qi, vi, x)
    S = runs.sensitivities(m, model, params, z0, runs.parameter_directions(m, params, names),
                           **kw)
    return m, params, run, S


def _central(run, params, name, delta):
    up = run(Perturbation((Change(name, "*", 1 + delta),)).apply(params))
    down = run(Perturbation((Change(name, "*", 1 - delta),)).apply(params))
    return (up - down) / (2 * delta)


@pytest.mark.parametrize("name, model, names, duration, step", [
    # The stand under its LQR (gain held), both forms: a mass, the chute and lever
    # lengths (they move the assembly, so the start's dependent angle follows them), the
    # armature inductance.
    ("ballbeam", "redundant", ("m", "l", "La"), 0.1, 6.25e-5),
    # Slow tier from here: each compiles a complex kernel of its own on a new machine
    # (~10 s), the quick tier's budget.
    pytest.param("ballbeam", "multipliers", ("m", "l"), 0.2, 6.25e-5, marks=pytest.mark.slow),
    # Two drives, two inputs under the five-bar's LQR; open loop with six loops, a ground
    # point of the squeezer and its motor torque.
    pytest.param("fivebar", "redundant", ("l1", "mp", "La"), 0.1, 3.125e-5,
                 marks=pytest.mark.slow),
    pytest.param("andrews", "redundant", ("xa", "mom"), 0.002, 1e-6, marks=pytest.mark.slow),
])
def test_sensitivities_equal_central_differences_to_their_truncation(name, model, names,
                                                                     duration, step):
    m, params, run, S = _runs(name, model, names, duration, step)
    for p in names:
        scale = np.abs(S[p]).max()
        assert scale > 0, p
        err = [np.abs(S[p] - _central(run, params, p, d)).max() / scale for d in (2e-3, 1e-3)]
        # Truncation at delta = 1e-3: measured 2e-8 .. 1.1e-5 relative (the squeezer's
        # ground point xa the largest); round-off of the differences is ~1e-13 / 1e-3 of
        # |z|, which over a small |S| (the stand's La) reaches 1e-8.
        assert err[1] < 2e-5, (p, err)
        if err[0] > 1e-7:
            # Truncation dominates: second order in delta (measured 3.96 .. 4.02).
            assert 3.8 < err[0] / err[1] < 4.2, (p, err)


@pytest.mark.slow      # the multiplier form's complex kernel
def test_both_forms_give_the_same_sensitivities():
    # The two forms are the same ODE on the constraint manifold; RK4 at 62.5 us leaves
    # them ~1e-12 apart in the states (test_reduced_model), their derivatives likewise.
    _, _, _, red = _runs("ballbeam", "redundant", ("m", "l"), 0.2, 6.25e-5)
    _, _, _, mul = _runs("ballbeam", "multipliers", ("m", "l"), 0.2, 6.25e-5)
    for p in ("m", "l"):
        assert np.abs(red[p] - mul[p]).max() < 1e-8 * np.abs(red[p]).max(), p


def test_a_group_is_the_sum_of_its_members():
    m, params, *_ = _setup("ballbeam")
    dirs = runs.parameter_directions(m, params, ("k1", "k2", "k1+k2"))
    assert np.allclose(dirs["k1+k2"], dirs["k1"] + dirs["k2"], rtol=1e-12, atol=0)


@pytest.mark.slow      # ~10 s; the quick tier's SIGTERM test runs this method too
def test_power_by_sensitivity_is_confirmed_and_agrees_with_its_evaluations(tmp_path):
    """A short stand sweep: each predicted threshold flags >= 95 % of the cases and half
    of it does not (or, where the linear model misses, the bisection from there says
    so), and the table keeps today's keys."""
    out = tmp_path / "power"
    res = run_cli("power", "--cases", "8", "--duration", "0.5", "--parameters", "m,La,k1+k2",
                  "--workers", "1", "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    table = json.loads(res.stdout)
    doc = json.loads((out / "power.json").read_text())
    assert doc["study"]["method"] == "sensitivity"
    for name in ("m", "La", "k1+k2"):
        assert set(table[name]) == {"+", "-", "ladder"}
        assert set(table[name]["ladder"]["+"]) == {"0.0001", "0.001", "0.01", "0.1"}
        for sign in "+-":
            c = doc["confirmation"][name][sign]
            assert c["predicted"] is not None
            if c["confirmed"]:
                assert c["share_at"] >= 0.95 > c["share_at_half"]
                assert table[name][sign] == c["predicted"]
            else:
                assert table[name][sign] == c["measured"]
    assert "confirmed" in (out / "power.md").read_text()


@pytest.mark.slow      # both methods on 32 cases x 1 s: ~3 min
def test_power_by_sensitivity_agrees_with_bisection_on_the_stand(tmp_path):
    """The linear prediction (confirmed) and today's bisection on the
    same sweep agree within a factor 1.5 (bisection's own resolution at 4 iterations is
    10^(1/16) = 1.155, and it reports the upper end of its bracket)."""
    sweep = ("--cases", "32", "--duration", "1", "--parameters", "m,La,l,L,k1+k2", "--json")
    got = {}
    for method in ("sensitivity", "bisection"):
        res = run_cli("power", *sweep, "--method", method, "--out", tmp_path / method)
        assert res.returncode == 0, res.stderr
        got[method] = json.loads(res.stdout)
    ratios = {}
    for name in ("m", "La", "l", "L", "k1+k2"):
        for sign in "+-":
            lin, bis = got["sensitivity"][name][sign], got["bisection"][name][sign]
            assert lin is not None and bis is not None, (name, sign)
            ratios[f"{name}{sign}"] = bis / lin
    print(ratios)
    assert all(1 / 1.5 < r < 1.5 for r in ratios.values()), ratios
