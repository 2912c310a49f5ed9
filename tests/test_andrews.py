"""Andrews' squeezing mechanism: the engine against the published problem, MuJoCo
against the engine, and the CLI on a second mechanism.

The independent references are in tests/references/andrews.py: the CWI/Bari Test
Set for IVP Solvers' own printed equations (mass matrix, forces, constraint
Jacobian: not used by the engine, which derives its equations from T, Pi, F, Q
in reduced_model/mechanisms/andrews.py), its consistent initial values, its published
reference solution at t = 0.03 (PSIDE, Cray C90) and an independent
high-precision solution (Gragg-Bulirsch-Stoer extrapolation in mpmath at 50
digits) which shows the published one is good to ~9.6 digits in positions only.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from references import andrews as R
from helpers.cli import run_cli
from harness import runs as mr
from harness.forms import columns_of, numeric_model
from harness.mechanisms import get_mechanism
from harness.plant import MujocoSetup, mujoco_model, simulate_mujoco

MECH = get_mechanism("andrews")
PARAMS = MECH.preset()
P = MECH.model.parameter_vector(PARAMS)


@pytest.fixture(scope="module")
def nm():
    return numeric_model(MECH)


@pytest.fixture(scope="module")
def z0():
    q0, v0, _ = MECH.nominal_state(PARAMS)
    return mr.assemble(MECH, PARAMS, q0[None, :1], v0[None, :1])


def _random_states(n=40, seed=3):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 7))
    v = rng.uniform(-1500, 1500, (n, 7))
    return q, v


def test_parameters_are_the_test_sets():
    assert PARAMS.as_dict() == pytest.approx(R.PARAMETERS, rel=0, abs=0)


def test_engine_equations_equal_the_published_ones(nm):
    """M, h, F and F_q derived from T, Pi, F, Q equal the test set's printed m, ff, g, gp
    at arbitrary states (not only on the manifold): round-off only, ~1e-15 relative."""
    q, v = _random_states()
    M = nm.full_mass(q, P)
    h = nm.full_forcing(q, v, np.zeros((len(q), 0)), np.zeros((len(q), 0)), P)
    for k in range(len(q)):
        Mr = R.mass_matrix(q[k])
        assert np.abs(M[k] - Mr).max() <= 1e-14 * np.abs(Mr).max()
        fr = R.forcing(q[k], v[k])
        # ff has velocity^2 terms up to ~1e4 N m and the spring's c0 (L - l0) ~ 1e2.
        assert np.abs(h[k] - fr).max() <= 1e-13 * max(1.0, np.abs(fr).max())
        assert np.abs(nm.constraints(q[k:k + 1], P)[0] - R.constraints(q[k])).max() <= 1e-16
        assert np.abs(nm.constraint_jacobian(q[k:k + 1], P)[0]
                      - R.constraint_jacobian(q[k])).max() <= 1e-16


def test_kernels_equal_the_numpy_path(nm):
    """The squeezer's right-hand sides (projected Shulgin form: B solved per row with
    pivoting in 6x6 blocks; the multiplier form's 7x7 and 6x6 eliminations), kernels
    against the NumPy path at arbitrary states: bit for bit (one program,
    reduced_model.rhs_program; the expressions use only + - * /, sin and cos)."""
    from reduced_model.fast_kernels import kernels_for
    kernels = kernels_for(nm.system, nm.state_order)
    if kernels is None:
        pytest.skip("numba is not importable: there is no kernel path to compare")
    q, v = _random_states(200, seed=4)
    z = np.concatenate([q, v[:, :1]], axis=1)
    u = np.zeros((len(z), 0))
    red = np.empty_like(z)
    kernels.redundant_rhs(z, u, P, red)
    zm = nm.to_multiplier_state(z, P)
    mul = np.empty_like(zm)
    kernels.multiplier_rhs(zm, u, P, mul)
    assert np.all(np.isfinite(red)) and np.all(np.isfinite(mul))
    assert np.array_equal(red, nm.redundant_rhs(z, u, P))
    assert np.array_equal(mul, nm.multiplier_rhs(zm, u, P))


def test_initial_accelerations_and_multipliers(nm, z0):
    """At the published consistent initial values the engine's Lyapunov elimination
    gives the published accelerations and multipliers (ours carry the opposite sign:
    M qdd = h + F_q^T lambda, the test set's M qdd = ff - G^T lambda)."""
    assert np.abs(z0[0, :7] - R.INITIAL[:7]).max() <= 1e-15
    acc, lam = nm.multipliers(nm.to_multiplier_state(z0, P), np.zeros((1, 0)), P)
    assert acc[0] == pytest.approx(R.INITIAL[R.ACCELERATIONS], rel=1e-12, abs=1e-9)
    assert -lam[0] == pytest.approx(R.INITIAL[R.MULTIPLIERS], rel=1e-12, abs=1e-11)


def _solution_27(nm, form, step, z0):
    tr = mr.simulate_reduced(MECH, form, PARAMS, z0, duration=0.03, sample_period=1e-3,
                             step=step)
    assert tr.failure[0] == ""           # healthy: not near singular, not drifted
    y = tr.z[0, -1]
    zm = np.concatenate([y[:7], y[7:8], y[8:14]])[None]
    acc, lam = nm.multipliers(zm, np.zeros((1, 0)), P)
    return np.concatenate([y, acc[0], -lam[0]])


@pytest.mark.parametrize("form, step, position_digits",
                         [("redundant", 2e-6, 13.0), ("multipliers", 5e-7, 11.0)])
def test_solution_at_003_against_the_reference(nm, z0, form, step, position_digits,
                                               record_property):
    """RK4 (order 4) on either form, at a step where its error is below 1e-12 rad:

    * against the high-precision solution: >= 13 significant digits in the positions
      for the redundant form (measured 13.4; the double-precision floor is ~13:
      rounding the parameters and initial values to double alone moves the answer by
      ~1e-13), >= 11 for the multiplier form (measured 11.4: it integrates all seven
      accelerations, and its round-off floor over 60 000 steps is ~7e-13 rad on
      gamma = 0.04), and >= 10 in the velocities (measured 11.4 and 10.35);
    * against the published reference, the test set's mixed measure over the
      positions with atol/rtol = 1 is >= 10 digits. Its relative scd cannot exceed
      9.57 for any solution: the published positions are the configuration at
      t = 0.03 + 1.0e-12 s (every position error equals velocity x 1.005e-12 s).
    """
    y = _solution_27(nm, form, step, z0)
    pos_hp = R.significant_digits(y, R.HIGH_PRECISION, components=range(7))
    vel_hp = R.significant_digits(y, R.HIGH_PRECISION, components=range(7, 14))
    pos_pub = R.mixed_significant_digits(y, R.REFERENCE, rtol=1.0, atol=1.0,
                                         components=range(7))
    vel_pub = R.mixed_significant_digits(y, R.REFERENCE, rtol=1.0, atol=1.0,
                                         components=range(7, 14))
    scd_pub = R.significant_digits(y, R.REFERENCE)
    record_property("digits", dict(pos_hp=pos_hp, vel_hp=vel_hp, pos_pub=pos_pub,
                                   vel_pub=vel_pub, scd_pub=scd_pub))
    print(f"{form}: digits vs high precision q {pos_hp:.2f} v {vel_hp:.2f}; vs published "
          f"mixed q {pos_pub:.2f} v {vel_pub:.2f}, scd {scd_pub:.2f}")
    assert pos_hp >= position_digits
    assert vel_hp >= 10.0
    assert pos_pub >= 10.0
    # What the published reference allows at most (its own timing error): 9.57.
    assert 9.4 <= scd_pub <= 9.6


def _start(z0):
    return columns_of(numeric_model(MECH), z0[:, None, :], P, False)[:, 0]


def _mujoco_error(dt, z0, model=None):
    tr = simulate_mujoco(MECH, PARAMS, _start(z0), duration=0.03, sample_period=1e-3,
                         setup=MujocoSetup(dt, "rk4"), model=model)
    assert tr.failure[0] == ""
    return np.abs(tr.z[0, -1, :7] - R.HIGH_PRECISION[:7]).max(), tr


def test_mujoco_converges_at_second_order_to_the_reference(z0):
    """RK4 with the loop closures' time constant tied to 2 dt: the soft constraint's
    error is O(dt^2), so the angles converge at order 2 (measured 1.9 and 1.94 between
    1e-5, 5e-6, 2.5e-6, 1.25e-6 s) and the bias left as dt -> 0 vanishes: the
    Richardson extrapolation of the two finest runs is 10x closer than the finest."""
    dts = (5e-6, 2.5e-6, 1.25e-6)
    errs, runs = zip(*(_mujoco_error(dt, z0) for dt in dts))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("MuJoCo errors", errs, "orders", orders)
    assert np.all(np.abs(orders - 2.0) < 0.25)
    extrap = runs[-1].z[0, -1, :7] + (runs[-1].z[0, -1, :7] - runs[-2].z[0, -1, :7]) / 3.0
    assert np.abs(extrap - R.HIGH_PRECISION[:7]).max() < 0.1 * errs[-1]
    # The finest run satisfies the loop closures to ~1e-10 m (soft constraint).
    assert runs[-1].residual.max() < 1e-9


def test_a_fixed_constraint_time_constant_leaves_a_bias(z0):
    """With solref fixed (2e-5 s) instead of 2 dt, MuJoCo's error stops shrinking: the
    soft constraint's compliance is a model error, not a discretization error (measured
    7.8e-7 rad at every dt <= 2.5e-6 s)."""
    def fixed(dt):
        model = mujoco_model(MECH, PARAMS, MujocoSetup(dt, "rk4", tie_solref=False))
        model.eq_solref[:] = [2e-5, 1.0]
        return model
    e1, _ = _mujoco_error(2.5e-6, z0, fixed(2.5e-6))
    e2, _ = _mujoco_error(1.25e-6, z0, fixed(1.25e-6))
    print("fixed solref errors", e1, e2)
    assert 5e-7 < e2 < 1.2e-6
    assert e1 / e2 < 1.2              # second order would give 4


def _harness(*args, cwd=None):
    return run_cli(*args, cwd=cwd)


def test_cli_params_round_trip_and_simulate_json(tmp_path):
    out = _harness("params", "--mechanism", "andrews", "--toml")
    assert out.returncode == 0, out.stderr
    for name in ("m1", "m7", "xa", "ya", "c0", "mom", "l0"):
        assert f"\n{name} = " in out.stdout
    toml = out.stdout.replace("mom = 0.033", "mom = 0.03")
    (tmp_path / "a.toml").write_text(toml)
    runs = {}
    for model in ("redundant", "multipliers", "mujoco"):
        res = _harness("simulate", "--mechanism", "andrews", "--model", model, "--params",
                       str(tmp_path / "a.toml"), "--duration", "0.01", "--sample", "0.001",
                       "--json")
        assert res.returncode == 0, res.stderr
        runs[model] = json.loads(res.stdout)
    d = runs["redundant"]
    assert d["params"]["mom"] == 0.03
    for name in R.COORDINATES:
        assert len(d[name]) == len(d["t"]) == 11
        assert len(d[f"{name}_dot"]) == 11
    # The three models agree to MuJoCo's error at its default step (~1e-7 rad at 0.01 s).
    for name in R.COORDINATES:
        assert np.abs(np.subtract(runs["mujoco"][name], d[name])).max() < 1e-6
        assert np.abs(np.subtract(runs["multipliers"][name], d[name])).max() < 1e-11


def test_cli_validate_and_bad_input(tmp_path):
    res = _harness("validate", "--mechanism", "andrews", "--cases", "4", "--out",
                   str(tmp_path / "run"), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 4}
    assert abs(summary["observed_order"]["median"] - 2.0) < 0.25
    for f in ("summary.json", "cases.csv", "report.md", "trajectories.png", "case_health.csv"):
        assert (tmp_path / "run" / f).exists()
    # Every mechanism's kept case re-logs on its own; a case the run did not keep is refused.
    kept = {c for ids in summary["kept_cases"].values() for c in ids}
    other = next(c for c in range(4) if c not in kept) if len(kept) < 4 else 99
    view = _harness("view", str(tmp_path / "run"), "--case", str(other), "--mechanism", "andrews")
    assert view.returncode == 2 and "--case" in view.stderr and "not a kept case" in view.stderr
    for args, argument in ((("simulate", "--ic", "gamma=1"), "--ic"),
                           (("design",), "--mechanism"),
                           (("validate", "--cases", "0"), "--cases"),
                           (("simulate", "--duration", "0.01", "--sample", "0.003"), "--duration")):
        bad = _harness(*args, "--mechanism", "andrews")
        assert bad.returncode == 2, (args, bad.stderr)
        assert argument in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    bad = _harness("simulate", "--mechanism", "nope")
    assert bad.returncode == 2 and "ballbeam, andrews" in bad.stderr
    # An unknown mechanism names the ways to register one.
    assert "entry point" in bad.stderr and "--plugin" in bad.stderr


def test_validate_logs_poses_from_mujoco_kinematics(tmp_path):
    """run.mcap / run.rrd of `validate --mechanism andrews`: every kept case and model,
    the bodies placed by MuJoCo's kinematics from each model's coordinates. Independent
    check of those poses: the three loop closures (sites P2 = P3 = P4 = P6) rebuilt from the
    logged frames and the MJCF's site offsets. The models close them to their constraint
    residual (<= 1e-9 m); rerun stores poses in float32 (6e-8 relative of ~0.15 m), so the
    bound is 1e-6 m, far below the millimetres a wrong joint mapping would open."""
    import mujoco
    import rerun.chunk as rc
    from mcap.reader import make_reader

    out = tmp_path / "run"
    res = _harness("validate", "--mechanism", "andrews", "--cases", "3", "--duration", "0.01",
                   "--out", str(out))
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    kept = sorted({c for ids in summary["kept_cases"].values() for c in ids})
    models = ("mujoco", "redundant", "multipliers")
    with open(out / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        info = reader.get_summary()
        topics = {ch.topic: info.schemas[ch.schema_id].name for ch in info.channels.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        tf_messages = sum(1 for _ in reader.iter_messages(topics=["/tf"]))
    assert topics["/tf"] == "foxglove.FrameTransforms" and topics["/scene"] == "foxglove.SceneUpdate"
    for case in kept:
        for model in models:
            assert topics[f"/case{case}/{model}/signals"] == "andrews.Signals"
    assert tf_messages == len(kept) * len(models) * 101       # 0.01 s at 1e-4 s samples
    assert metadata["status"]["status"] == "complete"
    assert json.loads(metadata["status"]["cases_written"]) == kept

    from harness.mechanisms import get_mechanism
    mech = get_mechanism("andrews")
    mj = mujoco_model(mech, mech.preset(), mech.default_plant)
    sites = {name: (mj.body(int(mj.site(name).bodyid[0])).name, mj.site(name).pos.copy())
             for name in ("P2", "P3", "P4", "P6")}
    store = rc.RrdReader(str(out / "run.rrd")).stream().collect()

    def frames(case, model, body):
        e = f"/case{case}/mechanism/{model}/{body}"
        df = store.reader(index="sim_time", contents=[e]).to_pandas()
        pos = np.stack([v[0] for v in df[f"{e}:Transform3D:translation"]]).astype(float)
        xyzw = np.stack([v[0] for v in df[f"{e}:Transform3D:quaternion"]]).astype(float)
        return pos, xyzw[:, [3, 0, 1, 2]]

    for case in kept:
        for model in models:
            world = {}
            for name, (body, local) in sites.items():
                pos, wxyz = frames(case, model, body)
                assert len(pos) == 101
                rotated = np.zeros((len(pos), 3))
                for n in range(len(pos)):
                    mujoco.mju_rotVecQuat(rotated[n], local, wxyz[n] / np.linalg.norm(wxyz[n]))
                world[name] = rotated + pos
            gap = max(np.abs(world["P2"] - world[o]).max() for o in ("P3", "P4", "P6"))
            assert gap < 1e-6, (case, model, gap)
    entity = f"/case{kept[0]}/series/beta/redundant"
    assert len(store.reader(index="sim_time", contents=[entity]).to_pandas()) == 101


def test_view_picks_the_latest_run_of_the_mechanism(tmp_path):
    """`harness view [--mechanism NAME]` without RUN: the newest finished run of that
    mechanism, whatever other mechanisms ran later (Ball-and-Beam runs carry no key)."""
    import os

    from harness.view import latest_run
    from reduced_model.errors import ArgumentError
    for k, (name, mech) in enumerate((("bb-old", None), ("andrews-1", "andrews"),
                                      ("bb-new", None))):
        d = tmp_path / name
        d.mkdir()
        (d / "summary.json").write_text(json.dumps({"mechanism": mech} if mech else {}))
        (d / "run.rrd").write_bytes(b"")
        os.utime(d / "run.rrd", (1000 + k, 1000 + k))
    assert latest_run(tmp_path).name == "bb-new"
    assert latest_run(tmp_path, "andrews").name == "andrews-1"
    with pytest.raises(ArgumentError, match="no finished toy run .* --mechanism toy"):
        latest_run(tmp_path, "toy")
