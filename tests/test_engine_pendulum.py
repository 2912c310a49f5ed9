r"""The general method (reduced_model's engine) on a toy mechanism with a known answer.

A planar pendulum: point mass `m` on a massless rod of length `l`, gravity `g`,
written in *redundant* Cartesian coordinates (x, y) of the mass with the one
geometric constraint

.. math:: F(x, y) = x^2 + y^2 - l^2 = 0,

x independent, y dependent. Condition (3), :math:`\partial F/\partial y = 2y \ne 0`,
holds on the whole lower half-plane, so the choice is good near the lower
equilibrium y = -l (and anywhere the rod is not horizontal). Non-potential forces:
viscous drag of the mass, :math:`-c\,(\dot x, \dot y)`, and a torque `tau` about the
pivot, whose generalized forces are :math:`\tau\,\partial\varphi/\partial q` with
:math:`\varphi = \operatorname{atan2}(x, -y)`: :math:`(-y, x)\,\tau / l^2`.

The reference is the minimal model in the angle, derived by hand,

.. math:: m l^2 \ddot\varphi = -m g l \sin\varphi - c l^2 \dot\varphi + \tau,

with :math:`x = l\sin\varphi`, :math:`y = -l\cos\varphi`. Nothing here depends on
the ball-and-beam code; every model symbol is defined in this file. The code
cache is redirected to a fresh directory for this module, so what is tested is
the engine's current derivation, not source text cached by an earlier version.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.special
import sympy as sp

from reduced_model.constrained_system import (ConstrainedSystem, ConstraintConditionError,
                                              ConstraintKinematics, RedundantForm)
from reduced_model.linear_design import (aizerman_gantmacher, controllability, find_equilibrium,
                                         linearize)
from reduced_model.numeric import NumericModel

EPS = np.finfo(float).eps

x, y, xd, yd = sp.symbols("x y x_dot y_dot", real=True)
m, g, l, c = sp.symbols("m g l c", positive=True)
tau = sp.Symbol("tau", real=True)
STATE = (x, y, xd)                         # redundant form: 2n + m = 3
MULTIPLIER_STATE = (x, y, xd, yd)          # multiplier form: 2(n + m) = 4 (+ m = 1 multiplier)

# Unround values, so that no term vanishes or cancels by accident.
M_, G_, L_, C_ = 0.7, 9.81, 0.45, 0.15
P_DAMPED = np.array([M_, G_, L_, C_])
P_CONSERVATIVE = np.array([M_, G_, L_, 0.0])


def pendulum(name: str = "engine-test-pendulum") -> ConstrainedSystem:
    return ConstrainedSystem(
        name=name,
        independent=(x,), dependent=(y,),
        velocities={x: xd, y: yd},
        kinetic_energy=m * (xd**2 + yd**2) / 2,
        potential_energy=m * g * y,
        constraints=(x**2 + y**2 - l**2,),
        parameters=(m, g, l, c),
        forces={x: -c * xd - y * tau / l**2, y: -c * yd + x * tau / l**2},
        inputs=(tau,),
    )


#: Derived from nothing: the engine's derivation and code generation run in this module.
pytestmark = pytest.mark.usefixtures("fresh_code_cache")


@pytest.fixture(scope="module")
def system(fresh_code_cache):
    return pendulum()


@pytest.fixture(scope="module")
def numeric(system):
    return NumericModel(system, STATE)


def minimal_rhs(p, torque):
    mass, grav, length, damping = p

    def rhs(t, s):
        phi, phid = s
        return [phid, -grav / length * np.sin(phi) - damping / mass * phid
                + torque(t) / (mass * length**2)]
    return rhs


def cartesian(phi, phid, length):
    """(x, y, x_dot, y_dot) of the minimal state."""
    return np.stack([length * np.sin(phi), -length * np.cos(phi),
                     length * np.cos(phi) * phid, length * np.sin(phi) * phid])


# --------------------------------------------------------------------------------------
# 1. First approximation: redundant pendulum vs minimal pendulum
# --------------------------------------------------------------------------------------

tau_m, u_cmd = sp.symbols("tau_m u_cmd", real=True)
T_m = sp.Symbol("T_m", positive=True)
T_M_ = 0.05                                 # s, torque lag of the drive
P_MOTOR = np.array([M_, G_, L_, C_, T_M_])


def pendulum_with_motor() -> ConstrainedSystem:
    """The same pendulum driven through a first-order torque lag,
    T_m tau_m' = u_cmd - tau_m: an actuator state, as the stand's armature current."""
    return ConstrainedSystem(
        name="engine-test-pendulum-motor",
        independent=(x,), dependent=(y,),
        velocities={x: xd, y: yd},
        kinetic_energy=m * (xd**2 + yd**2) / 2,
        potential_energy=m * g * y,
        constraints=(x**2 + y**2 - l**2,),
        parameters=(m, g, l, c, T_m),
        forces={x: -c * xd - y * tau_m / l**2, y: -c * yd + x * tau_m / l**2},
        actuator_states=(tau_m,), actuator_rates=((u_cmd - tau_m) / T_m,),
        inputs=(u_cmd,),
    )


LINEARIZATION_CASES = [
    pytest.param("motor", 0.0, id="motor-lower"),
    pytest.param("motor", 0.5, id="motor-held_by_torque"),
    # A system without actuator states (this test found linearize() failing on it).
    pytest.param("direct", 0.0, id="direct-lower"),
]


@pytest.mark.parametrize("drive, phi_e", LINEARIZATION_CASES)
def test_linearization_matches_minimal_model(system, drive, phi_e):
    """At phi_e = 0 (the lower equilibrium) and at phi_e = 0.5 rad held by the
    constant torque tau_e = m g l sin(phi_e), where b* = tan(phi_e) != 0 and the
    Aizerman-Gantmacher change is not the identity."""
    motor = drive == "motor"
    sysm = pendulum_with_motor() if motor else system
    pvec = P_MOTOR if motor else P_DAMPED
    form = RedundantForm(sysm)
    tau_e = M_ * G_ * L_ * np.sin(phi_e)
    guess = {x: 0.8 * L_ * np.sin(phi_e) + 0.01, y: -0.9 * L_}
    if motor:
        fixed, guess[tau_m] = {u_cmd: tau_e}, 0.0
        order = (x, y, xd, tau_m)
    else:
        fixed, order = {tau: tau_e}, STATE
    eq = find_equilibrium(sysm, pvec, fixed=fixed, guess=guess, form=form)
    # nsolve works in 30 digits; the float values are the correctly rounded ones up to ~1 ulp.
    assert eq[x] == pytest.approx(L_ * np.sin(phi_e), abs=4 * EPS)
    assert eq[y] == pytest.approx(-L_ * np.cos(phi_e), rel=4 * EPS)
    if motor:
        assert eq[tau_m] == pytest.approx(tau_e, rel=4 * EPS, abs=4 * EPS)

    lin = linearize(sysm, pvec, eq, order, form=form)
    ag = aizerman_gantmacher(sysm, lin, pvec, eq, form=form)

    # Minimal model about phi_e, by hand: s = (dphi, dphi_dot[, dtau_m]).
    A_min = np.array([[0.0, 1.0], [-G_ / L_ * np.cos(phi_e), -C_ / M_]])
    B_min = np.array([[0.0], [1.0 / (M_ * L_**2)]])
    # Matching coordinates: x = l sin(phi), so dx = l cos(phi_e) dphi and, at rest,
    # d(x_dot) = l cos(phi_e) dphi_dot: (dx, dx_dot) = T s, T = l cos(phi_e) I.
    T = L_ * np.cos(phi_e) * np.eye(2)
    if motor:
        A_min = np.block([[A_min, B_min], [np.zeros((1, 2)), -1.0 / T_M_]])
        B_min = np.array([[0.0], [0.0], [1.0 / T_M_]])
        T = np.diag([L_ * np.cos(phi_e), L_ * np.cos(phi_e), 1.0])
    P_expected = T @ A_min @ np.linalg.inv(T)
    Q_expected = T @ B_min

    # The engine's symbolic Jacobians are evaluated from 15-digit Floats, and
    # the change of variables is one small matrix product: round-off of a few
    # ulp of the largest entry (g/l ~ 22, 1/T_m = 20), so 1e-13 relative is a
    # wide margin; a wrong sign or a missing term changes entries by O(1).
    scale = np.abs(A_min).max()
    crit = len(order) - 1                  # the critical variable f = dy - b* dx is last
    assert ag.controlled == tuple(s for s in order if s != y)
    assert ag.b_star == pytest.approx(np.array([[np.tan(phi_e)]]), abs=1e-15)
    assert ag.critical_rows_zero
    np.testing.assert_allclose(ag.P, P_expected, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(ag.Q, Q_expected, rtol=1e-13, atol=0)
    np.testing.assert_allclose(ag.A_tilde[crit], 0.0, atol=1e-13 * scale)   # df/dt = 0
    np.testing.assert_allclose(ag.B_tilde[crit], 0.0, atol=1e-15)
    # The dependent row of the raw first approximation: dy_dot = b* dx_dot.
    expected_y_row = np.zeros(len(order))
    expected_y_row[order.index(xd)] = np.tan(phi_e)
    np.testing.assert_allclose(lin.A[order.index(y)], expected_y_row, atol=1e-15)

    # Eigenvalues. Minimal: s^2 + (c/m) s + (g/l) cos(phi_e) = 0, so the product of the
    # complex pair is |s|^2 = g cos(phi_e) / l and the real part is -c / (2m); at the
    # bottom |s| = sqrt(g/l) ~ 4.669 rad/s, the small-oscillation frequency. The
    # redundant system has these, the drive's -1/T_m, and the zero of the critical
    # variable. LAPACK's eigenvalues are backward stable and these are well
    # separated, so their forward error is ~ eps ||A|| ~ 1e-14: 1e-13 bounds.
    eig = np.linalg.eigvals(lin.A)
    assert np.abs(eig).min() < 1e-13 * scale
    pair = eig[np.abs(eig.imag) > 1e-6]
    assert len(pair) == 2
    np.testing.assert_allclose(np.abs(pair), np.sqrt(G_ * np.cos(phi_e) / L_), rtol=1e-13)
    np.testing.assert_allclose(pair.real, -C_ / (2 * M_), atol=1e-13 * scale)
    if motor:
        real = np.sort(eig[np.abs(eig.imag) <= 1e-6].real)
        np.testing.assert_allclose(real, [-1.0 / T_M_, 0.0], atol=1e-13 * scale)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(ag.P)),
                               np.sort_complex(np.linalg.eigvals(A_min)), atol=1e-13 * scale)
    if phi_e == 0.0:
        assert np.abs(pair).max() == pytest.approx(np.sqrt(9.81 / 0.45), rel=1e-13)

    ctrl = controllability(ag.P, ag.Q)
    dim = len(order) - 1
    assert ctrl.controllable and ctrl.rank == dim and ctrl.exact_kalman_rank == dim
    # PBH margin of (P, Q): bounded away from zero, not a round-off accident.
    assert min(ctrl.pbh_margins) > 1e-4


# --------------------------------------------------------------------------------------
# 2. Shulgin's form vs multiplier form vs the minimal model, nonlinear trajectories
# --------------------------------------------------------------------------------------

PHI0 = 1.2            # rad, ~69 degrees: far from linear (period 9.8% above 2 pi sqrt(l/g))


def _period(phi0):
    """Exact period of the undamped pendulum, 4 K(sin^2(phi0/2)) sqrt(l/g)."""
    return 4 * scipy.special.ellipk(np.sin(phi0 / 2) ** 2) * np.sqrt(L_ / G_)


CASES = {
    "conservative": (P_CONSERVATIVE, lambda t: 0.0 * t),
    "damped_driven": (P_DAMPED, lambda t: 0.3 * np.sin(2.7 * t)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_shulgin_and_multiplier_trajectories_match_minimal_model(numeric, case):
    p, torque = CASES[case]
    t_end = 3 * _period(PHI0)                       # three periods, ~4.43 s
    t_eval = np.linspace(0.0, t_end, 301)
    opts = dict(method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval)

    s0 = np.array([PHI0, 0.0])
    ref = scipy.integrate.solve_ivp(minimal_rhs(p, torque), (0.0, t_end), s0, **opts)
    assert ref.success
    expected = cartesian(ref.y[0], ref.y[1], L_)    # 4 x times

    def red(t, z):
        return numeric.redundant_rhs(z[None, :], np.array([[torque(t)]]), p)[0]

    def mul(t, z):
        return numeric.multiplier_rhs(z[None, :], np.array([[torque(t)]]), p)[0]

    z0 = expected[:, 0]
    r = scipy.integrate.solve_ivp(red, (0.0, t_end), z0[:3], **opts)
    q = scipy.integrate.solve_ivp(mul, (0.0, t_end), z0, **opts)
    assert r.success and q.success
    zr = r.y.T                                      # times x (x, y, x_dot)
    zq = q.y.T                                      # times x (x, y, x_dot, y_dot)
    yd_r = numeric.all_velocities(zr, p)[:, 1]      # y_dot = B x_dot, (7)

    # Still far from linear and below the horizontal (where condition (3) for y fails).
    assert np.abs(ref.y[0]).max() > 1.0 and np.abs(ref.y[0]).max() < 1.3

    # DOP853 at rtol = atol = 1e-12: the local error per step is ~1e-12 of
    # O(1) quantities, and ~300 steps over three periods accumulate a global
    # error of ~1e-11 in each of the three solutions (observed: Shulgin vs
    # minimal <= 3e-12 m, 2e-11 m/s; multipliers vs minimal <= 2e-11 m,
    # 1.1e-10 m/s); the dense output used for t_eval is of order 7, well inside.
    # 1e-9 (m, m/s) leaves margin; a wrong sign of any force term, or a wrong
    # B, M* or f*, moves the solution by O(1e-2 .. 1e-1) within one period.
    err_red = np.abs(np.column_stack([zr, yd_r]) - expected.T).max(axis=0)
    err_mul = np.abs(zq - expected.T).max(axis=0)
    err_forms = np.abs(np.column_stack([zr, yd_r]) - zq).max(axis=0)
    assert err_red.max() < 1e-9, err_red
    assert err_mul.max() < 1e-9, err_mul
    assert err_forms.max() < 1e-9, err_forms

    # The constraint. Redundant form: y is integrated from y_dot = B x_dot, so F
    # drifts by integration error only (observed <= 1.1e-12 m^2). Multiplier
    # form: only F_ddot = 0 is imposed, so the velocity-level error integrates
    # and F grows with t (observed <= 8e-12 m^2). 1e-10 m^2 is 1.1e-10 m of radius.
    F_r = numeric.constraints(zr[:, :2], p)[:, 0]
    F_q = numeric.constraints(zq[:, :2], p)[:, 0]
    assert np.abs(F_r).max() < 1e-10
    assert np.abs(F_q).max() < 1e-10

    # The multiplier is the rod's tension. (6) reads m q_dd = h + (2x, 2y) lambda,
    # and every non-potential force here is tangential, so the normal balance is
    # 2 lambda l = -m (g cos(phi) + l phi_dot^2). Evaluated on the minimal solution's
    # states (exact on the manifold) this is round-off, ~1e-15 relative.
    zmin = expected.T
    _, lam = numeric.multipliers(zmin, torque(t_eval)[:, None], p)
    tension = M_ * (G_ * np.cos(ref.y[0]) + L_ * ref.y[1] ** 2)
    np.testing.assert_allclose(2 * lam[:, 0] * L_, -tension, rtol=1e-12)

    if case == "conservative":
        # Energy is a first integral: the same ~1e-11 global error, relative to
        # the energy scale m g l ~ 3.1 J (observed 6e-12 Shulgin, 2.4e-11 multipliers).
        E_scale = M_ * G_ * L_
        for z, form in ((zr, False), (zq, True)):
            T_kin, Pi = numeric.energy_parts(z, p, multiplier_form=form)
            E = T_kin + Pi
            assert np.abs(E - E[0]).max() < 1e-10 * E_scale
        assert E[0] == pytest.approx(-M_ * G_ * L_ * np.cos(PHI0), rel=1e-14)
        # Independent check of the minimal reference itself: the exact solution
        # phi = 2 arcsin(k sn(K - w0 t | k^2)), k = sin(phi0/2), w0 = sqrt(g/l).
        k2 = np.sin(PHI0 / 2) ** 2
        sn, _, _, _ = scipy.special.ellipj(scipy.special.ellipk(k2) - np.sqrt(G_ / L_) * t_eval, k2)
        phi_exact = 2 * np.arcsin(np.sqrt(k2) * sn)
        assert np.abs(ref.y[0] - phi_exact).max() < 1e-9
        # After exactly three periods the pendulum is back at rest at phi0.
        assert ref.y[0, -1] == pytest.approx(PHI0, abs=1e-9)
        assert zr[-1, 0] == pytest.approx(L_ * np.sin(PHI0), abs=1e-9)


# --------------------------------------------------------------------------------------
# 3. numba kernels vs the NumPy path
# --------------------------------------------------------------------------------------

def _random_states(count, seed):
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-1.3, 1.3, count)
    v = rng.uniform(-3.0, 3.0, count)
    z = np.column_stack([L_ * np.sin(phi), -L_ * np.cos(phi), v])
    u = rng.uniform(-1.0, 1.0, (count, 1))
    return z, u


def test_kernels_match_numpy_path(system, numeric):
    """The compiled kernels against the NumPy path, bit for bit, on 4000 random states.

    Both are renderings of one program (reduced_model.rhs_program): the same
    expression trees (one CSE per form), integer powers as the same
    multiplication chains, the same Gaussian elimination with the same per-row
    pivoting, the same summation order. The pendulum's right-hand sides use only
    + - * / (tau / l**2 is l*l), so every operation is correctly rounded and
    equality is exact, not a tolerance. (The pendulum's mass matrix is diagonal,
    so no row swap happens here; tests/test_rhs_program.py checks the pivoted
    elimination on its own, tests/test_andrews.py on the squeezer's 7x7 systems.)
    """
    kernels = pytest.importorskip("reduced_model.fast_kernels").kernels_for(system, STATE)
    if kernels is None:
        pytest.skip("numba is not importable: kernels_for returned None (NumPy path only)")
    z, u = _random_states(4000, seed=11)
    p = P_DAMPED
    zm = numeric.to_multiplier_state(z, p)

    red_np = numeric.redundant_rhs(z, u, p)
    red_nb = np.empty_like(z)
    kernels.redundant_rhs(z, u, p, red_nb)
    mul_np = numeric.multiplier_rhs(zm, u, p)
    mul_nb = np.empty_like(zm)
    kernels.multiplier_rhs(zm, u, p, mul_nb)
    assert np.array_equal(red_nb, red_np)
    assert np.array_equal(mul_nb, mul_np)

    # The program is the engine's equations, not something merely self-consistent:
    # against the per-function matrices and LAPACK's solve (the textbook route),
    # at round-off. x_dd = f*/M*, whose terms reach S / cos^2(phi) (S the
    # acceleration scale per unit mass: gravity, centripetal, drag, torque); each
    # route is ~30 roundings of such terms, so 16 eps of that scale bounds it.
    q, v = z[:, :2], z[:, 2:3]
    M = numeric.shulgin_mass(q, p)
    f = numeric.shulgin_forcing(q, v, np.zeros((len(z), 0)), u, p)
    xdd = np.linalg.solve(M, f[..., None])[:, 0, 0]
    w2 = zm[:, 2] ** 2 + zm[:, 3] ** 2
    S = G_ + w2 / L_ + C_ * np.sqrt(w2) / M_ + np.abs(u[:, 0]) / (M_ * L_)
    cos2 = (z[:, 1] / L_) ** 2
    assert (np.abs(red_np[:, 2] - xdd) / (S / cos2)).max() < 16 * EPS
    acc, _ = numeric.multipliers(zm, u, p)
    assert (np.abs(mul_np[:, 2:] - acc).max(axis=1) / S).max() < 16 * EPS

    # Row independence, exactly: a permuted batch, and rows one by one.
    perm = np.random.default_rng(5).permutation(len(z))
    red_perm = np.empty_like(z)
    kernels.redundant_rhs(z[perm], u[perm], p, red_perm)
    mul_perm = np.empty_like(zm)
    kernels.multiplier_rhs(zm[perm], u[perm], p, mul_perm)
    assert np.array_equal(red_perm, red_nb[perm])
    assert np.array_equal(mul_perm, mul_nb[perm])
    for row in range(0, len(z), 397):
        one = np.empty((1, 3))
        kernels.redundant_rhs(z[row:row + 1], u[row:row + 1], p, one)
        assert np.array_equal(one[0], red_nb[row])
        one = np.empty((1, 4))
        kernels.multiplier_rhs(zm[row:row + 1], u[row:row + 1], p, one)
        assert np.array_equal(one[0], mul_nb[row])
        assert np.array_equal(numeric.redundant_rhs(z[row:row + 1], u[row:row + 1], p)[0],
                              red_np[row])


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_kernel_periods_match_numpy_integrator(system, numeric, form):
    """Whole trajectories: the compiled RK4 periods against the NumPy integrator
    (integrators.ETDRK4 with no linear part, the harness's reduced scheme), 2 s of
    the damped, driven pendulum at 1 ms steps under a state feedback held per
    10 ms period: bit for bit, every sample."""
    from reduced_model.integrators import ETDRK4, integrate_zoh
    kernels = pytest.importorskip("reduced_model.fast_kernels").kernels_for(system, STATE)
    if kernels is None:
        pytest.skip("numba is not importable: kernels_for returned None (NumPy path only)")
    p = P_DAMPED
    z0, _ = _random_states(16, seed=3)
    multiplier = form == "multipliers"
    if multiplier:
        z0 = numeric.to_multiplier_state(z0, p)
        rhs, kernel = (lambda z, u: numeric.multiplier_rhs(z, u, p)), kernels.multiplier_period
    else:
        rhs, kernel = (lambda z, u: numeric.redundant_rhs(z, u, p)), kernels.redundant_period
    linear = np.zeros(z0.shape[1])

    def period(z, u, nsteps, st: ETDRK4):
        return kernel(z, u, p, nsteps, st.c, st.E, st.E2, st.Q, st.f1, st.f2, st.f3)

    def feedback(t, z):
        return -0.8 * z[:, :1] - 0.2 * z[:, 2:3] + 0.1 * np.sin(3.0 * t)
    runs = [integrate_zoh(rhs, linear, z0, feedback, duration=2.0, control_period=1e-2,
                          substeps=10, sample_period=1e-2, period_kernel=k)
            for k in (period, None)]
    assert runs[0].z.shape == (16, 201, z0.shape[1])
    assert np.all(np.isfinite(runs[0].z))
    assert np.array_equal(runs[0].z, runs[1].z)


# --------------------------------------------------------------------------------------
# 4. Condition (3)
# --------------------------------------------------------------------------------------

zc, zcd = sp.symbols("z_c z_c_dot", real=True)


def spherical_in_plane(independent, dependent, constraints):
    """The pendulum in 3D coordinates (x, y, z), held in the plane z = 0."""
    return ConstrainedSystem(
        name="engine-test-pendulum-3d", independent=independent, dependent=dependent,
        velocities={x: xd, y: yd, zc: zcd},
        kinetic_energy=m * (xd**2 + yd**2 + zcd**2) / 2, potential_energy=m * g * y,
        constraints=constraints, parameters=(m, g, l))


PLANE = (x**2 + y**2 + zc**2 - l**2, zc)
# The same two surfaces, written so that the rows of dF/d(x, y) are proportional:
# det = 2x*4y - 2y*4x, zero only after cancellation.
PROPORTIONAL = (x**2 + y**2 - l**2, 2 * x**2 + 2 * y**2 + zc - 2 * l**2)


@pytest.mark.parametrize("constraints", [PLANE, PROPORTIONAL], ids=["plane", "proportional"])
def test_condition_3_failure_is_reported(fresh_code_cache, constraints):
    # z as the independent coordinate: z is fixed by the constraints, so
    # dF/d(x, y) is singular everywhere and (x, y) cannot be solved for.
    bad = spherical_in_plane((zc,), (x, y), constraints)
    with pytest.raises(ConstraintConditionError,
                       match=r"condition \(3\) fails: det dF/dq_dependent is identically zero"):
        ConstraintKinematics(bad).dependent_velocity_matrix
    # The numeric model derives B as it generates code, so it refuses too.
    with pytest.raises(ConstraintConditionError, match="choose other dependent coordinates"):
        NumericModel(bad)
    assert issubclass(ConstraintConditionError, ValueError)

    # The same mechanism with x independent is fine: y_dot = -(x/y) x_dot, z_dot = 0.
    good = spherical_in_plane((x,), (y, zc), constraints)
    B = ConstraintKinematics(good).dependent_velocity_matrix.applyfunc(sp.simplify)
    assert B == sp.Matrix([[-x / y], [0]])
