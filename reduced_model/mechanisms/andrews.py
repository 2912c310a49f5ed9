r"""Andrews' squeezing mechanism as a second application of the general method.

The benchmark of Hairer & Wanner (Solving Ordinary Differential Equations II,
sec. VII.7) and of the CWI/Bari "Test Set for IVP Solvers" (problem
``andrews``): seven rigid bodies in a plane, joined at revolute joints, three
of them closing loops onto the end of a rod; a spring (stiffness ``c0``, rest
length ``l0``) and a constant motor torque ``mom`` drive it; no gravity. Only
the mechanics is stated here (positions of the centres of mass, T, Pi, F, Q);
the equations of motion come from :mod:`reduced_model.constrained_system`, and
the test set's own printed mass matrix, forces and constraint Jacobian are used
only to check them (``tests/test_andrews.py``).

Coordinates are the test set's, in its order; every one is a joint angle:

=====  ========  ===================================================  =====
index  name      meaning                                              unit
=====  ========  ===================================================  =====
0      beta      crank 1 about O = (0, 0), from +x                    rad
1      Theta     rod 2 relative to crank 1 (at rr along crank 1)      rad
2      gamma     body 3 about B = (xb, yb)                            rad
3      Phi       body 4 relative to body 5 (at zt along body 5)       rad
4      delta     body 5 about A = (xa, ya)                            rad
5      Omega     body 6 relative to body 7 (at u below body 7's axis) rad
6      epsilon   body 7 about A                                       rad
=====  ========  ===================================================  =====

Independent coordinate: beta (the driven crank); dependent: the other six
(n = 1, m = 6). The redundant (Shulgin) state is the seven angles followed by
``beta_dot`` (2n + m = 8); the multiplier form appends the six dependent rates
(2(n+m) = 14; with the six multipliers, 2n + 3m = 20 unknowns).

Geometry, with :math:`e(a) = (\cos a, \sin a)` and :math:`e^\perp(a) = (\sin a, -\cos a)`:
the end P of rod 2 is :math:`r_r e(\beta) - d\,e(\beta+\Theta)`; it is pinned to
body 3 at :math:`B + s_s e^\perp(\gamma)`, to body 4 at
:math:`A + z_t e(\delta) + e\,e^\perp(\Phi+\delta)` and to body 6 at
:math:`A + u\,e^\perp(\epsilon) + z_f e(\Omega+\epsilon)`: six constraint
equations. Centres of mass: crank 1 at :math:`r_a e(\beta)`, rod 2 at
:math:`r_r e(\beta) - d_a e(\beta+\Theta)`, body 4 at
:math:`A + z_t e(\delta) + (e - e_a) e^\perp(\Phi+\delta)`, body 6 at
:math:`A + u\,e^\perp(\epsilon) + (z_f - f_a) e(\Omega+\epsilon)`; bodies 3, 5
and 7 turn about fixed axes with their centres at distances
:math:`\sqrt{s_a^2+s_b^2}`, :math:`\sqrt{t_a^2+t_b^2}`, :math:`\sqrt{u_a^2+u_b^2}`.
The spring joins :math:`D = B + s_d e(\gamma) + s_c e^\perp(\gamma)` on body 3 to
the fixed point C = (xc, yc).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np
import sympy as sp

from ..constrained_system import ConstrainedSystem
from ..parameters import ParameterError, ParameterSet, check_real_fields

__all__ = ["AndrewsParameters", "COORDINATES", "RATES", "PRESETS", "DEFAULT_PRESET",
           "andrews_system", "parameter_vector", "STATE_SYMBOLS", "CONSISTENT_INITIAL_ANGLES"]

COORDINATES = ("beta", "Theta", "gamma", "Phi", "delta", "Omega", "epsilon")
RATES = tuple(f"{c}_dot" for c in COORDINATES)


def _doc(unit: str, text: str) -> dict[str, str]:
    return {"symbol": "", "unit": unit, "doc": text}


def _f(unit: str, text: str):
    return field(metadata=_doc(unit, text))


@dataclass(frozen=True)
class AndrewsParameters(ParameterSet):
    """Parameters of Andrews' squeezer under the test set's names (SI units)."""

    m1: float = _f("kg", "mass of crank 1")
    m2: float = _f("kg", "mass of rod 2")
    m3: float = _f("kg", "mass of body 3")
    m4: float = _f("kg", "mass of body 4")
    m5: float = _f("kg", "mass of body 5")
    m6: float = _f("kg", "mass of body 6")
    m7: float = _f("kg", "mass of body 7")
    i1: float = _f("kg m^2", "inertia of crank 1 about its centre of mass")
    i2: float = _f("kg m^2", "inertia of rod 2 about its centre of mass")
    i3: float = _f("kg m^2", "inertia of body 3 about its centre of mass")
    i4: float = _f("kg m^2", "inertia of body 4 about its centre of mass")
    i5: float = _f("kg m^2", "inertia of body 5 about its centre of mass")
    i6: float = _f("kg m^2", "inertia of body 6 about its centre of mass")
    i7: float = _f("kg m^2", "inertia of body 7 about its centre of mass")
    xa: float = _f("m", "x of the fixed axis A of bodies 5 and 7")
    ya: float = _f("m", "y of the fixed axis A")
    xb: float = _f("m", "x of the fixed axis B of body 3")
    yb: float = _f("m", "y of the fixed axis B")
    xc: float = _f("m", "x of the spring's fixed end C")
    yc: float = _f("m", "y of the spring's fixed end C")
    c0: float = _f("N/m", "spring stiffness")
    l0: float = _f("m", "spring rest length")
    rr: float = _f("m", "crank 1: joint to rod 2 from O")
    ra: float = _f("m", "crank 1: centre of mass from O")
    d: float = _f("m", "rod 2: its end P from its joint")
    da: float = _f("m", "rod 2: centre of mass from its joint")
    ss: float = _f("m", "body 3: joint P from B")
    sa: float = _f("m", "body 3: centre of mass, along")
    sb: float = _f("m", "body 3: centre of mass, across")
    sc: float = _f("m", "body 3: spring end D, across")
    sd: float = _f("m", "body 3: spring end D, along")
    e: float = _f("m", "body 4: joint P from its joint on body 5")
    ea: float = _f("m", "body 4: joint P to its centre of mass")
    zt: float = _f("m", "body 5: joint to body 4 from A")
    ta: float = _f("m", "body 5: centre of mass, along")
    tb: float = _f("m", "body 5: centre of mass, across")
    zf: float = _f("m", "body 6: joint P from its joint on body 7")
    fa: float = _f("m", "body 6: joint P to its centre of mass")
    u: float = _f("m", "body 7: joint to body 6 from A")
    ua: float = _f("m", "body 7: centre of mass, along")
    ub: float = _f("m", "body 7: centre of mass, across")
    mom: float = _f("N m", "constant motor torque on crank 1")

    def __post_init__(self) -> None:
        check_real_fields(self)
        positive = [f"m{k}" for k in range(1, 8)] + [f"i{k}" for k in range(1, 8)] + [
            "c0", "l0", "rr", "d", "ss", "e", "zt", "zf", "u"]
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be > 0")


#: The test set's values (CWI/Bari Test Set for IVP Solvers, problem `andrews`;
#: Hairer & Wanner, Solving ODEs II, sec. VII.7, table 7.1).
PRESETS = {
    "testset": AndrewsParameters(
        m1=.04325, m2=.00365, m3=.02373, m4=.00706, m5=.07050, m6=.00706, m7=.05498,
        i1=2.194e-6, i2=4.410e-7, i3=5.255e-6, i4=5.667e-7, i5=1.169e-5, i6=5.667e-7,
        i7=1.912e-5,
        xa=-.06934, ya=-.00227, xb=-.03635, yb=.03273, xc=.014, yc=.072, c0=4530.0, l0=7785e-5,
        rr=7e-3, ra=92e-5, d=28e-3, da=115e-4, ss=35e-3, sa=1874e-5, sb=1043e-5, sc=18e-3,
        sd=2e-2, e=2e-2, ea=1421e-5, zt=4e-2, ta=2308e-5, tb=916e-5, zf=2e-2, fa=1421e-5,
        u=4e-2, ua=1228e-5, ub=449e-5, mom=33e-3,
    ),
}
DEFAULT_PRESET = "testset"
PRESET_PROVENANCE = {
    "testset": "CWI/Bari Test Set for IVP Solvers, problem andrews (Hairer & Wanner, "
               "Solving ODEs II, sec. VII.7): every value as published.",
}

#: The test set's consistent initial angles (velocities zero), t = 0.
CONSISTENT_INITIAL_ANGLES = (
    -0.0617138900142764496358948458001, 0.0, 0.455279819163070380255912382449,
    0.222668390165885884674473185609, 0.487364979543842550225598953530,
    -0.222668390165885884674473185609, 1.23054744454982119249735015568)

# Symbols ------------------------------------------------------------------------
Q = sp.symbols(" ".join(COORDINATES), real=True)
QD = sp.symbols(" ".join(RATES), real=True)
PARAM_NAMES = tuple(f.name for f in fields(AndrewsParameters))
PARAM_SYMBOLS = {name: sp.Symbol(name, real=True) for name in PARAM_NAMES}
#: The redundant-form state: the seven angles, then beta_dot.
STATE_SYMBOLS = Q + (QD[0],)


def _e(a):
    return sp.Matrix([sp.cos(a), sp.sin(a)])


def _e_perp(a):
    return sp.Matrix([sp.sin(a), -sp.cos(a)])


@lru_cache(maxsize=None)
def andrews_system() -> ConstrainedSystem:
    """T, Pi, F and Q of the squeezer, as a ConstrainedSystem."""
    p = PARAM_SYMBOLS
    beta, Theta, gamma, Phi, delta, Omega, eps = Q
    rate = dict(zip(Q, QD))
    A = sp.Matrix([p["xa"], p["ya"]])
    B = sp.Matrix([p["xb"], p["yb"]])
    C = sp.Matrix([p["xc"], p["yc"]])

    def velocity(point):
        return sum((point.diff(q) * rate[q] for q in Q), sp.zeros(2, 1))

    def translational(mass, point):
        v = velocity(point)
        return sp.Rational(1, 2) * mass * v.dot(v)

    def rotational(inertia, angle_rate):
        return sp.Rational(1, 2) * inertia * angle_rate**2

    joint_2 = p["rr"] * _e(beta)
    joint_4 = A + p["zt"] * _e(delta)
    joint_6 = A + p["u"] * _e_perp(eps)
    com = {
        1: p["ra"] * _e(beta),
        2: joint_2 - p["da"] * _e(beta + Theta),
        4: joint_4 + (p["e"] - p["ea"]) * _e_perp(Phi + delta),
        6: joint_6 + (p["zf"] - p["fa"]) * _e(Omega + eps),
    }
    omega = {1: rate[beta], 2: rate[beta] + rate[Theta], 3: rate[gamma],
             4: rate[Phi] + rate[delta], 5: rate[delta], 6: rate[Omega] + rate[eps],
             7: rate[eps]}
    T = sum(translational(p[f"m{k}"], com[k]) for k in com)
    # Bodies about fixed axes: centre-of-mass distance^2 times mass, plus own inertia.
    T += rotational(p["m3"] * (p["sa"] ** 2 + p["sb"] ** 2), omega[3])
    T += rotational(p["m5"] * (p["ta"] ** 2 + p["tb"] ** 2), omega[5])
    T += rotational(p["m7"] * (p["ua"] ** 2 + p["ub"] ** 2), omega[7])
    T += sum(rotational(p[f"i{k}"], omega[k]) for k in range(1, 8))

    D = B + p["sd"] * _e(gamma) + p["sc"] * _e_perp(gamma)
    spring = D - C
    length = sp.sqrt(spring.dot(spring))
    Pi = sp.Rational(1, 2) * p["c0"] * (length - p["l0"]) ** 2

    P2 = joint_2 - p["d"] * _e(beta + Theta)
    P3 = B + p["ss"] * _e_perp(gamma)
    P4 = joint_4 + p["e"] * _e_perp(Phi + delta)
    P6 = joint_6 + p["zf"] * _e(Omega + eps)
    F = tuple(P2 - P3) + tuple(P2 - P4) + tuple(P2 - P6)

    return ConstrainedSystem(
        name="andrews",
        independent=(beta,),
        dependent=Q[1:],
        velocities=rate,
        kinetic_energy=sp.expand(T),
        potential_energy=Pi,
        constraints=F,
        parameters=tuple(p[k] for k in PARAM_NAMES),
        forces={beta: p["mom"]},
        # Six dependent coordinates: evaluate Shulgin's form by projection (see
        # ConstrainedSystem); the symbolic T* path takes ~5 min to derive and compile.
        shulgin="projected",
    )


def parameter_vector(params: AndrewsParameters) -> np.ndarray:
    """Values of `andrews_system().parameters`, in order."""
    return np.asarray([getattr(params, k) for k in PARAM_NAMES], dtype=float)
