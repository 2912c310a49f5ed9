"""A mechanism made from a user's closed-chain MJCF (``harness validate --mjcf FILE.xml``).

:func:`mjcf_mechanism` derives the engine's statement from the file alone
(:func:`reduced_model.mjcf.derive_mjcf`: T, Pi, F(q) = 0 and Q from the
compiled model's static data) and declares a :class:`~harness.mechanisms.base.Mechanism`
from it, so every study of the harness that needs no designed controller runs on it.

What the declaration chooses (stated in every run's summary and report):

* The state table: the derived coordinates (independent first, as the derivation chose
  them or ``--independent`` named them), their rates, the DC motors' currents and the
  activations of actuators with dynamics (``act_NAME``). Each
  coordinate is its joint's qpos; joints outside the mechanism (a free object left out)
  stay at the reference configuration.
* Initial states: the reference configuration (the keyframe ``--key NAME``, or qpos0),
  at rest, plus a region over the independent coordinates and rates
  (``--region NAME=HALFWIDTH,..``: `region`). Default: +-0.1 rad (hinge) or +-0.01 m (slide),
  cut to 90 % of the way to the joint's limit on each side, and +-0.2 rad/s or
  +-0.02 m/s for the rates.
* Inputs: the actuators' controls held at ``--ctrl NAME=V,..`` (`ctrl`; zero
  otherwise), clamped to ``ctrlrange`` as MuJoCo clamps them.
* Actuator states: a DC motor's current and an activation (dyntype integrator, filter,
  filterexact) are their actuator's ``act``; an activation starts at the reference's
  (the keyframe's ``key_act``, 0 at qpos0), a current at 0. An activation with
  ``actrange`` is held in range by the exact model (a projected ODE whose switches its
  steps locate, :mod:`reduced_model.projection`); case_health.csv gives per case and
  model the first sample at which an activation sat at a bound (``act_range_at``,
  ``act_range_actuator``). MuJoCo's nominal order on a model with a filterexact
  activation or an actearly actuator state (an activation; a DC motor's current, which
  MuJoCo makes actearly) is 1 whatever the integrator (``PlantSpec.order_cap``), and on a
  case from its first sample with an activation at its actrange on (per case:
  ``harness.pipeline.outcomes.first_order_from``). With RK4: filterexact's exact update takes RK4's averaged
  act_dot in place of the filter's own; actearly's force uses act + dt act_dot, an
  O(dt) change of the force; a clamped act is clamped after the step only, so while it
  sits at its bound RK4's inner stages see it O(dt) beyond. Measured on one slide (no
  constraint, MuJoCo 4.2): a filtered servo's error against the closed form halves with
  each halving of dt from 10 ms to 1.25 ms (orders 0.998-1.000 for filterexact, and for
  filter or filterexact with actearly), where filter without actearly converges at
  order 4.00; an integrator (intvelocity) sitting at its actrange self-converges at
  order 1.00-1.03, without a range at 4.0. The actrange cap is per case: before its
  first sample at the range a case keeps the integrator's order.
* Two MuJoCo setups. ``accurate`` (the model ``mujoco``): RK4 at an eighth of the
  file's timestep, every equality's solref time constant tied to ``SOLREF_STEPS``
  timesteps (its softness vanishes as dt -> 0, O(dt^2)), every limit's solref and
  solimp likewise, solimp
  (0.9999, 0.9999, 0.001, 0.5, 2), Newton's solver at tolerance 1e-12 with at least
  50 iterations. ``file`` (the model ``mujoco_file``): the file's own timestep,
  integrator, solref/solimp and solver, at that timestep and three halvings of it (the
  work-precision line at the file's solref).
* Joint and tendon limits: unilateral constraints of the exact model
  (:func:`exact_limits`, :mod:`reduced_model.unilateral`: located impacts, plastic
  impact law, contact while the multiplier is compressive), at ``range`` moved inward by
  ``margin`` (where MuJoCo's limit pushes to); the accurate setup ties each limit's
  ``solref`` to ``SOLREF_STEPS`` timesteps and sets the tight solimp, as the
  equalities'; the file setup keeps the file's. A limit no longer ends a case.
* Joint and tendon ``frictionloss``: dry friction of the exact model
  (:func:`exact_friction`, :mod:`reduced_model.dry_friction`: sliding at the bound, stuck
  as a held row while a set of friction forces within the bounds holds it, slip by maximal
  dissipation; located stick/slip events, which the verdict treats as the limits' events);
  the accurate setup ties each ``solreffriction`` to ``SOLREF_STEPS`` timesteps (damping
  ratio 1) with the tight solimp, as the equalities'; the file setup keeps the file's.
* Watched per case, at every check (each file timestep), on every model alike: a contact
  between a mechanism geom and another (``contact:GEOM1/GEOM2``, by MuJoCo's own collision
  detection on the run's configuration), and condition (3).
* Force clamps end no case: an actuator's ``forcerange`` and a joint's or tendon's
  ``actuatorfrcrange`` clamp the exact model's forces as MuJoCo clamps them
  (:mod:`reduced_model.mjcf.actuators`), so every model runs on through them. Which is
  active is evaluated at the samples (``ModelSpec.clamps``: the unclamped value outside
  its range), for case_health.csv's ``clamped_time``, ``clamp_crossings`` and
  ``clamped_by`` and a warning. The error estimates account for the kink: the exact model
  locates each crossing in its integration (:func:`reduced_model.integrators.
  located_step`: RK4/ETDRK4 keep order 4 through it), and from a case's first clamp
  switch on, the verdict takes MuJoCo's first-order estimate
  (:func:`harness.pipeline.outcomes.kink_error`: MuJoCo clamps inside its step, and at the
  kink its error does not scale with the nominal order).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Mapping

import numpy as np

from reduced_model.constrained_system import ConstraintConditionError
from reduced_model.control import HeldInputs
from reduced_model.errors import ArgumentError
from reduced_model.mjcf import IndependentChoiceError, UnsupportedModelError, derive_mjcf
from reduced_model.parameters import ParameterSet

from .base import (NOMINAL_ORDER, Mechanism, ModelSpec, OutputHints, PlantSetup, PlantSpec,
                   RegionAxis, Role, StateVariable, SweepDefaults, travels_by)

__all__ = ["mjcf_mechanism", "MjcfParameters", "MjcfError", "SOLREF_STEPS", "exact_limits",
           "exact_friction", "LIMIT_DAMPRATIO",
           "DEFAULT_HALF_WIDTHS", "IMPORT_OPTIONS"]

#: The accurate setup's solref time constant, in timesteps. 2 is the smallest refsafe
#: allows; there RK4 meets the constraint's own fast mode at h/tau = 1/2 and leaves an
#: O(dt) velocity error (the five-bar needed 4 or more), so the import takes 4.
SOLREF_STEPS = 4.0
#: The accurate setup's damping ratio of the limits' solref (time constant SOLREF_STEPS
#: dt). A unilateral spring-damper lets go when its force would turn adhesive, while the
#: body still moves out: MuJoCo's soft limit is an impact with a restitution that does
#: not vanish as dt -> 0, e^-2 = 0.135 in the linear regime at damping ratio 1 and about
#: 1/(4 zeta^2) at a large zeta (measured on a hinge at 1 rad/s, solref (4 dt, zeta),
#: dt = 2.5e-4, 1.25e-4: zeta 1: 0.147, 0.124; zeta 10: 2.6e-3, 2.2e-3; zeta 30: 3.0e-4,
#: 2.5e-4). The exact model's impact is plastic: 30 leaves a rebound of 3e-4 of the
#: impact's velocity, the remaining model difference, stated in the report. The price:
#: MuJoCo's limit stiffness goes as 1/(tau^2 zeta^2), so 30 divides it by 900 against
#: the default ratio 1, and a penetration creeps out over ~2 zeta^2 tau = 1800 tau (the
#: slow mode) instead of rebounding (test_mjcf_validate's hinge at ratios 1 and 30).
LIMIT_DAMPRATIO = 30.0
#: The accurate setup's timestep as a fraction of the file's.
ACCURATE_FRACTION = 8
#: Default region half-widths: (coordinate, rate) per joint kind.
DEFAULT_HALF_WIDTHS = {"hinge": (0.1, 0.2), "slide": (0.01, 0.02)}
#: Default sweep: duration (s) and the sample period in file timesteps.
DEFAULT_DURATION = 1.0
SAMPLE_FILE_STEPS = 10
#: Tight solimp and solver of the accurate setup (the notes' settings that keep a loop
#: closed to dt^2).
ACCURATE_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


#: The import's options, as :func:`mjcf_mechanism` names them (and the command line,
#: with ``--`` and ``-`` for ``_``: ``--rank-tol``).
IMPORT_OPTIONS = ("mjcf", "key", "independent", "ctrl", "region", "rank_tol")


class MjcfError(ArgumentError):
    """A file, option or model the import cannot take; ``argument`` names the option at
    fault (one of :data:`IMPORT_OPTIONS`)."""

    default_argument = "mjcf"


@dataclass(frozen=True)
class MjcfParameters(ParameterSet):
    """An imported file's parameters are its own numbers (masses, lengths, gains, ... as
    the derivation reads them): this set has no field to change. Edit the file."""


def _named(values: Mapping[str, float] | None, argument: str, allowed) -> dict[str, float]:
    """`values` by name, every name in `allowed` (MjcfError naming `argument` otherwise)."""
    allowed = list(allowed)
    out = dict(values or {})
    for name in out:
        if name not in allowed:
            raise MjcfError(f"{name}={out[name]!r}: expected NAME=VALUE with NAME one of "
                            f"{', '.join(allowed) or '(none)'}", argument=argument)
    return out


def _name_of(path: Path) -> str:
    return "mjcf-" + (re.sub(r"[^A-Za-z0-9_]+", "_", path.stem).strip("_") or "model")


def mjcf_mechanism(path: str | Path, *, key: str | None = None,
                   independent: tuple[str, ...] | None = None,
                   ctrl: Mapping[str, float] | None = None,
                   region: Mapping[str, float] | None = None,
                   rank_tol: float | None = None) -> Mechanism:
    """The mechanism of the MJCF at `path` (cached per file and options; a file changed on
    disk is read again). `key`: the keyframe of the reference configuration (None: qpos0);
    `independent`: joint names of the independent coordinates (None: chosen by pivoted QR
    so that condition (3) holds there); `ctrl`: actuator name -> its held control;
    `region`: independent coordinate or rate name -> the half-width of its axis;
    `rank_tol`: the relative pivot below which a constraint row counts as a combination
    of the others at the reference (None: round-off, max(rows, columns) eps; a file
    whose loops close only to its printed digits needs more: the refusal says how much)."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise MjcfError(f"{str(path)!r}: no such file", argument="mjcf")
    if rank_tol is not None and not 0 < rank_tol < 1:
        raise MjcfError(f"{rank_tol!r}: the rank tolerance is relative, in (0, 1)",
                        argument="rank_tol")
    p = p.resolve()
    stamp = p.stat().st_mtime_ns
    return _cached(str(p), stamp, key, tuple(independent) if independent else None,
                   tuple(sorted((ctrl or {}).items())), tuple(sorted((region or {}).items())),
                   None if rank_tol is None else float(rank_tol))


@lru_cache(maxsize=8)
def _cached(path: str, stamp: int, key, independent, ctrl: tuple, region: tuple,
            rank_tol: float | None = None) -> Mechanism:
    try:
        dm = derive_mjcf(path, reference=key, independent=independent, rank_tol=rank_tol)
    except IndependentChoiceError as exc:
        raise MjcfError(" ".join(str(exc).split()), argument="independent") from None
    except (UnsupportedModelError, ConstraintConditionError) as exc:
        raise MjcfError(f"{path!r}: {' '.join(str(exc).split())}", argument="mjcf") from None
    except ValueError as exc:
        text = " ".join(str(exc).split())
        blamed = {"reference": "key", "independent": "independent"}.get(
            getattr(exc, "argument", None))
        if blamed is not None:
            raise MjcfError(text, argument=blamed) from None
        raise MjcfError(f"{path!r}: {text}", argument="mjcf") from None
    mechanism = _declare(dm, Path(path), key, independent, dict(ctrl), dict(region))
    return travels_by(mechanism, _rebuilt, (path, key, independent, ctrl, region, rank_tol))


def _rebuilt(path, key, independent, ctrl, region, rank_tol=None) -> Mechanism:
    """In a worker process: the same mechanism, derived again (cheap; the generated code
    is cached on disk)."""
    return mjcf_mechanism(path, key=key, independent=independent, ctrl=dict(ctrl),
                          region=dict(region), rank_tol=rank_tol)


def _unit(kind: str) -> str:
    return "rad" if kind == "hinge" else "m"


def _state_table(dm):
    coords, rates = [], []
    for c in dm.coordinates:
        u = _unit(c.kind)
        coords.append(StateVariable(str(c.symbol), u, Role.COORDINATE, c.joint, c.independent,
                                    f"{c.kind} joint {c.joint!r}"))
        rates.append(StateVariable(str(c.velocity), f"{u}/s", Role.RATE, c.joint,
                                   c.independent, f"rate of {c.kind} joint {c.joint!r}"))
    acts = tuple(StateVariable(str(a.state), _state_unit(a), Role.ACTUATOR,
                               doc=_state_doc(a), actuator=a.name)
                 for a in dm.actuators if a.state is not None)
    return tuple(coords), tuple(rates), acts


def _state_unit(a) -> str:
    """An actuator state's unit: a current's A; an activation's is its control's (the
    file does not say which, so it is named by the dyntype)."""
    return "A" if a.current is not None else "act"


def _state_doc(a) -> str:
    if a.current is not None:
        return f"armature current of {a.name!r}"
    text = f"activation ({a.kind}) of {a.name!r}"
    if a.actrange is not None:
        text += f", held in actrange [{a.actrange[0]:g}, {a.actrange[1]:g}]"
    return text + (" (actearly in MuJoCo)" if a.actearly else "")


def _region(dm, half_widths: Mapping[str, float]) -> tuple[RegionAxis, ...]:
    """The default region (module docstring) with the given `half_widths` applied."""
    limits = {lim.name: lim for lim in dm.limits if lim.kind == "joint"}
    axes, names = [], []
    for c in dm.coordinates:
        if c.independent:
            names.append(str(c.symbol))
    names += [str(c.velocity) for c in dm.coordinates if c.independent]
    given = _named(half_widths, "region", names)
    for name, hw in given.items():
        if not hw >= 0:
            raise MjcfError(f"{name}={hw!r}: a half-width must be >= 0", argument="region")
    for c in dm.coordinates:
        if not c.independent:
            continue
        hw, rate_hw = DEFAULT_HALF_WIDTHS.get(c.kind, (0.1, 0.2))
        name = str(c.symbol)
        if name in given:
            axes.append(RegionAxis(name, given[name]))
        else:
            lim = limits.get(c.joint)
            below, above = hw, hw
            if lim is not None:
                q0 = float(dm.reference.coordinates[list(dm.coordinates).index(c)])
                below = max(0.0, min(hw, 0.9 * (q0 - lim.range[0] - lim.margin)))
                above = max(0.0, min(hw, 0.9 * (lim.range[1] - lim.margin - q0)))
            axes.append(RegionAxis(name, above, below=None if below == above else below))
    for c in dm.coordinates:
        if c.independent:
            name = str(c.velocity)
            axes.append(RegionAxis(name, given.get(name,
                                                   DEFAULT_HALF_WIDTHS.get(c.kind, (0.1, 0.2))[1])))
    # An axis of zero width holds its variable at the reference: it is no axis.
    axes = [a for a in axes if a.half_width > 0 or a.low > 0]
    if not axes:
        raise MjcfError(f"{given!r}: every half-width is 0 (or the reference sits on every "
                        "joint limit): the region has no extent", argument="region")
    return tuple(axes)


class _Watch:
    """The per-case checks of an imported model (module docstring), on reported states."""

    def __init__(self, dm, path: Path, held: np.ndarray):
        import sympy as sp
        s = dm.system
        self.dm = dm
        self.nc = len(dm.coordinates)
        coords = [c.symbol for c in dm.coordinates]
        vels = [c.velocity for c in dm.coordinates]
        currents = list(s.actuator_states)
        values = dict(zip(s.parameters, dm.parameters))
        inputs = dict(zip(s.inputs, dm.clamp_inputs(held[None, :])[0] if len(held) else []))
        args = coords + vels + currents

        def compiled(expr):
            e = sp.sympify(expr).subs(values).subs(inputs)
            return sp.lambdify(args, e, "numpy")
        # Joint and tendon limits are the exact model's unilateral constraints
        # (exact_limits): they no longer end a case, and are not watched here.
        # The force clamps: every model applies them (the exact model as MuJoCo does), so
        # they end no case; `clamped` says which is active, for case_health.csv.
        # Their values take the parameters as arguments, evaluated at the run's
        # (`clamped`'s params: the model's parameter_vector, an imported file's numbers,
        # so the ranges are the file's too).
        def with_parameters(expr):
            return sp.lambdify(args + list(s.parameters), sp.sympify(expr).subs(inputs),
                               "numpy")
        self.forces = [(f"{f.kind}:{f.name}", with_parameters(f.value), *f.range)
                       for f in dm.force_limits if f.value is not None]
        self.parameter_vector = lambda params: dm.parameters
        self.contacts = None
        if dm.contacts.enabled and dm.contacts.candidate_pairs:
            import mujoco
            self.model = mujoco.MjModel.from_xml_path(str(path))
            self.data = mujoco.MjData(self.model)
            pairs = set()
            for a, b in dm.contacts.candidate_pairs:
                ia = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, a)
                ib = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, b)
                pairs.add((min(ia, ib), max(ia, ib)))
            self.contacts = pairs

    def __call__(self, params, z: np.ndarray) -> np.ndarray:
        z = np.real(np.asarray(z))
        n = self.nc
        reason = np.full(z.shape[0], "", dtype=object)
        if self.contacts:
            import mujoco
            qpos, _ = self.dm.to_mujoco(z[:, :n])
            m, d = self.model, self.data
            for k in np.flatnonzero(reason == ""):
                d.qpos[:] = qpos[k]
                mujoco.mj_kinematics(m, d)
                mujoco.mj_collision(m, d)
                for c in d.contact[:d.ncon]:
                    g = (min(c.geom1, c.geom2), max(c.geom1, c.geom2))
                    if g in self.contacts and c.dist < c.includemargin:
                        reason[k] = (f"contact:{m.geom(g[0]).name or g[0]}/"
                                     f"{m.geom(g[1]).name or g[1]}")
                        break
        return reason


    def clamped(self, params, z: np.ndarray) -> np.ndarray:
        """Which force clamp (``self.forces``' order) is active at each of the reported
        states `z` (batch x columns; a complex-step trajectory's real part): the unclamped
        value at the run's parameters `params` outside its range."""
        z = np.real(np.asarray(z))
        cols = [z[:, k] for k in range(z.shape[1])]
        p = [float(x) for x in np.real(np.asarray(self.parameter_vector(params)))]
        out = np.zeros((z.shape[0], len(self.forces)), dtype=bool)
        for k, (_, fn, lo, hi) in enumerate(self.forces):
            value = np.broadcast_to(np.asarray(fn(*cols, *p), dtype=float), (z.shape[0],))
            out[:, k] = (value < lo) | (value > hi)
        return out


def _mujoco_state(dm, na: int):
    # Every actuator state (a DC motor's current, an activation) is its actuator's act.
    currents = [(k, a.name) for k, a in enumerate(a for a in dm.actuators
                                                   if a.state is not None)]

    def state(params, model, z):
        import mujoco
        z = np.atleast_2d(np.asarray(z, dtype=float))
        nc = len(dm.coordinates)
        qpos, qvel = dm.to_mujoco(z[:, :nc], z[:, nc:2 * nc])
        act = np.zeros((len(z), model.na))
        for k, name in currents:
            aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            act[:, model.actuator_actadr[aid]] = z[:, 2 * nc + k]
        return qpos, qvel, act
    return state


def _order_cap(dm) -> float | None:
    """1 when an activation is filterexact, or an actuator state (an activation, a DC
    motor's current) actearly, else None (module docstring). An actrange caps it per
    case only, from MuJoCo's first sample at the range on
    (harness.pipeline.outcomes.first_order_from)."""
    if any((a.kind == "filterexact" and a.activation is not None)
           or (a.actearly and a.state is not None) for a in dm.actuators):
        return 1.0
    return None


def exact_limits(dm) -> tuple:
    """The derived model's joint and tendon limits as the exact model's unilateral
    constraints. The exact limit sits at ``range`` moved inward by ``margin``: MuJoCo's
    limit row is active from distance ``margin`` on and its reference acceleration
    -b J v - k (r - margin) pushes toward ``r = margin`` (measured: a hinge pressed by
    gravity onto range 0.7 with margin 0.05 rests at 0.65 at the accurate settings,
    tests/test_mjcf_validate.py), so with a stiff solref MuJoCo's limit is a hard one at
    ``range -+ margin``."""
    from reduced_model.unilateral import UnilateralLimit
    for lim in dm.limits:
        lo, hi = lim.range[0] + lim.margin, lim.range[1] - lim.margin
        if np.isfinite(lo) and np.isfinite(hi) and lo >= hi:
            raise MjcfError(f"{lim.kind} {lim.name!r}: its range {lim.range[0]:g}..{lim.range[1]:g}"
                            f" less its margin {lim.margin:g} on each side leaves no room "
                            f"({lo:g} >= {hi:g}): MuJoCo's limit rows would push from both "
                            "sides at once", argument="mjcf")
    return tuple(UnilateralLimit(lim.kind, lim.name, lim.value, lim.range[0] + lim.margin,
                                 lim.range[1] - lim.margin) for lim in dm.limits)


def exact_friction(dm) -> tuple:
    """The derived model's joint and tendon ``frictionloss`` as the exact model's dry
    friction rows (:mod:`reduced_model.dry_friction`): the bound on the joint's or the
    tendon's friction force, as MuJoCo's friction-loss row bounds its force."""
    from reduced_model.dry_friction import FrictionRow
    return tuple(FrictionRow(f.kind, f.name, f.value, f.bound) for f in dm.frictions)


def _accurate(spec, timestep: float) -> None:
    """The accurate setup's edits (module docstring); the equalities' solref is tied by
    the plant, the limits' here, to the same SOLREF_STEPS timesteps."""
    import mujoco
    for eq in spec.equalities:
        eq.solimp = list(ACCURATE_SOLIMP)
    # The limits as the equalities: a solref time constant of SOLREF_STEPS timesteps and
    # the tight solimp, so that MuJoCo's soft limit tends to a hard one as dt -> 0; its
    # damping ratio LIMIT_DAMPRATIO (not 1) so that the impact it tends to is plastic, as
    # the exact model's, to a restitution of 3e-4 (LIMIT_DAMPRATIO's comment).
    for element in list(spec.joints) + list(spec.tendons):
        element.solref_limit = [SOLREF_STEPS * timestep, LIMIT_DAMPRATIO]
        element.solimp_limit = list(ACCURATE_SOLIMP)
        # The friction-loss rows as the equalities: MuJoCo's stuck phase is a soft
        # velocity constraint that creeps at the rate its solref/solimp allow; tied to
        # the timestep with solimp near 1 it tends to the exact lock as dt -> 0.
        element.solref_friction = [SOLREF_STEPS * timestep, 1.0]
        element.solimp_friction = list(ACCURATE_SOLIMP)
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.tolerance = 1e-12
    spec.option.iterations = max(50, int(spec.option.iterations))


def _declare(dm, path: Path, key, independent, ctrl: Mapping[str, float],
             region: Mapping[str, float]) -> Mechanism:
    s = dm.system
    coords, rates, acts = _state_table(dm)
    actuator_names = [a.name for a in dm.actuators]
    held_by_name = _named(ctrl, "ctrl", actuator_names)
    held = np.array([held_by_name.get(a, 0.0) for a in actuator_names])
    clamped = dm.clamp_inputs(held[None, :])[0] if len(held) else held
    ranges = [a.ctrlrange if a.ctrlrange is not None else (-np.inf, np.inf)
              for a in dm.actuators]
    warnings = tuple(
        f"control {a}={v:g} is beyond its ctrlrange [{lo:g}, {hi:g}]: held at {c:g}, as "
        "MuJoCo clamps ctrl (every model runs the clamped value; the cases count as "
        "saturated)"
        for a, v, c, (lo, hi) in zip(actuator_names, held, clamped, ranges) if v != c)
    settings = dm.settings
    file_dt = float(settings.timestep)
    integrator = settings.integrator.removeprefix("mjINT_").lower()
    if integrator not in NOMINAL_ORDER:
        raise MjcfError(f"{str(path)!r}: integrator {integrator!r} is not one the harness runs "
                        f"({', '.join(NOMINAL_ORDER)})", argument="mjcf")
    dt = file_dt / ACCURATE_FRACTION
    sample = SAMPLE_FILE_STEPS * file_dt
    needs_callback = any(a.kind == "harness-dcmotor" for a in dm.actuators)
    limits_text = (f", every limit's solref = ({SOLREF_STEPS:g} dt, {LIMIT_DAMPRATIO:g}) "
                   "(plastic to a restitution of 3e-4: the limit's stiffness / 900 against "
                   "ratio 1, its penetration creeping out over ~1800 tau)" if dm.limits else "")
    if getattr(dm, "frictions", ()):
        limits_text += f", every friction loss's solreffriction = ({SOLREF_STEPS:g} dt, 1)"
    accurate_settings = (f"every equality's solref = ({SOLREF_STEPS:g} dt, 1){limits_text}, "
                         f"solimp = {ACCURATE_SOLIMP}, Newton's solver at tolerance 1e-12")
    accurate = PlantSetup(
        "accurate", "rk4", dt, dt,
        f"RK4 at dt = file timestep / {ACCURATE_FRACTION} = {dt:g} s (and its halvings), "
        + accurate_settings, settings=accurate_settings)
    file_plant = PlantSetup(
        "file", integrator, file_dt, dt,
        f"the file's own: {integrator.upper()} at dt = {file_dt:g} s, its solref/solimp and "
        f"{settings.solver.removeprefix('mjSOL_')} solver (tolerance {settings.tolerance:g}, "
        f"{settings.iterations} iterations)", tie_solref=False)
    law = None
    if len(actuator_names):
        # The controls held over the file's timestep: every model is checked for limits,
        # contacts and forcerange at that period (MuJoCo at its own steps in between).
        # A control clamped to its range holds its input at that limit (a saturated
        # input, counted so); the others have no limit to meet.
        cut = np.asarray(held) != np.asarray(clamped)
        held_law = HeldInputs(np.asarray(clamped, dtype=float), file_dt,
                              lo=np.where(cut, [r[0] for r in ranges], -np.inf),
                              hi=np.where(cut, [r[1] for r in ranges], np.inf))

        def controller(params, _law=held_law):
            return _law
        law = controller
    q_ref = np.asarray(dm.reference.coordinates, dtype=float)
    # The actuator states start at the reference's: an activation at the keyframe's act
    # (0 at qpos0), a current at 0.
    act_ref = (np.zeros(len(acts)) if dm.reference.actuator_states is None
               else np.asarray(dm.reference.actuator_states, dtype=float))
    # An act outside its actrange (a keyframe's): MuJoCo clamps it at its first step's
    # end (that step's force takes it unclamped, an O(dt) difference); every model
    # starts at the clamped value.
    ranged = [(k, a) for k, a in enumerate(a for a in dm.actuators if a.state is not None)
              if a.actrange is not None]
    outside = [(k, a, act_ref[k]) for k, a in ranged
               if not a.actrange[0] <= act_ref[k] <= a.actrange[1]]
    if outside:
        act_ref = act_ref.copy()
        for k, a, v in outside:
            act_ref[k] = min(max(v, a.actrange[0]), a.actrange[1])
        warnings += tuple(
            f"act of {a.name}={v:g} at the reference is beyond its actrange "
            f"[{a.actrange[0]:g}, {a.actrange[1]:g}]: started at {act_ref[k]:g}, as MuJoCo "
            "clamps act (after its first step)" for k, a, v in outside)
    watch = _Watch(dm, path, np.asarray(clamped, dtype=float))
    has_watch = bool(watch.contacts)

    def spec_of(params):
        import mujoco
        return mujoco.MjSpec.from_file(str(path))

    independent_coords = [v.name for v in coords if v.independent]
    held_text = ", ".join(f"{a}={v:g}" for a, v in zip(actuator_names, clamped)) or "none"
    notes = (f"imported from {path.name}: reference {dm.reference.name!r}; independent "
             f"coordinates {', '.join(dm.independent)} ({dm.independent_choice}; condition "
             f"(3) sigma_min/sigma_max = {dm.condition:.3g}); controls held at {held_text}"
             + "".join(f"; dropped row {d.row.label} of {d.row.kind} {d.row.equality!r} "
                       f"({d.reason})" for d in dm.dropped_rows)
             + "".join(f"; excluded {e}" for e in dm.excluded)
             + "".join(f"; clamps the {f.kind} force of {f.name!r} to [{f.range[0]:g}, "
                       f"{f.range[1]:g}] as MuJoCo does" for f in dm.force_limits
                       if f.value is not None))
    model = ModelSpec(
        parameters=MjcfParameters, presets={"file": MjcfParameters()}, default_preset="file",
        provenance={"file": f"the numbers of {path}"},
        system=lambda: s, parameter_vector=lambda params: dm.parameters,
        coordinates=coords, rates=rates, actuator_states=acts,
        nominal=lambda params: (q_ref, np.zeros(len(q_ref)), act_ref),
        failure=watch if has_watch else None,
        rank_tolerance=max(1e-9, float(dm.rank_tolerance)),
        constraint_scale=dm.row_scale or None,
        limits=(lambda params, _limits=exact_limits(dm): _limits) if dm.limits else None,
        clamps=watch.clamped if watch.forces else None,
        clamp_names=tuple(label for label, *_ in watch.forces),
        friction=((lambda params, _friction=exact_friction(dm): _friction)
                  if getattr(dm, "frictions", ()) else None))
    plant = PlantSpec(
        mjcf_spec=spec_of, setups=(accurate,), file_setup=file_plant, accurate_spec=_accurate,
        actuators=tuple(actuator_names), mujoco_state=_mujoco_state(dm, len(acts)),
        solref_steps=SOLREF_STEPS, check_every="period", user_dynamics=needs_callback,
        outside_model=("contact",),
        order_cap=_order_cap(dm))
    defaults = SweepDefaults(
        region=_region(dm, region), compared={v.name: 1e-9 for v in coords},
        rank_by=independent_coords[0] if independent_coords else None,
        duration=DEFAULT_DURATION, sample_period=sample, cases=32)
    return Mechanism(
        name=_name_of(path), title=f"{path.name}: imported MJCF, n = {s.n}, m = {s.m}",
        model=model, plant=plant, defaults=defaults,
        hints=OutputHints(log_root="mechanism", notes=notes, source=str(path),
                          reference=dm.reference.name, warnings=warnings),
        controller=law)
