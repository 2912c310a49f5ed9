"""The choice of the independent coordinates: by a column-pivoted QR of the kept rows'
Jacobian at the reference, or as the user named them, checked against condition (3),
det dF/dq_d != 0, there."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sympy as sp

from ..constrained_system import ConstraintConditionError
from ..errors import ArgumentError
from .coordinates import Coordinates
from .constraints import qr_pivots


class IndependentChoiceError(ConstraintConditionError):
    """A named choice of independent coordinates violates condition (3) at the
    reference (or is not a valid choice); the message names the coordinates."""


@dataclass(frozen=True)
class Choice:
    """Indices of the independent coordinates (in the system's order) and of the
    dependent ones, how they were chosen (``'pivoted QR'`` or ``'user'``) and the
    condition sigma_min / sigma_max of dF/dq_dependent."""

    independent: list[int]
    dependent: list[int]
    how: str
    condition: float


def actuated_coordinates(model, reader, actuators, coords: Coordinates,
                         lengths: dict[int, sp.Expr]) -> set[int]:
    """Indices of the coordinates an actuator drives (directly, or through its tendon)."""
    tendon = int(reader.mj.mjtTrn.mjTRN_TENDON)
    actuated = {coords.position[int(model.actuator_trnid[a, 0])] for a in actuators
                if model.actuator_trntype[a] != tendon}
    for a in actuators:
        if model.actuator_trntype[a] == tendon:
            t = int(model.actuator_trnid[a, 0])
            actuated |= {k for k, q in enumerate(coords.q) if sp.diff(lengths[t], q) != 0}
    return actuated


def choose_independent(Jk: np.ndarray, coords: Coordinates, actuated: set[int],
                       independent: Sequence[str] | None, tol: float, model_name: str,
                       ref_name: str) -> Choice:
    """The choice for the kept rows' row-scaled Jacobian `Jk` at the reference:
    `independent` (joint names) when given, else the pivoted QR's with the actuated
    coordinates' columns weighted 1e-3, so that they are taken as dependent only when
    needed."""
    N = len(coords)
    m_dep = Jk.shape[0]

    def cond_of(dep: list[int]) -> float:
        sv = np.linalg.svd(Jk[:, dep], compute_uv=False)
        return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0

    if independent is None:
        weights = np.array([1e-3 if k in actuated else 1.0 for k in range(N)])
        cpiv, _ = qr_pivots(Jk * weights[None, :])
        dep = sorted(int(k) for k in cpiv[:m_dep])
        cond = cond_of(dep)
        if cond <= tol:
            raise ConstraintConditionError(
                f"model {model_name!r}: no choice of dependent coordinates satisfies "
                f"condition (3) at the reference {ref_name!r} (sigma_min/sigma_max {cond:.3g})")
        return Choice([k for k in range(N) if k not in dep], dep, "pivoted QR", cond)
    joint_of = {c.name: k for k, c in enumerate(coords)}
    independent = tuple(independent)
    unknown = [n for n in independent if n not in joint_of]
    if unknown:
        raise ArgumentError(f"independent={independent!r}: {', '.join(map(repr, unknown))} not "
                            f"coordinates; coordinates are {', '.join(joint_of)}",
                            argument="independent")
    if len(set(independent)) != N - m_dep:
        raise IndependentChoiceError(
            f"independent={independent!r}: {len(set(independent))} names, but the model has "
            f"{N - m_dep} degrees of freedom ({N} coordinates, {m_dep} constraint rows)")
    dep = sorted(k for k in range(N) if coords[k].name not in independent)
    cond = cond_of(dep)
    if cond <= tol:
        raise IndependentChoiceError(
            f"independent={independent!r}: condition (3) fails at the reference {ref_name!r}: "
            f"dF/dq_dependent for the dependent ({', '.join(coords[k].name for k in dep)}) is "
            f"singular (sigma_min/sigma_max = {cond:.3g} <= {tol:.3g})")
    # the independent coordinates in the order the user named them
    return Choice([joint_of[n] for n in independent], dep, "user", cond)
