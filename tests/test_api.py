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


def test_a_failing_run_is_returned_not_raised(runs):
    bad = runs["bad"]
    assert bad.exit_code == 1 and bad.consistent is False and bad.run_dir is None
    assert [r["verdict"] for r in bad.cases] == ["differs"] * 3
    # The same rows as the CLI's run of the same perturbed sweep wrote.
    cli = harness.read_run(runs["cli_bad"])
    assert bad.cases == cli.cases and bad.exit_code == cli.exit_code == 1
    worst = bad.worst(1, variable="theta")[0]
    assert worst["max_theta"] == max(r["max_theta"] for r in cli.cases)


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
                        "design", "fit", "compare"):
            p = sub.choices[command]
            want = {a.dest: a.default for a in p._actions if a.dest != "help"}
            skip = set(COMMON) | ({"mjcf", "key", "independent", "ctrl", "region"}
                                  if command in ("validate", "simulate", "params") else set())
            got = {k: v for k, v in defaults_for(command, mech).items() if k not in skip}
            assert got == {k: v for k, v in want.items() if k not in skip}, (name, command)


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
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "validate_mjcf.py"),
                          "--out", str(tmp_path / "run"), "--figure", str(tmp_path / "case.png")],
                         capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "case.png").stat().st_size > 10_000
    assert "worst cases" in out.stdout and (tmp_path / "run" / "summary.json").exists()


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
