"""The Python API (`import harness`) and `harness.testing`, checked against the command
line's own files and outputs for the same options (the CLI is the independent reference
here: its files are what the published tests pin), on short stand runs whose verdicts are
known physics (tests/test_junit_compare.py: a 1 % Ra error makes every case differ)."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.cli import run_cli

import harness
import harness.testing as ht

ROOT = Path(__file__).resolve().parent.parent
CRANK = ROOT / "mjcf" / "examples" / "crank_rocker.xml"

#: Three short cases on MuJoCo and the redundant model, as test_junit_compare's QUICK.
QUICK = dict(cases=3, duration=0.2, models=("mujoco", "redundant"), no_logs=True, workers=1,
             seed=5)
QUICK_ARGV = ("--cases", "3", "--duration", "0.2", "--models", "mujoco,redundant",
              "--no-logs", "--workers", "1", "--seed", "5")
#: summary.json's keys that hold wall times.
TIMING = ("timing", "timings_s")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same sweep through the CLI and through the API (both with their files), and the
    perturbed sweep through the API keeping no files, and through the CLI; with the
    signal handlers and MuJoCo's act_dyn callback seen before and after the API calls."""
    import mujoco
    root = tmp_path_factory.mktemp("api")
    cli = run_cli("validate", *QUICK_ARGV, "--out", root / "cli")
    assert cli.returncode == 0, cli.stderr
    cli_bad = run_cli("validate", *QUICK_ARGV, "--perturb", "Ra*1.01", "--out", root / "cli_bad")
    assert cli_bad.returncode == 1, cli_bad.stderr
    mujoco.set_mjcb_act_dyn(None)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    installed, original = [], signal.signal

    def recording(sig, handler):            # any handler set during the calls, even if reset
        installed.append(sig)
        return original(sig, handler)
    signal.signal = recording
    try:
        api = harness.validate(**QUICK, out=root / "api")
        bad = harness.validate(**QUICK, perturb="Ra*1.01")
    finally:
        signal.signal = original
    after = {s: signal.getsignal(s) for s in handlers}
    return dict(root=root, cli=root / "cli", cli_bad=root / "cli_bad", api=api, bad=bad,
                handlers=(handlers, after), installed=installed,
                callback=mujoco.get_mjcb_act_dyn())


def _summary(path: Path) -> dict:
    doc = json.loads((path / "summary.json").read_text())
    return {k: v for k, v in doc.items() if k not in TIMING}


def test_import_harness_builds_and_compiles_nothing():
    code = ("import sys, harness; heavy = [m for m in ('mujoco', 'numba', 'sympy', 'numpy', "
            "'harness.api', 'harness.mechanisms') if m in sys.modules]; "
            "f = harness.validate; heavy2 = [m for m in ('mujoco', 'numba', 'sympy') "
            "if m in sys.modules]; print(heavy, heavy2, callable(f))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split("\n")[0]
    # Nothing at `import harness`; the API's names resolve without MuJoCo, numba or sympy.
    assert out == "[] [] True", out


@pytest.mark.slow
def test_validate_gives_the_clis_files_and_a_run(runs):
    run = runs["api"]
    assert isinstance(run, harness.Run) and run.run_dir == runs["root"] / "api"
    # Byte-identical files for the same seed, timings aside.
    assert (run.run_dir / "cases.csv").read_bytes() == (runs["cli"] / "cases.csv").read_bytes()
    assert _summary(run.run_dir) == _summary(runs["cli"])
    assert run.summary == json.loads((run.run_dir / "summary.json").read_text())
    assert run.exit_code == 0 and run.consistent is True
    # One row per case and pair, numbers as floats, matching cases.csv's text exactly.
    rows = (runs["cli"] / "cases.csv").read_text().splitlines()
    head = rows[0].split(",")
    assert len(run.cases) == 3 == len(rows) - 1
    for row, line in zip(run.cases, rows[1:]):
        cells = dict(zip(head, line.split(",")))
        assert row["case"] == int(cells["case"]) and row["pair"] == "mujoco~redundant"
        assert row["max_theta"] == float(cells["max_theta"])
        assert isinstance(row["allowance_theta"], float) and row["passes"] is True
    assert repr(run).startswith("<Run ballbeam: 3 cases, consistent (exit 0)")
    assert "mujoco~redundant" in run._repr_html_()


@pytest.mark.slow
def test_a_failing_run_is_returned_not_raised(runs):
    bad = runs["bad"]
    assert bad.exit_code == 1 and bad.consistent is False and bad.run_dir is None
    assert [r["verdict"] for r in bad.cases] == ["differs"] * 3
    # The same rows as the CLI's run of the same perturbed sweep wrote.
    cli = harness.read_run(runs["cli_bad"])
    assert bad.cases == cli.cases and bad.exit_code == cli.exit_code == 1
    worst = bad.worst(1, variable="theta")[0]
    assert worst["max_theta"] == max(r["max_theta"] for r in cli.cases)


@pytest.mark.slow
def test_a_call_leaves_no_signal_handler_nor_mujoco_callback(runs):
    before, after = runs["handlers"]
    assert before == after and runs["installed"] == []
    assert runs["callback"] is None


def test_bad_arguments_raise_value_errors_with_the_clis_message():
    cli = run_cli("validate", "--cases", "0", "--duration", "0.2")
    assert cli.returncode == 2
    with pytest.raises(ValueError) as exc:
        harness.validate(cases=0, duration=0.2)
    assert exc.value.argument == "cases" and exc.value.flag == "--cases"
    assert cli.stderr.strip() == f"harness validate: error: {exc.value}"
    cli = run_cli("validate", "--tolerance", "furlong=3")
    with pytest.raises(harness.HarnessArgumentError) as exc:
        harness.validate(tolerance="furlong=3")
    assert exc.value.argument == "tolerance"
    assert cli.stderr.strip() == f"harness validate: error: {exc.value}"
    with pytest.raises(ValueError) as exc:
        harness.validate(mechanism="ballbeam", mjcf=CRANK)
    assert exc.value.argument == "mjcf" and "give either --mjcf or --mechanism" in str(exc.value)
    # The import's own options, given as mappings: the CLI's message for the same values.
    for keyword, value, flag, text in (("ctrl", {"nosuch": 1.0}, "--ctrl", "nosuch=1.0"),
                                       ("region", {"crank": "abc"}, "--region", "crank=abc")):
        cli = run_cli("validate", "--mjcf", CRANK, flag, text)
        with pytest.raises(ValueError) as exc:
            harness.validate(mjcf=CRANK, **{keyword: value})
        assert exc.value.argument == keyword
        assert cli.stderr.strip() == f"harness validate: error: {exc.value}"
    with pytest.raises(ValueError) as exc:
        harness.power(cases=3, mjcf=CRANK)
    assert exc.value.argument == "mjcf"
    with pytest.raises(ValueError) as exc:
        harness.validate(casez=3)
    assert exc.value.argument == "casez" and "no option 'casez'" in str(exc.value)
    with pytest.raises(ValueError) as exc:
        harness.roa(tolerance="coarse")
    assert exc.value.argument == "tolerance"
    with pytest.raises(ValueError) as exc:
        harness.compare("/nonexistent/a", "/nonexistent/b")
    assert exc.value.argument == "run_a"


def test_the_keywords_are_the_parsers_options_with_its_defaults():
    """The API's table of options against every subcommand's parser, for each built-in
    mechanism: the same attributes, the same defaults."""
    from harness.api.options import COMMON, defaults_for
    from harness.cli import build_parser
    from harness.mechanisms import get_mechanism
    from harness.cli import mechanism_of_file
    mechanisms = [get_mechanism(n) for n in ("ballbeam", "andrews", "fivebar")]
    mechanisms.append(mechanism_of_file({"mjcf": str(CRANK)}))
    for mech in mechanisms:
        name = mech.name
        parser = build_parser(mech)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for command in ("validate", "simulate", "params", "power", "roa", "sensors",
                        "design", "fit", "compare") + (("tune",) if mech.hints.source else ()):
            p = sub.choices[command]
            want = {a.dest: a.default for a in p._actions if a.dest != "help"}
            # --json says how the CLI prints; a function returns the result instead.
            skip = set(COMMON) | {"json"} | ({"mjcf", "key", "independent", "ctrl", "region"}
                                  if command in ("validate", "simulate", "params", "tune")
                                  else set())
            got = {k: v for k, v in defaults_for(command, mech).items() if k not in skip}
            assert got == {k: v for k, v in want.items() if k not in skip}, (name, command)


@pytest.mark.slow
def test_simulate_design_sensors_params_give_the_clis_json():
    opts = ("--mechanism", "andrews", "--duration", "0.01")
    cli = run_cli("simulate", *opts, "--json")
    assert cli.returncode == 0, cli.stderr
    assert harness.simulate(mechanism="andrews", duration=0.01) == json.loads(cli.stdout)
    cli = run_cli("simulate", "--duration", "0.05", "--inputs", "e=1.5", "--ic",
                  "theta=0.05", "--json")
    got = harness.simulate(duration=0.05, inputs={"e": 1.5}, ic={"theta": 0.05})
    assert got == json.loads(cli.stdout) and got["e"][0] == 1.5
    for command, fn, key in (("design", harness.design, "design"),
                             ("sensors", harness.sensors, "sensors")):
        cli = run_cli(command, "--json")
        assert getattr(fn(), key) == json.loads(cli.stdout), command
    from harness.mechanisms import get_mechanism
    p = harness.params(preset="quanser")
    assert p.toml == run_cli("params", "--preset", "quanser", "--toml").stdout
    quanser = get_mechanism("ballbeam").preset("quanser")
    assert p.label == "quanser" and p.values == {k: getattr(quanser, k) for k in p.values}
    assert p.values and set(p.units) == set(p.values)


@pytest.mark.slow
def test_testing_helpers_pass_and_fail_naming_cases_and_figures(runs):
    good, bad = runs["api"], runs["bad"]
    ht.assert_consistent(good)
    ht.assert_consistent(runs["cli"])              # a directory works as well
    ht.assert_meets(good, 1e-3)
    ht.assert_no_regression(good, runs["cli"], factor=2)
    with pytest.raises(AssertionError) as exc:
        ht.assert_consistent(bad)
    text = str(exc.value)
    assert "3 of 3 cases fail the gate (mujoco~redundant)" in text
    for r in bad.cases:
        assert f"case {r['case']} mujoco~redundant: differs" in text
    for r in bad.cases:              # each row's worst variable, relative to its allowance
        v = max(bad.variables, key=lambda v: r[f"max_{v}"] / r[f"allowance_{v}"])
        unit = bad.summary["tolerance"][v]["unit"]
        assert (f"case {r['case']} mujoco~redundant: differs; max |d{v}| {r[f'max_{v}']:.3g} "
                f"{unit} > allowance {r[f'allowance_{v}']:.3g}") in text
    with pytest.raises(AssertionError) as exc:        # the perturbed run's files, the CLI's
        ht.assert_no_regression(runs["cli_bad"], runs["cli"], factor=2)
    text = str(exc.value)
    assert "regressions from" in text
    for r in bad.cases:
        assert f"case {r['case']} mujoco~redundant: verdict consistent -> differs" in text
    # theta within 1e-3 rad on the exact run; the perturbed one's theta beyond 1e-4 rad on
    # the cases where cases.csv says so, with cases.csv's figure.
    beyond = [r for r in bad.cases if r["max_theta"] > 1e-4]
    assert beyond
    with pytest.raises(AssertionError) as exc:
        ht.assert_meets(bad, "theta=1e-4,r=1,alpha=1,i=1")
    text = str(exc.value)
    assert f"{len(beyond)} discrepancies beyond the tolerance" in text
    for r in beyond:
        assert f"case {r['case']} mujoco~redundant: max |dtheta| {r['max_theta']:.3g} rad" in text
    with pytest.raises(ValueError):
        ht.assert_meets(bad, "furlong=1")
    with pytest.raises(ValueError):
        ht.assert_no_regression(runs["bad"], runs["cli"])    # kept no files


@pytest.mark.slow
def test_compare_gives_the_clis_json(runs):
    cli = run_cli("compare", runs["cli"], runs["cli_bad"], "--json")
    assert cli.returncode == 1
    got = harness.compare(runs["cli"], runs["cli_bad"])
    assert got.comparison == json.loads(cli.stdout) and got.exit_code == 1
    assert {c["case"] for c in got.regressions if c["kind"] == "verdict"} == {0, 1, 2}
    assert got.improvements == []


@pytest.mark.slow
def test_the_example_script_runs(tmp_path):
    pytest.importorskip("matplotlib")
    import mujoco
    import numpy as np
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "validate_mjcf.py"),
                          "--out", str(tmp_path / "run"), "--figure", str(tmp_path / "case.png")],
                         capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "case.png").stat().st_size > 10_000
    assert "worst cases" in out.stdout and (tmp_path / "run" / "summary.json").exists()
    # The tune: the tuned file beside the figure (the repository's example untouched), its
    # settings those tune.json reports and the script prints, compiled by MuJoCo; the
    # re-validation meets 1e-3 rad.
    tuned = tmp_path / "crank_rocker.tuned.xml"
    doc = json.loads((tmp_path / "run" / "tune" / "tune.json").read_text())
    assert doc["tuned_mjcf"] == str(tuned) and doc["revalidation"]["meets"]
    assert not (ROOT / "mjcf" / "examples" / "crank_rocker.tuned.xml").exists()
    s = doc["settings"]
    model = mujoco.MjModel.from_xml_path(str(tuned))
    assert model.opt.timestep == s["timestep"]
    np.testing.assert_array_equal(model.eq_solref[0], s["solref"])
    np.testing.assert_array_equal(model.eq_solimp[0], s["solimp"])
    assert f"tuned settings: {s['integrator']} at dt = {s['timestep']:g} s" in out.stdout
    assert f"tuned file {tuned}; re-validated: meets" in out.stdout
    assert doc["discrepancy"]["rad"]["max"] <= 1e-3


@pytest.mark.slow
def test_studies_give_the_clis_json(tmp_path):
    cli = run_cli("power", "--cases", "4", "--duration", "0.2", "--parameters", "Ra",
                  "--workers", "1", "--json", "--out", tmp_path / "cli_power")
    assert cli.returncode == 0, cli.stderr
    got = harness.power(cases=4, duration=0.2, parameters=["Ra"], workers=1,
                        out=tmp_path / "api_power")
    assert got.power == json.loads(cli.stdout) and got.exit_code == 0
    assert got.document == json.loads((tmp_path / "api_power" / "power.json").read_text())
    cli = run_cli("roa", "--rays", "4", "--json", "--out", tmp_path / "cli_roa")
    assert cli.returncode == 0, cli.stderr
    got = harness.roa(rays=4, out=tmp_path / "api_roa")
    assert got.roa == json.loads(cli.stdout) and got.exit_code == 0


@pytest.mark.slow
def test_the_ci_example_pins_a_users_mjcf_against_a_stored_run(tmp_path):
    """docs/verdict.md's pytest example on the crank-rocker: the stored run made by the
    CLI, the test's run by the API: the same sweep passes every helper (their failures
    are checked on the stand, test_testing_helpers_pass_and_fail_naming_cases_and_figures)."""
    stored = tmp_path / "stored"
    cli = run_cli("validate", "--mjcf", CRANK, "--cases", "8", "--seed", "0", "--no-logs",
                  "--workers", "1", "--out", stored)
    assert cli.returncode == 0, cli.stderr
    run = harness.validate(mjcf=CRANK, cases=8, seed=0, no_logs=True, workers=1,
                           out=tmp_path / "run")
    ht.assert_consistent(run)
    ht.assert_no_regression(run, stored, factor=2)
    ht.assert_meets(run, "rad=1e-3")
    assert run.cases == harness.read_run(stored).cases


@pytest.mark.slow
def test_cases_frame_with_and_without_pandas(runs, monkeypatch):
    run = runs["bad"]
    pandas = pytest.importorskip("pandas")
    frame = run.cases_frame()
    assert isinstance(frame, pandas.DataFrame) and len(frame) == 3
    assert list(frame["max_theta"]) == [r["max_theta"] for r in run.cases]
    monkeypatch.setitem(sys.modules, "pandas", None)     # as if pandas were not installed
    with pytest.raises(ImportError, match="needs pandas"):
        run.cases_frame()


@pytest.mark.slow
def test_fit_gives_the_clis_json_and_warns_as_python_warnings(tmp_path):
    record = tmp_path / "rec.csv"
    sim = harness.simulate(model="mujoco", duration=0.2, csv=record)
    assert record.exists() and sim["model"] == "mujoco"
    cli = run_cli("fit", "--data", record, "--parameters", "Ra", "--out", tmp_path / "cli",
                  "--json")
    assert cli.returncode == 0, cli.stderr
    with pytest.warns(UserWarning, match="harness fit: warning: the record's sample period"):
        got = harness.fit(data=record, parameters=["Ra"], out=tmp_path / "api")
    want = json.loads(cli.stdout)
    assert got.exit_code == 0 and got.converged and got.run_dir == tmp_path / "api"
    drop = ("run_dir", "wall_s")
    assert ({k: v for k, v in got.fit.items() if k not in drop}
            == {k: v for k, v in want.items() if k not in drop})


def test_numpy_values_are_written_as_the_cli_reads_them():
    """numpy scalars and arrays in a call are the numbers they hold, in the CLI's syntax:
    np.float64(0.05) is ``0.05`` (not ``np.float64(0.05)``), np.int64(3) is ``3`` (not
    ``3.0``), an array is a list."""
    np = pytest.importorskip("numpy")
    from harness.api.options import text_of
    assert text_of(np.float64(0.05), "ic") == "0.05" == text_of(0.05, "ic")
    assert text_of(np.float32(0.5), "ic") == "0.5"
    assert text_of(np.int64(3), "cases") == "3" == text_of(3, "cases")
    assert text_of({"theta": np.float64(0.05), "r": np.int32(0)}, "ic") == "theta=0.05,r=0"
    assert text_of(np.array([1.5, 2.0]), "q") == "1.5,2.0" == text_of((1.5, 2.0), "q")
    assert text_of(np.array(0.25), "dt") == "0.25"
    assert text_of(np.array(["mujoco", "redundant"]), "models") == "mujoco,redundant"
    from harness.api.arguments import CLIError
    with pytest.raises(CLIError, match="not a bool"):
        text_of(np.bool_(True), "cases")
    # ctrl and region of an import, validate's tolerance and an int option as numpy values:
    # the same namespace as the Python values give.
    from harness.api.options import namespace
    from harness.api.reading import mechanism_of_file, resolve_mechanism
    mech = mechanism_of_file({"mjcf": str(CRANK)})
    plain = namespace("validate", mech, {"cases": 3, "tolerance": {"crank": 1e-3},
                                         "workers": 1})
    numpy = namespace("validate", mech, {"cases": np.int64(3),
                                         "tolerance": {"crank": np.float64(1e-3)},
                                         "workers": np.array(1)})
    assert vars(plain) == vars(numpy) and numpy.tolerance_spec == "crank=0.001"
    assert numpy.cases == 3 and isinstance(numpy.cases, int)
    region = {"crank": np.float64(0.2), "crank_dot": np.float32(0.5)}
    got = resolve_mechanism("validate", None, {"mjcf": str(CRANK),
                                               "ctrl": text_of({"drive": np.float64(0.0)},
                                                               "ctrl"),
                                               "region": text_of(region, "region")})
    assert [(a.name, a.half_width) for a in got.defaults.region][:1] == [("crank", 0.2)]


@pytest.mark.slow       # the stand's simulate generates its code on an empty cache (~12 s)
def test_numpy_values_in_a_call_run_as_python_values():
    """harness.simulate(ic={"theta": np.float64(0.05)}) runs as with a Python float."""
    np = pytest.importorskip("numpy")
    want = harness.simulate(duration=0.02, ic={"theta": 0.05})
    assert harness.simulate(duration=np.float64(0.02), ic={"theta": np.float64(0.05)}) == want
    assert want["theta"][0] == 0.05


def test_an_import_option_at_fault_is_blamed_by_its_own_keyword():
    """A bad ctrl, region, key or independent is reported against that keyword (and its
    flag), with the CLI's message for the same value, not against --mjcf."""
    for keyword, value, text in (("ctrl", {"motor": "fast"}, "motor=fast"),
                                 ("region", {"crank": True}, None),
                                 ("key", ("a", True), None),
                                 ("independent", [True], None)):
        with pytest.raises(ValueError) as exc:
            harness.validate(mjcf=CRANK, **{keyword: value})
        assert exc.value.argument == keyword, (keyword, str(exc.value))
        assert exc.value.flag == f"--{keyword}"
        assert str(exc.value).startswith(f"argument --{keyword}: ")
        if text is not None:
            cli = run_cli("validate", "--mjcf", CRANK, f"--{keyword}", text)
            assert cli.stderr.strip() == f"harness validate: error: {exc.value}"
    with pytest.raises(ValueError) as exc:
        harness.validate(mjcf=CRANK, key="nosuchkey")
    cli = run_cli("validate", "--mjcf", CRANK, "--key", "nosuchkey")
    assert exc.value.argument == "key", str(exc.value)
    assert cli.stderr.strip() == f"harness validate: error: {exc.value}"


def test_argparse_words_for_argparse_errors():
    """What argparse checks on the command line is checked by argparse for a call too,
    with its words: an int's and a float's text, a positive number as the user wrote it,
    a choice, a required option, --preset with --params."""
    cases = [(dict(cases="x"), ("--cases", "x"), "cases"),
             (dict(cases=3.0), ("--cases", "3.0"), "cases"),
             (dict(dt=0), ("--dt=0",), "dt"),
             (dict(dt="-1e-3"), ("--dt=-1e-3",), "dt"),
             (dict(sampler="halton"), ("--sampler", "halton"), "sampler"),
             (dict(delay="soon"), ("--delay", "soon"), "delay"),
             (dict(preset="quanser", params="p.toml"),
              ("--preset", "quanser", "--params", "p.toml"), "params")]
    for keywords, argv, keyword in cases:
        cli = run_cli("validate", *argv)
        assert cli.returncode == 2
        with pytest.raises(ValueError) as exc:
            harness.validate(**keywords)
        assert exc.value.argument == keyword, keywords
        assert cli.stderr.strip() == (f"harness validate: error: {exc.value} "
                                      "(see harness validate --help)"), keywords
    assert "invalid int value: 'x'" in str(_raised(harness.validate, cases="x"))
    assert str(_raised(harness.validate, dt=0)) == ("argument --dt: --dt=0: must be a finite "
                                                    "number > 0")
    for keywords, argv, keyword in ((dict(), (), "data"),
                                    (dict(data="rec.csv"), ("--data", "rec.csv"), "parameters"),
                                    (dict(parameters="Ra"), ("--parameters", "Ra"), "data")):
        cli = run_cli("fit", *argv)
        exc = _raised(harness.fit, **keywords)
        assert exc.argument == keyword
        assert cli.stderr.strip() == f"harness fit: error: {exc} (see harness fit --help)"
    assert str(_raised(harness.fit)) == ("the following arguments are required: --data, "
                                         "--parameters")


def _raised(fn, **keywords):
    with pytest.raises(harness.HarnessArgumentError) as exc:
        fn(**keywords)
    return exc.value


def test_json_is_no_keyword_of_a_function():
    """--json only says how the CLI prints; a function returns the result: json= is an
    unknown keyword, as any other."""
    for fn in (harness.validate, harness.simulate, harness.params, harness.design,
               harness.sensors, harness.power, harness.roa):
        exc = _raised(fn, json=True)
        assert exc.argument == "json" and "no option 'json'" in str(exc), fn.__name__


class _Stopped(Exception):
    pass


def test_a_warning_is_attributed_to_the_callers_line(monkeypatch):
    """validate's configuration warnings are UserWarnings whose file and line are the
    caller's (this test's), not the API's. (The run is stopped after its preflight,
    where they are said: the quick tier generates no code.)"""
    import warnings

    from harness.api import commands

    def stopped(config):
        raise _Stopped
    monkeypatch.setattr(commands, "_warm_models", stopped)
    with warnings.catch_warnings(record=True) as caught, pytest.raises(_Stopped):
        warnings.simplefilter("always")
        short = dict(cases=1, duration=0.02, models=("mujoco", "redundant"), no_logs=True,
                     workers=1)
        line = sys._getframe().f_lineno + 1
        harness.validate(**short)
    said = [w for w in caught if "harness validate: warning: only 4 samples" in str(w.message)]
    assert said, [str(w.message) for w in caught]
    assert all(w.category is UserWarning for w in said)
    assert [(w.filename, w.lineno) for w in said] == [(__file__, line)] * len(said)


@pytest.mark.filterwarnings("ignore:harness validate. warning. only")
def test_no_case_finished_without_a_stop_flag_is_a_runtime_error(monkeypatch):
    """No stop flag in a call, so a run with no case finished was not interrupted: it
    raises RuntimeError, not KeyboardInterrupt."""
    from harness.api import commands
    monkeypatch.setattr(commands, "_warm_models", lambda config: None)
    monkeypatch.setattr(commands, "_validate", lambda *a, **k: commands.ValidateOutcome(
        None, None, None, Path("/nonexistent"), False, False))
    with pytest.raises(RuntimeError, match="no case finished"):
        harness.validate(cases=1, duration=0.02, no_logs=True, workers=1)


def test_worst_and_the_helpers_rank_alike_without_an_allowance():
    """One ranking for Run.worst() and harness.testing: the discrepancy over its
    allowance, and the raw discrepancy where the allowance is missing or zero."""
    summary = {"mechanism": "x", "gate": {"pairs": ["mujoco~redundant"]},
               "tolerance": {"theta": {"unit": "rad"}, "r": {"unit": "m"}}}

    def row(case, theta, a_theta, r, a_r):
        return {"case": case, "pair": "mujoco~redundant", "verdict": "differs",
                "passes": False, "max_theta": theta, "allowance_theta": a_theta,
                "max_r": r, "allowance_r": a_r}
    # Case 0: theta 0.5 rad with no allowance (0.5 raw) against r 10x its allowance.
    # Case 1: theta 3 rad with a zero allowance (3 raw) against r 2x its allowance.
    run = harness.Run(summary, [row(0, 0.5, None, 1e-3, 1e-4), row(1, 3.0, 0.0, 2e-4, 1e-4)],
                      1, None)
    # Case 0 ranks 10 (r), case 1 ranks 3 (theta, raw).
    assert [r["case"] for r in run.worst(2)] == [0, 1]
    with pytest.raises(AssertionError) as exc:
        ht.assert_consistent(run)
    text = str(exc.value)
    assert "case 0 mujoco~redundant: differs; max |dr| 0.001 m > allowance 0.0001" in text
    assert "case 1 mujoco~redundant: differs; max |dtheta| 3 rad > allowance 0" in text
    assert "case 0: max |dr| 0.001 (allowance 0.0001)" in run._repr_html_()


def test_the_readme_shows_the_ci_example_of_docs_verdict():
    """The README's pytest CI example for a user's MJCF is docs/verdict.md's (which the
    slow tier runs on the crank-rocker, test_the_ci_example_pins_a_users_mjcf_against_a_
    stored_run), word for word, beside its pointer to the JUnit route."""
    import re

    def block(text):
        found = [b for b in re.findall(r"```python\n(.*?)```", text, re.S)
                 if "harness.testing" in b]
        assert len(found) == 1, found
        return found[0]
    readme = (ROOT / "README.md").read_text()
    verdict = (ROOT / "docs" / "verdict.md").read_text()
    assert block(readme) == block(verdict)
    assert "ht.assert_no_regression(run, \"tests/runs/leg\"" in block(readme)
    head = readme[:readme.index(block(readme))]
    assert "docs/verdict.md#junit-and-harness-compare-in-your-ci" in head[-600:]


def test_a_plugin_that_fails_is_refused_as_the_cli_refuses_it(tmp_path, monkeypatch):
    """One resolution of --plugin for both routes: a module raising anything on import is
    the CLI's one line naming --plugin, raised as HarnessArgumentError (not the module's
    own exception)."""
    (tmp_path / "broken_plugin_for_api.py").write_text("raise RuntimeError('no  table\\nhere')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cli = run_cli("validate", "--plugin", "broken_plugin_for_api")
    assert cli.returncode == 2
    sys.modules.pop("broken_plugin_for_api", None)
    exc = _raised(harness.validate, plugin=["broken_plugin_for_api"])
    assert exc.argument == "plugin" and exc.flag == "--plugin"
    assert cli.stderr.strip() == f"harness validate: error: {exc}"
    assert str(exc) == ("argument --plugin: 'broken_plugin_for_api': RuntimeError: no table "
                        "here")


def test_tune_refuses_as_the_cli_does_and_writes_nothing(tmp_path):
    """A bad `integrators` and a tuned file written over the file being tuned: the CLI's
    one line, blamed on the keyword, and no report directory or tuned file left."""
    for kwargs, flag in (({"integrators": "leapfrog"}, "--integrators"),
                         ({"write": str(CRANK)}, "--write")):
        out = tmp_path / "t"
        cli = run_cli("tune", "--mjcf", CRANK, *[f"{flag}={v}" for v in kwargs.values()],
                      "--out", out)
        assert cli.returncode == 2 and not out.exists(), cli.stderr
        with pytest.raises(ValueError) as exc:
            harness.tune(mjcf=CRANK, out=out, **kwargs)
        assert exc.value.argument == next(iter(kwargs)) and not out.exists()
        assert str(exc.value) == cli.stderr.strip().split(": error: ", 1)[1], cli.stderr


@pytest.mark.slow
def test_tune_gives_the_clis_json(tmp_path):
    """The crank-rocker tuned at 1e-3 rad on 4 cases of 0.5 s, by the CLI and by the API:
    the same chosen settings, discrepancy, margin, cost and front (the cost model is
    measured once and cached, so the two agree exactly), and the same tuned file; only
    the wall times and the paths differ."""
    common = ("--ctrl", "drive=0.05", "--tolerance", "1e-3", "--cases", "4",
              "--duration", "0.5")
    cli = run_cli("tune", "--mjcf", CRANK, *common, "--write", tmp_path / "cli.xml",
                  "--out", tmp_path / "cli", "--json")
    assert cli.returncode == 0, cli.stderr
    want = json.loads(cli.stdout)
    with pytest.warns(UserWarning) if want["warnings"] else _nothing():
        got = harness.tune(mjcf=CRANK, ctrl={"drive": 0.05}, tolerance=1e-3, cases=4,
                           duration=0.5, write=tmp_path / "api.xml", out=tmp_path / "api")
    assert got.exit_code == 0 and got.tuned_mjcf == tmp_path / "api.xml"
    for key in ("settings", "discrepancy", "margin", "cost_s_per_simulated_s", "front",
                "cheapest_rejected_neighbour", "meets"):
        assert got.tune[key] == want[key], key
    assert (tmp_path / "api.xml").read_text() == (tmp_path / "cli.xml").read_text()


def _nothing():
    import contextlib
    return contextlib.nullcontext()
