"""The Ball-and-Beam's own command-line options: the parameter set, the design
choice (equilibrium, set point, LQR weights) and an initial state."""

from __future__ import annotations

import argparse
import math
import warnings
from dataclasses import dataclass

import numpy as np

from reduced_model import params as P
from reduced_model.stand_control import EQUILIBRIA, default_weights

from ...options import CLIError


def add_parameter_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--preset", metavar="NAME",
                       help=f"named parameter set ({', '.join(sorted(P.PRESETS))}; "
                            f"default {P.DEFAULT_PRESET})")
    group.add_argument("--params", metavar="FILE", help="TOML file of parameters (paper symbols)")


def add_design_options(parser: argparse.ArgumentParser) -> None:
    q, r = default_weights()
    parser.add_argument("--equilibrium", choices=EQUILIBRIA, default="zero",
                        help="equilibrium to stabilize (default zero)")
    parser.add_argument("--r0", type=float, metavar="M", help="ball set point r0, m (default L/2)")
    parser.add_argument("--q", metavar="Q1,...,Q5",
                        help="LQR state weights for (r-r0, r_dot, theta-theta_eq, theta_dot, i-i0)"
                             f"; default Bryson's rule {','.join(f'{v:.4g}' for v in q)}")
    parser.add_argument("--r", metavar="R", help=f"LQR voltage weight (default {r:.4g})")


def load_params(args) -> P.StandParameters:
    try:
        if getattr(args, "params", None):
            return P.load_parameters(args.params)
        return P.get_preset(args.preset or P.DEFAULT_PRESET)
    except P.ParameterError as exc:
        arg = "--params" if getattr(args, "params", None) else "--preset"
        raise CLIError(arg, str(exc)) from None


@dataclass(frozen=True)
class DesignChoice:
    equilibrium: str
    r0: float | None
    q: np.ndarray
    r: float
    #: Where each input came from, to name the argument at fault when the design fails:
    #: the parameters ("--params" or "--preset"), the weights ("--q", "--r" or the
    #: parameter file's [lqr] table, "--params"), and whether --r0/--equilibrium were set.
    params_arg: str = "--preset"
    q_arg: str | None = None
    r_arg: str | None = None
    point_arg: str | None = None


def design_choice(args) -> DesignChoice:
    """Weights from --q/--r, else the parameter file's [lqr] table, else Bryson's rule."""
    q_def, r_def = default_weights()
    table = {}
    params_arg = "--params" if getattr(args, "params", None) else "--preset"
    if getattr(args, "params", None):
        try:
            table = P.load_lqr_table(args.params)
        except P.ParameterError as exc:
            raise CLIError("--params", str(exc)) from None
    q = table.get("q", q_def)
    r = table.get("r", r_def)
    q_arg = "--params" if "q" in table else None
    r_arg = "--params" if "r" in table else None
    if args.q is not None:
        q_arg = "--q"
        try:
            q = [float(v) for v in args.q.split(",")]
        except ValueError:
            raise CLIError("--q", f"{args.q!r}: five comma-separated numbers expected") from None
    if args.r is not None:
        r_arg = "--r"
        try:
            r = float(args.r)
        except ValueError:
            raise CLIError("--r", f"{args.r!r}: a number > 0 expected") from None
    try:
        q = np.asarray(q, dtype=float)
        r = float(r)
    except (TypeError, ValueError):
        raise CLIError(q_arg or r_arg or "--params",
                       f"[lqr] q={q!r}, r={r!r}: q must be five numbers and r a number") from None
    if q.shape != (5,) or not np.all(np.isfinite(q)) or np.any(q < 0) or not np.any(q > 0):
        raise CLIError(q_arg or "--q",
                       f"{q.tolist()}: five finite weights >= 0, not all zero, expected")
    if not (math.isfinite(r) and r > 0):
        raise CLIError(r_arg or "--r", f"{r!r}: must be a finite number > 0")
    point_arg = ("--r0" if args.r0 is not None else
                 "--equilibrium" if args.equilibrium != "zero" else None)
    return DesignChoice(args.equilibrium, args.r0, q, r, params_arg, q_arg, r_arg, point_arg)


def run_design(params, choice: DesignChoice, *, ball: str = "paper"):
    """`design` for the CLI. A failure becomes a CLIError naming the argument at fault:
    no equilibrium -> --r0 / --equilibrium when given, else the parameters; an LQR
    problem that cannot be solved, or a gain that does not stabilize the first
    approximation -> the weights when given, else the parameters."""
    from numpy.linalg import LinAlgError

    from reduced_model.linear_design import EquilibriumError
    from reduced_model.stand_control import design

    def one_line(exc) -> str:
        return " ".join(str(exc).split())
    lqr_arg = choice.r_arg or choice.q_arg or choice.params_arg
    try:
        # Absurd inputs overflow on the way to the failure reported below; the
        # warnings would only bury that one line.
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            eq, des = design(params, choice.equilibrium, choice.r0, q_weights=choice.q,
                             r_weight=choice.r, ball=ball)
    except EquilibriumError as exc:
        raise CLIError(choice.point_arg or choice.params_arg, one_line(exc)) from None
    except (LinAlgError, ValueError) as exc:
        if "r0=" in str(exc):
            raise CLIError("--r0", one_line(exc)) from None
        raise CLIError(lqr_arg, f"the LQR design failed for q={choice.q.tolist()}, "
                                f"r={choice.r!r}: {one_line(exc)}") from None
    # The closed loop keeps the critical zero root of the AG variable f; every other
    # root must lie in the open left half-plane (Kamenkov's theorem, as the paper uses).
    lam = np.asarray(des.closed_loop_eigenvalues)
    scale = max(1.0, float(np.max(np.abs(lam)))) if np.all(np.isfinite(lam)) else np.inf
    if not np.all(np.isfinite(lam)) or np.sum(lam.real > -1e-9 * scale) > 1:
        worst = lam[np.argsort(-lam.real)[:2]] if np.all(np.isfinite(lam)) else lam
        raise CLIError(lqr_arg, f"the LQR gain for q={choice.q.tolist()}, r={choice.r!r} does "
                                "not stabilize the first approximation (closed-loop "
                                f"eigenvalues {', '.join(f'{v:.3g}' for v in worst)}); "
                                "choose other weights")
    return eq, des


IC_KEYS = {"r": 0, "rdot": 1, "r_dot": 1, "theta": 2, "thetadot": 3, "theta_dot": 3, "i": 4}


def parse_ic(text: str) -> np.ndarray:
    """'r=0.25,theta=0.05[,rdot=..,thetadot=..,i=..]' -> (r, r_dot, theta, theta_dot, i)."""
    x = np.zeros(5)
    seen = set()
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or key not in IC_KEYS:
            raise CLIError("--ic", f"{part!r}: expected key=value with key in "
                                   "r, theta, rdot, thetadot, i")
        if IC_KEYS[key] in seen:
            raise CLIError("--ic", f"{key!r} given twice")
        try:
            x[IC_KEYS[key]] = float(value)
        except ValueError:
            raise CLIError("--ic", f"{part!r}: {value!r} is not a number") from None
        if not math.isfinite(x[IC_KEYS[key]]):
            raise CLIError("--ic", f"{part!r}: must be finite")
        seen.add(IC_KEYS[key])
    if 0 not in seen:
        raise CLIError("--ic", "r= is required (ball position on the chute, m)")
    return x
