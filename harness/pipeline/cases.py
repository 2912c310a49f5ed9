"""The cases of a sweep and where they start: the region sampled (or the rows of a CSV),
the typical case, and what every chunk of the sweep shares (:class:`Prepared`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import observer_design
from ..mechanisms.base import Mechanism
from .config import SweepConfig

__all__ = ["Prepared", "prepare", "independent_columns"]


@dataclass(frozen=True)
class Prepared:
    """What every chunk needs besides its cases (picklable): the design (None open loop),
    the observer design, the typical case, the order scales."""

    design: object
    observer: object
    typical: int
    scales: dict


def independent_columns(mechanism: Mechanism) -> list[int]:
    """The reported columns of what an initial state sets (``independent_names``)."""
    return [mechanism.column[n] for n in mechanism.independent_names]


def prepare(config: SweepConfig) -> tuple[Prepared, np.ndarray, np.ndarray]:
    """Design the controller and lay out the cases (no simulation yet): the prepared
    record, the deviations (cases x region axes, or of the CSV's rows from the nominal
    state) and the absolute initial values (cases x independent_names)."""
    m = config.mechanism
    deviations, x = config.initial_values()
    axes = config.region
    if config.ics is not None:
        scale = np.maximum(np.ptp(deviations, 0), 1e-12)
    else:
        scale = np.asarray([a.half_width for a in axes])
    # The typical case: the median distance from the nominal state, in units of the
    # region (known before any run, so the choice does not depend on the chunking).
    norm = np.linalg.norm(deviations / scale, axis=1)
    typical = int(np.argsort(norm, kind="stable")[(len(norm) - 1) // 2])
    observer = None
    if config.feedback == "observer":
        observer = observer_design(m, config.design, config.sensor_model, config.observer)
    prepared = Prepared(design=config.design, observer=observer, typical=typical,
                        scales=m.order_scales_for(config.params, axes))
    return prepared, deviations, x
