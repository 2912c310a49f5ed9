"""`validate --junit FILE` and `harness compare RUN_A RUN_B`: the verdicts in a user's own CI
checked on short stand runs whose differences are known physics."""

from __future__ import annotations

import csv
import json
import re
import xml.etree.ElementTree as ET

import pytest
from helpers.cli import run_cli

#: Three short cases on MuJoCo and the redundant model: what the verdicts need, no logs.
QUICK = ("--cases", "3", "--duration", "0.2", "--models", "mujoco,redundant", "--no-logs",
         "--workers", "1", "--seed", "5")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The default steps (A), the same sweep at half MuJoCo's timestep (fine), and the
    reduced model given a 1 % resistance error (perturbed), each with its JUnit file.
    A and fine are the same physics at two MuJoCo steps, within MuJoCo's allowance on
    every case: consistent, exit 0. A 1 % Ra error moves theta by far more than that
    allowance (power flags 2.7e-6): every case differs, exit 1."""
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for name, extra, code in (("A", (), 0), ("fine", ("--dt", "6.25e-5"), 0),
                              ("perturbed", ("--perturb", "Ra*1.01"), 1)):
        res = run_cli("validate", *QUICK, *extra, "--out", root / name, "--junit",
                      root / f"{name}.xml")
        assert res.returncode == code, (name, res.returncode, res.stderr)
        out[name] = root / name
    return out


def _cases(run):
    with open(run / "cases.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_junit_has_one_testcase_per_case_and_pair_and_failures_carry_figures(runs):
    root = runs["A"].parent
    suite = ET.parse(root / "A.xml").getroot().find("testsuite")
    cases = suite.findall("testcase")
    rows = _cases(runs["A"])
    assert len(cases) == len(rows) == 3 and suite.get("failures") == "0"
    assert {c.get("classname") for c in cases} == {"ballbeam.mujoco~redundant"}
    assert all(c.find("failure") is None for c in cases)
    bad = ET.parse(root / "perturbed.xml").getroot().find("testsuite")
    failing = [c for c in bad.findall("testcase") if c.find("failure") is not None]
    verdicts = [r["verdict"] for r in _cases(runs["perturbed"])]
    # A 1 % error in Ra moves theta by far more than MuJoCo's error at these steps
    # (power flags 2.7e-6): every case differs, and the XML says so with the figures.
    assert verdicts == ["differs"] * 3 and len(failing) == 3 == int(bad.get("failures"))
    text = failing[0].find("failure").text
    assert "allowance" in text and "theta: max |d|" in text
    assert failing[0].find("failure").get("type") == "differs"
    # The message: the worst variable of each unit, by its largest discrepancy as cases.csv
    # holds it, each with its allowance and the default tolerance of its unit; the unit
    # furthest beyond its allowance first.
    row = _cases(runs["perturbed"])[0]
    message = failing[0].find("failure").get("message")
    found = dict((m[0], m) for m in re.findall(
        r"(\w+) differs by ([0-9.e+-]+) (rad|m|A) \(allowance ([0-9.e+-]+) \3; tolerance "
        r"([0-9.e+-]+) \3\)", message))
    assert {v[2] for v in found.values()} == {"rad", "m", "A"}, message
    for unit, names in (("rad", ("theta", "alpha")), ("m", ("r",)), ("A", ("i",))):
        worst = max(names, key=lambda n: float(row[f"max_{n}"]))
        assert worst in found and found[worst][2] == unit, (unit, message)
        assert float(found[worst][1]) == pytest.approx(float(row[f"max_{worst}"]), rel=5e-3)
        assert float(found[worst][3]) == pytest.approx(float(row[f"allowance_{worst}"]),
                                                       rel=5e-3)
    assert message.startswith("differs: ")


def test_compare_names_changed_verdicts_and_exits_1(runs):
    res = run_cli("compare", runs["A"], runs["perturbed"], "--json")
    assert res.returncode == 1, res.stderr
    doc = json.loads(res.stdout)
    assert [c["case"] for c in doc["verdict_changed"]] == [0, 1, 2]
    assert {(c["verdict_a"], c["verdict_b"]) for c in doc["verdict_changed"]} == {
        ("consistent", "differs")}
    # Every case left agreement: each is a regression, none an improvement.
    assert [c["direction"] for c in doc["verdict_changed"]] == ["regression"] * 3
    assert doc["regressed"] and doc["exit_code"] == 1 and not doc["improvements"]
    assert doc["matched_by"] == "sweep_identity" and not doc["warnings"]
    same = run_cli("compare", runs["A"], runs["A"])
    assert same.returncode == 0 and "0 verdicts changed, 0 discrepancies grew" in same.stdout


def test_compare_an_improvement_exits_0_unless_strict(runs):
    """The other way round: the 1 % Ra error removed, every case enters agreement and its
    theta discrepancy shrinks far beyond the factor (the error moved theta by orders of
    magnitude more than MuJoCo's own error): improvements, exit 0; --strict keeps the rule
    before this release, any verdict change fails."""
    res = run_cli("compare", runs["perturbed"], runs["A"], "--json")
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads(res.stdout)
    assert [(c["case"], c["direction"]) for c in doc["improvements"]] == [
        (0, "improvement"), (1, "improvement"), (2, "improvement")]
    assert not doc["regressions"] and not doc["regressed"] and not doc["discrepancy_grew"]
    assert [c["case"] for c in doc["discrepancy_shrank"]] == [0, 1, 2]
    assert all(c["ratio"] < 0.5 for c in doc["discrepancy_shrank"])
    strict = run_cli("compare", runs["perturbed"], runs["A"], "--strict", "--json")
    assert strict.returncode == 1 and json.loads(strict.stdout)["strict"] is True


def test_compare_sees_mujocos_error_grow_with_its_step(runs):
    """From dt = 62.5 us to the default 125 us MuJoCo's discrepancy from the redundant model
    grows by 2^p in the mechanical variables, p its observed order (2 +- 0.2: ratios
    3.5..4.6; measured 3.93..4.03), while the verdict stays consistent. The current, whose
    69 us armature transients are not yet asymptotic over 0.2 s, grows by 2.0..6.1
    (measured), so compare's worst variable may be i: a factor of 3 flags every case, a
    factor of 8 none."""
    res = run_cli("compare", runs["fine"], runs["A"], "--factor", "3", "--json")
    assert res.returncode == 1, res.stderr
    doc = json.loads(res.stdout)
    assert [c["case"] for c in doc["discrepancy_grew"]] == [0, 1, 2]
    assert not doc["verdict_changed"]
    for fine, coarse in zip(_cases(runs["fine"]), _cases(runs["A"])):
        for name in ("r", "theta", "alpha"):
            ratio = float(coarse[f"max_{name}"]) / float(fine[f"max_{name}"])
            assert 3.5 < ratio < 4.6, (name, ratio)
    for c in doc["discrepancy_grew"]:
        assert c["ratio"] >= 3.5, c
    # A grown discrepancy is a regression though every verdict stays consistent.
    assert [c["kind"] for c in doc["regressions"]] == ["grew"] * 3
    assert run_cli("compare", runs["fine"], runs["A"], "--factor", "8").returncode == 0
    # Halving the step is the same growth seen backwards: shrank, listed, exit 0.
    back = run_cli("compare", runs["A"], runs["fine"], "--factor", "3", "--json")
    assert back.returncode == 0, back.stderr
    doc = json.loads(back.stdout)
    assert [c["case"] for c in doc["discrepancy_shrank"]] == [0, 1, 2]
    assert not doc["discrepancy_grew"] and not doc["regressions"]
    assert all(c["ratio"] <= 1 / 3.5 for c in doc["discrepancy_shrank"])


@pytest.mark.parametrize("args,needle", [
    (("compare", "nowhere", "nowhere"), "RUN_A"),
    (("compare", "{A}", "{A}", "--factor", "1"), "--factor"),
    (("compare", "{A}", "{A}", "--factor", "-2"), "--factor"),
    (("validate", *QUICK, "--junit", "no/such/dir/x.xml", "--out", "{tmp}/run"), "--junit"),
])
def test_bad_input_is_one_line_and_exit_2(runs, tmp_path, args, needle):
    args = [str(a).format(A=runs["A"], tmp=tmp_path) for a in args]
    res = run_cli(*args, cwd=tmp_path)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and needle in lines[0], res.stderr
    assert not (tmp_path / "run").exists()


def test_compare_refuses_runs_of_different_sweeps(runs, tmp_path):
    other = tmp_path / "other"
    res = run_cli("validate", *QUICK[:-1], "6", "--out", other)
    # Another seed, the same physics at the default steps: consistent on all 3 cases.
    assert res.returncode == 0, res.stderr
    assert [r["verdict"] for r in _cases(other)] == ["consistent"] * 3
    res = run_cli("compare", runs["A"], other)
    assert res.returncode == 2 and "not the same sweep" in res.stderr
    # One line, naming the part that differs (the initial states), nothing else.
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "the cases (other initial states: seed 5 -> 6)" in lines[0]
    assert "structure" not in lines[0] and "controls" not in lines[0]


def test_the_one_row_per_case_layout_reads_the_same(tmp_path):
    """The squeezer's cases.csv has one row per case with `<pair>:<column>` columns; JUnit
    and compare read it as rows per case and pair all the same."""
    res = run_cli("validate", "--mechanism", "andrews", "--cases", "2", "--duration", "0.005", "--no-logs",
                  "--workers", "1", "--out", tmp_path / "run", "--junit", tmp_path / "j.xml")
    assert res.returncode == 0, res.stderr
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    names = sorted((c.get("classname"), c.get("name")) for c in suite.findall("testcase"))
    pairs = ("mujoco~multipliers", "mujoco~redundant", "redundant~multipliers")
    assert names == sorted((f"andrews.{p}", f"case {k}") for p in pairs for k in (0, 1))
    assert suite.get("failures") == "0"
    same = run_cli("compare", tmp_path / "run", tmp_path / "run", "--json")
    assert same.returncode == 0 and json.loads(same.stdout)["rows_compared"] == 6
