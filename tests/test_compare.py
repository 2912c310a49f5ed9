"""`harness compare RUN_A RUN_B` on a user's own file: a regression exits 1, an improvement
0; runs of different sweeps are refused naming what differs; a renamed or re-tuned copy of
the file is matched by its structure; a run stored before runs recorded their sweep's
identity falls back to the old check; and compare runs without MuJoCo, numba, sympy or the
native callback importable (a CI step that only compares needs no compiler)."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from helpers.cli import process_env, run_cli

CRANK_ROCKER = Path(__file__).resolve().parent.parent / "mjcf" / "examples" / "crank_rocker.xml"

#: Four short cases, no logs: what the verdicts need.
QUICK = ("--cases", "4", "--duration", "0.2", "--models", "mujoco,mujoco_file,redundant",
         "--no-logs", "--workers", "1")
PAIR = "mujoco_file~redundant"


def _copy(tmp, name, *edits):
    """The example file copied to `tmp/name` with (old, new) text replacements."""
    text = CRANK_ROCKER.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp / name
    path.write_text(text)
    return path


FINE = ('timestep="0.002"', 'timestep="0.0005"')
SOFT = ('<connect name="pin"', '<connect name="pin" solref="0.2 1"')
STIFF = ('<connect name="pin"', '<connect name="pin" solref="0.02 1"')
HEAVY = ('mass="0.3"', 'mass="0.35"')


@pytest.fixture(scope="module")
def crank(tmp_path_factory):
    """Validate runs of copies of the crank-rocker, under other names:

    * ``soft``: at 0.5 ms with a soft loop (the connect's solref 0.2 s). At the file's
      settings the loop's compliance, not the step, sets the discrepancy (1.06e-2 rad in
      crank, measured), beyond what the file's own error estimate allows: differs on all 4.
    * ``stiff``: the same file with MuJoCo's default, ten times stiffer solref (0.02 s):
      3.9e-3 rad, within the allowance: consistent on all 4. Only solref differs: the
      same sweep.
    * ``other``: another sweep: the example at its own 2 ms step (a setting) with a heavier
      coupler (0.35 kg), over 2 cases, the crank's motor held at 0.05 N m.
    MuJoCo at the accurate settings agrees with the exact model on every case of every run
    (exit 0)."""
    tmp = tmp_path_factory.mktemp("crank")
    files = {"soft": (_copy(tmp, "leg_soft.xml", FINE, SOFT), ()),
             "stiff": (_copy(tmp, "crank_rocker_tuned.xml", FINE, STIFF), ()),
             "other": (_copy(tmp, "heavy.xml", HEAVY),
                       ("--cases", "2", "--ctrl", "drive=0.05"))}
    out = {}
    for name, (path, extra) in files.items():
        res = run_cli("validate", "--mjcf", path, *QUICK, *extra, "--out", tmp / name)
        assert res.returncode == 0, (name, res.stderr[-2000:])
        out[name] = tmp / name
    return out


def _verdicts(run):
    with open(run / "cases.csv", newline="") as fh:
        return [r[f"{PAIR}:verdict"] for r in csv.DictReader(fh)]


def _compare(*args):
    res = run_cli("compare", *args, "--json")
    return res, (json.loads(res.stdout) if res.stdout else None)


def test_a_stiffer_solref_is_an_improvement_and_exits_0(crank):
    """soft -> stiff: every case of the file pair enters agreement and its crank discrepancy
    shrinks 2.7-fold (1.06e-2 -> 3.9e-3 rad): four improvements, four shrunk discrepancies,
    no regression, exit 0, though the files' names differ (matched by structure)."""
    assert _verdicts(crank["soft"]) == ["differs"] * 4
    assert _verdicts(crank["stiff"]) == ["consistent"] * 4
    res, doc = _compare(crank["soft"], crank["stiff"])
    assert res.returncode == 0, res.stderr
    assert doc["mechanism_a"] != doc["mechanism_b"] and doc["matched_by"] == "sweep_identity"
    assert [(c["case"], c["pair"], c["verdict_a"], c["verdict_b"]) for c in doc["improvements"]
            ] == [(k, PAIR, "differs", "consistent") for k in range(4)]
    assert [c["case"] for c in doc["discrepancy_shrank"]] == [0, 1, 2, 3]
    assert all(c["ratio"] < 0.5 and c["pair"] == PAIR for c in doc["discrepancy_shrank"])
    assert not doc["regressions"] and not doc["discrepancy_grew"] and not doc["regressed"]
    # --strict: the rule before this release, any verdict change exits 1.
    strict = run_cli("compare", crank["soft"], crank["stiff"], "--strict")
    assert strict.returncode == 1, strict.stdout
    assert "4 improvements, 4 regressions" in strict.stdout
    plain = run_cli("compare", crank["soft"], crank["stiff"])
    assert "(improvement: entered agreement)" in plain.stdout
    assert "4 shrank by more than 2x; 4 improvements, 0 regressions" in plain.stdout


def test_a_softer_solref_is_a_regression_and_exits_1(crank):
    """stiff -> soft: every case leaves agreement and its discrepancy grows 2.7-fold: both
    count as regressions (exit 1)."""
    res, doc = _compare(crank["stiff"], crank["soft"])
    assert res.returncode == 1 and doc["exit_code"] == 1, res.stderr
    left = [c for c in doc["regressions"] if c["kind"] == "verdict"]
    grew = [c for c in doc["regressions"] if c["kind"] == "grew"]
    assert [(c["case"], c["direction"]) for c in left] == [(k, "regression") for k in range(4)]
    assert [c["case"] for c in grew] == [0, 1, 2, 3] and all(c["ratio"] > 2 for c in grew)
    assert not doc["improvements"] and not doc["discrepancy_shrank"]


def test_runs_of_other_sweeps_are_refused_naming_what_differs(crank):
    """A heavier coupler, 2 cases, the motor held at 0.05: one line naming the model's
    masses, the cases and the controls (exit 2, stdout empty); the timestep, which differs
    as well (2 ms against 0.5 ms), is a setting and not named."""
    res = run_cli("compare", crank["stiff"], crank["other"])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and res.stdout == "", res.stderr
    assert "argument RUN_B: not the same sweep as RUN_A: " in lines[0]
    for needle in ("the model's structure (the masses and inertias)",
                   "the cases (4 initial states -> 2)",
                   "the controls (held {drive: 0} -> {drive: 0.05})"):
        assert needle in lines[0], (needle, lines[0])
    for word in ("joints", "equalities", "duration", "region", "timestep"):
        assert word not in lines[0], (word, lines[0])


def _structure_of_file(path):
    """The fingerprint of a file as a run computes it, without deriving its model (the
    structure reads MuJoCo's compiled model only)."""
    from types import SimpleNamespace

    import mujoco

    from harness.pipeline.fingerprint import structure_of
    stand_in = SimpleNamespace(hints=SimpleNamespace(source=str(path)),
                               plant=SimpleNamespace(
                                   mjcf_spec=lambda params: mujoco.MjSpec.from_file(str(path))))
    return structure_of(stand_in, None)


def test_the_run_files_carry_the_sweep_identity(crank, tmp_path):
    """summary.json's sweep_identity: one structure hash for the soft and stiff copies
    (solref is a setting) and for the example itself at its own 2 ms step and integrator
    (the timestep is one too), another for the heavier coupler (its masses section alone
    differs); the held control and the cases recorded."""
    ids = {name: json.loads((run / "summary.json").read_text())["sweep_identity"]
           for name, run in crank.items()}
    structure = {name: i["structure"] for name, i in ids.items()}
    assert structure["soft"]["hash"] == structure["stiff"]["hash"]
    example = _structure_of_file(CRANK_ROCKER)
    assert example == structure["stiff"]
    rk4 = _structure_of_file(_copy(tmp_path, "rk4.xml", ('integrator="implicitfast"',
                                                         'integrator="RK4"')))
    assert rk4 == example
    heavy, stiff = structure["other"]["sections"], structure["stiff"]["sections"]
    assert [k for k in stiff if heavy[k] != stiff[k]] == ["inertias"]
    assert example["summary"]["equalities"] == {"pin": "connect"}
    assert example["summary"]["joints"] == {"crank": "hinge", "coupler": "hinge",
                                            "rocker": "hinge"}
    assert ids["other"]["controls"] == {"held": {"drive": 0.05}}
    assert ids["stiff"]["controls"] == {"held": {"drive": 0.0}}
    assert ids["stiff"]["cases"]["count"] == 4 and ids["other"]["cases"]["count"] == 2
    assert ids["stiff"]["cases"]["hash"] == ids["soft"]["cases"]["hash"]


def test_a_run_without_an_identity_falls_back_with_a_warning(crank, tmp_path):
    """A run stored before this release has no sweep_identity: matched as before (the
    mechanism's name, each case's start), with a one-line warning; so a renamed file is
    refused there, naming the mechanism."""
    old = tmp_path / "old"
    shutil.copytree(crank["stiff"], old)
    summary = json.loads((old / "summary.json").read_text())
    del summary["sweep_identity"]
    (old / "summary.json").write_text(json.dumps(summary))
    res, doc = _compare(old, crank["stiff"])
    assert res.returncode == 0, res.stderr
    warnings = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(warnings) == 1 and "warning: RUN_A stored no sweep identity" in warnings[0]
    assert doc["matched_by"] == "legacy" and doc["rows_compared"] == 8
    res = run_cli("compare", old, crank["soft"])
    assert res.returncode == 2 and "the mechanism (mjcf-crank_rocker_tuned -> " \
        "mjcf-leg_soft" in res.stderr


#: Run in a new interpreter: every import of these raises, then the command line.
BLOCKED = ("mujoco", "numba", "sympy", "harness.native", "harness.plant",
           "harness.mechanisms", "reduced_model.mjcf", "reduced_model.codegen")
BLOCKER = textwrap.dedent("""
    import contextlib, io, json, sys
    BLOCKED = {blocked!r}

    class Blocker:
        def find_spec(self, name, path=None, target=None):
            if any(name == b or name.startswith(b + ".") for b in BLOCKED):
                raise ImportError(f"blocked by the test: {{name}}")
            return None
    sys.meta_path.insert(0, Blocker())
    from harness.cli import main
    out = {{}}
    for key, argv in {calls!r}:
        buf, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code
        out[key] = [code, buf.getvalue(), err.getvalue()]
    out["loaded"] = sorted(m for m in sys.modules
                           if any(m == b or m.startswith(b + ".") for b in BLOCKED))
    print(json.dumps(out))
""")


def test_compare_imports_nothing_that_builds(crank, tmp_path):
    """compare in a process where MuJoCo, numba, sympy, the native callback, the plant, the
    mechanisms and the MJCF importer and code generator cannot be imported: it compares
    (the improvement exits 0, the regression 1), refuses another sweep (2), prints its help
    (which states the change of contract), and a mistyped subcommand is still one line."""
    calls = [("improvement", ["compare", str(crank["soft"]), str(crank["stiff"]), "--json"]),
             ("regression", ["compare", str(crank["stiff"]), str(crank["soft"])]),
             ("refused", ["compare", str(crank["stiff"]), str(crank["other"])]),
             ("help", ["compare", "--help"]),
             ("typo", ["valdate", "--mjcf", "leg.xml"])]
    code = BLOCKER.format(blocked=BLOCKED, calls=calls)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path, env=process_env())
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["loaded"] == []
    code, stdout, stderr = out["improvement"]
    assert code == 0 and len(json.loads(stdout)["improvements"]) == 4, stderr
    assert out["regression"][0] == 1, out["regression"]
    assert out["refused"][0] == 2 and "masses and inertias" in out["refused"][2]
    code, stdout, _ = out["help"]
    assert code == 0 and "--strict" in stdout and "change of contract" in stdout
    assert "improvement" in stdout
    assert out["typo"][0] == 2 and "invalid choice: 'valdate'" in out["typo"][2]


def test_a_mistyped_subcommand_with_an_mjcf_is_named(tmp_path):
    """`harness valdate --mjcf leg.xml` names the unknown subcommand in argparse's words,
    in one line, exit 2 (it said "`harness harness` does not take an MJCF" before), and
    reads nothing: leg.xml does not exist, and no 'no such file' is reported."""
    res = run_cli("valdate", "--mjcf", "leg.xml", cwd=tmp_path)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and res.stdout == "", res.stderr
    assert "argument SUBCOMMAND: invalid choice: 'valdate'" in lines[0]
    assert "did you mean 'validate'?" in lines[0]
    assert "harness harness" not in lines[0] and "no such file" not in lines[0]
    assert list(tmp_path.iterdir()) == []
