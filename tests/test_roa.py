"""`harness roa`: the bisection finds the boundary a dense scan finds, MuJoCo and the
redundant model agree on every ray, and the textbook model does not."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.cli import run_cli

from harness.comparison import compare_pair
from harness.mechanisms import get_mechanism
from harness.pipeline.config import SweepConfig
from harness.studies.roa import RoaConfig, converges, run_roa
from harness.studies.validate import run_validation
from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
STAND = get_mechanism("ballbeam")


def _config(**kw) -> SweepConfig:
    return SweepConfig(mechanism=STAND, params=P, params_label="quanser", **kw)


@pytest.fixture(scope="module")
def study():
    vc = _config(models=("mujoco", "redundant", "linearized"))
    return run_roa(RoaConfig(vc, plane=("r", "theta"), rays=6, tolerance=0.04))


@pytest.mark.slow      # the study fixture: 6 rays bisected on 3 models, ~50 s
def test_horizon_comes_from_the_slowest_pole(study):
    # Closed-loop poles -2.08 +- 2.01j (slowest), -24.2, ...: T = 10 / 2.08 = 4.81 s.
    assert study.slowest_pole.real == pytest.approx(-2.0795, abs=1e-3)
    assert study.horizon == pytest.approx(10 / 2.0795, abs=0.01)


@pytest.mark.slow      # the study fixture: 6 rays bisected on 3 models, ~50 s
def test_bisection_matches_a_dense_scan_on_one_ray(study):
    """Ray 0 (r - r0 > 0, theta at the equilibrium) for the redundant model: the first
    failing amplitude of a 61-point scan up to the ray's cap brackets the boundary."""
    vc = study.config.validate
    q0, v0, x0 = vc.nominal
    n = STAND.n_independent
    start = np.concatenate([q0[:n], v0[:n], x0])          # r, theta, r_dot, theta_dot, i
    s = np.linspace(0.02, study.cap[0], 61)
    x = np.tile(start, (len(s), 1))
    x[:, 0] += s * study.scales[0]
    ok = converges(vc, "redundant", x, study.horizon)
    assert ok[0] and not ok.all()
    first_fail = s[np.argmin(ok)]
    last_ok = s[np.argmin(ok) - 1]
    assert ok[:np.argmin(ok)].all()            # monotone along this ray
    radius = study.radius["redundant"][0]
    # The boundary lies in [last_ok, first_fail]; the bisection's answer converges and
    # lies within its tolerance of that bracket.
    assert last_ok - study.config.tolerance - 1e-12 <= radius <= first_fail + 1e-12, \
        (radius, last_ok, first_fail)


@pytest.mark.slow      # the study fixture: 6 rays bisected on 3 models, ~50 s
def test_mujoco_and_redundant_agree_and_the_textbook_model_differs(study):
    d = study.as_json()
    assert d["disagreement"]["mujoco~redundant"]["rays_disagreeing"] == []
    np.testing.assert_allclose(study.radius["mujoco"], study.radius["redundant"],
                               atol=2 * study.config.tolerance)
    # The linearized-constraint model's region is larger where the ball runs towards
    # the chute's far end (rays 0 and 5 here: 1.64 against 1.54 on ray 0, observed).
    lin = d["disagreement"]["mujoco~linearized"]
    assert lin["rays_disagreeing"] and lin["symmetric_difference_share"] > 0.01
    assert study.area("linearized") > study.area("mujoco")
    assert all(not v for v in study.not_monotone.values())


@pytest.mark.parametrize("args,arg", [(("--plane", "r,r"), "--plane"),
                                      (("--rays", "2"), "--rays"),
                                      (("--tolerance", "0"), "--tolerance"),
                                      (("--models", "redundant"), "--models")])
def test_bad_input(tmp_path, args, arg):
    res = run_cli("roa", *args, cwd=tmp_path)
    assert res.returncode == 2 and arg in res.stderr and not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- validate at the boundary
#: Three initial states (r, theta, r_dot, theta_dot, i) of the default validate sweep
#: (128 Sobol cases, seed 0: cases 40, 120 and 88) near the chute's far end, where
#: MuJoCo and the exact models lose the ball and the linearized-constraint model
#: holds it (observed failures at 0.57-0.81 s).
AT_THE_BOUNDARY = np.array([   # written as (r, r_dot, theta, theta_dot, i), reordered below
    [0.391753983994741, 0.03906066411836073, -0.3778109785169364, 2.5552682280540466,
     0.027891778873325307],
    [0.4025271805266337, 0.03316924980515615, 0.5862516425549982, 1.9219070672988892,
     -0.009298681912898094],
    [0.3991185129579948, 0.015715402921196074, -0.3609296802431346, -1.3347095996141434,
     -0.08755493953633217]])[:, [0, 2, 1, 3, 4]]


def test_default_region_reaches_where_the_stand_loses_the_ball():
    """The default region holds cases that fail
    on MuJoCo; MuJoCo and the redundant model agree up to the failure (consistent, by
    the same allowance), the linearized model does not fail there."""
    vc = _config(ics=AT_THE_BOUNDARY, ics_label="test", duration=1.0,
                 models=("mujoco", "redundant", "linearized"))
    q0, v0, x0 = vc.nominal
    n = STAND.n_independent
    dev = AT_THE_BOUNDARY - np.concatenate([q0[:n], v0[:n], x0])
    names = list(STAND.independent_names)
    for axis in vc.region:                  # the region's axes, by name
        d = dev[:, names.index(axis.name)]
        assert np.all((d >= -axis.low) & (d <= axis.half_width)), axis
    res = run_validation(vc)
    mj, red = res.outcomes["mujoco"], res.outcomes["redundant"]
    assert list(mj.outcome) == ["left_beam"] * 3 == list(red.outcome)
    # MuJoCo checks the chute once per 5 ms sample, the reduced model once per 1 ms
    # control period: the two failure times agree within a sample period.
    assert np.all(np.abs(mj.failed_at - red.failed_at) <= 5e-3 + 1e-12)
    pr = res.pairs["mujoco~redundant"]
    assert list(pr.verdict) == ["consistent"] * 3
    theta = pr.variables["theta"]
    # Compared before the failure only: the largest theta discrepancy lies before it,
    # and is of MuJoCo's numerical error (observed 1.5e-7..3.8e-7 rad), far below the
    # frozen states' difference after it (observed 1e-2 rad when compared there).
    assert np.all(theta.t_max < mj.failed_at)
    assert np.all(theta.max <= theta.allowance) and theta.max.max() < 1e-6
    assert np.all(theta.extrap_max <= 1e-6)
    lin = res.pairs["mujoco~linearized"]
    assert list(res.outcomes["linearized"].outcome) != ["left_beam"] * 3
    assert np.all((lin.verdict == "left_beam") == (lin.failed_side == "a"))
    assert (lin.failed_side == "a").sum() >= 1


def test_a_failed_pair_is_compared_up_to_its_first_failure():
    """Synthetic: after the failure each side is frozen at a different state; only the
    samples before it count. A difference before it is `differs`; a failure by the
    first sample leaves nothing to compare (`same_failure`)."""
    floor = STAND.defaults.compared["theta"]
    t = np.arange(5) * 0.1
    za = np.zeros((3, 5, 7))
    zb = np.zeros((3, 5, 7))
    za[:, 3:, 1], zb[:, 3:, 1] = 1.0, -1.0           # frozen apart after the failure
    zb[1, 1, 1] = 10 * floor                          # case 1 differs before it
    err = np.zeros_like(za)
    running = t[None, :] < np.array([0.25, 0.25, 0.05])[:, None]
    left = np.array(["left_beam"] * 3, dtype=object)

    def compare(at_a, at_b, undecided=None):
        return compare_pair(za, zb, err, err, columns={"theta": 1}, floors={"theta": floor},
                            t=t, fs=3.0, running=running, fail_a=left, fail_b=left,
                            failed_at_a=np.array(at_a), failed_at_b=np.array(at_b),
                            undecided=undecided)
    out = compare([0.3, 0.3, 0.1], [0.3, 0.3, 0.1])
    assert list(out.verdict) == ["consistent", "differs", "same_failure"]
    theta = out.variables["theta"]
    assert theta.max[0] == 0.0 and theta.max[1] == 10 * floor
    # The same failure more than a sample period (0.1 s here) apart differs, however
    # well the trajectories agree before the first of them.
    out = compare([0.3, 0.3, 0.1], [0.41, 0.3, 0.3])
    assert list(out.verdict) == ["differs", "differs", "differs"]
    # A case whose timestep levels disagree on failing is never consistent.
    out = compare([0.3, 0.3, 0.1], [0.3, 0.3, 0.1], undecided=np.array([True, False, True]))
    assert list(out.verdict) == ["differs", "differs", "differs"]
