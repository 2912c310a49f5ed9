"""The engine's runs of any :class:`~harness.mechanisms.base.Mechanism`.

* :func:`assemble`: initial states on the constraint manifold F(q) = 0: the
  dependent coordinates by Newton's method on the engine's constraint Jacobian from
  the mechanism's branch of assembly (its closed form, or the nominal state), the
  dependent rates from (7), qdot_d = B qdot_i; :func:`start_of` the one path from
  initial values to a run's start: assembled, reported, checked.
* :func:`simulate_reduced`: the redundant (Shulgin) or multiplier form, or a variant
  model, under a zero-order-hold law (or with the inputs held), classical RK4 or
  ETDRK4 at a fixed step (the compiled kernels when numba is there).
* :func:`constraint_measures`, :class:`HealthCheck`: what every model's run is
  watched for: |F(q)|, condition (3) (sigma_min/sigma_max of dF/dq_dependent), the
  mechanism's failure check.

MuJoCo's runs are :mod:`harness.plant`'s. Every run returns
:class:`~harness.trajectories.Trajectories` with every coordinate, every rate and
every actuator state (``Mechanism.state_names``), so the models compare column by
column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reduced_model.errors import ArgumentError
from reduced_model.integrators import steps_per
from reduced_model.numeric import NumericModel
from reduced_model.simulation import FormRunner

from .equilibrium import rest_point
from .forms import FORMS, columns_of, numeric_model, runner
from .mechanisms.base import Mechanism, MechanismError
from .outcome import Outcome
from .perturb import parameter_changes
from .trajectories import Trajectories

__all__ = ["assemble", "start_of", "Start", "simulate_reduced", "StateError", "HealthCheck",
           "constraint_measures", "drift_tolerance", "conditioning", "nominal",
           "checked_inputs", "parameter_directions", "sensitivities", "start_shift",
           "event_array"]


class StateError(ArgumentError):
    """An initial state that cannot be assembled on the constraints."""

    default_argument = "initial_state"


def assemble(mechanism: Mechanism, params, q_independent, rates_independent, actuators=None,
             *, model: str = "redundant", tol: float = 1e-14,
             iterations: int = 60) -> np.ndarray:
    """Redundant-form states (batch x (2n+m+k)) of `model` from the independent
    coordinates and rates (batch x n each) and the actuator states (batch x k; default
    the nominal state's). The dependent coordinates come from the branch of assembly
    (the variant's or the mechanism's closed form, else the nominal state's), refined by
    Newton's method on F(q) = 0 unless the branch is exact."""
    nm = numeric_model(mechanism, model)
    s = nm.system
    n, m = s.n, s.m
    p = mechanism.model.parameter_vector(params)
    qi = np.atleast_2d(np.asarray(q_independent, dtype=float))
    vi = np.atleast_2d(np.asarray(rates_independent, dtype=float))
    batch = qi.shape[0]
    variant = mechanism.model.variants.get(model)
    branch = (variant.assembly if variant is not None and variant.assembly
              else mechanism.model.assembly)
    refine = variant.refine if variant is not None and variant.assembly else True
    if branch is not None:
        guess = np.atleast_2d(np.asarray(branch(params, qi), dtype=float)).reshape(batch, m)
    else:
        q0, _, _ = nominal(mechanism, params)
        guess = np.broadcast_to(q0[n:], (batch, m))
    if actuators is None:
        _, _, x0 = nominal(mechanism, params)
        x = np.broadcast_to(x0, (batch, len(x0)))
    else:
        x = np.atleast_2d(np.asarray(actuators, dtype=float))
    q = np.concatenate([qi, np.array(guess, dtype=float)], axis=1)
    with np.errstate(invalid="ignore"):
        if refine:
            q, F = nm.close_constraints(q, p, tol=tol, iterations=iterations)
        else:
            F = np.abs(nm.constraints(q, p)).max(axis=1) if m else np.zeros(batch)
    bad = np.flatnonzero(~np.isfinite(F) | (F > 1e-10))
    if bad.size:
        k = int(bad[0])
        raise StateError(f"{mechanism.name}: the constraints cannot be closed at "
                         + ", ".join(f"{c.name}={float(v)!r}" for c, v in
                                     zip(mechanism.coordinates, qi[k]))
                         + f" (residual {F[k]:.3g} after Newton's method)")
    return np.concatenate([q, vi, x], axis=1)


@dataclass(frozen=True)
class Start:
    """Where a batch of runs of one model starts: its redundant-form states (batch x
    (2n+m+k)), their reported columns (batch x state_names), and per row '' or the
    reason the start already fails the mechanism's health check."""

    z0: np.ndarray
    reported: np.ndarray
    failure: np.ndarray


def start_of(mechanism: Mechanism, params, x: np.ndarray, *, model: str = "redundant") -> Start:
    """The start of `model` from absolute initial values `x` (rows x
    ``Mechanism.independent_names``): assembled on the constraints (StateError naming the
    first row that cannot be), reported, and checked."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = mechanism.n_independent
    z0 = assemble(mechanism, params, x[:, :n], x[:, n:2 * n], x[:, 2 * n:], model=model)
    reported = columns_of(numeric_model(mechanism, model), z0[:, None, :],
                          mechanism.model.parameter_vector(params), False)[:, 0]
    return Start(z0, reported, HealthCheck(mechanism, params)(reported))


def conditioning(nm: NumericModel, q: np.ndarray, p) -> np.ndarray:
    """Condition (3) per row of coordinates q: sigma_min/sigma_max of dF/dq_dependent
    (for one constraint, whose 1 x 1 matrix is singular only at 0, |dF/dq_d| / |dF/dq|:
    how far the constraint's gradient is from being blind to the dependent coordinate).
    1 when there are no constraints."""
    s = nm.system
    if not s.m:
        return np.ones(q.shape[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        J = nm.constraint_jacobian(q, p)
        if s.m == 1:
            return np.abs(J[:, 0, s.n]) / np.linalg.norm(J[:, 0, :], axis=1)
        ok = np.all(np.isfinite(J), axis=(1, 2))
        out = np.full(q.shape[0], np.nan)
        if ok.any():
            sv = np.linalg.svd(J[ok][:, :, s.n:], compute_uv=False)
            out[ok] = sv[:, -1] / sv[:, 0]
        return out


def constraint_measures(mechanism: Mechanism, params, Z: np.ndarray, model: str = "redundant"):
    """(|F(q)| max per sample, condition (3) per sample) of reported trajectories Z
    (batch x nsample x states), on `model`'s constraints."""
    nm = numeric_model(mechanism, model)
    p = mechanism.model.parameter_vector(params)
    nc = len(nm.system.coordinates)
    q = Z[..., :nc].reshape(-1, nc)
    residual_fn = mechanism.model.residual
    with np.errstate(invalid="ignore"):
        if residual_fn is not None and model in FORMS:
            F = np.asarray(residual_fn(params, q), dtype=float).reshape(len(q), -1)
        else:
            F = nm.constraints(q, p)
        residual = (np.abs(F).max(axis=1) if F.shape[1] else np.zeros(len(q)))
    return (residual.reshape(Z.shape[:-1]), conditioning(nm, q, p).reshape(Z.shape[:-1]))


def drift_tolerance(mechanism: Mechanism, params, q: np.ndarray) -> float:
    """The |F(q)| beyond which a reduced run has drifted off its constraints: the
    declaration's, else 1e-8 times the largest |F_q| at the coordinates `q` (batch rows:
    a run's start), a drift of about 1e-8 rad or m in the coordinates."""
    if mechanism.model.drift_tolerance is not None:
        return float(mechanism.model.drift_tolerance)
    nm = numeric_model(mechanism)
    with np.errstate(invalid="ignore"):
        J = nm.constraint_jacobian(np.atleast_2d(q), mechanism.model.parameter_vector(params))
    J = np.abs(J[np.isfinite(J)])
    return 1e-8 * float(J.max(initial=1.0))


def start_shift(mechanism: Mechanism, q_reference: np.ndarray, reported: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """How far the assembly moved each start (rows of reported states) from the reference
    coordinates `q_reference` with the start's independent offsets applied: per row the
    largest |change| of a dependent coordinate (in that coordinate's unit) and its name
    ('' for a mechanism without constraints)."""
    reported = np.atleast_2d(reported)
    n = mechanism.n_independent
    dependent = mechanism.coordinates[n:]
    rows = reported.shape[0]
    if not dependent:
        return np.zeros(rows), np.full(rows, "", dtype=object)
    d = np.abs(np.stack([reported[:, mechanism.column[v.name]] - q_reference[n + k]
                         for k, v in enumerate(dependent)], axis=1))
    worst = np.argmax(d, axis=1)
    return (d[np.arange(rows), worst],
            np.array([dependent[k].name for k in worst], dtype=object))


def nominal(mechanism: Mechanism, params, point=None):
    """(q, qdot, x) where runs start from: the equilibrium `point` of a controlled
    mechanism (its values by name; default the rest point of its default set point),
    else the declaration's nominal state."""
    if point is None and mechanism.model.nominal is None and mechanism.control is not None:
        point = rest_point(mechanism, params).values
    if point is None:
        return mechanism.nominal_state(params)
    names = [v.name for v in mechanism.coordinates]
    q = np.array([point[n] for n in names], dtype=float)
    x = np.array([point[v.name] for v in mechanism.actuator_states], dtype=float)
    return q, np.zeros(len(names)), x


class HealthCheck:
    """What a run is watched for, on reported states (batch x state_names): the
    mechanism's failure check, then condition (3) below ``singular_bound``. Returns ''
    or the reason per row."""

    def __init__(self, mechanism: Mechanism, params):
        self.mechanism = mechanism
        self.params = params
        self.nm = numeric_model(mechanism)
        self.p = mechanism.model.parameter_vector(params)
        self.nc = len(mechanism.coordinates)
        self.failure = mechanism.model.failure
        self.bound = mechanism.model.singular_bound if self.nm.system.m else 0.0

    def __call__(self, z: np.ndarray) -> np.ndarray:
        return self.with_conditioning(z, False)[0]

    def with_conditioning(self, z: np.ndarray, measure: bool = True):
        """(reason per row, condition (3) per row or None): one evaluation of condition
        (3) serves the check and a run's record of it (`measure`)."""
        reason = np.full(z.shape[0], "", dtype=object)
        if self.failure is not None:
            got = np.asarray(self.failure(self.params, z), dtype=object)
            if got.shape != (z.shape[0],):
                raise MechanismError(f"{self.mechanism.name}: the failure check returned shape "
                                 f"{got.shape}; expected ({z.shape[0]},)")
            reason = got.astype(object)
        cond = None
        if self.bound > 0 or measure:
            with np.errstate(invalid="ignore"):
                cond = conditioning(self.nm, z[:, :self.nc], self.p)
        if self.bound > 0:
            reason = np.where((reason == "") & (cond < self.bound),
                              Outcome.NEAR_SINGULAR.value, reason)
        return reason.astype(object), cond


def checked_inputs(u, n: int, nu: int, name: str) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if u.shape != (n, nu):
        raise MechanismError(f"{name}: the control law returned shape {u.shape}; expected "
                         f"{(n, nu)} (batch x inputs)")
    return u


def simulate_reduced(mechanism: Mechanism, model: str, params, z0: np.ndarray, *,
                     duration: float, sample_period: float, step: float, scheme: str = "rk4",
                     law=None, progress=None, drift: float | None = None,
                     event_probes: tuple = ()) -> Trajectories:
    """Integrate redundant-form states `z0` (batch x (2n+m+k)) of reduced model `model`
    ("redundant", "multipliers" or a variant) at `step` under `law` (None: inputs held
    at zero over sample periods). A run whose own |F(q)| exceeds `drift` (default
    :func:`drift_tolerance`) is marked ``drifted`` from that sample on. A mechanism with
    limits: each impact also records its rate change `event_probes` (delays, s) after it
    (the event tuple's 7th element, {delay: change}), what MuJoCo's jump measured that
    late is compared with."""
    run = runner(mechanism, model, params)
    nm, p = run.numeric, run.p
    multiplier_form = run.multiplier_form
    zi = run.internal_state(np.atleast_2d(np.asarray(z0, dtype=float)))
    period = law.control_period if law is not None else sample_period
    substeps = steps_per(period, step, outer_name="control_period" if law else "sample_period",
                         inner_name="step")
    nu = len(nm.system.inputs)

    def cols(z):
        return columns_of(nm, z[:, None, :], p, multiplier_form)[:, 0]
    # The reported columns of every case as the next period starts: the check fills
    # them for the cases that stepped and stay healthy; a case stopped by the check
    # keeps its columns from before the step (where the integrator freezes it). The
    # controller then reads them instead of computing the columns again.
    reported = [None, False]           # (batch x columns, fresh)
    if law is None:
        def controller(t, z):
            return np.zeros((z.shape[0], nu))
    else:
        def controller(t, z):
            if reported[1]:
                reported[1] = False
                c = reported[0]
            else:
                c = reported[0] = cols(z)
            return checked_inputs(law(t, c.copy()), z.shape[0], nu, mechanism.name)
    health = HealthCheck(mechanism, params)
    # The check watches the mechanism's constraints; the record of condition (3) is of
    # the model's own (the same for both forms, a variant's otherwise).
    own_constraints = health.nm is nm
    nc = len(mechanism.coordinates)
    # Condition (3) at every check, per case: the integrator hands the check the cases
    # still running, in order, and stops those it fails (or that went non-finite).
    checked = np.full(zi.shape[0], np.inf)
    running = [np.arange(zi.shape[0])]

    def health_columns(z):
        """(reported columns, reason per row, condition (3) per row) of finite form
        states: the mechanism's check, and the record of the model's own condition (3)
        (a variant's constraints)."""
        c = cols(z)
        reason, cond_now = health.with_conditioning(c)
        if not own_constraints:
            with np.errstate(invalid="ignore"):
                cond_now = conditioning(nm, c[:, :nc], p)
        return c, reason, cond_now

    def check(z):
        # Period by period: the integrator hands over the cases still running, in order.
        ids = running[0]
        reason = np.full(z.shape[0], "", dtype=object)
        ok = np.all(np.isfinite(z), axis=1)
        if ok.any():
            c, reason[ok], cond_now = health_columns(z[ok])
            checked[ids[ok]] = np.fmin(checked[ids[ok]], cond_now)
            if reported[0] is not None:
                keep = reason[ok] == ""
                reported[0][ids[ok][keep]] = c[keep]
                reported[1] = True
        running[0] = ids[ok & (reason == "")]
        return reason

    def health_of(z):
        # The same check, pure and row-wise, for runs in compiled stretches.
        return health_columns(z)[1:]

    res = run.simulate(zi, controller, duration=duration, control_period=period,
                       substeps=substeps, sample_period=sample_period, scheme=scheme,
                       check=check, progress=progress, law=law, health=health_of,
                       **({"probes": tuple(event_probes)} if event_probes else {}))
    if "checked_conditioning" in res.extra:
        checked = res.extra["checked_conditioning"]
    z = columns_of(nm, res.z, p, multiplier_form)
    residual, cond = constraint_measures(mechanism, params, z)
    own = residual if model in FORMS else constraint_measures(
        mechanism, params, z, model)[0]
    failure, failed_at = res.failure, res.failed_at
    tol = (drift_tolerance(mechanism, params, z[:, 0, :len(mechanism.coordinates)])
           if drift is None else drift)
    over = own > tol
    drifted = over.any(axis=1) & (failure == "")
    if drifted.any():
        first = np.argmax(over, axis=1)
        failure = failure.copy()
        failed_at = failed_at.copy()
        failure[drifted] = Outcome.DRIFTED.value
        failed_at[drifted] = res.t[first[drifted]]
    events = None
    if "events" in res.extra:
        # The exact model's penetration is its largest -g at a step's end (round-off).
        events = event_array([[(e.time, e.limit, e.side, e.kind, e.jump, float(pen),
                                dict(e.rates_after))
                               for e in case] for case, pen in
                              zip(res.extra["events"], res.extra["max_violation"])])
    return Trajectories(model=model, t=res.t, z=z, u=res.u, residual=residual,
                        failure=failure, failed_at=failed_at, conditioning=cond,
                        own_residual=own, steps=res.steps, checked_conditioning=checked,
                        events=events)


def event_array(per_case) -> np.ndarray:
    """A per-case object array of event tuples (:attr:`Trajectories.events`)."""
    out = np.empty(len(per_case), dtype=object)
    for k, case in enumerate(per_case):
        out[k] = tuple(case)
    return out


def parameter_directions(mechanism: Mechanism, params, names, rel: float = 1e-7
                         ) -> dict[str, np.ndarray]:
    """d(engine parameter vector)/d(eps) for each named parameter (or ``a+b`` group)
    scaled by 1 + eps: central differences of ``parameter_vector``, exact where it is
    linear in the parameter (every declaration here) and O(rel^2) otherwise."""
    out = {}
    for name in names:
        def at(f):
            return np.asarray(mechanism.model.parameter_vector(
                parameter_changes(name, f).apply(params)), dtype=float)
        out[name] = (at(1.0 + rel) - at(1.0 - rel)) / (2.0 * rel)
    return out


def sensitivities(mechanism: Mechanism, model: str, params, z0: np.ndarray,
                  directions: dict[str, np.ndarray], *, duration: float, sample_period: float,
                  step: float, scheme: str, law, initial: dict[str, np.ndarray] | None = None,
                  with_values: bool = False):
    """d(reported trajectory)/d(eps) of reduced model `model` (batch x nsample x states)
    for each direction (d(engine parameters)/d(eps), :func:`parameter_directions`), from
    redundant-form states `z0` assembled with `params`, under `law` with its gain held
    (the law is the one every model of a validate runs; the perturbed model does not
    redesign it). One complex-step run per direction (:mod:`reduced_model.sensitivity`):
    the derivative of the very discrete map :func:`simulate_reduced` integrates. The
    dependent coordinates of the start follow the parameters (they close F(q, p) = 0):
    one complex Newton step from the assembled state carries dq_d/deps = -F_qd^-1 F_eps.
    A case frozen at a failure keeps the sensitivity it had there.

    `initial` adds directions of the start itself: name -> d(z0)/d(eps) over the
    independent coordinates, rates and actuator states (a redundant-form vector; the
    dependent coordinates follow the constraints as above). They share one run, every
    direction a block of the batch, with the parameters real. With `with_values`, returns
    (sensitivities, the real run's reported trajectory Z): the complex run's real part is
    the real run to O(h^2), so a fit gets its residual from the same runs."""
    from reduced_model.sensitivity import COMPLEX_STEP, complex_law
    nm = numeric_model(mechanism, model)
    s = nm.system
    n, m = s.n, s.m
    p = np.asarray(mechanism.model.parameter_vector(params), dtype=float)
    z0 = np.atleast_2d(np.asarray(z0, dtype=float))
    period = law.control_period if law is not None else sample_period
    substeps = steps_per(period, step, outer_name="control_period", inner_name="step")
    nu = len(s.inputs)
    controller_c = complex_law(law) if law is not None else None
    health = HealthCheck(mechanism, params)
    multiplier_form = model == "multipliers"
    real_cols = lambda z: columns_of(nm, z[:, None, :], p, multiplier_form)[:, 0]  # noqa: E731

    def complex_run(pc, zc):
        if m:       # the dependent coordinates close F(q, p) = 0 to first order in h
            q = zc[:, :n + m]
            F = nm.constraints(q, pc)
            J = nm.constraint_jacobian(q.real, p)[:, :, n:]
            zc = zc.copy()
            zc[:, n:n + m] -= 1j * np.linalg.solve(J, F.imag[..., None])[..., 0]
        run = FormRunner(nm, pc, "multipliers" if multiplier_form else "redundant")
        zi = run.internal_state(zc)

        def cols(z):
            return columns_of(nm, z[:, None, :], pc, multiplier_form)[:, 0]
        if controller_c is None:
            def controller(t, z):
                return np.zeros((z.shape[0], nu), dtype=complex)
        else:
            def controller(t, z):
                return controller_c(t, cols(z))
        res = run.simulate(zi, controller, duration=duration, control_period=period,
                           substeps=substeps, sample_period=sample_period, scheme=scheme,
                           check=lambda z: health(real_cols(z)))
        return columns_of(nm, res.z, pc, multiplier_form)
    out = {}
    values = None
    for name, dp in directions.items():
        Z = complex_run(p + 1j * COMPLEX_STEP * np.asarray(dp, dtype=float), z0.astype(complex))
        out[name] = Z.imag / COMPLEX_STEP
        values = Z.real if values is None else values
    if initial:
        names = list(initial)
        batch = z0.shape[0]
        zc = np.concatenate([z0 + 1j * COMPLEX_STEP * np.asarray(initial[k], dtype=float)
                             for k in names]).astype(complex)
        Z = complex_run(p.astype(complex), zc)
        for j, name in enumerate(names):
            out[name] = Z[j * batch:(j + 1) * batch].imag / COMPLEX_STEP
        values = Z[:batch].real if values is None else values
    return (out, values) if with_values else out
