"""Output feedback: observability per sensor set, observers, MuJoCo's sensors, the sweep.

References are independent of the code under test: exact rational ranks of the
observability matrix (sympy), analytic visibilities of a diagonal system, the
design's own predicted error contraction against a measured one on the
nonlinear reduced model, and MuJoCo's qpos against its sensordata.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sympy as sp

from helpers.cli import run_cli
from harness import control as hc
from harness import runs
from harness.forms import columns_of, numeric_model
from harness.mechanisms import get_mechanism
from reduced_model.mechanisms import ballbeam as bb
from reduced_model.estimation import SensorModel, SensorModelError
from reduced_model.observability import SEEN_TOL, observability
from reduced_model.observer import UnobservableError, check_sensors, sensor_table

PARAMS = bb.get_preset("quanser")
ENCODER = 2 * math.pi / 4096
STAND = get_mechanism("ballbeam")
#: The controlled states' columns in the reported state (r, theta, alpha, r_dot, theta_dot,
#: alpha_dot, i): r, r_dot, theta, theta_dot, i.
CONTROLLED = [0, 3, 1, 4, 6]


@pytest.fixture(scope="module")
def zero_design():
    return hc.design(STAND, PARAMS)


def _start(d, offsets):
    """Redundant-form states at the equilibrium plus offsets of (r, r_dot, theta,
    theta_dot, i)."""
    x = np.array([d.point["r"], 0.0, d.point["theta"], 0.0, d.point["i"]]) + offsets
    return runs.assemble(STAND, PARAMS, x[:, [0, 2]], x[:, [1, 3]], x[:, [4]])


def _exact_rank(P_, C):
    """Rank over the rationals of [C; C P; ...; C P^(n-1)] with the given float entries."""
    rows = [C]
    for _ in range(P_.shape[0] - 1):
        rows.append(rows[-1] @ P_)
    O = np.vstack(rows)
    return sp.Matrix([[sp.Rational(float(v)) for v in row] for row in O]).rank()


def test_a_repeated_eigenvalue_needs_its_whole_eigenspace_seen():
    # P = diag(-1, -1, 2): the eigenspace of -1 is a plane; one sensor row sees only one
    # direction of it (PBH rank 2 < 3), two independent rows see all of it.
    P_ = np.diag([-1.0, -1.0, 2.0])
    one = observability(P_, np.array([[1.0, 1.0, 1.0]]), [1, 1, 1])
    assert not one.observable and one.detectable
    assert [m.visibility for m in one.modes if m.eigenvalue.real < 0] == [0.0, 0.0]
    two = observability(P_, np.array([[1.0, 0, 1.0], [0, 1.0, 0]]), [1, 1, 1])
    assert two.observable
    np.testing.assert_allclose([m.visibility for m in two.modes], [math.sqrt(0.5)] * 3,
                               rtol=1e-12)


def test_visibility_of_a_diagonal_system_is_the_sensor_selection():
    # Diagonal P, unit scale: mode k is e_k, so a sensor of state j sees mode j with
    # visibility 1 and the others with 0. Mode 2 (unstable) unseen -> not detectable.
    P_ = np.diag([-3.0, -1.0, 2.0])
    res = observability(P_, np.array([[1.0, 0, 0], [0, 1.0, 0]]), [1, 1, 1], ("a", "b"))
    vis = {round(m.eigenvalue.real): m.visibility for m in res.modes}
    assert vis[-3] == pytest.approx(1.0, abs=1e-14)
    assert vis[-1] == pytest.approx(1.0, abs=1e-14)
    assert vis[2] < 1e-30          # exactly zero up to the 50-digit arithmetic
    assert not res.observable and not res.detectable
    res = observability(P_, np.array([[0, 1.0, 1.0]]), [1, 1, 1])
    assert not res.observable and res.detectable       # the unseen mode -3 is stable


def test_stand_subsets_agree_with_the_exact_rank_and_the_stiff_pole(zero_design):
    des = zero_design.linear
    sensor_rows = hc.sensor_rows(STAND, zero_design)
    table = sensor_table(des, sensor_rows, ("r", "theta", "alpha", "i"))
    trans = des.transformed
    rows = sensor_rows.rows
    BRYSON_TOLERANCES = zero_design.tolerances
    by_set = {r.sensors: r for r in table["results"]}
    assert len(by_set) == 15
    for sensors, res in by_set.items():
        # Double-precision and 50-digit eigenvectors give the same visibilities: the
        # tiny ones are real couplings, not round-off (within 1 %; cond(V) <= 1e3).
        for m in res.modes:
            assert m.visibility_double == pytest.approx(m.visibility, rel=1e-2, abs=1e-15)
    # A reference with a known answer on the stand's own P: a sensor reading the left
    # eigenvector u_j of mode j sees mode j and no other (u_j^T v_k = 0 for k != j), so
    # the test must find exactly one seen mode, whichever j.
    lam, U = np.linalg.eig(trans.P.T)
    for j in range(5):
        if abs(lam[j].imag) > 0:
            continue                      # a complex row is no real sensor
        res = observability(trans.P, U[:, j].real[None, :], BRYSON_TOLERANCES)
        seen = [abs(m.eigenvalue - lam[j]) < 1e-6 * max(1, abs(lam[j])) for m in res.modes
                if m.seen]
        assert seen == [True], (j, [m.visibility for m in res.modes])
    # r alone: the armature pole is seen only five integrations down the chain
    # (i -> theta_dot -> theta -> r_dot -> r): visibility ~5e-13 < SEEN_TOL, so not
    # observable in double precision, yet detectable (that pole is stable). A floating
    # rank of the Kalman matrix could not tell this apart: the exact one is full.
    r_only = by_set[("r",)]
    assert r_only.margin < SEEN_TOL and not r_only.observable and r_only.detectable
    assert _exact_rank(trans.P, np.array([rows["r"]])) == 5
    assert by_set[("theta",)].observable and by_set[("r", "theta")].observable
    assert table["minimal"] == [["theta"], ["alpha"], ["i"]]
    with pytest.raises(UnobservableError, match="sensors=r: .*not observable"):
        check_sensors(des, sensor_rows, ("r",))


@pytest.mark.parametrize("delay", [
    0.0,
    # Three periods late: the correction is carried forward through the stored one-period
    # maps, so the error contracts at the same rate (only its constant grows).
    0.003])
@pytest.mark.parametrize("kind, tol", [
    # The Kalman filter's error obeys the first approximation; at a 2 mm / 0.01 rad
    # offset the nonlinear terms shift the measured contraction by < 3 % of log(rate).
    ("kalman", 0.05),
    # The EKF relinearizes at its estimate: its late error obeys the linearized error
    # dynamics at the equilibrium, to the finite-difference Jacobian's accuracy.
    ("ekf", 1e-3),
])
def test_observer_converges_at_the_designed_rate(zero_design, kind, tol, delay):
    d = zero_design
    od = hc.observer_design(STAND, d, SensorModel(("r", "theta"), delay=delay), kind)
    ctl = hc.observer_law(STAND, PARAMS, d, od, [0, 1], 1.0)
    true, est = [], []

    class Recording:
        control_period = 1e-3

        def __call__(self, t, z, measured=None):
            u = ctl(t, z)
            if len(true) == int(round(t / 1e-3)):
                true.append(z[:, CONTROLLED].copy())
                est.append(ctl.estimate.copy())
            return u
    # The estimate starts at the equilibrium, the plant 2 mm / 0.01 rad away.
    z0 = _start(d, np.array([[2e-3, 0, 0, 0, 0], [0, 0, 0.01, 0, 0]]))
    runs.simulate_reduced(STAND, "redundant", PARAMS, z0, duration=1.0, sample_period=1e-3,
                          step=6.25e-5, law=Recording())
    err = np.linalg.norm((np.array(est) - np.array(true)) / d.tolerances, axis=2)
    # A sizeable error at the start (without delay the first update has already moved the
    # measured offset into the rates: 0.2 and 0.13 in tolerance units; with delay no
    # reading has arrived: the offsets themselves, 0.2 and 0.05), a thousandth of it
    # after 1 s.
    assert err[0].min() >= 0.05 * (1 - 1e-9) and err[-1].max() < 1e-3 * err[0].min()
    k = np.arange(len(err))
    for case in range(2):
        slope = np.polyfit(k[200:500], np.log(err[200:500, case]), 1)[0]
        assert slope / math.log(od.rate) == pytest.approx(1.0, abs=tol)


def test_sensor_model_validation():
    with pytest.raises(SensorModelError, match="noise theta=-1"):
        SensorModel(("theta",), noise={"theta": -1.0})
    with pytest.raises(SensorModelError, match="quantization r=.*not among the sensors"):
        SensorModel(("theta",), quantization={"r": 1e-3})
    with pytest.raises(SensorModelError, match="delay=0.0015: must be an integer multiple"):
        SensorModel(("theta",), delay=0.0015).delay_periods(1e-3)
    # A case's noise does not depend on the batch it is drawn with.
    sm = SensorModel(("r", "theta"), noise={"r": 1e-3}, seed=3)
    assert np.array_equal(sm.noise_samples([5, 9], 10)[1], sm.noise_samples([9], 10)[0])


class _Recorder:
    """A full-state LQR that also asks the plant for its sensor readings and keeps them."""

    control_period = 1e-3

    def __init__(self, law, sensors):
        self.law = law
        self.sensors = sensors
        self.readings, self.states = [], []

    def __call__(self, t, z, measured=None):
        if len(self.states) == int(round(t / 1e-3)):
            self.readings.append(np.array(measured))
            self.states.append(np.array(z))
        return self.law(t, z)


@pytest.mark.parametrize("delay_periods", [0, 3])
def test_mujoco_sensors_read_the_true_state(zero_design, delay_periods):
    from harness.plant import MujocoSetup, simulate_mujoco
    d = zero_design
    names = ("r", "theta", "alpha", "i", "theta_dot")
    rec = _Recorder(d.law, names)
    z0 = _start(d, np.array([[0.03, 0, 0.1, 0, 0], [-0.05, 0.1, -0.2, 1.0, 0.5]]))
    start = columns_of(numeric_model(STAND), z0[:, None, :],
                       STAND.model.parameter_vector(PARAMS), False)[:, 0]
    simulate_mujoco(STAND, PARAMS, start, duration=0.05, sample_period=1e-3, law=rec,
                    setup=MujocoSetup(1.25e-4, "rk4", "current-ode",
                                      sensor_delay=delay_periods * 1e-3))
    y = np.array(rec.readings)                    # periods x cases x sensors
    z = np.array(rec.states)
    cols = [0, 1, 2, 6, 4]                        # r, theta, alpha, i, theta_dot in z
    d = delay_periods
    # jointpos/jointvel describe the state the controller acts on (stage=VEL after each
    # step), d periods late through MuJoCo's history buffer: equal to round-off.
    assert np.max(np.abs(y[d:] - z[:len(z) - d][:, :, cols])) <= 1e-12
    # Quantized readings of the encoder: within half a count of the true angle.
    sm = SensorModel(names, quantization={"theta": ENCODER})
    q = sm.corrupt(y[d:, 0].copy(), np.zeros((len(y) - d, len(names))))
    assert np.max(np.abs(q[:, 1] - z[:len(z) - d, 0, 1])) <= ENCODER / 2 + 1e-15


def test_validate_rejects_an_unobservable_sensor_set(tmp_path):
    out = tmp_path / "run"
    res = run_cli("validate", "--feedback", "observer", "--sensors", "r", "--cases", "2",
                  "--duration", "0.1", "--out", out)
    assert res.returncode == 2
    assert "argument --sensors: sensors=r: the controlled subsystem is not observable" in res.stderr
    assert not out.exists()
    res = run_cli("validate", "--noise", "r=1e-3", "--cases", "2", "--out", out)
    assert res.returncode == 2 and "--noise: applies to --feedback observer only" in res.stderr
    for extra, message in ((["--sensors", ""], "argument --sensors: '': distinct names"),
                           (["--quantization", "r=4096/rev"], "applies to the angles"),
                           (["--noise", "r=1e-3,r=2e-3"], "r given twice"),
                           (["--delay", "0.1", "--duration", "0.05"],
                            "shorter than the duration 0.05 s")):
        res = run_cli("validate", "--feedback", "observer", *extra, "--cases", "2", "--out", out)
        assert res.returncode == 2 and message in res.stderr, extra
    assert not out.exists()


@pytest.mark.slow     # 8 cases x 4 s on every model, twice (observer and full state): ~80 s
def test_observer_sweep_converges(tmp_path):
    """The CI sweep: LQG from r (noisy strip) and theta (4096-count encoder) on every
    model; every case converges within 4 s. Under full-state feedback 7 of the 8 do:
    one case starts near the chute's far end (the default region reaches the region
    of attraction's boundary there) and is still settling at 4 s (observed)."""
    out = tmp_path / "run"
    proc = run_cli("validate", "--feedback", "observer", "--sensors", "r,theta", "--cases", "8",
                   "--duration", "4", "--out", out, "--no-logs", "--workers", "2")
    # Quantized readings make verdicts differ, and nothing else does: two models whose
    # states differ by less than one encoder count (1.5e-3 rad) can round a reading
    # differently, and the law's response to that one count is no integration error.
    # So 5 of the 8 cases differ (exit 1), the two exact forms of the same physics
    # differ as well (7 of 8), and every discrepancy stays below one count. The counts
    # are bit-reproducible (seeded noise per case; runs row-wise, independent of the
    # chunking: test_observer_results_do_not_depend_on_chunking), measured here.
    assert proc.returncode == 1, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    pairs = summary["pairs"]
    assert pairs["mujoco~redundant"]["verdicts"] == {"consistent": 3, "differs": 5}
    assert pairs["redundant~multipliers"]["verdicts"] == {"consistent": 1, "differs": 7}
    for pair in ("mujoco~redundant", "mujoco~multipliers", "redundant~multipliers"):
        assert pairs[pair]["theta"]["max_raw"] < ENCODER, pair
    assert "two runs whose states differ by less than one count can round a reading " \
        "differently" in (out / "report.md").read_text()
    for name, o in summary["outcomes"].items():
        assert o["counts"] == {"converged": 8}, name
    fb = summary["output_feedback"]
    assert fb["sensors"] == ["r", "theta"] and fb["observer"] == "kalman"
    assert fb["sensor_model"]["quantization"]["theta"] == pytest.approx(ENCODER)
    for name, row in fb["models"].items():
        assert row["observer"]["roa_share"] == 1.0 and row["state"]["roa_share"] >= 7 / 8
        # Estimating from noisy, quantized readings costs more than reading the state.
        assert row["median_lq_cost_ratio"] > 1.0
    assert "## Output feedback" in (out / "report.md").read_text()
    assert (out / "output_feedback.png").stat().st_size > 10_000


@pytest.mark.parametrize("observer", ["kalman", pytest.param("ekf", marks=pytest.mark.slow)])
def test_observer_results_do_not_depend_on_chunking(observer):
    from harness.pipeline.config import SweepConfig
    from harness.studies.validate import run_validation
    sm = SensorModel(("r", "theta"), noise={"r": 5e-4}, quantization={"theta": ENCODER},
                     delay=2e-3, seed=4)
    results = [run_validation(SweepConfig(mechanism=STAND, params=PARAMS, params_label="quanser",
                                          cases=4, duration=0.5, models=("mujoco", "redundant"),
                                          feedback="observer", sensor_model=sm,
                                          observer=observer, chunk_size=size))
               for size in (4, 1)]
    a, b = results
    cols_a, cols_b = (r.pairs["mujoco~redundant"].columns() for r in (a, b))
    for key in cols_a:
        va, vb = cols_a[key], cols_b[key]
        assert np.array_equal(va, vb) if va.dtype == object else np.array_equal(va, vb,
                                                                              equal_nan=True)
    for name in a.performance:
        assert np.array_equal(a.performance[name]["observer"].lq_cost,
                              b.performance[name]["observer"].lq_cost)


def test_simulate_with_output_feedback_reports_the_estimate():
    """`harness simulate --feedback observer`: the same LQG run on MuJoCo and the redundant
    model (same noise stream), the estimate alongside the state."""
    results = {}
    for model in ("redundant", "mujoco"):
        proc = run_cli("simulate", "--model", model, "--ic", "r=0.25,theta=0.05,i=0",
                       "--duration", "1", "--feedback", "observer", "--sensors", "r,theta",
                       "--delay", "0.002", "--json")
        assert proc.returncode == 0, proc.stderr
        results[model] = json.loads(proc.stdout)
    for d in results.values():
        # Keys are added, never renamed: the old short names stay beside the state table's.
        assert set(d["estimate"]) >= {"r", "rdot", "theta", "thetadot", "i"}
        r, est = np.array(d["r"]), np.array(d["estimate"]["r"])
        assert len(est) == len(r) == 101
        # The estimate starts at the set point (3.7 cm off) and closes on the ball: within
        # the strip's noise (0.5 mm) after 1 s (94 ms error time constant).
        assert abs(est[0] - r[0]) > 0.03 and abs(est[-1] - r[-1]) < 5e-4
    # Same physics, same readings: MuJoCo and the redundant model agree to MuJoCo's error
    # at its default step (~1e-8 m here) unless a quantized reading rounds differently
    # (one encoder count, 1.5e-3 rad, moves the ball by ~1e-5 m within a second).
    assert np.abs(np.subtract(results["mujoco"]["r"], results["redundant"]["r"])).max() < 1e-4
