"""What the harness needs to know of a mechanism, stated once.

A :class:`Mechanism` ties together the three views of one closed-chain
mechanism: the modeller's statement for the engine (a
:class:`~reduced_model.constrained_system.ConstrainedSystem`: T, Pi, F, Q), the
MuJoCo model (an MJCF file of the same stem under ``mjcf/`` and a builder that
applies a parameter set to it), and the harness's choices (the state table, the
default sweep region, the variables compared and their floors, the default steps,
and, for a controlled mechanism, the LQR to design by the paper's method). Every
study of the harness (:mod:`harness.studies`) works through it alone; a new
mechanism is a declaration (a module that builds a ``Mechanism``) plus its engine
statement and its MJCF, registered as :mod:`harness.mechanisms` describes.

State vectors: the redundant (Shulgin) form's state is every coordinate, the
independent rates, then the actuator states (the engine's order); the multiplier
form appends the dependent rates. Trajectories the harness reports carry every
coordinate, every rate and every actuator state, in the order of
:attr:`Mechanism.coordinates`, :attr:`Mechanism.rates`,
:attr:`Mechanism.actuator_states` (:attr:`Mechanism.state_names`), whatever the
model, and the inputs held from each sample on (:attr:`Mechanism.inputs`).
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Mapping, Protocol

import numpy as np

__all__ = ["Role", "StateVariable", "RegionAxis", "Option", "EquilibriumProblem", "ControlSpec",
           "Variant", "PlantSetup", "Mechanism", "ControlLaw", "Trajectories", "mjcf_file",
           "CasesLayout"]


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
    """One entry of the state table: its name (the engine symbol's), unit, role and where
    MuJoCo keeps it; `aliases` are other names the command line and the files accept
    (the stand's ``rdot`` for ``r_dot``)."""

    name: str
    unit: str
    role: Role
    #: The MuJoCo joint whose qpos (coordinate) / qvel (rate) it is, or a chain of joints
    #: whose values add up to it (an absolute angle of a body hinged on a turning one:
    #: ("theta1", "elbow_B") for theta2 = theta1 + elbow_B).
    joint: str | tuple[str, ...] | None = None
    independent: bool = False         # an independent coordinate (or its rate)
    doc: str = ""
    actuator: str | None = None       # MuJoCo actuator whose act it is (an actuator state)
    aliases: tuple[str, ...] = ()


@dataclass(frozen=True)
class RegionAxis:
    """One axis of the default sweep region: a deviation of an independent state
    variable from the nominal state, uniformly within +-half_width (from -below to
    +half_width when `below` is given); `label` names it in reports and figures."""

    name: str
    half_width: float
    below: float | None = None
    label: str | None = None

    @property
    def low(self) -> float:
        """How far below the nominal value the axis reaches (> 0)."""
        return self.half_width if self.below is None else self.below

    @property
    def title(self) -> str:
        return self.label or f"d{self.name}"


@dataclass(frozen=True)
class Option:
    """A command-line option of a mechanism: one of its model (``--ball paper``, handed
    to :attr:`Mechanism.configure`) or of its control design's set point (``--r0 M``,
    handed to :attr:`ControlSpec.equilibrium`). ``--name`` (underscores as dashes);
    `parse` turns the text into the value (default: float, or the text when there are
    `choices`) and raises ValueError with a message naming the valid range."""

    name: str
    help: str
    default: Any = None
    choices: tuple[str, ...] | None = None
    parse: Callable[[str], Any] | None = None
    metavar: str | None = None

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def value(self, text: str):
        if self.parse is not None:
            return self.parse(text)
        return text if self.choices else float(text)


@dataclass(frozen=True)
class EquilibriumProblem:
    """The rest point a controller holds: `fixed` values and the unknowns of `guess` (with
    their starting values, in order), by the engine's names (coordinates, actuator
    states, inputs); `label` names it in reports; `check(values)` returns '' or why the
    solution found is not the one asked for."""

    fixed: Mapping[str, float]
    guess: Mapping[str, float]
    label: str = ""
    check: Callable[[Mapping[str, float]], str] | None = None
    #: The set point as resolved (defaults filled in), as runs report it.
    setpoint: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ControlSpec:
    """An LQR at an equilibrium, designed by the paper's method on the engine's statement
    (:mod:`harness.control`): the harness then has the mechanism's design, sensors,
    observer feedback, regions of attraction and closed-loop performance.

    Parameters
    ----------
    equilibrium : (params, setpoint) -> EquilibriumProblem; `setpoint` holds the values
        of `options` by name.
    tolerances : controlled state name -> its tolerance (Bryson's rule: weight
        1/tol^2; also the scale of the observability test and of the observer's noise),
        in the order of the design's controlled states.
    input_tolerances : input name -> tolerance (weight 1/tol^2).
    limits : params -> {input: (lo, hi)}, the inputs' limits (the law is clipped).
    control_period : the zero-order hold, s.
    settle : state name -> band: a closed loop has converged when every one is within
        its band of the equilibrium at the horizon.
    options : the set-point options of the command line.
    controller_parameters : parameter fields that are the controller's, not the plant's
        (the voltage limit): `harness power` does not perturb them.
    input_noise : input name -> the disturbance the observer design assumes on it.
    sensor_noise, sensor_quantization : defaults of `--feedback observer` (a sensor name
        -> standard deviation, quantization step), e.g. an encoder's counts.
    sensors : the default sensor set of `--feedback observer`.
    state_order : the first approximation's state order of `harness design` (names);
        None: coordinates, independent rates, actuator states.
    """

    equilibrium: Callable[[Any, Mapping[str, Any]], EquilibriumProblem]
    tolerances: Mapping[str, float]
    input_tolerances: Mapping[str, float]
    limits: Callable[[Any], Mapping[str, tuple[float, float]]]
    control_period: float
    settle: Mapping[str, float]
    options: tuple[Option, ...] = ()
    controller_parameters: tuple[str, ...] = ()
    input_noise: Mapping[str, float] = field(default_factory=dict)
    sensor_noise: Mapping[str, float] = field(default_factory=dict)
    sensor_quantization: Mapping[str, float] = field(default_factory=dict)
    sensors: tuple[str, ...] = ()
    state_order: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Variant:
    """Another reduced model of the same mechanism, on the same coordinates and
    parameters, run in redundant form beside the exact ones (the stand's textbook
    linearized-constraint model). `assembly(params, q_independent)` gives its dependent
    coordinates (batch rows), refined by Newton's method on its own constraints unless
    `refine` is False (an exact closed form); None: Newton from the mechanism's."""

    system: Callable[[], Any]
    doc: str
    assembly: Callable | None = None
    refine: bool = True


#: MuJoCo's order of accuracy per integrator here: the loop closure's solref time
#: constant is tied to 2 dt (the smallest refsafe allows), so the constraints'
#: softness and the bias it leaves are O(dt^2) with RK4; the others are first order.
NOMINAL_ORDER = {"rk4": 2.0, "implicitfast": 1.0, "euler": 1.0, "implicit": 1.0}


@dataclass(frozen=True)
class PlantSetup:
    """A named MuJoCo setup: integrator, coarse timestep (the levels halve it), the
    reduced models' coarse step (they run at it and half of it), and for a mechanism
    with DC drives their model in MuJoCo (:mod:`harness.drives`)."""

    name: str
    integrator: str
    dt: float
    reduced_step: float
    description: str
    drive: str | None = None
    #: The loops' solref tied to the timestep (``Mechanism.solref_steps`` dt) and the
    #: mechanism's accurate-setting edits applied (``Mechanism.accurate_spec``); False: the
    #: MJCF's own solref, solimp and solver (a file's own settings).
    tie_solref: bool = True
    #: Timestep levels of this setup when it runs beside the default one as
    #: ``mujoco_file`` (``Mechanism.file_plant``): dt, dt/2, ... (its work-precision line).
    levels: int = 4

    @property
    def order(self) -> float:
        return NOMINAL_ORDER[self.integrator]


class CasesLayout(str, enum.Enum):
    """cases.csv: one row per case and model pair with every metric and outcome
    (``per_pair``), or one row per case with each pair's verdict and maxima
    (``per_case``)."""

    PER_PAIR = "per_pair"
    PER_CASE = "per_case"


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


class ControlLaw(Protocol):
    """A batched law on the reported state columns (batch x len(state_names)) giving the
    engine's inputs (batch x inputs), evaluated at the start of every control period
    and held over it (zero-order hold). A state-feedback law is a pure function of
    (t, z) acting on each row alone; an observer law (``measured``: the plant's own
    sensor readings) keeps a state per row and resets at t = 0."""

    control_period: float

    def __call__(self, t: float, z: np.ndarray, measured=None) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Mechanism:
    """A mechanism the harness can simulate, validate and study.

    Parameters
    ----------
    name : the short name (``--mechanism NAME``); also the stem of its MJCF file.
    title : one line for listings.
    parameters : the frozen parameter dataclass (fields with ``unit`` and ``doc``
        metadata; :class:`reduced_model.params.ParameterSet` gives ``replace`` and
        ``as_dict``); ``presets`` by name, ``default_preset``, ``provenance`` by preset.
    system : () -> ConstrainedSystem, the engine's statement (cached by the caller).
    parameter_vector : params -> values of ``system().parameters``, in order.
    coordinates, rates : the state table's coordinate and rate entries, in the
        engine's coordinate order (independent first); names are the engine's symbols.
    actuator_states : entries for the engine's actuator states (armature currents),
        in its order, each with the MuJoCo actuator whose ``act`` it is.
    nominal : params -> (q, qdot) or (q, qdot, x): the nominal state of an open-loop
        mechanism (a controlled one starts from its equilibrium).
    assembly : (params, q_independent) -> the dependent coordinates (batch rows) on the
        nominal branch of assembly (a closed form), refined by Newton's method on F(q) = 0
        (None: Newton from the nominal state's dependent coordinates).
    mjcf_spec : params -> mujoco.MjSpec with the parameters applied (geometry, masses);
        the harness sets timestep, integrator, the loops' solref, the drives and the
        sensors (:func:`harness.plant.mujoco_model`). Or, for a model the harness does
        not edit, ``build_model`` : (params, timestep, integrator) -> mujoco.MjModel.
    drives : the mechanism's DC motors in MuJoCo (:class:`harness.drives.DCDrive`).
    mujoco_state : (params, model, z) -> (qpos, qvel, act), batch rows of MuJoCo's
        state from reported states z, for a model with degrees of freedom the engine
        does not have (a joint closing the loop, a ball's spin); None: each
        coordinate's joint and each actuator state's act, the rest at qpos0 and rest.
    region : the default sweep region (deviations of independent variables), or
        (params, point) -> that region (`point`: the nominal/equilibrium values by name).
    compared : variable name -> absolute floor of the verdict's allowance.
    order_scales : variable name -> scale (a typical size of its deviations), or
        (params, region) -> that mapping: the variables whose discrepancies measure
        MuJoCo's observed order, each divided by its scale; None: every compared
        variable, unscaled (right when they share a unit).
    rank_by : the compared variable whose discrepancy ranks the worst cases (kept in
        the logs, listed in reports); default the first compared one.
    duration, sample_period, cases : defaults of a sweep.
    simulate_sample_period : the default output sample period of ``harness simulate``
        (None: sample_period).
    dt, mujoco_integrator, mujoco_order, reduced_step : the default MuJoCo setup when
        ``plants`` is empty.
    plants : named MuJoCo setups (the first is the default).
    control : the LQR to design (a :class:`ControlSpec`), or None.
    controller : a law of the mechanism's own, params -> ControlLaw (instead of
        ``control``; the harness then has no design, sensors or observer for it).
    actuators : MuJoCo actuator names, one per engine input, whose ``ctrl`` they are.
    failure : (params, z) -> per case '' (healthy) or a reason, on reported columns;
        checked after every control period (reduced models) or sample (MuJoCo).
    variants : name -> :class:`Variant`, further reduced models.
    options, configure : model options of the command line and options ->
        Mechanism (the mechanism with them chosen).
    audit : params -> rows of the paper's printed formulas checked (``harness audit``).
    cases_layout : :class:`CasesLayout` of cases.csv.
    log_root : the rerun entity under each case holding the 3D scene.
    singular_bound : a case whose sigma_min/sigma_max of dF/dq_dependent falls below
        this fails as ``near_singular`` on every model.
    solref_steps : the loops' solref time constant in MuJoCo timesteps, tied to dt so the
        constraints' softness is O(dt^2). 2 is the smallest MuJoCo's refsafe allows; there
        RK4 meets the constraint's own fast mode at h/tau = 1/2 and leaves an O(dt) error
        in the joint velocities, which a law with strong rate feedback turns into a
        first-order error of the whole loop (the five-bar: 4 restores second order).
    drift_tolerance : a reduced run whose own |F(q)| exceeds this (the constraints'
        units) is ``drifted``; None: 1e-8 times the largest |F_q| at the run's start.
    residual : (params, q) -> F(q) (batch x constraints), the constraints as the
        mechanism states them in closed form, for the |F(q)| every run reports; None:
        the engine's generated F.
    parameter_groups : parameters `harness power` also perturbs together, ``a+b`` (one
        motor constant, as a data sheet gives it: ``k1+k2``).
    file_plant : a second MuJoCo setup run beside the default one in every validate, as
        the model ``mujoco_file`` (pair ``mujoco_file~redundant``, compared at its own
        timestep, with its levels halving it for a work-precision line): an imported
        MJCF's own timestep, integrator, solref/solimp and solver.
    accurate_spec : (MjSpec, timestep) -> None, edits for the setups that tie solref (an
        imported MJCF's loops made stiff and its solver tight); None: none.
    rebuild : (callable, args) that builds this mechanism again in a worker process (a
        mechanism made from a file is in no module's registry there).
    outside_model : failure labels meaning the motion left what the engine's statement
        describes (an imported MJCF's limits, contacts, clamped forces); validate warns
        when cases end so, since their verdicts hold up to that moment only.
    mujoco_checks : how often MuJoCo's run is checked for failures: every control
        ``period`` (as the reduced models are), or every ``sample`` period (cheaper: the
        checks cost as much as a small batch's physics; safe for a failure that cannot
        undo itself between samples, like a ball off the chute).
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
    nominal: Callable[[Any], tuple] | None = None
    assembly: Callable | None = None
    mjcf_spec: Callable[[Any], Any] | None = None
    build_model: Callable[..., Any] | None = None
    drives: tuple = ()
    mujoco_state: Callable[..., Any] | None = None
    region: tuple[RegionAxis, ...] | Callable = ()
    compared: Mapping[str, float] = field(default_factory=dict)
    order_scales: Mapping[str, float] | Callable | None = None
    rank_by: str | None = None
    duration: float = 1.0
    sample_period: float = 1e-2
    simulate_sample_period: float | None = None
    cases: int = 32
    dt: float = 1e-4
    mujoco_integrator: str = "RK4"
    mujoco_order: float = 2.0
    reduced_step: float = 1e-4
    plants: tuple[PlantSetup, ...] = ()
    control: ControlSpec | None = None
    controller: Callable[[Any], ControlLaw] | None = None
    actuators: tuple[str, ...] = ()
    failure: Callable[[Any, np.ndarray], np.ndarray] | None = None
    variants: Mapping[str, Variant] = field(default_factory=dict)
    options: tuple[Option, ...] = ()
    configure: Callable[[Mapping[str, Any]], "Mechanism"] | None = None
    chosen: tuple[tuple[str, Any], ...] = ()
    audit: Callable[[Any], list] | None = None
    cases_layout: CasesLayout = CasesLayout.PER_CASE
    log_root: str = "mechanism"
    singular_bound: float = 1e-2
    solref_steps: float = 2.0
    drift_tolerance: float | None = None
    residual: Callable[[Any, np.ndarray], np.ndarray] | None = None
    parameter_groups: tuple[str, ...] = ()
    mujoco_checks: str = "period"
    notes: str = ""
    file_plant: PlantSetup | None = None
    accurate_spec: Callable[[Any, float], None] | None = None
    rebuild: tuple | None = None
    outside_model: tuple[str, ...] = ()

    def __reduce__(self):
        # To a worker process by reference: the module that registered it, its name and
        # its chosen options (the declaration's callables may be lambdas, which do not
        # pickle); a mechanism made from a file, by its recipe.
        if self.rebuild is not None:
            return self.rebuild
        from . import _ORIGIN, _REGISTRY, by_reference
        base = _REGISTRY.get(self.name)
        if base is not None and (base is self or self.chosen):
            return by_reference, (self.name, _ORIGIN.get(self.name, ""), dict(self.chosen))
        return object.__reduce__(self)

    # -- the state table -------------------------------------------------------------
    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the reported trajectory columns: coordinates, rates, actuator states."""
        return tuple(v.name for v in self.coordinates + self.rates + self.actuator_states)

    @property
    def state_table(self) -> tuple[StateVariable, ...]:
        return self.coordinates + self.rates + self.actuator_states

    @cached_property
    def column(self) -> dict[str, int]:
        """Column of every state name (and alias) in the reported state."""
        out = {name: k for k, name in enumerate(self.state_names)}
        for k, var in enumerate(self.state_table):
            out.update({a: k for a in var.aliases})
        return out

    def variable(self, name: str) -> StateVariable:
        return self.state_table[self.column[name]]

    @property
    def n_independent(self) -> int:
        return sum(v.independent for v in self.coordinates)

    @property
    def independent_names(self) -> tuple[str, ...]:
        """What an initial state sets: the independent coordinates and rates, and the
        actuator states."""
        return tuple(v.name for v in self.coordinates[:self.n_independent]
                     + self.rates[:self.n_independent] + self.actuator_states)

    @cached_property
    def inputs(self) -> tuple[str, ...]:
        """The engine's inputs, by name."""
        return tuple(str(s) for s in self.system().inputs)

    @property
    def closed_loop(self) -> bool:
        return self.control is not None or self.controller is not None

    @property
    def worst_by(self) -> str:
        return self.rank_by or next(iter(self.compared))

    # -- MuJoCo setups ---------------------------------------------------------------
    @property
    def plant_setups(self) -> dict[str, PlantSetup]:
        """The named MuJoCo setups, the default first."""
        if self.plants:
            return {p.name: p for p in self.plants}
        integ = self.mujoco_integrator.lower()
        return {integ: PlantSetup(integ, integ, self.dt, self.reduced_step,
                                  f"{self.mujoco_integrator} at the mechanism's steps")}

    @property
    def default_plant(self) -> PlantSetup:
        return next(iter(self.plant_setups.values()))

    @property
    def has_mujoco(self) -> bool:
        return self.mjcf_spec is not None or self.build_model is not None

    # -- options ---------------------------------------------------------------------
    def configured(self, options: Mapping[str, Any]) -> "Mechanism":
        """The mechanism with model `options` chosen (unknown ones refused)."""
        options = {k: v for k, v in dict(options).items() if v is not None}
        known = {o.name: o for o in self.options}
        for key, value in options.items():
            if key not in known:
                raise ValueError(f"{self.name}: no model option {key!r}")
            if known[key].choices and value not in known[key].choices:
                raise ValueError(f"{known[key].flag}={value!r}: valid values "
                                 f"{', '.join(known[key].choices)}")
        full = {o.name: options.get(o.name, o.default) for o in self.options}
        if not full or all(full[k] == o.default for k, o in known.items()) and not self.chosen:
            return self
        if self.configure is None:
            raise ValueError(f"{self.name}: model options but no configure hook")
        out = self.configure(full)
        return dataclasses.replace(out, chosen=tuple(sorted(full.items())))

    @property
    def option_values(self) -> dict[str, Any]:
        values = {o.name: o.default for o in self.options}
        values.update(dict(self.chosen))
        return values

    # -- parameters, regions ---------------------------------------------------------
    def nominal_state(self, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qdot, x) of :attr:`nominal` (x: the actuator states, zero when not given)."""
        start = self.nominal(params)
        q, qd = (np.asarray(v, dtype=float) for v in start[:2])
        x = (np.asarray(start[2], dtype=float) if len(start) > 2
             else np.zeros(len(self.actuator_states)))
        return q, qd, x

    def region_axes(self, params, point: Mapping[str, float] | None = None
                    ) -> tuple[RegionAxis, ...]:
        """The default sweep region for `params` about `point`."""
        if not callable(self.region):
            return tuple(self.region)
        return tuple(self.region(params, point) if _arity(self.region) > 1
                     else self.region(params))

    def order_scales_for(self, params, region=()) -> dict[str, float]:
        """The variables of the observed order and their scales."""
        if self.order_scales is None:
            return {name: 1.0 for name in self.compared}
        if not callable(self.order_scales):
            return dict(self.order_scales)
        return dict(self.order_scales(params, tuple(region)) if _arity(self.order_scales) > 1
                    else self.order_scales(params))

    def preset(self, name: str | None = None):
        from reduced_model.parameters import ParameterError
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

    @property
    def parameter_names(self) -> tuple[str, ...]:
        from dataclasses import fields
        return tuple(f.name for f in fields(self.parameters))


def _arity(fn) -> int:
    """How many positional parameters `fn` takes (a hook of one or two arguments)."""
    import inspect
    return sum(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
               for p in inspect.signature(fn).parameters.values())
