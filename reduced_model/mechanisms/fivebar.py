r"""The planar five-bar parallel manipulator (5R, as in the DexTAR robot).

This module states the mechanism (T, Pi, F, Q and two armature circuits) and
nothing more; the equations of motion come from
:mod:`reduced_model.constrained_system`. Closed-form geometry (assembly,
inverse kinematics, singularity measures) and the holding statics are here in
NumPy, for assembly, control targets and tests.

Geometry: a vertical plane, x horizontal, y up, gravity g along -y;
:math:`e(x) = (\cos x, \sin x)`, every angle absolute, from +x. Base joints
:math:`A = (-a/2, 0)`, :math:`E = (a/2, 0)`; elbows :math:`B = A + l_1 e(\theta_1)`,
:math:`D = E + l_4 e(\theta_4)`; the loop closes at the end-effector

.. math:: P = B + l_2 e(\theta_2) = D + l_3 e(\theta_3), \qquad
          F(q) = B + l_2 e(\theta_2) - D - l_3 e(\theta_3) = 0 .

Bodies: four uniform rods (masses m1..m4, centre at mid-length, central inertia
m l^2/12) and a payload point mass mp at P, carried by the tip of link 2. Drives:
a direct-drive DC motor at A on theta1 and one at E on theta4, each with rotor
inertia J0, viscous friction b0, torque k2 i and armature
La di/dt = e - Ra i - k1 (joint rate) (:mod:`reduced_model.drives`).

Independent coordinates theta1, theta4; dependent theta2, theta3 (n = 2, m = 2).
State of the redundant (Shulgin) form, in this order (dimension 2n + m + 2 = 8):

=====  ==========  ===============================================  =====
index  symbol      meaning                                          unit
=====  ==========  ===============================================  =====
0      theta1      proximal link 1 at A (motor 1), from +x          rad
1      theta4      proximal link 4 at E (motor 2), from +x          rad
2      theta2      distal link 2 from B, absolute                   rad
3      theta3      distal link 3 from D, absolute                   rad
4      theta1_dot  rate of theta1                                   rad/s
5      theta4_dot  rate of theta4                                   rad/s
6      i1          armature current of motor 1                      A
7      i2          armature current of motor 2                      A
=====  ==========  ===============================================  =====

The multiplier form appends theta2_dot, theta3_dot (indices 8, 9; rad/s). Inputs:
e1, e2, the motor voltages (V).

Branches. The nominal assembly mode has P above the line BD (to the left of the
directed line B -> D: :math:`(D - B) \times (P - B) > 0`). The nominal working
mode is the DexTAR's usual "-+" mode, both elbows outward: B to the left of the
line A -> P (:math:`\sin(\theta_2 - \theta_1) < 0`) and D to the right of E -> P
(:math:`\sin(\theta_3 - \theta_4) > 0`).

Singularities. Type 2 (parallel): the distal links collinear, where
:math:`F_{q_d} = [\,l_2 e^\perp(\theta_2),\ -l_3 e^\perp(\theta_3)\,]` is singular
(condition (3) fails); measured by its :math:`\sigma_{min}/\sigma_{max}`. Type 1
(serial): an arm stretched or folded, where that arm's own Jacobian
:math:`[\,l_1 e^\perp(\theta_1),\ l_2 e^\perp(\theta_2)\,]` (resp. with l4, l3)
is singular; measured by the smaller of the two arms' :math:`\sigma_{min}/\sigma_{max}`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np
import sympy as sp

from ..constrained_system import ConstrainedSystem
from ..drives import DCMotor, attach
from ..parameters import ParameterError, ParameterSet, check_real_fields
from ..parameters import field_doc as _doc

__all__ = [
    "FiveBarParameters", "PRESETS", "DEFAULT_PRESET", "PRESET_PROVENANCE", "DEFAULT_TARGETS",
    "COORDINATES", "RATES", "CURRENTS", "INPUTS", "STATE_NAMES", "STATE_UNITS",
    "MULTIPLIER_STATE_NAMES", "STATE_SYMBOLS", "PARAM_NAMES", "PARAM_SYMBOLS",
    "fivebar_system", "parameter_vector",
    "forward_assembly", "end_effector", "inverse_kinematics", "Conditioning", "conditioning",
    "HoldingPoint", "holding_equilibrium", "MJCF_JOINTS", "mjcf_joint_values", "link_inertials",
]


def _f(symbol: str, unit: str, text: str):
    return field(metadata=_doc(symbol, unit, text))


@dataclass(frozen=True)
class FiveBarParameters(ParameterSet):
    """Parameters of the five-bar manipulator (SI units; field names are the symbols)."""

    a: float = _f("a", "m", "distance between the base joints A and E")
    l1: float = _f("l_1", "m", "proximal link 1 (A to B), driven by motor 1")
    l2: float = _f("l_2", "m", "distal link 2 (B to P), carries the payload at its tip")
    l3: float = _f("l_3", "m", "distal link 3 (D to P)")
    l4: float = _f("l_4", "m", "proximal link 4 (E to D), driven by motor 2")
    m1: float = _f("m_1", "kg", "mass of link 1, a uniform rod")
    m2: float = _f("m_2", "kg", "mass of link 2, a uniform rod")
    m3: float = _f("m_3", "kg", "mass of link 3, a uniform rod")
    m4: float = _f("m_4", "kg", "mass of link 4, a uniform rod")
    mp: float = _f("m_p", "kg", "payload, a point mass at P on the tip of link 2")
    J0: float = _f("J_0", "kg m^2", "rotor inertia of each motor about its joint")
    b0: float = _f("b_0", "N m s/rad", "viscous friction on each motor joint")
    La: float = _f("L_a", "H", "armature inductance of each motor")
    Ra: float = _f("R_a", "Ohm", "armature resistance of each motor")
    k1: float = _f("k_1", "V s/rad", "back-EMF constant of each motor")
    k2: float = _f("k_2", "N m/A", "torque constant of each motor")
    g: float = _f("g", "m/s^2", "gravitational acceleration, along -y")

    def __post_init__(self) -> None:
        check_real_fields(self)
        for name in ("a", "l1", "l2", "l3", "l4", "J0", "La", "Ra", "k1", "k2"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be > 0")
        for name in ("m1", "m2", "m3", "m4", "mp", "b0", "g"):
            if getattr(self, name) < 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be >= 0")
        reach = self.l1 + self.l2 + self.l3 + self.l4
        if self.a >= reach:
            raise ParameterError(f"a={self.a!r}: the loop closes only for 0 < a < "
                                 f"l1 + l2 + l3 + l4 = {reach!r}")


PRESETS: dict[str, FiveBarParameters] = {
    "dextar": FiveBarParameters(
        a=0.10, l1=0.10, l2=0.10, l3=0.10, l4=0.10,
        m1=0.08, m2=0.05, m3=0.05, m4=0.08, mp=0.02,
        J0=2.0e-4, b0=1.0e-3, La=2.0e-3, Ra=2.0, k1=0.2, k2=0.2, g=9.81,
    ),
    "desktop": FiveBarParameters(
        a=0.05, l1=0.06, l2=0.09, l3=0.09, l4=0.06,
        m1=0.012, m2=0.010, m3=0.010, m4=0.012, mp=0.005,
        J0=2.0e-5, b0=2.0e-4, La=1.0e-3, Ra=4.0, k1=0.05, k2=0.05, g=9.81,
    ),
}
DEFAULT_PRESET = "dextar"
PRESET_PROVENANCE: dict[str, str] = {
    "dextar": (
        "DexTAR (Mecademic / ETS Montreal, Bonev et al.), a 5R with its two motors at the "
        "base and four links of equal length. The robot's own published dimensions and "
        "motor data could not be read in the stored sources (the DexTAR papers' texts were "
        "not reachable); the geometry is that of the stored DexTAR study "
        "github.com/ameyaamd96/Trajectory-Generation-using-Inverse-Kinematics (README: "
        "'DexTAR uses equal link lengths'; spiral_trajectory.m: link length l = base "
        "distance d = 10 cm, A = (-d/2, 0), its traces in working mode (-)(+), elbow 1 left "
        "and elbow 2 right, i.e. elbows outward, and the positive assembly mode), so "
        "a = l1 = l2 = l3 = l4 = 0.10 m. Assumed: direct drive; every mass (aluminium links, "
        "proximal 0.08 kg, distal 0.05 kg; a 0.02 kg tool at P); every motor constant (a "
        "small direct-drive servo: J0 = 2e-4 kg m^2, b0 = 1e-3 N m s/rad, La = 2 mH, "
        "Ra = 2 Ohm, k1 = k2 = 0.2 in SI units, where Kt = Ke)."
    ),
    "desktop": (
        "A smaller hobby five-bar (3D-printed links, small DC motors), every value assumed: "
        "a = 0.05 m, proximal links 0.06 m, distal 0.09 m, light links and a 5 g pen at P, "
        "J0 = 2e-5 kg m^2, b0 = 2e-4 N m s/rad, La = 1 mH, Ra = 4 Ohm, k1 = k2 = 0.05."
    ),
}
#: A control target per preset, in the middle of the workspace on the symmetry line,
#: near the point of that line farthest from both kinds of singularity (at each, the
#: type-1 and type-2 measures of :func:`conditioning` are both above 0.65).
DEFAULT_TARGETS: dict[str, tuple[float, float]] = {
    "dextar": (0.0, 0.15),
    "desktop": (0.0, 0.105),
}

# Symbols ------------------------------------------------------------------------
COORDINATES = ("theta1", "theta4", "theta2", "theta3")
RATES = tuple(f"{c}_dot" for c in COORDINATES)
CURRENTS = ("i1", "i2")
INPUTS = ("e1", "e2")
STATE_NAMES = COORDINATES + RATES[:2] + CURRENTS
STATE_UNITS = ("rad",) * 4 + ("rad/s",) * 2 + ("A",) * 2
MULTIPLIER_STATE_NAMES = STATE_NAMES + RATES[2:]
PARAM_NAMES = tuple(f.name for f in fields(FiveBarParameters))
PARAM_SYMBOLS = {name: sp.Symbol(name, real=True) for name in PARAM_NAMES}

_Q = dict(zip(COORDINATES, sp.symbols(" ".join(COORDINATES), real=True)))
_QD = dict(zip(COORDINATES, sp.symbols(" ".join(RATES), real=True)))
_I = sp.symbols(" ".join(CURRENTS), real=True)
_E = sp.symbols(" ".join(INPUTS), real=True)
#: The redundant-form state as symbols of the system, in STATE_NAMES order.
STATE_SYMBOLS = tuple(_Q[c] for c in COORDINATES) + (_QD["theta1"], _QD["theta4"]) + _I


def _e(angle):
    return sp.Matrix([sp.cos(angle), sp.sin(angle)])


@lru_cache(maxsize=None)
def fivebar_system() -> ConstrainedSystem:
    """T, Pi, F, Q and the two armature circuits, as a ConstrainedSystem.

    Shulgin's form is derived symbolically (``shulgin="symbolic"``): with two
    dependent angles, B(q) and the derivatives of T* stay small (deriving both forms and
    generating their code takes about 7 s on a cold cache, 0.2 s warm, on 2 cores).
    """
    p = PARAM_SYMBOLS
    t1, t2, t3, t4 = (_Q[c] for c in ("theta1", "theta2", "theta3", "theta4"))
    rate = {_Q[c]: _QD[c] for c in COORDINATES}
    A = sp.Matrix([-p["a"] / 2, 0])
    E = sp.Matrix([p["a"] / 2, 0])
    B = A + p["l1"] * _e(t1)
    D = E + p["l4"] * _e(t4)
    P = B + p["l2"] * _e(t2)

    def velocity(point):
        return sum((point.diff(q) * rate[q] for q in rate), sp.zeros(2, 1))

    # Each link: (mass, length, its start, its angle).
    links = {1: ("m1", "l1", A, t1), 2: ("m2", "l2", B, t2), 3: ("m3", "l3", D, t3),
             4: ("m4", "l4", E, t4)}
    T = sp.Rational(1, 2) * p["J0"] * (rate[t1] ** 2 + rate[t4] ** 2)
    Pi = p["mp"] * p["g"] * P[1]
    for mass, length, start, angle in links.values():
        m, l = p[mass], p[length]
        centre = start + l / 2 * _e(angle)
        v = velocity(centre)
        T += (sp.Rational(1, 2) * m * v.dot(v)
              + sp.Rational(1, 2) * (m * l**2 / 12) * rate[angle] ** 2)
        Pi += m * p["g"] * centre[1]
    vP = velocity(P)
    T += sp.Rational(1, 2) * p["mp"] * vP.dot(vP)
    F = tuple(P - (D + p["l3"] * _e(t3)))
    motors = [DCMotor(t1, _I[0], _E[0], La=p["La"], Ra=p["Ra"], k1=p["k1"], k2=p["k2"]),
              DCMotor(t4, _I[1], _E[1], La=p["La"], Ra=p["Ra"], k1=p["k1"], k2=p["k2"])]
    return ConstrainedSystem(
        name="fivebar",
        independent=(t1, t4),
        dependent=(t2, t3),
        velocities=rate,
        kinetic_energy=T,
        potential_energy=Pi,
        constraints=F,
        parameters=tuple(p[k] for k in PARAM_NAMES),
        **attach(motors, velocities=rate,
                 forces={t1: -p["b0"] * rate[t1], t4: -p["b0"] * rate[t4]}),
    )


def parameter_vector(params: FiveBarParameters) -> np.ndarray:
    """Values of `fivebar_system().parameters`, in order."""
    return np.asarray([getattr(params, k) for k in PARAM_NAMES], dtype=float)


# Closed-form geometry in NumPy ---------------------------------------------------
def _ev(angle):
    angle = np.asarray(angle, dtype=float)
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _left(u):
    return np.stack([-u[..., 1], u[..., 0]], axis=-1)


def _base(params):
    return np.array([-params.a / 2, 0.0]), np.array([params.a / 2, 0.0])


def _apex(P0, P1, r0, r1, side):
    """The point at distance r0 from P0 and r1 from P1, on the `side` (+1 left, -1 right)
    of the directed line P0 -> P1; NaN where the circles do not meet."""
    d_vec = P1 - P0
    d = np.hypot(d_vec[..., 0], d_vec[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d_vec / d[..., None]
        along = (r0**2 - r1**2 + d**2) / (2 * d)
        across = np.sqrt(r0**2 - along**2)
    return P0 + along[..., None] * u + (side * across)[..., None] * _left(u)


def forward_assembly(params: FiveBarParameters, theta1, theta4):
    """(theta2, theta3) on the nominal assembly mode (P above BD) for given theta1,
    theta4 (arrays broadcast together): P is the intersection of the circles of
    radius l2 about B and l3 about D on the left of B -> D. NaN where they do not meet."""
    A, E = _base(params)
    B = A + params.l1 * _ev(theta1)
    D = E + params.l4 * _ev(theta4)
    B, D = np.broadcast_arrays(B, D)
    P = _apex(B, D, params.l2, params.l3, 1.0)
    return (np.arctan2(P[..., 1] - B[..., 1], P[..., 0] - B[..., 0]),
            np.arctan2(P[..., 1] - D[..., 1], P[..., 0] - D[..., 0]))


def end_effector(params: FiveBarParameters, q) -> np.ndarray:
    """P (..., 2) of coordinates q (..., 4) in COORDINATES order, along arm 1 (A, B, P)."""
    q = np.asarray(q, dtype=float)
    A, _ = _base(params)
    return A + params.l1 * _ev(q[..., 0]) + params.l2 * _ev(q[..., 2])


def inverse_kinematics(params: FiveBarParameters, target) -> np.ndarray:
    """Coordinates q (..., 4) in COORDINATES order (theta1, theta4, theta2, theta3)
    placing P at `target` (..., 2), in the nominal working mode (elbows outward).

    Raises ValueError naming the first offending target when a target is outside the
    workspace (an arm cannot reach it) or reachable only with P below BD (another
    assembly mode, which forward assembly on the nominal branch would not return).
    """
    P = np.asarray(target, dtype=float)
    A, E = _base(params)
    A, E = np.broadcast_to(A, P.shape), np.broadcast_to(E, P.shape)
    B = _apex(A, P, params.l1, params.l2, 1.0)     # elbow 1 left of A -> P
    D = _apex(E, P, params.l4, params.l3, -1.0)    # elbow 2 right of E -> P
    bad = ~np.all(np.isfinite(B) & np.isfinite(D), axis=-1)
    if np.any(bad):
        where = tuple(np.argwhere(np.atleast_1d(bad))[0]) if np.ndim(bad) else ()
        raise ValueError(f"target={P[where].tolist()!r}: outside the workspace "
                         f"(an arm cannot reach it: |AP| must lie in [|l1 - l2|, l1 + l2] and "
                         f"|EP| in [|l4 - l3|, l4 + l3])")
    below = _cross(D - B, P - B) <= 0.0
    if np.any(below):
        where = tuple(np.argwhere(np.atleast_1d(below))[0]) if np.ndim(below) else ()
        raise ValueError(f"target={P[where].tolist()!r}: reachable in the nominal working "
                         "mode only with P on or below the line BD (not the nominal "
                         "assembly mode)")
    return np.stack([np.arctan2(B[..., 1] - A[..., 1], B[..., 0] - A[..., 0]),
                     np.arctan2(D[..., 1] - E[..., 1], D[..., 0] - E[..., 0]),
                     np.arctan2(P[..., 1] - B[..., 1], P[..., 0] - B[..., 0]),
                     np.arctan2(P[..., 1] - D[..., 1], P[..., 0] - D[..., 0])], axis=-1)


@dataclass(frozen=True)
class Conditioning:
    """Singularity measures (each in [0, 1], 0 at the singularity), arrays of q's batch shape.

    ``type2``: sigma_min/sigma_max of dF/dq_dependent (parallel singularity: the distal
    links collinear). ``type1``: the smaller over the two arms of sigma_min/sigma_max of
    the arm's own Jacobian (serial singularity: an arm stretched or folded).
    """

    type1: np.ndarray
    type2: np.ndarray


def _ratio(M):
    s = np.linalg.svd(M, compute_uv=False)
    return s[..., -1] / s[..., 0]


def conditioning(params: FiveBarParameters, q) -> Conditioning:
    """Type-1 and type-2 measures at coordinates q (..., 4) in COORDINATES order."""
    q = np.asarray(q, dtype=float)
    t1, t4, t2, t3 = (q[..., k] for k in range(4))
    perp = lambda angle, l: l * _left(_ev(angle))  # noqa: E731
    F_dep = np.stack([perp(t2, params.l2), -perp(t3, params.l3)], axis=-1)
    arm1 = np.stack([perp(t1, params.l1), perp(t2, params.l2)], axis=-1)
    arm2 = np.stack([perp(t4, params.l4), perp(t3, params.l3)], axis=-1)
    return Conditioning(type1=np.minimum(_ratio(arm1), _ratio(arm2)), type2=_ratio(F_dep))


# Statics ------------------------------------------------------------------------
@dataclass(frozen=True)
class HoldingPoint:
    """A rest point holding P at a target: coordinates q (COORDINATES order), the motor
    torques (theta1, theta4), currents (i1, i2) and voltages (e1, e2)."""

    q: np.ndarray
    torques: np.ndarray
    currents: np.ndarray
    voltages: np.ndarray


def holding_equilibrium(params: FiveBarParameters, target) -> HoldingPoint:
    """The rest point at `target` (2,), by virtual work in the minimal coordinates.

    With s = (theta1, theta4), the motors hold gravity when k2 i = dPi*/ds, Pi*(s) the
    potential along the loop. The rods' centres are midpoints, so
    Pi* = g [(m1 + m2)/2 yB + (m3 + m4)/2 yD + ((m2 + m3)/2 + mp) yP]; dyP/ds comes from
    the two arms' length conditions (P - B).(dP - dB) = 0, (P - D).(dP - dD) = 0. At
    rest there is no back-EMF, so e = Ra i.
    """
    q = inverse_kinematics(params, np.asarray(target, dtype=float))
    t1, t4, t2, t3 = q
    pr = params
    A, E = _base(pr)
    B = A + pr.l1 * _ev(t1)
    D = E + pr.l4 * _ev(t4)
    P = B + pr.l2 * _ev(t2)
    dB = pr.l1 * _left(_ev(t1))                   # dB/dtheta1
    dD = pr.l4 * _left(_ev(t4))                   # dD/dtheta4
    Jx = np.stack([P - B, P - D])
    Jq = np.diag([(P - B) @ dB, (P - D) @ dD])
    dP = np.linalg.solve(Jx, Jq)                  # dP/ds, 2 x 2
    torques = pr.g * (np.array([(pr.m1 + pr.m2) / 2 * dB[1], (pr.m3 + pr.m4) / 2 * dD[1]])
                      + ((pr.m2 + pr.m3) / 2 + pr.mp) * dP[1])
    currents = torques / pr.k2
    return HoldingPoint(q=q, torques=torques, currents=currents, voltages=pr.Ra * currents)


# MuJoCo's side (mjcf/fivebar.xml) ---------------------------------------------------
#: The MJCF's hinges, in its qpos order: the motor joints carry absolute angles, the
#: elbows (a tree: link 2 on link 1, link 3 on link 4) relative ones.
MJCF_JOINTS = ("theta1", "elbow_B", "theta4", "elbow_D")


def mjcf_joint_values(q) -> dict[str, np.ndarray]:
    """The MJCF joints' values (qpos, or qvel from rates) of coordinates (or their rates)
    q (..., 4) in COORDINATES order: theta1, theta2 - theta1, theta4, theta3 - theta4."""
    q = np.asarray(q, dtype=float)
    t1, t4, t2, t3 = (q[..., k] for k in range(4))
    return dict(zip(MJCF_JOINTS, (t1, t2 - t1, t4, t3 - t4)))


def link_inertials(params: FiveBarParameters) -> dict[str, tuple[float, float, float]]:
    """(mass, centre along the link from its joint, Izz about the centre) of the MJCF's
    bodies link1..link4, with the payload point mass merged exactly into link 2."""
    pr = params
    out = {f"link{k}": (getattr(pr, f"m{k}"), getattr(pr, f"l{k}") / 2,
                        getattr(pr, f"m{k}") * getattr(pr, f"l{k}") ** 2 / 12) for k in range(1, 5)}
    mass = pr.m2 + pr.mp
    if mass > 0.0:
        centre = (pr.m2 * pr.l2 / 2 + pr.mp * pr.l2) / mass
        izz = (pr.m2 * pr.l2**2 / 12 + pr.m2 * (pr.l2 / 2 - centre) ** 2
               + pr.mp * (pr.l2 - centre) ** 2)
        out["link2"] = (mass, centre, izz)
    return out
