"""Honest reports for a user's own file, as a user runs it: a Minitaur-style five-bar leg
(mjcf/examples/five_bar_leg.xml: two hip motors, a connect at the foot, Euler at 2 ms,
MuJoCo's default solref) through `harness validate --mjcf`.

What a careful researcher or a CI server must not be misled by: a headline resting on the
first column, a start the assembly moved without a word, a control clamped in silence,
"consistent" read as "accurate", a JUnit file that disagrees with the exit code, a report
line describing a setup that did not run, and MuJoCo's refsafe raising a solref unseen.
Every expectation is computed here a second way from the run's own files or from MuJoCo
directly, not copied from the code under test."""

from __future__ import annotations

import csv
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_cli

LEG = Path(__file__).resolve().parent.parent / "mjcf" / "examples" / "five_bar_leg.xml"
JOINTS = ("hip_L", "hip_R", "knee_L", "knee_R")
FILE_PAIR = "mujoco_file~redundant"
#: Short runs: 8 cases of 0.4 s (20 samples at the file's 10-step sample period) keep
#: the leg far from its singular fold, and the file's settings off the exact motion by
#: a few 1e-4 rad, so a tolerance between the cases' maxima splits them.
QUICK = ("--cases", "8", "--duration", "0.4")


def _rows(run: Path) -> list[dict]:
    with open(run / "cases.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def gated(tmp_path_factory):
    """The leg with its file's settings gated and a tolerance that splits the cases:
    chosen from a first run's own maxima (the median of the file pair's per-case worst),
    so the test does not hard-code how far Euler at 2 ms is off."""
    base = tmp_path_factory.mktemp("leg")
    first = run_cli("validate", "--mjcf", LEG, *QUICK, "--out", base / "first", "--no-logs")
    assert first.returncode == 0, first.stderr
    worst = [max(float(r[f"{FILE_PAIR}:max_{j}"]) for j in JOINTS) for r in _rows(base / "first")]
    tol = float(f"{np.median(worst):.3g}")
    res = run_cli("validate", "--mjcf", LEG, *QUICK, "--out", base / "run", "--no-logs",
                  "--gate", "exact,file", "--tolerance", f"rad={tol}", "--junit",
                  base / "junit.xml")
    return res, base / "run", base / "junit.xml", tol


# ----------------------------------------------------------------------------- worst variable
def test_every_headline_names_the_worst_variable_in_its_unit(gated):
    """The file pair's worst rad variable, from cases.csv's per-variable maxima, is what
    summary.json's by_unit, file_settings.by_unit, the console table and report.md's
    sentence name; on this leg it is a knee, not hip_L, the first column."""
    res, run, _, _ = gated
    rows = _rows(run)
    maxima = {j: max(float(r[f"{FILE_PAIR}:max_{j}"]) for r in rows) for j in JOINTS}
    worst = max(maxima, key=maxima.get)
    assert worst != JOINTS[0], maxima           # the defect: the first column read as worst
    summary = json.loads((run / "summary.json").read_text())
    by_unit = summary["pairs"][FILE_PAIR]["by_unit"]["rad"]
    assert by_unit["variable"] == worst
    # cases.csv writes 6 significant digits of the value summary.json holds in full.
    assert math.isclose(by_unit["max_raw"], maxima[worst], rel_tol=1e-5)
    fs = summary["file_settings"]["by_unit"]["rad"]
    assert fs["variable"] == worst and math.isclose(fs["file"], maxima[worst], rel_tol=1e-5)
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith(FILE_PAIR))
    assert f"{by_unit['max_raw']:.3g} {worst}" in line, line
    report = (run / "report.md").read_text()
    assert f"differs by up to {fs['file']:.3g} rad in {worst}" in report


# ----------------------------------------------------------------------------- tolerance
def test_the_file_pair_is_held_to_the_tolerance_and_says_so(gated):
    """Within tolerance = every joint's largest discrepancy at most the tolerance: counted
    here from cases.csv, it is summary.json's count and the console's, and some cases
    are out (the tolerance is the median of the cases' worst)."""
    res, run, _, tol = gated
    rows = _rows(run)
    within = sum(all(float(r[f"{FILE_PAIR}:max_{j}"]) <= tol for j in JOINTS) for r in rows)
    assert 0 < within < len(rows)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["pairs"][FILE_PAIR]["within_tolerance"] == within
    assert summary["tolerance"]["knee_L"] == {"value": tol, "unit": "rad"}
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith(FILE_PAIR))
    assert f"{within}/{len(rows)}" in line, line
    assert f"tolerance: {tol:g} rad" in res.stdout


def test_a_name_beats_its_unit_and_the_sentence_gives_each_bound(gated, tmp_path):
    """--tolerance rad=T,knee_L=2T,knee_R=T/2: knee_L's and knee_R's own bounds, T for the
    hips. Counted from cases.csv with those bounds, it is summary.json's count, and
    report.md's sentence gives the bound of each variable, since they differ in one unit."""
    _, _, _, tol = gated
    bounds = {"hip_L": tol, "hip_R": tol, "knee_L": 2 * tol, "knee_R": tol / 2}
    res = run_cli("validate", "--mjcf", LEG, *QUICK, "--out", tmp_path / "r", "--no-logs",
                  "--tolerance", f"rad={tol},knee_L={2 * tol},knee_R={tol / 2}")
    assert res.returncode == 0, res.stderr
    rows = _rows(tmp_path / "r")
    within = sum(all(float(r[f"{FILE_PAIR}:max_{j}"]) <= b for j, b in bounds.items())
                 for r in rows)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["pairs"][FILE_PAIR]["within_tolerance"] == within
    assert summary["tolerance"]["knee_R"]["value"] == tol / 2
    text = ", ".join(f"{j} {b:g} rad" for j, b in bounds.items())
    assert f"Held to the tolerance {text}, the file's settings meet it in {within} of" in (
        tmp_path / "r" / "report.md").read_text()


@pytest.mark.parametrize("spec,needle", [
    ("rad=0", "a finite number > 0"), ("kg=1", "neither a compared variable"),
    ("1e-3,2e-3", "a bare TOL given twice"), ("knee_L=1e-3,knee_L=2e-3", "given twice")])
def test_a_bad_tolerance_is_one_line_exit_2(tmp_path, spec, needle):
    res = run_cli("validate", "--mjcf", LEG, "--tolerance", spec, "--out", tmp_path / "r")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "argument --tolerance:" in res.stderr and needle in res.stderr
    assert not (tmp_path / "r").exists()


# ----------------------------------------------------------------------------- the gate
def test_the_exit_code_and_the_junit_failures_follow_one_rule(gated):
    """A testcase fails if and only if its pair is gated and the case does not pass:
    the accurate pair by its verdict, the file pair by the tolerance. Counted from
    cases.csv's verdicts and maxima here, the JUnit failures are exactly those, the exit
    code is 1 because there are some, and every failure message carries the figure, the
    allowance and the tolerance, in rad."""
    res, run, junit, tol = gated
    rows = _rows(run)
    expected = set()
    for r in rows:
        if r["mujoco~redundant:verdict"] not in ("consistent", "same_failure"):
            expected.add(("mujoco~redundant", r["case"]))
        if any(float(r[f"{FILE_PAIR}:max_{j}"]) > tol for j in JOINTS):
            expected.add((FILE_PAIR, r["case"]))
    tree = ET.parse(junit).getroot()
    failing = {(tc.get("classname").split(".", 1)[1], tc.get("name").split()[-1])
               for tc in tree.iter("testcase") if tc.find("failure") is not None}
    assert failing == expected and expected
    assert res.returncode == 1 == json.loads((run / "summary.json").read_text())["exit_code"]
    assert int(tree.get("failures")) == len(expected)
    pattern = re.compile(r"differs by [0-9.e+-]+ rad \(allowance [0-9.e+-]+ rad; tolerance "
                         + re.escape(f"{tol:g}") + r" rad\)")
    for tc in tree.iter("testcase"):
        failure = tc.find("failure")
        if failure is not None:
            assert pattern.search(failure.get("message")), failure.get("message")
        # Every testcase says whether it is gated and passes, as properties.
        props = {p.get("name"): p.get("value") for p in tc.iter("property")}
        assert props["gated"] == str(tc.get("classname").endswith(("mujoco~redundant",
                                                                    FILE_PAIR)))


def test_by_default_the_files_own_settings_are_a_property_not_a_failure(tmp_path):
    """The default gate is the accurate pair alone (today's exit rule): the file pair's
    cases beyond a tight tolerance are reported and fail no testcase."""
    res = run_cli("validate", "--mjcf", LEG, "--cases", "4", "--duration", "0.2", "--no-logs",
                  "--tolerance", "1e-9", "--out", tmp_path / "r", "--junit", tmp_path / "j.xml")
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["gate"]["pairs"] == ["mujoco~redundant"]
    assert summary["pairs"][FILE_PAIR]["within_tolerance"] == 0
    tree = ET.parse(tmp_path / "j.xml").getroot()
    assert tree.get("failures") == "0"


def test_a_gate_naming_a_pair_the_run_lacks_is_refused(tmp_path):
    res = run_cli("validate", "--gate", "file", "--out", tmp_path / "r")   # the stand: no file
    assert res.returncode == 2 and "argument --gate: 'file'" in res.stderr, res.stderr


# ----------------------------------------------------------------------------- the start
def _closed_knees(q_hips):
    """The knees that close the leg's loop at hip angles `q_hips`, from MuJoCo's own
    kinematics (mj_kinematics, the foot sites) and Newton's method with a finite-
    difference Jacobian: independent of the harness's derived constraints."""
    import mujoco
    model = mujoco.MjModel.from_xml_path(str(LEG))
    data = mujoco.MjData(model)
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in ("foot_L", "foot_R")]
    adr = {j: model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
           for j in JOINTS}

    def gap(knees):
        for name, value in zip(JOINTS, (*q_hips, *knees)):
            data.qpos[adr[name]] = value
        mujoco.mj_kinematics(model, data)
        d = data.site_xpos[sites[0]] - data.site_xpos[sites[1]]
        return np.array([d[0], d[2]])            # the leg's plane: x and z

    knees = np.zeros(2)
    for _ in range(50):
        g = gap(knees)
        J = np.column_stack([(gap(knees + 1e-7 * e) - g) / 1e-7 for e in np.eye(2)])
        knees = knees - np.linalg.solve(J, g)
        if np.abs(gap(knees)).max() < 1e-13:
            break
    return knees


def test_a_keyframe_that_does_not_close_the_loop_is_refused_then_named(tmp_path):
    """`crouch` turns hip_L by 0.3 rad and leaves the knees at 0. Closing the loop there
    moves the knees by the amounts MuJoCo's own kinematics give (here), far beyond the
    bound: refused in one line naming --key; with --assemble the run warns with the
    keyframe, the coordinate and the shift, and case_health.csv carries each case's."""
    knees = _closed_knees((0.3, 0.0))
    shift = float(np.max(np.abs(knees)))
    # The leg is symmetric: both knees move by the same amount, either may be named.
    coords = [c for c, k in zip(("knee_L", "knee_R"), knees) if abs(k) > shift * (1 - 1e-9)]
    assert shift > 0.1
    res = run_cli("validate", "--mjcf", LEG, "--key", "crouch", "--out", tmp_path / "r")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "argument --key: the reference 'crouch'" in res.stderr
    assert any(f"moves {c} by {shift:.3g} rad" in res.stderr for c in coords), res.stderr
    assert "--assemble" in res.stderr and not (tmp_path / "r").exists()
    res = run_cli("validate", "--mjcf", LEG, "--key", "crouch", "--assemble", "--cases", "4",
                  "--duration", "0.2", "--no-logs", "--out", tmp_path / "a")
    assert res.returncode == 0, res.stderr
    warning = next(ln for ln in res.stderr.splitlines() if "start was assembled" in ln)
    assert "'crouch'" in warning and any(f"moves {c} by {shift:.3g} rad" in warning
                                         for c in coords)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    ref = summary["start_shift"]["reference"]
    # The derived model's Newton closure and MuJoCo's kinematics agree to round-off.
    assert ref["coordinate"] in coords and math.isclose(ref["shift"], shift, rel_tol=1e-9)
    with open(tmp_path / "a" / "case_health.csv", newline="") as fh:
        health = list(csv.DictReader(fh))
    with open(tmp_path / "a" / "cases.csv", newline="") as fh:
        cases = {r["case"]: r for r in csv.DictReader(fh)}
    for row in health:
        c = cases[row["case"]]
        # Each case's own: its knees against the keyframe's (0), its hips as offset.
        want = _closed_knees((float(c["hip_L0"]), float(c["hip_R0"])))
        assert math.isclose(float(row["start_shift"]), np.max(np.abs(want)), rel_tol=1e-8)


def test_one_run_from_an_open_keyframe_says_how_far_the_assembly_moved_it():
    """`simulate` runs one case from `crouch` (it does not refuse, as validate does) but
    warns with the coordinate and the shift MuJoCo's own kinematics give; from qpos0,
    which closes the loop, it says nothing."""
    knees = _closed_knees((0.3, 0.0))
    shift = float(np.max(np.abs(knees)))
    coords = [c for c, k in zip(("knee_L", "knee_R"), knees) if abs(k) > shift * (1 - 1e-9)]
    res = run_cli("simulate", "--mjcf", LEG, "--key", "crouch", "--duration", "0.02")
    assert res.returncode == 0, res.stderr
    warnings = [ln for ln in res.stderr.splitlines() if ln.startswith("harness simulate: warning:")]
    assert len(warnings) == 1, res.stderr
    assert "'crouch'" in warnings[0]
    assert any(f"moved {c} by {shift:.3g} rad" in warnings[0] for c in coords), warnings[0]
    res = run_cli("simulate", "--mjcf", LEG, "--duration", "0.02", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["warnings"] == [], res.stderr


def test_a_file_whose_sites_do_not_meet_is_refused(tmp_path):
    """The right foot site moved 1 cm: qpos0 leaves the loop open by 0.01 m."""
    text = LEG.read_text().replace('site name="foot_R" pos="-0.05 0', 'site name="foot_R" '
                                   'pos="-0.04 0')
    path = tmp_path / "open_leg.xml"
    path.write_text(text)
    res = run_cli("validate", "--mjcf", path, "--out", tmp_path / "r")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "argument --mjcf: the reference 'qpos0' leaves the loops open by 0.01" in res.stderr


# ----------------------------------------------------------------------------- clamps
def test_a_clamped_control_is_named_and_saturates_every_case(tmp_path):
    """motor_L=5 on ctrlrange [-2, 2]: one warning line when parsed, the run holds 2, and
    every case of every model counts as saturating an input."""
    res = run_cli("validate", "--mjcf", LEG, "--ctrl", "motor_L=5", "--cases", "4",
                  "--duration", "0.2", "--no-logs", "--out", tmp_path / "r")
    # Held at 2 on every model alike, MuJoCo and the exact model agree: exit 0.
    assert res.returncode == 0, res.stderr
    first = [ln for ln in res.stderr.splitlines() if "ctrlrange" in ln]
    assert first and first[0] == ("harness validate: warning: control motor_L=5 is beyond its "
                                  "ctrlrange [-2, 2]: held at 2, as MuJoCo clamps ctrl (every "
                                  "model runs the clamped value; the cases count as saturated)")
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert {m: o["saturated_cases"] for m, o in summary["outcomes"].items()} == \
        {m: 4 for m in summary["outcomes"]}
    assert any("ctrlrange" in w for w in summary["warnings"])
    # A control within its range is not a clamp: no warning, no saturation.
    res = run_cli("validate", "--mjcf", LEG, "--ctrl", "motor_L=1", "--cases", "2",
                  "--duration", "0.2", "--no-logs", "--out", tmp_path / "s")
    assert "ctrlrange" not in res.stderr
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert all(o["saturated_cases"] == 0 for o in summary["outcomes"].values())


# ----------------------------------------------------------------------------- what ran
@pytest.mark.parametrize("flags,integrator,dt", [
    ((), "RK4", 0.00025),
    (("--integrator", "euler", "--dt", "0.002"), "EULER", 0.002),
    (("--dt", "0.0005"), "RK4", 0.0005)])
def test_every_report_line_describes_the_setup_that_ran(tmp_path, flags, integrator, dt):
    """summary.json's plant description, report.md's plant line and the file section's
    accurate setup all say the integrator and timestep MuJoCo ran (as the run's own
    mujoco_timesteps record them), and none still says the setup's defaults."""
    res = run_cli("validate", "--mjcf", LEG, *flags, "--cases", "2", "--duration", "0.2",
                  "--no-logs", "--out", tmp_path / "r")
    # The gate is the accurate pair, whatever integrator it runs: each of these steps is
    # small enough for the leg's 0.2 s, so MuJoCo agrees with the exact model.
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["configuration"]["mujoco_timesteps"][0] == dt
    text = summary["plant"]["description"]
    assert text.startswith(f"{integrator} at dt = ") and f"{dt:g} s" in text, text
    if flags:
        assert "file timestep / 8" not in text and "RK4 at dt = 0.00025" not in text
    report = (tmp_path / "r" / "report.md").read_text()
    assert f"- MuJoCo plant `accurate`: {text}" in report
    assert summary["file_settings"]["accurate_description"] == text


def test_refsafe_raising_the_files_solref_is_said(tmp_path):
    """solref 0.002 s at the file's 2 ms: MuJoCo's refsafe runs it as 2 timesteps, 0.004 s
    (MuJoCo's option-flag-refsafe: max(solref[0], 2 timestep)); the run says so."""
    text = LEG.read_text().replace('<connect name="foot"', '<connect name="foot" '
                                   'solref="0.002 1"')
    path = tmp_path / "stiff_leg.xml"
    path.write_text(text)
    res = run_cli("validate", "--mjcf", path, "--cases", "2", "--duration", "0.2", "--no-logs",
                  "--out", tmp_path / "r")
    assert res.returncode == 0, res.stderr          # the accurate pair ties its own solref
    line = ("MuJoCo's refsafe runs equality 'foot''s solref time constant 0.002 s as 0.004 s "
            "(2 timesteps) at the file's settings (dt = 0.002 s)")
    assert line in res.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert any(line in w for w in summary["warnings"])
    assert any(line in r for r in summary["file_settings"]["refsafe"])


# ----------------------------------------------------------------------------- figures
@pytest.fixture(scope="module")
def result():
    """The leg's validate result in this process (the figures take it, not the files)."""
    from harness.mechanisms.from_mjcf import mjcf_mechanism
    from harness.pipeline.config import SweepConfig
    from harness.studies.validate import run_validation
    m = mjcf_mechanism(LEG)
    return run_validation(SweepConfig(mechanism=m, params=m.preset(), params_label="file",
                                      cases=8, duration=0.4, nthread=1))


def test_the_discrepancy_scatter_shows_two_coordinates(result):
    """The leg's region has two coordinates and their rates; the scatter's axes are the
    two hips, whichever rate correlates more with the discrepancy."""
    from harness.outputs.figures import scatter_axes
    values = np.log10(result.pairs["mujoco~redundant"].variables["knee_L"].max)
    i, j = scatter_axes(result, values)
    names = [result.config.region[k].name for k in (i, j)]
    assert sorted(names) == ["hip_L", "hip_R"], names


def test_the_timestep_axis_labels_do_not_overlap(result):
    """Every pair of x tick labels of every panel of error_vs_timestep.png: their drawn
    extents are disjoint (the default locator labelled minor ticks on an axis spanning
    less than a decade, and the texts ran into each other)."""
    import matplotlib.pyplot as plt

    from harness.outputs.figures import error_vs_timestep_figure
    fig = error_vs_timestep_figure(result)
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels()
                     if t.get_text() and t.get_visible()]
            assert len(boxes) >= 2
            for a in range(len(boxes)):
                for b in range(a + 1, len(boxes)):
                    assert not boxes[a].overlaps(boxes[b]), (ax.get_title(), a, b)
    finally:
        plt.close(fig)


# ----------------------------------------------------------------------------- small defects
@pytest.mark.parametrize("text,needle", [
    ('<mujoco>\n  <worldbody>\n    <body name="a">\n  </worldbody>\n</mujoco>\n',
     "line 3: the element <body> opened here is not closed"),
    ('<mujoco>\n <worldbody><body><joint type="hinge" foo="1"/></body></worldbody></mujoco>',
     "line 2: element <joint>: unrecognized attribute: 'foo'"),
    ('<mujoco>\n <worldbody>\n  <body>\n   <joint/>\n   <geom size="-1"/>\n  </body>\n'
     ' </worldbody>\n</mujoco>', "line 5: size 0 must be positive in geom"),
    ("", "the file is empty")])
def test_a_broken_file_names_the_file_the_line_and_the_problem(tmp_path, text, needle):
    path = tmp_path / "broken.xml"
    path.write_text(text)
    res = run_cli("validate", "--mjcf", path, "--out", tmp_path / "r")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert f"argument --mjcf: '{path}': {needle}" in res.stderr, res.stderr


def test_a_new_model_is_not_announced_as_the_machines_first_run(tmp_path, monkeypatch, capsys):
    """The code of every model not cached yet is derived once; the line says that, not
    "first run on this machine", which was false for every file after the first."""
    from reduced_model import codegen
    monkeypatch.setenv("REDUCED_MODEL_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "_announced", [])
    codegen.cached_module("a key no model has", lambda: "x = 1\n")
    err = capsys.readouterr().err
    assert "not cached yet" in err and "first run on this machine" not in err


def test_a_held_pair_passes_a_case_both_sides_fail_alike():
    """The file's pair is held to the tolerance, but a case where MuJoCo and the exact model
    fail alike (nothing compared: the discrepancies are NaN) passes, as it does for every
    other pair; one side failing alone fails; within the tolerance passes, beyond it not."""
    from harness.comparison import PairMetrics, VariableMetrics
    from harness.pipeline.verdicts import passes
    nan = float("nan")
    d = np.array([nan, 5e-4, 5e-3, 5e-4])
    v = VariableMetrics(*([d] * 7))
    pr = PairMetrics(verdict=np.array(["same_failure", "consistent", "consistent",
                                       "failed_a"], dtype=object),
                     failed_side=np.array(["", "", "", "a"], dtype=object),
                     variables={"hip_L": v})
    got = passes("mujoco_file~redundant", pr, {"hip_L": 1e-3})
    assert got.tolist() == [True, True, False, False]
