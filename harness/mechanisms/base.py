"""What the harness needs to know of a mechanism, stated once: the declaration interface.

A :class:`Mechanism` ties together the views of one closed-chain mechanism, each a typed
record of its own:

* :class:`ModelSpec`, what the model is: the modeller's statement for the engine (a
  :class:`~reduced_model.constrained_system.ConstrainedSystem`: T, Pi, F, Q), its
  parameters and presets, the state table, the branch of assembly, the failure check and
  further reduced models (variants);
* :class:`PlantSpec`, how MuJoCo is set up: the MJCF (a file of the same stem under
  ``mjcf/`` and a builder that applies a parameter set to it), the DC drives, the named
  setups (integrator and steps), the loops' solref;
* :class:`SweepDefaults`, the sweep's defaults: the region, the variables compared and
  their floors, the horizon, the sample period, the number of cases;
* :class:`OutputHints`, how the run files present it;
* and, for a controlled mechanism, the LQR to design by the paper's method
  (:class:`ControlSpec`) or a law of its own.

Every study of the harness works through it alone; a new mechanism is a declaration (a
module that builds a ``Mechanism``) plus its engine statement and its MJCF, registered as
:mod:`harness.mechanisms` describes.

State vectors: the redundant (Shulgin) form's state is every coordinate, the
independent rates, then the actuator states (the engine's order); the multiplier
form appends the dependent rates. Trajectories the harness reports carry every
coordinate, every rate and every actuator state, in the order of
:attr:`ModelSpec.coordinates`, :attr:`ModelSpec.rates`, :attr:`ModelSpec.actuator_states`
(:attr:`Mechanism.state_names`), whatever the model, and the inputs held from each
sample on (:attr:`Mechanism.inputs`).

A declaration written against the single record of earlier releases,
``Mechanism(name, title, parameters=..., coordinates=..., compared=..., ...)``, still
builds, with a :class:`DeprecationWarning` naming the record each field now belongs to;
so does reading such a field (``mechanism.compared``). Both go in the next release.
"""

from __future__ import annotations

import dataclasses
import enum
import inspect
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol

import numpy as np

from reduced_model.errors import ArgumentError
from reduced_model.parameters import ParameterError

__all__ = ["Role", "StateVariable", "RegionAxis", "Option", "EquilibriumProblem", "ControlSpec",
           "Variant", "PlantSetup", "DCDrive", "dc_plants", "ModelSpec", "PlantSpec",
           "SweepDefaults", "OutputHints", "Mechanism", "ControlLaw", "mjcf_file",
           "CasesLayout", "NOMINAL_ORDER", "MechanismError", "ModelError", "SetpointError",
           "travels_by"]


def mjcf_file(stem: str) -> Path:
    """``<stem>.xml`` of the installed package (a wheel: harness/mjcf/) or of the source
    tree (mjcf/ at the top)."""
    harness_dir = Path(__file__).resolve().parent.parent
    installed = harness_dir / "mjcf" / f"{stem}.xml"
    return installed if installed.exists() else harness_dir.parent / "mjcf" / f"{stem}.xml"


# ----------------------------------------------------------------------------- errors
class MechanismError(ArgumentError):
    """An unknown mechanism, or a declaration that does not match its engine or MJCF."""

    default_argument = "mechanism"


class ModelError(ArgumentError):
    """A parameter set or option the MuJoCo model cannot represent (``argument``: what
    is at fault, ``params`` unless named)."""

    default_argument = "params"


class SetpointError(ArgumentError):
    """A set point the mechanism cannot hold (raised by an equilibrium hook)."""

    default_argument = "setpoint"


# ----------------------------------------------------------------------------- the state table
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

    @property
    def joints(self) -> tuple[str, ...]:
        """The MuJoCo joints its value is the sum of (one, usually; none without a joint)."""
        if self.joint is None:
            return ()
        return (self.joint,) if isinstance(self.joint, str) else tuple(self.joint)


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
    to :attr:`ModelSpec.configure`) or of its control design's set point (``--r0 M``,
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


# ----------------------------------------------------------------------------- control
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
        of `options` by name. A set point it cannot hold raises :class:`SetpointError`
        (or ValueError) naming why.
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

    def setpoint_defaults(self) -> dict[str, Any]:
        return {o.name: o.default for o in self.options}


class ControlLaw(Protocol):
    """A batched law on the reported state columns (batch x len(state_names)) giving the
    engine's inputs (batch x inputs), evaluated at the start of every control period
    and held over it (zero-order hold). A state-feedback law is a pure function of
    (t, z) acting on each row alone; an observer law (``measured``: the plant's own
    sensor readings) keeps a state per row and resets at t = 0."""

    control_period: float

    def __call__(self, t: float, z: np.ndarray, measured=None) -> np.ndarray: ...


# ----------------------------------------------------------------------------- MuJoCo
#: MuJoCo's order of accuracy per integrator here: the loop closure's solref time
#: constant is tied to 2 dt (the smallest refsafe allows), so the constraints'
#: softness and the bias it leaves are O(dt^2) with RK4; the others are first order.
#: ``discrete`` (MuJoCo 4.2's mjINT_DISCRETE, solref tied to 2 dt as for the others)
#: measured first order against the exact model: `validate --mjcf --integrator discrete`
#: on mjcf/examples/crank_rocker.xml (8 cases, drive 0.05 N m, 0.5 s) gives worst |d|
#: 0.01106 rad at 2 ms and 0.005433 at 1 ms (order 1.025), and the observed order validate
#: reports from MuJoCo's own levels a median of 1.037 at --dt 2 ms and 1.013 at 1 ms; on
#: five_bar_leg.xml (8 cases, 1 s) worst |d| 3.42e-5 rad at 2 ms and 3.42e-6 at 0.2 ms
#: (order 1.000), observed order 1.000.
NOMINAL_ORDER = {"rk4": 2.0, "implicitfast": 1.0, "euler": 1.0, "implicit": 1.0,
                 "discrete": 1.0}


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
    #: The loops' solref tied to the timestep (``PlantSpec.solref_steps`` dt) and the
    #: mechanism's accurate-setting edits applied (``PlantSpec.accurate_spec``); False: the
    #: MJCF's own solref, solimp and solver (a file's own settings).
    tie_solref: bool = True
    #: Timestep levels of this setup when it runs beside the default one as
    #: ``mujoco_file`` (``PlantSpec.file_setup``): dt, dt/2, ... (its work-precision line).
    levels: int = 4
    #: What the setup sets besides its integrator and timestep, in words (the part of the
    #: description that still holds when a run overrides those two).
    settings: str = ""

    @property
    def order(self) -> float:
        return NOMINAL_ORDER[self.integrator]


#: The setup of a plant that names none: RK4 at 1e-4 s for MuJoCo and the reduced models.
DEFAULT_SETUP = PlantSetup("rk4", "rk4", 1e-4, 1e-4, "RK4 at the mechanism's steps")


@dataclass(frozen=True)
class DCDrive:
    """One DC motor of a mechanism in MuJoCo: the MJCF's actuator of that name, and the
    parameter set's constants (La, Ra, k1, k2) and voltage limit for it."""

    actuator: str
    constants: Callable[[Any], tuple[float, float, float, float]]
    limit: Callable[[Any], float]


def dc_plants(dt: float, reduced_step: float, *, legacy_dt: float = 5e-4
              ) -> tuple[PlantSetup, PlantSetup]:
    """The two MuJoCo setups of a mechanism with DC drives: ``rk4-current`` (the default:
    RK4 on the current ODE, second order with the loops' solref tied to 2 dt) and the
    legacy ``dcmotor-euler`` (MuJoCo's dcmotor with Euler at `legacy_dt`)."""
    return (
        PlantSetup("rk4-current", "rk4", dt, reduced_step,
                   "RK4, armature current as an ordinary MuJoCo state (user dynamics, C "
                   "callback); second order, asymptotic at the default steps",
                   drive="current-ode", settings="armature current as an ordinary MuJoCo "
                   "state (user dynamics, C callback)"),
        PlantSetup("dcmotor-euler", "euler", legacy_dt, legacy_dt,
                   "legacy: MuJoCo's dcmotor with Euler; the current is pre-asymptotic while "
                   "dt >> La/Ra, so verdicts are coarse", drive="dcmotor",
                   settings="legacy: MuJoCo's dcmotor (the current pre-asymptotic while "
                   "dt >> La/Ra)"),
    )


# ----------------------------------------------------------------------------- the records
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


@dataclass(frozen=True)
class ModelSpec:
    """What the model is.

    Parameters
    ----------
    parameters : the frozen parameter dataclass (fields with ``unit`` and ``doc``
        metadata; :class:`reduced_model.parameters.ParameterSet` gives ``replace`` and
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
    residual : (params, q) -> F(q) (batch x constraints), the constraints as the
        mechanism states them in closed form, for the |F(q)| every run reports; None:
        the engine's generated F.
    failure : (params, z) -> per case '' (healthy) or a reason, on reported columns;
        checked after every control period (reduced models) or sample (MuJoCo).
    variants : name -> :class:`Variant`, further reduced models.
    options, configure : model options of the command line and options ->
        Mechanism (the mechanism with them chosen).
    audit : params -> rows of the paper's printed formulas checked (``harness audit``).
    singular_bound : a case whose sigma_min/sigma_max of dF/dq_dependent falls below
        this fails as ``near_singular`` on every model.
    drift_tolerance : a reduced run whose own |F(q)| exceeds this (the constraints'
        units) is ``drifted``; None: 1e-8 times the largest |F_q| at the run's start.
    constraint_scale : per constraint row, the scale condition (3) divides the row by
        (rows of different equalities in different units: an imported file's rows are
        scaled per equality as its derivation chose the coordinates); None: unscaled.
    rank_tolerance : the declaration check's relative tolerance on the singular values of
        MuJoCo's equality rows at qpos0 when it counts the degrees of freedom (an imported
        file's ``--rank-tol``, which drops rows redundant to the file's printed digits).
    friction : params -> the joint and tendon dry friction the exact model holds as
        switching rows (:class:`reduced_model.dry_friction.FrictionRow`, on the engine's
        coordinates): sliding at a constant bound, stuck as one more held row; the
        reduced forms then integrate with :func:`reduced_model.dry_friction.integrate_friction`
        (with the limits too). None: no dry friction.
    limits : params -> the joint and tendon limits the exact model holds as unilateral
        constraints (:class:`reduced_model.unilateral.UnilateralLimit`, on the engine's
        coordinates); the reduced forms then integrate as hybrid systems (events, plastic
        impacts, contact) and MuJoCo's runs record when it meets them. None: no limits.
    clamps : (params, z) -> batch x k booleans, which of the model's force clamps
        (``clamp_names``) is active at reported states `z`; None: the model has none.
        A clamp ends no case (every model applies it): case_health.csv reports per case
        how long one was active and how often a clamp switched on or off.
    """

    parameters: type
    presets: Mapping[str, Any]
    default_preset: str
    system: Callable[[], Any]
    parameter_vector: Callable[[Any], np.ndarray]
    coordinates: tuple[StateVariable, ...]
    rates: tuple[StateVariable, ...]
    actuator_states: tuple[StateVariable, ...] = ()
    provenance: Mapping[str, str] = field(default_factory=dict)
    nominal: Callable[[Any], tuple] | None = None
    assembly: Callable | None = None
    residual: Callable[[Any, np.ndarray], np.ndarray] | None = None
    failure: Callable[[Any, np.ndarray], np.ndarray] | None = None
    variants: Mapping[str, Variant] = field(default_factory=dict)
    options: tuple[Option, ...] = ()
    configure: Callable[[Mapping[str, Any]], "Mechanism"] | None = None
    audit: Callable[[Any], list] | None = None
    singular_bound: float = 1e-2
    drift_tolerance: float | None = None
    rank_tolerance: float = 1e-9
    constraint_scale: tuple[float, ...] | None = None
    limits: Callable[[Any], tuple] | None = None
    clamps: Callable[[Any, np.ndarray], np.ndarray] | None = None
    clamp_names: tuple[str, ...] = ()
    friction: Callable[[Any], tuple] | None = None


@dataclass(frozen=True)
class PlantSpec:
    """How MuJoCo is set up.

    Parameters
    ----------
    mjcf_spec : params -> mujoco.MjSpec with the parameters applied (geometry, masses);
        the harness sets timestep, integrator, the loops' solref, the drives and the
        sensors (:func:`harness.plant.mujoco_model`). Or, for a model the harness does
        not edit, ``build_model`` : (params, timestep, integrator) -> mujoco.MjModel.
    setups : named MuJoCo setups (the first is the default; :data:`DEFAULT_SETUP` unless
        given).
    drives : the mechanism's DC motors in MuJoCo (:class:`DCDrive`).
    actuators : MuJoCo actuator names, one per engine input, whose ``ctrl`` they are.
    mujoco_state : (params, model, z) -> (qpos, qvel, act), batch rows of MuJoCo's
        state from reported states z, for a model with degrees of freedom the engine
        does not have (a joint closing the loop, a ball's spin); None: each
        coordinate's joint and each actuator state's act, the rest at qpos0 and rest.
    solref_steps : the loops' solref time constant in MuJoCo timesteps, tied to dt so the
        constraints' softness is O(dt^2). 2 is the smallest MuJoCo's refsafe allows; there
        RK4 meets the constraint's own fast mode at h/tau = 1/2 and leaves an O(dt) error
        in the joint velocities, which a law with strong rate feedback turns into a
        first-order error of the whole loop (the five-bar: 4 restores second order).
    accurate_spec : (MjSpec, timestep) -> None, edits for the setups that tie solref (an
        imported MJCF's loops made stiff and its solver tight); None: none.
    file_setup : a second MuJoCo setup run beside the default one in every validate, as
        the model ``mujoco_file`` (pair ``mujoco_file~redundant``, compared at its own
        timestep, with its levels halving it for a work-precision line): an imported
        MJCF's own timestep, integrator, solref/solimp and solver.
    check_every : how often MuJoCo's run is checked for failures: every control
        ``period`` (as the reduced models are), or every ``sample`` period (cheaper: the
        checks cost as much as a small batch's physics; safe for a failure that cannot
        undo itself between samples, like a ball off the chute).
    outside_model : failure labels meaning the motion left what the engine's statement
        describes (an imported MJCF's limits, contacts, clamped forces); validate warns
        when cases end so, since their verdicts hold up to that moment only.
    user_dynamics : the MJCF's own actuators carry the harness's armature-current
        dynamics (``dyntype="user"``): the plant installs its callback.
    order_cap : the highest order any MuJoCo integrator reaches on this model, when its
        actuators cap it below :data:`NOMINAL_ORDER` (an imported MJCF with an
        activation of dyntype filterexact, or an actearly activation or DC motor
        current: MuJoCo's step of it is first order, measured); None: the integrators'
        nominal orders. :meth:`order_of` applies it. (An actrange caps it per case,
        from the case's first sample at the range: not here, but
        :func:`harness.pipeline.outcomes.first_order_from`.)
    """

    mjcf_spec: Callable[[Any], Any] | None = None
    build_model: Callable[..., Any] | None = None
    setups: tuple[PlantSetup, ...] = (DEFAULT_SETUP,)
    drives: tuple[DCDrive, ...] = ()
    actuators: tuple[str, ...] = ()
    mujoco_state: Callable[..., Any] | None = None
    solref_steps: float = 2.0
    accurate_spec: Callable[[Any, float], None] | None = None
    file_setup: PlantSetup | None = None
    check_every: str = "period"
    outside_model: tuple[str, ...] = ()
    user_dynamics: bool = False
    order_cap: float | None = None

    def order_of(self, integrator: str) -> float:
        """MuJoCo's nominal order on this model with `integrator`: the integrator's
        (:data:`NOMINAL_ORDER`), capped by :attr:`order_cap`."""
        nominal = NOMINAL_ORDER[integrator.lower()]
        return nominal if self.order_cap is None else min(nominal, self.order_cap)

    def __post_init__(self):
        if self.check_every not in ("period", "sample"):
            raise MechanismError(f"check_every={self.check_every!r}: valid values period, "
                                 "sample")


class CasesLayout(str, enum.Enum):
    """cases.csv: one row per case and model pair with every metric and outcome
    (``per_pair``), or one row per case with each pair's verdict and maxima
    (``per_case``)."""

    PER_PAIR = "per_pair"
    PER_CASE = "per_case"


@dataclass(frozen=True)
class SweepDefaults:
    """The sweep's defaults.

    Parameters
    ----------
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
    parameter_groups : parameters `harness power` also perturbs together, ``a+b`` (one
        motor constant, as a data sheet gives it: ``k1+k2``).
    """

    region: tuple[RegionAxis, ...] | Callable = ()
    compared: Mapping[str, float] = field(default_factory=dict)
    order_scales: Mapping[str, float] | Callable | None = None
    rank_by: str | None = None
    duration: float = 1.0
    sample_period: float = 1e-2
    simulate_sample_period: float | None = None
    cases: int = 32
    parameter_groups: tuple[str, ...] = ()


@dataclass(frozen=True)
class OutputHints:
    """How the run files present the mechanism: the layout of cases.csv, the rerun
    entity under each case holding the 3D scene, a line of notes for listings and
    reports, and where an imported one came from."""

    cases_layout: CasesLayout = CasesLayout.PER_CASE
    log_root: str = "mechanism"
    notes: str = ""
    #: The file a mechanism was imported from ('' for a declaration); the run files
    #: then report what the import chose.
    source: str = ""
    #: The reference configuration an import starts from (``qpos0`` or a keyframe's name;
    #: '' for a declaration, whose nominal state is its own).
    reference: str = ""
    #: What the declaration or import did that the user should hear of (a control
    #: clamped to its range, ...): every command prints these, and a run reports them.
    warnings: tuple[str, ...] = ()


#: The flat fields of earlier releases' single record: name -> (record, its field there).
_LEGACY_FIELDS = {
    **{name: ("model", name) for name in (
        "parameters", "presets", "default_preset", "provenance", "system", "parameter_vector",
        "coordinates", "rates", "actuator_states", "nominal", "assembly", "residual",
        "failure", "variants", "options", "configure", "audit", "singular_bound",
        "drift_tolerance")},
    **{name: ("plant", name) for name in (
        "mjcf_spec", "build_model", "drives", "actuators", "mujoco_state", "solref_steps",
        "accurate_spec", "outside_model")},
    "plants": ("plant", "setups"), "file_plant": ("plant", "file_setup"),
    "mujoco_checks": ("plant", "check_every"),
    **{name: ("defaults", name) for name in (
        "region", "compared", "order_scales", "rank_by", "duration", "sample_period",
        "simulate_sample_period", "cases", "parameter_groups")},
    **{name: ("hints", name) for name in ("cases_layout", "log_root", "notes")},
}
#: Fields of earlier releases that made one MuJoCo setup when `plants` was empty (the
#: order now follows from the integrator): name -> how to read it off the default setup.
_LEGACY_SETUP = {"dt": lambda s: s.dt, "mujoco_integrator": lambda s: s.integrator.upper(),
                 "reduced_step": lambda s: s.reduced_step, "mujoco_order": lambda s: s.order}

_RECORDS = {"model": ModelSpec, "plant": PlantSpec, "defaults": SweepDefaults,
            "hints": OutputHints}


@dataclass(frozen=True, eq=False, init=False)
class Mechanism:
    """A mechanism the harness can simulate, validate and study.

    Parameters
    ----------
    name : the short name (``--mechanism NAME``); also the stem of its MJCF file.
    title : one line for listings.
    model, plant, defaults, hints : the records above.
    control : the LQR to design (a :class:`ControlSpec`), or None.
    controller : a law of the mechanism's own, params -> ControlLaw (instead of
        ``control``; the harness then has no design, sensors or observer for it).
    chosen : the model options chosen (:meth:`configured` sets it).

    A mechanism reaches a worker process by its recipe (:func:`travels_by`: the
    registry's reference for a registered one, the file's for one imported), with its
    chosen options; one without (a modified copy) pickles field by field.
    """

    name: str
    title: str
    model: ModelSpec
    plant: PlantSpec = PlantSpec()
    defaults: SweepDefaults = SweepDefaults()
    hints: OutputHints = OutputHints()
    control: ControlSpec | None = None
    controller: Callable[[Any], ControlLaw] | None = None
    chosen: tuple[tuple[str, Any], ...] = ()

    def __init__(self, name: str, title: str, model: ModelSpec | None = None,
                 plant: PlantSpec | None = None, defaults: SweepDefaults | None = None,
                 hints: OutputHints | None = None, control: ControlSpec | None = None,
                 controller=None, chosen=(), **legacy):
        records = {"model": model, "plant": plant or PlantSpec(),
                   "defaults": defaults or SweepDefaults(), "hints": hints or OutputHints()}
        recipe = legacy.get("rebuild")
        if legacy:
            records = _from_legacy(name, records, legacy)
        if not isinstance(records["model"], ModelSpec):
            raise MechanismError(f"mechanism {name!r}: model=ModelSpec(...) is required",
                                 argument="model")
        for key, value in dict(name=name, title=title, **records, control=control,
                               controller=controller, chosen=tuple(chosen)).items():
            object.__setattr__(self, key, value)
        if recipe is not None:
            fn, args = recipe
            travels_by(self, fn, args)

    def __reduce__(self):
        # To a worker process by its recipe (the declaration's callables may be lambdas,
        # which do not pickle), with its chosen model options.
        recipe = self.__dict__.get("_recipe")
        if recipe is None:
            return object.__reduce__(self)
        if self.chosen:
            return _configured, (recipe, dict(self.chosen))
        return recipe

    def __getattr__(self, name: str):
        # A field of the single record of earlier releases: read from its new home.
        if name in _LEGACY_SETUP:
            warnings.warn(f"Mechanism.{name} is deprecated: read it off "
                          "Mechanism.default_plant (PlantSetup)", DeprecationWarning,
                          stacklevel=2)
            return _LEGACY_SETUP[name](self.default_plant)
        if name.startswith("_") or name not in _LEGACY_FIELDS:
            raise AttributeError(name)
        record, key = _LEGACY_FIELDS[name]
        warnings.warn(f"Mechanism.{name} is deprecated: read Mechanism.{record}.{key} "
                      f"({_RECORDS[record].__name__})", DeprecationWarning, stacklevel=2)
        return getattr(object.__getattribute__(self, record), key)

    # -- the state table -------------------------------------------------------------
    @property
    def coordinates(self) -> tuple[StateVariable, ...]:
        return self.model.coordinates

    @property
    def rates(self) -> tuple[StateVariable, ...]:
        return self.model.rates

    @property
    def actuator_states(self) -> tuple[StateVariable, ...]:
        return self.model.actuator_states

    @property
    def state_table(self) -> tuple[StateVariable, ...]:
        return self.model.coordinates + self.model.rates + self.model.actuator_states

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the reported trajectory columns: coordinates, rates, actuator states."""
        return tuple(v.name for v in self.state_table)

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
        return sum(v.independent for v in self.model.coordinates)

    @property
    def independent_names(self) -> tuple[str, ...]:
        """What an initial state sets: the independent coordinates and rates, and the
        actuator states."""
        n = self.n_independent
        return tuple(v.name for v in self.model.coordinates[:n] + self.model.rates[:n]
                     + self.model.actuator_states)

    @property
    def controlled_names(self) -> tuple[str, ...]:
        """The states a designed controller acts on: the independent coordinates and
        rates, and the actuator states (in the state table's order)."""
        return tuple(v.name for v in self.model.coordinates + self.model.rates
                     if v.independent) + tuple(v.name for v in self.model.actuator_states)

    def system(self):
        """The engine's statement (:attr:`ModelSpec.system`)."""
        return self.model.system()

    @cached_property
    def inputs(self) -> tuple[str, ...]:
        """The engine's inputs, by name."""
        return tuple(str(s) for s in self.model.system().inputs)

    @property
    def closed_loop(self) -> bool:
        return self.control is not None or self.controller is not None

    @property
    def worst_by(self) -> str:
        return self.defaults.rank_by or next(iter(self.defaults.compared))

    # -- MuJoCo setups ---------------------------------------------------------------
    @property
    def plant_setups(self) -> dict[str, PlantSetup]:
        """The named MuJoCo setups, the default first."""
        return {p.name: p for p in self.plant.setups}

    @property
    def default_plant(self) -> PlantSetup:
        return self.plant.setups[0]

    @property
    def has_mujoco(self) -> bool:
        return self.plant.mjcf_spec is not None or self.plant.build_model is not None

    # -- options ---------------------------------------------------------------------
    def configured(self, options: Mapping[str, Any]) -> "Mechanism":
        """The mechanism with model `options` chosen (unknown ones refused)."""
        options = {k: v for k, v in dict(options).items() if v is not None}
        known = {o.name: o for o in self.model.options}
        for key, value in options.items():
            if key not in known:
                raise MechanismError(f"{self.name}: no model option {key!r}", argument=key)
            if known[key].choices and value not in known[key].choices:
                raise MechanismError(f"{known[key].flag}={value!r}: valid values "
                                     f"{', '.join(known[key].choices)}", argument=key)
        full = {o.name: options.get(o.name, o.default) for o in self.model.options}
        if not full or all(full[k] == o.default for k, o in known.items()) and not self.chosen:
            return self
        if self.model.configure is None:
            raise MechanismError(f"{self.name}: model options but no configure hook")
        out = dataclasses.replace(self.model.configure(full), chosen=tuple(sorted(full.items())))
        recipe = self.__dict__.get("_recipe")
        return out if recipe is None else travels_by(out, *recipe)

    @property
    def option_values(self) -> dict[str, Any]:
        values = {o.name: o.default for o in self.model.options}
        values.update(dict(self.chosen))
        return values

    # -- parameters, regions ---------------------------------------------------------
    def nominal_state(self, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qdot, x) of :attr:`ModelSpec.nominal` (x: the actuator states, zero when
        not given)."""
        start = self.model.nominal(params)
        q, qd = (np.asarray(v, dtype=float) for v in start[:2])
        x = (np.asarray(start[2], dtype=float) if len(start) > 2
             else np.zeros(len(self.model.actuator_states)))
        return q, qd, x

    def region_axes(self, params, point: Mapping[str, float] | None = None
                    ) -> tuple[RegionAxis, ...]:
        """The default sweep region for `params` about `point`."""
        region = self.defaults.region
        if not callable(region):
            return tuple(region)
        return tuple(region(params, point) if _arity(region) > 1 else region(params))

    def order_scales_for(self, params, region=()) -> dict[str, float]:
        """The variables of the observed order and their scales."""
        scales = self.defaults.order_scales
        if scales is None:
            return {name: 1.0 for name in self.defaults.compared}
        if not callable(scales):
            return dict(scales)
        return dict(scales(params, tuple(region)) if _arity(scales) > 1 else scales(params))

    def preset(self, name: str | None = None):
        name = name or self.model.default_preset
        try:
            return self.model.presets[name]
        except KeyError:
            raise ParameterError(f"preset={name!r}: unknown preset of {self.name}; valid "
                                 f"presets: {', '.join(sorted(self.model.presets))}",
                                 argument="preset") from None

    def field_table(self) -> list[tuple[str, str, str]]:
        return [(f.name, f.metadata.get("unit", ""), f.metadata.get("doc", ""))
                for f in dataclasses.fields(self.model.parameters)]

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self.model.parameters))


def travels_by(mechanism: Mechanism, fn: Callable[..., Mechanism], args: tuple) -> Mechanism:
    """`mechanism`, marked to reach worker processes as ``fn(*args)`` (a module-level
    function that builds or finds the same mechanism there). Returns it."""
    object.__setattr__(mechanism, "_recipe", (fn, tuple(args)))
    return mechanism


def _configured(recipe: tuple, options: Mapping[str, Any]) -> Mechanism:
    """In a worker: the mechanism of `recipe` with its model `options` chosen."""
    fn, args = recipe
    return fn(*args).configured(options)


def _from_legacy(name: str, records: dict, legacy: dict) -> dict:
    """The records of a declaration that gives the flat fields of earlier releases (on
    top of any records it also gives), with one DeprecationWarning naming where each
    field now belongs."""
    unknown = sorted(set(legacy) - set(_LEGACY_FIELDS) - set(_LEGACY_SETUP) - {"rebuild"})
    if unknown:
        raise TypeError(f"Mechanism() got unexpected keyword argument(s) {', '.join(unknown)}")
    moved = {}
    for key, value in legacy.items():
        if key in _LEGACY_FIELDS:
            record, field_name = _LEGACY_FIELDS[key]
            moved.setdefault(record, {})[field_name] = value
    where = "; ".join(f"{_RECORDS[r].__name__}({', '.join(f'{k}=' for k in fields)})"
                      for r, fields in moved.items())
    if any(k in legacy for k in _LEGACY_SETUP):
        where += ("; " if where else "") + "PlantSpec(setups=(PlantSetup(...),)) for " + \
                 ", ".join(k for k in _LEGACY_SETUP if k in legacy)
    if "mujoco_order" in legacy:
        where += " (mujoco_order is ignored: the order follows from the integrator)"
    if "rebuild" in legacy:
        where += ("; " if where else "") + "travels_by(mechanism, fn, args) for rebuild"
    warnings.warn(f"Mechanism({name!r}, ...) with flat fields is deprecated and goes in the "
                  f"next release: give {where}", DeprecationWarning, stacklevel=3)
    out = dict(records)
    for record, values in moved.items():
        base = out.get(record)
        if base is None:
            out[record] = _RECORDS[record](**values)
        else:
            out[record] = dataclasses.replace(base, **values)
    plant = out["plant"]
    if "plants" not in legacy and any(k in legacy for k in _LEGACY_SETUP):
        integrator = str(legacy.get("mujoco_integrator", "RK4"))
        setup = PlantSetup(integrator.lower(), integrator.lower(), float(legacy.get("dt", 1e-4)),
                           float(legacy.get("reduced_step", 1e-4)),
                           f"{integrator} at the mechanism's steps")
        out["plant"] = dataclasses.replace(plant, setups=(setup,))
    return out


def _arity(fn) -> int:
    """How many positional parameters `fn` takes (a hook of one or two arguments)."""
    return sum(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
               for p in inspect.signature(fn).parameters.values())
