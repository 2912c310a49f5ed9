"""The general method applied to the stand, checked against independent derivations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from references import ballbeam as ref
from helpers import stand as sh
from reduced_model.mechanisms import ballbeam as bb
from reduced_model.integrators import integrate_zoh
from reduced_model.numeric import NumericModel
from reduced_model.mechanisms.ballbeam import PRESETS

# Real beam and lever masses so that every term of T and Pi is exercised.
MASSIVE = PRESETS["quanser"].replace(beam_mass=0.05, lever_mass=0.02)


def random_states(params, count, seed):
    """States on the constraint manifold: (r, r_dot, theta, theta_dot, i, alpha)."""
    rng = np.random.default_rng(seed)
    x5 = np.column_stack([rng.uniform(0, params.L, count), rng.uniform(-1, 1, count),
                          rng.uniform(-0.6, 0.6, count), rng.uniform(-8, 8, count),
                          rng.uniform(-2, 2, count)])
    return sh.assemble(params, x5)


def alpha_on_manifold(params, theta):
    """alpha solved from (1) by bracketing root search, independent of the package's solver."""
    F = lambda a: float(bb.constraint_residual(params, theta, a))  # noqa: E731
    guess = params.d / params.L * theta
    return scipy.optimize.brentq(F, guess - 0.3, guess + 0.3, xtol=1e-16, rtol=1e-15)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_dependent_velocity_matrix_matches_finite_differences(preset):
    params = PRESETS[preset]
    nm = NumericModel(bb.stand_system("paper", "exact"), bb.STATE_SYMBOLS)
    p = bb.parameter_vector(params)
    thetas = np.linspace(-0.8, 0.8, 17)
    alphas = np.array([alpha_on_manifold(params, t) for t in thetas])
    q = np.column_stack([np.full_like(thetas, 0.2), thetas, alphas])
    B = nm.dependent_velocity_matrix(q, p)[:, 0, :]   # (d alpha/d r, d alpha/d theta)
    # Richardson-extrapolated central differences: truncation O(h^4) ~ 1e-13, and
    # roundoff ~ 1e-16 / h ~ 1e-13 relative with h = 1e-3: far below the 1e-8 asked.
    h = 1e-3
    def cd(step):
        return np.array([(alpha_on_manifold(params, t + step) - alpha_on_manifold(params, t - step))
                         / (2 * step) for t in thetas])
    fd = (4 * cd(h / 2) - cd(h)) / 3
    np.testing.assert_array_equal(B[:, 0], 0.0)  # alpha does not depend on r
    np.testing.assert_allclose(B[:, 1], fd, rtol=1e-8)


@pytest.mark.parametrize("ball", bb.BALL_SPIN_OPTIONS)
def test_shulgin_accelerations_match_minimal_lagrange_and_kane(ball):
    states = random_states(MASSIVE, 20, seed=7 if ball == "paper" else 8)
    u = np.random.default_rng(3).uniform(-10, 10, (20, 1))
    red = sh.runner("redundant", MASSIVE, ball=ball)
    mul = sh.runner("multipliers", MASSIVE, ball=ball)
    np.testing.assert_allclose(bb.constraint_residual(MASSIVE, states[:, 2], states[:, 5]), 0,
                               atol=1e-15)
    shulgin = red.rhs(states, u)[:, [1, 3]]
    multipliers = mul.rhs(mul.internal_state(states), u)[:, [1, 3]]
    minimal = np.array([ref.minimal_lagrange_accelerations(MASSIVE, z, ball) for z in states])
    kane = np.array([ref.kane_accelerations(MASSIVE, z, ball) for z in states])
    # Four derivations evaluated in float64 through different expression trees:
    # agreement to ~1e-13 relative is roundoff; 1e-10 leaves three digits of margin.
    scale = np.linalg.norm(minimal, axis=1, keepdims=True)
    for other in (shulgin, multipliers, kane):
        assert np.max(np.abs(other - minimal) / scale) < 1e-10


def test_multiplier_form_reports_constraint_reaction():
    """At a static equilibrium the multiplier carries the chute's whole load.

    With every acceleration zero, (6) for alpha reads lambda dF/dalpha = dPi/dalpha,
    and dPi/dalpha = m g r0 + m_b g L/2 + m_l g L/2 at alpha = 0 (the lever's
    centre rises by half of A's rise), dF/dalpha = 2 L (l - d sin theta) there.
    """
    from reduced_model.control import solve_equilibrium
    params = MASSIVE
    fixed, guess, _ = bb.equilibrium_conditions(params, "zero", 0.2)
    eq = solve_equilibrium(bb.stand_system("paper", "exact"), bb.parameter_vector(params),
                           fixed, guess)
    state = np.array([[eq[bb.r], 0.0, eq[bb.theta], 0.0, eq[bb.i_a], eq[bb.alpha]]])
    mul = sh.runner("multipliers", params)
    z = mul.internal_state(state)
    acc, lam = mul.numeric.multipliers(z, np.array([[eq[bb.e_v]]]), mul.p)
    np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    load = params.g * (params.m * 0.2 + (params.beam_mass + params.lever_mass) * params.L / 2)
    dF_dalpha = 2 * params.L * params.l
    np.testing.assert_allclose(lam[0] * dF_dalpha, load, rtol=1e-12)


def test_energy_is_conserved_without_damping_and_motor():
    """b0 = 0 and k1 = k2 = 0 (open motor): T + Pi is a first integral."""
    params = MASSIVE.replace(b0=0.0)
    for kind in ("redundant", "multipliers"):
        model = sh.runner(kind, params)
        model.p = model.p.copy()
        names = [s.name for s in model.system.parameters]
        model.p[names.index("k1")] = 0.0
        model.p[names.index("k2")] = 0.0
        z0 = model.internal_state(sh.assemble(params, [[0.1, 0.3, 0.3, -4.0, 0.0],
                                                       [0.3, -0.5, -0.4, 6.0, 0.0]]))
        E0 = model.energy(z0)
        res = integrate_zoh(model.rhs, model.linear, z0, sh.held(0.0), duration=0.5,
                            control_period=1e-3, substeps=4, sample_period=0.01)
        E = np.array([model.energy(res.z[:, k]) for k in range(res.z.shape[1])]).T
        scale = np.max(np.abs(E0))
        # ETDRK4 is classical RK4 on the mechanics here (no motor): at h = 0.25 ms
        # with |theta_dot| <= 7.5 rad/s, (h w)^4 ~ 1e-11 per unit time bounds the
        # accumulated energy error; observed over 0.5 s 7e-15 (redundant), 2e-14
        # (multipliers), and 2e-14 / 3e-13 over 2 s: no secular growth to hide.
        assert np.max(np.abs(E - E0[:, None])) / scale < 1e-10
        residual = bb.constraint_residual(params, res.z[:, :, 2], res.z[:, :, 5])
        # Redundant form: alpha is integrated from alpha_dot = B theta_dot, so F
        # drifts only by integration error (observed 4e-17 m^2). Multiplier form:
        # only F_ddot = 0 is enforced, so F drifts like the integration error of
        # the velocity constraint, growing with t (observed 1.5e-16 m^2 over 0.5 s,
        # 2e-15 m^2 over 2 s).
        # 1e-12 m^2 is 2e-11 rad of alpha (F ~ 2 L l delta alpha).
        assert np.max(np.abs(residual)) < 1e-12


def test_state_dimensions():
    dims = bb.stand_system("paper", "exact").dimensions
    n, m = 2, 1
    assert (dims["n"], dims["m"]) == (n, m)
    assert dims["redundant"] == 2 * n + m == 5
    assert dims["multipliers"] == 2 * n + 3 * m == 7
    assert dims["redundant_total"] == 6 and dims["multipliers_total"] == 8
    q = PRESETS["quanser"]
    assert sh.runner("redundant", q).internal_state(sh.assemble(q, [[0.2, 0, 0, 0, 0]])).shape == (1, 6)
    assert sh.runner("multipliers", q).internal_state(sh.assemble(q, [[0.2, 0, 0, 0, 0]])).shape == (1, 7)


def test_linearized_constraint_variant():
    model = sh.runner("linearized", PRESETS["quanser"])
    z = sh.assemble(PRESETS["quanser"], [[0.2, 0, 0.3, 1.0, 0]], "linearized")
    p = PRESETS["quanser"]
    assert z[0, 5] == pytest.approx(p.d / p.L * 0.3, rel=1e-15)
    dz = model.rhs(z, np.zeros((1, 1)))
    assert dz[0, 5] == pytest.approx(p.d / p.L * 1.0, rel=1e-14)
    # The textbook constraint violates the true loop closure away from theta = 0.
    assert abs(bb.constraint_residual(p, 0.3, z[0, 5])) > 1e-5


def test_chute_angle_branch_and_upper_equilibrium_angle():
    p = PRESETS["quanser"]
    theta_star = bb.upper_equilibrium_angle(p)
    assert theta_star == pytest.approx(2 * np.arcsin(p.l / np.hypot(p.l, p.d)), rel=1e-14)
    assert bb.chute_angle_closed_form(p, theta_star) == pytest.approx(0.0, abs=1e-14)
    assert bb.chute_angle_closed_form(p, 0.0) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("ball", ["paper", "rolling"])
def test_projected_shulgin_evaluation_equals_the_symbolic_one(ball):
    """ConstrainedSystem(shulgin="projected") evaluates Shulgin's form (8) as
    S^T (M qdd - h) = 0 with B solved numerically; the symbolic path differentiates
    T*. Same equations: the right-hand sides agree to round-off (1e-12 relative) on
    random states, in NumPy and in the compiled kernels."""
    import dataclasses

    from reduced_model.fast_kernels import kernels_for
    sym = bb.stand_system(ball, "exact")
    proj = dataclasses.replace(sym, shulgin="projected")
    p = bb.parameter_vector(PRESETS["quanser"], ball)
    rng = np.random.default_rng(5)
    x5 = np.column_stack([rng.uniform(0.05, 0.4, 64), rng.uniform(-0.5, 0.5, 64),
                          rng.uniform(-0.6, 0.6, 64), rng.uniform(-4, 4, 64),
                          rng.uniform(-1, 1, 64)])
    z = sh.assemble(PRESETS["quanser"], x5)
    u = rng.uniform(-10, 10, (64, 1))
    a = NumericModel(sym, bb.STATE_SYMBOLS).redundant_rhs(z, u, p)
    b = NumericModel(proj, bb.STATE_SYMBOLS).redundant_rhs(z, u, p)
    scale = np.maximum(1.0, np.abs(a))
    assert np.all(np.abs(a - b) <= 1e-12 * scale)
    ka, kb = kernels_for(sym, bb.STATE_SYMBOLS), kernels_for(proj, bb.STATE_SYMBOLS)
    if ka is not None:
        oa, ob = np.empty_like(z), np.empty_like(z)
        ka.redundant_rhs(z, u, p, oa)
        kb.redundant_rhs(z, u, p, ob)
        # Kernels and NumPy path are one program (reduced_model.rhs_program) built
        # from + - * /, sqrt, sin and cos: equal bit for bit, in both evaluations.
        assert np.array_equal(oa, a) and np.array_equal(ob, b)
        zm = NumericModel(sym, bb.STATE_SYMBOLS).to_multiplier_state(z, p)
        om = np.empty_like(zm)
        ka.multiplier_rhs(zm, u, p, om)
        assert np.array_equal(om, NumericModel(sym, bb.STATE_SYMBOLS).multiplier_rhs(zm, u, p))


@pytest.mark.parametrize("kind", ["redundant", "multipliers", "linearized"])
def test_stand_trajectories_with_and_without_kernels_are_identical(kind, monkeypatch):
    """The stand's closed loop (LQR under the voltage limit, 1 ms hold) over 0.3 s for 8
    assembled states, through the harness's runs, once on the compiled periods and once
    on the NumPy path (REDUCED_MODEL_KERNELS=0): the same trajectories, bit for bit."""
    from harness import control, runs
    from harness.forms import model_system, numeric_model
    from harness.mechanisms import get_mechanism
    from reduced_model.fast_kernels import kernels_for
    m = get_mechanism("ballbeam")
    params = PRESETS["quanser"]
    if kernels_for(model_system(m, kind), numeric_model(m, kind).state_order) is None:
        pytest.skip("numba is not importable: there is no kernel path to compare")
    design = control.design(m, params)
    rng = np.random.default_rng(8)
    n = 8
    qi = np.column_stack([design.point["r"] + rng.uniform(-0.05, 0.05, n),
                          rng.uniform(-0.3, 0.3, n)])
    vi = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-1, 1, n)])
    xi = design.point["i"] + rng.uniform(-0.1, 0.1, (n, 1))
    z0 = runs.assemble(m, params, qi, vi, xi, model=kind)
    kw = dict(duration=0.3, sample_period=5e-3, step=6.25e-5, scheme="rk4", law=design.law)
    fast = runs.simulate_reduced(m, kind, params, z0, **kw)
    monkeypatch.setenv("REDUCED_MODEL_KERNELS", "0")
    plain = runs.simulate_reduced(m, kind, params, z0, **kw)
    assert fast.z.shape == (8, 61, 7) and np.all(np.isfinite(fast.z))
    assert np.ptp(fast.z[:, :, 1], axis=1).min() > 1e-3      # the wheel moves
    assert np.array_equal(fast.z, plain.z) and np.array_equal(fast.u, plain.u)
