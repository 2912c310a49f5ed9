r"""`harness fit`: a reduced model's parameters from recorded motion, with their uncertainty.

The model of the record (an output-error model): the reduced model `model` of the
mechanism, started from an unknown state s0 (its independent coordinates, rates and
actuator states), driven by the recorded inputs held over each sample period
(:class:`~harness.recorded.ReplayedInputs`), read at the sample times in the measured
columns c with independent Gaussian errors of standard deviation sigma_c:

.. math:: y_{c,k} = \hat y_c(t_k;\,\theta, s_0) + \sigma_c\,n_{c,k}.

The unknowns are each chosen parameter's relative change eps_j (theta_j = theta_j0 (1 +
eps_j), so that every column of the Jacobian is of the same kind) and s0. The weighted
least-squares problem is solved by Levenberg-Marquardt (Marquardt's diagonal scaling:
invariant to the units) on the forward sensitivities of :func:`harness.runs.
sensitivities`: one complex-step run per parameter and one for all of s0, which give the
real run as well. At the optimum the Fisher information is J^T J of the weighted
residuals; its inverse is the estimates' covariance (Cramér-Rao; the Gauss-Newton
linearization): standard errors, correlations. With sigma_c unknown (no ``noise``
given for column c) it is estimated from the fit's own residuals, RSS_c / (N_c - p N_c
/ N), and the fit repeated with it.

Identifiability: the columns of the weighted Jacobian scaled to unit length; a right
singular vector whose singular value is below :data:`SEPARATE_TOL` of the largest is a
combination of unknowns the record cannot tell apart; its parameters (components above
:data:`GROUP_COMPONENT`) are reported as ``unidentifiable`` with no standard error (the
others' come from the pseudo-inverse). A parameter that the record does not depend on at
all (a zero column: it does not enter the reduced model, or not this record) is refused
before the fit.

Uncertainty when the residuals are not white (:mod:`harness.studies.fit_uncertainty`):
the Fisher standard errors above (``std_white``) assume independent errors. A column
whose residuals' lag-one autocorrelation is significant (above 4/sqrt(N)) is counted as
N/tau independent samples, tau its residuals' integrated autocorrelation time: the
*effective sample size*, as a sandwich on the estimate's weights (``std_correlated``;
white residuals keep ``std_white`` exactly). A record that is itself a simulation also
carries its integrator's step error, a smooth bias the residuals cannot show (the fit
absorbs its component along J): given the same motion at another step (``companion``),
Richardson's estimate of the record's own error pushed through (J^T J)^-1 J^T is the
shift it causes in the estimates (``systematic_shift``), whose magnitude is the
``systematic_floor``, added in quadrature: ``std`` = sqrt(std_correlated^2 + floor^2).
``std_method`` says which applied.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from reduced_model.errors import ArgumentError

from .. import runs
from ..forms import numeric_model, scheme_for
from ..mechanisms.base import Mechanism
from ..perturb import parameter_changes
from ..recorded import UNIFORM_TOLERANCE, Recording, ReplayedInputs
from . import fit_uncertainty as fu
from .fit_uncertainty import Companion

__all__ = ["fit", "FitError", "FitResult", "Estimate", "SEPARATE_TOL", "GROUP_COMPONENT",
           "fit_step", "initial_names", "Companion", "RESIDUAL_RATIO_LIMIT"]

#: Relative singular value below which a combination of unknowns is not separable:
#: the complex-step columns are exact to round-off (1e-13 relative), so a true
#: dependence sits far below it, and a merely weak one above.
SEPARATE_TOL = 1e-7
#: A parameter belongs to an inseparable combination when its (unit-scaled) component
#: in that singular vector exceeds this.
GROUP_COMPONENT = 0.1
#: A parameter's sensitivity column below this fraction of the largest is a parameter
#: the record does not see.
BLIND_TOL = 1e-12
#: Levenberg-Marquardt: stop when no unknown moves by more than this fraction of its
#: own standard error, or the cost (chi^2) falls by less than COST_TOL relative or
#: CHI2_TOL absolute (a fall of 1e-4 in chi^2 moves the estimates by ~1 % of a std).
STEP_TOL = 1e-3
COST_TOL = 1e-10
CHI2_TOL = 1e-4
#: Passes of the fit that re-estimate unknown sigmas from its residuals; they stop
#: when no sigma changes by more than SIGMA_TOL relative.
SIGMA_PASSES = 3
SIGMA_TOL = 0.1
#: ... or when the re-weighted problem's Gauss-Newton step moves no unknown by more than
#: this fraction of its standard error (a noise-free record: the sigmas fall to the
#: model's own error, but the estimates stay).
REWEIGHT_TOL = 0.01
#: The smallest estimated sigma, relative to the column's own size (round-off).
SIGMA_FLOOR = 1e-13
#: Lag-one autocorrelation of a column's residuals above which they are not white noise
#: (for N independent errors it is 0 +- 1/sqrt(N): 0.03 for 1000 samples).
WHITE_LIMIT = 0.5
#: Largest relative change of a parameter in one step (a guard, not a prior).
MAX_RELATIVE_STEP = 0.5
#: A companion's estimate of the record's error whose unfitted part exceeds the residual
#: by this factor in some column is not the record's error (for a right estimate on a
#: noise-free record the two are equal; noise only lowers the ratio): warned, as a floor
#: that overstates.
RESIDUAL_RATIO_LIMIT = 10.0


class FitError(ArgumentError):
    """Parameters a fit cannot take: names the argument and what is wrong."""

    def __init__(self, argument: str, message: str):
        super().__init__(message, argument=argument)


@dataclass(frozen=True)
class Estimate:
    name: str
    start: float
    value: float
    std: float | None            # None: held, or not separable from others by this record
    unit: str = ""
    held: bool = False           # a start state kept at its starting value, not fitted
    #: The parts of `std` (None with it): the Fisher standard error for independent
    #: errors; that widened by the effective sample size of correlated residuals; the
    #: systematic floor and shift (None without a companion record).
    std_white: float | None = None
    std_correlated: float | None = None
    systematic_floor: float | None = None
    systematic_shift: float | None = None

    def as_dict(self) -> dict:
        out = {"value": self.value, "std": self.std, "start": self.start,
               "std_white": self.std_white, "std_correlated": self.std_correlated,
               "systematic_floor": self.systematic_floor,
               "systematic_shift": self.systematic_shift}
        if self.unit:
            out["unit"] = self.unit
        if self.held:
            out["held"] = True
        return out


@dataclass
class FitResult:
    """A fit's estimates (parameters, then the initial state), their correlation, what
    the record cannot separate, and how the fit went."""

    mechanism: str
    model: str
    source: str
    parameters: tuple[Estimate, ...]
    initial: tuple[Estimate, ...]
    correlation: np.ndarray              # parameters x parameters
    unidentifiable: list[str]
    groups: list[list[str]]
    sigma: dict[str, float]
    sigma_given: dict[str, bool]
    rms: dict[str, float]                # residual RMS per column after the fit
    autocorrelation: dict[str, float]    # the residuals' lag-one autocorrelation per column
    singular_values: np.ndarray          # of the unit-scaled weighted Jacobian
    iterations: int
    converged: bool
    cost: list[float]
    runs: int
    wall: float
    step: float
    scheme: str
    samples: int
    t: np.ndarray = field(repr=False)
    measured: dict = field(repr=False)
    fitted: dict = field(repr=False)     # column -> the fitted model's values
    started: dict = field(repr=False)    # column -> the starting model's values
    #: How `std` was formed: a key of :data:`~harness.studies.fit_uncertainty.STD_METHODS`,
    #: with ``+richardson-floor`` when a companion record gave a systematic floor.
    std_method: str = "fisher"
    effective_samples: dict = field(default_factory=dict)   # column -> N / tau
    widened: list = field(default_factory=list)     # columns counted as N / tau samples
    systematic: dict | None = None       # the companion's estimate of the record's error

    @property
    def correlated_residuals(self) -> list[str]:
        """Columns whose residuals are not white (lag-one autocorrelation above
        :data:`WHITE_LIMIT`): there the errors are a model's or an integrator's, not a
        sensor's; their standard errors are widened by the effective sample size (see
        :attr:`std_method`), and a bias the residuals cannot show needs a companion record."""
        return [c for c, rho in self.autocorrelation.items() if rho > WHITE_LIMIT]

    @property
    def std_method_description(self) -> str:
        base, _, floor = self.std_method.partition("+")
        return fu.STD_METHODS[base] + (", " + fu.FLOOR_METHOD if floor else "")

    @property
    def overstated_floor(self) -> list[str]:
        """Columns where the companion's error estimate is far above the residual
        (:data:`RESIDUAL_RATIO_LIMIT`): its floor overstates."""
        if not self.systematic:
            return []
        return [c for c, v in self.systematic["residual_ratio"].items()
                if v is not None and v > RESIDUAL_RATIO_LIMIT]

    def as_json(self) -> dict:
        return {"mechanism": self.mechanism, "model": self.model, "data": self.source,
                "estimates": {e.name: e.as_dict() for e in self.parameters},
                "initial_state": {e.name: e.as_dict() for e in self.initial},
                "correlation": [[_finite(v) for v in row] for row in self.correlation],
                "unidentifiable": self.unidentifiable,
                "unidentifiable_groups": self.groups,
                "sigma": {k: {"value": v, "given": self.sigma_given[k]}
                          for k, v in self.sigma.items()},
                "residual_rms": self.rms,
                "residual_lag1_autocorrelation": self.autocorrelation,
                "correlated_residuals": self.correlated_residuals,
                "singular_values": [float(s) for s in self.singular_values],
                "iterations": self.iterations, "converged": self.converged,
                "cost": self.cost, "runs": self.runs, "wall_s": self.wall,
                "step": self.step, "scheme": self.scheme, "samples": self.samples,
                "std_method": self.std_method,
                "std_method_description": self.std_method_description,
                "effective_samples": self.effective_samples,
                "widened_columns": self.widened,
                "systematic": self.systematic}


def _finite(v: float):
    return float(v) if math.isfinite(v) else None


def initial_names(mechanism: Mechanism) -> list[str]:
    """The unknowns of the start: independent coordinates, their rates, actuator states."""
    n = mechanism.n_independent
    return ([v.name for v in mechanism.coordinates[:n]] + [v.name for v in mechanism.rates[:n]]
            + [v.name for v in mechanism.actuator_states])


def fit_step(mechanism: Mechanism, period: float, step: float | None) -> float:
    """The reduced model's step: `step`, else the largest divisor of the sample period
    not above the mechanism's reduced step (its own error then is far below any sensor's)."""
    if step is not None:
        return step
    return period / math.ceil(period / mechanism.default_plant.reduced_step - 1e-9)


def _check_names(mechanism, params, names) -> list[str]:
    fields = set(params.as_dict())
    out = []
    for name in names:
        parts = name.split("+")
        unknown = [p for p in parts if p not in fields]
        if not name or unknown:
            raise FitError("--parameters", f"{name!r}: unknown parameter; valid: "
                                           + ", ".join(params.as_dict()))
        if len(set(parts)) != len(parts):
            raise FitError("--parameters", f"{name!r}: a member appears twice in the group")
        zero = [p for p in parts if getattr(params, p) == 0]
        if zero:
            raise FitError("--parameters", f"{name}: {zero[0]} = 0 at the start, and the fit "
                                           "is relative to the starting value; start from a "
                                           "nonzero value (--params)")
        if name in out:
            raise FitError("--parameters", f"{name!r} is given twice")
        out.append(name)
    if not out:
        raise FitError("--parameters", "no parameter given (e.g. --parameters m,La)")
    return out


class _Problem:
    """The record, the model and the unknowns; evaluates residuals and Jacobians."""

    def __init__(self, mechanism, params, recording: Recording, names, model, step, noise,
                 hold):
        self.mechanism, self.recording, self.names, self.model = mechanism, recording, names, model
        self.period = recording.period
        self.step = fit_step(mechanism, self.period, step)
        self.law = ReplayedInputs(recording.inputs, self.period)
        self.duration = recording.duration
        self.columns = list(recording.measured)
        self.index = [mechanism.column[c] for c in self.columns]
        self.y = np.stack([recording.measured[c] for c in self.columns])     # columns x N
        self.noise = {c: float(noise[c]) for c in self.columns if c in (noise or {})}
        self.runs = 0
        nm = numeric_model(mechanism, model)
        s = nm.system
        self.n, self.m, self.k = s.n, s.m, len(s.actuator_states)
        self.scheme = scheme_for(mechanism, model, params, self.step)
        variant = model if model in mechanism.model.variants else "redundant"
        self.variant = variant
        q0, _, _ = runs.nominal(mechanism, params)
        n = self.n
        start = np.concatenate([q0[:n], np.zeros(n), np.zeros(self.k)])
        for j, name in enumerate(initial_names(mechanism)):
            if name in recording.measured:
                start[j] = recording.measured[name][0]
        self.s0_start = start
        dim = 2 * n + self.m + self.k
        idx = list(range(n)) + list(range(n + self.m, 2 * n + self.m)) + list(
            range(2 * n + self.m, dim))
        self.initial_dirs = {}
        self.free = [j for j, name in enumerate(initial_names(mechanism)) if name not in hold]
        for j, name in enumerate(initial_names(mechanism)):
            if name in hold:
                continue
            e = np.zeros(dim)
            e[idx[j]] = 1.0
            self.initial_dirs[name] = e

    def start_state(self, params, s0):
        n = self.n
        return runs.assemble(self.mechanism, params, s0[None, :n], s0[None, n:2 * n],
                             s0[None, 2 * n:], model=self.variant)

    def predicted(self, Z) -> np.ndarray:
        return Z[0][:, self.index].T                   # columns x N

    def evaluate(self, params, s0, jacobian: bool, law=None):
        """(predicted columns x N, sensitivities unknowns x columns x N or None); None
        predictions when the model's run fails (a state it cannot assemble or leaves).
        `law`: other inputs than the record's (a real run only)."""
        try:
            z0 = self.start_state(params, s0)
        except (runs.StateError, ValueError, np.linalg.LinAlgError):
            return None, None
        if not jacobian:
            self.runs += 1
            tr = runs.simulate_reduced(self.mechanism, self.model, params, z0,
                                       duration=self.duration, sample_period=self.period,
                                       step=self.step, scheme=self.scheme,
                                       law=self.law if law is None else law)
            if tr.failure[0] or not np.all(np.isfinite(tr.z)):
                return None, None
            return self.predicted(tr.z), None
        dirs = runs.parameter_directions(self.mechanism, params, self.names)
        self.runs += len(dirs) + 1
        S, Z = runs.sensitivities(self.mechanism, self.model, params, z0, dirs,
                                  duration=self.duration, sample_period=self.period,
                                  step=self.step, scheme=self.scheme, law=self.law,
                                  initial=self.initial_dirs, with_values=True)
        if not np.all(np.isfinite(Z)):
            return None, None
        names = list(dirs) + list(self.initial_dirs)
        return self.predicted(Z), np.stack([self.predicted(S[k]) for k in names])


def _moved(params, names, eps):
    out = params
    for name, e in zip(names, eps):
        out = parameter_changes(name, 1.0 + float(e)).apply(out)
    return out


def _solve_lm(problem: _Problem, params, s0, sigma, *, max_iterations, progress, history,
              at=None):
    """Levenberg-Marquardt from (params, s0) with column weights 1/sigma (`at`: the
    prediction and sensitivities there, if already evaluated); returns (params, s0,
    prediction, weighted Jacobian, iterations, converged, sensitivities there)."""
    P = len(problem.names)
    w = 1.0 / np.array([sigma[c] for c in problem.columns])[:, None]
    yhat, S = problem.evaluate(params, s0, True) if at is None else at
    r = ((problem.y - yhat) * w).ravel()
    J = (S * w[None]).reshape(S.shape[0], -1).T
    cost = float(r @ r)
    history.append(cost)
    lam = 1e-3
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        H = J.T @ J
        g = J.T @ r
        d = np.diag(H).copy()
        d[d == 0] = 1.0
        accepted = False
        while lam < 1e12:
            try:
                delta = np.linalg.solve(H + lam * np.diag(d), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            eps = np.clip(delta[:P], -MAX_RELATIVE_STEP, MAX_RELATIVE_STEP)
            trial_p = _moved(params, problem.names, eps)
            trial_s = s0.copy()
            trial_s[problem.free] += delta[P:]
            yt, _ = problem.evaluate(trial_p, trial_s, False)
            if yt is not None:
                rt = ((problem.y - yt) * w).ravel()
                ct = float(rt @ rt)
                if ct < cost:
                    accepted = True
                    break
            lam *= 4.0
        if not accepted:
            converged = True            # no direction lowers the cost: a minimum
            break
        small = np.all(np.abs(delta) * np.sqrt(np.maximum(np.diag(H), 0)) < STEP_TOL)
        drop = (cost - ct) <= max(COST_TOL * cost, CHI2_TOL)
        params, s0 = trial_p, trial_s
        lam = max(lam / 3.0, 1e-12)
        yhat, S = problem.evaluate(params, s0, True)
        r = ((problem.y - yhat) * w).ravel()
        J = (S * w[None]).reshape(S.shape[0], -1).T
        cost = float(r @ r)
        history.append(cost)
        if progress is not None:
            progress(it, cost, lam)
        if small or drop:
            converged = True
            break
    return params, s0, yhat, J, it, converged, S


def fit(mechanism: Mechanism, params, recording: Recording, names, *, model: str = "redundant",
        step: float | None = None, noise: dict[str, float] | None = None,
        hold: tuple[str, ...] | None = None, max_iterations: int = 40,
        progress=None, companion: Companion | None = None) -> FitResult:
    """Fit parameters `names` (fields of `params`, or ``a+b`` groups scaled together) and
    the initial state of reduced model `model` to `recording`; `noise` gives sigma per
    measured column (the others' are estimated). `hold` names start states kept instead
    of fitted: at the record's first sample where measured, else coordinates at the
    nominal state's and rates and actuator states at 0; default: the actuator states the
    record does not measure (a drive's current, whose start the samples of the motion
    barely see: its time constant is far below a sample period). `companion`: the same
    motion recorded at another step, whose Richardson estimate of the record's own step
    error gives the standard errors a systematic floor
    (:mod:`harness.studies.fit_uncertainty`)."""
    if hold is None:
        hold = tuple(v.name for v in mechanism.actuator_states
                     if v.name not in recording.measured)
    unknown_hold = [h for h in hold if h not in initial_names(mechanism)]
    if unknown_hold:
        raise FitError("--hold", f"{unknown_hold[0]!r}: not a start state; valid: "
                                 + ", ".join(initial_names(mechanism)))
    t_start = time.perf_counter()
    names = _check_names(mechanism, params, names)
    unknown = [c for c in (noise or {}) if c not in recording.measured]
    if unknown:
        raise FitError("--noise", f"{unknown[0]!r} is not a measured column of the record "
                                  f"({', '.join(recording.measured)})")
    bad = [c for c, v in (noise or {}).items() if not (math.isfinite(v) and v > 0)]
    if bad:
        raise FitError("--noise", f"{bad[0]}={noise[bad[0]]!r}: must be a finite number > 0")
    if companion is not None:
        _check_companion(recording, companion)
    problem = _Problem(mechanism, params, recording, names, model, step, noise, hold)
    if problem.duration / problem.step > 5e7:
        raise FitError("--data", f"{problem.duration:g} s at step {problem.step:g} s: at most "
                                 "5e7 steps")
    unknowns = len(names) + len(problem.free)
    if problem.y.size <= unknowns:
        raise FitError("--data", f"{problem.y.shape[1]} samples of {problem.y.shape[0]} "
                                 f"column(s) give {problem.y.size} values for {unknowns} "
                                 "unknowns (the parameters and the start's free states); "
                                 "give a longer record, more columns, or --hold")
    s0 = problem.s0_start.copy()
    start_params = params
    start_run, _ = problem.evaluate(params, s0, False)
    if start_run is None:
        raise FitError("--data", f"the {model} model fails from the record's first sample "
                                 "with the starting parameters (a state it cannot assemble, "
                                 "or a failure during the record); give --params closer to it")
    yhat0, S0 = problem.evaluate(params, s0, True)
    if yhat0 is None:
        raise FitError("--data", f"the {model} model's sensitivities are not finite from the "
                                 "record's first sample with the starting parameters")
    norms = np.sqrt((S0 ** 2 / np.maximum(np.abs(problem.y).max(axis=1), 1e-300)[None, :, None]
                     ** 2).sum(axis=(1, 2)))
    blind = [names[j] for j in range(len(names)) if norms[j] <= BLIND_TOL * norms.max()]
    if blind:
        raise FitError("--parameters", f"{blind[0]}: the record does not depend on it (its "
                                       "sensitivity over this record is zero: it does not "
                                       f"enter the {model} model's motion here)")
    # Unknown sigmas: start from each column's spread, then the fit's own residuals.
    sigma = {}
    for c, row in zip(problem.columns, problem.y):
        sigma[c] = problem.noise.get(c) or float(max(np.std(row), 1e-12 * max(np.abs(row).max(),
                                                                               1.0)))
    floor_scale = {c: float(max(np.abs(row).max(), np.ptp(row), 1e-300))
                   for c, row in zip(problem.columns, problem.y)}
    history: list[float] = []
    passes = 1 if all(c in problem.noise for c in problem.columns) else SIGMA_PASSES
    total_it = 0
    converged = False
    at = (yhat0, S0)
    for k in range(passes):
        sigma_fit = dict(sigma)      # the weights the estimates are the optimum of
        params, s0, yhat, J, it, converged, S = _solve_lm(
            problem, params, s0, sigma, max_iterations=max_iterations, progress=progress,
            history=history, at=at)
        at = None
        total_it += it
        if passes == 1:
            break
        res = problem.y - yhat
        N = res.size
        dof_share = J.shape[1] / N
        new = {}
        for c, row in zip(problem.columns, res):
            if c in problem.noise:
                new[c] = sigma[c]
            else:
                new[c] = float(np.sqrt((row @ row) / max(len(row) * (1 - dof_share), 1)))
                # A record the model reproduces to round-off: no sigma below round-off
                # of the column's own size (weights stay finite, J^T J decomposable).
                new[c] = max(new[c], SIGMA_FLOOR * floor_scale[c])
        settled = all(abs(new[c] / sigma[c] - 1) < SIGMA_TOL for c in sigma)
        sigma = new
        # J and the residual at the new sigmas (the same runs); the reweighted problem's
        # Gauss-Newton step says whether another pass would move anything.
        w = 1.0 / np.array([sigma[c] for c in problem.columns])[:, None]
        J = (S * w[None]).reshape(S.shape[0], -1).T
        r = ((problem.y - yhat) * w).ravel()
        try:
            step, *_ = np.linalg.lstsq(J, r, rcond=None)
            spread = np.sqrt(np.maximum(np.diag(np.linalg.pinv(J.T @ J)), 0))
        except np.linalg.LinAlgError:
            break
        with np.errstate(invalid="ignore", divide="ignore"):
            moves = np.abs(step) / spread
        if settled or not np.any(moves[np.isfinite(moves)] > REWEIGHT_TOL):
            break
    P = len(names)
    pinv = fu.pseudoinverse(J, SEPARATE_TOL)
    sv, Vt = pinv.sv, pinv.vt
    rel = sv / sv[0]
    groups, blind_set = [], set()
    start_names = initial_names(mechanism)
    all_names = names + [f"{start_names[j]}(0)" for j in problem.free]
    for i in np.flatnonzero(rel < SEPARATE_TOL):
        members = [all_names[j] for j in np.flatnonzero(np.abs(Vt[i]) > GROUP_COMPONENT)]
        groups.append(members)
        blind_set.update(j for j in np.flatnonzero(np.abs(Vt[i]) > GROUP_COMPONENT))
    res = problem.y - yhat
    autocorrelation = {c: _lag1(row) for c, row in zip(problem.columns, res)}
    # Covariance of the unknowns (eps, s0) for independent errors: (J^T J)^-1, through
    # the SVD (pseudo-inverse when some combination is inseparable).
    cov_white = pinv.covariance
    # Correlated residuals: a column's errors count as N/tau samples (a sandwich on the
    # estimate's weights, Cov(e) = tau max(s^2, 1) I on that column's block).
    N = problem.y.shape[1]
    nu = J.shape[1]
    effective, widened = {}, []
    cov_corr = cov_white
    blocks = pinv.matrix.reshape(nu, len(problem.columns), N)
    for c_i, (c, row) in enumerate(zip(problem.columns, res)):
        tau = fu.integrated_time(row)
        effective[c] = N / tau
        rho = autocorrelation[c]
        if fu.significant_lag1(rho, N) or rho > WHITE_LIMIT:
            s2 = float(np.mean((row / sigma[c]) ** 2))
            k = tau * max(s2, 1.0)
            if k > 1.0:
                widened.append(c)
                A_c = blocks[:, c_i, :]
                cov_corr = cov_corr + (k - 1.0) * (A_c @ A_c.T)
    systematic, shift = None, None
    if companion is not None:
        systematic, shift = _systematic(problem, companion, params, s0, yhat, S, sigma_fit)
    cov = cov_corr if shift is None else cov_corr + np.outer(shift, shift)
    method = "effective-sample-size" if widened else "fisher"
    if companion is not None:
        method += "+richardson-floor"

    def spread(m):
        return np.sqrt(np.maximum(np.diag(m), 0))
    std, std_white, std_corr = spread(cov), spread(cov_white), spread(cov_corr)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    # The estimates are theta_j = theta_j0 (1 + eps_j): their correlation is that of the
    # eps, with the sign of theta_i theta_j.
    signs = np.sign([_value(params, n) for n in names])
    corr = corr[:P, :P] * np.outer(signs, signs)
    for j in blind_set:
        if j < P:
            corr[j, :] = np.nan
            corr[:, j] = np.nan

    def parts(j, size):
        """(std, std_white, std_correlated, floor, shift) of unknown j in units of `size`
        (a parameter's |value|: the unknowns are relative changes), None where blind."""
        if j in blind_set:
            return dict(std=None)
        out = dict(std=float(abs(size) * std[j]), std_white=float(abs(size) * std_white[j]),
                   std_correlated=float(abs(size) * std_corr[j]))
        if shift is not None:
            out.update(systematic_floor=float(abs(size * shift[j])),
                       systematic_shift=float(size * shift[j]))
        return out
    units = {v.name: v.unit for v in mechanism.state_table}
    estimates = tuple(Estimate(name, float(_value(start_params, name)),
                               float(_value(params, name)),
                               **parts(j, _value(params, name)))
                      for j, name in enumerate(names))
    column = {j: P + k for k, j in enumerate(problem.free)}
    initial = tuple(Estimate(f"{c}(0)", float(problem.s0_start[j]), float(s0[j]),
                             unit=units[c], held=j not in column,
                             **(parts(column[j], 1.0) if j in column else dict(std=None)))
                    for j, c in enumerate(start_names))
    return FitResult(
        mechanism=mechanism.name, model=model, source=recording.source, parameters=estimates,
        initial=initial, correlation=corr,
        unidentifiable=[n for j, n in enumerate(all_names) if j in blind_set and j < P],
        groups=groups, sigma=sigma, sigma_given={c: c in problem.noise for c in sigma},
        rms={c: float(np.sqrt(np.mean(row ** 2))) for c, row in zip(problem.columns, res)},
        autocorrelation=autocorrelation,
        singular_values=sv, iterations=total_it, converged=converged, cost=history,
        runs=problem.runs, wall=time.perf_counter() - t_start, step=problem.step,
        scheme=problem.scheme, samples=problem.y.shape[1], t=recording.t,
        measured=dict(zip(problem.columns, problem.y)),
        fitted=dict(zip(problem.columns, yhat)),
        started=dict(zip(problem.columns, start_run)),
        std_method=method, effective_samples=effective, widened=widened,
        systematic=systematic)


def _check_companion(recording: Recording, companion: Companion) -> None:
    """The companion must record the same motion: the same sample times, every measured
    column of the record, a step ratio other than 1 and a positive order."""
    rec, other = recording, companion.recording
    q, p = companion.ratio, companion.order
    if not (math.isfinite(q) and q > 0 and abs(q - 1) > 1e-9):
        raise FitError("--richardson-ratio", f"{q:g}: the companion's step over the record's "
                                             "must be a finite number > 0 other than 1")
    if not (math.isfinite(p) and p > 0):
        raise FitError("--richardson-order", f"{p:g}: must be a finite number > 0")
    where = f"{other.source!r}"
    if len(other.t) != len(rec.t) or np.abs(other.t - rec.t).max() > (
            UNIFORM_TOLERANCE * rec.period):
        raise FitError("--richardson", f"{where}: {len(other.t)} samples over "
                                       f"{other.duration:g} s, the record {len(rec.t)} over "
                                       f"{rec.duration:g} s: the companion must sample the "
                                       "same motion at the same times")
    missing = [c for c in rec.measured if c not in other.measured]
    if missing:
        raise FitError("--richardson", f"{where}: no column {missing[0]!r}, which the record "
                                       "measures")


def _systematic(problem: _Problem, companion: Companion, params, s0, yhat, S, sigma_fit):
    """(the systematic block of fit.json, the shift of the unknowns): Richardson's estimate
    of the record's own error from the companion (brought to the record's inputs by the
    fitted model's response to the difference of the inputs), pushed through the
    pseudo-inverse of the Jacobian at the weights the estimates are the optimum of."""
    other = companion.recording
    yc = np.stack([other.measured[c] for c in problem.columns])
    corrected = not np.array_equal(other.inputs, problem.recording.inputs)
    if corrected:
        law = ReplayedInputs(other.inputs, problem.period)
        moved, _ = problem.evaluate(params, s0, False, law=law)
        if moved is None:
            raise FitError("--richardson", f"{other.source!r}: the {problem.model} model "
                                           "fails on the companion's inputs")
        yc = yc - (moved - yhat)
    b = fu.record_error(problem.y, yc, companion)               # record - exact motion
    w = 1.0 / np.array([sigma_fit[c] for c in problem.columns])[:, None]
    J = (S * w[None]).reshape(S.shape[0], -1).T
    A = fu.pseudoinverse(J, SEPARATE_TOL).matrix
    bw = (b * w).ravel()
    shift = A @ bw
    unfitted = (bw - J @ shift).reshape(b.shape)               # what the fit cannot absorb
    res = (problem.y - yhat) * w
    ratio = {}
    for c, u, r in zip(problem.columns, unfitted, res):
        rr = float(np.sqrt(np.mean(r ** 2)))
        ratio[c] = float(np.sqrt(np.mean(u ** 2))) / rr if rr > 0 else None
    block = {"data": other.source, "step_ratio": companion.ratio, "order": companion.order,
             "record_level": companion.level, "inputs_corrected": corrected,
             "max_abs_error": {c: float(np.abs(row).max()) for c, row in zip(problem.columns, b)},
             "residual_ratio": ratio}
    return block, shift


def _lag1(r: np.ndarray) -> float:
    r = r - r.mean()
    den = float(r @ r)
    return float(r[1:] @ r[:-1]) / den if den > 0 else 0.0


def _value(params, name: str) -> float:
    """A parameter's value; a group's first member (the group scales all alike)."""
    return float(getattr(params, name.split("+")[0]))
