"""Dry friction as switching constraints of the exact model (reduced_model.dry_friction):
a block on a slope against its closed form (stuck for ever; launched up-slope, stopping
at the closed-form time, then sticking or sliding back), a closed loop with more
friction rows than freedoms (its lock held exactly while the linear programme is
feasible, the breakaway generalized force against an independent finite-difference
value, the two forms agreeing, the energy balance with the friction's work), and the
box problem against an independent linear programme."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import linprog

from reduced_model.constrained_system import ConstrainedSystem
from reduced_model.dry_friction import (FrictionRow, FrictionRows, FrictionStepper, Mode,
                                        box_friction, integrate_friction, stick_margin)
from reduced_model.numeric import NumericModel

EPS = np.finfo(float).eps
REPO = Path(__file__).resolve().parents[1]

s_, x_, y_, sd, xd, yd = sp.symbols("s x y s_dot x_dot y_dot", real=True)
m_s, g_s, alpha_s = sp.symbols("m g alpha", positive=True)
M_, G_, ALPHA = 0.8, 9.81, 0.35      # kg, m/s^2, rad: m g sin(alpha) = 2.69 N


def slope() -> ConstrainedSystem:
    """A block on an incline in redundant coordinates: s along the slope (up positive),
    its position x, y with the two constraint rows x = s cos(alpha), y = s sin(alpha).
    Half its mass is carried on s, half on (x, y) (the multiplier form needs a regular
    mass matrix in all three): m along the slope either way."""
    return ConstrainedSystem(
        name="dry-friction-test-slope", independent=(s_,), dependent=(x_, y_),
        velocities={s_: sd, x_: xd, y_: yd},
        kinetic_energy=m_s * (sd**2 + xd**2 + yd**2) / 4, potential_energy=m_s * g_s * y_,
        constraints=(x_ - s_ * sp.cos(alpha_s), y_ - s_ * sp.sin(alpha_s)),
        parameters=(m_s, g_s, alpha_s))


def _stepper(nm, p, rows, form, h):
    mf = form == "multipliers"
    rhs = ((lambda z, u: nm.multiplier_rhs(z, u, p)) if mf
           else (lambda z, u: nm.redundant_rhs(z, u, p)))
    dim = len(nm.multiplier_state_order if mf else nm.state_order)
    return FrictionStepper(nm, p, rows, multiplier_form=mf, rhs=rhs, linear=np.zeros(dim), h=h)


def _start(nm, p, q_guess, v_ind, form):
    q, res = nm.close_constraints(np.atleast_2d(q_guess), p)
    assert res.max() < 1e-14
    z = np.concatenate([q, np.atleast_2d(v_ind)], axis=1)
    return nm.to_multiplier_state(z, p) if form == "multipliers" else z


def _run(st, z0, u, duration, h, sample):
    return integrate_friction(st, z0, lambda t, z: np.tile(u, (len(z), 1)),
                              duration=duration, control_period=h, substeps=1,
                              sample_period=sample)


@pytest.fixture(scope="module")
def block():
    nm = NumericModel(slope())
    p = np.array([M_, G_, ALPHA])
    return nm, p


def _rows(nm, F):
    return FrictionRows(nm, [FrictionRow("joint", "slide", s_, F)])


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_block_held_by_friction_stays_stuck_with_the_gravity_force(block, form):
    nm, p = block
    F = 3.1                                      # > m g sin(alpha) = 2.694 N
    st = _stepper(nm, p, _rows(nm, F), form, 1e-2)
    z0 = _start(nm, p, [0.2, 0.2 * np.cos(ALPHA), 0.2 * np.sin(ALPHA)], [0.0], form)
    res = _run(st, z0, np.zeros(0), 2.0, 1e-2, 0.1)
    assert res.extra["events"][0] == []
    assert res.extra["modes"][0] == Mode((), (0,))
    # The holding force is the lock's multiplier: exactly m g sin(alpha) up the slope
    # (one row, one freedom: unique), to round-off of the 2.7 N it balances.
    tau = st.holding_forces(res.z[0, -1:], np.zeros((1, 0)), Mode((), (0,)))[0, 0]
    assert tau == pytest.approx(M_ * G_ * np.sin(ALPHA), rel=1e-13)
    # Stuck: the block has not moved (the locked acceleration is zero to round-off, and
    # RK4 integrates it as such).
    s_idx = nm.layout.coords[0]
    assert np.max(np.abs(res.z[0, :, s_idx] - 0.2)) <= 1e-14
    assert res.extra["friction_work"][0] == 0.0


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
@pytest.mark.parametrize("F", [3.1, 1.2])     # holds it (> 2.694 N), or not
def test_a_block_launched_up_the_slope_stops_at_the_closed_form_time(block, form, F):
    nm, p = block
    v0, s0, h = 1.3, 0.1, 1e-2
    gs = G_ * np.sin(ALPHA)
    a_up = gs + F / M_                           # deceleration while sliding up
    t1 = v0 / a_up
    s1 = s0 + v0**2 / (2 * a_up)
    st = _stepper(nm, p, _rows(nm, F), form, h)
    z0 = _start(nm, p, [s0, s0 * np.cos(ALPHA), s0 * np.sin(ALPHA)], [v0], form)
    res = _run(st, z0, np.zeros(0), 1.0, h, h)
    events = res.extra["events"][0]
    holds = M_ * gs <= F
    assert [e.kind for e in events] == (["stick"] if holds else ["reversal"])
    e = events[0]
    # The motion is quadratic in t in every stretch (a constant force along a straight
    # line), which RK4 integrates exactly: the located time carries only the Illinois
    # iteration's round-off (|v| <= 4 eps v0 at the root) and the event function's
    # rounding, far inside 1e-13 s.
    assert abs(e.time - t1) < 1e-13
    assert e.residual <= 4 * EPS * v0
    s_idx = nm.layout.coords[0]
    t = res.t
    exact = np.where(t < t1, s0 + v0 * t - a_up * t**2 / 2,
                     s1 if holds else s1 - (gs - F / M_) * (t - t1)**2 / 2)
    # Positions in closed form to round-off of the ~0.2 m they span (RK4 exact on
    # quadratics; the located stop splits the one step that holds it).
    assert np.max(np.abs(res.z[0, :, s_idx] - exact)) < 1e-13
    # The friction's work: F times the path length, up then (when it slides back) down.
    path = (s1 - s0) + (0.0 if holds else s1 - exact[-1])
    assert res.extra["friction_work"][0] == pytest.approx(F * path, rel=1e-13)


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_lagging_torque_breaks_the_lock_at_the_located_closed_form_time(form):
    # The pendulum of tests/test_unilateral.py hanging at rest (no gravity torque there)
    # with hinge friction F, and the torque tau(t) = U (1 - exp(-t/T)) of its lag: stuck
    # while tau <= F, slipping at t* = -T ln(1 - F/U) (the margin rho = 1 - tau/F
    # crosses zero inside a step: the Illinois root on rho).
    from test_unilateral import M_ as Mp, G_ as Gp, L_ as Lp, J_ as Jp, T_ as Tp
    from test_unilateral import pendulum, th
    nm = NumericModel(pendulum(True))
    p = np.array([Mp, Gp, Lp, Jp, Tp])
    F, U = 0.4, 1.5
    rows = FrictionRows(nm, [FrictionRow("joint", "hinge", th, F)])
    t_slip = -Tp * np.log(1 - F / U)
    errors = []
    for h in (2e-3, 1e-3):
        mf = form == "multipliers"
        rhs = ((lambda z, u: nm.multiplier_rhs(z, u, p)) if mf
               else (lambda z, u: nm.redundant_rhs(z, u, p)))
        dim = len(nm.multiplier_state_order if mf else nm.state_order)
        st = FrictionStepper(nm, p, rows, multiplier_form=mf, rhs=rhs,
                             linear=np.zeros(dim), h=h)
        q, _ = nm.close_constraints(np.array([[0.0, 0.0, -Lp]]), p)
        z0 = np.concatenate([q, [[0.0, 0.0]]], axis=1)
        z0 = nm.to_multiplier_state(z0, p) if mf else z0
        res = _run(st, z0, np.array([U]), 0.1, h, 0.01)
        ev = res.extra["events"][0]
        assert [(e.kind, e.side) for e in ev] == [("slip", "positive")]
        # rho is zeroed at the located time to the iteration's stopping rule (1e-14).
        assert ev[0].residual <= 1e-14
        errors.append(abs(ev[0].time - t_slip))
        # Stuck until then, to round-off.
        before = res.t < t_slip - h
        assert np.all(np.abs(res.z[0, before, nm.layout.coords[0]]) <= 1e-15)
    # The located time carries RK4's error on the lag's exponential (h/T = 0.04), as h^4
    # (measured 3.19e-10 at 2 ms, 2.04e-11 at 1 ms in both forms: ratio 15.7).
    assert errors[0] < 1e-8
    assert 12 < errors[0] / errors[1] < 20, errors


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_block_sliding_onto_a_limit_takes_the_plastic_impact_and_is_held(block, form):
    # Friction F < m g sin(alpha): from rest at s0 the block slides down at
    # a = g sin(alpha) - F/m onto a limit at s = 0, reached at t = sqrt(2 s0 / a) at the
    # speed a t; the impact is plastic (it loses m v^2 / 2) and the block is then held by
    # the limit and its friction together (two rows, one freedom: redundant).
    from reduced_model.unilateral import UnilateralLimit
    nm, p = block
    F, s0, h = 1.2, 0.05, 1e-2
    a = G_ * np.sin(ALPHA) - F / M_
    t_hit = np.sqrt(2 * s0 / a)
    rows = FrictionRows(nm, [FrictionRow("joint", "slide", s_, F)],
                        limits=[UnilateralLimit("joint", "slide", s_, 0.0, np.inf)])
    st = _stepper(nm, p, rows, form, h)
    z0 = _start(nm, p, [s0, s0 * np.cos(ALPHA), s0 * np.sin(ALPHA)], [0.0], form)
    res = integrate_friction(st, z0, lambda t, z: np.zeros((len(z), 0)), duration=0.5,
                             control_period=h, substeps=1, sample_period=h, probes=(0.05,))
    ev = res.extra["events"][0]
    assert [(e.kind, e.limit) for e in ev] == [("slip", "slide"), ("impact", "slide"),
                                              ("stick", "slide")]
    # The impact's probe 0.05 s later (the verdict's delayed jump): the block is at rest
    # on the limit, so the rate changed by the whole pre-impact speed, as at the impact.
    assert ev[1].rates_after[0.05] == pytest.approx(a * t_hit, rel=1e-12)
    # Quadratic motion, integrated exactly by RK4: the located impact to round-off.
    assert abs(ev[1].time - t_hit) < 1e-13
    assert ev[1].jump == pytest.approx(a * t_hit, rel=1e-12)
    assert ev[1].dissipated == pytest.approx(M_ * (a * t_hit)**2 / 2, rel=1e-12)
    assert res.extra["friction_work"][0] == pytest.approx(F * s0, rel=1e-12)
    s_idx = nm.layout.coords[0]
    after = res.t > t_hit
    assert np.max(np.abs(res.z[0, after, s_idx])) < 1e-15
    assert res.extra["modes"][0].active and res.extra["modes"][0].stuck == (0,)


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_pendulum_pressed_on_its_limit_leaves_it_when_the_torque_passes_press_plus_friction(
        form):
    # The lagging pendulum on its limit theta_L at rest, gravity pressing with
    # P = m g l sin(theta_L), hinge friction F: the limit's multiplier mu >= 0 and the
    # friction |tau_f| <= F together balance P - tau(t) (two rows, one freedom). Both
    # can while tau(t) <= P + F; at tau = P + F (t* = -T ln(1 - (P + F)/U)) the limit lets
    # go and the hinge slips at once, located on the held set's LP margin.
    from test_unilateral import M_ as Mp, G_ as Gp, L_ as Lp, J_ as Jp, T_ as Tp, THETA_L
    from test_unilateral import pendulum, th
    from reduced_model.unilateral import UnilateralLimit
    nm = NumericModel(pendulum(True))
    p = np.array([Mp, Gp, Lp, Jp, Tp])
    F, U = 0.2, 1.5
    press = Mp * Gp * Lp * np.sin(THETA_L)
    rows = FrictionRows(nm, [FrictionRow("joint", "hinge", th, F)],
                        limits=[UnilateralLimit("joint", "hinge", th, THETA_L, np.inf)])
    t_leave = -Tp * np.log(1 - (press + F) / U)
    errors = []
    for h in (2e-3, 1e-3):
        mf = form == "multipliers"
        rhs = ((lambda z, u: nm.multiplier_rhs(z, u, p)) if mf
               else (lambda z, u: nm.redundant_rhs(z, u, p)))
        dim = len(nm.multiplier_state_order if mf else nm.state_order)
        st = FrictionStepper(nm, p, rows, multiplier_form=mf, rhs=rhs,
                             linear=np.zeros(dim), h=h)
        q, _ = nm.close_constraints(np.array([[THETA_L, Lp * np.sin(THETA_L),
                                               -Lp * np.cos(THETA_L)]]), p)
        z0 = np.concatenate([q, [[0.0, 0.0]]], axis=1)
        z0 = nm.to_multiplier_state(z0, p) if mf else z0
        res = _run(st, z0, np.array([U]), 0.12, h, 0.01)
        ev = res.extra["events"][0]
        # In contact from the start (pressed beyond what friction alone holds), then the
        # limit's release and the hinge's slip together.
        assert ev[0].kind == "contact" and ev[0].time == 0.0
        assert sorted(e.kind for e in ev[1:]) == ["release", "slip"], ev
        assert ev[1].time == ev[2].time
        assert [e.side for e in ev[1:] if e.kind == "slip"] == ["positive"]
        errors.append(abs(ev[1].time - t_leave))
        before = res.t < t_leave - h
        assert np.all(np.abs(res.z[0, before, nm.layout.coords[0]] - THETA_L) <= 4 * EPS)
        assert res.z[0, -1, nm.layout.coords[0]] > THETA_L + 1e-4
    # RK4's error on the lag's exponential, falling as h^4 (measured 1.48e-9 at 2 ms,
    # 9.12e-11 at 1 ms in both forms: ratio 16.2).
    assert errors[0] < 1e-8
    assert 12 < errors[0] / errors[1] < 20, errors


# -- a closed loop with redundant friction rows --------------------------------------------
F_LOOP = (0.012, 0.008, 0.01)        # N m on the crank, coupler and rocker hinges


@pytest.fixture(scope="module")
def loop():
    from reduced_model.mjcf import derive_mjcf
    # The crank-rocker without damping (the energy balance then has no other loss than
    # the friction's); its rocker's range is wide enough not to be reached here.
    src = (REPO / "mjcf/examples/crank_rocker.xml").read_text()
    src = src.replace('damping="0.002"', 'damping="0"')
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "cr.xml"
        path.write_text(src)
        dm = derive_mjcf(path)
    nm = NumericModel(dm.system)
    coords = list(dm.system.coordinates)
    rows = FrictionRows(nm, [FrictionRow("joint", str(c), c, F)
                             for c, F in zip(coords, F_LOOP)])
    return dm, nm, rows


def _loop_statics(dm, nm, p, q0):
    """Independently of the engine's terms: dq_j/d crank and the gravity-and-spring
    generalized force on the crank at q0, by central differences on the closed loop."""
    d = 1e-5
    qs, Pis = [], []
    for k in (-1, 1):
        guess = np.array(q0, float)
        guess[0] += k * d
        q, res = nm.close_constraints(guess[None], p)
        assert res.max() < 1e-14
        qs.append(q[0])
        w = np.zeros((1, len(q0)))
        Pis.append(nm.energy(q, w, p)[0, 1])
    dq = (qs[1] - qs[0]) / (2 * d)
    Qg = -(Pis[1] - Pis[0]) / (2 * d)
    return dq, Qg


@pytest.mark.slow
def test_the_redundant_lock_holds_while_the_programme_is_feasible(loop):
    dm, nm, rows = loop
    p = dm.parameters
    q0 = np.asarray(dm.reference.coordinates, float)
    dq, Qg = _loop_statics(dm, nm, p, q0)
    # Breakaway of a one-freedom chain: the friction forces tau_j must balance the
    # generalized force Q = u + Qg on the crank through sum_j tau_j dq_j/dcrank = -Q,
    # |tau_j| <= F_j: feasible iff |Q| <= sum_j F_j |dq_j/dcrank|, and the smallest
    # max_j |tau_j|/F_j is |Q| / sum_j F_j |dq_j|, so rho = 1 - |Q|/sum F_j|dq_j|.
    limit = float(np.sum(np.array(F_LOOP) * np.abs(dq)))
    assert limit > 0.02      # three rows, each carrying its share
    for form in ("redundant", "multipliers"):
        st = _stepper(nm, p, rows, form, 1e-3)
        z0 = _start(nm, p, q0, [0.0], form)
        for frac in (-1.5, -0.99, -0.3, 0.2, 0.99, 1.01):
            u = -Qg + frac * limit
            rho = st.margin(z0, np.array([[u]]), Mode((), (0, 1, 2)))
            # Central differences at d = 1e-5 carry ~1e-10 relative error.
            assert rho == pytest.approx(1 - abs(frac), abs=1e-8), (form, frac)
    # Held just inside the bound the loop does not move for 0.3 s, in either form; just
    # outside it slips at t = 0 in the direction of Q.
    finals = {}
    for form in ("redundant", "multipliers"):
        st = _stepper(nm, p, rows, form, 1e-3)
        z0 = _start(nm, p, q0, [0.0], form)
        res = _run(st, z0, np.array([-Qg + 0.99 * limit]), 0.3, 1e-3, 0.05)
        assert res.extra["events"][0] == []
        q_idx = nm.layout.coords
        assert np.max(np.abs(res.z[0, :, q_idx] - q0[:, None])) < 1e-12
        res = _run(st, z0, np.array([-Qg + 1.01 * limit]), 0.3, 1e-3, 0.05)
        ev = res.extra["events"][0]
        assert ev[0].time == 0.0 and ev[0].kind == "slip"
        assert {e.limit for e in ev if e.time == 0.0} == {str(c) for c in
                                                          dm.system.coordinates}
        assert res.z[0, -1, q_idx[0]] > q0[0] + 1e-3      # the crank turned forward
        finals[form] = res.z[0, -1, q_idx]
    # The two forms carry the same friction forces: the same motion to RK4's error.
    assert np.max(np.abs(finals["redundant"] - finals["multipliers"])) < 1e-8


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_a_ramped_input_breaks_the_redundant_lock_at_the_breakaway_force(loop, form):
    # The drive ramps, held over each 1 ms period, from the gravity balance -Qg to past
    # the breakaway force: u_k = -Qg + limit t_k / 0.0505 s. The lock (three rows, one
    # freedom: the holding forces are not unique) holds while |u_k + Qg| <= limit, i.e.
    # through t_50 = 0.050 s (0.990 limit), and slips at the period boundary t_51 =
    # 0.051 s (1.0099 limit), where the held input jumps; nothing moves before.
    dm, nm, rows = loop
    p = dm.parameters
    q0 = np.asarray(dm.reference.coordinates, float)
    dq, Qg = _loop_statics(dm, nm, p, q0)
    limit = float(np.sum(np.array(F_LOOP) * np.abs(dq)))
    h = 1e-3
    st = _stepper(nm, p, rows, form, h)
    z0 = _start(nm, p, q0, [0.0], form)
    res = integrate_friction(st, z0, lambda t, z: np.full((len(z), 1), -Qg + limit * t / 0.0505),
                             duration=0.06, control_period=h, substeps=1, sample_period=h)
    ev = res.extra["events"][0]
    assert [e.kind for e in ev] == ["slip"] * 3
    assert all(e.time == pytest.approx(0.051, abs=1e-12) for e in ev)
    q_idx = nm.layout.coords
    before = res.t <= 0.051 + 1e-12
    assert np.max(np.abs(res.z[0, before][:, q_idx] - q0)) < 1e-13
    assert res.z[0, -1, q_idx[0]] > q0[0]          # then the crank turns forward
    # The locked rows' conditioning, watched while stuck: three rows on one freedom give
    # D = A W A^T one nonzero singular value (kept ratio 1) and two structural zeros
    # (round-off of it: measured below 1e-16).
    assert res.extra["held_conditioning"][0] == pytest.approx(1.0, abs=1e-12)
    assert res.extra["held_redundancy"][0] < 1e-13


@pytest.mark.slow
def test_the_loop_energy_balance_closes_with_the_friction_work_in_both_forms(loop):
    dm, nm, rows = loop
    p = dm.parameters
    q0 = np.asarray(dm.reference.coordinates, float)
    dq, Qg = _loop_statics(dm, nm, p, q0)
    limit = float(np.sum(np.array(F_LOOP) * np.abs(dq)))
    # Three times the breakaway force: the crank swings up and back (gravity wins), its
    # three rows reaching rest together at each reversal.
    u = -Qg + 3.0 * limit
    out, events = {}, {}
    for form in ("redundant", "multipliers"):
        for h in (1e-3, 5e-4):
            st = _stepper(nm, p, rows, form, h)
            z0 = _start(nm, p, q0, [0.0], form)
            res = _run(st, z0, np.array([u]), 1.0, h, 1.0)
            mf = form == "multipliers"
            T0, P0 = nm.energy_parts(res.z[:, 0], p, multiplier_form=mf)
            T1, P1 = nm.energy_parts(res.z[:, -1], p, multiplier_form=mf)
            work = u * (res.z[0, -1, nm.layout.coords[0]] - q0[0])
            # T + Pi now = T + Pi at the start + the input's work - the friction's.
            out[form, h] = ((T1[0] + P1[0]) - (T0[0] + P0[0]) - work
                            + res.extra["friction_work"][0], res.z[0, -1, nm.layout.coords])
            events[form, h] = res.extra["events"][0]
    for form in ("redundant", "multipliers"):
        (r1, _), (r2, _) = out[form, 1e-3], out[form, 5e-4]
        # The balance closes to RK4's error, falling as h^4 (measured: redundant
        # 2.8e-12 -> 1.7e-13, multipliers 1.6e-12 -> 1.1e-13; ratios 16.8, 14.7).
        assert abs(r1) < 1e-10
        assert 8 < abs(r1) / max(abs(r2), 1e-300) < 24, (form, r1, r2)
        ev = events[form, 5e-4]
        # Slip of all three rows at t = 0, then two reversals of all three at once
        # (a one-freedom chain: its rows come to rest together).
        assert [e.kind for e in ev] == ["slip"] * 3 + ["reversal"] * 6
        assert len({e.time for e in ev[3:6]}) == 1 and len({e.time for e in ev[6:]}) == 1
    # The two forms agree on the motion and on the events' times to the steps' error.
    a, b = events["redundant", 5e-4], events["multipliers", 5e-4]
    assert abs(a[3].time - b[3].time) < 1e-9 and abs(a[6].time - b[6].time) < 1e-9
    assert np.max(np.abs(out["redundant", 5e-4][1] - out["multipliers", 5e-4][1])) < 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_the_box_problem_agrees_with_an_independent_programme(seed):
    # Redundant rows (rank r < k): the accelerations alpha = D tau + b of the box QP are
    # unique; whether alpha = 0 is reachable (the lock holds) is the LP feasibility
    # {tau : D tau = -b, |tau| <= F}, which linprog decides independently; and the
    # margin rho is that LP's min max |tau_j|/F_j.
    rng = np.random.default_rng(seed)
    k, r = 3 + seed % 3, 1 + seed % 2
    A = rng.normal(size=(k, r))
    D = A @ A.T
    F = rng.uniform(0.5, 2.0, size=k)
    cost = np.zeros(k + 1)
    cost[-1] = 1.0
    A_ub = np.block([[np.eye(k), -F[:, None]], [-np.eye(k), -F[:, None]]])

    def lp_min_max(b):
        # min t over (tau, t): D tau = -b, |tau_j| <= t F_j, by HiGHS.
        lp = linprog(cost, A_ub=A_ub, b_ub=np.zeros(2 * k),
                     A_eq=np.hstack([D, np.zeros((k, 1))]), b_eq=-b,
                     bounds=[(None, None)] * (k + 1), method="highs")
        assert lp.status == 0
        return lp.x[-1]
    b = -D @ rng.uniform(-1, 1, size=k)
    # Scaled so that the smallest max |tau_j|/F_j is 0.7 (the lock holds) or 1.5 (not).
    target = 0.7 if seed % 2 else 1.5
    b *= target / lp_min_max(b)
    t_lp = lp_min_max(b)
    assert t_lp == pytest.approx(target, rel=1e-9)
    tau, alpha, resid = box_friction(D, b, F)
    assert resid < 1e-12
    assert np.all(np.abs(tau) <= F)
    feasible = t_lp <= 1.0
    rho, _ = stick_margin(D, -b, F)
    # HiGHS's default tolerances (1e-7) bound the agreement.
    assert rho == pytest.approx(1.0 - t_lp, abs=1e-7)
    if feasible:
        assert np.max(np.abs(alpha)) < 1e-9 * max(1.0, np.abs(b).max())
    else:
        assert np.max(np.abs(alpha)) > 1e-6
        # Maximal dissipation: each sliding row's force is at its bound against alpha.
        slide = np.abs(alpha) > 1e-9
        np.testing.assert_allclose(tau[slide], -F[slide] * np.sign(alpha[slide]), rtol=1e-9)
        # And a row whose force is inside its bound does not accelerate (it sticks).
        inside = np.abs(tau) < F * (1 - 1e-9)
        assert np.all(np.abs(alpha[inside]) < 1e-9)


def test_a_stuck_spatial_tendon_turns_a_five_bar_leg_into_a_rigid_pendulum():
    # The five-bar leg (two freedoms) with a spatial tendon from the hips to the left
    # foot carrying frictionloss 5 N, more than gravity's pull along it: launched with both
    # hips turning at 1 rad/s (a rigid rotation: the tendon at rest), the tendon sticks from
    # the start and the leg swings as one body of fixed length. Its friction then does no
    # work: T + Pi is conserved to RK4's error, and the two forms agree.
    from reduced_model.mjcf import derive_mjcf
    src = (REPO / "mjcf/examples/five_bar_leg.xml").read_text()
    src = src.replace('damping="0.05"', 'damping="0"').replace(
        "<worldbody>", '<worldbody>\n    <site name="hip" pos="0 0 0"/>')
    src = src.replace("<equality>", '<tendon><spatial name="leg" frictionloss="5"><site site="hip"/>'
                      '<site site="foot_L"/></spatial></tendon>\n  <equality>')
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "leg.xml"
        path.write_text(src)
        dm = derive_mjcf(path)
    assert [(f.kind, f.name, f.bound) for f in dm.frictions] == [("tendon", "leg", 5.0)]
    nm = NumericModel(dm.system)
    p = dm.parameters
    assert not dm.limits
    rows = FrictionRows(nm, [FrictionRow(f.kind, f.name, f.value, f.bound) for f in dm.frictions])
    q0 = np.asarray(dm.reference.coordinates, float)
    finals = {}
    for form in ("redundant", "multipliers"):
        st = _stepper(nm, p, rows, form, 1e-3)
        z0 = _start(nm, p, q0, [1.0, 1.0], form)
        res = integrate_friction(st, z0, lambda t, z: np.zeros((len(z), 2)), duration=0.5,
                                 control_period=1e-3, substeps=1, sample_period=0.05)
        assert res.extra["events"][0] == [] and res.extra["modes"][0].stuck == (0,)
        mf = form == "multipliers"
        E = np.array([sum(nm.energy_parts(res.z[:, j], p, multiplier_form=mf))[0]
                      for j in range(len(res.t))])
        # Conserved to RK4's error over 0.5 s of swing (measured 4e-15 J at the end).
        assert np.max(np.abs(E - E[0])) < 1e-10
        L = st.values(res.z[0])[:, 0]
        assert np.max(np.abs(L - L[0])) < 1e-13          # the tendon's length locked
        hip = res.z[0, :, nm.layout.coords[0]]
        assert hip.max() > 0.1 and hip[-1] < 0             # it swings up and back
        finals[form] = res.z[0, -1, nm.layout.coords]
    assert np.max(np.abs(finals["redundant"] - finals["multipliers"])) < 1e-10
