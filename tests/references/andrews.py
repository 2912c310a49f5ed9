"""Andrews' squeezing mechanism: published problem, reference solution and scoring.

A plain data/helper module (not a test file).  Everything "published" below is
transcribed from the CWI/Bari *Test Set for IVP Solvers* problem ``andrews``
(index-3 DAE, 27 unknowns, t in [0, 0.03]; Hairer & Wanner, *Solving ODEs II*,
sec. VII.7).  The numerical functions are this module's own code written from
the published formulas.

Sources (stored public copies read for this module)
----------------------------------------------------
[A] ``fons/JavaOdeInt``: ``fodeint/mebdfi/txt/andrewi.f`` (commit 8b41837f),
    the Test Set's MEBDFI driver for andrews, dated 02/04/2000: subroutine F
    (parameters, mass matrix ``m``, forces ``ff``, ``gp``, ``g``), INITIAL
    (consistent initial values, 30 digits), SOLN (reference at t = 0.03) and
    its own SCD routine (relative error, components 1..7 only).
[B] MATLAB transcription of the same driver ("ANDREW", August 2005; stored
    copy, search-index file id 3435911596).  Identical numbers; its SOLN block
    carries the provenance comment of the reference solution: "from CWI,
    computed at Cray C90, using Cray double precision: Solving Andrews'
    squeezing mechanism using PSIDE, rtol = atol = 1d-14; 1112 steps,
    1022 accepted, 26000 f evaluations, CPU 56.74 s".
[C] Test Set ``src/auxil/report.f`` (header ``$Id: report.F,v 1.20 2006/10/31
    09:00:44 testset Exp $``, release 2.3; stored copy, search-index file id
    5753974729; upstream http://www.dm.uniba.it/~testset/src/auxil/report.f),
    subroutine ``getscd``: the definition of scd and mescd used below.
[D] R package deTestSet (Soetaert, Cash, Mazzia): ``printpr()`` in an R
    utilities source of it (stored copy, file id 1336755597; repository
    path not identified) and ``R/ex_andrews.R``
    (rdrr.io/cran/deTestSet/src/R/ex_andrews.R): same parameters; prints the
    mescd over *all* 27 components; default rtol = atol = 1e-7.

Formulation and sign convention (as in [A], subroutine F)
---------------------------------------------------------
y = (q, q', w, lambda) with q = (beta, Theta, gamma, Phi, delta, Omega,
epsilon), w = q'' and 6 multipliers.  F returns
``dy[0:14] = y[7:21]``, ``dy[14:21] = M(q) w - ff(q, q') + G(q)^T lambda``,
``dy[21:27] = g(q)``, with the mass matrix of the DAE diag(I_14, 0_13); hence

    q' = v,   v' = w,   M(q) w = ff(q, v) - G(q)^T lambda,   0 = g(q),

G = ``gp`` = dg/dq (6x7).  (I checked with sympy that the published ``gp`` is
exactly the Jacobian of the published ``g``, and that the velocity terms of
``ff`` are exactly minus the Coriolis/centrifugal terms of M(q), so that
E = 1/2 v^T M v + 1/2 c0 (L - l0)^2 - mom*beta is conserved; see
:func:`energy`.)

Scoring: scd and mescd as the Test Set defines them ([C], ``getscd``)
---------------------------------------------------------------------
For the numerical solution y and reference yref at t_end (per component i):

    aerr_i  = |yref_i - y_i|
    rerr_i  = |yref_i - y_i| / |yref_i|             (only if |yref_i| >= 1e-200)
    mixed_i = |yref_i - y_i| / (atol_i/rtol_i + |yref_i|)
    scd     = -log10(max_{i not skipped} rerr_i)     ("using relative error")
    mescd   = -log10(max_{i} mixed_i)                ("using mixed error")

A zero maximum is replaced by uround = 1e-16 (so 16 is the cap).  For
problm = 'andrews' the skip rule is ``i .gt. 7`` (only the 7 positions count
for scd, abs and rel), but the mescd skip flag is ``skipime = .false.`` for
every problem: the mixed error runs over all 27 components, multipliers and
accelerations included.  deTestSet [D] does the same (min over all columns of
-log10(|y - ref|/(atol/rtol + |ref|))).  atol/rtol are the user's tolerances of
the run being scored (scalars unless the problem sets vector tolerances; the
andrews drivers [A], [B] use scalars, rtol = atol).  The older per-driver SCD in [A]
is the relative-error scd on components 1..7 only.  Tolerances the sources
use: [A] loops rtol = atol = 10^-2 ... 10^-10 in steps of 10^-1/2 (17 runs);
[B] uses rtol = atol = 1e-8; [D] defaults to rtol = atol = 1e-7.  (The Test
Set report PDF, Mazzia/Magherini/Iavernaro, Report 43/2006, release 2.3, was
not readable here beyond its first page, so I could not check its andrews
tolerance range.)

Independent check of the published reference (measured, not test expectations)
-------------------------------------------------------------------------------
All numbers in this section were measured on this machine (scratch scripts in
/tmp/andrews_ref/, not part of the repository).  They are documentation, not
test expectations.  "digits" of a group = -log10(max relative error over the
components of that group).

Consistency of the published data.  The published initial values are
consistent to ~30 digits: max|g(q0)| = 1.1e-31, and solving the index-1
system at (q0, v0 = 0) in 34-digit arithmetic reproduces the published
w0 = (14222.44..., -10666.83..., 0, ...) and lambda0 = (98.566..., -6.1226...,
0, ...) to all 30 printed digits (in double, with this module's numpy code: to
9e-16 relative; ``testset_f(INITIAL)[14:]`` is at most 2.2e-15).  The
published reference at t = 0.03 satisfies g to 7e-17, but G v = 0 only to
9.9e-10, and its w, lambda differ by up to 1.3e-6 (relative) from the w,
lambda the index-1 solve gives from its own (q, v).

Method 1 (high precision; gives HIGH_PRECISION).  Index-1 ODE for y = (q, v)
(14): q'' from [M G^T; G 0][q''; lambda] = [ff; -bias], bias = d(G v)/dq v,
all from sympy expressions with the parameters as exact decimals
(symbolic.py, mpmodel.py; the sympy model also confirms gp == dg/dq and the
Lagrangian structure of ff).  mpmath (pure-Python backend), Gragg-Bulirsch-
Stoer extrapolation: explicit midpoint rule with n_j = 2j steps, j = 1..K,
Aitken-Neville extrapolation in h^2 (order 2K), adaptive macro steps on
|T_KK - T_K,K-1| <= TOL (1 + |y|), from the 30-digit published initial
values to t = 0.03 exactly.  Command (74 s, 32125 RHS evaluations):

    cd /tmp/andrews_ref && /work/main/.venv/bin/python run_mp.py 1e-36 16 50 mp_tol36_k16.json

Convergence: runs with (TOL, K, dps) = (1e-30, 14, 44), (1e-24, 12, 34),
(1e-20, 10, 30) agree with the 1e-36 run to >= 27.5, >= 20.9 and >= 18.0
digits (pos/vel/acc/lam: 28.7/27.6/27.5/28.2; 22.3/21.1/20.9/21.7;
18.8/18.1/18.0/18.3).  At t = 0.03 (1e-36 run): max|g| = 1.1e-31 (the residual
of the initial values, carried unchanged), max|G v| = 6e-36, relative energy
change < 1e-32.  Rounding the parameters and initial values to binary64
(ANDREWS_DOUBLE_PARAMS=1 ANDREWS_DOUBLE_INIT=1, otherwise the same as the
1e-24 run) moves the t = 0.03 solution by 14.95/13.09/12.91/14.10 digits: about
13 digits is the most a double-precision computation can be expected to share
with HIGH_PRECISION.

Method 2 (double precision, this module's numpy code).  ``dop853_solution``:
scipy DOP853 on ``index1_rhs`` from INITIAL[:14], rtol = atol = tol.
Command: ``/work/main/.venv/bin/python /tmp/andrews_ref/run_dop853.py``.

    tol      steps  nfev  digits vs HIGH_PRECISION   max|g|   max|Gv|  rel. energy drift
                          pos   vel   acc   lam
    1e-12    214    3230  11.23 10.34 10.69 10.73    8.8e-15  1.1e-12  -5.7e-13
    1e-13    281    3914  12.12 10.76 10.66 11.41    1.1e-15  1.4e-13  -8.7e-14
    1e-14*   345    4802  13.28 11.74 11.64 12.42    4.2e-16  6.4e-14  -2.5e-14
    (* scipy raises rtol to 2.2e-14)

Published REFERENCE vs the converged solutions.  Against HIGH_PRECISION
the published values have pos 9.57, vel 7.29, acc 5.88, lam 5.90 digits, and
DOP853 at 1e-12, 1e-13, 1e-14 and every mpmath run give the same figures to
two decimals: the discrepancy is in the published values, far beyond the
PSIDE run's rtol = atol = 1e-14 (a local tolerance, not a global error bound).
Worst components: gamma rel 2.7e-10 (beta abs 1.1e-9, rel 7.2e-11);
epsilon_dot rel 5.1e-8 (gamma_dot, Phi_dot, Omega_dot 2.8e-8); epsilon_ddot
rel 1.3e-6 (abs 1.3e-2), Theta_ddot 1.1e-6; lambda6 rel 1.26e-6.  The position
errors are a pure phase error: for all 7 positions, REFERENCE - HIGH_PRECISION
= v_i * delta with delta = 1.005e-12 s (same to 3 digits for every
component), i.e. the published positions are the true configuration at
t = 0.03 + 1.0e-12 on the constraint manifold.  The velocity errors are not a
pure shift (ratios 0.8e-12 to 4.4e-12).  The published (q, v) also have a
relative energy error of -1.5e-10.

What this means for scoring.  A perfect solution scores against REFERENCE:
scd (positions, relative) = 9.57; mescd with atol = rtol (any common value;
only atol/rtol enters) = 5.88 over the Test Set's 27 components (worst:
epsilon_ddot), 10.07 over the positions only, 7.58 over positions and
velocities.  So differences beyond about scd 9.5 / mescd 5.9 cannot be
resolved with the published reference; score against HIGH_PRECISION
(``ref=HIGH_PRECISION``) for tighter checks.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np

__all__ = [
    "PARAMETER_STRINGS", "PARAMETERS", "COORDINATES", "COMPONENT_NAMES",
    "POSITIONS", "VELOCITIES", "ACCELERATIONS", "MULTIPLIERS",
    "INITIAL_T", "INITIAL_STRINGS", "INITIAL",
    "REFERENCE_T", "REFERENCE_STRINGS", "REFERENCE",
    "SCD_COMPONENTS", "MESCD_COMPONENTS", "UROUND",
    "HIGH_PRECISION_T", "HIGH_PRECISION_STRINGS", "HIGH_PRECISION",
    "mass_matrix", "forcing", "constraints", "constraint_jacobian",
    "constraint_bias", "accelerations_and_multipliers", "index1_rhs",
    "testset_f", "energy", "dop853_solution",
    "significant_digits", "mixed_significant_digits",
]

# --------------------------------------------------------------------------
# 1. Parameters, exactly as printed in subroutine F of [A] (Fortran PARAMETER
#    statement, ``d0`` suffix dropped).  Same values in [B] and [D].
# --------------------------------------------------------------------------
PARAMETER_STRINGS: dict[str, str] = {
    "m1": ".04325", "m2": ".00365", "m3": ".02373", "m4": ".00706",
    "m5": ".07050", "m6": ".00706", "m7": ".05498",
    "xa": "-.06934", "ya": "-.00227",
    "xb": "-0.03635", "yb": ".03273",
    "xc": ".014", "yc": ".072", "c0": "4530",
    "i1": "2.194e-6", "i2": "4.410e-7", "i3": "5.255e-6", "i4": "5.667e-7",
    "i5": "1.169e-5", "i6": "5.667e-7", "i7": "1.912e-5",
    "d": "28e-3", "da": "115e-4", "e": "2e-2", "ea": "1421e-5",
    "rr": "7e-3", "ra": "92e-5", "l0": "7785e-5",
    "ss": "35e-3", "sa": "1874e-5", "sb": "1043e-5", "sc": "18e-3", "sd": "2e-2",
    "ta": "2308e-5", "tb": "916e-5", "u": "4e-2", "ua": "1228e-5", "ub": "449e-5",
    "zf": "2e-2", "zt": "4e-2", "fa": "1421e-5", "mom": "33e-3",
}
PARAMETERS: dict[str, float] = {k: float(v) for k, v in PARAMETER_STRINGS.items()}

# --------------------------------------------------------------------------
# 2. Names and index groups of the 27 DAE unknowns (order of [A]).
# --------------------------------------------------------------------------
COORDINATES: tuple[str, ...] = ("beta", "Theta", "gamma", "Phi", "delta", "Omega", "epsilon")
COMPONENT_NAMES: tuple[str, ...] = (
    COORDINATES
    + tuple(c + "_dot" for c in COORDINATES)
    + tuple(c + "_ddot" for c in COORDINATES)
    + tuple(f"lambda{k}" for k in range(1, 7))
)
POSITIONS = slice(0, 7)
VELOCITIES = slice(7, 14)
ACCELERATIONS = slice(14, 21)
MULTIPLIERS = slice(21, 27)

# --------------------------------------------------------------------------
# 3. Published consistent initial values (subroutine INITIAL of [A], same in
#    [B]; printed to 30 digits) and the reference solution at t = 0.03
#    (subroutine SOLN of [A]/[B]; PSIDE, Cray C90, rtol = atol = 1e-14).
#    The strings keep the full printed precision; the arrays are doubles.
# --------------------------------------------------------------------------
INITIAL_T = 0.0
INITIAL_STRINGS: tuple[str, ...] = (
    "-0.0617138900142764496358948458001",
    "0",
    "0.455279819163070380255912382449",
    "0.222668390165885884674473185609",
    "0.487364979543842550225598953530",
    "-0.222668390165885884674473185609",
    "1.23054744454982119249735015568",
    "0", "0", "0", "0", "0", "0", "0",
    "14222.4439199541138705911625887",
    "-10666.8329399655854029433719415",
    "0", "0", "0", "0", "0",
    "98.5668703962410896057654982170",
    "-6.12268834425566265503114393122",
    "0", "0", "0", "0",
)
INITIAL = np.array([float(s) for s in INITIAL_STRINGS])

REFERENCE_T = 0.03
REFERENCE_STRINGS: tuple[str, ...] = (
    "0.1581077119629904e+2",
    "-0.1575637105984298e+2",
    "0.4082224013073101e-1",
    "-0.5347301163226948e+0",
    "0.5244099658805304e+0",
    "0.5347301163226948e+0",
    "0.1048080741042263e+1",
    "0.1139920302151208e+4",
    "-0.1424379294994111e+4",
    "0.1103291221937134e+2",
    "0.1929337464421385e+2",
    "0.5735699284790808e+0",
    "-0.1929337464421385e+2",
    "0.3231791658026955e+0",
    "-0.2463176316945196e+5",
    "0.5185037701610329e+5",
    "0.3241025686413781e+6",
    "0.5667493645176213e+6",
    "0.1674362929479361e+5",
    "-0.5667493645176222e+6",
    "0.9826520791458422e+4",
    "0.1991753333731910e+3",
    "-0.2975531228015052e+2",
    "0.2306654119098399e+2",
    "0.3145271365475927e+2",
    "0.2264249232082739e+2",
    "0.1161740700019673e+2",
)
REFERENCE = np.array([float(s) for s in REFERENCE_STRINGS])

# Components the Test Set scores ([C], getscd): scd over the positions only
# (skip rule ``i .gt. 7`` for 'andrews'); mescd over all 27 components.
SCD_COMPONENTS: tuple[int, ...] = tuple(range(7))
MESCD_COMPONENTS: tuple[int, ...] = tuple(range(27))
UROUND = 1.0e-16  # [C]: a zero maximum error is replaced by this

# High-precision solution at t = 0.03 of the published problem (exact decimal
# parameters, published 30-digit initial values), 25 significant digits, same
# component order as REFERENCE.  Measured, not published: see the module
# docstring ("Independent check") for the method; it agrees with a second run
# at TOL = 1e-30 to >= 27.5 digits in every component group.  Digits beyond
# ~13 describe the exact-decimal problem: binary64 rounding of the parameters
# and initial values alone moves the t = 0.03 solution by up to 1e-13 (rel).
HIGH_PRECISION_T = 0.03
HIGH_PRECISION_STRINGS: tuple[str, ...] = (
    "1.581077119515370709711939e+1",
    "-1.575637105841183946972775e+1",
    "4.082224011964580485828232e-2",
    "-5.347301163420795937701850e-1",
    "5.244099658799540693716558e-1",
    "5.347301163420795937701850e-1",
    "1.048080741041937873068515e+0",
    "1.139920302259106064198097e+3",
    "-1.424379295177540073196026e+3",
    "1.103291191061859374532731e+1",
    "1.929337410503204083162756e+1",
    "5.735699148295024538176879e-1",
    "-1.929337410503204083162756e+1",
    "3.231791492491308749907484e-1",
    "-2.463176312287463447005080e+4",
    "5.185031963646423153375400e+4",
    "3.241026007075786058119411e+5",
    "5.667494220009953264932948e+5",
    "1.674363541834544460964463e+4",
    "-5.667494220009953264932948e+5",
    "9.826507801544162688490504e+3",
    "1.991753481045386281862395e+2",
    "-2.975530997497176332441573e+1",
    "2.306654361162215112861737e+1",
    "3.145272527577113707538454e+1",
    "2.264249478639437857771292e+1",
    "1.161739235261125590680148e+1",
)
HIGH_PRECISION = np.array([float(s) for s in HIGH_PRECISION_STRINGS])


# --------------------------------------------------------------------------
# 4. The published equations (own code written from subroutine F of [A]).
# --------------------------------------------------------------------------
def mass_matrix(q: Sequence[float]) -> np.ndarray:
    """7x7 symmetric mass matrix M(q) of [A] (entries m(i,j); depends on Theta, Phi, Omega)."""
    p = PARAMETERS
    q = np.asarray(q, dtype=float)
    th, ph, om = q[1], q[3], q[5]
    m = np.zeros((7, 7))
    ee = p["e"] - p["ea"]
    zz = p["zf"] - p["fa"]
    m[0, 0] = (p["m1"] * p["ra"] ** 2
               + p["m2"] * (p["rr"] ** 2 - 2 * p["da"] * p["rr"] * math.cos(th) + p["da"] ** 2)
               + p["i1"] + p["i2"])
    m[1, 0] = p["m2"] * (p["da"] ** 2 - p["da"] * p["rr"] * math.cos(th)) + p["i2"]
    m[1, 1] = p["m2"] * p["da"] ** 2 + p["i2"]
    m[2, 2] = p["m3"] * (p["sa"] ** 2 + p["sb"] ** 2) + p["i3"]
    m[3, 3] = p["m4"] * ee ** 2 + p["i4"]
    m[4, 3] = p["m4"] * (ee ** 2 + p["zt"] * ee * math.sin(ph)) + p["i4"]
    m[4, 4] = (p["m4"] * (p["zt"] ** 2 + 2 * p["zt"] * ee * math.sin(ph) + ee ** 2)
               + p["m5"] * (p["ta"] ** 2 + p["tb"] ** 2) + p["i4"] + p["i5"])
    m[5, 5] = p["m6"] * zz ** 2 + p["i6"]
    m[6, 5] = p["m6"] * (zz ** 2 - p["u"] * zz * math.sin(om)) + p["i6"]
    m[6, 6] = (p["m6"] * (zz ** 2 - 2 * p["u"] * zz * math.sin(om) + p["u"] ** 2)
               + p["m7"] * (p["ua"] ** 2 + p["ub"] ** 2) + p["i6"] + p["i7"])
    for i, j in ((0, 1), (3, 4), (5, 6)):
        m[i, j] = m[j, i]
    return m


def _spring(gamma: float):
    """Spring point D, length L and force components (fx, fy) of [A]."""
    p = PARAMETERS
    cg, sg = math.cos(gamma), math.sin(gamma)
    xd = p["sd"] * cg + p["sc"] * sg + p["xb"]
    yd = p["sd"] * sg - p["sc"] * cg + p["yb"]
    lang = math.hypot(xd - p["xc"], yd - p["yc"])
    force = -p["c0"] * (lang - p["l0"]) / lang
    return lang, force * (xd - p["xc"]), force * (yd - p["yc"])


def forcing(q: Sequence[float], v: Sequence[float]) -> np.ndarray:
    """Right-hand side ``ff(q, v)`` of [A] (7): drive torque, spring, velocity terms.

    Uses the velocities beta', Theta', Phi', delta', Omega', epsilon'
    (gamma' does not enter).
    """
    p = PARAMETERS
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    th, ga, ph, om = q[1], q[2], q[3], q[5]
    bep, thp, _, php, dep, omp, epp = v
    _, fx, fy = _spring(ga)
    cg, sg = math.cos(ga), math.sin(ga)
    ee = p["e"] - p["ea"]
    zz = p["zf"] - p["fa"]
    return np.array([
        p["mom"] - p["m2"] * p["da"] * p["rr"] * thp * (thp + 2 * bep) * math.sin(th),
        p["m2"] * p["da"] * p["rr"] * bep ** 2 * math.sin(th),
        fx * (p["sc"] * cg - p["sd"] * sg) + fy * (p["sd"] * cg + p["sc"] * sg),
        p["m4"] * p["zt"] * ee * dep ** 2 * math.cos(ph),
        -p["m4"] * p["zt"] * ee * php * (php + 2 * dep) * math.cos(ph),
        -p["m6"] * p["u"] * zz * epp ** 2 * math.cos(om),
        p["m6"] * p["u"] * zz * omp * (omp + 2 * epp) * math.cos(om),
    ])


def constraints(q: Sequence[float]) -> np.ndarray:
    """Position constraints ``g(q)`` of [A] (6); zero on the solution."""
    p = PARAMETERS
    be, th, ga, ph, de, om, ep = np.asarray(q, dtype=float)
    rr, d = p["rr"], p["d"]
    cx = rr * math.cos(be) - d * math.cos(be + th)   # x of the crank/rod point
    cy = rr * math.sin(be) - d * math.sin(be + th)
    return np.array([
        cx - p["ss"] * math.sin(ga) - p["xb"],
        cy + p["ss"] * math.cos(ga) - p["yb"],
        cx - p["e"] * math.sin(ph + de) - p["zt"] * math.cos(de) - p["xa"],
        cy + p["e"] * math.cos(ph + de) - p["zt"] * math.sin(de) - p["ya"],
        cx - p["zf"] * math.cos(om + ep) - p["u"] * math.sin(ep) - p["xa"],
        cy - p["zf"] * math.sin(om + ep) + p["u"] * math.cos(ep) - p["ya"],
    ])


def constraint_jacobian(q: Sequence[float]) -> np.ndarray:
    """``gp`` of [A]: G(q) = dg/dq (6x7)."""
    p = PARAMETERS
    be, th, ga, ph, de, om, ep = np.asarray(q, dtype=float)
    rr, d, e, zt, zf, u, ss = (p[k] for k in ("rr", "d", "e", "zt", "zf", "u", "ss"))
    sb, cb = math.sin(be), math.cos(be)
    sbt, cbt = math.sin(be + th), math.cos(be + th)
    spd, cpd = math.sin(ph + de), math.cos(ph + de)
    soe, coe = math.sin(om + ep), math.cos(om + ep)
    gp = np.zeros((6, 7))
    for r in (0, 2, 4):
        gp[r, 0] = -rr * sb + d * sbt
        gp[r, 1] = d * sbt
    for r in (1, 3, 5):
        gp[r, 0] = rr * cb - d * cbt
        gp[r, 1] = -d * cbt
    gp[0, 2] = -ss * math.cos(ga)
    gp[1, 2] = -ss * math.sin(ga)
    gp[2, 3] = -e * cpd
    gp[2, 4] = -e * cpd + zt * math.sin(de)
    gp[3, 3] = -e * spd
    gp[3, 4] = -e * spd - zt * math.cos(de)
    gp[4, 5] = zf * soe
    gp[4, 6] = zf * soe - u * math.cos(ep)
    gp[5, 5] = -zf * coe
    gp[5, 6] = -zf * coe - u * math.sin(ep)
    return gp


def constraint_bias(q: Sequence[float], v: Sequence[float]) -> np.ndarray:
    """(dG/dt) v (6), so that d^2 g/dt^2 = G(q) q'' + constraint_bias(q, q').

    Not published; derived by hand from ``g`` and checked against sympy's
    d(G v)/dq * v (scratch /tmp/andrews_ref/symbolic.py).
    """
    p = PARAMETERS
    be, th, ga, ph, de, om, ep = np.asarray(q, dtype=float)
    bep, thp, gap, php, dep, omp, epp = np.asarray(v, dtype=float)
    rr, d, e, zt, zf, u, ss = (p[k] for k in ("rr", "d", "e", "zt", "zf", "u", "ss"))
    bt2 = (bep + thp) ** 2
    pd2 = (php + dep) ** 2
    oe2 = (omp + epp) ** 2
    bx = -rr * math.cos(be) * bep ** 2 + d * math.cos(be + th) * bt2
    by = -rr * math.sin(be) * bep ** 2 + d * math.sin(be + th) * bt2
    return np.array([
        bx + ss * math.sin(ga) * gap ** 2,
        by - ss * math.cos(ga) * gap ** 2,
        bx + e * math.sin(ph + de) * pd2 + zt * math.cos(de) * dep ** 2,
        by - e * math.cos(ph + de) * pd2 + zt * math.sin(de) * dep ** 2,
        bx + zf * math.cos(om + ep) * oe2 + u * math.sin(ep) * epp ** 2,
        by + zf * math.sin(om + ep) * oe2 - u * math.cos(ep) * epp ** 2,
    ])


def accelerations_and_multipliers(q: Sequence[float], v: Sequence[float]):
    """Solve [M G^T; G 0] [q''; lambda] = [ff; -constraint_bias] (index-1 level).

    Returns ``(qdd, lam)`` with the Test Set's sign convention
    M q'' = ff - G^T lambda.
    """
    m = mass_matrix(q)
    gp = constraint_jacobian(q)
    a = np.zeros((13, 13))
    a[:7, :7] = m
    a[:7, 7:] = gp.T
    a[7:, :7] = gp
    rhs = np.concatenate([forcing(q, v), -constraint_bias(q, v)])
    sol = np.linalg.solve(a, rhs)
    return sol[:7], sol[7:]


def index1_rhs(t: float, y: Sequence[float]) -> np.ndarray:
    """First-order ODE y' = (v, q'') for y = (q, v) (14), for scipy.integrate.solve_ivp."""
    y = np.asarray(y, dtype=float)
    qdd, _ = accelerations_and_multipliers(y[:7], y[7:14])
    return np.concatenate([y[7:14], qdd])


def testset_f(y: Sequence[float]) -> np.ndarray:
    """The Test Set's F (27) of [A]: ``K y' = F(y)`` with K = diag(I_14, 0_13).

    ``F[0:14] = y[7:21]``; ``F[14:21] = M w - ff + G^T lambda``; ``F[21:27] = g``.
    At a consistent point F[14:] vanishes.
    """
    y = np.asarray(y, dtype=float)
    q, v, w, lam = y[0:7], y[7:14], y[14:21], y[21:27]
    return np.concatenate([
        y[7:21],
        mass_matrix(q) @ w - forcing(q, v) + constraint_jacobian(q).T @ lam,
        constraints(q),
    ])


def energy(q: Sequence[float], v: Sequence[float]) -> float:
    """E = 1/2 v^T M(q) v + 1/2 c0 (L(gamma) - l0)^2 - mom*beta, constant along solutions.

    Not published; follows from the published equations (ff = -Coriolis terms
    - dV/dq + (mom, 0, ..., 0), constraint forces do no work since G v = 0).
    """
    p = PARAMETERS
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    lang, _, _ = _spring(q[2])
    return float(0.5 * v @ mass_matrix(q) @ v + 0.5 * p["c0"] * (lang - p["l0"]) ** 2 - p["mom"] * q[0])


# --------------------------------------------------------------------------
# 5. Test Set scoring ([C], subroutine getscd).
# --------------------------------------------------------------------------
def _as_vec(x, n):
    a = np.asarray(x, dtype=float)
    return np.full(n, float(a)) if a.ndim == 0 else a


def significant_digits(approx: Sequence[float], ref: Sequence[float] | None = None,
                       components: Iterable[int] | None = SCD_COMPONENTS) -> float:
    """Test Set ``scd`` ("using relative error yields scd"), [C] getscd.

    scd = -log10(max_i |ref_i - y_i| / |ref_i|) over the scored components
    with |ref_i| >= 1e-200; a zero maximum becomes UROUND (scd = 16).  The
    default ``components`` are the Test Set's for andrews: the 7 positions.
    """
    y = np.asarray(approx, dtype=float)
    r = REFERENCE if ref is None else np.asarray(ref, dtype=float)
    idx = range(len(r)) if components is None else list(components)
    errs = [abs((r[i] - y[i]) / r[i]) for i in idx if abs(r[i]) >= 1e-200]
    m = max(errs, default=0.0)
    return -math.log10(m if m != 0.0 else UROUND)


def mixed_significant_digits(approx: Sequence[float], ref: Sequence[float] | None = None,
                             rtol: float | Sequence[float] = 1e-7,
                             atol: float | Sequence[float] = 1e-7,
                             components: Iterable[int] | None = MESCD_COMPONENTS) -> float:
    """Test Set ``mescd`` ("using mixed error yields mescd"), [C] getscd.

    mescd = -log10(max_i |ref_i - y_i| / (atol_i/rtol_i + |ref_i|)); a zero
    maximum becomes UROUND (mescd = 16).  ``rtol``/``atol`` are the
    tolerances given to the solver for the scored run (scalar or per
    component).  The Test Set uses all 27 components for andrews (mescd is
    never skipped in [C]; deTestSet [D] likewise); pass ``components`` to
    restrict (e.g. SCD_COMPONENTS).  The defaults 1e-7 are deTestSet's.
    """
    y = np.asarray(approx, dtype=float)
    r = REFERENCE if ref is None else np.asarray(ref, dtype=float)
    n = len(r)
    rt, at = _as_vec(rtol, n), _as_vec(atol, n)
    idx = range(n) if components is None else list(components)
    m = max((abs((r[i] - y[i]) / (at[i] / rt[i] + abs(r[i]))) for i in idx), default=0.0)
    return -math.log10(m if m != 0.0 else UROUND)


def dop853_solution(tol: float = 1e-13, t_end: float = REFERENCE_T) -> np.ndarray:
    """27-vector at ``t_end`` from scipy DOP853 on :func:`index1_rhs` (rtol = atol = tol).

    Starts from INITIAL[:14]; accelerations and multipliers are recomputed at
    the end by :func:`accelerations_and_multipliers`.  About 0.3 s at 1e-13.
    """
    from scipy.integrate import solve_ivp

    sol = solve_ivp(index1_rhs, (INITIAL_T, t_end), INITIAL[:14], method="DOP853",
                    rtol=tol, atol=tol)
    if not sol.success:
        raise RuntimeError(sol.message)
    y = sol.y[:, -1]
    qdd, lam = accelerations_and_multipliers(y[:7], y[7:14])
    return np.concatenate([y, qdd, lam])
