"""Sharp verdicts: the default plant sees small model errors, the motor's included.

A small sweep (12 Sobol cases of the default region, 1 s) on the default plant
(RK4, armature current as a user-dynamics state), MuJoCo on the true parameters
and the redundant model on the true or an injected wrong set.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers.cli import run_cli
from harness.mechanisms import get_mechanism
from harness.perturb import PerturbationError, parse_perturbation
from harness.pipeline.config import SweepConfig
from harness.studies.validate import run_validation
from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
STAND = get_mechanism("ballbeam")
CASES, DURATION = 12, 1.0


def _sweep(perturb: str | None):
    config = SweepConfig(mechanism=STAND, params=P, params_label="quanser", cases=CASES,
                         duration=DURATION, seed=2, models=("mujoco", "redundant"),
                         **({"perturb": parse_perturbation(perturb, P)} if perturb else {}))
    return run_validation(config)


@pytest.fixture(scope="module")
def true_model():
    return _sweep(None)


def test_true_model_is_consistent_with_tight_bounds(true_model):
    pr = true_model.pairs["mujoco~redundant"]
    assert list(pr.verdict) == ["consistent"] * CASES
    # Bounds on the discrepancy extrapolated to zero step (both sides), each well above
    # what is observed here (1.2e-8 rad, 2e-10 m, 1.5e-6 A) and below the smallest model
    # error the verdict is to see.
    assert pr.variables["theta"].extrap_max.max() <= 1e-6
    assert pr.variables["r"].extrap_max.max() <= 1e-7
    assert pr.variables["i"].extrap_max.max() <= 1e-5
    # Second order (O(dt^2) constraint softness), within the required 0.2.
    assert np.all(np.abs(true_model.orders - 2.0) <= 0.2), true_model.orders


@pytest.mark.parametrize("spec", ["m*1.001", "La*1.02", "La*0.98"])
def test_small_model_errors_are_flagged_on_every_case(spec, true_model):
    """0.1 % in the ball mass and 2 % in the inductance move theta by at least
    ~1e-6 rad in the quietest case (2e-7 rad per 0.5 % of La, 5e-6 rad per 0.05 %
    of m, over 2 s; less over 1 s but far above the ~1e-7 rad allowance)."""
    result = _sweep(spec)
    pr = result.pairs["mujoco~redundant"]
    assert list(pr.verdict) == ["differs"] * CASES, pr.verdict
    # What flags it is the model error, not MuJoCo: the same cases, the same
    # MuJoCo error estimates as the true-model sweep, bit for bit.
    ref = true_model.pairs["mujoco~redundant"]
    np.testing.assert_array_equal(pr.variables["theta"].numerr_a, ref.variables["theta"].numerr_a)
    assert np.all(pr.variables["theta"].max > 2 * ref.variables["theta"].allowance)


def test_a_perturbed_chute_shorter_than_the_start_loses_the_ball_at_once():
    """`--perturb L*0.9` on a case that starts beyond the shortened chute: that model
    has lost the ball at t = 0 (frozen there), so the case is flagged `left_beam` on
    its side; a case on both chutes is compared as usual."""
    # (r, theta, r_dot, theta_dot, i): the independent coordinates, their rates, the current.
    ics = np.array([[0.40616, -0.528, -0.0094, -0.6085, -0.267], [0.2, 0.1, 0.0, 0.0, 0.0]])
    config = SweepConfig(mechanism=STAND, params=P, params_label="quanser", ics=ics,
                         ics_label="test", cases=2, duration=0.3, models=("mujoco", "redundant"),
                         perturb=parse_perturbation("L*0.9", P))
    assert 0.9 * P.L < ics[0, 0] < P.L
    result = run_validation(config)
    pr = result.pairs["mujoco~redundant"]
    assert list(pr.verdict) == ["left_beam", "differs"]
    assert list(pr.failed_side) == ["b", ""]
    red = result.outcomes["redundant"]
    assert red.failed_at[0] == 0.0 and np.isnan(red.failed_at[1])


def test_perturbation_specs():
    pert = parse_perturbation("m*1.001, La=2e-4,d*0.99", P)
    p = pert.apply(P)
    assert p.m == P.m * 1.001 and p.La == 2e-4 and p.d == P.d * 0.99 and p.L == P.L
    assert pert.relative(P)["m"] == pytest.approx(1e-3, rel=1e-9)
    assert pert.as_dict()["changes"][1] == {"name": "La", "op": "=", "value": 2e-4}
    for bad, match in (("mass*2", "unknown parameter 'mass'"), ("m*0", "factor"),
                       ("m*x", "not a number"), ("m", "expected name"), ("m*2,m*3", "twice"),
                       ("l=0.01", "invalid"), ("", "no change"), ("La*nan", "finite")):
        with pytest.raises(PerturbationError, match=match):
            parse_perturbation(bad, P)


def _harness(*args, cwd=None):
    return run_cli(*args, cwd=cwd)


def test_perturbed_run_says_so_and_legacy_plant_is_labelled(tmp_path):
    res = _harness("validate", "--cases", "2", "--duration", "0.2", "--models",
                   "mujoco,redundant", "--perturb", "Ra*1.01", "--no-logs", "--out",
                   str(tmp_path / "a"))
    assert res.returncode == 1, res.stderr             # the wrong model is flagged
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    # A 1 % armature resistance error dominates MuJoCo's step error at both levels, so
    # the "observed order" of the approach to the perturbed model is near 0, and the
    # console says why beside it.
    assert abs(summary["observed_order"]["median"]) < 0.5, summary["observed_order"]
    assert "not MuJoCo's convergence" in res.stdout, res.stdout
    assert summary["perturbation"]["spec"] == "Ra*1.01"
    assert summary["perturbation"]["relative"]["Ra"] == pytest.approx(0.01)
    assert summary["configuration"]["perturb"]["changes"][0]["name"] == "Ra"
    assert summary["parameters"]["Ra"] == P.Ra           # MuJoCo's: the true set
    assert "Injected model error" in (tmp_path / "a" / "report.md").read_text()
    assert summary["plant"]["name"] == "rk4-current" and not summary["plant"]["legacy"]
    res = _harness("validate", "--cases", "2", "--duration", "0.2", "--models",
                   "mujoco,redundant", "--plant", "dcmotor-euler", "--no-logs", "--out",
                   str(tmp_path / "b"), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["plant"]["legacy"] and summary["configuration"]["integrator"] == "euler"
    assert summary["configuration"]["mujoco_timesteps"] == [5e-4, 2.5e-4]
    assert summary["observed_order"]["nominal"] == 1.0
    assert "legacy setup" in (tmp_path / "b" / "report.md").read_text()


@pytest.mark.slow      # a power bisection, ~19 s
def test_power_bisection_brackets_the_threshold(tmp_path):
    """`harness power` on a tiny sweep: the reported threshold is flagged in >= share
    of the cases, and the largest evaluated error below it is not (the bracket).
    0.5 s: long enough that no case 'diverges' (a failure would only shorten the
    compared window)."""
    out = tmp_path / "logs" / "power-test"
    sweep = ("--cases", "4", "--duration", "0.5")
    res = _harness("power", *sweep, "--parameters", "La,m", "--method", "bisection",
                   "--iterations", "2", "--workers", "1", "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    table = json.loads(res.stdout)
    doc = json.loads((out / "power.json").read_text())
    assert doc["true_model_flagged"] == 0
    for name in ("La", "m"):
        assert set(table[name]) == {"+", "-", "ladder"}
        assert set(table[name]["ladder"]["+"]) == {"0.0001", "0.001", "0.01", "0.1"}
        for sign in "+-":
            threshold = table[name][sign]
            evals = {float(k): v for k, v in doc["evaluations"][name][sign].items()}
            assert evals[threshold] >= 0.95
            below = [e for e in evals if e < threshold]
            assert below and evals[max(below)] < 0.95
            # Two halvings of a decade: the bracket is within a factor 10^(1/4).
            assert threshold / max(below) <= 10 ** 0.25 * (1 + 1e-9)
    assert (out / "power.png").stat().st_size > 0 and "| La |" in (out / "power.md").read_text()
    # A validate run with the same settings quotes the table (logs/ under its cwd).
    res = _harness("validate", *sweep, "--models", "mujoco,redundant", "--no-logs", "--out",
                   "run", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    report = (tmp_path / "run" / "report.md").read_text()
    assert "## Power of the verdict" in report and "| La |" in report and "power-test" in report
    res = _harness("validate", "--cases", "8", "--duration", "0.4", "--models", "mujoco,redundant",
                   "--no-logs", "--out", "run2", cwd=tmp_path)
    assert "No `harness power` study" in (tmp_path / "run2" / "report.md").read_text()
    for args, arg in ((("--parameters", "La,foo"), "--parameters"), (("--share", "0"), "--share"),
                      (("--iterations", "0"), "--iterations")):
        res = _harness("power", *args, "--out", str(tmp_path / "bad"), cwd=tmp_path)
        assert res.returncode == 2 and arg in res.stderr, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists()
