"""`harness fit` (issue 26, points 3 and 4): the reduced model's parameters and start state
from a recorded trajectory, with standard errors, correlations and identifiability.

The records are MuJoCo's: the stand's accurate plant (RK4 at 1e-4 s, the armature-current
callback) under the LQR, with a parameter set perturbed from the preset the fit starts
from, sampled at the control period so that replaying the recorded inputs is exact. The
truth is therefore the perturbed set, known independently of the fit; MuJoCo's own error
against the exact model (1e-9 rad, tests/test_validate.py) is far below the sensors'."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import run_cli

from harness import parameters, runs
from harness.mechanisms import get_mechanism
from harness.perturb import parse_perturbation
from harness.recorded import ReplayedInputs, read_recording

STAND = get_mechanism("ballbeam")
TRUTH = "m*1.1,Ra*0.95"
#: The stand's encoder (4096 counts/rev) and the ball sensor's noise: its sensor model.
ENCODER = 2 * math.pi / 4096
R_NOISE = STAND.control.sensor_noise["r"]


def _rows(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def _write(path, header, values):
    with open(path, "w") as fh:
        fh.write(",".join(header) + "\n")
        for row in values:
            fh.write(",".join(repr(float(v)) for v in row) + "\n")


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """MuJoCo's run of the perturbed stand (1 s, sampled at the 1 ms control period),
    clean and through the sensors (r + N(0, 0.5 mm), theta quantized to 4096 counts)."""
    d = tmp_path_factory.mktemp("fit")
    p0 = STAND.preset()
    truth = parse_perturbation(TRUTH, p0).apply(p0)
    (d / "truth.toml").write_text(parameters.to_toml(STAND, truth))
    res = run_cli("simulate", "--model", "mujoco", "--params", d / "truth.toml",
                  "--ic", "r=0.3,theta=0.02", "--sample", "0.001", "--duration", "1",
                  "--csv", d / "clean.csv")
    assert res.returncode == 0, res.stderr
    header, v = _rows(d / "clean.csv")
    rng = np.random.default_rng(2026)
    keep = [header.index(c) for c in ("t", "r", "theta", "e")]
    noisy = v[:, keep].copy()
    noisy[:, 1] += R_NOISE * rng.standard_normal(len(v))
    noisy[:, 2] = ENCODER * np.round(noisy[:, 2] / ENCODER)
    _write(d / "sensors.csv", ["t", "r", "theta", "e"], noisy)
    return d, p0, truth


def test_recovers_mujocos_perturbation_within_its_uncertainty(records):
    d, p0, truth = records
    # theta's error is the encoder's quantization: uniform, variance step^2 / 12 (the
    # variance the sensor model gives the observer, SensorModel.variance).
    res = run_cli("fit", "--data", d / "sensors.csv", "--parameters", "m,Ra",
                  "--noise", f"r={R_NOISE},theta={ENCODER / math.sqrt(12)}",
                  "--out", d / "fit_sensors", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert set(doc) >= {"estimates", "correlation", "unidentifiable"}
    for name in ("m", "Ra"):
        e = doc["estimates"][name]
        true = getattr(truth, name)
        # Within the stated uncertainty: 3 std (a 0.3 % chance for a right std)...
        assert abs(e["value"] - true) < 3 * e["std"], (name, e, true)
        # ...which resolves the 5-10 % perturbation to better than 1 % of it.
        assert e["std"] < 0.01 * abs(true - getattr(p0, name)), (name, e)
        assert e["start"] == getattr(p0, name)
    assert doc["unidentifiable"] == []
    c = np.array(doc["correlation"])
    assert c.shape == (2, 2) and np.allclose(np.diag(c), 1) and abs(c[0, 1]) < 1
    assert doc["correlated_residuals"] == []        # the sensors' noise is white
    assert doc["initial_state"]["i(0)"]["held"] is True
    for f in ("fit.json", "fit.md", "fit.png"):
        assert (d / "fit_sensors" / f).stat().st_size > 0


def test_clean_record_leaves_mujocos_own_error_and_says_the_residuals_are_not_white(records):
    d, p0, truth = records
    res = run_cli("fit", "--data", d / "clean.csv", "--parameters", "m,Ra",
                  "--out", d / "fit_clean", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    for name in ("m", "Ra"):
        # MuJoCo's discrepancy from the exact model is ~1e-9 rad on motions of ~0.5 rad;
        # what it moves the estimates by is of that relative order (1e-7 measured), far
        # below 1e-5.
        rel = doc["estimates"][name]["value"] / getattr(truth, name) - 1
        assert abs(rel) < 1e-5, (name, rel)
    # With no sensor noise the residual is MuJoCo's own error, smooth in time: the fit
    # says the standard errors (which assume independent errors) understate.
    assert "r" in doc["correlated_residuals"]
    assert "not white" in res.stderr


def test_record_that_cannot_separate_the_balls_radius_from_its_inertia(records):
    d, p0, _ = records
    # Rolling without slipping, the ball's inertia enters the exact model as J / R^2
    # only (R is not in the chute's geometry of this model): R and J are one unknown.
    res = run_cli("fit", "--data", d / "sensors.csv", "--parameters", "m,R,J",
                  "--noise", f"r={R_NOISE},theta={ENCODER / math.sqrt(12)}",
                  "--out", d / "fit_rj", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert sorted(doc["unidentifiable"]) == ["J", "R"]
    assert [sorted(g) for g in doc["unidentifiable_groups"]] == [["J", "R"]]
    assert doc["estimates"]["R"]["std"] is None and doc["estimates"]["m"]["std"] > 0
    assert "cannot separate" in (d / "fit_rj" / "fit.md").read_text()


def _bad(d, header, rows):
    path = d / "bad.csv"
    _write(path, header, rows)
    return path


@pytest.mark.parametrize("case, fragment", [
    ("unknown column", "unknown column 'x'"),
    ("times not increasing", "times do not increase at sample 2"),
    ("nan", "NaN or infinite"),
    ("no input", "no column for the input(s) e"),
    ("blind parameter", "voltage_limit: the record does not depend on it"),
    ("unknown parameter", "'mass': unknown parameter"),
])
def test_bad_data_is_one_line_with_exit_2_and_nothing_written(records, tmp_path, case, fragment):
    d = records[0]
    header, v = _rows(d / "sensors.csv")
    v = v[:50]
    params = "m"
    if case == "unknown column":
        header = header[:-1] + ["x"]
        v = np.column_stack([v[:, :-1], v[:, -1]])
        header.append("e")
        v = np.column_stack([v, v[:, -1]])
    elif case == "times not increasing":
        v[2, 0] = v[1, 0]
    elif case == "nan":
        v[7, 1] = np.nan
    elif case == "no input":
        header, v = header[:-1], v[:, :-1]
    elif case == "blind parameter":
        params = "m,voltage_limit"
    elif case == "unknown parameter":
        params = "mass"
    out = tmp_path / "out"
    res = run_cli("fit", "--data", _bad(tmp_path, header, v), "--parameters", params,
                  "--out", out)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("harness fit: error")]
    assert len(lines) == 1 and fragment in lines[0], res.stderr
    assert not out.exists()


def test_reads_a_runs_mcap(tmp_path):
    # validate keeps cases in run.mcap; sampled at the control period, the recorded
    # inputs replay exactly and the fit returns the true (preset) mass.
    out = tmp_path / "run"
    res = run_cli("validate", "--cases", "2", "--duration", "0.3", "--sample", "0.001",
                  "--out", out)
    assert res.returncode == 0, res.stderr
    rec = read_recording(out / "run.mcap", STAND)
    assert set(rec.measured) == set(STAND.state_names)
    assert rec.period == pytest.approx(0.001, rel=1e-9)
    res = run_cli("fit", "--data", out / "run.mcap", "--parameters", "m",
                  "--out", tmp_path / "fit", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["estimates"]["m"]["value"] == pytest.approx(STAND.preset().m, rel=1e-5)
    res = run_cli("fit", "--data", out / "run.mcap", "--case", "99", "--parameters", "m")
    assert res.returncode == 2 and "--case 99" in res.stderr


def test_start_state_sensitivities_match_central_differences():
    # The start's directions (batched in one complex run) against central differences
    # of whole real runs in theta(0): halving delta divides the gap by ~4 (truncation,
    # delta^2 z'''/6), which it can only do if the complex step is exact below it.
    m = STAND
    p = m.preset()
    q0, _, x0 = runs.nominal(m, p)
    n = m.n_independent
    qi, vi = q0[:n] + np.array([0.02, 0.01]), np.array([0.05, -0.1])
    law = ReplayedInputs(np.tile([[2.0]], (41, 1)), 0.005)
    kw = dict(duration=0.2, sample_period=0.005, step=6.25e-5,
              scheme=runs.scheme_for(m, "redundant", p, 6.25e-5), law=law)

    def run(theta0):
        q = qi.copy()
        q[1] = theta0
        return runs.simulate_reduced(m, "redundant", p,
                                     runs.assemble(m, p, q[None], vi[None], x0[None]), **kw).z
    z0 = runs.assemble(m, p, qi[None], vi[None], x0[None])
    e = np.zeros(z0.shape[1])
    e[1] = 1.0                  # theta, the second independent coordinate
    S = runs.sensitivities(m, "redundant", p, z0, {}, initial={"theta": e}, **kw)["theta"]
    gaps = []
    for delta in (4e-3, 2e-3):
        central = (run(qi[1] + delta) - run(qi[1] - delta)) / (2 * delta)
        gaps.append(np.abs(central - S).max())
    assert 3.6 < gaps[0] / gaps[1] < 4.4, gaps
