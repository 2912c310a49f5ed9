"""Bad input anywhere in the CLI: one line naming the argument, exit 2, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.cli import run_cli

QUICK = ("--cases", "2", "--duration", "0.1")


def _files(tmp_path):
    """Every file the run may have left, but the inputs the test wrote itself."""
    return sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")
                  if not p.name.startswith("input"))


def _inputs(tmp_path):
    (tmp_path / "input_bin.toml").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "input_lqr.toml").write_text('[lqr]\nq = "abc"\n')
    (tmp_path / "input_m.toml").write_text("m = 1e30\n")
    (tmp_path / "input_la.toml").write_text("La = 1e-30\n")
    (tmp_path / "input_short.csv").write_text("r,rdot,theta,thetadot,i\n0.2,0,0.1\n")
    (tmp_path / "input_long.csv").write_text("r,theta\n0.2,0.1,4\n")
    (tmp_path / "input_extra.csv").write_text("r,theta,foo\n0.2,0.1,3\n")
    (tmp_path / "input_ok.csv").write_text("r,theta\n0.2,0.1\n")
    # A stand whose loop cannot close at theta = -3 rad (d close to l).
    (tmp_path / "input_tight.toml").write_text("d = 0.1\nl = 0.101\n")
    (tmp_path / "input_tight.csv").write_text("r,theta\n0.2,0.0\n0.2,-3.0\n")
    (tmp_path / "input_afile").write_text("")
    (tmp_path / "input_nobeam.toml").write_text("beam_mass = 0.0\n")
    (tmp_path / "input_k.toml").write_text("k1 = 0.6\n")


CASES = [
    (("validate", "--duration", "1e9", "--cases", "2"), "--duration"),
    (("simulate", "--ic", "r=0.2", "--duration", "1e9"), "--duration"),
    (("validate", "--dt", "0.002", *QUICK), "--dt"),
    (("validate", "--dt", "0.0002", *QUICK), "--dt"),         # RK4 unstable on the pole
    (("validate", "--params", "input_tight.toml", "--ics", "input_tight.csv", "--duration",
      "0.1"), "--ics"),
    (("validate", "--params", ".", *QUICK), "--params"),         # a directory
    (("validate", "--params", "input_bin.toml", *QUICK), "--params"),
    (("validate", "--ics", ".", "--duration", "0.1"), "--ics"),
    (("validate", "--params", "input_lqr.toml", *QUICK), "--params"),
    (("validate", "--out", "input_afile", *QUICK), "--out"),
    (("validate", "--out", "/proc/harness-test/run", *QUICK), "--out"),   # unwritable
    (("audit", "--params", "input_m.toml"), "--params"),
    (("validate", "--params", "input_m.toml", *QUICK), "--params"),
    (("validate", "--params", "input_la.toml", *QUICK), "--params"),
    (("validate", "--r", "1e-300", *QUICK), "--r"),
    (("validate", "--q", "1e300,1,1,1,1", *QUICK), "--q"),        # unstable closed loop
    (("bench", "--cases", "0"), "--cases"),
    (("bench", "--duration", "0"), "--duration"),
    (("bench", "--duration", "nan"), "--duration"),
    (("bench", "--memory", "5"), "--memory"),                      # one count: no fit
    (("bench", "--memory", "5,x"), "--memory"),
    (("bench", "--memory", "4,8", "--memory-duration", "0"), "--memory-duration"),
    (("validate", "--sample", "1", "--duration", "0.2", "--cases", "2"), "--sample"),
    (("validate", "--ics", "input_short.csv", "--duration", "0.1"), "--ics"),
    (("validate", "--ics", "input_long.csv", "--duration", "0.1"), "--ics"),
    (("validate", "--ics", "input_extra.csv", "--duration", "0.1"), "--ics"),
    (("validate", "--ics", "input_ok.csv", "--cases", "7", "--duration", "0.1"), "--cases"),
    (("validate", "--cases", "abc"), "--cases"),                  # an argparse error
    (("validate", "--nope"), "--nope"),
    # Abbreviations are refused: the mechanism is read before parsing, so `--mech fivebar`
    # would otherwise build the default mechanism's parser and run it.
    (("validate", "--mech", "fivebar", *QUICK), "--mech"),
    (("simulate", "--ic", "r=0.2,x=1"), "--ic"),
    (("simulate", "--ic", "r=abc"), "--ic"),
    (("simulate", "--inputs", "e=1,f=2"), "--inputs"),
    (("simulate", "--mechanism", "andrews", "--ic", "Theta=0.1"), "--ic"),   # dependent
    (("validate", "--mechanism", "nope"), "--mechanism"),
    (("roa", "--mechanism", "andrews"), "roa"),                              # no controller
    (("design", "--mechanism", "andrews"), "design"),
    (("validate", "--mechanism", "andrews", "--cases", "0"), "--cases"),
    (("validate", "--reduced-step", "0.0004", *QUICK), "--reduced-step"),   # 2.5 per period
    (("validate", "--reduced-step", "0.002", *QUICK), "--reduced-step"),
    (("validate", "--params", "input_nobeam.toml", *QUICK), "--params"),    # MuJoCo refuses
    (("validate", "--params", "input_k.toml", "--plant", "dcmotor-euler", *QUICK), "--params"),
    (("power", "--cases", "100000", "--duration", "4"), "--cases"),          # memory
    (("roa", "--horizon", "600", "--rays", "1024"), "--horizon"),            # memory
]


@pytest.mark.parametrize("args,arg", CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, arg):
    _inputs(tmp_path)
    res = run_cli(*args, cwd=tmp_path)
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()
             and not ln.startswith(("reduced_model: deriving", "harness: building"))]
    assert len(lines) == 1, res.stderr
    assert arg in lines[0], lines[0]
    assert res.stdout == ""
    assert _files(tmp_path) == [], _files(tmp_path)


@pytest.mark.parametrize("mechanism", ["ballbeam", "andrews"])
def test_help_lists_exit_codes_and_every_option_has_help(mechanism):
    """One parser builder for every mechanism: each subcommand's options all carry help."""
    import argparse

    from harness.cli import build_parser
    from harness.mechanisms import get_mechanism
    parser = build_parser(get_mechanism(mechanism))
    assert "exit codes" in parser.format_help() and "130" in parser.format_help()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {a.option_strings}" for name, sp in subs.choices.items()
               for a in sp._actions if a.option_strings and a.help in (None, "")]
    assert not missing, missing


def test_ics_run_is_named_after_its_file(tmp_path):
    _inputs(tmp_path)
    res = run_cli("validate", "--ics", "input_ok.csv", "--duration", "0.1", "--models",
                  "mujoco,redundant", "--no-logs", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    found = list((tmp_path / "logs").iterdir())
    assert len(found) == 1 and found[0].name.endswith("-csv-input_ok"), found


def test_blank_optional_ics_cells_are_zero(tmp_path):
    """Columns are the stand's independent state (r, theta, r_dot, theta_dot, i), found by
    name or alias; a blank optional cell is 0, a blank required one an error."""
    from harness.mechanisms import get_mechanism
    from harness.sweep import read_ics
    stand = get_mechanism("ballbeam")
    f = tmp_path / "ics.csv"
    f.write_text("r,theta,i\n0.2,0.1,\n0.25,-0.1,0.3\n")
    np.testing.assert_array_equal(read_ics(f, stand), [[0.2, 0.1, 0, 0, 0],
                                                       [0.25, -0.1, 0, 0, 0.3]])
    f.write_text("r,theta\n0.2,\n")
    with pytest.raises(ValueError, match="not a number"):      # r and theta are required
        read_ics(f, stand)


@pytest.mark.parametrize("mechanism", ["ballbeam", "andrews"])
def test_an_unfinished_study_never_fails_a_run(tmp_path, mechanism):
    """The report's lookup of the latest power and roa study made for a run's settings
    (harness.pipeline.store.latest_study, on the studies' JSON files) passes over a study
    that was interrupted (its document says so), one cut off mid-write (unreadable JSON)
    and one of other settings, and finds the older finished one."""
    from harness.mechanisms import get_mechanism
    from harness.pipeline.config import SweepConfig
    from harness.pipeline.store import latest_study
    m = get_mechanism(mechanism)
    config = SweepConfig(mechanism=m, params=m.preset(), params_label="default")
    other = SweepConfig(mechanism=m, params=m.preset(), params_label="default", seed=5)
    for kind, settings, others in (("power", config.settings(), other.settings()),
                                   ("roa", config.design_settings(),
                                    {"design": {}, "parameters": {}})):
        def study(stamp, text):
            (tmp_path / f"{kind}-{stamp}").mkdir()
            (tmp_path / f"{kind}-{stamp}" / f"{kind}.json").write_text(text)
        study("1", json.dumps({"settings": settings, "interrupted": False}))
        study("2", json.dumps({"settings": settings, "interrupted": True}))
        study("3", json.dumps({"settings": settings, "interrupted": False})[:-20])
        study("4", json.dumps({"settings": others, "interrupted": False}))
        (tmp_path / f"{kind}-5").mkdir()                      # no JSON written yet
        found = latest_study(kind, settings, logs=tmp_path)
        assert found is not None and found[0] == tmp_path / f"{kind}-1", (kind, found)
        assert found[1]["settings"] == json.loads(json.dumps(settings))
