"""The five-bar manipulator on the one pipeline: held inputs against the
independent minimal-coordinate reference, the target's checks, the LQR on both drives,
validate (state and encoder feedback), condition (3) near a type-2 singularity, the logs
and the viewer's drawing from the MJCF; the default sweep, power and roa in the slow tier.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
from helpers.cli import run_cli

from references import fivebar as ref
from harness.mechanisms import get_mechanism
from reduced_model.mechanisms import fivebar as fb

FIVEBAR = get_mechanism("fivebar")
P = fb.PRESETS["dextar"]


def _run(*args, cwd=None):
    return run_cli(*args, "--mechanism", "fivebar", cwd=cwd)


# ----------------------------------------------------------------------------- held inputs
@pytest.mark.slow      # the DOP853 reference at rtol 1e-13 in Python: ~28 s on a new machine
def test_simulate_holds_the_given_inputs_against_the_minimal_model():
    """`simulate --inputs e1=V,e2=V` runs open loop; --ic sets theta1, theta4, their rates
    and the currents, theta2 and theta3 come from the loop on the nominal branch. Over
    0.1 s the redundant form (RK4 at 31 us) and the reference (Lagrange in (theta1,
    theta4), DOP853 at rtol 1e-13) agree to 1e-9 rad: RK4's error at this step on the
    armature pole (1000 1/s) is about 1e-11 over the run."""
    ic = {"theta1": 1.93, "theta4": 1.22, "theta1_dot": 0.4, "theta4_dot": -0.3,
          "i1": -0.3, "i2": 0.5}
    res = _run("simulate", "--inputs", "e1=-0.5,e2=1.0", "--ic",
               ",".join(f"{k}={v}" for k, v in ic.items()), "--duration", "0.1",
               "--sample", "0.01", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    t = np.asarray(out["t"])
    assert out["e1"][0] == -0.5 and out["e2"][-1] == 1.0 and not out.get("failure")
    y0 = [ic[k] for k in ("theta1", "theta4", "theta1_dot", "theta4_dot", "i1", "i2")]
    y = ref.simulate(asdict(P), y0, (-0.5, 1.0), t)[0]
    for k, name in enumerate(("theta1", "theta4")):
        np.testing.assert_allclose(out[name], y[:, k], rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(out["i1"], y[:, 4], rtol=0, atol=1e-8)
    dep = np.array([ref.dependent_angles(asdict(P), row[:2]) for row in y])
    np.testing.assert_allclose(out["theta2"], dep[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["theta3"], dep[:, 1], rtol=0, atol=1e-9)


def test_the_equilibrium_voltages_hold_the_links_against_gravity():
    """The LQR's equilibrium: both motors hold P at the target with the voltages of the
    statics (virtual work, reduced_model.mechanisms.fivebar.holding_equilibrium); held open loop
    from the equilibrium, the five-bar stays put (to round-off over 0.2 s)."""
    hold = fb.holding_equilibrium(P, fb.DEFAULT_TARGETS["dextar"])
    res = _run("design", "--json")
    assert res.returncode == 0, res.stderr
    point = json.loads(res.stdout)["equilibrium"]
    np.testing.assert_allclose([point["e1"], point["e2"]], hold.voltages, rtol=1e-10)
    np.testing.assert_allclose([point["theta2"], point["theta3"]], hold.q[2:], atol=1e-10)
    assert point["e1"] < 0 < point["e2"]            # both used, against each other's side
    e = f"e1={point['e1']!r},e2={point['e2']!r}"
    ic = f"i1={point['i1']!r},i2={point['i2']!r}"
    res = _run("simulate", "--inputs", e, "--ic", ic, "--duration", "0.2", "--json")
    out = json.loads(res.stdout)
    for name in ("theta1", "theta4", "theta2", "theta3"):
        assert np.ptp(out[name]) < 1e-9, (name, np.ptp(out[name]))


@pytest.mark.parametrize("target,needle", [("0,0.5", "outside the workspace"),
                                           ("0,0.1936", "too close to a singularity"),
                                           ("0,abc", "expected X,Y")])
def test_a_target_outside_the_workspace_or_at_a_singularity_is_one_line(tmp_path, target,
                                                                         needle):
    """(0, 0.5) is beyond both arms' reach (0.2 m); (0, 0.1936) is reachable (the edge
    is at 0.19365) but both arms are nearly stretched (type-1 measure below 0.05);
    nothing is written."""
    res = _run("validate", "--target", target, "--cases", "2", "--duration", "0.01",
               "--out", tmp_path / "run", cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "--target" in res.stderr and needle in res.stderr, res.stderr
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- validate
@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """16 cases of the default region over 0.3 s (the default: 128 over 1 s)."""
    out = tmp_path_factory.mktemp("fivebar") / "run"
    res = _run("validate", "--cases", "16", "--duration", "0.3", "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    return out, json.loads(res.stdout)


def test_mujoco_and_the_redundant_model_agree_at_second_order(short_run):
    """Every case consistent; extrapolated discrepancy far below 1e-6 rad; MuJoCo's
    observed order within 0.2 of its nominal 2 on every case (with the loop's solref at
    6 dt, Mechanism.solref_steps)."""
    out, summary = short_run
    pair = summary["pairs"]["mujoco~redundant"]
    assert pair["verdicts"] == {"consistent": 16}, pair["verdicts"]
    for name in ("theta1", "theta4", "theta2", "theta3"):
        assert pair[name]["max_extrapolated"] < 1e-7, name
    order = summary["observed_order"]
    assert order["within_0.2_of_nominal"] == order["cases"] == 16, order
    assert summary["condition_3"]["min"]["mujoco"] > 0.3
    # The two exact forms, the same ODE on the loop, both RK4 at their first pair of
    # steps (83.3 and 62.5 us; no case refined): they agree to the integrators' error at
    # 62.5 us (measured 1.5e-12 rad on the driven joints, 2.7e-10 on the passive ones,
    # 2^4 times the 1.6e-11 at 31.25 us; 1e-9 leaves room), and within the two-level
    # safety factor 3 of their own error estimates.
    forms = summary["pairs"]["redundant~multipliers"]
    assert forms["verdicts"] == {"consistent": 16}, forms["verdicts"]
    for name in ("theta1", "theta4", "theta2", "theta3"):
        v = forms[name]
        assert v["max_raw"] < 1e-9, (name, v)
        assert v["max_raw"] <= 3 * (v["max_numerical_error_a"] + v["max_numerical_error_b"]), (
            name, v)


def test_the_logs_draw_the_five_bar_from_its_mjcf(short_run):
    """The rerun recording has every link of the MJCF as an entity of each model (the
    viewer's drawing), and the MCAP reads back with the case's trajectories."""
    import rerun.chunk as rc

    from harness.outputs.mcap import read_case
    out, summary = short_run
    case = sorted({c for ids in summary["kept_cases"].values() for c in ids})[0]
    paths = {str(ch.entity_path) for ch in rc.RrdReader(str(out / "run.rrd")).stream().to_chunks()}
    for model in ("mujoco", "redundant"):
        for body, geom in (("link1", "link1"), ("link2", "link2"), ("link2", "payload"),
                           ("link3", "link3"), ("link4", "link4")):
            assert f"/case{case}/fivebar/{model}/{body}/{geom}" in paths, (model, body, geom)
    data = read_case(out / "run.mcap", case, ["mujoco", "redundant"], FIVEBAR)
    assert set(data) >= {"mujoco", "redundant"}
    assert np.asarray(data["mujoco"]["z"]).shape[1] == len(FIVEBAR.state_names)


def test_output_feedback_from_the_motor_encoders_alone(tmp_path):
    """`harness sensors`: the encoders theta1, theta4 (quantized to 4096 counts a turn)
    observe the controlled subsystem; validate under the Kalman filter from them keeps
    MuJoCo and the redundant model consistent."""
    res = _run("sensors", "--json")
    assert res.returncode == 0, res.stderr
    rows = {tuple(r["sensors"]): r for r in json.loads(res.stdout)["subsets"]}
    assert rows[("theta1", "theta4")]["observable"]
    res = _run("validate", "--feedback", "observer", "--sensors", "theta1,theta4", "--cases", "4",
               "--duration", "0.2", "--no-logs", "--out", tmp_path / "run", "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 4}
    assert summary["output_feedback"]["sensors"] == ["theta1", "theta4"]


# ----------------------------------------------------------------------------- singularities
def _near_type2_target() -> tuple[float, float]:
    """The lowest point of the symmetry line still in the nominal assembly mode: there
    P is almost on the line BD, the distal links nearly collinear (type 2)."""
    for y in np.arange(0.12, 0.0, -0.001):
        try:
            fb.inverse_kinematics(P, (0.0, y))      # refuses past the boundary
        except ValueError:
            return (0.0, round(y + 0.012, 3))
    raise AssertionError("no type-2 boundary on the symmetry line")


@pytest.mark.slow      # a sweep into the singularity on every model, 5-16 s
def test_a_region_reaching_a_type2_singularity_fails_alike_and_shows(tmp_path):
    """Near the type-2 boundary, a start pushed toward it crosses condition (3)'s bound:
    near_singular on every model, reported with its smallest value in the summary and
    report.md (which says the region reaches a singularity), and conditioning.png
    drawn; a start pushed away stays healthy."""
    target = _near_type2_target()
    q = fb.inverse_kinematics(P, target)
    assert fb.conditioning(P, q).type2 > 0.05          # the target itself is allowed
    ics = tmp_path / "ics.csv"
    # theta1 up and theta4 down pull B and D apart, toward |BD| = l2 + l3 where the distal
    # links are collinear (7 mrad away here): at 2 rad/s each it is reached within 4 ms,
    # before the LQR can stop it. Pushed the other way, at rest, it stays healthy.
    rows = [(q[0], q[1], 2.0, -2.0), (q[0] - 0.05, q[1] + 0.05, 0.0, 0.0)]
    ics.write_text("theta1,theta4,theta1_dot,theta4_dot\n"
                   + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    res = _run("validate", "--target", f"{target[0]},{target[1]}", "--ics", ics, "--duration",
               "0.2", "--no-logs", "--out", tmp_path / "run", "--json", cwd=tmp_path)
    # Failing alike is agreeing: every model flags case 0 near_singular within a sample
    # of the others, and up to there the trajectories agree within the allowance (the
    # pair's verdict is consistent, as the healthy case 1's); exit 0.
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    for pair, p in summary["pairs"].items():
        assert p["verdicts"] == {"consistent": 2}, (pair, p["verdicts"])
    for model, o in summary["outcomes"].items():
        assert o["near_singular_cases"] == 1 and o["counts"].get("near_singular") == 1, \
            (model, o["counts"])
    assert any("singularity" in w for w in summary["warnings"])
    report = (tmp_path / "run" / "report.md").read_text()
    assert "near_singular" in report and "singularity" in report
    assert (tmp_path / "run" / "conditioning.png").stat().st_size > 10_000


# ----------------------------------------------------------------------------- slow tier
@pytest.mark.slow
def test_the_default_validate(tmp_path):
    """The default sweep (128 cases, 1 s): every mujoco~redundant case consistent, the
    extrapolated discrepancy at most 1e-6 rad (measured 2e-9), MuJoCo's observed order
    within 0.2 of 2 on every case (measured 1.97..2.02)."""
    res = _run("validate", "--out", tmp_path / "run", "--no-logs", "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["cases_finished"] == 128
    pair = summary["pairs"]["mujoco~redundant"]
    assert pair["verdicts"] == {"consistent": 128}
    for name in ("theta1", "theta4", "theta2", "theta3"):
        assert pair[name]["max_extrapolated"] <= 1e-6, name
    order = summary["observed_order"]
    assert order["within_0.2_of_nominal"] == 128, order


@pytest.mark.slow
def test_power_flags_small_parameter_errors(tmp_path):
    """The five-bar's power: 0.05 % in every mass, length, J0, Ra, k1 and k2 and 0.5 % in La
    and b0 are each flagged in at least 95 % of the cases. On 32 of the default region's
    cases (the whole 128-case study is a long run of its own) with one bisection step:
    the threshold reported for each sign is an error at which >= 95 % were flagged, so
    it must be at or below those errors."""
    small = {name: 5e-4 for name in ("a", "l1", "l2", "l3", "l4", "m1", "m2", "m3", "m4", "mp",
                                     "J0", "Ra", "k1", "k2")}
    small.update({"La": 5e-3, "b0": 5e-3})
    res = _run("power", "--cases", "32", "--iterations", "1", "--parameters",
               ",".join(small), "--out", tmp_path / "power", "--json")
    assert res.returncode == 0, res.stderr
    table = json.loads(res.stdout)
    print({name: (table[name]["+"], table[name]["-"]) for name in small})
    for name, eps in small.items():
        for sign in "+-":
            assert table[name][sign] is not None and table[name][sign] <= eps, (name, table[name])


@pytest.mark.slow      # 8 rays on 3 models, widened up to s = 20: ~10 s
def test_roa_draws_the_region_with_the_singular_curve(tmp_path):
    """The default search widens until every ray meets its boundary: beyond the old
    limit s = 3 on 5 of the 8 rays, just inside the near-singular starts (s = 3.831 and
    2.634) on the others; no ray is capped, so the area is the region's."""
    res = _run("roa", "--rays", "8", "--out", tmp_path / "roa", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "roa" / "roa.json").read_text())
    assert doc["mechanism"] == "fivebar" and doc["plane"] == ["theta1", "theta4"]
    assert "singular" in doc and doc["singular"]["grid"], doc.keys()
    assert (tmp_path / "roa" / "roa.png").stat().st_size > 10_000
    assert doc["s_max"] == 20 and not doc["area_is_lower_bound"]
    assert doc["cap_reason"][0] == doc["cap_reason"][6] == doc["cap_reason"][7] == \
        "near_singular"
    # The boundaries observed on these rays (the same rays of the 32-ray default study),
    # within the bisection's tolerance 0.02; the three models agree on every ray.
    observed = [3.701, 12.19, 9.574, 9.844, 9.574, 12.19, 3.701, 2.593]
    for model, d in doc["models"].items():
        assert d["capped_rays"] == [] and d["limited_rays"] == {}, model
        np.testing.assert_allclose(d["radius"], observed, atol=0.02, err_msg=model)
