"""CI comparison tests: a small fixed sweep, MuJoCo against the reduced models."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers.cli import run_cli
from harness.mechanisms import get_mechanism
from harness.pipeline.cases import prepare
from harness.pipeline.config import SweepConfig
from harness.pipeline.levels import reduced_levels
from harness.studies.validate import run_validation
from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
STAND = get_mechanism("ballbeam")
COMPARED = STAND.defaults.compared
THETA = STAND.column["theta"]


@pytest.fixture(scope="module")
def sweep_result():
    # 24 Sobol cases of the default region (large deviations: theta up to 0.6 rad
    # off, the ball from 0.13 m short of r0 to 0.2 m beyond it, near the chute's far
    # end), 3 s each: the slowest closed-loop pair (-2.1 +- 2.0j) has decayed by
    # exp(-6) at the end.
    config = SweepConfig(mechanism=STAND, params=P, params_label="quanser", cases=24,
                         duration=3.0, seed=1)
    return run_validation(config)


def test_mujoco_and_redundant_model_are_consistent(sweep_result):
    pr = sweep_result.pairs["mujoco~redundant"]
    assert list(pr.verdict) == ["consistent"] * 24
    assert sweep_result.exit_code == 0
    # The same outcome case by case (where the ball is lost, on both; compared up
    # to the failure), and most cases settle within 3 s.
    outcomes = sweep_result.outcomes
    assert list(outcomes["mujoco"].outcome) == list(outcomes["redundant"].outcome)
    assert np.mean(outcomes["mujoco"].outcome == "converged") >= 0.75


def test_observed_mujoco_order_is_the_nominal_one(sweep_result):
    # The default plant (RK4, current as a user-dynamics state) is second order
    # through the O(dt^2) softness of the loop constraint; the observed rate of
    # approach to the extrapolated redundant model is 1.82-2.08 over the default
    # region (128 cases). 0.2 is the band the verdict requires.
    orders = sweep_result.orders
    assert np.all(np.abs(orders - 2.0) <= 0.2), orders


def test_allowance_is_below_the_smallest_error_to_detect(sweep_result):
    """The verdict's allowance in theta (3 eps_mujoco + 2 eps_reduced + floor) must
    stay below what a 0.5 % La error (the hardest parameter error the verdict must see,
    l aside) does to theta, case by case: that shift is computed here between
    two exact redundant models (true and La*1.005, no MuJoCo). Required in >= 95 %
    of the cases, as `harness power` requires (observed: in all 24, by a factor
    of at least 6.3). The allowance is largest (up to 7e-7 rad) near the chute's far
    end, where the voltage saturates hardest, and so is the La shift there. The
    extrapolated discrepancy of the same-physics pair stays within the
    sharp-verdict bounds."""
    config = sweep_result.config
    _, _, x = prepare(config)
    law = config.law
    true, = reduced_levels(config, "redundant", P, x, law, levels=1)
    wrong, = reduced_levels(config, "redundant", P.replace(La=P.La * 1.005), x, law, levels=1)
    shift = np.abs(wrong.z[:, :, THETA] - true.z[:, :, THETA]).max(axis=1)
    pr = sweep_result.pairs["mujoco~redundant"]
    allowance = pr.variables["theta"].allowance
    assert np.mean(allowance < shift) >= 0.95, np.sort(shift / allowance)
    assert pr.variables["theta"].extrap_max.max() <= 1e-6
    assert pr.variables["r"].extrap_max.max() <= 1e-7
    assert pr.variables["i"].extrap_max.max() <= 1e-5


def test_multiplier_form_agrees_with_redundant_form(sweep_result):
    pr = sweep_result.pairs["redundant~multipliers"]
    assert list(pr.verdict) == ["consistent"] * 24
    for name in COMPARED:
        # The two forms are integrated by the same ETDRK4 at the same steps; their
        # difference must lie within the reduced integrator's own error estimates,
        # with the GCI safety factor 3 of a two-level estimate (the stiff current
        # pole reduces ETDRK4's observed order below 4, so (x_h/2 - x_h)/15 alone
        # can underestimate the error).
        bound = 3 * (pr.variables[name].numerr_a + pr.variables[name].numerr_b) + 1e-12
        assert np.all(pr.variables[name].max <= bound), name


def test_linearized_constraint_model_differs_on_large_amplitudes(sweep_result):
    pr = sweep_result.pairs["mujoco~linearized"]
    large = np.abs(sweep_result.deviations[:, 2]) > 0.3      # |theta - theta_eq| > 0.3 rad
    assert large.sum() >= 5
    # differs, or left_beam where MuJoCo loses the ball and the textbook model does not
    assert np.all(np.isin(pr.verdict[large], ["differs", "left_beam"]))
    assert np.all((pr.verdict == "left_beam") <= (pr.failed_side == "a"))
    # There the textbook model misses by far more than MuJoCo's numerical error:
    # the discrepancy in units of that error, for the worst mechanical variable
    # (observed 17..540; alpha, the angle the textbook constraint gets wrong,
    # is the worst one in most cases).
    ratio = np.max([pr.variables[v].max[large] / pr.variables[v].numerr_a[large]
                    for v in ("r", "theta", "alpha")], axis=0)
    assert np.all(ratio >= 10), ratio


def _validate(*args, cwd=None):
    return run_cli("validate", *args, cwd=cwd)


@pytest.mark.slow      # two runs with figures, ~12 s; test_distributed checks the same independence quickly
def test_same_seed_gives_identical_summary(tmp_path):
    """Same seed, different executors and chunkings: identical summary and cases.csv."""
    args = ["--cases", "6", "--duration", "0.5", "--seed", "3", "--models",
            "mujoco,redundant,linearized"]
    a, b = tmp_path / "a", tmp_path / "b"
    ra = _validate(*args, "--out", str(a), "--workers", "1", "--chunk-size", "6")
    rb = _validate(*args, "--out", str(b), "--workers", "2", "--chunk-size", "2")
    # The gated pair (MuJoCo and the exact model) agrees on all 6 cases: exit 0 both
    # times. The textbook model differs on all 6 (its linearized constraint, over 0.5 s of
    # the default region's large angles), which the exit code does not gate.
    assert ra.returncode == 0 and rb.returncode == 0, (ra.stderr, rb.stderr)
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    for s in (sa, sb):
        s.pop("timing"), s.pop("timings_s")
    assert sa == sb
    assert sa["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 6}
    assert sa["pairs"]["mujoco~linearized"]["verdicts"] == {"differs": 6}
    assert (a / "cases.csv").read_text() == (b / "cases.csv").read_text()
    for name in ("report.md", "params.toml", "region_of_attraction.png", "error_vs_timestep.png"):
        assert (a / name).stat().st_size > 0


@pytest.mark.parametrize("args,arg", [
    (("--cases", "0"), "--cases"), (("--models", "redundant,linearized"), "--models"),
    (("--dt", "0.01"), "--dt"), (("--r0", "0.9"), "--r0"), (("--levels", "1"), "--levels"),
    (("--duration", "0.0105"), "--duration"), (("--preset", "nope"), "--preset"),
    (("--integrator", "implicitfast", "--plant", "rk4-current"), "--integrator"),
    (("--integrator", "rk4", "--plant", "dcmotor-euler"), "--integrator"),
    (("--reduced-step", "3e-4"), "--reduced-step"), (("--perturb", "m/2"), "--perturb"),
    (("--perturb", "mass*2"), "--perturb"), (("--perturb", "m*-1"), "--perturb"),
    (("--perturb", "d=0.2"), "--perturb")])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, args, arg):
    out = tmp_path / "run"
    res = _validate(*args, "--out", str(out), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert arg in res.stderr and len(res.stderr.strip().splitlines()) <= 3
    assert not out.exists() and not (tmp_path / "logs").exists()


def test_ics_from_csv(tmp_path):
    f = tmp_path / "ics.csv"
    f.write_text("r,rdot,theta,thetadot,i\n0.2,0,0.1,0,0\n0.25,0,-0.1,1,0\n")
    res = _validate("--ics", str(f), "--duration", "0.5", "--out", str(tmp_path / "run"),
                    "--models", "mujoco,redundant", "--json")
    # Two small offsets from the equilibrium, the default steps: consistent (exit 0).
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 2}
    assert summary["configuration"]["cases"] == 2 and summary["configuration"]["sampler"] == "csv"
    f.write_text("r,theta\n0.9,0\n")
    res = _validate("--ics", str(f), "--out", str(tmp_path / "run2"))
    assert res.returncode == 2 and "--ics" in res.stderr
