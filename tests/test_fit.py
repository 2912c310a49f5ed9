"""`harness fit`: the reduced model's parameters and start state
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
from helpers.cli import run_cli

from harness import parameters, runs
from harness.forms import scheme_for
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
    from harness.recorded import Recording
    from harness.studies.fit import fit
    covered = {"m": 0, "Ra": 0}
    draws = 100
    z = []
    for k in range(draws):
        rng = np.random.default_rng([2026, k])
        measured = {c: cols[c] + sigma[c] * rng.standard_normal(len(v)) for c in cols}
        rec = Recording(f"draw {k}", v[:, 0], measured, v[:, [header.index("e")]])
        res = fit(STAND, p0, rec, ["m", "Ra"], noise=sigma)
        assert res.converged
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
    from harness.recorded import Recording
    from harness.studies.fit import fit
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
