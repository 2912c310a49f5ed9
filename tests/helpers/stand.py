"""The stand's reduced models in the paper's state order (r, r_dot, theta, theta_dot, i,
alpha), on the engine's generic runner, for the tests that state their references in
that order. Nothing here is the harness's: the harness runs the stand through its
declaration (harness/mechanisms/ballbeam.py)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from reduced_model.mechanisms import ballbeam as bb
from reduced_model.numeric import NumericModel
from reduced_model.simulation import FormRunner

KINDS = ("redundant", "multipliers", "linearized")


@lru_cache(maxsize=None)
def _numeric(ball: str, constraint: str) -> NumericModel:
    return NumericModel(bb.stand_system(ball, constraint), bb.STATE_SYMBOLS)


def runner(kind: str, params, ball: str = "paper") -> FormRunner:
    """A reduced model of the stand in the paper's order: redundant, multipliers (the
    dependent rate appended) or linearized (the textbook constraint)."""
    constraint = "linearized" if kind == "linearized" else "exact"
    return FormRunner(_numeric(ball, constraint), bb.parameter_vector(params, ball),
                      "multipliers" if kind == "multipliers" else "redundant")


def assemble(params, x5, kind: str = "redundant") -> np.ndarray:
    return bb.assemble_states(params, np.atleast_2d(np.asarray(x5, dtype=float)),
                              constraint="linearized" if kind == "linearized" else "exact")


class PaperLaw:
    """The stand's designed law (harness.control) on paper-order states."""

    def __init__(self, law):
        self.law = law
        self.control_period = law.control_period
        # reported columns (r, theta, alpha, r_dot, theta_dot, alpha_dot, i) from paper
        # order (r, r_dot, theta, theta_dot, i, alpha): alpha_dot is not read by the law.
        self._from_paper = [0, 2, 5, 1, 3, 5, 4]

    def __call__(self, t, z):
        return self.law(t, np.asarray(z)[:, self._from_paper])


def held(voltage: float):
    return lambda t, z: np.full((np.asarray(z).shape[0], 1), float(voltage))
