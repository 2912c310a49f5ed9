"""Limits as unilateral constraints of the exact model (reduced_model.unilateral): the
located impact against the closed-form pendulum, the plastic impact law, the contact
held while its multiplier is compressive, the release located where it turns tensile,
a closed loop's limit in both forms with its energy balance, and the LCP of
simultaneous rows against an independent solution."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import nnls
from scipy.special import ellipk, ellipkinc

from reduced_model.constrained_system import ConstrainedSystem
from reduced_model.numeric import NumericModel
from reduced_model.unilateral import (HybridStepper, LimitRows, UnilateralLimit,
                                      integrate_hybrid, solve_lcp)

EPS = np.finfo(float).eps
REPO = Path(__file__).resolve().parents[1]

th, x, y, thd, xd, yd = sp.symbols("theta x y theta_dot x_dot y_dot", real=True)
tau = sp.Symbol("tau", real=True)
u_cmd = sp.Symbol("u_cmd", real=True)
m, g, l, J, T_lag = sp.symbols("m g l J T_lag", positive=True)
# Unround values; the bob's inertia J about the pivot besides the point mass at l.
M_, G_, L_, J_, T_ = 0.7, 9.81, 0.45, 0.01, 0.05
I_ = J_ + M_ * L_**2                  # inertia about the pivot
W0 = np.sqrt(M_ * G_ * L_ / I_)       # small-oscillation frequency, 1/s
THETA_L = 0.3                         # the joint's lower limit, rad


def pendulum(with_lag: bool) -> ConstrainedSystem:
    """A pendulum in redundant coordinates (theta, and the bob's x, y: two constraint
    rows), theta = 0 hanging down; with a torque tau on the hinge through a first-order
    lag T_lag tau' = u_cmd - tau (an actuator state) when `with_lag`."""
    extra = dict(forces={th: tau}, actuator_states=(tau,),
                 actuator_rates=((u_cmd - tau) / T_lag,), inputs=(u_cmd,)) if with_lag else {}
    return ConstrainedSystem(
        name="unilateral-test-pendulum" + ("-lag" if with_lag else ""),
        independent=(th,), dependent=(x, y), velocities={th: thd, x: xd, y: yd},
        kinetic_energy=J * thd**2 / 2 + m * (xd**2 + yd**2) / 2, potential_energy=m * g * y,
        constraints=(x - l * sp.sin(th), y + l * sp.cos(th)),
        parameters=(m, g, l, J) + ((T_lag,) if with_lag else ()), **extra)


def _stepper(nm, p, rows, form, h):
    mf = form == "multipliers"
    rhs = ((lambda z, u: nm.multiplier_rhs(z, u, p)) if mf
           else (lambda z, u: nm.redundant_rhs(z, u, p)))
    dim = len(nm.multiplier_state_order if mf else nm.state_order)
    return HybridStepper(nm, p, rows, multiplier_form=mf, rhs=rhs, linear=np.zeros(dim), h=h)


def _start(nm, p, q_guess, v_ind, form, act=()):
    q, res = nm.close_constraints(np.atleast_2d(q_guess), p)
    assert res.max() < 1e-14
    z = np.concatenate([q, np.atleast_2d(v_ind), np.atleast_2d(np.asarray(act, float))
                        .reshape(1, -1)], axis=1)
    return nm.to_multiplier_state(z, p) if form == "multipliers" else z


def _run(st, z0, u, duration, h, sample):
    return integrate_hybrid(st, z0, lambda t, z: np.tile(u, (len(z), 1)), duration=duration,
                            control_period=h, substeps=1, sample_period=sample)


@pytest.fixture(scope="module")
def free_pendulum():
    nm = NumericModel(pendulum(False))
    p = np.array([M_, G_, L_, J_])
    rows = LimitRows(nm, [UnilateralLimit("joint", "hinge", th, THETA_L, np.inf)])
    return nm, p, rows


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_pendulum_strikes_its_limit_at_the_closed_form_time_and_stays(free_pendulum, form):
    nm, p, rows = free_pendulum
    theta0 = 1.0
    # Released at rest from theta0, it reaches theta_L after (K(k) - F(phi_L, k)) / w0:
    # sin(theta/2) = k sn(w0 t', k) measured from the bottom, k = sin(theta0/2).
    k = np.sin(theta0 / 2)
    phi_l = np.arcsin(np.sin(THETA_L / 2) / k)
    t_exact = (ellipk(k**2) - ellipkinc(phi_l, k**2)) / W0
    q_guess = [theta0, L_ * np.sin(theta0), -L_ * np.cos(theta0)]
    errors = []
    for h in (2e-3, 1e-3):
        res = _run(_stepper(nm, p, rows, form, h), _start(nm, p, q_guess, [0.0], form),
                   np.zeros(0), 0.5, h, 0.05)
        events = res.extra["events"][0]
        assert [(e.kind, e.limit, e.side) for e in events] == [("impact", "hinge", "lower")]
        e = events[0]
        # The event function is zeroed to round-off at the located time (a few ulps of
        # theta_L = 0.3: |g| <= 4 eps, the Illinois iteration's stopping rule).
        assert e.residual <= 4 * EPS
        errors.append(abs(e.time - t_exact))
        # Plastic impact: the rate before, -sqrt(2 m g l (cos th_L - cos th0) / I), is the
        # whole jump; the kinetic energy lost is all of it, m g l (cos th_L - cos th0).
        drop = M_ * G_ * L_ * (np.cos(THETA_L) - np.cos(theta0))
        assert e.jump == pytest.approx(np.sqrt(2 * drop / I_), rel=1e-8)
        assert e.dissipated == pytest.approx(drop, rel=1e-8)
        # Gravity presses it onto the limit: it stays there at rest to round-off (a joint
        # limit is linear in q, an invariant RK4 keeps exactly).
        z_end = res.z[0, -1]
        assert abs(z_end[nm.layout.coords[0]] - THETA_L) <= 4 * EPS
        assert abs(z_end[nm.layout.vel_ind[0]]) <= 1e-12
    # The located time carries RK4's own error: about 1e-11 at h = 2 ms (w0 h = 0.009),
    # falling as h^4 (measured: 9.97e-12, 6.24e-13, ratio 16.0).
    assert errors[0] < 1e-10
    assert 12 < errors[0] / errors[1] < 20


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_pendulum_started_on_its_limit_is_held_until_the_torque_pulls_it_off(form):
    nm = NumericModel(pendulum(True))
    p = np.array([M_, G_, L_, J_, T_])
    rows = LimitRows(nm, [UnilateralLimit("joint", "hinge", th, THETA_L, np.inf)])
    # On the limit at rest, gravity pressing (m g l sin th_L = 0.913 N m); the held command
    # U lifts the torque as U (1 - exp(-t/T)), so the multiplier m g l sin th_L - tau(t)
    # turns tensile at t* = -T ln(1 - m g l sin th_L / U) = 0.047 s.
    U = 1.5
    press = M_ * G_ * L_ * np.sin(THETA_L)
    t_release = -T_ * np.log(1 - press / U)
    q_guess = [THETA_L, L_ * np.sin(THETA_L), -L_ * np.cos(THETA_L)]
    errors = []
    for h in (2e-3, 1e-3):
        st = _stepper(nm, p, rows, form, h)
        z0 = _start(nm, p, q_guess, [0.0], form, act=[0.0])
        # Starting on the limit with a pressing force is starting in contact: the
        # multiplier there is the gravity torque.
        assert st.contact_set(z0, np.array([[U]]), [0]) == [0]
        assert st.multipliers(z0, np.array([[0.0]]), [0])[0] == pytest.approx(press, rel=1e-12)
        res = _run(st, z0, np.array([U]), 0.1, h, 0.01)
        kinds = [(e.kind, e.time) for e in res.extra["events"][0]]
        assert [k for k, _ in kinds] == ["contact", "release"], kinds
        assert kinds[0][1] == 0.0
        errors.append(abs(kinds[1][1] - t_release))
        # The multiplier is zeroed at the located release to round-off of its size
        # (the iteration stops at 1e-14 relative; measured <= 4.4e-15 N m).
        assert res.extra["events"][0][1].residual <= 1e-14 * press
        # Held at the limit until then: theta stays at theta_L while in contact, and
        # leaves it after (the torque exceeds gravity's).
        samples = res.t < t_release - h
        th_idx = nm.layout.coords[0]
        assert np.all(np.abs(res.z[0, samples, th_idx] - THETA_L) <= 4 * EPS)
        assert res.z[0, -1, th_idx] > THETA_L + 1e-4
    # The located release carries RK4's error on the lag's exponential (h/T = 0.04):
    # measured 1.02e-9 at 2 ms, 6.33e-11 at 1 ms (both forms), as h^4 (ratio 16.0).
    assert errors[0] < 1e-8
    assert 12 < errors[0] / errors[1] < 20


def _direct_torque_pendulum():
    """The pendulum with the torque u_cmd applied directly (no lag): a held input that
    jumps at a control-period boundary changes the multiplier discontinuously there."""
    S = ConstrainedSystem(
        name="unilateral-test-pendulum-direct", independent=(th,), dependent=(x, y),
        velocities={th: thd, x: xd, y: yd},
        kinetic_energy=J * thd**2 / 2 + m * (xd**2 + yd**2) / 2, potential_energy=m * g * y,
        constraints=(x - l * sp.sin(th), y + l * sp.cos(th)), parameters=(m, g, l, J),
        forces={th: u_cmd}, inputs=(u_cmd,))
    nm = NumericModel(S)
    p = np.array([M_, G_, L_, J_])
    return nm, p, LimitRows(nm, [UnilateralLimit("joint", "hinge", th, THETA_L, np.inf)])


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_release_at_a_control_period_boundary_is_recorded(form):
    nm, p, rows = _direct_torque_pendulum()
    h, t_jump = 1e-3, 0.05
    st = _stepper(nm, p, rows, form, h)
    z0 = _start(nm, p, [THETA_L, L_ * np.sin(THETA_L), -L_ * np.cos(THETA_L)], [0.0], form)
    # Held on the limit by gravity (m g l sin th_L = 0.913 N m) until the held torque jumps
    # to 2 N m at the boundary t = 0.05 s: the multiplier turns tensile exactly there, so
    # the re-settle at the boundary drops the row; that is a release at t = 0.05 s.
    ctrl = lambda t, z: np.full((len(z), 1), 0.0 if t < t_jump - 1e-12 else 2.0)  # noqa: E731
    res = integrate_hybrid(st, z0, ctrl, duration=0.1, control_period=0.01, substeps=10,
                           sample_period=0.01)
    kinds = [(e.kind, e.time) for e in res.extra["events"][0]]
    assert [k for k, _ in kinds] == ["contact", "release"], kinds
    # The boundary's time is k * control_period: exact to round-off of 0.05.
    assert kinds[1][1] == pytest.approx(t_jump, abs=4 * EPS)
    # A release without an impulse leaves the rate continuous (jump 0).
    assert res.extra["events"][0][1].jump == 0.0
    assert res.z[0, -1, nm.layout.coords[0]] > THETA_L + 1e-4


def _crank_rocker(tmp_path):
    from reduced_model.mjcf import derive_mjcf
    # The example with the rocker's range narrowed to +-0.3 rad and no damping, so that
    # the energy balance has no other loss than the impact's.
    src = (REPO / "mjcf/examples/crank_rocker.xml").read_text()
    src = src.replace('range="-2.5 2.5"', 'range="-0.3 0.3"').replace('damping="0.002"',
                                                                        'damping="0"')
    path = tmp_path / "cr.xml"
    path.write_text(src)
    from harness.mechanisms.from_mjcf import exact_limits
    dm = derive_mjcf(path)
    nm = NumericModel(dm.system)
    # The import's own limits (range less margin), as validate --mjcf holds them.
    return dm, nm, LimitRows(nm, exact_limits(dm))


def test_a_closed_loop_limit_both_forms_agree_and_the_energy_balance_closes(tmp_path):
    dm, nm, rows = _crank_rocker(tmp_path)
    p = dm.parameters
    q0 = np.asarray(dm.reference.coordinates)
    out = {}
    for form in ("redundant", "multipliers"):
        for h in (1e-3, 5e-4):
            st = _stepper(nm, p, rows, form, h)
            z0 = _start(nm, p, q0, [2.0], form)
            res = _run(st, z0, np.zeros(len(dm.system.inputs)), 0.16, h, 0.02)
            E = np.array([sum(nm.energy_parts(res.z[:, j], p, multiplier_form=form ==
                                              "multipliers"))[0] for j in range(len(res.t))])
            events = res.extra["events"][0]
            assert [(e.kind, e.limit, e.side) for e in events] == [
                ("impact", "rocker", "lower")]
            # T + Pi now = T + Pi at the start - the impact's loss (no input, no damping).
            out[form, h] = (events[0], E[-1] - E[0] + res.extra["dissipated"][0],
                            res.z[0, -1, nm.layout.coords])
    for form in ("redundant", "multipliers"):
        (e1, r1, _), (e2, r2, _) = out[form, 1e-3], out[form, 5e-4]
        # The balance closes to RK4's error, falling as h^4 (measured over 0.16 s, h = 1,
        # 0.5, 0.25 ms: redundant 1.17e-11, 7.42e-13, 4.70e-14 J; multipliers 1.03e-10,
        # 6.44e-12, 4.04e-13 J; ratios 15.8-16.0).
        assert abs(r1) < 2e-9
        assert 10 < abs(r1) / max(abs(r2), 1e-300) < 22
        # The located time moves by RK4's error only between the two steps.
        assert abs(e1.time - e2.time) < 1e-9
    # The two forms agree on the event (time, jump, loss) to the steps' error, and the
    # loop then stays locked on the limit (a one-dof loop held by one row).
    a, b = out["redundant", 5e-4], out["multipliers", 5e-4]
    assert abs(a[0].time - b[0].time) < 1e-10
    assert a[0].jump == pytest.approx(b[0].jump, rel=1e-9)
    assert a[0].dissipated == pytest.approx(b[0].dissipated, rel=1e-9)
    assert np.max(np.abs(a[2] - b[2])) < 1e-9
    assert a[2][list(dm.system.coordinates).index(rows.limits[0].value)] == pytest.approx(-0.3,
                                                                                        abs=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_simultaneous_rows_solve_one_lcp_as_the_independent_nnls_solution(seed):
    # The plastic impact of rows with Delassus D = A W A^T is the LCP w = D x + q >= 0,
    # x >= 0, x.w = 0; with D = L L^T positive definite it is min ||L^T x + L^-1 q||
    # over x >= 0 (the QP's optimality conditions), which NNLS solves independently.
    rng = np.random.default_rng(seed)
    k = 2 + seed % 2
    A = rng.normal(size=(k, k + 1))
    Wm = rng.normal(size=(k + 1, k + 1))
    D = A @ (Wm @ Wm.T + 0.1 * np.eye(k + 1)) @ A.T
    q = rng.normal(size=k)
    x, w = solve_lcp(D, q)
    Lc = np.linalg.cholesky(D)
    ref, _ = nnls(Lc.T, -np.linalg.solve(Lc, q))
    np.testing.assert_allclose(x, ref, atol=1e-10 * max(1, np.abs(ref).max()))
    assert np.all(x >= 0) and np.all(w >= -1e-12) and abs(x @ w) < 1e-12


def test_two_rows_met_at_once_take_one_impulse_set_not_one_at_a_time():
    # Two rows of a coupled mass: hitting both at once with v- = (-1, -0.2) and
    # D = [[1, 0.8], [0.8, 1]]: the first row's impulse alone (x1 = 1) already sends the
    # second away (w2 = 0.8 - 0.2 > 0): the LCP's answer is that set, not both rows.
    D = np.array([[1.0, 0.8], [0.8, 1.0]])
    x, w = solve_lcp(D, np.array([-1.0, -0.2]))
    np.testing.assert_allclose(x, [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(w, [0.0, 0.6], atol=1e-15)
    # Both in: v- = (-1, -1): x = D^-1 (1, 1) = (1/1.8, 1/1.8).
    x, w = solve_lcp(D, np.array([-1.0, -1.0]))
    np.testing.assert_allclose(x, [1 / 1.8, 1 / 1.8], rtol=1e-14)
    np.testing.assert_allclose(w, [0.0, 0.0], atol=1e-15)


# A double pendulum (point masses m1, m2 on links l1, l2) in redundant coordinates: the
# joint angles th1, th2 and the second link's absolute angle phi = th1 + th2; a small
# inertia J2 on the second joint's relative rate keeps the full mass matrix regular.
th1, th2, phi, th1d, th2d, phid = sp.symbols("theta1 theta2 phi theta1_dot theta2_dot phi_dot",
                                             real=True)
m1, m2, l1, l2, J2 = sp.symbols("m1 m2 l1 l2 J2", positive=True)
P_DOUBLE = np.array([0.8, 0.5, 0.4, 0.3, 1e-3, 9.81])
A1, B2 = 0.2, 0.6          # th1 >= A1, th2 <= B2


def _double_pendulum_T(w1, w2, wphi, a1, aphi):
    vx = l1 * sp.cos(a1) * w1 + l2 * sp.cos(aphi) * wphi
    vy = l1 * sp.sin(a1) * w1 + l2 * sp.sin(aphi) * wphi
    return m1 * l1**2 * w1**2 / 2 + m2 * (vx**2 + vy**2) / 2 + J2 * w2**2 / 2


@pytest.fixture(scope="module")
def double_pendulum():
    system = ConstrainedSystem(
        name="unilateral-test-double-pendulum", independent=(th1, th2), dependent=(phi,),
        velocities={th1: th1d, th2: th2d, phi: phid},
        kinetic_energy=_double_pendulum_T(th1d, th2d, phid, th1, phi),
        potential_energy=-g * (m1 * l1 * sp.cos(th1) + m2 * (l1 * sp.cos(th1) + l2 * sp.cos(phi))),
        constraints=(phi - th1 - th2,), parameters=(m1, m2, l1, l2, J2, g))
    nm = NumericModel(system)
    rows = LimitRows(nm, [UnilateralLimit("joint", "j1", th1, A1, np.inf),
                          UnilateralLimit("joint", "j2", th2, -np.inf, B2)])
    # The reference: the mass matrix in the minimal coordinates (th1, th2), phi
    # substituted, from the same T by sympy (no engine code).
    a, b, wa, wb = sp.symbols("a b wa wb", real=True)
    T_min = _double_pendulum_T(wa, wb, wa + wb, a, a + b)
    M_min = sp.hessian(T_min, (wa, wb)).subs(dict(zip((m1, m2, l1, l2, J2), P_DOUBLE[:5])))
    M_fn = sp.lambdify((a, b), M_min, "numpy")
    return nm, rows, M_fn


def _plastic_by_enumeration(M, v, normals):
    """The plastic impact in minimal coordinates by enumerating the active sets of the
    rows n_i . v >= 0: for each set S, v+ = v + M^-1 N_S^T P_S with N_S v+ = 0; the one
    with P_S >= 0 and the other rows' n . v+ >= 0."""
    Minv = np.linalg.inv(M)
    k = len(normals)
    for size in range(k + 1):
        for S in __import__("itertools").combinations(range(k), size):
            N = normals[list(S)]
            P = (np.linalg.solve(N @ Minv @ N.T, -N @ v) if size else np.zeros(0))
            vp = v + (Minv @ N.T @ P if size else 0.0)
            if np.all(P >= -1e-14) and np.all(normals @ vp >= -1e-14):
                return vp, S
    raise AssertionError("no plastic impact")


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
# Rates (th1, th2) with both rows moving in (th1 down onto A1, th2 up onto B2): both take
# an impulse; only j1 (its impulse alone sends th2 out, to -0.55 rad/s: a row-by-row
# treatment starting from j2 would stop it too); only j2 (its impulse alone sends th1 out,
# to 0.17 rad/s: one starting from j1 would be wrong). M = [[0.352, 0.0945], [0.0945,
# 0.046]] there.
@pytest.mark.parametrize("rates, expected", [((-1.0, 3.0), (0, 1)), ((-1.0, 1.5), (0,)),
                                             ((-0.1, 1.0), (1,))])
def test_two_limits_met_at_once_are_one_plastic_impact(double_pendulum, form, rates,
                                                       expected):
    nm, rows, M_fn = double_pendulum
    p = P_DOUBLE
    st = _stepper(nm, p, rows, form, 1e-3)
    z = _start(nm, p, [A1, B2, A1 + B2], list(rates), form)
    assert np.all(np.abs(st.g(z)[0]) <= 4 * EPS)        # both on their limits
    z_plus, P, lost = st.impact(z, np.zeros((1, 0)), [0, 1])
    M = M_fn(A1, B2)
    normals = np.array([[1.0, 0.0], [0.0, -1.0]])   # d g / d(th1, th2): th1 - A1, B2 - th2
    v_ref, S = _plastic_by_enumeration(M, np.array(rates), normals)
    assert S == expected
    assert tuple(np.flatnonzero(P > 0)) == expected
    v_plus = z_plus[0, nm.layout.vel_ind]
    # The engine's LCP in its redundant coordinates against the enumeration in minimal
    # ones: the same velocities to round-off of the solves (M's condition ~ 1e3).
    np.testing.assert_allclose(v_plus, v_ref, rtol=0, atol=1e-12)
    # The loss is the kinetic energy's drop, (v- - v+)^T M (v- - v+) / 2.
    dv = np.array(rates) - v_ref
    assert lost == pytest.approx(0.5 * dv @ M @ dv, rel=1e-12)
    T0 = nm.energy_parts(z, p, multiplier_form=form == "multipliers")[0][0]
    T1 = nm.energy_parts(z_plus, p, multiplier_form=form == "multipliers")[0][0]
    assert T0 - T1 == pytest.approx(lost, rel=1e-10)


def test_a_spatial_tendon_limit_is_met_and_held_in_both_forms(tmp_path):
    from reduced_model.mjcf import derive_mjcf
    # A tether from a fixed site 0.3 m above the crank's pivot to the crank's end (0.1 m):
    # its length sqrt(c7 + c8 sin(crank)) is nonlinear in q, so its row has the bias term
    # w^T g_qq w. Started at 6 rad/s, the crank stretches it to its range's end, 0.36 m.
    src = (REPO / "mjcf/examples/crank_rocker.xml").read_text().replace('damping="0.002"',
                                                                        'damping="0"')
    src = src.replace('<geom fromto="0 0 0 0.1 0 0"/>',
                      '<geom fromto="0 0 0 0.1 0 0"/>\n      <site name="crank_end" pos="0.1 0 0"/>', 1)
    src = src.replace('<worldbody>', '<worldbody>\n    <site name="anchor" pos="0 0 0.3"/>')
    src = src.replace('</equality>', '</equality>\n  <tendon>\n    <spatial name="tether" '
                      'limited="true" range="0 0.36">\n      <site site="anchor"/>\n'
                      '      <site site="crank_end"/>\n    </spatial>\n  </tendon>')
    path = tmp_path / "tether.xml"
    path.write_text(src)
    dm = derive_mjcf(path)
    nm = NumericModel(dm.system)
    rows = LimitRows(nm, [UnilateralLimit(lim.kind, lim.name, lim.value, lim.range[0],
                                          lim.range[1]) for lim in dm.limits])
    p, q0 = dm.parameters, np.asarray(dm.reference.coordinates)
    tether = [k for k, lim in enumerate(rows.limits) if lim.name == "tether"][0]
    row = [r for r, k in enumerate(rows.limit_of) if k == tether and rows.side[r] == "upper"][0]
    out = {}
    for form in ("redundant", "multipliers"):
        for h in (1e-3, 5e-4):
            st = _stepper(nm, p, rows, form, h)
            res = _run(st, _start(nm, p, q0, [6.0], form), np.zeros(len(dm.system.inputs)),
                       0.12, h, 0.02)
            E = [sum(nm.energy_parts(res.z[:, j], p, multiplier_form=form == "multipliers"))[0]
                 for j in range(len(res.t))]
            (e,) = res.extra["events"][0]
            assert (e.kind, e.limit, e.side) == ("impact", "tether", "upper")
            # Located to round-off of the length (|g| <= 4 eps), held there to round-off
            # (the one-dof loop locks: no motion to drift along).
            assert e.residual <= 4 * EPS
            assert abs(st.g(res.z[:, -1])[0, row]) <= 4 * EPS
            out[form, h] = (e, E[-1] - E[0] + res.extra["dissipated"][0])
    for form in ("redundant", "multipliers"):
        (e1, r1), (e2, r2) = out[form, 1e-3], out[form, 5e-4]
        # The energy balance to RK4's error, as h^4 (measured over 0.12 s at h = 1, 0.5,
        # 0.25 ms: redundant 4.15e-12, 2.42e-13, 1.52e-14 J; multipliers 4.79e-11,
        # 3.02e-12, 1.93e-13 J; ratios 15.7-17.1).
        assert abs(r1) < 1e-9
        assert 10 < abs(r1) / max(abs(r2), 1e-300) < 22
        # The located time moves by RK4's error only between the steps (measured 4.2e-12,
        # 5.0e-12 s).
        assert abs(e1.time - e2.time) < 1e-10
    # The forms locate the impact alike (measured 8e-13 s apart at 1 ms) with the same
    # jump of the tether's rate (-0.681 m/s: it stops).
    a, b = out["redundant", 5e-4][0], out["multipliers", 5e-4][0]
    assert abs(a.time - b.time) < 1e-10
    assert a.jump == pytest.approx(b.jump, rel=1e-9)
    assert a.jump == pytest.approx(-0.6812, abs=1e-4)


def test_mujocos_events_must_match_the_exact_impacts_in_time_and_jump():
    from harness.comparison import (EVENT_JUMP_REL, EVENT_TIME_STEPS, event_window,
                                    events_agree, first_event_after)
    dt = 1e-4
    exact = [((0.1, "rocker", "lower", "impact", 4.0, 0.0),)]

    def mj(t, jump, side="lower", name="rocker"):
        return [((t, name, side, "entry", jump, 1e-3),)]
    within_t = 0.1 + 0.9 * EVENT_TIME_STEPS * dt
    assert events_agree(exact, mj(within_t, 4.0 * (1 + 0.9 * EVENT_JUMP_REL)), dt)[0]
    # Late by more than EVENT_TIME_STEPS steps, a jump off by more than EVENT_JUMP_REL, the
    # other side or limit, a missing or an extra entry: each differs.
    assert not events_agree(exact, mj(0.1 + 1.1 * EVENT_TIME_STEPS * dt, 4.0), dt)[0]
    assert not events_agree(exact, mj(0.1, 4.0 * (1 + 1.1 * EVENT_JUMP_REL)), dt)[0]
    assert not events_agree(exact, mj(0.1, 4.0, side="upper"), dt)[0]
    assert not events_agree(exact, mj(0.1, 4.0, name="crank"), dt)[0]
    assert not events_agree(exact, [()], dt)[0]
    assert not events_agree(exact, [mj(0.1, 4.0)[0] * 2], dt)[0]
    # The window and the first-order region around the exact impact at 0.1 s.
    t = np.arange(0, 0.2001, 0.01)
    w = event_window(t, exact, 0.015)[0]
    np.testing.assert_array_equal(np.flatnonzero(w), [9, 10, 11])
    after = first_event_after(t, exact, 0.015)[0]
    assert np.flatnonzero(after)[0] == 9 and after[-1]


def test_a_tolerance_and_the_event_check_are_not_windowed_and_no_case_is_vacuous():
    from harness.comparison import PairMetrics, VariableMetrics, windowed_samples
    from harness.pipeline.verdicts import passes, within_tolerance
    one = np.ones(3)
    # Three cases of a pair held to a tolerance of 0.01 rad: the windowed discrepancy
    # (what the verdict sees) is 0.001 on all three; over every sample, case 1 reaches
    # 0.05 inside the window (MuJoCo's rebound); case 2's entries miss the exact impacts.
    v = VariableMetrics(max=1e-3 * one, t_max=one, rms=one, extrap_max=one, numerr_a=one,
                        numerr_b=one, allowance=one)
    pr = PairMetrics(verdict=np.array(["consistent"] * 3, dtype=object),
                     failed_side=np.array([""] * 3, dtype=object), variables={"theta": v},
                     tolerance_max={"theta": np.array([1e-3, 5e-2, 1e-3])},
                     events_ok=np.array([True, True, False]))
    tol = {"theta": 1e-2}
    np.testing.assert_array_equal(within_tolerance(pr, tol), [True, False, True])
    np.testing.assert_array_equal(passes("mujoco_file~redundant", pr, tol),
                                  [True, False, False])
    # A gated pair's verdict already agrees; the events still enter its pass.
    np.testing.assert_array_equal(passes("mujoco~redundant", pr, tol), [True, True, False])
    # A case whose every compared sample is in the window keeps them all; the others
    # lose the windowed ones; a case running no sample stays empty.
    both = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [0, 0, 0, 0]], dtype=bool)
    near = np.array([[0, 1, 1, 0], [1, 1, 1, 1], [1, 1, 0, 0]], dtype=bool)
    np.testing.assert_array_equal(windowed_samples(both, near),
                                  [[1, 0, 0, 1], [1, 1, 1, 1], [0, 0, 0, 0]])


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_free_periods_run_whole_and_only_those_near_a_limit_are_stepped(tmp_path, form):
    # The crank-rocker thrown at 2 rad/s onto its rocker's -0.3 rad limit (one impact,
    # then held): with a period kernel (here the same RK4 steps in one call, counted) the
    # free periods clear of the limit run whole, and the result is the step-by-step one
    # (same steps: equal to round-off), its impact located the same.
    dm, nm, rows = _crank_rocker(tmp_path)
    p = dm.parameters
    h, T = 5e-4, 5e-3
    st = _stepper(nm, p, rows, form, h)
    z0 = _start(nm, p, np.asarray(dm.reference.coordinates), [2.0], form)
    calls = []

    def kernel(z, u, nsteps, stepper):
        # The compiled kernels step their argument in place: here it is clobbered
        # outright, so nothing may be read from it after the call.
        calls.append(len(z))
        out = z.copy()
        for _ in range(nsteps):
            out = stepper.step(out, u)
        z[:] = np.nan
        return out
    u0 = np.zeros((1, len(dm.system.inputs)))
    runs = [integrate_hybrid(st, z0, lambda t, z: np.tile(u0, (len(z), 1)), duration=0.16,
                             control_period=T, substeps=10, sample_period=0.02,
                             period_kernel=k) for k in (None, kernel)]
    (e0,), (e1,) = runs[0].extra["events"][0], runs[1].extra["events"][0]
    assert (e1.kind, e1.limit, e1.side) == ("impact", "rocker", "lower")
    assert e1.time == pytest.approx(e0.time, abs=1e-15)
    assert e1.jump == pytest.approx(e0.jump, rel=1e-12)
    np.testing.assert_allclose(runs[1].z, runs[0].z, rtol=0, atol=1e-12)
    # The kernel ran every period until the case came within twice its reach of the
    # limit (never after: in contact it steps); at least half of those before the impact.
    assert len(calls) >= 0.5 * e0.time / T
    assert len(calls) < e0.time / T + 1


def test_dependent_rows_moving_in_are_each_an_impact(free_pendulum):
    # Two limits on the same hinge at the same bound (equal gradients: a singular
    # Delassus matrix, as the Robotiq's two driver rows): the plastic impulse is unique
    # in sum only and the LCP puts it on one row, but both rows move in and MuJoCo sees
    # both enter, so both are impacts; the loss is counted once.
    nm, p, _ = free_pendulum
    rows = LimitRows(nm, [UnilateralLimit("joint", "a", th, THETA_L, np.inf),
                          UnilateralLimit("joint", "b", th, THETA_L, np.inf)])
    h, theta0 = 1e-3, 1.0
    res = _run(_stepper(nm, p, rows, "redundant", h),
               _start(nm, p, [theta0, L_ * np.sin(theta0), -L_ * np.cos(theta0)], [0.0],
                      "redundant"), np.zeros(0), 0.5, h, 0.05)
    ev = res.extra["events"][0]
    assert sorted((e.kind, e.limit) for e in ev) == [("impact", "a"), ("impact", "b")]
    drop = M_ * G_ * L_ * (np.cos(THETA_L) - np.cos(theta0))
    # Each row's rate jumps by the whole pre-impact rate (plastic), the loss once.
    for e in ev:
        assert e.jump == pytest.approx(np.sqrt(2 * drop / I_), rel=1e-8)
    assert sum(e.dissipated for e in ev) == pytest.approx(drop, rel=1e-8)


@pytest.mark.parametrize("exc, label", [("LCPError", "lcp_failed"), ("ZenoError", "zeno"),
                                        ("LinAlgError", "singular_contact")])
def test_a_numerical_failure_fails_its_case_only(free_pendulum, monkeypatch, exc, label):
    # Two cases falling onto the limit at different times; the first impact (of the case
    # that strikes first) raises the failure: that case fails alone, named, frozen at
    # its period's start, and the other runs on to its own impact.
    import reduced_model.unilateral as uni
    error = np.linalg.LinAlgError if exc == "LinAlgError" else getattr(uni, exc)
    nm, p, rows = free_pendulum
    h = 1e-3
    st = _stepper(nm, p, rows, "redundant", h)
    z0 = np.concatenate([_start(nm, p, [a, L_ * np.sin(a), -L_ * np.cos(a)], [0.0],
                                "redundant") for a in (0.6, 1.0)])
    real, calls = uni.HybridStepper.impact, []

    def impact(self, z, u, cand):
        calls.append(1)
        if len(calls) == 1:
            raise error("made to fail")
        return real(self, z, u, cand)
    monkeypatch.setattr(uni.HybridStepper, "impact", impact)
    res = _run(st, z0, np.zeros(0), 0.5, h, 0.05)
    # theta0 = 0.6 strikes first (the shorter fall): it fails; theta0 = 1.0 goes on.
    assert list(res.failure) == [label, ""]
    assert 0 < res.failed_at[0] < 0.5 and np.isnan(res.failed_at[1])
    assert res.extra["events"][0] == []
    assert [e.kind for e in res.extra["events"][1]] == ["impact"]


def test_the_event_locator_stops_on_a_non_finite_value():
    from reduced_model.unilateral import _illinois
    # f = 0.5 - theta, but NaN beyond theta = 0.3: a NaN is on neither side, so the
    # search stops with no root (theta NaN) instead of bracketing towards it.
    th, ft = _illinois(lambda t: 0.5 - t if t < 0.3 else np.nan, 0.5, -0.5, tol=1e-15)
    assert np.isnan(th) and np.isnan(ft)
    th, _ = _illinois(lambda t: 0.5 - t, 0.5, np.nan, tol=1e-15)
    assert np.isnan(th)
    # A finite f: the root to round-off.
    th, ft = _illinois(lambda t: 0.5 - t, 0.5, -0.5, tol=1e-15)
    assert th == pytest.approx(0.5, abs=1e-15) and abs(ft) <= 1e-15


def test_the_lcp_is_solved_in_scaled_rows_and_by_its_qp_above_eight_rows(monkeypatch):
    import reduced_model.unilateral as uni
    # Rows of very different scale (a light link's row and a heavy one's): D =
    # diag(1e-8, 1e4), q = (-1e-12, -1). Both rows press: x = (1e-4, 1e-4) exactly. An
    # unscaled tolerance of 1e-12 x max|D| = 1e-8 took x_0 = 0 (its w_0 = -1e-12 looked
    # complementary); in rows scaled by sqrt(D_ii) it is found.
    x, w = solve_lcp(np.diag([1e-8, 1e4]), np.array([-1e-12, -1.0]))
    np.testing.assert_allclose(x, [1e-4, 1e-4], rtol=1e-12)
    # Twelve rows: the QP (NNLS) against the exact enumeration (forced) of the same LCP,
    # with some rows pressed and some free.
    rng = np.random.default_rng(4)
    A = rng.normal(size=(12, 12))
    D = A @ A.T + 0.1 * np.eye(12)
    x_true = np.where(rng.random(12) < 0.5, rng.random(12) + 0.1, 0.0)
    w_true = np.where(x_true > 0, 0.0, rng.random(12) + 0.1)
    q = w_true - D @ x_true
    x_qp, w_qp = solve_lcp(D, q)
    monkeypatch.setattr(uni, "LCP_ENUMERATE_ROWS", 12)
    x_en, w_en = solve_lcp(D, q)
    # The LCP of a positive definite D has one solution: both find it, to the solves'
    # round-off (cond(D) ~ 1e3 here: 1e-10 leaves three orders).
    np.testing.assert_allclose(x_en, x_true, atol=1e-10)
    np.testing.assert_allclose(x_qp, x_true, atol=1e-10)
    np.testing.assert_allclose(w_qp, w_true, atol=1e-10)


def test_an_active_row_drifted_off_its_limit_stays_in_contact(free_pendulum):
    # Held on its limit by gravity, a row whose g has drifted to +2e-9 (past ON_LIMIT =
    # 1e-9: a tendon row held for a long contact drifts at the integrator's error) is
    # still pressed: the settle keeps it active (it was dropped, without an event).
    from reduced_model.unilateral import ON_LIMIT, _Case, _Runner
    nm, p, rows = free_pendulum
    st = _stepper(nm, p, rows, "redundant", 1e-3)
    a = THETA_L + 2 * ON_LIMIT
    z = _start(nm, p, [a, L_ * np.sin(a), -L_ * np.cos(a)], [0.0], "redundant")
    case = _Case(active=[0])
    _Runner(st).settle(case, z, np.zeros((1, 0)), 0.1)
    assert case.active == [0] and case.events == []
    # A row not active at that distance is off its limit: not a candidate.
    case = _Case()
    _Runner(st).settle(case, z, np.zeros((1, 0)), 0.1)
    assert case.active == [] and case.events == []


def test_a_study_without_the_event_window_warns_of_limit_events():
    from harness.comparison import limit_event_warning
    events = [(), ((0.1, "rocker", "lower", "impact", 4.0, 0.0),),
              ((0.0, "rocker", "lower", "contact", 0.0, 0.0),)]
    text = limit_event_warning(events, "tune")
    # Two of the three cases meet the limit (an impact; a contact from the start).
    assert text.startswith("2 of 3 cases meet a joint or tendon limit") and "tune" in text
    assert limit_event_warning([(), ()], "tune") is None
    assert limit_event_warning(None, "tune") is None


def test_an_impacts_rate_change_is_recorded_at_the_delays_mujoco_measures_at(free_pendulum):
    from harness.comparison import EVENT_WINDOW_STEPS, events_agree
    nm, p, rows = free_pendulum
    h, theta0, d = 1e-3, 1.0, 0.01
    st = _stepper(nm, p, rows, "redundant", h)
    z0 = _start(nm, p, [theta0, L_ * np.sin(theta0), -L_ * np.cos(theta0)], [0.0],
                "redundant")
    res = integrate_hybrid(st, z0, lambda t, z: np.zeros((len(z), 0)), duration=0.5,
                           control_period=h, substeps=1, sample_period=0.05, probes=(d,))
    (e,) = res.extra["events"][0]
    # Held at rest on the limit after the plastic impact: the rate change 10 ms on is the
    # whole jump, to round-off (the rate after it is zero to 1e-12, the held test's).
    assert e.rates_after.keys() == {d}
    assert e.rates_after[d] == pytest.approx(e.jump, abs=1e-12)
    # The verdict compares MuJoCo's jump, read EVENT_WINDOW_STEPS steps after its entry,
    # with the exact change over that delay when recorded: here 3.0 (the row moving on
    # after the impact) against an instantaneous 4.0.
    dt = d / EVENT_WINDOW_STEPS
    exact = [((0.1, "rocker", "lower", "impact", 4.0, 0.0, {d: 3.0}),)]

    def mj(jump):
        return [((0.1, "rocker", "lower", "entry", jump, 1e-3),)]
    assert events_agree(exact, mj(3.0), dt)[0]
    assert not events_agree(exact, mj(4.0), dt)[0]
    # Without a recorded delay: the instantaneous jump.
    assert events_agree([(exact[0][0][:6],)], mj(4.0), dt)[0]


@pytest.fixture(scope="module")
def coupled_rows(double_pendulum):
    # The double pendulum with both rows pressed by gravity and coupled positively:
    # th1 <= C1 (at th1 = -0.2 gravity pulls th1 up, onto it) and th2 >= C2 (phi = th1 +
    # th2 = 0.3 > 0 is pulled down, th2 onto it). M's off-diagonal term is positive, so
    # M^-1's is negative: an impulse pushing th2 up (its row struck) moves th1 down, off
    # its limit, and one pushing th1 down moves th2 up, off its own: each row's impact
    # kicks the other off (the 2F-85's two couplers).
    nm = double_pendulum[0]
    rows = LimitRows(nm, [UnilateralLimit("joint", "j1", th1, -np.inf, C1),
                          UnilateralLimit("joint", "j2", th2, C2, np.inf)])
    return nm, rows


C1, C2 = -0.2, 0.5          # th1 <= C1, th2 >= C2


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_row_kicked_off_by_anothers_impact_is_released_and_returns(coupled_rows, form,
                                                                     monkeypatch):
    from reduced_model.unilateral import AT_REST, ON_LIMIT, _Runner
    nm, rows = coupled_rows
    p, h = P_DOUBLE, 1e-3
    st = _stepper(nm, p, rows, form, h)
    # th1 on its limit at rest (held by gravity), th2 0.05 rad above its own, falling
    # onto it at ~1 rad/s.
    z0 = _start(nm, p, [C1, C2 + 0.05, C1 + C2 + 0.05], [0.0, -1.0], form)
    # Every check of the held rows (each step's end of a case in contact, check_held)
    # sees them on their limits at rest: |g| <= ON_LIMIT, |rate| <= AT_REST.
    worst = []
    check = _Runner.check_held

    def spy(self, case, z, t):
        if case.active:
            g, gd = self.s.g(z)[0], self.s.gdot(z)[0]
            worst.append(max(max(abs(g[r]) / ON_LIMIT, abs(gd[r]) / AT_REST)
                             for r in case.active))
        return check(self, case, z, t)
    monkeypatch.setattr(_Runner, "check_held", spy)
    # The hops shrink by the coupling ratio (~0.58 here) and accumulate at t ~ 1.439 s
    # (measured: ~70 events); 1.5 s runs past it.
    res = _run(st, z0, np.zeros(0), 1.5, h, 0.01)
    assert res.failure[0] == ""          # no zeno, no contact_drift
    events = [(e.kind, e.limit) for e in res.extra["events"][0]]
    # j1 is held from t = 0 ('contact'); j2's impact kicks it off (a release at that
    # instant), it returns (an impact), whose impulse kicks j2 off, ... each hop shorter
    # by the coupling ratio until a hop's flight is below HOP_FRACTION of a step, taken
    # as its accumulation point: both held.
    assert events[:3] == [("contact", "j1"), ("impact", "j2"), ("release", "j1")]
    assert ("impact", "j1") in events[3:]
    ev = res.extra["events"][0]
    # Each release is at the instant of the other row's impact that kicked it off.
    for k, e in enumerate(ev):
        if e.kind == "release":
            assert ev[k - 1].kind == "impact" and ev[k - 1].limit != e.limit
            assert ev[k - 1].time == e.time
    # The run ends with the hop captured: an impact (no release after it), both held.
    assert ev[-1].kind == "impact" and len(ev) > 10
    assert worst and max(worst) <= 1.0
    # Both rows end on their limits at rest (sampled states).
    zf = res.z[:, -1]
    assert np.all(np.abs(st.g(zf)[0]) <= ON_LIMIT)
    assert np.all(np.abs(st.gdot(zf)[0]) <= AT_REST)
    # T + Pi now = T + Pi at the start - the impacts' losses (no input, no damping), to
    # RK4's error over the free flights: measured -2.6e-14 (redundant), -2.5e-14 J
    # (multipliers) against 0.0465 J lost over 77 events; 1e-8 J is ~4e5 times that, a
    # margin for other platforms' round-off, and ~2e-7 of the loss.
    mf = form == "multipliers"
    E = [sum(nm.energy_parts(res.z[:, j], p, multiplier_form=mf))[0] for j in (0, -1)]
    assert abs(E[1] - E[0] + res.extra["dissipated"][0]) < 1e-8


def test_a_held_row_not_at_rest_on_its_limit_is_released_or_fails_its_case(free_pendulum):
    # The check of every step's end (check_held): a row in contact with a separating rate
    # is released there (an event, a free row again); one off its limit or moving into
    # it fails the case as contact_drift, never drifting silently.
    from reduced_model.unilateral import (NUMERICAL_FAILURES, ON_LIMIT, ContactDriftError,
                                          _Case, _Runner)
    nm, p, rows = free_pendulum
    st = _stepper(nm, p, rows, "redundant", 1e-3)
    a = THETA_L
    on = [a, L_ * np.sin(a), -L_ * np.cos(a)]
    case = _Case(active=[0])
    _Runner(st).check_held(case, _start(nm, p, on, [0.1], "redundant"), 0.2)
    assert case.active == [] and [(e.kind, e.time) for e in case.events] == [("release", 0.2)]
    for q, rate in ((on, -0.1), ([a + 2 * ON_LIMIT, L_ * np.sin(a + 2 * ON_LIMIT),
                                  -L_ * np.cos(a + 2 * ON_LIMIT)], 0.0)):
        with pytest.raises(ContactDriftError):
            _Runner(st).check_held(_Case(active=[0]), _start(nm, p, q, [rate], "redundant"), 0.2)
    assert NUMERICAL_FAILURES[ContactDriftError] == "contact_drift"
    # At rest on its limit: nothing happens.
    case = _Case(active=[0])
    _Runner(st).check_held(case, _start(nm, p, on, [0.0], "redundant"), 0.2)
    assert case.active == [0] and case.events == []
