"""Equilibria, first approximation, Aizerman-Gantmacher, controllability and LQR."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from helpers import stand as sh
from helpers.cli import run_cli as harness
from harness import control as hc
from harness.mechanisms import get_mechanism
from harness.mechanisms.ballbeam import TOLERANCES, VOLTAGE_TOLERANCE
from reduced_model.linear_design import controllability
from reduced_model.mechanisms import ballbeam as bb
from reduced_model.mechanisms.ballbeam import PRESETS, run_audit

EQUILIBRIA = bb.EQUILIBRIA
MASSIVE = PRESETS["quanser"].replace(beam_mass=0.05, lever_mass=0.02)
CASES = [(name, kind) for name in sorted(PRESETS) for kind in EQUILIBRIA]
STAND = get_mechanism("ballbeam")


def design(params, kind="zero", r0=None):
    """(equilibrium values by name, LinearDesign) of the stand's designed controller."""
    d = hc.design(STAND, params, {"equilibrium": kind, "r0": r0})
    return d.point, d.linear


def paper_state(point):
    return np.array([point["r"], 0.0, point["theta"], 0.0, point["i"], point["alpha"]])


@pytest.mark.parametrize("kind", EQUILIBRIA)
def test_equilibrium_current_by_virtual_work(kind):
    """k2 i0 dtheta = dPi: the chute's load through b = d alpha/d theta, plus the lever's weight."""
    p = MASSIVE
    r0 = 0.3
    eq, _ = design(p, kind, r0)
    theta = 0.0 if kind == "zero" else 2 * np.arcsin(p.l / np.hypot(p.l, p.d))
    assert eq["theta"] == pytest.approx(theta, abs=1e-12)
    assert eq["alpha"] == 0.0
    b = float(bb.dependent_velocity_coefficient(p, theta, 0.0))   # from (1) directly
    dPi_dalpha = p.g * (p.m * r0 + (p.beam_mass + p.lever_mass) * p.L / 2)
    dPi_dtheta = p.lever_mass * p.g * p.d * np.cos(theta) / 2
    i0 = (dPi_dalpha * b + dPi_dtheta) / p.k2
    assert eq["i"] == pytest.approx(i0, rel=1e-12)
    assert eq["e"] == pytest.approx(p.Ra * i0, rel=1e-12)   # no back-EMF at rest
    if kind == "zero":
        assert b == pytest.approx(p.d / p.L, rel=1e-14)


def _fd_jacobian(model, z0, u0):
    """Central differences, Richardson-extrapolated (error O(h^4)), per-state steps."""
    scale = np.array([0.1, 0.1, 0.1, 1.0, 0.1, 0.01])
    def column(k, h):
        zp, zm = z0.copy(), z0.copy()
        zp[0, k] += h
        zm[0, k] -= h
        return (model.rhs(zp, u0) - model.rhs(zm, u0))[0] / (2 * h)
    A = np.column_stack([(4 * column(k, scale[k] * 5e-4) - column(k, scale[k] * 1e-3)) / 3
                         for k in range(6)])
    du = 1e-3
    B = (model.rhs(z0, u0 + du) - model.rhs(z0, u0 - du))[0] / (2 * du)
    return A, B[:, None]


@pytest.mark.parametrize("name,kind", CASES)
def test_first_approximation_matches_finite_differences(name, kind):
    p = PRESETS[name].replace(beam_mass=0.05, lever_mass=0.02)
    eq, des = design(p, kind)
    model = sh.runner("redundant", p)
    A_fd, B_fd = _fd_jacobian(model, paper_state(eq)[None, :], np.array([[eq["e"]]]))
    A, B = des.linearization.A, des.linearization.B
    # The rhs is smooth: the extrapolated FD error is ~1e-9 of each column's
    # magnitude (roundoff eps/h with h ~ 1e-4); columns span 1e-2..1e4.
    for k in range(6):
        col_scale = max(np.abs(A[:, k]).max(), 1.0)
        np.testing.assert_allclose(A_fd[:, k], A[:, k], rtol=0, atol=1e-7 * col_scale)
    np.testing.assert_allclose(B_fd, B, rtol=1e-9)
    # x6 = alpha: its rate is b* theta_dot; at zero b* = d/L.
    if kind == "zero":
        assert A[5, 3] == pytest.approx(p.d / p.L, rel=1e-12)


@pytest.mark.parametrize("name,kind", CASES)
def test_aizerman_gantmacher_isolates_critical_variable(name, kind):
    p = PRESETS[name]
    eq, des = design(p, kind)
    t = des.transformed
    assert t.critical_rows_zero
    np.testing.assert_allclose(t.A_tilde[5], 0.0, atol=1e-12 * np.abs(t.A_tilde).max())
    assert t.b_star[0, 0] == 0.0 and t.b_star[0, 1] == pytest.approx(des.linearization.A[5, 3], rel=1e-14)
    # The spectrum of A is that of P plus the zero of f (similarity transform).
    spectrum = np.sort_complex(np.append(np.linalg.eigvals(t.P), 0.0))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(des.linearization.A)), spectrum,
                               rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("name,kind", CASES)
def test_controllability_and_lqr_against_python_control(name, kind):
    p = PRESETS[name]
    q = 1 / np.square([TOLERANCES[k] for k in ("r", "r_dot", "theta", "theta_dot", "i")])
    r = 1 / VOLTAGE_TOLERANCE**2
    eq, des = design(p, kind)
    t = des.transformed
    assert des.controllability.controllable and des.controllability.rank == 5
    K_ref, S_ref, _ = control.lqr(t.P, t.Q, np.diag(q), np.array([[r]]))
    # Both solve the same CARE with Schur methods; K spans 0.3..150, agree to 1e-8.
    np.testing.assert_allclose(des.K, K_ref, rtol=1e-8)
    eig = des.closed_loop_eigenvalues
    scale = np.abs(eig).max()
    near_zero = np.abs(eig) < 1e-10 * scale
    assert near_zero.sum() == 1                      # the critical variable f
    assert np.all(eig[~near_zero].real < 0)


def test_controllability_detects_a_disconnected_motor():
    """With k2 -> 0 the current no longer moves the mechanics: PBH must say so."""
    eq, des = design(PRESETS["quanser"], "zero")
    P = des.transformed.P.copy()
    P[3, 4] = 0.0                   # torque k2 i / J removed
    verdict = controllability(P, des.transformed.Q)
    assert not verdict.controllable and verdict.rank < 5


def test_lqr_controller_acts_on_controlled_states_with_limit():
    p = PRESETS["quanser"]
    d = hc.design(STAND, p)
    eq = d.point
    z = np.tile([eq["r"], eq["theta"], eq["alpha"], 0.0, 0.0, 0.0, eq["i"]], (3, 1))
    z[1, 2] += 0.3                  # alpha does not enter the law
    z[1, 5] += 0.3                  # nor alpha_dot
    z[2, 0] += 0.2                  # a large ball offset saturates the voltage
    e = d.law(0.0, z)[:, 0]
    assert e[0] == pytest.approx(eq["e"], rel=1e-14) and e[1] == e[0]
    assert abs(e[2]) == p.voltage_limit


def test_design_json_and_errors(tmp_path):
    res = harness("design", "--json", "--equilibrium", "upper", "--preset", "michigan")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    for key in ("equilibrium", "A", "B", "P", "Q", "controllable", "rank", "K", "eigenvalues",
                "dimensions"):
        assert key in d
    # Keys are added, never renamed: the old ones keep their values.
    assert {k: d["dimensions"][k] for k in ("multipliers", "redundant", "multipliers_with_motor",
                                            "redundant_with_motor")} == {
        "multipliers": 7, "redundant": 5, "multipliers_with_motor": 8, "redundant_with_motor": 6}
    assert d["b_star"] == pytest.approx(d["b_star_matrix"][0][1])   # d alpha / d theta
    assert np.array(d["A"]).shape == (6, 6) and np.array(d["P"]).shape == (5, 5)
    for args, arg in ((("--preset", "nope"), "--preset"), (("--r0", "0.9"), "--r0"),
                      (("--q", "1,2"), "--q"), (("--r", "-1"), "--r")):
        res = harness("design", *args)
        assert res.returncode == 2 and arg in res.stderr and res.stdout == ""
    weak = tmp_path / "weak.toml"
    weak.write_text('preset = "quanser"\nvoltage_limit = 0.01\n')
    res = harness("design", "--params", str(weak))
    assert res.returncode == 2 and "voltage_limit" in res.stderr


def test_lqr_weights_from_parameter_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('preset = "quanser"\n[lqr]\nq = [100, 1, 1, 0.01, 0.1]\nr = 0.5\n')
    d = json.loads(harness("design", "--json", "--params", str(f)).stdout)
    assert d["weights"] == {"q": [100, 1, 1, 0.01, 0.1], "r": 0.5}
    d2 = json.loads(harness("design", "--json", "--params", str(f), "--r", "2").stdout)
    assert d2["weights"]["r"] == 2.0 and d2["K"] != d["K"]


def test_audit_verdicts():
    rows = {row["formula"]: row for row in run_audit(PRESETS["quanser"])}
    # Derived independently above: i0, theta* and the rank hold as printed; the
    # dependent velocity (11) has two sign errors, e0 a spurious 1/k1, and (16)
    # flips the signs of the damping and torque terms (relative difference 2).
    assert {k for k, r in rows.items() if r["verdict"] == "agrees"} == {"(15) i0", "(20)", "theta*"}
    assert rows["(16)"]["max_relative_difference"] == pytest.approx(2.0)
    assert rows["(11)"]["max_relative_difference"] > 1e-3
    res = harness("audit", "--json")
    assert res.returncode == 0 and len(json.loads(res.stdout)["rows"]) == len(rows)
