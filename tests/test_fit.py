"""`harness fit`: the reduced model's parameters and start state
from a recorded trajectory, with standard errors, correlations and identifiability.

The records are MuJoCo's: the stand's accurate plant (RK4 at 1e-4 s, the armature-current
callback) under the LQR, with a parameter set perturbed from the preset the fit starts
from, sampled at the control period so that replaying the recorded inputs is exact. The
truth is therefore the perturbed set, known independently of the fit; MuJoCo's own error
against the exact model (1e-9 rad, tests/test_validate.py) is far below the sensors'. On a
clean record it is all the residual, smooth in time, and a bias of the estimates: there the
standard errors take a floor from the same motion recorded at half the step (Richardson)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from helpers.cli import run_cli

from harness import parameters, runs
from harness.forms import scheme_for
from harness.mechanisms import get_mechanism
from harness.perturb import parse_perturbation
from harness.recorded import Recording, ReplayedInputs, read_recording
from harness.studies import fit_uncertainty as fu
from harness.studies.fit import Companion, fit, fit_step, initial_names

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


def _mujoco_records(d, truth, dts):
    """MuJoCo's run of the stand at `truth` (1 s from r = 0.3 m, theta = 0.02 rad, under
    the LQR, sampled at the 1 ms control period), clean, at each timestep of `dts` (None:
    the plant's): d/clean<tag>.csv."""
    (d / "truth.toml").write_text(parameters.to_toml(STAND, truth))
    for tag, dt in dts.items():
        res = run_cli("simulate", "--model", "mujoco", "--params", d / "truth.toml",
                      "--ic", "r=0.3,theta=0.02", "--sample", "0.001", "--duration", "1",
                      "--csv", d / f"clean{tag}.csv", *([] if dt is None else ["--dt", dt]))
        assert res.returncode == 0, res.stderr


#: The plant's MuJoCo timestep (RK4 with the current callback; 2.785 La/Ra is its limit).
DT = STAND.default_plant.dt


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """MuJoCo's run of the perturbed stand (1 s, sampled at the 1 ms control period),
    clean and through the sensors (r + N(0, 0.5 mm), theta quantized to 4096 counts); and
    clean at half the timestep (clean_half.csv: the companion of a Richardson estimate)."""
    d = tmp_path_factory.mktemp("fit")
    p0 = STAND.preset()
    truth = parse_perturbation(TRUTH, p0).apply(p0)
    _mujoco_records(d, truth, {"": None, "_half": DT / 2})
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
    # ...so the standard errors are the Fisher information's alone: nothing widened, no
    # floor (none asked for), std the white one exactly.
    assert doc["std_method"] == "fisher" and doc["widened_columns"] == []
    for e in doc["estimates"].values():
        assert e["std"] == e["std_white"] == e["std_correlated"]
        assert e["systematic_floor"] is None and e["systematic_shift"] is None
    assert doc["systematic"] is None
    assert doc["initial_state"]["i(0)"]["held"] is True
    for f in ("fit.json", "fit.md", "fit.png"):
        assert (d / "fit_sensors" / f).stat().st_size > 0


@pytest.mark.slow      # a full fit on a clean record, 9-15 s
def test_clean_record_leaves_mujocos_own_error_and_says_the_residuals_are_not_white(records):
    d, p0, truth = records
    # The companion: the same motion at half MuJoCo's step (validate's finer level).
    res = run_cli("fit", "--data", d / "clean.csv", "--parameters", "m,Ra",
                  "--richardson", d / "clean_half.csv", "--out", d / "fit_clean", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    for name in ("m", "Ra"):
        # MuJoCo's discrepancy from the exact model is ~1e-9 rad on motions of ~0.5 rad;
        # what it moves the estimates by is of that relative order (1e-7 measured), far
        # below 1e-5.
        rel = doc["estimates"][name]["value"] / getattr(truth, name) - 1
        assert abs(rel) < 1e-5, (name, rel)
    # With no sensor noise the residual is MuJoCo's own error, smooth in time: the fit
    # says so, and counts those columns as fewer independent samples.
    assert "r" in doc["correlated_residuals"] and "r" in doc["widened_columns"]
    assert "not white" in res.stderr
    assert doc["std_method"] == "effective-sample-size+richardson-floor"
    m = doc["estimates"]["m"]
    err = m["value"] - truth.m
    # The Fisher std alone (the fit's std before the floor) misses m's error by ~130 of
    # itself (measured 126): MuJoCo's step error is a bias, not independent noise...
    assert abs(err) > 30 * m["std_white"], m
    # ...which the effective sample size widens (x7.5 measured) but cannot cover: a bias
    # shows in no residual (the fit absorbs its component along J).
    assert m["std_white"] < m["std_correlated"] < abs(err) / 3, m
    # The floor: Richardson's estimate of the record's error pushed through (J^T J)^-1 J^T
    # is the shift it causes. The record's error converges at order 2 in r, theta, alpha
    # (ratios 3.9..4.2 per halving against 2^2) and the finer run's is a quarter of it,
    # so the estimate is the error to a few % (0.98 of m's measured); 20 % leaves room.
    assert m["systematic_shift"] == pytest.approx(err, rel=0.2), m
    for name, e in doc["estimates"].items():
        true = getattr(truth, name)
        assert abs(e["value"] - true) < 3 * e["std"], (name, e, true)
        assert e["std"] == pytest.approx(math.hypot(e["std_correlated"],
                                                    e["systematic_floor"]), rel=1e-9)
    # Were the estimate of the record's error exact on this noise-free record, its part
    # the fit cannot absorb would be the residual itself: 1 in the second-order columns
    # (0.98..1.01 measured; 4/3 where the record's error is pre-asymptotic, the current).
    ratio = doc["systematic"]["residual_ratio"]
    assert all(0.9 < ratio[c] < 1.1 for c in ("r", "theta", "alpha", "r_dot")), ratio
    assert doc["systematic"]["inputs_corrected"] is True    # the LQR fed back other errors
    assert "Systematic floor" in (d / "fit_clean" / "fit.md").read_text()


def _exact(truth, rec, inputs):
    """The exact (redundant) model's motion at `truth` from `rec`'s first sample under
    `inputs` held over each sample, at the fit's step: columns of rec x samples."""
    n = STAND.n_independent
    z = np.array([rec.measured[v][0] for v in initial_names(STAND)])
    z0 = runs.assemble(STAND, truth, z[None, :n], z[None, n:2 * n], z[None, 2 * n:])
    step = fit_step(STAND, rec.period, None)
    tr = runs.simulate_reduced(STAND, "redundant", truth, z0, duration=rec.duration,
                               sample_period=rec.period, step=step,
                               scheme=scheme_for(STAND, "redundant", truth, step),
                               law=ReplayedInputs(inputs, rec.period))
    return np.stack([tr.z[0][:, STAND.column[c]] for c in rec.measured])


def test_richardson_estimate_is_the_records_own_error(records):
    # The floor's input, checked against the error itself: the record minus the exact
    # model at the truth (known here) under the record's inputs (its own error is 1e-11).
    d, p0, truth = records
    rec = read_recording(d / "clean.csv", STAND)
    half = read_recording(d / "clean_half.csv", STAND)
    y = np.stack(list(rec.measured.values()))
    yc = np.stack([half.measured[c] for c in rec.measured])
    x, xc = _exact(truth, rec, rec.inputs), _exact(truth, rec, half.inputs)
    b = y - x
    companion = Companion(half, 0.5, 2.0)
    est = fu.record_error(y, yc - (xc - x), companion)
    gap = {c: np.abs(est[k] - b[k]).max() / np.abs(b[k]).max()
           for k, c in enumerate(rec.measured)}
    # Second order and asymptotic in r, r_dot, alpha: the estimate is the error (0.1..3 %
    # measured). theta's own error (2e-9 rad) is 1 % of the runs' difference under their
    # closed loops, so it rests on the input correction (7 % measured).
    assert max(gap["r"], gap["r_dot"], gap["alpha"]) < 0.05, gap
    assert gap["theta"] < 0.25, gap
    # Elsewhere the finer run's error is below a quarter of the record's (a pre-asymptotic
    # current, first-order rates): the estimate 4/3 (b - b_half) then lies within
    # [2/3, 4/3] of b for any order >= 1, never below two thirds of the error.
    assert all(v < 1 / 3 + 0.03 for v in gap.values()), gap
    # Without the input correction the closed-loop runs' difference is not the step error
    # (the LQR fed the two runs' errors back differently): 60 times off in theta.
    raw = fu.record_error(y, yc, companion)
    k = list(rec.measured).index("theta")
    assert np.abs(raw[k] - b[k]).max() > 10 * np.abs(b[k]).max()


def test_integrated_autocorrelation_time_of_ar1_and_white_series():
    # AR(1) x_k = phi x_{k-1} + e_k has rho_k = phi^k, so tau = 1 + 2 sum phi^k =
    # (1 + phi)/(1 - phi) (9 for phi = 0.8). Sokal's windowed estimate has relative
    # standard deviation sqrt(2 (2M + 1) / N) with M ~ 5 tau: 1.4 % at N = 1e6; 5 % is
    # 3.7 of it (and the window's bias, exp(-M/tau) ~ 1e-2 of the tail, is below).
    rng = np.random.default_rng(11)
    phi, n = 0.8, 1_000_000
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / math.sqrt(1 - phi ** 2)
    for k in range(1, n):            # a loop of 1e6 float ops: ~0.3 s
        x[k] = phi * x[k - 1] + e[k]
    assert fu.integrated_time(x) == pytest.approx((1 + phi) / (1 - phi), rel=0.05)
    # Independent samples: tau = 1 (M ~ 5, relative sd 0.5 % at N = 1e6).
    assert fu.integrated_time(e) == pytest.approx(1.0, abs=0.03)
    # A smooth record-long drift counts as few samples (the clean record's residuals).
    t = np.linspace(0, 1, 1001)
    assert 1001 / fu.integrated_time(np.sin(2 * np.pi * t)) < 30
    # The significance of a lag-one autocorrelation: 4 / sqrt(N).
    assert fu.significant_lag1(0.13, 1000) and not fu.significant_lag1(0.12, 1000)


def test_the_floor_in_quadrature_keeps_the_95_percent_coverage():
    # An estimate off by a bias b (known in magnitude) plus N(0, 1): estimate +- 1.96
    # sqrt(1 + b^2) holds the truth with probability Phi(h - b) - Phi(-h - b). Its least
    # value over b is 0.95, at b = 0 (the white interval itself); a Monte Carlo count of
    # 2e5 draws agrees within 4 of its binomial standard deviations (~5e-4).
    values = [fu.quadrature_coverage(b) for b in np.linspace(0, 10, 201)]
    assert min(values) == pytest.approx(0.95, abs=1e-4) and min(values) >= 0.95 - 1e-4
    rng = np.random.default_rng(5)
    for b in (0.3, 1.0, 3.0):
        n = rng.standard_normal(200_000)
        share = np.mean(np.abs(b + n) <= 1.96 * math.hypot(1.0, b))
        p = fu.quadrature_coverage(b)
        assert abs(share - p) < 4 * math.sqrt(p * (1 - p) / n.size), (b, share, p)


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
    ("repeated member", "'m+m': a member appears twice"),
    ("too few samples", "3 samples of 1 column(s) give 3 values for 5 unknowns"),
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
    elif case == "repeated member":
        params = "m+m"
    elif case == "too few samples":      # r alone: 3 values, 1 parameter + 4 start states
        keep = [header.index(c) for c in ("t", "r", "e")]
        header, v = [header[k] for k in keep], v[:3][:, keep]
    out = tmp_path / "out"
    res = run_cli("fit", "--data", _bad(tmp_path, header, v), "--parameters", params,
                  "--out", out)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("harness fit: error")]
    assert len(lines) == 1 and fragment in lines[0], res.stderr
    assert not out.exists()


@pytest.mark.parametrize("case, fragment", [
    ("shorter", "the companion must sample the same motion at the same times"),
    ("missing column", "no column 'theta', which the record measures"),
    ("ratio 1", "--richardson-ratio: 1: the companion's step over the record's"),
    ("ratio without companion", "--richardson-ratio: 2: applies with --richardson FILE only"),
    ("unreadable", "cannot read"),
])
def test_a_bad_companion_is_one_line_with_exit_2_and_nothing_written(records, tmp_path, case,
                                                                     fragment):
    d = records[0]
    header, v = _rows(d / "clean_half.csv")
    args = ["--richardson", tmp_path / "half.csv"]
    if case == "shorter":
        v = v[:-1]
    elif case == "missing column":
        keep = [j for j, h in enumerate(header) if h != "theta"]
        header, v = [header[j] for j in keep], v[:, keep]
    elif case == "ratio 1":
        args += ["--richardson-ratio", "1"]
    elif case == "ratio without companion":
        args = ["--richardson-ratio", "2"]
    elif case == "unreadable":
        args = ["--richardson", tmp_path / "absent.csv"]
    _write(tmp_path / "half.csv", header, v)
    out = tmp_path / "out"
    res = run_cli("fit", "--data", d / "clean.csv", "--parameters", "m", *args, "--out", out)
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("harness fit: error")]
    assert res.returncode == 2 and len(lines) == 1 and fragment in lines[0], res.stderr
    assert not out.exists()


@pytest.mark.parametrize("noise, fragment", [("r=0", "'r=0': must be a finite number > 0"),
                                             ("r=x", "'r=x': 'x' is not a number > 0")])
def test_a_noise_std_must_be_positive(records, tmp_path, noise, fragment):
    # A zero standard deviation would weigh its column infinitely: refused as it is
    # parsed, with the bound the fit needs (> 0, not the >= 0 of other assignments).
    res = run_cli("fit", "--data", records[0] / "sensors.csv", "--parameters", "m",
                  "--noise", noise, "--out", tmp_path / "out")
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("harness fit: error")]
    assert res.returncode == 2 and len(lines) == 1 and fragment in lines[0], res.stderr
    assert not (tmp_path / "out").exists()


def test_mcap_options_on_a_csv_are_refused(records, tmp_path):
    res = run_cli("fit", "--data", records[0] / "sensors.csv", "--parameters", "m",
                  "--case", "1", "--out", tmp_path / "out")
    assert res.returncode == 2 and "applies to a run's MCAP only" in res.stderr
    assert not (tmp_path / "out").exists()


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
    res = run_cli("fit", "--mechanism", "fivebar", "--data", out / "run.mcap",
                  "--parameters", "m1")
    assert res.returncode == 2 and "another mechanism's" in res.stderr, res.stderr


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
              scheme=scheme_for(m, "redundant", p, 6.25e-5), law=law)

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


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """The stand with m +2 % and La -10 %, no added noise: MuJoCo at dt, dt/2 and dt/4."""
    d = tmp_path_factory.mktemp("fit_perturbed")
    p0 = STAND.preset()
    truth = parse_perturbation("m*1.02,La*0.9", p0).apply(p0)
    _mujoco_records(d, truth, {"": None, "_half": DT / 2, "_quarter": DT / 4})
    return d, p0, truth


@pytest.mark.slow
def test_a_clean_record_of_a_perturbed_stand_is_covered_by_its_floor(perturbed):
    """MuJoCo's record at dt/2 (validate's finer level) of the stand with m +2 % and La
    -10 %, fitted for m, La, Ra from the preset. The Fisher standard errors alone (the
    fit's before the floor) put the truth 104, 22 and 16 of them away (measured): MuJoCo's
    step error is a bias. With the floor from the record at dt/4 every parameter is
    within 3 std (1.0, 0.8, 1.0 measured); from the record at dt (ratio 2) too, more
    conservatively, and the fit says its estimate overstates there (the current is
    pre-asymptotic at dt). Third, the floor's push-through on the exact error itself."""
    d, p0, truth = perturbed
    names = ("m", "La", "Ra")
    docs = {}
    for label, extra in (("quarter", ["--richardson", d / "clean_quarter.csv"]),
                         ("coarse", ["--richardson", d / "clean.csv",
                                     "--richardson-ratio", "2"])):
        res = run_cli("fit", "--data", d / "clean_half.csv", "--parameters", ",".join(names),
                      *extra, "--out", d / f"fit_{label}", "--json")
        assert res.returncode == 0, res.stderr
        docs[label] = doc = json.loads(res.stdout)
        for name in names:
            e, true = doc["estimates"][name], getattr(truth, name)
            assert abs(e["value"] - true) < 3 * e["std"], (label, name, e, true)
        overstated = "the systematic floor overstates" in res.stderr
        assert overstated == (label == "coarse"), res.stderr
    est = docs["quarter"]["estimates"]
    # The white standard errors understate by far (104, 22, 16 measured)...
    assert abs(est["m"]["value"] - truth.m) > 30 * est["m"]["std_white"], est["m"]
    assert abs(est["La"]["value"] - truth.La) > 5 * est["La"]["std_white"], est["La"]
    # ...and the floor is the error m's estimate carries (0.98 measured; see the clean
    # record's test for the tolerance).
    assert est["m"]["systematic_shift"] == pytest.approx(est["m"]["value"] - truth.m,
                                                         rel=0.2)
    # The companion at dt is pre-asymptotic in the current (its error ~2000 times dt/2's):
    # the estimate's unfitted part is far above the residual there.
    assert docs["coarse"]["systematic"]["residual_ratio"]["i"] > 10
    # The push-through itself, on the exact error: a companion built so that Richardson's
    # estimate is the record's error b = record - exact model at the truth (b_half = b/4,
    # order 2) moves the estimates by exactly their error, to the linearization's
    # (b is 1e-8 of the motion) and the Levenberg-Marquardt stop's (1e-3 of std_white).
    rec = read_recording(d / "clean_half.csv", STAND)
    y = np.stack(list(rec.measured.values()))
    b = y - _exact(truth, rec, rec.inputs)
    twin = Recording("b/4", rec.t, dict(zip(rec.measured, y - 0.75 * b)), rec.inputs)
    res = fit(STAND, p0, rec, list(names), companion=Companion(twin, 0.5, 2.0))
    assert res.systematic["inputs_corrected"] is False
    for e in res.parameters:
        err = e.value - getattr(truth, e.name)
        assert e.systematic_shift == pytest.approx(err, rel=1e-2), (e, err)
        assert abs(err) < 3 * e.std


@pytest.mark.slow
def test_95_percent_intervals_cover_the_truth_in_90_to_99_percent_of_noise_draws(records):
    """100 noise draws on one MuJoCo record (0.5 s), each fitted from the preset: the
    fraction of draws whose estimate +- 1.96 std holds the truth, per parameter. theta's
    error is Gaussian here with the encoder's variance step^2/12: a quantization error is
    a fixed function of the trajectory, not a fresh draw, so it cannot be repeated."""
    d, p0, truth = records
    header, v = _rows(d / "clean.csv")
    v = v[:501]
    cols = {c: v[:, header.index(c)] for c in ("r", "theta")}
    sigma = {"r": R_NOISE, "theta": ENCODER / math.sqrt(12)}
    covered = {"m": 0, "Ra": 0}
    draws = 100
    z = []
    for k in range(draws):
        rng = np.random.default_rng([2026, k])
        measured = {c: cols[c] + sigma[c] * rng.standard_normal(len(v)) for c in cols}
        rec = Recording(f"draw {k}", v[:, 0], measured, v[:, [header.index("e")]])
        res = fit(STAND, p0, rec, ["m", "Ra"], noise=sigma)
        assert res.converged
        # White residuals: the Fisher standard errors, not widened (a false alarm of the
        # 4/sqrt(N) test would be 3e-5 per column).
        assert res.std_method == "fisher", res.widened
        for e in res.parameters:
            true = getattr(truth, e.name)
            covered[e.name] += abs(e.value - true) <= 1.96 * e.std
            z.append((e.value - true) / e.std)
    coverage = {k: c / draws for k, c in covered.items()}
    print(f"coverage of the 95 % intervals over {draws} draws: {coverage}; "
          f"std of (estimate - truth)/std {np.std(z):.3f}")
    for name, c in coverage.items():
        assert 0.90 <= c <= 0.99, (name, c)


@pytest.mark.slow
def test_comparison_with_mujocos_sysid_on_one_record(records):
    """One record, two identifications of (m, Ra) from the preset: `harness fit` (the
    exact reduced model, start state fitted) and MuJoCo's own sysid module (MuJoCo 4.2,
    `mujoco.sysid`: scipy-style least squares on finite-difference Jacobians of MuJoCo
    rollouts of the stand's MJCF with its native dcmotor, told the true start). The
    record is the accurate plant's (RK4 1.25e-4 s, current callback) with the sensors'
    noise on r and a Gaussian of the encoder's variance on theta. sysid's estimate
    carries the discretization error of the MuJoCo settings it rolls out; the table is
    printed, and what each recovers is asserted against the truth."""
    sysid = pytest.importorskip("mujoco.sysid", reason="MuJoCo's sysid module needs the "
                                "mujoco[sysid] extra (the test extra installs it)")
    if not hasattr(sysid, "optimize"):
        pytest.skip("mujoco.sysid is present but its optional dependencies are not "
                    "(pip install 'mujoco[sysid]')")
    import time

    import mujoco

    from harness.mechanisms.base import mjcf_file
    d, p0, truth = records
    header, v = _rows(d / "clean.csv")
    sigma = {"r": R_NOISE, "theta": ENCODER / math.sqrt(12)}
    rng = np.random.default_rng([2026, 0])
    y = {c: v[:, header.index(c)] + sigma[c] * rng.standard_normal(len(v)) for c in sigma}
    t, e = v[:, 0], v[:, header.index("e")]
    rows = {}
    t0 = time.perf_counter()
    res = fit(STAND, p0, Recording("draw", t, y, e[:, None]), ["m", "Ra"], noise=sigma)
    rows["harness fit (exact model, start fitted)"] = (
        {p.name: (p.value, p.std) for p in res.parameters}, time.perf_counter() - t0,
        f"{res.runs} runs")
    start = v[0]

    def identify(dt, integrator):
        spec = mujoco.MjSpec.from_file(str(mjcf_file("ballbeam")))
        if dt is not None:
            spec.option.timestep = dt
            spec.option.integrator = integrator
        for name in ("alpha", "r_dot", "theta_dot", "alpha_dot"):
            spec.delete(spec.sensor(name))
        model = spec.compile()
        zrep = np.array([start[header.index(n)] for n in STAND.state_names])
        qpos, qvel, act = STAND.plant.mujoco_state(truth, model, zrep[None])
        init = sysid.create_initial_state(model, qpos[0], qvel[0], act[0])
        h = model.opt.timestep
        ts = np.arange(int(round(t[-1] / h)) + 1) * h
        ctrl = e[np.minimum((ts / 1e-3 + 1e-9).astype(int), len(e) - 1)][:, None]
        seq = sysid.ModelSequences(
            "stand", spec, "record", init, sysid.TimeSeries(ts, ctrl),
            sysid.TimeSeries.from_names(t, np.column_stack([y["r"], y["theta"]]), model,
                                        names=["r", "theta"]))
        params = sysid.ParameterDict()
        params.add(sysid.Parameter(
            "m", nominal=p0.m, min_value=0.5 * p0.m, max_value=2 * p0.m,
            modifier=lambda s, p: setattr(s.body("ball"), "mass", float(p.value[0]))))
        params.add(sysid.Parameter(
            "Ra", nominal=p0.Ra, min_value=0.5 * p0.Ra, max_value=2 * p0.Ra,
            modifier=lambda s, p: s.actuator("motor").set_to_dcmotor(
                motorconst=[p0.k1, p0.k2], resistance=float(p.value[0]),
                inductance=[p0.La, 0.0])))
        rfn = sysid.build_residual_fn(models_sequences=[seq], sensor_weights={
            c: 1 / s for c, s in sigma.items()})
        t0 = time.perf_counter()
        opt, out = sysid.optimize(initial_params=params, residual_fn=rfn, optimizer="mujoco",
                                  verbose=False)
        wall = time.perf_counter() - t0
        r_star, _, _ = rfn(opt.as_vector(), opt)
        cov, _ = sysid.calculate_intervals(r_star, out.jac)
        std = np.sqrt(np.diag(cov))
        label = (f"mujoco.sysid, the file's settings ({model.opt.timestep:g} s implicitfast)"
                 if dt is None else f"mujoco.sysid, Euler {dt:g} s")
        rows[label] = ({n: (float(opt[n].value[0]), float(std[k]))
                        for k, n in enumerate(("m", "Ra"))}, wall, "start given")
    identify(None, None)
    identify(6.25e-5, mujoco.mjtIntegrator.mjINT_EULER)
    print("\nwhat each recovers (truth m = %.6g kg, Ra = %.6g ohm):" % (truth.m, truth.Ra))
    for label, (est, wall, note) in rows.items():
        print(f"  {label:<58} " + "  ".join(
            f"{n} {v:.6g} +- {s:.2g} ({(v / getattr(truth, n) - 1) * 100:+.3f} %, "
            f"{(v - getattr(truth, n)) / s:+.1f} std)" for n, (v, s) in est.items())
            + f"  {wall:.1f} s, {note}")
    ours = rows["harness fit (exact model, start fitted)"][0]
    for n, (v, s) in ours.items():
        assert abs(v - getattr(truth, n)) < 3 * s, (n, v, s)
    for label, (est, _, _) in rows.items():
        for n, (v, s) in est.items():
            # Every method lands within 2 % of the truth: MuJoCo's coarsest settings
            # carry ~1.5 % (their step error on the dcmotor and the soft loop).
            assert abs(v / getattr(truth, n) - 1) < 0.02, (label, n, v)
