"""`harness roa`: the bisection finds the boundary a dense scan finds, MuJoCo and the
redundant model agree on every ray, and the textbook model does not."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from harness.roa import RoaConfig, _converges, run_roa
from harness.validate import Design, ValidateConfig
from reduced_model.params import PRESETS
from reduced_model.stand_control import design

P = PRESETS["quanser"]


@pytest.fixture(scope="module")
def study():
    vc = ValidateConfig(params=P, params_label="quanser",
                        models=("mujoco", "redundant", "linearized"))
    return run_roa(RoaConfig(vc, rays=6, tolerance=0.04))


def test_horizon_comes_from_the_slowest_pole(study):
    # Closed-loop poles -2.08 +- 2.01j (slowest), -24.2, ...: T = 10 / 2.08 = 4.81 s.
    assert study.slowest_pole.real == pytest.approx(-2.0795, abs=1e-3)
    assert study.horizon == pytest.approx(10 / 2.0795, abs=0.01)


def test_bisection_matches_a_dense_scan_on_one_ray(study):
    """Ray 0 (r - r0 > 0, theta at the equilibrium) for the redundant model: the first
    failing amplitude of a 61-point scan up to the ray's cap brackets the boundary."""
    vc = study.config.validate
    eq, des = design(P, "zero")
    design_ = Design(eq, des.K, 0.1, 0)
    s = np.linspace(0.02, study.cap[0], 61)
    x5 = np.tile(eq.state[:5], (len(s), 1))
    x5[:, 0] += s * study.scales[0]
    ok = _converges(vc, design_, "redundant", x5, study.horizon)
    assert ok[0] and not ok.all()
    first_fail = s[np.argmin(ok)]
    last_ok = s[np.argmin(ok) - 1]
    assert ok[:np.argmin(ok)].all()            # monotone along this ray
    radius = study.radius["redundant"][0]
    step = s[1] - s[0]
    # The boundary lies in [last_ok, first_fail]; the bisection's answer converges and
    # lies within its tolerance of that bracket.
    assert last_ok - study.config.tolerance - 1e-12 <= radius <= first_fail + 1e-12, \
        (radius, last_ok, first_fail, step)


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
    res = subprocess.run([sys.executable, "-m", "harness.cli", "roa", *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and arg in res.stderr and not list(tmp_path.iterdir())
