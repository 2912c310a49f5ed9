"""A controlled mechanism's closed loop: its LQR designed by the paper's method from the
declaration's :class:`~harness.mechanisms.base.ControlSpec`, and the laws every model
runs under (state feedback, or an observer's estimate from chosen sensors).

:func:`design` solves the equilibrium of the set point, the first approximation in the
spec's state order, the Aizerman-Gantmacher subsystem, its controllability and the LQR
gain (:func:`reduced_model.control.design_lqr`), once per parameter set, set point and
weights in a process. A mechanism with a law of its own (``Mechanism.controller``) gets
that law and nothing else: no design, no sensors, no observer.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

from reduced_model.control import StateFeedback, bryson_weights, design_lqr
from reduced_model.errors import ArgumentError
from reduced_model.estimation import SensorModel
from reduced_model.linear_design import LinearDesign
from reduced_model.observer import (EKFModel, ObserverController, ObserverDesign, SensorRows,
                                    UnobservableError, check_sensors, design_observer)

from .equilibrium import rest_point, resolved_setpoint
from .forms import columns_of, redundant_form, runner
from .mechanisms.base import Mechanism, MechanismError, SetpointError
from .runs import nominal

__all__ = ["Design", "DesignError", "design", "design_for", "law_for", "own_law",
           "observer_design", "observer_law", "sensor_rows", "check_observable",
           "closed_loop_roots_ok", "control_period_of", "zoh_spectral_radius"]


class DesignError(ArgumentError):
    """The controller cannot be designed: no equilibrium, bad weights, an unstable gain.
    ``argument`` names what is at fault: ``setpoint`` (the set-point options),
    ``weights`` or ``params``."""

    default_argument = "params"


@dataclass(frozen=True)
class Design:
    """A designed closed loop (picklable): the set point resolved, the equilibrium's
    values by name (coordinates, actuator states, inputs), the engine's
    :class:`~reduced_model.linear_design.LinearDesign`, the law, the controlled states'
    names and tolerances, and the weights."""

    setpoint: Mapping[str, Any]
    label: str
    point: Mapping[str, float]
    linear: LinearDesign
    law: StateFeedback
    controlled: tuple[str, ...]
    tolerances: np.ndarray
    state_order: tuple[str, ...]
    q_weights: np.ndarray
    r_weights: np.ndarray
    extra: dict = field(default_factory=dict)

    @property
    def inputs(self) -> np.ndarray:
        return self.law.u0


def control_period_of(mechanism: Mechanism, params, given: float | None = None
                      ) -> float | None:
    """The period the mechanism's law is held over: a designed controller's (`given`, else
    its spec's), or its own law's; None open loop (the runs then hold over a sample)."""
    if mechanism.control is not None:
        return float(given or mechanism.control.control_period)
    law = own_law(mechanism, params)
    return None if law is None else float(law.control_period)


@lru_cache(maxsize=8)
def own_law(mechanism: Mechanism, params):
    """A mechanism's own law (its controller hook), designed once per parameter set."""
    if mechanism.controller is None:
        return None
    law = mechanism.controller(params)
    period = getattr(law, "control_period", None)
    if not (isinstance(period, (int, float)) and period > 0):
        raise MechanismError(f"{mechanism.name}: the controller hook's law has control_period="
                             f"{period!r}; it must be a positive number of seconds")
    return law


def zoh_spectral_radius(design: LinearDesign, period: float) -> float:
    """Spectral radius of the controlled subsystem's loop under the gain sampled and held
    every `period` (the exact ZOH discretization): below 1 the sampled loop is stable."""
    from reduced_model.estimation import zoh_discretize
    trans = design.transformed
    Ad, Bd = zoh_discretize(trans.P, trans.Q, period)
    return float(np.max(np.abs(np.linalg.eigvals(Ad - Bd @ np.asarray(design.K)))))


def closed_loop_roots_ok(design: LinearDesign, m: int) -> bool:
    """Every closed-loop root but the m critical zeros of the AG variables in the open
    left half-plane (Kamenkov's theorem, as the paper uses it)."""
    lam = np.asarray(design.closed_loop_eigenvalues)
    if not np.all(np.isfinite(lam)):
        return False
    scale = max(1.0, float(np.max(np.abs(lam))))
    return int(np.sum(lam.real > -1e-9 * scale)) <= m


def design(mechanism: Mechanism, params, setpoint: Mapping[str, Any] | None = None,
           q=None, r=None, control_period: float | None = None, *, cached: bool = True
           ) -> Design:
    """The mechanism's LQR for `params`, set point (option values; missing ones at their
    defaults) and weights (None: Bryson's rule on the spec's tolerances), once per
    process for each (every set point spelled with or without its defaults is one);
    ``cached=False`` designs it again (what a benchmark times)."""
    if mechanism.control is None:
        raise DesignError(f"{mechanism.name} has no controller to design (no ControlSpec)",
                          argument="mechanism")
    try:
        key = resolved_setpoint(mechanism, params, setpoint)
    except SetpointError as exc:
        raise DesignError(str(exc), argument="setpoint") from None
    control_period = float(control_period or mechanism.control.control_period)
    qk = None if q is None else tuple(float(v) for v in np.atleast_1d(q))
    rk = None if r is None else tuple(float(v) for v in np.atleast_1d(r))
    make = _design if cached else _design.__wrapped__
    return make(mechanism, params, key, qk, rk, control_period)


@lru_cache(maxsize=16)
def _design(mechanism: Mechanism, params, setpoint: tuple, q, r, control_period) -> Design:
    spec = mechanism.control
    system = mechanism.system()
    pvec = mechanism.model.parameter_vector(params)
    try:
        rest = rest_point(mechanism, params, dict(setpoint))
    except SetpointError as exc:
        raise DesignError(str(exc), argument="setpoint") from None
    problem, values = rest.problem, rest.values
    limits = spec.limits(params)
    for name in mechanism.inputs:
        lo, hi = limits[name]
        if not lo <= values[name] <= hi:
            own = ", ".join(spec.controller_parameters)
            raise DesignError(f"{rest.label}: holding it needs {name}0={values[name]:.4g}, "
                              f"beyond its limits [{lo:g}, {hi:g}]"
                              + (f" (the parameters' {own})" if own else ""),
                              argument="setpoint")
    table = {str(s): s for s in system.coordinates + system.independent_velocities
             + tuple(system.actuator_states)}
    order = spec.state_order or tuple(table)
    controlled = tuple(n for n in order if table[n] not in system.dependent)
    tol = np.array([spec.tolerances[n] for n in controlled], dtype=float)
    q_w = bryson_weights(tol) if q is None else np.asarray(q, dtype=float)
    r_w = (bryson_weights([spec.input_tolerances[n] for n in mechanism.inputs]) if r is None
           else np.asarray(r, dtype=float))
    if r_w.shape == (1,) and len(mechanism.inputs) > 1:
        r_w = np.full(len(mechanism.inputs), r_w[0])
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            lin = design_lqr(system, pvec, rest.equilibrium, tuple(table[n] for n in order),
                             q_w, r_w, form=redundant_form(system))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"the LQR design failed for q={np.asarray(q_w).tolist()}, "
                          f"r={np.asarray(r_w).tolist()}: {' '.join(str(exc).split())}",
                          argument="weights") from None
    if not closed_loop_roots_ok(lin, system.m):
        lam = np.asarray(lin.closed_loop_eigenvalues)
        worst = lam[np.argsort(-lam.real)[:2]] if np.all(np.isfinite(lam)) else lam
        raise DesignError(f"the LQR gain for q={q_w.tolist()}, r={r_w.tolist()} does not "
                          "stabilize the first approximation (closed-loop eigenvalues "
                          f"{', '.join(f'{v:.3g}' for v in worst)}); choose other weights",
                          argument="weights")
    period = float(control_period or spec.control_period)
    radius = zoh_spectral_radius(lin, period)
    if radius >= 1.0:
        raise DesignError(f"the LQR gain for q={q_w.tolist()}, r={r_w.tolist()} stabilizes the "
                          "continuous first approximation but not the loop sampled and held "
                          f"every {period:g} s (spectral radius {radius:.3g} >= 1; fastest "
                          f"closed-loop pole "
                          f"{-np.min(np.real(lin.closed_loop_eigenvalues)):.4g} 1/s): soften "
                          "the weights or shorten the control period", argument="weights")
    columns = np.array([mechanism.column[n] for n in controlled])
    reference = np.array([values.get(n, 0.0) for n in controlled])
    law = StateFeedback(K=np.asarray(lin.K, dtype=float), columns=columns, reference=reference,
                        u0=np.array([values[n] for n in mechanism.inputs]),
                        lo=np.array([limits[n][0] for n in mechanism.inputs], dtype=float),
                        hi=np.array([limits[n][1] for n in mechanism.inputs], dtype=float),
                        control_period=period)
    return Design(setpoint=dict(problem.setpoint) or dict(setpoint), label=problem.label,
                  point=dict(values), linear=lin, law=law, controlled=controlled, tolerances=tol,
                  state_order=tuple(order), q_weights=q_w, r_weights=r_w,
                  extra={"zoh_spectral_radius": radius})


def design_for(mechanism: Mechanism, params, config) -> Design | None:
    """The design a sweep configuration asks for (None for an open-loop mechanism or one
    with a law of its own)."""
    if mechanism.control is None:
        return None
    return design(mechanism, params, config.setpoint, config.q, config.r,
                  config.control_period)


def law_for(mechanism: Mechanism, params, design_: Design | None):
    """The state-feedback law of a run: the design's, or the mechanism's own law."""
    if design_ is not None:
        return design_.law
    return own_law(mechanism, params)


def sensor_rows(mechanism: Mechanism, design_: Design) -> SensorRows:
    return SensorRows(design_.linear, mechanism.system(), design_.tolerances)


def check_observable(mechanism: Mechanism, design_: Design, sensors) -> None:
    """An ArgumentError blaming ``sensors`` when the design's controlled subsystem is not
    observable from `sensors`."""
    try:
        check_sensors(design_.linear, sensor_rows(mechanism, design_), tuple(sensors))
    except UnobservableError as exc:
        raise ArgumentError(str(exc), argument="sensors") from None


def observer_design(mechanism: Mechanism, design_: Design, sensor_model: SensorModel,
                    kind: str = "kalman") -> ObserverDesign:
    noise = mechanism.control.input_noise
    return design_observer(design_.linear, sensor_rows(mechanism, design_), sensor_model,
                           design_.law.control_period,
                           [noise.get(n, 1.0) for n in mechanism.inputs], kind)


def observer_law(mechanism: Mechanism, params, design_: Design, observer: ObserverDesign,
                 case_ids, duration: float) -> ObserverController:
    """The LQR on an observer's estimate for cases `case_ids` (their noise streams)."""
    sensors = observer.sensor_model.sensors
    cols = np.array([mechanism.column[s] for s in sensors])

    def readings(z):
        return np.asarray(z)[:, cols]
    point = design_.point
    z_eq = _reported_point(mechanism, params, point)
    ekf = None
    if observer.kind == "ekf":
        ekf = _ekf_model(mechanism, params, design_, cols)
    return ObserverController(design_.law, observer, readings, design_.law.reference,
                              readings(z_eq[None, :])[0], design_.law.u0, case_ids, duration,
                              ekf=ekf)


def _reported_point(mechanism: Mechanism, params, point) -> np.ndarray:
    q, qd, x = nominal(mechanism, params, point)
    return np.concatenate([q, qd, x])


def _ekf_model(mechanism: Mechanism, params, design_: Design, sensor_cols) -> EKFModel:
    """The nonlinear redundant model for the EKF: its runner, redundant states from the
    controlled estimate (Newton on the constraints from the equilibrium's dependent
    coordinates; NaN rows where they cannot be closed), the controlled columns in the
    redundant state, the sensors' readings of redundant states."""
    run = runner(mechanism, "redundant", params)
    nm, p = run.numeric, run.p
    s = nm.system
    names = [str(v) for v in nm.state_order]
    controlled_idx = np.array([names.index(n) for n in design_.controlled])
    ind = [names.index(str(q)) for q in s.independent]
    dep_guess = np.array([design_.point[str(q)] for q in s.dependent])

    def full(x):
        z = np.full((x.shape[0], len(names)), np.nan)
        z[:, controlled_idx] = x
        ok = np.all(np.isfinite(x), axis=1)
        if s.m and ok.any():
            q = np.column_stack([z[ok][:, ind], np.tile(dep_guess, (int(ok.sum()), 1))])
            with np.errstate(all="ignore"):
                q, F = nm.close_constraints(q, p)
            qd = np.where(np.isfinite(F)[:, None] & (F[:, None] <= 1e-8), q[:, s.n:], np.nan)
            rows = np.flatnonzero(ok)
            z[np.ix_(rows, [names.index(str(d)) for d in s.dependent])] = qd
        return z

    def readings(z):
        return columns_of(nm, z[:, None, :], p, False)[:, 0][:, sensor_cols]
    return EKFModel(runner=run, full=full, controlled=controlled_idx, readings=readings)
