"""`harness design`: the equilibrium, first approximation, AG subsystem, controllability, LQR."""

from __future__ import annotations

import numpy as np

from reduced_model import ballbeam as bb

from .options import run_design


def _matrix(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()


def design_json(params, choice, *, ball: str = "paper") -> dict:
    eq, des = run_design(params, choice, ball=ball)
    dims = bb.stand_system(ball, "exact").dimensions
    ctrb = des.controllability
    eig = des.closed_loop_eigenvalues
    eig = eig[np.lexsort((eig.imag, eig.real))]
    return {
        "equilibrium": {"kind": eq.kind, **eq.as_dict()},
        "state_order": list(bb.STATE_NAMES),
        "A": _matrix(des.linearization.A),
        "B": _matrix(des.linearization.B),
        # d alpha / d (r, theta) at the equilibrium; alpha = f + b* theta uses the theta entry.
        "b_star": float(des.transformed.b_star[0, 1]),
        "critical_variable_row_zero": des.transformed.critical_rows_zero,
        "P": _matrix(des.transformed.P),
        "Q": _matrix(des.transformed.Q),
        "controlled_states": [str(s) for s in des.transformed.controlled],
        "controllable": ctrb.controllable,
        "rank": ctrb.rank,
        "controllability_method": ctrb.method,
        "pbh_margins": ctrb.pbh_margins,
        "exact_kalman_rank": ctrb.exact_kalman_rank,
        "float_kalman_rank": ctrb.float_kalman_rank,
        "kalman_condition_number": ctrb.kalman_condition,
        "weights": {"q": des.q_weights.tolist(), "r": des.r_weight},
        "K": _matrix(des.K),
        "eigenvalues": [[float(v.real), float(v.imag)] for v in eig],
        "dimensions": {"multipliers": dims["multipliers"], "redundant": dims["redundant"],
                       "multipliers_with_motor": dims["multipliers_total"],
                       "redundant_with_motor": dims["redundant_total"]},
    }


def _fmt_matrix(rows, width=12) -> str:
    return "\n".join("  [" + " ".join(f"{v:{width}.5g}" for v in row) + "]" for row in rows)


def design_text(d: dict) -> str:
    eq = d["equilibrium"]
    out = [f"equilibrium ({eq['kind']}): r = {eq['r']:.6g} m, theta = {eq['theta']:.6g} rad, "
           f"alpha = {eq['alpha']:.3g} rad, i0 = {eq['i']:.6g} A, e0 = {eq['e']:.6g} V",
           f"state order x1..x6: {', '.join(d['state_order'])}",
           "A (first approximation):", _fmt_matrix(d["A"]),
           "B:", _fmt_matrix([[v[0] for v in d["B"]]]),
           f"Aizerman-Gantmacher: alpha = f + b* theta, b* = {d['b_star']:.6g}; "
           f"f row identically zero: {d['critical_variable_row_zero']}",
           "P (controlled subsystem, 19):", _fmt_matrix(d["P"]),
           "Q:", _fmt_matrix([[v[0] for v in d["Q"]]]),
           f"controllable: {d['controllable']} (rank {d['rank']}, {d['controllability_method']}; "
           f"smallest PBH margin {min(d['pbh_margins']):.3g}); Kalman matrix: exact rank "
           f"{d['exact_kalman_rank']}, floating rank {d['float_kalman_rank']} at condition "
           f"number {d['kalman_condition_number']:.2g}",
           "K: " + " ".join(f"{v:.6g}" for v in d["K"][0]),
           "closed-loop eigenvalues (6x6): " + ", ".join(
               f"{re:.5g}{im:+.5g}j" if im else f"{re:.5g}" for re, im in d["eigenvalues"]),
           f"dimensions: multipliers 2n+3m = {d['dimensions']['multipliers']}, redundant "
           f"2n+m = {d['dimensions']['redundant']} (+1 armature current)"]
    return "\n".join(out)
