"""The rest point a controlled mechanism's set point asks for, solved on the engine's
statement: where its runs start and what its controller holds.

Solving it is not designing a controller: an open-loop run of a controlled mechanism
starts from it without any LQR, and without the inputs' limits (which bound the law, not
the mechanism). :func:`harness.control.design` adds those on top.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

from reduced_model.control import solve_equilibrium
from reduced_model.linear_design import Equilibrium, EquilibriumError

from .forms import redundant_form
from .mechanisms.base import EquilibriumProblem, Mechanism, MechanismError, SetpointError

__all__ = ["RestPoint", "rest_point", "resolved_setpoint"]


@dataclass(frozen=True)
class RestPoint:
    """A set point's equilibrium: the problem the declaration states and its solution,
    the engine's (by symbol) and its values by name (coordinates, actuator states,
    inputs)."""

    problem: EquilibriumProblem
    equilibrium: Equilibrium
    values: Mapping[str, float]

    @property
    def setpoint(self) -> dict[str, Any]:
        return dict(self.problem.setpoint)

    @property
    def label(self) -> str:
        return self.problem.label or "the equilibrium"


def _problem(mechanism: Mechanism, params, setpoint: Mapping[str, Any]) -> EquilibriumProblem:
    spec = mechanism.control
    if spec is None:
        raise MechanismError(f"{mechanism.name} has no controller, hence no set point (no "
                             "ControlSpec)")
    try:
        return spec.equilibrium(params, dict(setpoint))
    except SetpointError:
        raise
    except ValueError as exc:
        raise SetpointError(" ".join(str(exc).split())) from None


def resolved_setpoint(mechanism: Mechanism, params, setpoint: Mapping[str, Any] | None = None
                      ) -> tuple[tuple[str, Any], ...]:
    """The set point with its defaults filled in and resolved by the declaration (a
    default target made explicit), as one key however it was spelled."""
    sp = mechanism.control.setpoint_defaults()
    sp.update({k: v for k, v in (setpoint or {}).items() if v is not None})
    resolved = _problem(mechanism, params, sp).setpoint
    sp.update({k: v for k, v in resolved.items() if k in sp})
    return tuple(sorted(sp.items()))


def rest_point(mechanism: Mechanism, params, setpoint: Mapping[str, Any] | None = None
               ) -> RestPoint:
    """The equilibrium of `setpoint` (the set-point options by name; missing ones at
    their defaults), solved once per parameter set and set point in a process (and on
    disk by the engine). SetpointError when there is none, or not the one asked for."""
    return _rest_point(mechanism, params, resolved_setpoint(mechanism, params, setpoint))


@lru_cache(maxsize=32)
def _rest_point(mechanism: Mechanism, params, setpoint: tuple) -> RestPoint:
    problem = _problem(mechanism, params, dict(setpoint))
    system = mechanism.system()
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            eq = solve_equilibrium(system, mechanism.model.parameter_vector(params),
                                   problem.fixed, problem.guess, form=redundant_form(system))
    except EquilibriumError as exc:
        raise SetpointError(" ".join(str(exc).split())) from None
    values = {str(k): float(v) for k, v in eq.values.items()}
    if problem.check is not None:
        why = problem.check(values)
        if why:
            raise SetpointError(why)
    return RestPoint(problem=problem, equilibrium=eq, values=values)
