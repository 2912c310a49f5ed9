"""What the harness needs to know of a mechanism, stated once.

A :class:`Mechanism` ties together the three views of one closed-chain
mechanism: the modeller's statement for the engine (a
:class:`~reduced_model.constrained_system.ConstrainedSystem`: T, Pi, F, Q), the
MuJoCo model (an MJCF file of the same stem under ``mjcf/`` and a builder that
applies a parameter set to it), and the harness's choices (the state table,
the default sweep region, the variables compared and their floors, the default
steps). Everything generic in the harness (:mod:`harness.runs`,
:mod:`harness.validate`) works through it; a new mechanism is one
file under ``harness/mechanisms/`` (or any module that calls
:func:`harness.mechanisms.register`) plus its engine statement and its MJCF.

State vectors: the redundant (Shulgin) form's state is every coordinate, the
independent rates, then the actuator states (the engine's ``state_order``); the
multiplier form appends the dependent rates. Trajectories the harness reports
carry every coordinate, every rate and every actuator state, in the order of
:attr:`Mechanism.coordinates`, :attr:`Mechanism.rates`,
:attr:`Mechanism.actuator_states` (:attr:`Mechanism.state_names`), whatever the form.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Mapping, Protocol

import numpy as np

__all__ = ["Role", "StateVariable", "RegionAxis", "Mechanism", "ControlLaw", "Trajectories",
           "mjcf_file"]


def mjcf_file(stem: str):
    """``<stem>.xml`` of the installed package (a wheel: harness/mjcf/) or of the source
    tree (mjcf/ at the top)."""
    from pathlib import Path
    harness_dir = Path(__file__).resolve().parent.parent
    installed = harness_dir / "mjcf" / f"{stem}.xml"
    return installed if installed.exists() else harness_dir.parent / "mjcf" / f"{stem}.xml"


class Role(enum.Enum):
    COORDINATE = "coordinate"
    RATE = "rate"
    ACTUATOR = "actuator"


@dataclass(frozen=True)
class StateVariable:
    """One entry of the state table: its name, unit, role and where MuJoCo keeps it."""

    name: str
    unit: str
    role: Role
    joint: str | None = None          # MuJoCo joint whose qpos (coordinate) / qvel (rate) it is
    independent: bool = False         # an independent coordinate (or its rate)
    doc: str = ""
    actuator: str | None = None       # MuJoCo actuator whose act it is (an actuator state)


@dataclass(frozen=True)
class RegionAxis:
    """One axis of the default sweep region: a deviation of an independent state
    variable from the nominal initial state, uniformly within +-half_width (from
    -below to +half_width when `below` is given)."""

    name: str
    half_width: float
    below: float | None = None

    @property
    def low(self) -> float:
        """How far below the nominal value the axis reaches (> 0)."""
        return self.half_width if self.below is None else self.below


@dataclass
class Trajectories:
    """Sampled trajectories of a batch: every coordinate, every rate, every actuator state.

    ``z`` is batch x nsample x len(state_names); ``residual`` the
    largest constraint residual |F(q)| per sample (batch x nsample); ``failure``
    '' or a reason per case; ``failed_at`` its time (NaN when healthy).
    """

    model: str
    t: np.ndarray
    z: np.ndarray
    residual: np.ndarray
    failure: np.ndarray
    failed_at: np.ndarray
    steps: int = 0


class ControlLaw(Protocol):
    """What a mechanism's controller hook returns: a batched law on the reported
    state columns (coordinates, rates, actuator states: batch x len(state_names))
    giving the engine's inputs (batch x len(inputs)), evaluated at the start of every
    control period and held over it (zero-order hold). It must be a pure function of
    (t, z) acting on each row alone: one law serves every model, level and chunk, and
    may be called more than once for the same period, so a law with internal state
    (an integrator, a filter) would make the models see different inputs."""

    control_period: float

    def __call__(self, t: float, z: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Mechanism:
    """A mechanism the harness can simulate and validate.

    Parameters
    ----------
    name : the short name (``--mechanism NAME``); also the stem of its MJCF file.
    title : one line for listings.
    parameters : the frozen parameter dataclass (fields with ``unit`` and ``doc``
        metadata, ``replace`` and ``as_dict``); ``presets`` by name, ``default_preset``,
        ``provenance`` by preset.
    system : () -> ConstrainedSystem, the engine's statement (cached by the caller).
    parameter_vector : params -> values of ``system().parameters``, in order.
    coordinates, rates : the state table's coordinate and rate entries, in the
        engine's coordinate order (independent first).
    actuator_states : entries for the engine's actuator states (an armature
        current), in its order, each with the MuJoCo actuator whose ``act`` it is.
    nominal : params -> (q, qdot) or (q, qdot, x): the nominal initial state
        (consistent; x the actuator states, zero when left out), which also seeds
        the Newton assembly of every other initial state.
    build_model : (params, timestep, integrator) -> mujoco.MjModel; None when
        the mechanism has no MuJoCo model.
    mujoco_state : (params, model, z) -> (qpos, qvel, act), batch rows of MuJoCo's
        state from reported states z, for a model with degrees of freedom the
        engine does not have (a joint closing the loop, a ball's spin); None: each
        coordinate's joint and each actuator state's act, the rest at qpos0 and rest.
    region : the default sweep region (deviations of independent variables), or
        params -> that region, for a region that scales with the parameters.
    compared : variable name -> absolute floor of the verdict's allowance.
    order_scales : variable name -> scale (a typical size of its deviations), or
        params -> that mapping: the variables whose discrepancies measure MuJoCo's
        observed order, each divided by its scale, so that variables of different
        units weigh alike; None: every compared variable, unscaled (right when they
        share a unit, as the squeezer's angles do).
    duration, sample_period : default horizon and output sample period, s.
    dt, mujoco_integrator, mujoco_order : MuJoCo's default coarsest step,
        integrator and the nominal order of that setup.
    reduced_step : the reduced models' coarser step (RK4), s.
    controller : the controller design hook, params -> a control law (see
        :class:`ControlLaw`) applied alike to every model, held over each of its
        control periods; None: open loop (the engine's inputs held at zero).
    actuators : MuJoCo actuator names, one per engine input in the engine's order;
        the law's outputs are their ``ctrl``.
    failure : (params, z) -> per case '' (healthy) or a reason, on the reported
        columns (batch x (coordinates + rates)); checked on every model after every
        control period (every sample period when open loop); a failed case is frozen
        and its pair verdicts follow the failure rules of :mod:`harness.comparison`.
    view_case : (run_dir, case, models, groups, dest) -> time: re-log one kept case of
        a run into a recording of its own at `dest` (``harness view --case N``), and
        the time a screenshot should show; None: a run opens whole.
    commands : argv -> exit code, the mechanism's own command line (the
        Ball-and-Beam's: :mod:`harness.mechanisms.ballbeam.cli`), which then gets every
        subcommand; None: the generic ones (:mod:`harness.commands`).
    """

    name: str
    title: str
    parameters: type
    presets: Mapping[str, Any]
    default_preset: str
    provenance: Mapping[str, str]
    system: Callable[[], Any]
    parameter_vector: Callable[[Any], np.ndarray]
    coordinates: tuple[StateVariable, ...]
    rates: tuple[StateVariable, ...]
    actuator_states: tuple[StateVariable, ...] = ()
    nominal: Callable[[Any], tuple[np.ndarray, np.ndarray]] | None = None
    build_model: Callable[..., Any] | None = None
    mujoco_state: Callable[..., Any] | None = None
    region: tuple[RegionAxis, ...] | Callable[[Any], tuple[RegionAxis, ...]] = ()
    compared: Mapping[str, float] = field(default_factory=dict)
    order_scales: Mapping[str, float] | Callable[[Any], Mapping[str, float]] | None = None
    duration: float = 1.0
    sample_period: float = 1e-2
    dt: float = 1e-4
    mujoco_integrator: str = "RK4"
    mujoco_order: float = 2.0
    reduced_step: float = 1e-4
    controller: Callable[[Any], "ControlLaw"] | None = None
    actuators: tuple[str, ...] = ()
    failure: Callable[[Any, np.ndarray], np.ndarray] | None = None
    view_case: Callable[..., float] | None = None
    commands: Callable[[list[str]], int] | None = None
    notes: str = ""

    def __reduce__(self):
        # To a worker process by reference: the module that registered it, and its
        # name (the declaration's callables may be lambdas, which do not pickle).
        from . import _ORIGIN, _REGISTRY, by_reference
        if _REGISTRY.get(self.name) is self:
            return by_reference, (self.name, _ORIGIN.get(self.name, ""))
        return object.__reduce__(self)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the reported trajectory columns: coordinates, rates, actuator states."""
        return tuple(v.name for v in self.coordinates + self.rates + self.actuator_states)

    @cached_property
    def column(self) -> dict[str, int]:
        return {name: k for k, name in enumerate(self.state_names)}

    @property
    def n_independent(self) -> int:
        return sum(v.independent for v in self.coordinates)

    def nominal_state(self, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qdot, x) of :attr:`nominal` (x: the actuator states, zero when not given)."""
        start = self.nominal(params)
        q, qd = (np.asarray(v, dtype=float) for v in start[:2])
        x = (np.asarray(start[2], dtype=float) if len(start) > 2
             else np.zeros(len(self.actuator_states)))
        return q, qd, x

    def region_axes(self, params) -> tuple[RegionAxis, ...]:
        """The default sweep region for `params`."""
        return tuple(self.region(params) if callable(self.region) else self.region)

    def order_scales_for(self, params) -> dict[str, float]:
        """The variables of the observed order and their scales, for `params`."""
        if self.order_scales is None:
            return {name: 1.0 for name in self.compared}
        return dict(self.order_scales(params) if callable(self.order_scales)
                    else self.order_scales)

    def preset(self, name: str | None = None):
        from reduced_model.params import ParameterError
        name = name or self.default_preset
        try:
            return self.presets[name]
        except KeyError:
            raise ParameterError(f"preset={name!r}: unknown preset of {self.name}; valid presets: "
                                 f"{', '.join(sorted(self.presets))}") from None

    def field_table(self) -> list[tuple[str, str, str]]:
        from dataclasses import fields
        return [(f.name, f.metadata.get("unit", ""), f.metadata.get("doc", ""))
                for f in fields(self.parameters)]
