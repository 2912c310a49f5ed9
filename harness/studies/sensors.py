"""`harness sensors`: at one equilibrium, which sensor subsets the controlled subsystem is
observable (and detectable) from, with the margin of the modal test
(:mod:`reduced_model.observability`), and the smallest subsets that suffice.

The sensors are the mechanism's state variables: its coordinates and actuator states
(and, with ``rates``, its rates)."""

from __future__ import annotations

from reduced_model.errors import ArgumentError
from reduced_model.observer import sensor_table

from ..control import Design, sensor_rows
from ..mechanisms.base import Mechanism

__all__ = ["MAX_SENSORS", "sensor_names", "sensor_study"]

#: Every subset of the sensors is tested: 2^12 - 1 of them at most.
MAX_SENSORS = 12


def sensor_names(mechanism: Mechanism, rates: bool = False) -> list[str]:
    """The candidate sensors: the coordinates and actuator states (and the rates)."""
    table = mechanism.coordinates + (mechanism.rates if rates else ()) + mechanism.actuator_states
    return [v.name for v in table]


def sensor_study(mechanism: Mechanism, design: Design, rates: bool = False) -> dict:
    """The observability of every subset of the candidate sensors, as `harness sensors
    --json` prints it (its keys are a contract)."""
    names = sensor_names(mechanism, rates)
    if len(names) > MAX_SENSORS:
        raise ArgumentError(f"{len(names)} sensors make {2 ** len(names) - 1} subsets; at most "
                            f"{MAX_SENSORS} sensors (leave the rates out)", argument="rates")
    table = sensor_table(design.linear, sensor_rows(mechanism, design), names)
    return {"equilibrium": {"kind": design.setpoint.get("equilibrium", design.label),
                            **design.point},
            "subsystem": list(design.controlled),
            "method": table["method"],
            "eigenvalues": [[complex(m.eigenvalue).real, complex(m.eigenvalue).imag]
                            for m in table["results"][0].modes],
            "subsets": [{"sensors": list(r.sensors), "observable": r.observable,
                         "detectable": r.detectable, "margin": r.margin,
                         "visibility": [m.visibility for m in r.modes]}
                        for r in table["results"]],
            "minimal": table["minimal"], "minimal_detectable": table["minimal_detectable"]}
