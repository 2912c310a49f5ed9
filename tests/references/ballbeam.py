"""Independent references for the stand's equations of motion (tests only).

Neither reference uses :mod:`reduced_model.constrained_system`:

* :func:`minimal_lagrange_accelerations`: Lagrange's equations in the minimal
  coordinates (r, theta), with alpha(theta) in closed form (the intersection of
  the circle of radius L about O with the circle of radius l about B);
* :func:`kane_accelerations`: ``sympy.physics.mechanics`` Kane's method built
  from bodies and points, with the lever's absolute angle psi as a fourth
  coordinate and the loop closure A_lever = A_chute as two configuration
  constraints (alpha and psi dependent).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import sympy as sp
import sympy.physics.mechanics as me

from reduced_model.mechanisms import ballbeam as bb
from reduced_model.mechanisms.ballbeam import PAPER_BALL_FRAME_INERTIA, StandParameters

PARAM_NAMES = ("L", "l", "d", "m", "R", "J", "J0", "b0", "g", "La", "Ra", "k1", "k2",
               "beam_mass", "lever_mass")


def _psyms():
    return {k: sp.Symbol(k, positive=True) for k in PARAM_NAMES}


def _pvals(params: StandParameters):
    return [getattr(params, k) for k in PARAM_NAMES] + [PAPER_BALL_FRAME_INERTIA]


@lru_cache(maxsize=None)
def _minimal(ball: str):
    P = _psyms()
    L, l, d, m, R, J, J0, b0, g = (P[k] for k in ("L", "l", "d", "m", "R", "J", "J0", "b0", "g"))
    k2, mb, ml = P["k2"], P["beam_mass"], P["lever_mass"]
    If = sp.Symbol("I_f")
    r, th, rd, thd, i = sp.symbols("r th rd thd i", real=True)
    Bx = L - d + d * sp.cos(th)
    By = -l + d * sp.sin(th)
    rho = sp.sqrt(Bx**2 + By**2)
    al = sp.atan2(By, Bx) + sp.acos((L**2 + rho**2 - l**2) / (2 * L * rho))
    ald = sp.diff(al, th) * thd
    A = sp.Matrix([L * sp.cos(al), L * sp.sin(al)])
    Bp = sp.Matrix([Bx, By])
    vA = sp.diff(A, th) * thd
    vB = sp.diff(Bp, th) * thd
    T = (m * (rd**2 + r**2 * ald**2) / 2 + J0 * thd**2 / 2 + mb * L**2 / 6 * ald**2
         + ml / 6 * (vA.dot(vA) + vA.dot(vB) + vB.dot(vB)))
    if ball == "paper":
        T += J * (rd / R) ** 2 / 2 + If * ald**2 / 2
    else:
        T += J * (ald - rd / R) ** 2 / 2
    V = m * g * r * sp.sin(al) + mb * g * L / 2 * sp.sin(al) + ml * g * (A[1] + Bp[1]) / 2
    q, qd = [r, th], [rd, thd]
    Lag = T - V
    Qnp = [0, k2 * i - b0 * thd]
    M = sp.Matrix(2, 2, lambda a, b: sp.diff(Lag, qd[a], qd[b]))
    rhs = sp.Matrix([sp.diff(Lag, q[a]) - sum(sp.diff(Lag, qd[a], q[b]) * qd[b] for b in range(2))
                     + Qnp[a] for a in range(2)])
    args = [r, th, rd, thd, i] + [P[k] for k in PARAM_NAMES] + [If]
    return sp.lambdify(args, M, "numpy", cse=True), sp.lambdify(args, rhs, "numpy", cse=True)


def minimal_lagrange_accelerations(params: StandParameters, state, ball: str = "paper"):
    """(r_ddot, theta_ddot) from Lagrange's equations in (r, theta)."""
    M, f = _minimal(ball)
    r, rd, th, thd, i = state[0], state[1], state[2], state[3], state[4]
    args = [r, th, rd, thd, i] + _pvals(params)
    return np.linalg.solve(np.array(M(*args), dtype=float),
                           np.array(f(*args), dtype=float).ravel())


@lru_cache(maxsize=None)
def _kane(ball: str):
    P = _psyms()
    L, l, d, m, R, J, J0, b0, g = (P[k] for k in ("L", "l", "d", "m", "R", "J", "J0", "b0", "g"))
    k2, mb, ml = P["k2"], P["beam_mass"], P["lever_mass"]
    If = sp.Symbol("I_f")
    i = sp.Symbol("i")
    r, th, al, psi = me.dynamicsymbols("r th al psi")
    ur, uth, ual, upsi = me.dynamicsymbols("ur uth ual upsi")
    N = me.ReferenceFrame("N")
    Bf = N.orientnew("Bf", "Axis", (al, N.z))
    Wf = N.orientnew("Wf", "Axis", (th, N.z))
    Lf = N.orientnew("Lf", "Axis", (psi, N.z))
    Bf.set_ang_vel(N, ual * N.z)
    Wf.set_ang_vel(N, uth * N.z)
    Lf.set_ang_vel(N, upsi * N.z)
    O = me.Point("O")
    O.set_vel(N, 0)
    Pball = O.locatenew("P", r * Bf.x)
    Pball.set_vel(Bf, ur * Bf.x)
    Pball.v1pt_theory(O, N, Bf)
    Gbeam = O.locatenew("Gb", L / 2 * Bf.x)
    Gbeam.v2pt_theory(O, N, Bf)
    Atip = O.locatenew("A", L * Bf.x)
    Atip.v2pt_theory(O, N, Bf)
    O1 = O.locatenew("O1", (L - d) * N.x - l * N.y)
    O1.set_vel(N, 0)
    Bpin = O1.locatenew("B", d * Wf.x)
    Bpin.v2pt_theory(O1, N, Wf)
    Glev = Bpin.locatenew("Gl", l / 2 * Lf.x)
    Glev.v2pt_theory(Bpin, N, Lf)
    Alev = Bpin.locatenew("Al", l * Lf.x)
    Alev.v2pt_theory(Bpin, N, Lf)
    gap = Alev.pos_from(Atip)
    config = [gap.dot(N.x), gap.dot(N.y)]
    vgap = Alev.vel(N) - Atip.vel(N)
    velcon = [vgap.dot(N.x), vgap.dot(N.y)]
    Sf = N.orientnew("Sf", "Axis", (0, N.z))
    Sf.set_ang_vel(N, (ur / R if ball == "paper" else ual - ur / R) * N.z)
    bodies = [
        me.Particle("ball", Pball, m),
        me.RigidBody("spin", Pball, Sf, 0, (me.inertia(Sf, 0, 0, J), Pball)),
        me.RigidBody("beam", Gbeam, Bf, mb, (me.inertia(Bf, 0, 0, mb * L**2 / 12), Gbeam)),
        me.RigidBody("wheel", O1, Wf, 0, (me.inertia(Wf, 0, 0, J0), O1)),
        me.RigidBody("lever", Glev, Lf, ml, (me.inertia(Lf, 0, 0, ml * l**2 / 12), Glev)),
    ]
    if ball == "paper":
        bodies.append(me.RigidBody("ball_frame", Pball, Bf, 0, (me.inertia(Bf, 0, 0, If), Pball)))
    loads = [(Pball, -m * g * N.y), (Gbeam, -mb * g * N.y), (Glev, -ml * g * N.y),
             (Wf, (k2 * i - b0 * uth) * N.z)]
    kd = [r.diff() - ur, th.diff() - uth, al.diff() - ual, psi.diff() - upsi]
    km = me.KanesMethod(N, q_ind=[r, th], u_ind=[ur, uth], kd_eqs=kd, q_dependent=[al, psi],
                        configuration_constraints=config, u_dependent=[ual, upsi],
                        velocity_constraints=velcon)
    km.kanes_equations(bodies, loads)
    qs = [r, th, al, psi]
    us = [ur, uth, ual, upsi]
    args = qs + us + [i] + [P[k] for k in PARAM_NAMES] + [If]
    MM = sp.lambdify(args, km.mass_matrix_full, "numpy", cse=True)
    FF = sp.lambdify(args, km.forcing_full, "numpy", cse=True)
    # Order of u in the full equations: independent first, then dependent.
    return MM, FF, [str(s) for s in km.u]


def kane_accelerations(params: StandParameters, state, ball: str = "paper"):
    """(r_ddot, theta_ddot) from Kane's method with the lever angle as a coordinate."""
    MM, FF, u_names = _kane(ball)
    r, rd, th, thd, i, al = state
    A = bb.chute_tip(params, al)
    B = bb.crank_pin(params, th)
    gap = A - B
    psi = np.arctan2(gap[1], gap[0])
    ald = bb.dependent_velocity_coefficient(params, th, al) * thd
    vA = params.L * ald * np.array([-np.sin(al), np.cos(al)])
    vB = params.d * thd * np.array([-np.sin(th), np.cos(th)])
    dv = vA - vB
    psid = (gap[0] * dv[1] - gap[1] * dv[0]) / params.l**2
    args = [r, th, al, psi, rd, thd, ald, psid, i] + _pvals(params)
    sol = np.linalg.solve(np.array(MM(*args), dtype=float), np.array(FF(*args), dtype=float).ravel())
    udot = dict(zip(u_names, sol[4:]))
    return np.array([udot["ur(t)"], udot["uth(t)"]])
