r"""The paper's control pipeline on a system with two inputs and two actuator states, against
a minimal model derived by hand (the engine is general: it knows no stand).

A cart of mass M on a spring ks (damping c) carries a pendulum: a bob of mass mb on a
massless rod of length l, in redundant coordinates (s, x, y) -- the cart's position and
the bob's Cartesian position -- with the one geometric constraint

.. math:: F = (x - s)^2 + y^2 - l^2 = 0,

s and x independent, y dependent. The bob feels viscous drag cb (both components).
Two DC motors with armature inductance (:mod:`reduced_model.drives`): motor 1 pushes
the cart (force kb1 i1 on s), motor 2 pushes the bob horizontally (force kb2 i2 along
x); their circuits are La_k i_k' = e_k - Ra_k i_k - ka_k w_k with w_1 = s', w_2 = x'.

The reference is the minimal model in (s, phi), with x = s + l sin(phi),
y = -l cos(phi), written out below from its Lagrangian:

.. math::
    (M + m_b) \ddot s + m_b l \cos\varphi\,\ddot\varphi - m_b l \sin\varphi\,\dot\varphi^2
        = Q_s - k_s s, \qquad
    m_b l \cos\varphi\,\ddot s + m_b l^2 \ddot\varphi = Q_\varphi - m_b g l \sin\varphi,

with :math:`Q_s = -c\dot s - c_b \dot x + f_1 + f_2` and
:math:`Q_\varphi = -c_b l(\dot x\cos\varphi + \dot y\sin\varphi) + f_2 l\cos\varphi`.
At rest under constant voltages: :math:`i_k = e_k/R_{a,k}`, :math:`s_0 = (f_1 + f_2)/k_s`,
:math:`\tan\varphi_0 = f_2/(m_b g)`. Nothing here uses a mechanism of the harness.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

from reduced_model.constrained_system import ConstrainedSystem, RedundantForm
from reduced_model.control import StateFeedback, bryson_weights, design_lqr, solve_equilibrium
from reduced_model.drives import DCMotor, attach
from reduced_model.estimation import SensorModel
from reduced_model.linear_design import Equilibrium
from reduced_model.numeric import NumericModel
from reduced_model.observer import (EKFModel, ObserverController, SensorRows, UnobservableError,
                                    check_sensors, design_observer)
from reduced_model.simulation import FormRunner

s, x, y, sd, xd, yd = sp.symbols("s x y s_dot x_dot y_dot", real=True)
i1, i2, e1, e2 = sp.symbols("i1 i2 e1 e2", real=True)
M, mb, l, g, ks, c, cb = sp.symbols("M m_b l g k_s c c_b", positive=True)
La1, Ra1, ka1, kb1, La2, Ra2, ka2, kb2 = sp.symbols("La1 Ra1 ka1 kb1 La2 Ra2 ka2 kb2",
                                                    positive=True)
PARAMS = (M, mb, l, g, ks, c, cb, La1, Ra1, ka1, kb1, La2, Ra2, ka2, kb2)
# Unround values; the two motors differ in every constant, so a swapped index shows.
P = np.array([0.9, 0.25, 0.4, 9.81, 30.0, 0.3, 0.05,
              2e-3, 1.7, 0.35, 0.33, 3e-3, 2.3, 0.21, 0.19])
STATE = (s, x, y, sd, xd, i1, i2)            # redundant form: 2n + m + 2 = 7
E = {"e1": 1.3, "e2": 0.8}                   # the held voltages of the equilibrium


def cart_pendulum() -> ConstrainedSystem:
    motors = (DCMotor(s, i1, e1, La1, Ra1, ka1, kb1), DCMotor(x, i2, e2, La2, Ra2, ka2, kb2))
    return ConstrainedSystem(
        name="engine-test-cart-pendulum", independent=(s, x), dependent=(y,),
        velocities={s: sd, x: xd, y: yd},
        kinetic_energy=M * sd**2 / 2 + mb * (xd**2 + yd**2) / 2,
        potential_energy=ks * s**2 / 2 + mb * g * y,
        constraints=((x - s)**2 + y**2 - l**2,), parameters=PARAMS,
        **attach(motors, velocities={s: sd, x: xd, y: yd},
                 forces={s: -c * sd, x: -cb * xd, y: -cb * yd}))


# ----------------------------------------------------------------------------- the reference
def minimal_rhs(w, u, p=P):
    """d/dt of w = (s, phi, s', phi', i1, i2) under inputs u = (e1, e2); complex-safe, so
    complex steps differentiate it to machine precision."""
    M_, mb_, l_, g_, ks_, c_, cb_, La1_, Ra1_, ka1_, kb1_, La2_, Ra2_, ka2_, kb2_ = p
    s_, phi, sd_, phid, i1_, i2_ = w
    co, si = np.cos(phi), np.sin(phi)
    xd_, yd_ = sd_ + l_ * co * phid, l_ * si * phid
    f1, f2 = kb1_ * i1_, kb2_ * i2_
    Qs = -c_ * sd_ - cb_ * xd_ + f1 + f2 - ks_ * s_
    Qphi = -cb_ * l_ * (xd_ * co + yd_ * si) + f2 * l_ * co - mb_ * g_ * l_ * si
    mass = np.array([[M_ + mb_, mb_ * l_ * co], [mb_ * l_ * co, mb_ * l_**2]])
    acc = np.linalg.solve(mass, np.array([Qs + mb_ * l_ * si * phid**2, Qphi]))
    di1 = (u[0] - Ra1_ * i1_ - ka1_ * sd_) / La1_
    di2 = (u[1] - Ra2_ * i2_ - ka2_ * xd_) / La2_
    return np.array([sd_, phid, acc[0], acc[1], di1, di2])


def minimal_equilibrium(e=E, p=P):
    M_, mb_, l_, g_, ks_, *_ = p
    i1_, i2_ = e["e1"] / p[8], e["e2"] / p[12]
    f1, f2 = p[10] * i1_, p[14] * i2_
    s0, phi0 = (f1 + f2) / ks_, np.arctan2(f2, mb_ * g_)
    return s0, phi0, i1_, i2_


def complex_step_jacobian(f, w0, h=1e-30):
    """df/dw at w0 exact to rounding: Im f(w0 + i h e_j) / h."""
    cols = []
    for j in range(len(w0)):
        w = np.array(w0, dtype=complex)
        w[j] += 1j * h
        cols.append(np.imag(f(w)) / h)
    return np.array(cols).T


def reference_subsystem():
    """(P, Q) of the minimal model's first approximation in the controlled states of the
    redundant design, (s, x, s', x', i1, i2): x = s + l sin(phi) and, at rest,
    x' = s' + l cos(phi) phi', so the change of variables is T = d(controlled)/dw."""
    s0, phi0, i10, i20 = minimal_equilibrium()
    w0 = np.array([s0, phi0, 0, 0, i10, i20])
    u0 = np.array([E["e1"], E["e2"]])
    A = complex_step_jacobian(lambda w: minimal_rhs(w, u0), w0)
    B = complex_step_jacobian(lambda u: minimal_rhs(w0.astype(complex), u), u0)
    T = np.eye(6)
    T[1, 0], T[1, 1] = 1.0, P[2] * np.cos(phi0)          # x  = s + l sin(phi)
    T[3, 2], T[3, 3] = 1.0, P[2] * np.cos(phi0)          # x' = s' + l cos(phi) phi'
    Ti = np.linalg.inv(T)
    return T @ A @ Ti, T @ B


# ----------------------------------------------------------------------------- fixtures
#: Derived from nothing: the engine's derivation and code generation run in this module.
pytestmark = pytest.mark.usefixtures("fresh_code_cache")


@pytest.fixture(scope="module")
def system(fresh_code_cache):
    return cart_pendulum()


@pytest.fixture(scope="module")
def form(system):
    return RedundantForm(system)


@pytest.fixture(scope="module")
def equilibrium(system, form):
    return solve_equilibrium(system, P, fixed=E,
                             guess={"s": 0.0, "x": 0.1, "y": -0.4, "i1": 0.5, "i2": 0.3},
                             form=form)


#: Bryson tolerances of the controlled states (s, x, s', x', i1, i2) and inputs.
TOL = np.array([0.01, 0.01, 0.1, 0.1, 0.5, 0.5])
TOL_U = np.array([2.0, 1.5])


@pytest.fixture(scope="module")
def design(system, form, equilibrium):
    return design_lqr(system, P, equilibrium, STATE, bryson_weights(TOL), bryson_weights(TOL_U),
                      form=form)


# ----------------------------------------------------------------------------- tests
def test_equilibrium_for_given_inputs_matches_the_closed_form(equilibrium):
    """Both voltages given, every coordinate and current solved (30-digit Newton)."""
    s0, phi0, i10, i20 = minimal_equilibrium()
    v = {str(k): val for k, val in equilibrium.values.items()}
    assert v["e1"] == E["e1"] and v["e2"] == E["e2"]
    np.testing.assert_allclose([v["s"], v["x"], v["y"], v["i1"], v["i2"]],
                               [s0, s0 + P[2] * np.sin(phi0), -P[2] * np.cos(phi0), i10, i20],
                               rtol=1e-13, atol=1e-15)


def test_first_approximation_and_ag_subsystem_match_the_minimal_model(design):
    """The AG change of variables leaves (P, Q) on (s, x, s', x', i1, i2): the minimal
    model's first approximation in the same variables. Complex steps make the reference
    exact to rounding; the engine's is symbolic, so 1e-10 of the largest entry (the
    motors' Ra/La ~ 850 1/s) is rounding, not truncation."""
    trans = design.transformed
    assert [str(v) for v in trans.controlled] == ["s", "x", "s_dot", "x_dot", "i1", "i2"]
    P_ref, Q_ref = reference_subsystem()
    np.testing.assert_allclose(trans.P, P_ref, rtol=0, atol=1e-10 * np.abs(P_ref).max())
    np.testing.assert_allclose(trans.Q, Q_ref, rtol=0, atol=1e-10 * np.abs(Q_ref).max())
    # One critical zero root per constraint: the full first approximation's spectrum is
    # P's and one 0 (the AG rows of f vanish).
    assert trans.critical_rows_zero
    full = np.sort_complex(np.linalg.eigvals(design.linearization.A))
    ref = np.sort_complex(np.append(np.linalg.eigvals(P_ref), 0.0))
    np.testing.assert_allclose(full, ref, atol=1e-8 * np.abs(ref).max())


def test_pbh_controllability_with_both_inputs_and_with_each_alone(design):
    """Both inputs: controllable. Each motor alone: still (the spring and the pendulum
    couple the cart and the bob). The engine's PBH margins (smallest over sigma_min /
    sigma_max of [lambda I - P, Q] at each eigenvalue) equal the reference subsystem's,
    computed here by a direct SVD; the Kalman matrix is no check (condition ~1e18 here,
    its floating rank 2 of 6, as the paper's stiff motor pole makes it)."""
    from reduced_model.linear_design import controllability
    assert design.controllability.controllable and design.controllability.rank == 6
    P_ref, Q_ref = reference_subsystem()

    def margins(Q):
        out = []
        for lam in np.linalg.eigvals(P_ref):
            sv = np.linalg.svd(np.hstack([lam * np.eye(6) - P_ref, Q]), compute_uv=False)
            out.append(sv[-1] / sv[0])
        return np.sort(out)
    for cols in ([0, 1], [0], [1]):
        one = controllability(design.transformed.P, design.transformed.Q[:, cols])
        ref = margins(Q_ref[:, cols])
        assert one.controllable and ref.min() > 1e-9
        np.testing.assert_allclose(np.sort(one.pbh_margins), ref, rtol=1e-6)
    assert design.controllability.exact_kalman_rank == 6


def test_lqr_gain_is_the_riccati_solution_of_the_reference(design):
    """K = R^-1 Q^T S with S from scipy's CARE on the reference (P, Q), the same Bryson
    weights: the two differ by the reference's rounding amplified by the CARE's
    condition, well inside 1e-7 relative."""
    P_ref, Q_ref = reference_subsystem()
    Wx, Wu = np.diag(bryson_weights(TOL)), np.diag(bryson_weights(TOL_U))
    S = scipy.linalg.solve_continuous_are(P_ref, Q_ref, Wx, Wu)
    K_ref = np.linalg.solve(Wu, Q_ref.T @ S)
    assert design.K.shape == (2, 6)
    np.testing.assert_allclose(design.K, K_ref, rtol=1e-7, atol=1e-7 * np.abs(K_ref).max())
    closed = np.linalg.eigvals(P_ref - Q_ref @ K_ref)
    assert closed.real.max() < 0
    # The full closed loop keeps one zero (the critical variable f) and P - QK's roots.
    full = np.sort_complex(design.closed_loop_eigenvalues)
    np.testing.assert_allclose(full, np.sort_complex(np.append(closed, 0.0)),
                               atol=1e-7 * np.abs(closed).max())


def _law(design, equilibrium, limit: float):
    """(equilibrium values by name, the state's names, the controlled columns, the LQR
    law u = clip(u0 - K (x - x0)) within +-`limit` V, held 1 ms) of the design."""
    v = {str(k): val for k, val in equilibrium.values.items()}
    names = [str(q) for q in STATE]
    cols = np.array([names.index(n) for n in ("s", "x", "s_dot", "x_dot", "i1", "i2")])
    x0 = np.array([v["s"], v["x"], 0.0, 0.0, v["i1"], v["i2"]])
    law = StateFeedback(K=design.K, columns=cols, reference=x0,
                        u0=np.array([v["e1"], v["e2"]]), lo=np.full(2, -limit),
                        hi=np.full(2, limit), control_period=1e-3)
    return v, names, cols, law


def test_state_feedback_law_and_its_jacobian(design, equilibrium):
    """u = clip(u0 - K (x - x0)) on the controlled columns of a redundant state; its
    Jacobian is -K where no input is clipped, 0 in a clipped input's row."""
    v, names, cols, law = _law(design, equilibrium, 6.0)
    u0 = law.u0
    z = np.tile([v[n] if n in v else 0.0 for n in names], (3, 1))
    z[1, 0] += 1e-3                       # a small cart offset: both inputs within limits
    z[2, 0] += 1.0                        # a large one: clipped
    u = law(0.0, z)
    np.testing.assert_allclose(u[0], u0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(u[1], u0 - design.K[:, 0] * 1e-3, rtol=1e-14)
    assert np.all(np.abs(u[2]) == 6.0)
    J = law.jacobian(0.0, z)
    np.testing.assert_array_equal(J[1][:, cols], -design.K)
    assert np.all(J[2] == 0.0)


def test_sensor_rows_and_observability_from_the_cart_alone(system, design, equilibrium):
    """A dependent coordinate's sensor row is its first approximation through the
    constraint, dy = -(x - s)/y (dx - ds); the cart's position alone makes the
    subsystem observable, the bob's current alone does not see the cart (it does: the
    circuit reads x', which the pendulum couples to s), and no sensor is refused."""
    v = {str(k): val for k, val in equilibrium.values.items()}
    rows = SensorRows(design, system, TOL)
    ratio = (v["x"] - v["s"]) / v["y"]
    np.testing.assert_allclose(rows.rows["y"], [ratio, -ratio, 0, 0, 0, 0], rtol=1e-12)
    assert check_sensors(design, rows, ("s",)).observable
    # i1 alone: the cart's circuit sees s' only through the back-EMF; s itself is then
    # seen through the spring. Observable too; an empty set is not a sensor set.
    assert check_sensors(design, rows, ("i1",)).observable
    with pytest.raises(Exception):
        check_sensors(design, rows, ("nope",))


def _riccati_residual(kal) -> float:
    """The discrete prediction Riccati equation at the filter's Sigma, relative."""
    A, C, W, V, S = kal.Ad, kal.C, kal.W, kal.V, kal.Sigma
    rhs = A @ S @ A.T - A @ S @ C.T @ np.linalg.solve(C @ S @ C.T + V, C @ S @ A.T) + W
    return float(np.abs(S - rhs).max() / np.abs(S).max())


def _closed_loop(system, design, equilibrium, kind, deviation, sensors=("s", "x"),
                 duration=4.0):
    """The redundant form under output feedback from `sensors` (noise-free readings:
    the filter still assumes its floor variance), from a cart offset `deviation`."""
    v, names, cols, law = _law(design, equilibrium, 1e9)
    x0, u0 = law.reference, law.u0
    rows = SensorRows(design, system, TOL)
    model = SensorModel(sensors=sensors)
    obs = design_observer(design, rows, model, 1e-3, input_noise=0.05 * TOL_U, kind=kind)
    assert _riccati_residual(obs.kalman) < 1e-9 and obs.rate < 1.0
    numeric = NumericModel(system, STATE)
    runner = FormRunner(numeric, P)
    sensor_cols = [names.index(n) for n in sensors]

    def full(xc):
        z = np.full((xc.shape[0], len(names)), np.nan)
        z[:, cols] = xc
        q = np.column_stack([xc[:, :2], np.full(len(xc), v["y"])])
        q, _ = numeric.close_constraints(q, P)
        z[:, 2] = q[:, 2]
        return z

    ekf = EKFModel(runner=runner, full=full, controlled=cols,
                   readings=lambda z: z[:, sensor_cols])
    y_eq = np.array([v[n] for n in sensors])
    controller = ObserverController(law, obs, lambda z: z[:, sensor_cols], x0, y_eq, u0,
                                    case_ids=[0], duration=duration,
                                    ekf=ekf if kind == "ekf" else None)
    start = x0.copy()
    start[0] += deviation
    z0 = full(start[None])
    res = runner.simulate(z0, controller, duration=duration, control_period=1e-3, substeps=4,
                          sample_period=1e-2, scheme="etdrk4")
    return res, controller, x0


@pytest.mark.parametrize("kind", ["kalman", "ekf"])
def test_output_feedback_stabilizes_and_the_estimate_converges(system, design, equilibrium,
                                                               kind):
    """Two encoders (s, x) under the Kalman filter and the EKF: the estimate starts at the
    equilibrium, the true state 5 cm off. The slowest closed-loop pole (the pendulum's,
    about -1.75 1/s) sets the time: after 4 s (7 of its time constants, e^-7 ~ 1e-3)
    the state has come back within 5e-3 of the offset and the estimate error is below
    1e-3 of the smallest tolerance."""
    lam = design.closed_loop_eigenvalues
    slowest = -np.max(lam.real[np.abs(lam) > 1e-9])
    assert 4.0 * slowest > 6.5
    res, controller, x0 = _closed_loop(system, design, equilibrium, kind, 0.05)
    assert res.failure[0] == ""
    final = res.z[0, -1, [0, 1, 3, 4, 5, 6]]
    assert np.abs(final[:2] - x0[:2]).max() < 5e-3 * 0.05
    assert np.abs(controller.estimate[0] - final).max() < 1e-3 * TOL.min()


def test_the_ekf_prediction_linearizes_to_the_kalman_model(system, design, equilibrium):
    """The EKF predicts one control period with the nonlinear redundant model and
    differentiates it (central differences of 1e-6 of the tolerances); at the rest
    point the step stays put and its Jacobian is the linear filter's Ad = expm(P h) (to
    the integrator's error on the period's substeps and the differences' O(step^2));
    10 cm off, the nonlinear step departs from the linear one by the pendulum's
    curvature, which the linear filter does not have."""
    _, controller, x0 = _closed_loop(system, design, equilibrium, "ekf", 0.0, duration=0.01)
    _, linear, _ = _closed_loop(system, design, equilibrium, "kalman", 0.0, duration=0.01)
    u0 = controller.u0[None]
    x_next, F = controller._step_and_jacobian(x0[None], u0)
    np.testing.assert_allclose(x_next[0], x0, rtol=0, atol=1e-12)
    Ad = linear.design.kalman.Ad
    np.testing.assert_allclose(F[0], Ad, rtol=0, atol=1e-6 * np.abs(Ad).max())
    dx = np.zeros(6)
    dx[1] = 0.1                                      # the bob 10 cm aside
    x_far, _ = controller._step_and_jacobian((x0 + dx)[None], u0)
    gap = np.abs(x_far[0] - (x0 + Ad @ dx)).max()
    assert gap > 1e-6, gap                           # the linear filter's model error


def test_a_sensor_set_that_misses_a_mode_is_refused(system, form):
    """Without the cart spring and with cart and bob sharing one damping, the cart's
    position is a pure integrator; a sensor that reads only rates cannot see it."""
    free = ConstrainedSystem(
        name="engine-test-cart-pendulum-free", independent=(s, x), dependent=(y,),
        velocities={s: sd, x: xd, y: yd},
        kinetic_energy=M * sd**2 / 2 + mb * (xd**2 + yd**2) / 2,
        potential_energy=mb * g * y, constraints=((x - s)**2 + y**2 - l**2,),
        parameters=PARAMS,
        **attach((DCMotor(s, i1, e1, La1, Ra1, ka1, kb1), DCMotor(x, i2, e2, La2, Ra2, ka2, kb2)),
                 velocities={s: sd, x: xd, y: yd},
                 forces={s: -c * sd, x: -cb * xd, y: -cb * yd}))
    # Every s is a rest point (no spring): the rest point is written down, not solved.
    eq = Equilibrium({s: 0.0, x: 0.0, y: -float(P[2]), i1: 0.0, i2: 0.0, e1: 0.0, e2: 0.0})
    des = design_lqr(free, P, eq, STATE, bryson_weights(TOL), bryson_weights(TOL_U))
    rows = SensorRows(des, free, TOL)
    with pytest.raises(UnobservableError, match="not observable"):
        check_sensors(des, rows, ("s_dot", "x_dot"))
    assert check_sensors(des, rows, ("s", "x")).observable
