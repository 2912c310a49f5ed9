"""`harness tune`: the chosen settings checked by runs the search did not make.

The search runs MuJoCo through the harness's batched plant against the redundant form.
The checks here re-run MuJoCo as a plain ``mj_step`` loop on one ``MjData``, on a model
compiled from the *written* file (or from the original with the neighbour's settings set
by hand), against the *multipliers* form of the exact model. Tolerances:

* on this test's region (8 cases x 0.4 s) the multipliers and redundant forms, at the
  sweep's reduced steps, differ by 1.6e-13 rad and each moves by 5e-12 rad between its two
  steps (measured), and a plain mj_step loop is bit-identical to ``mujoco.batch``
  (mujoco4.md), so an independent figure must equal the one tune reports to within 1e-9
  rad (a hundred times the forms' own error, a million times below TOL) and sit within
  the tolerance;
* the neighbour must fail by a clear factor (its figure above the tolerance, not at it).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from helpers.cli import run_cli

from harness.mechanisms import register
from harness.mechanisms.from_mjcf import mjcf_mechanism
from harness.pipeline.cases import prepare
from harness.pipeline.config import SweepConfig
from harness.pipeline.levels import mujoco_start, reduced_levels
from harness.plant import mujoco_log
from harness.studies.tune import tune
from harness.studies.tune_edit import edit_mjcf
from harness.tolerance import parse_tolerance

ROOT = Path(__file__).resolve().parent.parent
CRANK = ROOT / "mjcf" / "examples" / "crank_rocker.xml"
CTRL = {"drive": 0.05}
TOL = 1e-3
#: A quick region: 8 cases over 0.4 s (20 samples); RK4, implicitfast and discrete.
QUICK = dict(cases=8, duration=0.4)
INTEGRATORS = ("implicitfast", "rk4", "discrete")


def _config(path, tol=TOL, **kw):
    m = register(mjcf_mechanism(path, ctrl=CTRL))
    units = {v: m.variable(v).unit for v in m.defaults.compared}
    return SweepConfig(mechanism=m, params=m.model.presets["file"], params_label="file",
                       models=("mujoco", "mujoco_file", "redundant"),
                       tolerance=parse_tolerance(f"{tol:g}", units), **{**QUICK, **kw}
                       ).preflight()


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "crank_rocker.tuned.xml"
    config = _config(CRANK)
    with mujoco_log(out.parent / "MUJOCO_LOG.TXT"):     # not the working directory's
        res = tune(config, import_options={"ctrl": CTRL}, write=out, integrators=INTEGRATORS)
    return config, res, out


@pytest.fixture(scope="module")
def independent_reference(tuned):
    """The multipliers form on the same cases (not the form the search compared with)."""
    config, res, _ = tuned
    _, _, x = prepare(config)
    levels = reduced_levels(config, "multipliers", config.reduced_params, x, config.law)
    return mujoco_start(config, x), levels[-1]


def _plain_run(config, model, start, cases, ctrl=CTRL):
    """MuJoCo as a plain mj_step loop, one case at a time, sampled at the sweep's sample
    period with the held control: cases x samples x compared columns."""
    m = config.mechanism
    cols = [m.column[v] for v in m.defaults.compared]
    steps = int(round(config.sample_period / model.opt.timestep))
    nsample = int(round(config.duration / config.sample_period)) + 1
    qpos, qvel, _ = m.plant.mujoco_state(config.params, model, start[cases])
    out = np.empty((len(cases), nsample, len(cols)))
    joints = [model.joint(v).qposadr[0] for v in m.defaults.compared]
    for j in range(len(cases)):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = qpos[j], qvel[j]
        for name, value in ctrl.items():
            data.ctrl[model.actuator(name).id] = value
        for k in range(nsample):
            if k:
                for _ in range(steps):
                    mujoco.mj_step(model, data)
            out[j, k] = data.qpos[joints]
    return out


def _independent_worst(config, model, reference, cases, ctrl=CTRL):
    start, ref = reference
    m = config.mechanism
    cols = [m.column[v] for v in m.defaults.compared]
    z = _plain_run(config, model, start, cases, ctrl)
    return float(np.max(np.abs(z - ref.z[cases][:, :, cols])))


def test_chosen_settings_meet_tol_in_an_independent_run(tuned, independent_reference):
    config, res, out = tuned
    assert res.chosen is not None and res.chosen.meets
    model = mujoco.MjModel.from_xml_path(str(out))
    cases = np.arange(config.cases)
    worst = _independent_worst(config, model, independent_reference, cases)
    assert worst <= TOL
    # Measured: the independent figure (multipliers form, plain loop) and tune's (redundant
    # form, batch) differ by 8.3e-14 rad here; 1e-9 is ~10^4 times that, 10^-6 of TOL.
    assert abs(worst - res.chosen.worst_value) <= 1e-9, (worst, res.chosen.worst_value)
    # Cheaper than the accurate settings. (The cost formula itself is not recomputed here:
    # that would only restate the code; the per-iteration cost is checked against an
    # independent timing in the slow tier.)
    assert res.chosen.cost < res.accurate_cost
    assert 0 < res.chosen.margin < 1


def test_the_cheapest_rejected_neighbour_really_fails(tuned, independent_reference):
    config, res, _ = tuned
    n = res.neighbour
    assert n is not None and not n.meets
    # Its settings set by hand on the original file (no harness code builds this model).
    spec = mujoco.MjSpec.from_file(str(CRANK))
    spec.option.timestep = n.settings.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator,
                                     f"mjINT_{n.settings.integrator.upper()}")
    spec.option.tolerance = n.settings.solver_tolerance
    spec.option.iterations = n.settings.iterations
    for eq in spec.equalities:
        eq.solref, eq.solimp = list(n.settings.solref), list(n.settings.solimp)
    model = spec.compile()
    worst = _independent_worst(config, model, independent_reference, np.array([n.worst_case]))
    assert worst > 1.2 * TOL, worst
    # Measured difference of the two forms' figures here: 2.9e-14 rad (bound 1e-9).
    assert abs(worst - n.worst_value) <= 1e-9
    # Every neighbour differs from the chosen in one coordinate and none is cheaper and
    # meeting (else it would have been chosen).
    for e in res.neighbours:
        assert not (e.meets and e.cost < res.chosen.cost)


def test_tuned_xml_differs_only_in_the_intended_attributes(tuned):
    _, res, out = tuned
    before, after = CRANK.read_text(), out.read_text()
    # MuJoCo's parser takes '--' inside a comment (the example's has one); ElementTree
    # does not: the comments are compared as text below.
    a, b = (ET.fromstring(re.sub(r"<!--.*?-->", "", t, flags=re.S)) for t in (before, after))
    allowed = {"option": {"timestep", "integrator", "tolerance", "iterations"},
               "connect": {"solref", "solimp"}}
    changed = []
    ea, eb = list(a.iter()), list(b.iter())
    assert [e.tag for e in ea] == [e.tag for e in eb]
    for x, y in zip(ea, eb):
        keys = set(x.attrib) | set(y.attrib)
        diff = {k for k in keys if x.attrib.get(k) != y.attrib.get(k)}
        assert diff <= allowed.get(x.tag, set()), (x.tag, diff)
        changed += [(x.tag, k) for k in diff]
    assert changed, "the tuned file changes nothing"
    # The comments and layout outside the edited tags are kept byte for byte.
    assert before.split("-->")[0] in after
    kept = [ln for ln in before.splitlines() if "<option" not in ln and "<connect" not in ln]
    assert kept == [ln for ln in after.splitlines() if "<option" not in ln
                    and "<connect" not in ln]
    # MuJoCo compiles what tune chose.
    model = mujoco.MjModel.from_xml_path(str(out))
    s = res.chosen.settings
    assert model.opt.timestep == s.timestep
    assert mujoco.mjtIntegrator(model.opt.integrator).name == f"mjINT_{s.integrator.upper()}"
    np.testing.assert_array_equal(model.eq_solref[0], s.solref)
    np.testing.assert_array_equal(model.eq_solimp[0], s.solimp)
    body = res.diff.splitlines()[2:]            # past the ---/+++ header
    removed = [ln for ln in body if ln.startswith("-")]
    added = [ln for ln in body if ln.startswith("+")]
    assert len(removed) == len(added) == 2, res.diff     # the <option> and the <connect>


def test_refsafe_every_written_solref_runs_as_written(tuned):
    """With refsafe on (the file's default) no candidate asks for a solref below 2 dt:
    the value written is the value MuJoCo runs, and the tuned model reports no raise."""
    _, res, out = tuned
    assert res.refsafe_on
    for e in res.evaluations:
        if e.settings.integrator == "discrete":      # refsafe leaves equalities as authored
            continue
        assert e.settings.solref[0] >= 2 * e.settings.timestep * (1 - 1e-12), e.settings
    from harness.plant import refsafe_raises
    assert refsafe_raises(mujoco.MjModel.from_xml_path(str(out))) == []


def test_refsafe_disabled_searches_below_two_steps(tmp_path):
    text = CRANK.read_text().replace(
        '<option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>',
        '<option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81">'
        '<flag refsafe="disable"/></option>')
    path = tmp_path / "norefsafe.xml"
    path.write_text(text)
    config = _config(path, tol=1e-9, cases=2, duration=0.2)
    with mujoco_log(tmp_path / "MUJOCO_LOG.TXT"):      # its unstable runs' warnings
        res = tune(config, import_options={"ctrl": CTRL}, write=tmp_path / "t.xml",
                   integrators=("euler",), revalidate=False)
    assert not res.refsafe_on
    below = [e for e in res.evaluations if e.settings.solref[0] < 2 * e.settings.timestep]
    assert below, "refsafe off: the ladder goes below 2 dt"
    assert res.chosen is None and not (tmp_path / "t.xml").exists()


def test_revalidation_of_the_tuned_file_meets_tol(tuned):
    _, res, _ = tuned
    r = res.revalidation
    assert r["meets"] and r["within_tolerance"] == r["cases"] == 8
    # validate's own pair reads the same figure as the search (same cases, same model).
    assert r["discrepancy"]["rad"]["max"] == pytest.approx(res.chosen.worst_value, abs=1e-9)


def test_the_json_keys(tuned):
    _, res, out = tuned
    doc = res.as_dict()
    for key in ("settings", "cost_s_per_simulated_s", "discrepancy", "margin", "tuned_mjcf",
                "front"):
        assert key in doc
    assert doc["tuned_mjcf"] == str(out)
    assert set(doc["front"]) == set(INTEGRATORS)
    # The solver check: Newton at the file's 1e-8 has converged on this small model, so the
    # tight solver (1e-10, >= 100 iterations) moves the figure by well under 1 %.
    check = doc["solver_check"]
    assert check["solver_tolerance"] == 1e-10
    assert check["discrepancy"] == pytest.approx(doc["discrepancy"]["rad"]["max"], rel=1e-2)


def test_edit_keeps_defaults_and_inserts_an_absent_option(tmp_path):
    """A solref from a <default> class and no <option>: explicit attributes on the element
    and a new <option/>, the rest of the text kept; MuJoCo reads what was written."""
    text = """<mujoco>
  <!-- a > inside a comment, and <connect> named in one -->
  <default><equality solref="0.05 1"/></default>
  <worldbody>
    <body name="a"><joint name="j" type="hinge"/><geom size="0.1" mass="1"/>
      <site name="s1" pos="0.1 0 0"/></body>
    <body name="b" pos="0.1 0 0"><joint name="k" type="hinge"/><geom size="0.1" mass="1"/>
      <site name="s2"/></body>
  </worldbody>
  <equality><connect site1="s1" site2="s2" solimp='0.9 0.95 0.001 0.5 2'/></equality>
</mujoco>
"""
    out = edit_mjcf(text, {"timestep": "0.001", "integrator": "RK4"},
                    {0: {"solref": "0.004 1", "solimp": "0.9999 0.9999 0.001 0.5 2"}}, [""])
    assert "<!-- a > inside a comment, and <connect> named in one -->" in out
    assert "solimp='0.9999 0.9999 0.001 0.5 2'" in out      # its own quotes kept
    path = tmp_path / "m.xml"
    path.write_text(out)
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.opt.timestep == 0.001
    np.testing.assert_array_equal(model.eq_solref[0], [0.004, 1])
    assert model.eq_solimp[0][0] == 0.9999


def test_no_setting_meets_one_line_exit_1_nothing_written(tmp_path):
    res = run_cli("tune", "--mjcf", CRANK, "--ctrl", "drive=0.05", "--tolerance", "1e-9",
                  "--integrators", "rk4", "--cases", "2", "--duration", "0.2",
                  "--write", tmp_path / "t.xml", "--out", tmp_path / "out")
    assert res.returncode == 1, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if not ln.startswith(
        ("harness tune: warning", "reduced_model: deriving", "harness: building"))]
    assert len(lines) == 1 and "best reached is" in lines[0], res.stderr
    # The best reached is a real figure above the tolerance.
    best = float(lines[0].split("best reached is ")[1].split()[0])
    assert 1e-9 < best < 1e-3
    assert not (tmp_path / "t.xml").exists()


@pytest.mark.parametrize("args,flag", [
    (("--tolerance", "-1"), "--tolerance"),
    (("--tolerance", "knee=1e-3"), "--tolerance"),
    (("--loop-tolerance", "0"), "--loop-tolerance"),
    (("--integrators", "verlet"), "--integrators"),
    (("--write", "/nonexistent-dir/x.xml"), "--write"),
    (("--sample", "0.007"), "--sample"),
])
def test_bad_arguments_one_line_exit_2_nothing_written(tmp_path, args, flag):
    res = run_cli("tune", "--mjcf", CRANK, *args, cwd=tmp_path)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"argument {flag}" in lines[0], res.stderr
    assert list(tmp_path.iterdir()) == []


def test_tune_needs_an_mjcf(tmp_path):
    res = run_cli("tune", "--tolerance", "1e-3", cwd=tmp_path)
    assert res.returncode == 2 and "--mjcf" in res.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_crank_rocker_default_tunes_within_two_minutes(tmp_path, capsys):
    """The issue's benchmark: the crank-rocker, 32 cases x 1 s, TOL = 1e-3 rad, every
    integrator. The wall time is printed (a figure for docs/mjcf.md, not an assertion)."""
    import time
    t0 = time.perf_counter()
    res = run_cli("tune", "--mjcf", CRANK, "--ctrl", "drive=0.05", "--tolerance", "1e-3",
                  "--write", tmp_path / "t.xml", "--out", tmp_path / "out", "--json")
    wall = time.perf_counter() - t0
    assert res.returncode == 0, res.stderr
    import json
    doc = json.loads(res.stdout)
    with capsys.disabled():
        print(f"\ntune crank-rocker TOL=1e-3 rad: {wall:.1f} s wall, {doc['evaluations']} "
              f"settings, chosen {doc['settings']['integrator']} dt {doc['settings']['timestep']}"
              f", cost {doc['cost_s_per_simulated_s']:.3g} s/s, "
              f"{doc['cheaper_than_accurate']:.3g}x cheaper than accurate")
    assert doc["revalidation"]["meets"]
    assert (tmp_path / "out" / "tune.png").stat().st_size > 0


def _two_loops(tmp_path) -> Path:
    """Two crank-rockers in one file (the second passive, 0.5 m behind the first), each
    closed by its own connect: `pin` (driven) and `pin_b`."""
    text = CRANK.read_text()
    body = text[text.index("<worldbody>") + len("<worldbody>"):text.index("</worldbody>")]
    b = re.sub(r'name="(\w+)"', r'name="\1_b"', body)
    b = re.sub(r'site(\d)="(\w+)"', r'site\1="\2_b"', b)
    b = b.replace('name="crank_b" pos="0 0 0"', 'name="crank_b" pos="0 0.5 0"').replace(
        'name="rocker_b" pos="0.35 0 0"', 'name="rocker_b" pos="0.35 0.5 0"')
    two = text.replace("</worldbody>", b + "</worldbody>").replace(
        '<connect name="pin" site1="coupler_end" site2="rocker_end"/>',
        '<connect name="pin" site1="coupler_end" site2="rocker_end"/>\n'
        '    <connect name="pin_b" site1="coupler_end_b" site2="rocker_end_b"/>')
    path = tmp_path / "two.xml"
    path.write_text(two)
    return path


def test_per_equality_refinement_returns_a_loop_that_needs_no_change(tmp_path):
    """The passive copy is held to 1 rad only: its loop can keep the file's own solimp,
    the driven one cannot (the file's solimp gives ~8e-3 rad at RK4 10-20 ms on the
    crank-rocker, eight times the tolerance); the tuned file changes `pin` alone."""
    path = _two_loops(tmp_path)
    m = register(mjcf_mechanism(path, ctrl=CTRL))
    units = {v: m.variable(v).unit for v in m.defaults.compared}
    config = SweepConfig(mechanism=m, params=m.model.presets["file"], params_label="file",
                         models=("mujoco", "mujoco_file", "redundant"), cases=4, duration=0.4,
                         tolerance=parse_tolerance("1e-3,crank_b=1,coupler_b=1,rocker_b=1",
                                                   units)).preflight()
    out = tmp_path / "two.tuned.xml"
    with mujoco_log(tmp_path / "MUJOCO_LOG.TXT"):
        res = tune(config, import_options={"ctrl": CTRL}, loop_tolerance=1e-3, write=out,
                   integrators=("rk4",))
    assert res.chosen is not None and res.revalidation["meets"]
    names = res.equality_names
    kept = {names[j] for j, _, _ in res.chosen.settings.per_equality}
    assert kept == {"pin_b"}
    # Returning the driven loop to the file's solimp was tried and fails.
    tried = [e for e in res.evaluations if e.stage == "per-equality"
             and any(names[j] == "pin" for j, _, _ in e.settings.per_equality)]
    assert tried and not any(e.meets for e in tried)
    model = mujoco.MjModel.from_xml_path(str(out))
    original = mujoco.MjModel.from_xml_path(str(path))
    b, a = model.equality("pin_b").id, model.equality("pin").id
    np.testing.assert_array_equal(model.eq_solimp[b], original.eq_solimp[b])
    assert model.eq_solimp[a][0] == 0.9999
    assert '<connect name="pin_b" site1="coupler_end_b" site2="rocker_end_b"/>' in out.read_text()


_PIN = '<equality>\n    <connect name="pin" site1="coupler_end" site2="rocker_end"/>\n  </equality>'
_LOOPS = ('<mujoco>\n  <!-- the loop, kept apart -->\n  <equality>\n'
          '    <connect name="pin" site1="coupler_end" site2="rocker_end"/>\n'
          '  </equality>\n</mujoco>\n')


def _elements(text):
    return list(ET.fromstring(re.sub(r"<!--.*?-->", "", text, flags=re.S)).iter())


def _changed_attributes(before, after):
    """(tag, attribute) pairs whose values differ, element by element (same structure)."""
    ea, eb = _elements(before), _elements(after)
    assert [e.tag for e in ea] == [e.tag for e in eb]
    return {(x.tag, k) for x, y in zip(ea, eb) for k in set(x.attrib) | set(y.attrib)
            if x.attrib.get(k) != y.attrib.get(k)}


def test_an_equality_in_an_included_file_is_tuned_in_a_copy(tmp_path):
    """The crank-rocker with its equality in an <include>d file (in a subdirectory, the
    tuned file written to another directory): the included file is written as
    ``loops.tuned.xml`` beside the tuned main file with only the connect's solref/solimp
    changed, the main file changes only its <option> and the <include>'s file attribute,
    the originals are untouched and MuJoCo compiles the chosen settings from the tuned
    pair. The re-validation reads the figure of the same model written as one file and
    tuned alike (measured 3.5652e-4 rad on both, RK4 at 20 ms, solref 0.04): a figure of
    the chosen solref/solimp, which the included original does not hold, so it loaded the
    tuned copy."""
    (tmp_path / "parts").mkdir()
    main_text = CRANK.read_text().replace(_PIN, '<include file="parts/loops.xml"/>')
    assert main_text != CRANK.read_text()
    main, loops = tmp_path / "main.xml", tmp_path / "parts" / "loops.xml"
    main.write_text(main_text)
    loops.write_text(_LOOPS)
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "main.tuned.xml"
    config = _config(main, cases=4)
    with mujoco_log(tmp_path / "MUJOCO_LOG.TXT"):
        res = tune(config, import_options={"ctrl": CTRL}, write=out, integrators=("rk4",))
    assert res.chosen is not None
    copy = tmp_path / "out" / "loops.tuned.xml"
    assert res.tuned_files == [str(out), str(copy)]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "loops.tuned.xml", "main.tuned.xml"]
    # The originals are untouched.
    assert main.read_text() == main_text and loops.read_text() == _LOOPS
    # Only the intended attributes changed, file by file.
    main_changed = _changed_attributes(main_text, out.read_text())
    assert ("include", "file") in main_changed
    assert main_changed - {("include", "file")} <= {
        ("option", a) for a in ("timestep", "integrator", "tolerance", "iterations")}
    assert 'include file="loops.tuned.xml"' in out.read_text()   # relative to out/
    loops_changed = _changed_attributes(_LOOPS, copy.read_text())
    assert loops_changed and loops_changed <= {("connect", "solref"), ("connect", "solimp")}
    assert "<!-- the loop, kept apart -->" in copy.read_text()
    # MuJoCo compiles the chosen settings from the tuned pair; the original keeps its own.
    s = res.chosen.settings
    model = mujoco.MjModel.from_xml_path(str(out))
    original = mujoco.MjModel.from_xml_path(str(main))
    assert model.opt.timestep == s.timestep
    assert mujoco.mjtIntegrator(model.opt.integrator).name == f"mjINT_{s.integrator.upper()}"
    np.testing.assert_array_equal(model.eq_solref[0], s.equality(0)[0])
    np.testing.assert_array_equal(model.eq_solimp[0], s.equality(0)[1])
    assert not (np.array_equal(original.eq_solref[0], model.eq_solref[0])
                and np.array_equal(original.eq_solimp[0], model.eq_solimp[0]))
    # The printed diff shows both files.
    assert f"+++ {out}" in res.diff and f"+++ {copy}" in res.diff
    assert f"--- {main}" in res.diff and f"--- {loops}" in res.diff
    # The re-validation loaded the tuned copy: the same model written as one file, tuned
    # on the same region, chooses the same settings and re-validates to the same figure
    # (the compiled models are identical, so to rounding: 1e-12 rad), a figure the file's
    # own solref/solimp in the original loops.xml would not give.
    one = tmp_path / "one.xml"
    one.write_text(CRANK.read_text())
    with mujoco_log(tmp_path / "MUJOCO_LOG.TXT"):
        single = tune(_config(one, cases=4), import_options={"ctrl": CTRL},
                      write=tmp_path / "one.tuned.xml", integrators=("rk4",))
    assert single.chosen.settings == s
    r, r1 = res.revalidation, single.revalidation
    assert r["meets"] and r["within_tolerance"] == r["cases"] == 4
    assert r["discrepancy"]["rad"]["max"] == pytest.approx(r1["discrepancy"]["rad"]["max"],
                                                           abs=1e-12)
    assert r["discrepancy"]["rad"]["max"] < TOL


def test_nested_includes_are_copied_along_their_chain(tmp_path):
    """An equality two includes deep (main -> mid -> loops): both included files are
    copied, each <include> pointed at the next copy, paths relative to the main file's
    directory as MuJoCo resolves nested includes too; MuJoCo compiles the edited value."""
    from harness.studies.tune_edit import edit_mjcf_files
    (tmp_path / "sub").mkdir()
    main_text = CRANK.read_text().replace(_PIN, '<include file="sub/mid.xml"/>')
    (tmp_path / "main.xml").write_text(main_text)
    (tmp_path / "sub" / "mid.xml").write_text('<mujoco><include file="sub/loops.xml"/></mujoco>')
    (tmp_path / "sub" / "loops.xml").write_text(_LOOPS)
    edited = edit_mjcf_files(tmp_path / "main.xml", tmp_path / "main.tuned.xml", {},
                             {0: {"solref": "0.013 1"}}, ["pin"])
    assert [e.target.name for e in edited] == ["main.tuned.xml", "mid.tuned.xml",
                                               "loops.tuned.xml"]
    for e in edited:
        e.target.write_text(e.after)
    assert _changed_attributes(main_text, edited[0].after) == {("include", "file")}
    assert 'file="loops.tuned.xml"' in edited[1].after
    assert _changed_attributes(_LOOPS, edited[2].after) == {("connect", "solref")}
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "main.tuned.xml"))
    np.testing.assert_array_equal(model.eq_solref[0], [0.013, 1.0])
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "main.xml")).eq_solref[0][0] != 0.013


def test_the_cost_cache_key_covers_included_files(tmp_path):
    """The measured per-step costs are cached by the model's text: an edit to an included
    file alone (a second equality) must give another key, the same files the same key."""
    from types import SimpleNamespace

    from harness.studies.tune import _cost_key
    main = tmp_path / "main.xml"
    main.write_text(CRANK.read_text().replace(_PIN, '<include file="loops.xml"/>'))
    mech = SimpleNamespace(hints=SimpleNamespace(source=str(main)))
    (tmp_path / "loops.xml").write_text(_LOOPS)
    first = _cost_key(mech)
    assert _cost_key(mech) == first
    (tmp_path / "loops.xml").write_text(_LOOPS.replace(
        "  </equality>", '    <connect site1="coupler_end" site2="rocker_end"/>\n  </equality>'))
    assert _cost_key(mech) != first


def test_a_tuned_copy_that_would_overwrite_a_model_file_is_refused_in_one_line(tmp_path):
    """What is still refused: the included file's copy, ``loops.tuned.xml``, would
    overwrite another file of the model. Refused before the search, exit 2, one line
    naming the file, nothing written (not even the report directory)."""
    text = CRANK.read_text().replace(
        _PIN, '<include file="loops.xml"/>\n  <include file="loops.tuned.xml"/>')
    (tmp_path / "input_main.xml").write_text(text)
    (tmp_path / "loops.xml").write_text(_LOOPS)
    (tmp_path / "loops.tuned.xml").write_text(
        '<mujoco><sensor><jointpos joint="crank"/></sensor></mujoco>')
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "input_main.xml")).neq == 1
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    res = run_cli("tune", "--mjcf", tmp_path / "input_main.xml", "--ctrl", "drive=0.05",
                  "--cases", "2", "--duration", "0.2", cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith(
        ("harness tune: warning", "reduced_model: deriving"))]
    assert len(lines) == 1 and "loops.tuned.xml" in lines[0] and "--mjcf" in lines[0], \
        res.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# ----------------------------------------------------------------------------- discrete
def _crank_model(integrator, timestep, solref0, refsafe=True):
    spec = mujoco.MjSpec.from_file(str(CRANK))
    spec.option.timestep = timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    if not refsafe:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE
    for eq in spec.equalities:
        eq.solref = [solref0, 1.0]
    return spec.compile()


def _crank_motion(model, steps=200):
    data = mujoco.MjData(model)
    data.qvel[:] = 1.0
    for _ in range(steps):
        mujoco.mj_step(model, data)
    assert not any(w.number for w in data.warning)      # a stable run, not a reset
    return np.array(data.qpos)


def test_refsafe_under_discrete_leaves_the_equality_as_authored():
    """MuJoCo's docs (computation/index.rst, "Discrete-time"): under ``discrete`` refsafe
    replaces only contact and limit rows; equality rows run as authored. Checked against
    MuJoCo itself (0.4 s from qvel 1 at h = 2 ms): under discrete a solref of 0.2 h runs
    bit-identically with refsafe on and off, and not as 2 h would (measured 2.7e-4 rad
    apart); under implicitfast a solref of 1.5 h (stable with the flag off, no warning)
    runs with refsafe on bit-identically to authoring 2 h, and differs from the flag off
    (measured 8.2e-5 rad). refsafe_raises reports exactly that. The thresholds (1e-5 rad)
    are well below the measured differences and far above rounding (the equal runs are
    bit-identical)."""
    from harness.plant import refsafe_raises
    h = 0.002
    on = _crank_model("discrete", h, 0.2 * h)
    off = _crank_model("discrete", h, 0.2 * h, refsafe=False)
    np.testing.assert_array_equal(_crank_motion(on), _crank_motion(off))
    raised = _crank_model("discrete", h, 2 * h)
    assert np.max(np.abs(_crank_motion(on) - _crank_motion(raised))) > 1e-5
    assert refsafe_raises(on) == []
    fast_on = _crank_model("implicitfast", h, 1.5 * h)
    fast_2h = _crank_model("implicitfast", h, 2 * h)
    fast_off = _crank_model("implicitfast", h, 1.5 * h, refsafe=False)
    np.testing.assert_array_equal(_crank_motion(fast_on), _crank_motion(fast_2h))
    assert np.max(np.abs(_crank_motion(fast_on) - _crank_motion(fast_off))) > 1e-5
    assert [(n, u) for n, _, u in refsafe_raises(fast_on)] == [("pin", 2 * h)]


def test_discrete_is_searched_on_the_front_below_two_steps(tuned, independent_reference):
    """discrete has its own line on the front; its solref ladder is not floored at 2 dt
    (refsafe leaves equalities as authored); a discrete front point's figure is the one a
    plain mj_step loop of the settings set by hand gives, against the multipliers form."""
    config, res, _ = tuned
    line = res.front["discrete"]
    assert line
    disc = [e for e in res.evaluations if e.settings.integrator == "discrete"]
    assert any(e.settings.solref[0] < 2 * e.settings.timestep for e in disc)
    e = min(line, key=lambda e: e.ratio)
    model = _crank_model("discrete", e.settings.timestep, e.settings.solref[0])
    model.eq_solimp[:] = e.settings.solimp
    worst = _independent_worst(config, model, independent_reference, np.arange(config.cases))
    # Measured difference of the two forms' figures here: 1.9e-14 rad (bound 1e-9).
    assert abs(worst - e.worst_value) <= 1e-9, (worst, e.worst_value)


# ----------------------------------------------------------------------------- solver
def test_a_looser_solver_is_chosen_where_it_is_cheaper(tmp_path):
    """On the crank-rocker with the PGS solver, whose iterations per step fall as its
    tolerance loosens (measured: 5.4 at 1e-8, 3.0 at 1e-2 at 1 ms), tune picks a looser
    solver than the file's: the cost model charges each candidate its own iterations, and
    the same settings at the file's solver (evaluated in the grid) cost more. Checked
    independently: the written file, run as a plain mj_step loop, meets TOL with the
    reported figure (1e-9, as above) and takes the reported mean iterations per step."""
    text = CRANK.read_text().replace('integrator="implicitfast"',
                                     'integrator="implicitfast" solver="PGS"')
    src = tmp_path / "pgs.xml"
    src.write_text(text)
    out = tmp_path / "pgs.tuned.xml"
    config = _config(src)
    with mujoco_log(tmp_path / "MUJOCO_LOG.TXT"):
        res = tune(config, import_options={"ctrl": CTRL}, write=out, integrators=("rk4",),
                   revalidate=False)
    c = res.chosen
    assert c is not None and c.meets
    s = c.settings
    assert (s.solver_tolerance, s.iterations) != (1e-8, 100), s
    assert s.solver_tolerance >= 1e-8 and s.iterations <= 100
    same_at_file = [e for e in res.evaluations if e.settings == replace(
        s, solver_tolerance=1e-8, iterations=100)]
    assert same_at_file and same_at_file[0].cost > c.cost
    assert same_at_file[0].solver_iterations > c.solver_iterations
    # The chosen solver is reported in the front's table and the JSON.
    doc = res.as_dict()
    assert doc["settings"]["solver_tolerance"] == s.solver_tolerance
    assert doc["settings"]["iterations"] == s.iterations
    assert doc["solver_iterations_per_step"] == c.solver_iterations
    assert doc["per_iteration_cost_s"] > 0
    assert any(r["solver_tolerance"] == s.solver_tolerance and r["iterations"] == s.iterations
               for r in doc["front"]["rk4"])
    # Independently: the written file, a plain loop.
    model = mujoco.MjModel.from_xml_path(str(out))
    assert (model.opt.tolerance, model.opt.iterations) == (s.solver_tolerance, s.iterations)
    _, _, x = prepare(config)
    ref = reduced_levels(config, "multipliers", config.reduced_params, x, config.law)[-1]
    start = mujoco_start(config, x)
    worst = _independent_worst(config, model, (start, ref), np.arange(config.cases))
    # Measured difference of the two forms' figures here: 8.3e-14 rad (bound 1e-9).
    assert worst <= TOL and abs(worst - c.worst_value) <= 1e-9, (worst, c.worst_value)
    data = mujoco.MjData(model)
    qpos, qvel, _ = config.mechanism.plant.mujoco_state(config.params, model, start[:1])
    data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
    data.ctrl[model.actuator("drive").id] = CTRL["drive"]
    counts = []
    for _ in range(int(round(config.duration / model.opt.timestep))):
        mujoco.mj_step(model, data)
        counts.append(int(data.solver_niter[:max(1, data.nisland)].sum()))
    assert np.mean(counts) == c.solver_iterations


def test_the_solver_grid_is_run_on_the_chosen_setting(tuned):
    """The solver search ran: some (integrator, step, solref, solimp) was evaluated at more
    than one solver setting. (The cost's monotonicity in iterations is not asserted: the
    cost is computed by a formula monotone in them, so such a check could not fail; the
    per-iteration cost is checked against an independent timing in the slow tier.)"""
    _, res, _ = tuned
    groups: dict = {}
    for e in res.evaluations:
        k = (e.settings.integrator, e.settings.timestep, e.settings.solref, e.settings.solimp,
             e.settings.per_equality)
        groups.setdefault(k, []).append(e)
    assert any(len(rows) > 1 for rows in groups.values())


@pytest.mark.slow
def test_the_per_iteration_cost_predicts_an_independent_timing(tuned):
    """Slow tier: a wall-clock check, flaky on a shared 2-core CI machine, where another
    job can stretch one timing and not the other. The per-iteration cost is checked
    against an independent timing: the chosen file with its solver forced to iterate
    (tolerance 0, 20 iterations) against the file as written, each the fastest of five
    plain mj_step loops; the model's predicted cost ratio must be within a factor 2 of the
    measured one (measured on this machine: model and timing agree to about 30 %; a
    per-iteration cost of zero would predict 1, an order of magnitude off)."""
    import time
    _, res, out = tuned
    c = res.chosen
    solves = 4 if c.settings.integrator == "rk4" else 1

    def timed(model):
        best, counts = np.inf, []
        for _ in range(5):
            data = mujoco.MjData(model)
            data.qvel[:] = 1.0
            t0 = time.perf_counter()
            for _ in range(300):
                mujoco.mj_step(model, data)
            best = min(best, time.perf_counter() - t0)
        data = mujoco.MjData(model)
        data.qvel[:] = 1.0
        for _ in range(300):
            mujoco.mj_step(model, data)
            counts.append(int(data.solver_niter[:max(1, data.nisland)].sum()))
        return best, float(np.mean(counts))

    written = mujoco.MjModel.from_xml_path(str(out))
    forced = mujoco.MjModel.from_xml_path(str(out))
    forced.opt.tolerance, forced.opt.iterations = 0.0, 20
    t_w, n_w = timed(written)
    t_f, n_f = timed(forced)
    assert n_f > 5 * n_w                        # the forced solver really iterates more
    base = res.base_cost[c.settings.integrator]
    predicted = ((base + res.per_iteration_cost * n_f * solves)
                 / (base + res.per_iteration_cost * n_w * solves))
    assert 0.5 < predicted / (t_f / t_w) < 2.0, (predicted, t_f / t_w)


@pytest.mark.slow
def test_five_bar_default_region_takes_a_looser_solver(tmp_path):
    """The issue's five-bar leg on its default region (32 cases x 1 s, TOL 1e-3 rad):
    measured, discrete at 5 ms with the solver's tolerance loosened from 1e-8 to 1e-2
    (0.655 mean Newton iterations a step instead of 1) is the cheapest meeting setting, 8 %
    cheaper than the same with the file's solver. Checked independently: the written file,
    as a plain mj_step loop, meets TOL against the multipliers form with the reported
    figure (1e-9, as above), and the same settings at the file's solver cost more."""
    path = ROOT / "mjcf" / "examples" / "five_bar_leg.xml"
    m = register(mjcf_mechanism(path))
    units = {v: m.variable(v).unit for v in m.defaults.compared}
    config = SweepConfig(mechanism=m, params=m.model.presets["file"], params_label="file",
                         models=("mujoco", "mujoco_file", "redundant"),
                         tolerance=parse_tolerance("1e-3", units)).preflight()
    out = tmp_path / "leg.tuned.xml"
    with mujoco_log(tmp_path / "MUJOCO_LOG.TXT"):
        res = tune(config, write=out, revalidate=False)
    c = res.chosen
    assert c is not None and c.settings.solver_tolerance > 1e-8, c and c.settings
    at_file = [e for e in res.evaluations if e.settings == replace(
        c.settings, solver_tolerance=1e-8, iterations=100)]
    assert at_file and at_file[0].cost > c.cost
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.opt.tolerance == c.settings.solver_tolerance
    _, _, x = prepare(config)
    ref = reduced_levels(config, "multipliers", config.reduced_params, x, config.law)[-1]
    worst = _independent_worst(config, model, (mujoco_start(config, x), ref),
                               np.arange(config.cases), ctrl={})
    assert worst <= TOL and abs(worst - c.worst_value) <= 1e-9, (worst, c.worst_value)


# ----------------------------------------------------------------------------- review fixes
def test_a_case_the_exact_model_fails_alone_is_a_failure_not_a_meet(tuned):
    """The chosen settings meet on the real cases; with the exact model's case 0 marked as
    failing at a limit half-way (MuJoCo's run unchanged: it does not fail), the same
    settings fail, as validate's pair (failed_side 'b', rejected by passes()) does. The
    old search compared the case up to the failure and called it met."""
    from harness.studies.tune import _Search
    config, res, _ = tuned

    class Flat:             # the cost is not what this test checks
        def cost(self, integ, dt, niter):
            return 1.0

    search = _Search(config, res.tolerance, res.loop_tolerance, Flat(), None)
    assert search.evaluate(res.chosen.settings).meets
    ref = search.reference
    failure = np.array(ref.failure, dtype=object)
    failed_at = np.array(ref.failed_at, dtype=float)
    failure[0], failed_at[0] = "limit: rocker", config.duration / 2
    search.reference = replace(ref, failure=failure, failed_at=failed_at)
    search.ref_running = search.ref_running & (ref.t[None, :] < np.where(
        np.isnan(failed_at), np.inf, failed_at)[:, None])
    search.done.clear()
    e = search.evaluate(res.chosen.settings)
    assert not e.meets and e.status.startswith("fails: the exact model's limit: rocker"), e.status
    assert e.worst_case == 0 and e.ratio == np.inf


def test_revalidation_meets_agrees_with_validates_exit_code(tuned, monkeypatch):
    """The tuned file's re-validation with one case marked as failing on one side alone
    (the exact model's, within the tolerance otherwise: the real run's numbers): validate's
    exit code is 1, and so the re-validation must not say it meets. The old count used
    within_tolerance only and said 'meets'."""
    import harness.studies.validate as validate
    from harness.comparison import pair_key
    from harness.pipeline import verdicts
    from harness.studies.tune import revalidate_file
    config, res, out = tuned
    real = validate.run_validation
    seen = {}

    def marked(cfg):
        result = real(cfg)
        key = pair_key(verdicts.FILE_MODEL, "redundant")
        result.pairs[key].failed_side[result.finished[0]] = "b"
        seen["code"] = verdicts.exit_code(result.pairs, result.finished, [key], cfg.tolerance)
        return result

    monkeypatch.setattr(validate, "run_validation", marked)
    r = revalidate_file(config, out, {"ctrl": CTRL}, res.tolerance, res.loop_tolerance)
    assert seen["code"] == 1
    assert not r["meets"] and r["passing"] == r["cases"] - 1 == config.cases - 1


def test_the_per_equality_refinement_refuses_a_dearer_trial():
    """A trial that meets but costs more than the current choice is not kept (the old
    refinement kept any meeting trial, whatever it cost); one that meets at equal cost is
    (the file's own: the smaller edit). Synthetic evaluations: the rule, not the physics."""
    from harness.studies.tune import Evaluation, Settings, _FileSettings, _refine_per_equality
    imp_file, imp_tight = (0.9, 0.95, 0.001, 0.5, 2.0), (0.9999, 0.9999, 0.001, 0.5, 2.0)
    file = _FileSettings(0.002, "rk4", np.array([[0.02, 1.0], [0.02, 1.0]]),
                         np.array([imp_file, imp_file]), 1e-8, 100, True, ["a", "b"])
    chosen = Evaluation(Settings("rk4", 0.005, (0.02, 1.0), imp_tight, 1e-8, 100), 1.0, {},
                        0.0, "meets", 0.4, "crank", 0)

    class Search:
        def __init__(self, cost_of):
            self.cost_of = cost_of

        def evaluate(self, s, stage="grid"):
            k = s.per_equality[-1][0] if s.per_equality else None
            return Evaluation(s, self.cost_of[k], {}, 0.0, "meets", 0.6, "crank", 0,
                              stage=stage)

    dearer = _refine_per_equality(Search({0: 1.5, 1: 1.2}), chosen, file)
    assert dearer is chosen
    equal = _refine_per_equality(Search({0: 1.0, 1: 2.0}), chosen, file)
    assert [j for j, _, _ in equal.settings.per_equality] == [0] and equal.cost == 1.0


def test_near_equal_costs_are_ties_broken_by_integrator_order_then_margin():
    """Costs within COST_TIE (2 %) of the cheapest are ties: euler at 1.0 beats
    implicitfast at 0.99 (the fixed order), implicitfast at 0.97 wins outright, and within
    one integrator the larger margin wins a tie. Synthetic cost table."""
    from harness.studies.tune import COST_TIE, Evaluation, Settings, _FileSettings, choose
    assert COST_TIE == 0.02
    imp = (0.9, 0.95, 0.001, 0.5, 2.0)
    file = _FileSettings(0.002, "euler", np.array([[0.02, 1.0]]), np.array([imp]), 1e-8,
                         100, True, ["pin"])

    def ev(integ, cost, ratio, dt=0.002):
        return Evaluation(Settings(integ, dt, (0.02, 1.0), imp, 1e-8, 100), cost, {}, 0.0,
                          "meets", ratio, "crank", 0)

    e, fast = ev("euler", 1.0, 0.5), ev("implicitfast", 0.99, 0.5)
    assert choose([fast, e], file) is e
    cheaper = ev("implicitfast", 0.97, 0.5)
    assert choose([cheaper, e], file) is cheaper
    a, b = ev("euler", 1.0, 0.6), ev("euler", 1.01, 0.3, dt=0.001)
    assert choose([a, b], file) is b
    assert choose([], file) is None


def test_the_reported_front_is_pareto_in_what_is_plotted(tuned):
    """No point of an integrator's plotted front is dominated by another in (cost, the
    plotted value): tune.png plots the ratio the front is built on."""
    from harness.outputs.tune_files import front_points
    _, res, _ = tuned
    pts = front_points(res)
    assert pts and all(pts.values())
    for integ, line in pts.items():
        for c1, y1 in line:
            for c2, y2 in line:
                assert not (c2 <= c1 and y2 <= y1 and (c2 < c1 or y2 < y1)), (integ, line)


def test_the_report_says_no_neighbour_and_that_discrete_goes_below_the_floor(tuned):
    from harness.outputs.tune_files import tune_text
    _, res, _ = tuned
    text = tune_text(replace(res, neighbour=None, neighbours=[]))
    assert "no neighbour on the grid" in text and "every neighbour" not in text
    assert res.refsafe_on and "except under discrete" in tune_text(res)


def test_a_tolerance_on_no_compared_variable_is_refused_in_one_line(tmp_path):
    from harness.studies.tune import TuneError
    m = register(mjcf_mechanism(CRANK, ctrl=CTRL))
    config = SweepConfig(mechanism=m, params=m.model.presets["file"], params_label="file",
                         models=("mujoco", "mujoco_file", "redundant"),
                         tolerance={"nosuch": 1e-3}, cases=2, duration=0.2).preflight()
    with pytest.raises(TuneError) as err:
        tune(config, write=tmp_path / "x.xml", revalidate=False)
    assert err.value.argument == "tolerance" and "\n" not in str(err.value)
    assert not list(tmp_path.iterdir())


def test_a_crlf_file_keeps_every_byte_but_the_edits(tmp_path):
    """A CRLF copy of the crank-rocker, edited (option and equality) and written: the
    output is CRLF throughout, and equal byte for byte to the LF file's edit with its line
    ends made CRLF (the LF edit changes only the intended attributes: the test above)."""
    from harness.studies.tune import _write_all
    from harness.studies.tune_edit import edit_mjcf_files
    lf = CRANK.read_bytes()
    assert b"\r\n" not in lf
    src = tmp_path / "crlf.xml"
    src.write_bytes(lf.replace(b"\n", b"\r\n"))
    option, eqs = {"timestep": "0.005", "integrator": "RK4"}, {0: {"solref": "0.01 1"}}
    edited = edit_mjcf_files(src, tmp_path / "crlf.tuned.xml", option, eqs, ["pin"])
    _write_all(edited)
    out = (tmp_path / "crlf.tuned.xml").read_bytes()
    expect = edit_mjcf(CRANK.read_text(encoding="utf-8"), option, eqs, ["pin"])
    assert out == expect.encode("utf-8").replace(b"\n", b"\r\n")
    assert out.count(b"\r\n") == out.count(b"\n") == lf.count(b"\n")


def test_an_entity_in_an_equality_name_is_decoded():
    """`name="p&gt;q"` is the compiled equality `p>q` (MuJoCo's XML parser decodes it);
    the edit finds it by that name (the old edit compared the raw text and refused)."""
    text = CRANK.read_text(encoding="utf-8").replace('name="pin"', 'name="p&gt;q&quot;"')
    model = mujoco.MjModel.from_xml_string(text)
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, 0)
    assert name == 'p>q"'
    out = edit_mjcf(text, {}, {0: {"solref": "0.01 1"}}, [name])
    assert 'name="p&gt;q&quot;"' in out
    assert mujoco.MjModel.from_xml_string(out).eq_solref[0][0] == 0.01


@pytest.mark.parametrize("fail_on", ["main", "copy"])
def test_a_failed_rename_leaves_no_temporary_and_no_half_set(tmp_path, monkeypatch, fail_on):
    """Two files to write (an included copy and the main file): a rename that raises (not
    an OSError) leaves no .tmp and neither tuned file; the main file is renamed last. The
    old writer renamed the main first (a copy's failure left a main naming a missing copy)
    and caught OSError only (a RuntimeError left the temporaries)."""
    import os

    from harness.studies import tune as tune_mod
    from harness.studies.tune import TuneError
    from harness.studies.tune_edit import EditedFile
    main, copy = tmp_path / "m.tuned.xml", tmp_path / "inc.tuned.xml"
    edited = [EditedFile(tmp_path / "m.xml", main, "<mujoco/>", '<mujoco><include file="inc.tuned.xml"/></mujoco>'),
              EditedFile(tmp_path / "inc.xml", copy, "<mujoco/>", "<mujoco><option/></mujoco>")]
    real = os.replace
    target = main if fail_on == "main" else copy

    def replace_(a, b):
        if Path(b) == target:
            raise RuntimeError("rename refused")
        return real(a, b)

    monkeypatch.setattr(tune_mod.os, "replace", replace_)
    with pytest.raises(TuneError):
        tune_mod._write_all(edited)
    assert sorted(p.name for p in tmp_path.iterdir()) == []
