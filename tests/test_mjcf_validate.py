"""`harness validate --mjcf FILE` and `simulate --mjcf`: a
user's closed-chain MJCF validated against the exact model derived from it, at the
harness's accurate settings and at the file's own, with limits and contacts that become
active mid-run reported per case.

The file is `mjcf/examples/crank_rocker.xml`, written as a user would (a site-form
connect at MuJoCo's default solref 0.02 s, implicitfast at 2 ms); its variants narrow the
rocker's range or put an obstacle in the crank's way."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_cli

ROOT = Path(__file__).resolve().parent.parent
CRANK_ROCKER = ROOT / "mjcf" / "examples" / "crank_rocker.xml"
#: Eight cases over half a second, the crank driven by 0.05 N m: the crank swings through
#: 1.5 rad and the rocker 0.6 rad (simulate shows it), so the loop works through a large
#: part of its motion.
QUICK = ("--ctrl", "drive=0.05", "--cases", "8", "--duration", "0.5", "--workers", "1",
         "--no-logs", "--seed", "3")
#: The limit and contact are met within 0.3 s; four cases show them.
SHORT = ("--ctrl", "drive=0.05", "--cases", "4", "--duration", "0.3", "--workers", "1",
         "--no-logs", "--seed", "3")


@pytest.fixture(scope="module")
def crank_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mjcf") / "run"
    res = run_cli("validate", "--mjcf", CRANK_ROCKER, *QUICK, "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    return out, json.loads(res.stdout)


def _health(run: Path):
    with open(run / "case_health.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_accurate_mujoco_agrees_with_the_derived_model_at_second_order(crank_run):
    _, s = crank_run
    assert set(s["pairs"]) == {"mujoco~redundant", "mujoco~multipliers",
                               "mujoco_file~redundant", "redundant~multipliers"}
    assert s["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 8}
    # RK4 with every loop's solref tied to 4 dt: the constraint's softness is O(dt^2), so
    # MuJoCo approaches the exact model at order 2 (the stand and the five-bar see
    # 1.97..2.02); 0.2 is the harness's usual band.
    order = s["observed_order"]
    assert order["cases"] == 8 and order["within_0.2_of_nominal"] == 8
    assert abs(order["median"] - 2.0) < 0.1
    # The two exact forms are the same ODE on the constraint manifold, both integrated
    # by RK4 at 1.25e-4 s: their difference is round-off and O(h^4) (measured 5e-13).
    assert s["pairs"]["redundant~multipliers"]["crank"]["max_raw"] < 1e-10


def test_file_settings_are_reported_in_one_sentence_with_a_work_precision_line(crank_run):
    run, s = crank_run
    found = s["file_settings"]
    # The file's solref time constant (0.02 s) is 40x the accurate one at the finest level
    # (4 x 1.25e-4 s); the loop's stiffness goes as 1/tau^2 (1600x), so the file's loops
    # open by at least a thousand times more (measured 2e6: its softness also lets the
    # motion differ, which loads the loop more).
    assert found["file_loop_opening"] > 1e3 * found["accurate_loop_opening"]
    assert found["accurate_loop_opening"] < 1e-8
    lines = {ln["setup"]: ln for ln in found["lines"]}
    file_line, acc = lines["file"]["max_discrepancy"], lines["accurate"]["max_discrepancy"]
    assert lines["file"]["timesteps"] == [0.002, 0.001, 0.0005, 0.00025]
    # implicitfast is first order: a halving of a pure step error keeps 1/2 of it (the
    # measured ratios 0.49, 0.47 sit there; 0.45 allows for a maximum over cases and
    # samples not being an asymptotic error). At the file's solref the error levels off
    # at the softness of its loop: the last halving keeps more (measured 0.69 over 0.5 s,
    # 0.89 over the default 1 s).
    ratios = [b / a for a, b in zip(file_line, file_line[1:])]
    assert all(r >= 0.45 for r in ratios) and ratios[-1] > 0.6
    # At the accurate settings the line is second order: the error falls ~4x per halving.
    assert 3.0 < acc[0] / acc[1] < 5.0
    report = (run / "report.md").read_text()
    assert "At the file's settings the loops open by" in report
    assert "Refining the file's timestep 8x keeps" in report
    # No power study to point to: the file has no named parameters (power takes no --mjcf).
    assert "Not measured: `harness power`" in report and "run `harness power`" not in report
    assert (run / "work_precision.png").stat().st_size > 10_000
    assert s["configuration"]["file_plant"]["integrator"] == "IMPLICITFAST"
    assert "mujoco_file" in s["configuration"]["models"]


def test_held_controls_are_clamped_as_mujoco_clamps_them():
    res = run_cli("simulate", "--mjcf", CRANK_ROCKER, "--ctrl", "drive=1", "--duration", "0.01",
                  "--sample", "0.002", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert set(doc["u_drive"]) == {0.2}        # the file's ctrlrange is -0.2..0.2
    both = {}
    for model in ("redundant", "mujoco"):
        res = run_cli("simulate", "--mjcf", CRANK_ROCKER, "--ctrl", "drive=0.05", "--model", model,
                      "--duration", "0.1", "--sample", "0.05", "--json")
        assert res.returncode == 0, res.stderr
        both[model] = json.loads(res.stdout)["crank"]
    # MuJoCo's RK4 at 1.25e-4 s with solref 5e-4 s against the exact model: the validate
    # run above agrees to 2e-9 rad over 0.5 s; 1e-6 leaves room and still fails on any
    # mapping error (the crank moves 0.38 rad in 0.1 s).
    assert abs(both["mujoco"][-1] - both["redundant"][-1]) < 1e-6
    assert both["redundant"][-1] > 0.3


def _variant(tmp_path, old, new, name) -> Path:
    text = CRANK_ROCKER.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def test_a_joint_limit_reached_mid_run_is_a_plastic_impact_of_the_exact_model(tmp_path):
    # The rocker swings to -0.59 rad by 0.2 s: a range of +-0.3 rad is reached mid-run
    # (at 0.125-0.139 s over these cases). The exact model takes it as a unilateral
    # constraint (located plastic impact, then held: the drive and the spring press the
    # one-dof loop onto it); no case ends there any more.
    path = _variant(tmp_path, 'range="-2.5 2.5"', 'range="-0.3 0.3"', "narrow.xml")
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", path, *SHORT, "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    rows = _health(out)
    assert {r["model"] for r in rows} == {"mujoco", "mujoco_file", "redundant", "multipliers"}
    assert all(r["outcome"] == "completed" for r in rows), rows
    by = {(r["case"], r["model"]): r for r in rows}
    for case in map(str, range(4)):
        red, mul, mj, mf = (by[case, m] for m in ("redundant", "multipliers", "mujoco",
                                                   "mujoco_file"))
        assert red["limit_events"] == mul["limit_events"] == mj["limit_events"] == "1"
        t_red = float(red["first_event_time"])
        assert 0.12 < t_red < 0.14
        # The two exact forms locate the impact alike, to their RK4 error (~1e-13 s).
        assert abs(float(mul["first_event_time"]) - t_red) < 1e-11
        # MuJoCo enters the limit where the exact bound is: before it the runs agree to
        # ~1.5e-9 rad at 4 rad/s, and the entry is interpolated linearly over a step
        # (error ~ dt^2 g''/8 / v ~ 1e-8 s); measured 0.5e-9..7.3e-9 s. The verdict's check is
        # EVENT_TIME_STEPS = 2 steps (2.5e-4 s).
        assert abs(float(mj["first_event_time"]) - t_red) < 2e-8
        # The jump of the rocker's rate: the exact one is the whole pre-impact rate
        # (plastic); MuJoCo's, measured 40 steps after its entry, is close to it
        # (restitution ~3e-4 at damping ratio 30, LIMIT_DAMPRATIO, and the slow creep of
        # its penetration), measured 0.8e-4..3.3e-4 relative.
        jump = float(red["velocity_jump"])
        assert 3.5 < jump < 4.6
        assert abs(float(mj["velocity_jump"]) / jump - 1) < 1e-3
        # Penetration: round-off in the exact model; MuJoCo's soft limit at solref 4 dt
        # lets in about v tau, 4 rad/s x 1.25e-4 s x 2 = 1e-3 rad (measured 0.91e-3..1.27e-3);
        # at the file's solref (0.02 s, damping ratio 1) 30 times more (0.033 rad).
        assert float(red["max_penetration"]) < 1e-15
        assert 3e-4 < float(mj["max_penetration"]) < 3e-3
        assert 0.02 < float(mf["max_penetration"]) < 0.05
    s = json.loads(res.stdout)
    assert not any("does not describe" in w for w in s["warnings"])
    # At the accurate settings MuJoCo agrees with the exact model's impact (the samples
    # within 40 steps of it left out, its error estimate first order from there on); the
    # exact forms agree. At the file's soft solref the impact differs: MuJoCo's entry
    # comes a millisecond early, it penetrates 0.033 rad and rebounds (restitution ~e^-2
    # of a damping ratio 1 soft limit; jump 4.9-6.0 % larger), beyond the allowance.
    assert s["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 4}
    assert s["pairs"]["redundant~multipliers"]["verdicts"] == {"consistent": 4}
    assert s["pairs"]["mujoco_file~redundant"]["verdicts"] == {"differs": 4}


@pytest.mark.slow
def test_a_loop_held_by_its_dry_friction_sticks_exactly_and_mujoco_creeps_at_the_files(tmp_path):
    # frictionloss 0.5 N m on every hinge: more than the drive and gravity can overcome
    # (the breakaway generalized force on the crank is sum_j F_j |dq_j/dcrank|, 1.4 N m at
    # qpos0, against 0.37 N m), so each case, started with the region's small rates,
    # slides and sticks within the first millisecond, all three rows at once (a
    # one-freedom chain), and stays stuck.
    path = _variant(tmp_path, '<joint axis="0 1 0" damping="0.002" armature="1e-4"/>',
                    '<joint axis="0 1 0" damping="0.002" armature="1e-4" frictionloss="0.5"/>',
                    "stuck.xml")
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", path, *SHORT, "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    rows = _health(out)
    assert all(r["outcome"] == "completed" for r in rows), rows
    by = {(r["case"], r["model"]): r for r in rows}
    for case in map(str, range(4)):
        red, mul = by[case, "redundant"], by[case, "multipliers"]
        assert red["friction_events"] == mul["friction_events"] == "3"
        t_red = float(red["first_friction_time"])
        assert 0 < t_red < 1e-3
        # The two forms locate the stick alike (measured to 1e-18 s).
        assert abs(float(mul["first_friction_time"]) - t_red) < 1e-12
        # MuJoCo's friction is regularized: no events of its own.
        assert by[case, "mujoco"]["friction_events"] == "0"
    s = json.loads(res.stdout)
    pairs = s["pairs"]
    assert pairs["redundant~multipliers"]["verdicts"] == {"consistent": 4}
    # At the accurate settings (solreffriction 4 dt, solimp 0.9999) MuJoCo's stuck loop
    # holds to its soft lock's creep: within 1e-4 rad of the exact one over 0.3 s
    # (measured 2.0e-5 rad, the coupler), consistent once the samples around the stick
    # are left out and its error taken at order 1 after it.
    assert pairs["mujoco~redundant"]["verdicts"] == {"consistent": 4}
    assert max(pairs["mujoco~redundant"][v]["max_raw"] for v in
               ("crank", "coupler", "rocker")) < 1e-4
    # At the file's default solreffriction (0.02 s) MuJoCo creeps while stuck: ~0.02 rad
    # in 0.3 s (measured 0.024 rad, the coupler), beyond its error estimate: differs.
    assert pairs["mujoco_file~redundant"]["verdicts"] == {"differs": 4}
    assert max(pairs["mujoco_file~redundant"][v]["max_raw"] for v in
               ("crank", "coupler", "rocker")) > 5e-3


def test_the_exact_limit_sits_at_range_less_margin_where_mujocos_limit_pushes_to(tmp_path):
    # A margin of 0.05 on a range of -0.35: MuJoCo's limit row is active from distance
    # margin on and its reference acceleration -b v - k (r - margin) pushes toward
    # r = margin, so the pressed loop rests at -0.35 + 0.05 = -0.30, and the exact
    # model's bound is there.
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    from harness.plant import setup_of, simulate_mujoco
    from harness.runs import simulate_reduced, start_of
    path = _variant(tmp_path, 'range="-2.5 2.5"', 'range="-0.35 0.3" margin="0.05"',
                    "margin.xml")
    m = mjcf_mechanism(path, ctrl={"drive": 0.05})
    params = m.model.presets["file"]
    (limit,) = m.model.limits(params)
    assert (limit.lower, limit.upper) == pytest.approx((-0.30, 0.25), abs=1e-15)
    start = start_of(m, params, np.array([[0.04, 0.0139]]))
    law = m.controller(params)
    acc = m.plant.setups[0]
    mj = simulate_mujoco(m, params, start.reported, duration=0.25, sample_period=0.05,
                         setup=setup_of(acc), law=law)
    ex = simulate_reduced(m, "redundant", params, start.z0, duration=0.25, sample_period=0.05,
                          step=acc.dt, law=law)
    rocker = m.column["rocker"]
    assert ex.z[0, -1, rocker] == pytest.approx(-0.30, abs=1e-12)
    # MuJoCo held at -0.30 to its penetration (measured -0.3018 at dt = 2.5e-4, first
    # order in dt, as without a margin), 0.048 away from the range itself.
    assert abs(mj.z[0, -1, rocker] + 0.30) < 4e-3
    assert mj.events[0][0][1:4] == ("rocker", "lower", "entry")
    assert abs(mj.events[0][0][0] - ex.events[0][0][0]) < 2 * acc.dt


def test_the_accurate_setup_ties_the_friction_losss_solref_to_the_timestep(tmp_path):
    # The compiled model MuJoCo runs: at the accurate setup every dof's friction-loss row
    # (dof_solref/dof_solimp: solreffriction/solimpfriction) and every tendon's
    # (tendon_solref_fri/tendon_solimp_fri) take solref (4 dt, 1) and the tight solimp, at
    # each of the setup's timesteps; the file's setup keeps the file's (MuJoCo's default
    # 0.02 s, damping ratio 1). The exact model's rows carry the file's bounds.
    from harness.mechanisms.from_mjcf import ACCURATE_SOLIMP, SOLREF_STEPS, mjcf_mechanism
    from harness.plant import mujoco_model, setup_of
    text = CRANK_ROCKER.read_text().replace(
        '<joint name="rocker" type="hinge"', '<joint name="rocker" type="hinge" frictionloss="0.01"')
    text = text.replace("<equality>", '<tendon><fixed name="pair" frictionloss="0.02">'
                        '<joint joint="crank" coef="1"/><joint joint="rocker" coef="1"/></fixed>'
                        "</tendon>\n  <equality>")
    path = tmp_path / "fric.xml"
    path.write_text(text)
    m = mjcf_mechanism(path, ctrl={"drive": 0.05})
    params = m.model.presets["file"]
    assert sorted((r.kind, r.name, r.bound) for r in m.model.friction(params)) == [
        ("joint", "rocker", 0.01), ("tendon", "pair", 0.02)]
    acc = m.plant.setups[0]
    for dt in (acc.dt, acc.dt / 2):
        model = mujoco_model(m, params, setup_of(acc, timestep=dt))
        assert model.opt.timestep == dt
        np.testing.assert_allclose(model.dof_solref, [[SOLREF_STEPS * dt, 1.0]] * model.nv)
        np.testing.assert_allclose(model.dof_solimp, [ACCURATE_SOLIMP] * model.nv)
        np.testing.assert_allclose(model.tendon_solref_fri, [[SOLREF_STEPS * dt, 1.0]])
        np.testing.assert_allclose(model.tendon_solimp_fri, [ACCURATE_SOLIMP])
    model = mujoco_model(m, params, m.plant.file_setup)
    np.testing.assert_allclose(model.dof_solref, [[0.02, 1.0]] * model.nv)
    np.testing.assert_allclose(model.tendon_solref_fri, [[0.02, 1.0]])


def test_a_contact_made_mid_run_is_a_per_case_outcome(tmp_path):
    # A sphere below the crank's pivot: the crank (0.1 m, capsule radius 8 mm) points
    # straight down between 0.1 and 0.2 s and touches it (3 mm overlap); at t = 0 it is
    # 0.1 m away.
    obstacle = ('<geom name="stop" type="sphere" size="0.02" pos="0 0 -0.125" contype="1" '
                'conaffinity="1"/>\n    <body name="crank" pos="0 0 0">')
    path = _variant(tmp_path, '<body name="crank" pos="0 0 0">', obstacle, "stop.xml")
    text = path.read_text().replace('<geom fromto="0 0 0 0.1 0 0"/>',
                                    '<geom name="crank_bar" fromto="0 0 0 0.1 0 0" contype="1" '
                                    'conaffinity="1"/>')
    path.write_text(text)
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", path, *SHORT, "--out", out, "--json")
    # As with the limit: every model ends each case at the contact within a sample of
    # the others, agreeing up to there; consistent on every case (exit 0).
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    for pair, p in s["pairs"].items():
        assert p["verdicts"] == {"consistent": 4}, (pair, p["verdicts"])
    hit = [r for r in _health(out) if r["outcome"] == "contact"]
    assert hit and {r["failure_detail"] for r in hit} == {"stop/crank_bar"}
    assert all(0.05 < float(r["failed_at"]) < 0.3 for r in hit)
    # Every case on every model: the derived model watches the MJCF's contacts as MuJoCo
    # makes them.
    models = {"mujoco", "mujoco_file", "redundant", "multipliers"}
    assert sorted((r["case"], r["model"]) for r in hit) == sorted(
        (str(k), m) for k in range(4) for m in models)


@pytest.mark.parametrize("args, argument, fragment", [
    (("--key", "nope"), "--key", "nope"),
    (("--ctrl", "motor=1"), "--ctrl", "drive"),
    (("--ctrl", "drive=x"), "--ctrl", "not a number"),
    (("--region", "rocker=0.1"), "--region", "crank"),
    (("--region", "crank=0,crank_dot=0"), "--region", "no extent"),
    (("--independent", "coupler,rocker"), "--independent", ""),
    (("--mechanism", "andrews"), "--mjcf", "either --mjcf or --mechanism"),
])
def test_bad_import_options_are_one_line_exit_2_nothing_written(tmp_path, args, argument,
                                                                  fragment):
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", CRANK_ROCKER, *args, "--out", out)
    assert res.returncode == 2, res.stderr
    line = res.stderr.strip()
    assert "\n" not in line and f"argument {argument}:" in line and fragment in line
    assert not out.exists()


def test_unsupported_elements_and_misplaced_options_are_refused(tmp_path):
    path = _variant(tmp_path, '<joint name="rocker" type="hinge"',
                    '<joint name="rocker" type="hinge" damping="0.01 0.2 0"', "quadratic.xml")
    res = run_cli("validate", "--mjcf", path, "--out", tmp_path / "run")
    assert res.returncode == 2 and "argument --mjcf:" in res.stderr
    assert "quadratic" in res.stderr and "rocker" in res.stderr
    assert not (tmp_path / "run").exists()
    res = run_cli("validate", "--key", "home")
    assert res.returncode == 2 and "argument --key: needs --mjcf" in res.stderr
    res = run_cli("validate", "--mjcf", tmp_path / "missing.xml")
    assert res.returncode == 2 and "no such file" in res.stderr
    res = run_cli("roa", "--mjcf", CRANK_ROCKER)
    assert res.returncode == 2 and "does not take an MJCF" in res.stderr


def test_params_prints_what_was_derived_and_the_state_table():
    res = run_cli("params", "--mjcf", CRANK_ROCKER)
    assert res.returncode == 0, res.stderr
    # The planar loop closed by a 3D connect: the row along the hinges' axis (y) is zero.
    assert "dropped row y of connect 'pin'" in res.stdout
    rows = [ln.split() for ln in res.stdout.splitlines() if ln.startswith("   ")]
    assert [r[1] for r in rows] == ["crank", "coupler", "rocker", "crank_dot", "coupler_dot",
                                    "rocker_dot"]
    assert rows[0][3:5] == ["coordinate", "(independent)"] and rows[1][3] == "coordinate"


def test_a_keyframe_is_the_reference_and_its_loop_is_closed(tmp_path):
    # The crank at 0.4 rad with the coupler and rocker angles to 8 digits (the loop
    # closed to ~1e-9 m): the reference is the keyframe, its dependent angles refined on
    # F(q) = 0, and a run starts there.
    text = CRANK_ROCKER.read_text().replace(
        "</mujoco>", '  <keyframe>\n    <key name="swung" qpos="0.4 -0.53677096 -0.182065"/>\n'
                     "  </keyframe>\n</mujoco>")
    path = tmp_path / "keyed.xml"
    path.write_text(text)
    res = run_cli("params", "--mjcf", path, "--key", "swung")
    assert res.returncode == 0 and "reference 'swung'" in res.stdout, res.stderr
    res = run_cli("simulate", "--mjcf", path, "--key", "swung", "--model", "redundant",
                  "--duration", "0.02", "--sample", "0.01", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["crank"][0] == 0.4
    # Newton's refinement moves the rocker by less than the keyframe's last digit.
    assert abs(doc["rocker"][0] - (-0.182065)) < 5e-9


def _discrete_run(dt, out):
    res = run_cli("validate", "--mjcf", CRANK_ROCKER, *QUICK, "--integrator", "discrete",
                  "--dt", dt, "--levels", "2", "--json", "--out", out)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_the_discrete_integrator_is_validated_at_its_measured_first_order(tmp_path):
    """`--integrator discrete` (MuJoCo 4.2) is accepted, with nominal order 1 from the
    measurement (harness/mechanisms/base.py): against the exact model the worst |d| at
    2 ms over that at 1 ms is 2^1.025 here (measured), and the observed order validate
    reports is 1.037 (median, measured). Tolerance 0.1 on both: 2.5x the largest deviation
    from 1 measured on both examples from 2 ms to 0.2 ms (0.997 to 1.041), and a tenth of
    the distance to RK4's nominal 2, so a wrong order (0 or 2) cannot pass."""
    coarse, fine = _discrete_run("0.002", tmp_path / "2ms"), _discrete_run("0.001",
                                                                          tmp_path / "1ms")
    for doc in (coarse, fine):
        assert doc["configuration"]["mujoco_integrator"] == "DISCRETE"
        assert doc["configuration"]["mujoco_order"] == 1.0
        assert doc["observed_order"]["nominal"] == 1.0
        assert abs(doc["observed_order"]["median"] - 1.0) <= 0.1, doc["observed_order"]
    worst = [d["pairs"]["mujoco~redundant"]["by_unit"]["rad"]["max_raw"] for d in (coarse, fine)]
    order = float(np.log2(worst[0] / worst[1]))
    assert abs(order - 1.0) <= 0.1, (worst, order)


def test_discrete_with_the_dc_drives_is_refused_in_one_line(tmp_path):
    res = run_cli("validate", "--mechanism", "ballbeam", "--integrator", "discrete",
                  "--cases", "2", "--no-logs", cwd=tmp_path)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "discrete" in res.stderr


def test_a_start_on_a_limit_is_no_entry_on_either_side():
    # The Robotiq 2F-85 at its keyframe rests with both coupler joints on their upper
    # limits (g0 at round-off, +4e-15 rad on MuJoCo's side). The exact model counts
    # g0 <= ON_LIMIT as starting on the limit: a contact at t = 0, no impulse. MuJoCo's
    # monitor counts it the same way, so its soft limit settling from the start is no
    # entry; the events agree.
    from harness.comparison import events_agree
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    from harness.plant import setup_of, simulate_mujoco
    from harness.runs import simulate_reduced, start_of
    m = mjcf_mechanism(ROOT / "mjcf/menagerie/robotiq_2f85/2f85.xml")
    params = m.model.presets["file"]
    start = start_of(m, params, np.zeros((1, len(m.defaults.region))))
    law, acc = m.controller(params), m.plant.setups[0]
    ex = simulate_reduced(m, "redundant", params, start.z0, duration=0.02,
                          sample_period=0.01, step=acc.dt, law=law)
    mj = simulate_mujoco(m, params, start.reported, duration=0.02, sample_period=0.01,
                         setup=setup_of(acc), law=law)
    assert sorted((e[3], e[2]) for e in ex.events[0]) == [("contact", "upper")] * 2
    assert len(mj.events[0]) == 0
    assert events_agree(ex.events, mj.events, acc.dt)[0]
    # An entry on the row of an exact contact, within the time tolerance, is that
    # contact's counterpart, not an unmatched entry.
    exact = [((0.0, "a", "upper", "contact", 0.0, 0.0),)]
    assert events_agree(exact, [((4e-15, "a", "upper", "entry", 4e-4, 1e-4),)], acc.dt)[0]
    assert not events_agree(exact, [((0.01, "a", "upper", "entry", 4e-4, 1e-4),)],
                            acc.dt)[0]


def test_a_start_beyond_a_limit_fails_every_model_at_t0_with_its_violation(tmp_path):
    # The rocker's lower limit raised to 0.05 rad: the reference start (rocker near 0)
    # lies beyond it. No model's run from there is of the mechanism, so every model fails
    # the case at t = 0 with the same label, and its violation (0.05 - rocker) is kept.
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    from harness.pipeline.outcomes import _event_columns
    from harness.plant import setup_of, simulate_mujoco
    from harness.runs import simulate_reduced, start_of
    path = _variant(tmp_path, 'range="-2.5 2.5"', 'range="0.05 2.5"', "outside.xml")
    m = mjcf_mechanism(path, ctrl={"drive": 0.05})
    params = m.model.presets["file"]
    start = start_of(m, params, np.zeros((2, len(m.defaults.region))))
    law, acc = m.controller(params), m.plant.setups[0]
    violation = 0.05 - start.reported[0, m.column["rocker"]]
    assert violation > 1e-3
    runs = [simulate_reduced(m, form, params, start.z0, duration=0.05, sample_period=0.01,
                             step=acc.dt, law=law) for form in ("redundant", "multipliers")]
    runs.append(simulate_mujoco(m, params, start.reported, duration=0.05, sample_period=0.01,
                                setup=setup_of(acc), law=law))
    for tr in runs:
        assert list(tr.failure) == ["start_outside_limit:rocker"] * 2, tr.model
        assert list(tr.failed_at) == [0.0, 0.0]
        # The violation, from the same reported start on both sides: to round-off.
        cols = _event_columns(tr.events)
        np.testing.assert_allclose(cols["max_penetration"], violation, rtol=1e-9)
        # No entry or impact: a start beyond the limit is not moving onto it.
        assert list(cols["limit_events"]) == [0, 0]
        # Frozen at the start.
        np.testing.assert_allclose(tr.z[:, -1, m.column["rocker"]],
                                   start.reported[:, m.column["rocker"]], atol=1e-12)


def test_the_event_columns_are_only_for_a_mechanism_with_limits(tmp_path):
    # The five-bar declares no limits: its case_health.csv keeps the columns it had
    # before limits (the file unchanged), while the crank-rocker's (a range on the rocker)
    # carries the four event columns after them.
    out = tmp_path / "fb"
    res = run_cli("validate", "--mechanism", "fivebar", "--cases", "2", "--duration", "0.2",
                  "--workers", "1", "--no-logs", "--seed", "1", "--out", out)
    assert res.returncode == 0, res.stderr
    with open(out / "case_health.csv", newline="") as fh:
        header = next(csv.reader(fh))
    before = ["case", "model", "outcome", "failed_at", "min_conditioning",
              "t_min_conditioning", "max_residual", "failure_detail", "start_shift",
              "start_shift_coordinate"]
    assert header == before
    from harness.outputs.cases import EVENT_COLUMNS
    out = tmp_path / "cr"
    res = run_cli("validate", "--mjcf", CRANK_ROCKER, *SHORT, "--out", out)
    assert res.returncode == 0, res.stderr
    with open(out / "case_health.csv", newline="") as fh:
        assert next(csv.reader(fh)) == before + list(EVENT_COLUMNS)


def test_an_entry_too_near_the_end_to_measure_its_jump_is_unresolved(tmp_path):
    # MuJoCo's jump is its limit's rate EVENT_WINDOW_STEPS steps after the entry: an
    # entry in the last steps of a run has none. It is recorded with a NaN jump, and
    # matches no exact impact (it used to keep -rate_before, the whole plastic jump, and
    # so matched whatever MuJoCo's limit then did).
    from harness.comparison import events_agree
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    from harness.plant import LimitMonitor
    from harness.runs import start_of
    path = _variant(tmp_path, 'range="-2.5 2.5"', 'range="-0.3 0.3"', "narrow.xml")
    m = mjcf_mechanism(path)
    params = m.model.presets["file"]
    z = start_of(m, params, np.zeros((1, len(m.defaults.region)))).reported.copy()
    rocker = m.column["rocker"]
    nc = len(m.coordinates)
    z[0, rocker], z[0, nc + rocker] = -0.2999, -4.0      # 1e-4 rad inside, moving in
    dt = 1.25e-4
    mon = LimitMonitor.of(m, params, z, dt)
    z1 = z.copy()
    z1[0, rocker] = -0.3004                              # through it in one step
    mon.after_step(z1, dt, np.ones(1, dtype=bool))
    (entry,) = mon.events()[0]
    assert entry[1:4] == ("rocker", "lower", "entry")
    # Interpolated linearly: 1e-4 of the 5e-4 travelled, a fifth of the step.
    assert entry[0] == pytest.approx(0.2 * dt, rel=1e-6)
    assert np.isnan(entry[4])
    exact = [((entry[0], "rocker", "lower", "impact", 4.0, 0.0),)]
    assert not events_agree(exact, [(entry,)], dt)[0]
    # The same for a case stopped (failed) within the window: its rate is not measured.
    mon = LimitMonitor.of(m, params, z, dt)
    mon.after_step(z1, dt, np.ones(1, dtype=bool))
    mon.after_step(z1, 50 * dt, np.zeros(1, dtype=bool))
    assert np.isnan(mon.events()[0][0][4])


def _hinge_rebound(zeta: float, dt: float) -> tuple[float, int]:
    """A free hinge (no gravity) thrown at 1 rad/s onto its lower limit with the accurate
    setup's limit (solref (SOLREF_STEPS dt, zeta), ACCURATE_SOLIMP), RK4 at `dt`: its rate
    0.2 s later (the rebound, or the creep out of the limit) and whether the limit is
    still active then."""
    import mujoco

    from harness.mechanisms.from_mjcf import ACCURATE_SOLIMP, SOLREF_STEPS
    imp = " ".join(f"{v:g}" for v in ACCURATE_SOLIMP)
    xml = f"""<mujoco><compiler angle="radian"/>
      <option timestep="{dt}" integrator="RK4" gravity="0 0 0"/>
      <worldbody><body><joint type="hinge" axis="0 0 1" limited="true" range="-0.1 1"
        solreflimit="{SOLREF_STEPS * dt} {zeta}" solimplimit="{imp}"/>
        <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.1" contype="0"
          conaffinity="0"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qvel[0] = -1.0
    for _ in range(round(0.2 / dt)):
        mujoco.mj_step(model, data)
    return float(data.qvel[0]), int(data.nefc)


@pytest.mark.parametrize("dt", [2.5e-4, 1.25e-4])
def test_mujocos_limit_restitution_at_damping_ratios_1_and_30(dt):
    from harness.mechanisms.from_mjcf import LIMIT_DAMPRATIO
    assert LIMIT_DAMPRATIO == 30
    # The soft limit is a spring-damper that lets go when its force would turn adhesive.
    # Critically damped (ratio 1), linear: it lets go at 2 tau with e^-2 = 0.135 of the
    # impact velocity; measured 0.124 at both steps (tau = 4 dt: the same problem in
    # units of dt), the impedance 0.9999 and RK4's step account for the rest.
    v1, active1 = _hinge_rebound(1.0, dt)
    assert 0.10 < v1 < 0.15 and active1 == 0
    # At ratio 30 the stiffness is 900 times lower (k ~ 1/(tau^2 zeta^2)) and the slow
    # mode omega/(2 zeta) creeps the limit out over 2 zeta^2 tau = 1800 tau: 0.2 s later
    # (400 or 800 tau) it still acts, its rate ~ 1/(4 zeta^2) = 2.8e-4 of the impact's
    # (measured 2.54e-4): the plastic impact the exact model takes, to that figure.
    v30, active30 = _hinge_rebound(30.0, dt)
    assert active30 == 1
    assert 0.8 / (4 * 30**2) < v30 < 1.1 / (4 * 30**2)


def test_a_margin_that_leaves_no_room_in_the_range_is_refused(tmp_path):
    # range -0.1..0.1 less a margin of 0.1 on each side: the exact bounds would meet.
    path = _variant(tmp_path, 'range="-2.5 2.5"', 'range="-0.1 0.1" margin="0.1"',
                    "nomargin.xml")
    res = run_cli("validate", "--mjcf", path, "--out", tmp_path / "r")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "'rocker'" in res.stderr and "leaves no room" in res.stderr
    assert not (tmp_path / "r").exists()


def test_cases_beyond_a_limit_among_others_fail_alone_and_the_rest_run_on(tmp_path):
    # The rocker's lower limit put at its reference value: the region's cases whose crank
    # offset lowers the rocker start beyond it, the others inside. The first fail at
    # t = 0 on every model alike; the others run to the end (the hybrid integration hands
    # its health check the running cases only, so the two sets stay apart: a run mixing
    # them used to end in an IndexError).
    import csv
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    m = mjcf_mechanism(CRANK_ROCKER, ctrl={"drive": 0.05})
    rocker = float(m.nominal_state(m.model.presets["file"])[0][m.column["rocker"]])
    path = _variant(tmp_path, 'range="-2.5 2.5"', f'range="{rocker:.9f} 2.5"', "half.xml")
    out = tmp_path / "run"
    res = run_cli("validate", "--mjcf", path, "--ctrl", "drive=0.05", "--cases", "8",
                  "--duration", "0.05", "--workers", "1", "--no-logs", "--out", out)
    assert res.returncode in (0, 1), res.stderr
    with open(out / "case_health.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_case: dict = {}
    for r in rows:
        by_case.setdefault(r["case"], set()).add(r["outcome"])
    outcomes = [next(iter(v)) for v in by_case.values()]
    assert all(len(v) == 1 for v in by_case.values()), by_case      # every model alike
    assert "start_outside_limit" in outcomes and "completed" in outcomes, outcomes
