"""What every model's run of a batch of cases returns: sampled trajectories on the
reported columns (every coordinate, every rate, every actuator state, in the order of
the declaration's state table), so the models compare column by column."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

__all__ = ["Trajectories", "CASE_FIELDS"]

#: The per-case fields of a Trajectories (first axis: cases; the last three may be None).
CASE_FIELDS = ("z", "u", "residual", "failure", "failed_at", "conditioning", "own_residual",
               "checked_conditioning", "events")


@dataclass
class Trajectories:
    """Sampled trajectories of a batch: every coordinate, every rate, every actuator state.

    ``z`` is batch x nsample x len(state_names); ``u`` batch x nsample x inputs (held
    from each sample on); ``residual`` the largest constraint residual |F(q)| of the
    mechanism's constraints per sample (batch x nsample); ``own_residual`` that of the
    model's own constraints (a variant's); ``conditioning`` sigma_min/sigma_max of
    dF/dq_dependent per sample (condition (3)); ``checked_conditioning`` its smallest
    value per case at every health check (once per control period: finer than the
    samples, and including the check that failed a case which is then frozen at its last
    healthy state), or None; ``failure`` '' or a reason per case; ``failed_at`` its time
    (NaN when healthy)."""

    model: str
    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    residual: np.ndarray
    failure: np.ndarray
    failed_at: np.ndarray
    conditioning: np.ndarray
    own_residual: np.ndarray | None = None
    steps: int = 0
    checked_conditioning: np.ndarray | None = None
    #: Per case (object array) the limit events as a tuple of
    #: (time, limit, side, kind, jump, penetration) tuples, or None for a run of a model
    #: without limits (the exact model's: :func:`harness.runs.simulate_reduced`; MuJoCo's
    #: entries: :class:`harness.plant.LimitMonitor`).
    events: np.ndarray | None = None

    def per_case(self, fn: Callable[[str, np.ndarray], np.ndarray]) -> "Trajectories":
        """These trajectories with `fn(field, array)` applied to each per-case field
        (None stays None)."""
        return replace(self, **{f: None if getattr(self, f) is None else fn(f, getattr(self, f))
                                for f in CASE_FIELDS})

    def rows(self, rows: np.ndarray) -> "Trajectories":
        """The cases `rows` (a mask or indices)."""
        return self.per_case(lambda name, a: a[rows])

    def spliced(self, rows: np.ndarray, other: "Trajectories") -> "Trajectories":
        """These trajectories with the cases `rows` (a mask) taken from `other` (which
        holds those cases only)."""
        def put(name, a):
            a = a.copy()
            a[rows] = getattr(other, name)
            return a
        return self.per_case(put)

    @classmethod
    def concatenated(cls, parts: list["Trajectories"]) -> "Trajectories":
        """The cases of consecutive `parts` as one batch (the first part's model and
        times)."""
        first = parts[0]
        return first.per_case(lambda name, a: np.concatenate([getattr(p, name) for p in parts]))
