r"""The Ball-and-Beam stand as one application of the general method.

This module only states the stand's mechanics: kinetic and potential energy,
the loop-closure constraint, the forces and the armature circuit (14). The
equations of motion come from :mod:`reduced_model.constrained_system`.

State vector of the stand (the paper's x1..x6 order, used everywhere in this
project: reduced models, MuJoCo mapping, CLI, logs):

=====  ===========  ==========================================  =======
index  symbol       meaning                                     unit
=====  ===========  ==========================================  =======
0      r            ball position along the chute, from O       m
1      r_dot        ball speed along the chute                  m/s
2      theta        drive-wheel angle (crank O1B from +x)       rad
3      theta_dot    drive-wheel angular speed                   rad/s
4      i            armature current                            A
5      alpha        chute angle OA above the horizontal         rad
=====  ===========  ==========================================  =======

The multiplier form carries one more state, index 6: ``alpha_dot`` (rad/s).
Independent coordinates: r, theta; dependent: alpha (n = 2, m = 1).

Geometry (x horizontal, z up; the paper's figure 1, in a vertical plane)::

    A = (L cos a, L sin a),    B = (L - d + d cos t, -l + d sin t),
    F(q) = |A - B|^2 - l^2 = 0                                   (1)

Bodies: the ball (point mass m at distance r from O on the chute, with spin
inertia J), the wheel (J0 about its axis), the chute (uniform rod of mass
``beam_mass`` about O) and the lever (uniform rod AB of mass ``lever_mass``,
kinetic energy :math:`m_l (v_A^2 + v_A\cdot v_B + v_B^2)/6`).

Ball spin, two options:

* ``"paper"``: the paper's (10), :math:`\tfrac12 J (\dot r/R)^2`; the ball's
  body still turns with the chute in MuJoCo, which needs a positive inertia,
  so the model carries :math:`\tfrac12 I_f \dot\alpha^2` with
  :data:`PAPER_BALL_FRAME_INERTIA` (1e-10 kg m^2).
* ``"rolling"``: the ball rolls on the moving chute,
  :math:`\tfrac12 J(\dot\alpha - \dot r/R)^2`.

Constraint variants: ``"exact"`` (1), or ``"linearized"``, the textbook
:math:`\alpha = (d/L)\theta` the paper criticizes.

Parameters (:class:`StandParameters`): the single source for the symbolic model and
the MJCF. Every field is in SI units and carries the symbol the paper uses for it. The
paper's model neglects the masses of the chute (beam) and the lever; MuJoCo cannot
simulate a moving body without mass, so the presets give both a small real mass, and
the reduced model is handed exactly the same values.

The paper's printed formulas (:func:`run_audit`), transcribed as printed, against the
derivation: each printed formula is kept as a string of NumPy code in the paper's
symbols, exactly as typeset (typos included), and evaluated next to the quantity this
package derives from first principles. The paper neglects the chute's and the lever's
masses, so the audit uses the preset with both set to zero, and evaluates every formula
for two parameter sets: the preset itself, and one with every parameter scaled by a
fixed factor in [0.8, 1.25] (k1 != k2 among them), so that a formula which confuses two
parameters whose preset values coincide is caught. Differences are entrywise,
``max |printed - derived| / max(|printed|, |derived|)`` over the samples (2 for a
flipped sign, 1 for a spurious or missing term): points on the constraint manifold for
functions of the state, the equilibrium for the matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np
import sympy as sp

from ..constrained_system import ConstrainedSystem
from ..control import solve_equilibrium
from ..drives import DCMotor, attach
from ..linear_design import aizerman_gantmacher, controllability, linearize
from ..numeric import NumericModel
from ..parameters import ParameterError, ParameterSet, check_real_fields, field_doc as _doc
from ..simulation import FormRunner

__all__ = [
    "StandParameters", "PRESETS", "PRESET_PROVENANCE", "DEFAULT_PRESET", "get_preset",
    "MUJOCO_MIN_MASS", "PAPER_BALL_FRAME_INERTIA",
    "STATE_NAMES", "STATE_UNITS", "STATE_INDEX", "MULTIPLIER_STATE_NAMES",
    "BALL_SPIN_OPTIONS", "CONSTRAINT_OPTIONS",
    "stand_system", "parameter_vector", "constraint_residual",
    "chute_angle_closed_form", "dependent_velocity_coefficient",
    "crank_pin", "chute_tip", "upper_equilibrium_angle", "EQUILIBRIA",
    "equilibrium_conditions", "assemble_states", "PRINTED", "run_audit",
]


# ====================================================================================
# Parameters and presets
# ====================================================================================
#: Mass (kg) given to the bodies the paper treats as massless (chute, lever).
#: mujoco4.md: 1e-4..1e-2 kg behave the same; 1e-6 kg worsens the loop residual.
MUJOCO_MIN_MASS = 1e-3

#: Rotational inertia (kg m^2) of the paper-faithful ball's body about its own
#: centre. In that variant the ball does not spin relative to the chute, so its
#: body turns with the chute; the paper's T (10) has no such term, but MuJoCo
#: needs a positive inertia. The reduced model carries the same tiny term.
PAPER_BALL_FRAME_INERTIA = 1e-10


@dataclass(frozen=True)
class StandParameters(ParameterSet):
    """Physical parameters of the Ball-and-Beam stand (SI units).

    The TOML keys are the field names, which are the paper's symbols.
    """

    L: float = field(metadata=_doc("L", "m", "length of the chute OA"))
    l: float = field(metadata=_doc("l", "m", "length of the lever AB"))
    d: float = field(metadata=_doc("d", "m", "radius of the drive wheel (crank O1B)"))
    m: float = field(metadata=_doc("m", "kg", "mass of the ball"))
    R: float = field(metadata=_doc("R", "m", "radius of the ball"))
    J: float = field(metadata=_doc("J", "kg m^2", "moment of inertia of the ball about its centre"))
    J0: float = field(metadata=_doc("J_0", "kg m^2", "inertia reduced to the drive-wheel axis"))
    b0: float = field(metadata=_doc("b_0", "N m s/rad", "viscous friction on the wheel axis"))
    g: float = field(metadata=_doc("g", "m/s^2", "gravitational acceleration"))
    La: float = field(metadata=_doc("L_a", "H", "armature inductance"))
    Ra: float = field(metadata=_doc("R_a", "Ohm", "armature resistance"))
    k1: float = field(metadata=_doc("k_1", "V s/rad", "back-EMF constant at the wheel"))
    k2: float = field(metadata=_doc("k_2", "N m/A", "torque constant at the wheel"))
    beam_mass: float = field(
        metadata=_doc("m_b", "kg", "chute mass, a uniform rod about O (neglected by the paper)")
    )
    lever_mass: float = field(
        metadata=_doc("m_l", "kg", "lever mass, a uniform rod AB (neglected by the paper)")
    )
    voltage_limit: float = field(metadata=_doc("e_max", "V", "drive voltage limit |e| <= e_max"))

    def __post_init__(self) -> None:
        check_real_fields(self)
        strictly_positive = ("L", "l", "d", "m", "R", "J", "J0", "g", "La", "Ra", "k1", "k2",
                             "voltage_limit")
        for name in strictly_positive:
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be > 0")
        for name in ("b0", "beam_mass", "lever_mass"):
            if getattr(self, name) < 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be >= 0")
        if self.d >= self.L:
            raise ParameterError(
                f"d={self.d!r}: the wheel radius must be below the chute length, 0 < d < L={self.L!r}"
            )
        if self.d >= self.l:
            # With l > d the lever end A stays above the crank pin B for every
            # wheel angle, dF/dalpha = 2 L (l - d sin(theta)) != 0 at alpha = 0,
            # so alpha(theta) is well defined near theta = 0 and at theta*.
            raise ParameterError(
                f"d={self.d!r}: the loop closes near theta = 0 only for 0 < d < l={self.l!r}"
            )

    @property
    def rolling_inertia(self) -> float:
        """J / R^2 (kg): the ball's rolling inertia on the slide."""
        return self.J / self.R**2


# --------------------------------------------------------------------------- presets

_SRV02_GEAR = 70.0           # Quanser SRV02 high-gear total ratio Kg
_SRV02_KT = 0.00767          # motor torque constant kt (N m/A)
_SRV02_KM = 0.00767          # motor back-EMF constant km (V s/rad)

PRESETS: dict[str, StandParameters] = {
    "quanser": StandParameters(
        L=0.4255, l=0.15, d=0.0254,
        m=0.064, R=0.0127, J=0.4 * 0.064 * 0.0127**2,
        J0=2.08e-3, b0=0.015, g=9.81,
        La=0.18e-3, Ra=2.6, k1=_SRV02_GEAR * _SRV02_KM, k2=_SRV02_GEAR * _SRV02_KT,
        beam_mass=MUJOCO_MIN_MASS, lever_mass=MUJOCO_MIN_MASS, voltage_limit=10.0,
    ),
    "michigan": StandParameters(
        L=1.0, l=0.2, d=0.03,
        m=0.11, R=0.015, J=9.99e-6,
        J0=2.08e-3, b0=0.015, g=9.81,
        La=0.18e-3, Ra=2.6, k1=_SRV02_GEAR * _SRV02_KM, k2=_SRV02_GEAR * _SRV02_KT,
        beam_mass=MUJOCO_MIN_MASS, lever_mass=MUJOCO_MIN_MASS, voltage_limit=10.0,
    ),
}

PRESET_PROVENANCE: dict[str, str] = {
    "quanser": (
        "Quanser SRV02 + BB01 published figures: beam L = 0.4255 m, arm d = 0.0254 m, ball "
        "0.064 kg / 0.0127 m (J = 2/5 m R^2, solid sphere), Rm = 2.6 Ohm, kt = km = 0.00767, "
        "gear Kg = 70 (k1 = k2 = Kg km = 0.537; gear and motor efficiencies taken as 1, assumed), "
        "Jeq = 2.08e-3 kg m^2, Beq = 0.015 N m s/rad, Lm = 0.18 mH, 10 V drive. Assumed: lever "
        "l = 0.15 m; beam and lever masses 1e-3 kg (the smallest MuJoCo handles well; the paper "
        "neglects them)."
    ),
    "michigan": (
        "Michigan Control Tutorials ball-and-beam: ball m = 0.11 kg, R = 0.015 m, "
        "J = 9.99e-6 kg m^2, lever arm d = 0.03 m, beam L = 1.0 m, g = 9.81. Assumed: lever "
        "l = 0.2 m, the Quanser SRV02 drive (J0, b0, La, Ra, k1 = k2, 10 V), beam and lever "
        "masses 1e-3 kg."
    ),
}

DEFAULT_PRESET = "quanser"


def get_preset(name: str) -> StandParameters:
    try:
        return PRESETS[name]
    except KeyError:
        raise ParameterError(
            f"preset={name!r}: unknown preset; valid presets: {', '.join(sorted(PRESETS))}"
        ) from None


# ====================================================================================
# The statement: T, Pi, F, Q and the armature circuit
# ====================================================================================
STATE_NAMES = ("r", "r_dot", "theta", "theta_dot", "i", "alpha")
STATE_UNITS = ("m", "m/s", "rad", "rad/s", "A", "rad")
STATE_INDEX = {name: k for k, name in enumerate(STATE_NAMES)}
MULTIPLIER_STATE_NAMES = STATE_NAMES + ("alpha_dot",)

BALL_SPIN_OPTIONS = ("paper", "rolling")
CONSTRAINT_OPTIONS = ("exact", "linearized")

# Symbols ----------------------------------------------------------------------
r, theta, alpha = sp.symbols("r theta alpha", real=True)
r_dot, theta_dot, alpha_dot = sp.symbols("r_dot theta_dot alpha_dot", real=True)
i_a, e_v = sp.symbols("i e", real=True)
_PARAM_NAMES = tuple(f.name for f in fields(StandParameters) if f.name != "voltage_limit")
PARAM_SYMBOLS = {name: sp.Symbol(name, positive=True) for name in _PARAM_NAMES}
I_f = sp.Symbol("I_f", nonnegative=True)   # ball-frame inertia of the paper ball


def _p(name: str) -> sp.Symbol:
    return PARAM_SYMBOLS[name]


@lru_cache(maxsize=None)
def stand_system(ball: str = "paper", constraint: str = "exact") -> ConstrainedSystem:
    """T, Pi, F, Q and the armature circuit of the stand, as a ConstrainedSystem."""
    if ball not in BALL_SPIN_OPTIONS:
        raise ValueError(f"ball={ball!r}: valid options {BALL_SPIN_OPTIONS}")
    if constraint not in CONSTRAINT_OPTIONS:
        raise ValueError(f"constraint={constraint!r}: valid options {CONSTRAINT_OPTIONS}")
    L, l, d, m, R, J, J0 = (_p(k) for k in ("L", "l", "d", "m", "R", "J", "J0"))
    b0, g, La, Ra, k1, k2 = (_p(k) for k in ("b0", "g", "La", "Ra", "k1", "k2"))
    mb, ml = _p("beam_mass"), _p("lever_mass")

    A = sp.Matrix([L * sp.cos(alpha), L * sp.sin(alpha)])
    B = sp.Matrix([L - d + d * sp.cos(theta), -l + d * sp.sin(theta)])
    vA = A.diff(alpha) * alpha_dot
    vB = B.diff(theta) * theta_dot

    T_ball = sp.Rational(1, 2) * m * (r_dot**2 + (r * alpha_dot) ** 2)
    if ball == "paper":
        T_spin = sp.Rational(1, 2) * J * (r_dot / R) ** 2 + sp.Rational(1, 2) * I_f * alpha_dot**2
    else:
        T_spin = sp.Rational(1, 2) * J * (alpha_dot - r_dot / R) ** 2
    T_wheel = sp.Rational(1, 2) * J0 * theta_dot**2
    T_beam = sp.Rational(1, 2) * (mb * L**2 / 3) * alpha_dot**2
    T_lever = ml / 6 * (vA.dot(vA) + vA.dot(vB) + vB.dot(vB))
    T = T_ball + T_spin + T_wheel + T_beam + T_lever

    Pi = m * g * r * sp.sin(alpha) + mb * g * (L / 2) * sp.sin(alpha) + ml * g * (A[1] + B[1]) / 2

    if constraint == "exact":
        F = (A - B).dot(A - B) - l**2
    else:
        F = alpha - d / L * theta

    params = tuple(PARAM_SYMBOLS[k] for k in _PARAM_NAMES)
    if ball == "paper":
        params = params + (I_f,)
    return ConstrainedSystem(
        name=f"ballbeam-{ball}-{constraint}",
        independent=(r, theta),
        dependent=(alpha,),
        velocities={r: r_dot, theta: theta_dot, alpha: alpha_dot},
        kinetic_energy=T,
        potential_energy=Pi,
        constraints=(F,),
        parameters=params,
        # The armature circuit (14) and the motor's torque k2 i on the wheel; the
        # wheel's viscous friction is the mechanism's own.
        **attach([DCMotor(theta, i_a, e_v, La=La, Ra=Ra, k1=k1, k2=k2)],
                 velocities={r: r_dot, theta: theta_dot, alpha: alpha_dot},
                 forces={theta: -b0 * theta_dot}),
    )


#: The redundant-form state in the paper's order, as symbols of the system.
STATE_SYMBOLS = (r, r_dot, theta, theta_dot, i_a, alpha)


def parameter_vector(params: StandParameters, ball: str = "paper") -> np.ndarray:
    """Values of `stand_system(ball).parameters`, in order."""
    values = [getattr(params, k) for k in _PARAM_NAMES]
    if ball == "paper":
        values.append(PAPER_BALL_FRAME_INERTIA)
    return np.asarray(values, dtype=float)


# Geometry in NumPy (used for assembly, residual monitoring and tests) -----------
def chute_tip(params: StandParameters, alpha_v):
    a = np.asarray(alpha_v, dtype=float)
    return np.stack([params.L * np.cos(a), params.L * np.sin(a)], axis=-1)


def crank_pin(params: StandParameters, theta_v):
    t = np.asarray(theta_v, dtype=float)
    return np.stack([params.L - params.d + params.d * np.cos(t),
                     -params.l + params.d * np.sin(t)], axis=-1)


def constraint_residual(params: StandParameters, theta_v, alpha_v):
    """F(q) of the paper's (1), in m^2 (zero on the constraint manifold)."""
    diff = chute_tip(params, alpha_v) - crank_pin(params, theta_v)
    return np.sum(diff * diff, axis=-1) - params.l**2


def chute_angle_closed_form(params: StandParameters, theta_v):
    """alpha(theta) on the assembly branch through (0, 0): intersection of two circles.

    A lies on the circle of radius L about O and on the circle of radius l about
    B; NaN where they do not meet (the loop cannot close).
    """
    B = crank_pin(params, theta_v)
    rho = np.hypot(B[..., 0], B[..., 1])
    cos_gap = (params.L**2 + rho**2 - params.l**2) / (2 * params.L * rho)
    with np.errstate(invalid="ignore"):
        return np.arctan2(B[..., 1], B[..., 0]) + np.arccos(cos_gap)


def dependent_velocity_coefficient(params: StandParameters, theta_v, alpha_v):
    """b(theta, alpha) = d alpha / d theta = -F_theta / F_alpha along the constraint."""
    A = chute_tip(params, alpha_v)
    B = crank_pin(params, theta_v)
    diff = A - B
    dA = np.stack([-A[..., 1], A[..., 0]], axis=-1)
    dB = np.stack([-params.d * np.sin(theta_v), params.d * np.cos(theta_v)], axis=-1)
    F_alpha = 2 * np.sum(diff * dA, axis=-1)
    F_theta = -2 * np.sum(diff * dB, axis=-1)
    return -F_theta / F_alpha


def upper_equilibrium_angle(params: StandParameters) -> float:
    """theta* != 0 with alpha = 0: d (1 - cos t) = l sin t, so tan(t/2) = l/d."""
    return float(2.0 * np.arctan2(params.l, params.d))


# The stand's set points (the paper's section 5) -----------------------------------
#: The two equilibria with the ball at r0 and the chute level (alpha = 0): ``zero``,
#: theta = 0 with the lever vertical (figure 2); ``upper``, theta = theta* != 0 (figure 3).
EQUILIBRIA = ("zero", "upper")


def equilibrium_conditions(params: StandParameters, kind: str = "zero",
                           r0: float | None = None):
    """The rest point with the ball at `r0` (default L/2) and alpha = 0: (fixed values,
    unknowns with their Newton guesses, check), by name. Only the guesses tell the two
    equilibria apart (theta is found from the constraint itself); `check(values)` returns
    '' or why the solution is not the one asked for."""
    if kind not in EQUILIBRIA:
        raise ValueError(f"equilibrium={kind!r}: valid equilibria {', '.join(EQUILIBRIA)}")
    r0 = params.L / 2 if r0 is None else float(r0)
    if not 0.0 < r0 < params.L:
        raise ValueError(f"r0={r0!r}: the ball must rest on the chute, 0 < r0 < L={params.L}")
    theta_guess = 0.0 if kind == "zero" else upper_equilibrium_angle(params) * 0.97

    def check(values) -> str:
        theta = values["theta"]
        if kind == "zero" and abs(theta) > 1e-9:
            return f"equilibrium='zero': Newton converged to theta={theta!r}"
        if kind == "upper" and abs(theta) < 1e-6:
            return "equilibrium='upper': no theta* != 0 with alpha = 0 for this geometry"
        return ""
    return ({"r": r0, "alpha": 0.0}, {"theta": theta_guess, "i": 0.0, "e": 0.0}, check)


def assemble_states(params: StandParameters, x5: np.ndarray, *, constraint: str = "exact"):
    """Paper-order states (batch x 6) from (r, r_dot, theta, theta_dot, i): alpha on the
    assembly branch through (0, 0), the closed form refined by Newton's method on (1)
    (the linearized constraint's alpha = d/L theta as it is)."""
    x5 = np.atleast_2d(np.asarray(x5, dtype=float))
    theta = x5[:, 2]
    if constraint == "linearized":
        alpha = params.d / params.L * theta
    else:
        alpha = chute_angle_closed_form(params, theta)
        q, _ = _paper_numeric().close_constraints(np.column_stack([x5[:, 0], theta, alpha]),
                                                  parameter_vector(params, "paper"))
        alpha = q[:, 2]
    return np.column_stack([x5, alpha])


@lru_cache(maxsize=1)
def _paper_numeric():
    return NumericModel(stand_system("paper", "exact"), STATE_SYMBOLS)


# ====================================================================================
# The paper's printed formulas against the derivation
# ====================================================================================
#: The formulas as printed (eq. number -> code). Symbols: the parameter names,
#: r, rd (r_dot), th (theta), thd, al (alpha), i, r0, and x-indices as in (16).
PRINTED = {
    "(11)": "d*((d-L)*sin(th) + L*sin(th-al) + l*cos(th)) / (L*(-(d-L)*sin(al) - d*sin(th-al) + l*cos(al)))",
    "(12)": "m*rd**2/2 + (m*(r*b11)**2 + J0)*thd**2/2 + J*(rd/R)**2/2",
    "(13) r_ddot": "(m*r*(d/L*thd)**2 - m*g*sin(d/L*th)) / (m + J/R**2)",
    "(13) theta_ddot": "(-b0*thd + k2*i - 2*m*r*(d/L)**2*rd*thd - m*g*r*d/L*cos(d/L*th)) / (J0 + m*(r*d/L)**2)",
    "(15) i0": "m*g*r0*d/L / k2",
    "(15) e0": "Ra*m*g*r0*d/L / (k1*k2)",
    "(16)": """[[0, 1, 0, 0, 0, 0],
 [0, 0, 0, 0, 0, -m*g/(m + J/R**2)],
 [0, 0, 0, 1, 0, 0],
 [-m*g*d/L/Jr, 0, 2*d**2*m*g*r0/l*d/Jr, b0/Jr, -k2/Jr, -2*d**2*m*g*r0/l*L/Jr],
 [0, 0, 0, -k2/La, -Ra/La, 0],
 [0, 0, 0, d/L, 0, 0]]""",
    "(18)": """[[0, 1, 0, 0, 0, 0],
 [0, 0, -m*g*d/L/(m + J/R**2), 0, 0, -m*g/(m + J/R**2)],
 [0, 0, 0, 1, 0, 0],
 [-m*g*d/L/Jr, 0, 0, b0/Jr, -k2/Jr, -2*d**2*m*g*r0/L/Jr],
 [0, 0, 0, -k2/La, -Ra/La, 0],
 [0, 0, 0, 0, 0, 0]]""",
    "(19) P": """[[0, 1, 0, 0, 0],
 [0, 1, -m*g*d/L/(m + J/R**2), 0, 0],
 [0, 0, 0, 1, 0],
 [-m*g*d/L/Jr, 0, 0, -m*g*d/L/(m + J/R**2), -k2/(m + J/R**2)],
 [0, 0, 0, -k2/La, -Ra/La]]""",
    "(20)": "5",
    "theta*": "2*arcsin(l/sqrt(l**2 + d**2))",
}

_NOTES = {
    "(11)": "printed numerator has (d-L) sin(theta) + L sin(theta-alpha); the derivation gives "
            "(L-d) sin(theta) - L sin(theta-alpha): both signs flipped; the denominator agrees",
    "(12)": "follows from (11), so it inherits its error",
    "(13) r_ddot": "the printed equations are those of the linearized constraint alpha = (d/L) "
                   "theta, the textbook model the paper criticizes",
    "(13) theta_ddot": "as (13) r_ddot",
    "(15) e0": "e0 = Ra i0 (the back-EMF vanishes at rest); the printed 1/k1 is dimensionally wrong",
    "(16)": "row 4: signs of b0 and k2 flipped, spurious (2 d^2 m g r0 / l)(d x3 - L x6) "
            "term; row 5: k2 printed for the back-EMF constant k1",
    "(18)": "row 4 as in (16), and a spurious coupling to f; row 5 k2 for k1",
    "(19) P": "P[1,1] = 1 (should be 0), row 4 garbled (entries of the ball row and "
              "the ball's mass in the current coefficient)",
}


def _paper_params(params: StandParameters) -> StandParameters:
    return params.replace(beam_mass=0.0, lever_mass=0.0)


def _scaled(params: StandParameters) -> StandParameters:
    factors = np.linspace(0.8, 1.25, len(fields(params)))
    values = {f.name: getattr(params, f.name) * k for f, k in zip(fields(params), factors)}
    values.update(beam_mass=0.0, lever_mass=0.0, d=params.d * 1.1, l=params.l * 0.9)
    return StandParameters(**values)


def _namespace(params: StandParameters, **extra) -> dict:
    ns = {k: getattr(params, k) for k in params.as_dict()}
    ns.update(sin=np.sin, cos=np.cos, sqrt=np.sqrt, arcsin=np.arcsin)
    ns.update(extra)
    return ns


def _model(params: StandParameters) -> FormRunner:
    """The redundant form in the paper's state order, with the paper's T (10): no
    ball-frame inertia."""
    p = parameter_vector(params, "paper").copy()
    system = stand_system("paper", "exact")
    p[[s.name for s in system.parameters].index("I_f")] = 0.0
    return FormRunner(_paper_numeric(), p)


def _samples(params: StandParameters, count: int = 25, seed: int = 11) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x5 = np.column_stack([rng.uniform(0.05, params.L, count), rng.uniform(-0.5, 0.5, count),
                          rng.uniform(-0.5, 0.5, count), rng.uniform(-5, 5, count),
                          rng.uniform(-1, 1, count)])
    return assemble_states(params, x5)


def _equilibrium(params: StandParameters, kind: str, r0: float):
    fixed, guess, _ = equilibrium_conditions(params, kind, r0)
    return solve_equilibrium(stand_system("paper", "exact"),
                             parameter_vector(params, "paper"), fixed, guess)


def _rel(printed, derived) -> tuple[float, int]:
    """Largest entrywise relative difference |p - d| / max(|p|, |d|), and its flat index.

    Entries where both are below 1e-12 of the largest derived magnitude count as equal.
    """
    printed, derived = np.asarray(printed, float).ravel(), np.asarray(derived, float).ravel()
    floor = 1e-12 * max(np.max(np.abs(derived)), 1e-300)
    denom = np.maximum(np.maximum(np.abs(printed), np.abs(derived)), floor)
    rel = np.abs(printed - derived) / denom
    k = int(np.argmax(rel))
    return float(rel[k]), k


def run_audit(params: StandParameters, *, tol: float = 1e-9) -> list[dict]:
    """One row per printed formula: code, derived quantity, max relative difference, verdict."""
    rows: dict[str, dict] = {}

    def record(key, derived_desc, diff, where):
        row = rows.setdefault(key, {"formula": key, "printed": PRINTED[key], "derived": derived_desc,
                                    "max_relative_difference": 0.0, "where": ""})
        if diff >= row["max_relative_difference"]:
            row["max_relative_difference"] = diff
            row["where"] = where

    for pset in (_paper_params(params), _scaled(params)):
        tag = "preset" if pset == _paper_params(params) else "scaled parameters"
        z = _samples(pset)
        r, rd, th, thd, i, al = z.T
        model = _model(pset)
        ns = _namespace(pset, r=r, rd=rd, th=th, thd=thd, i=i, al=al)
        b_derived = dependent_velocity_coefficient(pset, th, al)
        b_printed = eval(PRINTED["(11)"], ns)
        diff, k = _rel(b_printed, b_derived)
        record("(11)", "b = -F_theta / F_alpha from (1)", diff,
               f"{tag}: theta={th[k]:.3f}, alpha={al[k]:.4f}")
        T_derived, _ = model.numeric.energy_parts(z, model.p)
        ns["b11"] = b_printed
        diff, k = _rel(eval(PRINTED["(12)"], ns), T_derived)
        record("(12)", "T* = T(q, r_dot, theta_dot, B theta_dot)", diff,
               f"{tag}: theta={th[k]:.3f}")
        acc = model.rhs(z, np.zeros((len(z), 1)))
        for key, col in (("(13) r_ddot", 1), ("(13) theta_ddot", 3)):
            diff, k = _rel(eval(PRINTED[key], ns), acc[:, col])
            record(key, "Shulgin's equations (8) with the constraint (1)", diff,
                   f"{tag}: theta={th[k]:.3f}, r={r[k]:.3f}")
        r0 = 0.45 * pset.L
        eq = _equilibrium(pset, "zero", r0)
        system, pvec = stand_system("paper", "exact"), parameter_vector(pset, "paper")
        lin = linearize(system, pvec, eq, STATE_SYMBOLS)
        trans = aizerman_gantmacher(system, lin, pvec, eq)
        Jr = pset.J0 + pset.m * (r0 * pset.d / pset.L) ** 2
        ns0 = _namespace(pset, r0=r0, Jr=Jr)
        for key, value, desc in (("(15) i0", eq[i_a], "static balance of (8) at alpha = 0"),
                                 ("(15) e0", eq[e_v], "(14) at rest: e0 = Ra i0")):
            diff, _ = _rel(eval(PRINTED[key], ns0), value)
            record(key, desc, diff, tag)
        for key, derived, desc in (
                ("(16)", lin.A, "Jacobian of (8)+(14) at the equilibrium"),
                ("(18)", trans.A_tilde, "A after alpha = f + b* theta"),
                ("(19) P", trans.P, "controlled 5x5 block of (18)")):
            printed = np.array(eval(PRINTED[key], ns0), dtype=float)
            diff, k = _rel(printed, derived)
            row, col = divmod(k, derived.shape[1])
            record(key, desc, diff, f"{tag}: entry ({row + 1},{col + 1})")
        rank = controllability(trans.P, trans.Q).rank
        record("(20)", f"PBH rank of (P, Q) = {rank}", abs(rank - 5) / 5, tag)
        theta_star = _equilibrium(pset, "upper", r0)[theta]
        diff, _ = _rel(eval(PRINTED["theta*"], ns0), theta_star)
        record("theta*", "Newton solution of (1) with alpha = 0, theta != 0", diff, tag)

    out = []
    for key in PRINTED:
        row = rows[key]
        agrees = row["max_relative_difference"] <= tol
        row["verdict"] = "agrees" if agrees else "differs"
        row["note"] = "" if agrees else _NOTES.get(key, "")
        out.append(row)
    return out
