r"""`harness roa`: where each model's closed loop holds, found along rays, for any mechanism
with a designed controller.

In a plane of two axes of the mechanism's region (deviations from the equilibrium;
the other axes at the equilibrium), each ray at angle :math:`\varphi` is the family of
initial states :math:`s\,(h_a\cos\varphi,\ h_b\sin\varphi)`, with :math:`h_a, h_b` the
region's half-widths along those axes (so s = 1 is the edge of the validate sweep; for
an asymmetric axis its reach above the equilibrium). For every model, under the same
law, input limits and control period as `harness validate`, the largest s from which
the closed loop still converges is found by bisection to ``tolerance`` in s. A case that
fails, diverges, or has not settled (``ControlSpec.settle``) by the horizon counts as
not converging. The horizon follows from the closed loop's slowest stable pole
:math:`\sigma`: :math:`T = 10/|\sigma|`.

A ray is capped where its initial state would already fail (the ball off the chute, a
singular configuration, a loop that cannot close); a ray that converges up to its cap
reports the cap (``capped``). Regions need not be star-shaped: after the bisection,
every ray's segment below its boundary is checked at 1/4, 1/2 and 3/4 of it, and rays
where it fails there are reported.

Cost: every bisection level is one batch per model across all rays (MuJoCo at the
plant's coarse timestep, the reduced models at their fine step), split in tasks over the
sweep's executor (:mod:`harness.scheduler`: retries, progress, and a clean stop that
keeps the brackets found so far).

Areas are in the plane's physical units, from the polar sums
:math:`A = \sum_k \tfrac12 s_k^2\,\Delta\varphi\,h_a h_b`; the symmetric difference of
two regions on the same rays is
:math:`\sum_k \tfrac12 |s_{a,k}^2 - s_{b,k}^2|\,\Delta\varphi\,h_a h_b`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from reduced_model.errors import ArgumentError

from ..comparison import REFERENCE_MODEL, chunks, pair_key
from ..forms import numeric_model
from ..outcome import Outcome
from ..pipeline.cases import Prepared
from ..pipeline.config import MAX_CHUNK_BYTES, ConfigError, SweepConfig
from ..pipeline.outcomes import outcomes_of
from ..pipeline.warmup import warm_up
from ..plant import simulate_mujoco
from ..runs import conditioning, simulate_reduced, start_of
from ..scheduler import Schedule, Task, run_tasks

__all__ = ["RoaConfig", "RoaResult", "run_roa", "horizon_for", "converges", "SEGMENT_CHECKS",
           "MAX_HORIZON"]

#: Checks of the segment below a boundary, as fractions of it.
SEGMENT_CHECKS = (0.25, 0.5, 0.75)
#: The longest horizon a study may ask for, s.
MAX_HORIZON = 600.0


@dataclass(frozen=True)
class RoaConfig:
    """A region-of-attraction study: the validate configuration it shares (design, plant,
    steps, models; its cases unused), the plane, the rays, the bisection's tolerance and
    reach, the horizon (None: from the slowest closed-loop pole). Its rules are checked
    as it is built (ArgumentError naming the field)."""

    validate: SweepConfig
    plane: tuple[str, str]
    rays: int = 32
    tolerance: float = 0.02          # in s (units of the region's half-widths)
    s_max: float = 3.0
    horizon: float | None = None

    def __post_init__(self):
        vc = self.validate
        if vc.design is None:
            raise ArgumentError(f"{vc.mechanism.name}: a region of attraction needs a "
                                "designed controller", argument="mechanism")
        if not 4 <= self.rays <= 1024:
            raise ArgumentError(f"{self.rays}: must lie in 4..1024", argument="rays")
        if not (np.isfinite(self.tolerance) and 0 < self.tolerance <= 0.5):
            raise ArgumentError(f"{self.tolerance!r}: must lie in (0, 0.5]",
                                argument="tolerance")
        if not (np.isfinite(self.s_max) and 0 < self.s_max <= 20):
            raise ArgumentError(f"{self.s_max!r}: must lie in (0, 20]", argument="s_max")
        if self.horizon is not None and not (np.isfinite(self.horizon)
                                             and 0 < self.horizon <= MAX_HORIZON):
            raise ArgumentError(f"{self.horizon!r}: must lie in (0, {MAX_HORIZON:g}] s",
                                argument="horizon")
        axes = [a.name for a in vc.region]
        if len(self.plane) != 2 or len(set(self.plane)) != 2 or any(
                c not in axes for c in self.plane):
            raise ArgumentError(f"{','.join(self.plane)!r}: two distinct names from "
                                f"{', '.join(axes)}", argument="plane")
        # The largest batch is the segment check: 3 points per ray, over the horizon.
        samples = int(round(self.run_horizon()[0] / vc.sample_period)) + 1
        cols = len(vc.mechanism.state_names) + len(vc.mechanism.inputs) + 2
        nbytes = 3 * self.rays * samples * 8 * cols
        if nbytes > MAX_CHUNK_BYTES:
            raise ArgumentError(f"{self.rays} rays x {samples} samples would hold "
                                f"{nbytes / 2**30:.1f} GiB in one batch (at most 4 GiB)",
                                argument="rays" if self.horizon is None else "horizon")
        try:                   # the runs' own rules (MuJoCo's steps, samples) at the horizon
            self.runs_config()
        except ConfigError as exc:
            raise ArgumentError(str(exc), argument="horizon") from None

    def run_horizon(self) -> tuple[float, complex]:
        """(the horizon the runs take, a whole number of hold periods and of samples; the
        slowest stable closed-loop pole)."""
        vc = self.validate
        horizon, slowest = horizon_for(vc.design.linear.closed_loop_eigenvalues)
        if self.horizon is not None:
            horizon = self.horizon
        horizon = vc.period * max(1, round(horizon / vc.period))
        return vc.sample_period * max(1, round(horizon / vc.sample_period)), slowest

    def runs_config(self) -> SweepConfig:
        """The configuration every run of the study takes: the validate one at the
        horizon (one case: the rays' batches are the study's chunks)."""
        return replace(self.validate, duration=self.run_horizon()[0], cases=1)

    @property
    def axes(self) -> tuple[int, int]:
        names = [a.name for a in self.validate.region]
        return tuple(names.index(c) for c in self.plane)

    @property
    def angles(self) -> np.ndarray:
        return 2 * np.pi * np.arange(self.rays) / self.rays


@dataclass
class RoaResult:
    config: RoaConfig
    angles: np.ndarray
    scales: np.ndarray                 # h_a, h_b
    horizon: float
    slowest_pole: complex
    cap: np.ndarray                    # rays: largest s whose start is healthy
    radius: dict = field(default_factory=dict)        # model -> rays (s)
    capped: dict = field(default_factory=dict)        # model -> rays (bool)
    not_monotone: dict = field(default_factory=dict)  # model -> ray indices
    bracket_high: dict = field(default_factory=dict)  # model -> rays: smallest s that fails
    singular: np.ndarray | None = None                # grid of condition (3) in the plane
    timings: dict = field(default_factory=dict)
    evaluations: int = 0
    interrupted: bool = False
    retries: int = 0

    def area(self, model: str) -> float:
        d_phi = 2 * np.pi / len(self.angles)
        return float(np.sum(0.5 * self.radius[model] ** 2) * d_phi * np.prod(self.scales))

    def symmetric_difference(self, a: str, b: str) -> float:
        d_phi = 2 * np.pi / len(self.angles)
        return float(np.sum(0.5 * np.abs(self.radius[a] ** 2 - self.radius[b] ** 2)) * d_phi
                     * np.prod(self.scales))

    def disagreeing_rays(self, a: str, b: str) -> list[int]:
        """Rays whose boundaries differ by more than the two bisections' tolerances."""
        tol = self.config.tolerance
        return np.flatnonzero(np.abs(self.radius[a] - self.radius[b]) > 2 * tol).tolist()

    def boundary_points(self, model: str) -> np.ndarray:
        """rays x 2 physical deviations of the boundary."""
        s = self.radius[model]
        return np.column_stack([s * self.scales[0] * np.cos(self.angles),
                                s * self.scales[1] * np.sin(self.angles)])

    def as_json(self) -> dict:
        models = {}
        for m in self.radius:
            models[m] = {"radius": self.radius[m].tolist(), "area": self.area(m),
                         "capped": self.capped[m].tolist(),
                         "boundary": self.boundary_points(m).tolist(),
                         "not_monotone_rays": self.not_monotone[m],
                         "bracket_high": self.bracket_high[m].tolist()}
        disagreement = {}
        if REFERENCE_MODEL in self.radius:
            ref = self.area(REFERENCE_MODEL)
            for m in self.radius:
                if m != REFERENCE_MODEL:
                    disagreement[pair_key(REFERENCE_MODEL, m)] = {
                        "symmetric_difference_share":
                        self.symmetric_difference(REFERENCE_MODEL, m)
                        / ref if ref > 0 else None,
                        "rays_disagreeing": self.disagreeing_rays(REFERENCE_MODEL, m)}
        return {"mechanism": self.config.validate.mechanism.name,
                "plane": list(self.config.plane), "rays": self.angles.tolist(),
                "scales": self.scales.tolist(), "units": "s (multiples of the validate "
                "region's half-widths along each plane axis); boundary in physical units",
                "tolerance": self.config.tolerance, "horizon": self.horizon,
                "slowest_pole": [self.slowest_pole.real, self.slowest_pole.imag],
                "cap": self.cap.tolist(), "models": models, "model_order": list(models),
                "disagreement": disagreement,
                "interrupted": self.interrupted, "chunk_retries": self.retries,
                **({} if self.singular is None else {"singular": self._singular_json()})}

    def _singular_json(self) -> dict:
        """Condition (3) of the initial state over the plane: the grid's axes (physical
        deviations), sigma_min/sigma_max of dF/dq_d on it (null where the loop cannot
        close) and its smallest value."""
        X, Y, cond = self.singular
        grid = [[None if c != c else float(c) for c in row] for row in cond]
        finite = cond[np.isfinite(cond)]
        return {"x": X[0].tolist(), "y": Y[:, 0].tolist(), "grid": grid,
                "min": float(finite.min()) if finite.size else None,
                "measure": "sigma_min/sigma_max of dF/dq_d"}


def horizon_for(eigenvalues: np.ndarray) -> tuple[float, complex]:
    """10 / |Re| of the slowest stable closed-loop pole (the critical zero roots aside)."""
    lam = np.asarray(eigenvalues)
    stable = lam[lam.real < -1e-9 * max(1.0, np.max(np.abs(lam)))]
    slowest = stable[np.argmax(stable.real)]
    return 10.0 / abs(slowest.real), complex(slowest)


def _start(config: SweepConfig, x: np.ndarray):
    """(reported start, healthy) of absolute initial values (rows x independent_names);
    rows that cannot be assembled are unhealthy."""
    m = config.mechanism
    ok = np.zeros(len(x), dtype=bool)
    out = np.full((len(x), len(m.state_names)), np.nan)
    for k in range(len(x)):       # one by one: a row that cannot close fails alone
        try:
            start = start_of(m, config.params, x[k:k + 1])
        except ValueError:       # StateError, or a singular Newton step
            continue
        out[k], ok[k] = start.reported[0], start.failure[0] == ""
    return out, ok


def converges(config: SweepConfig, model: str, x: np.ndarray, horizon: float,
               progress=None, attempt: int = 0) -> np.ndarray:
    """Per initial state (absolute values, rows x independent_names): does `model`'s
    closed loop converge by `horizon`? MuJoCo at the plant's coarse timestep, a reduced
    model at its fine step."""
    design = config.design
    law = design.law
    kw = dict(duration=horizon, sample_period=config.sample_period)
    if model == "mujoco":
        start = start_of(config.mechanism, config.params, x).reported
        tr = simulate_mujoco(config.mechanism, config.params, start,
                             setup=config.mujoco_setups[0], law=law, nthread=config.nthread,
                             progress=progress, **kw)
    else:
        z0 = start_of(config.mechanism, config.params, x, model=model).z0
        tr = simulate_reduced(config.mechanism, model, config.params, z0,
                              step=config.reduced_step / 2,
                              scheme=config.reduced_scheme(model), law=law,
                              progress=progress, **kw)
    return outcomes_of(config, tr, design).outcome == Outcome.CONVERGED.value


def _cap(config: SweepConfig, base: np.ndarray, direction: np.ndarray, s_max: float):
    """Per ray: the largest s <= s_max whose initial state is healthy (bisection to 1e-9
    relative), less a margin of 1e-6 of it."""
    rays = len(direction)
    lo = np.zeros(rays)
    hi = np.full(rays, s_max)
    _, ok = _start(config, base + hi[:, None] * direction)
    cap = np.where(ok, s_max, 0.0)
    todo = ~ok
    for _ in range(40):
        if not todo.any():
            break
        mid = 0.5 * (lo + hi)
        _, good = _start(config, base + mid[:, None] * direction)
        lo = np.where(todo & good, mid, lo)
        hi = np.where(todo & ~good, mid, hi)
    return np.where(todo, lo * (1 - 1e-6), cap)


def run_roa(config: RoaConfig, *, executor=None, reporter=None, stop=None, respawn=None,
            lost_worker_retries=None) -> RoaResult:
    vc = config.validate
    m = vc.mechanism
    t0 = time.perf_counter()
    design = vc.design
    warm_up(executor, vc, Prepared(design, None, 0, {}), vc.reduced_models)
    horizon, slowest = config.run_horizon()
    vc = config.runs_config()
    region = vc.region
    a, b = config.axes
    scales = np.array([region[a].half_width, region[b].half_width])
    angles = config.angles
    names = list(m.independent_names)
    q, qd, x = vc.nominal
    nominal = np.concatenate([q, qd, x])
    base = nominal[[m.column[n] for n in names]]
    direction = np.zeros((config.rays, len(names)))
    direction[:, names.index(region[a].name)] = scales[0] * np.cos(angles)
    direction[:, names.index(region[b].name)] = scales[1] * np.sin(angles)
    cap = _cap(vc, base, direction, config.s_max)
    result = RoaResult(config=config, angles=angles, scales=scales, horizon=horizon,
                       slowest_pole=slowest, cap=cap)
    models = list(vc.models)
    levels = int(np.ceil(np.log2(config.s_max / config.tolerance))) + 2
    total = levels + 1
    done = [0]
    schedule = Schedule()

    def evaluate(points: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray] | None:
        """model -> (rays, s) -> converged; one batch per model (MuJoCo's in two chunks);
        None when stopped."""
        tasks, where, out = [], {}, {}
        for model, (rays, s) in points.items():
            out[model] = np.zeros(len(s), dtype=bool)
            if not len(s):
                continue
            xs = base + s[:, None] * direction[rays]
            size = max(1, -(-len(s) // 2)) if model == "mujoco" else len(s)
            for ids in chunks(len(s), size):
                where[len(tasks)] = (model, ids)
                tasks.append(Task(len(tasks), converges, (vc, model, xs[ids], horizon),
                                  size=len(ids)))

        def take(task, converged):
            model, ids = where[task.key]
            out[model][ids] = converged
        run_tasks(tasks, take, executor=schedule.executor or executor, stop=stop,
                  respawn=respawn, lost_worker_retries=lost_worker_retries, schedule=schedule)
        if schedule.stopped:
            return None
        result.evaluations += sum(len(s) for _, s in points.values())
        done[0] += 1
        if reporter:
            reporter("rays", min(1.0, done[0] / total))
        return out

    every = np.arange(config.rays)
    hi = {model: cap.copy() for model in models}
    lo = {model: np.zeros(config.rays) for model in models}
    at_cap = evaluate({model: (every, cap.copy()) for model in models})
    if at_cap is not None:
        lo = {model: np.where(at_cap[model], cap, 0.0) for model in models}
        for _ in range(levels):
            open_rays = {model: np.flatnonzero(hi[model] - lo[model] > config.tolerance)
                         for model in models}
            if not any(len(v) for v in open_rays.values()):
                break
            mids = {model: (r, 0.5 * (lo[model][r] + hi[model][r]))
                    for model, r in open_rays.items()}
            ok = evaluate(mids)
            if ok is None:
                break
            for model, (r, s) in mids.items():
                lo[model][r] = np.where(ok[model], s, lo[model][r])
                hi[model][r] = np.where(ok[model], hi[model][r], s)
    seg = None
    if not schedule.stopped:
        checks = {model: (np.tile(every, len(SEGMENT_CHECKS)),
                          np.concatenate([f * lo[model] for f in SEGMENT_CHECKS]))
                  for model in models}
        seg = evaluate(checks)
    for model in models:
        result.radius[model] = lo[model]
        result.bracket_high[model] = hi[model]
        result.capped[model] = (np.zeros(config.rays, dtype=bool) if at_cap is None
                                else at_cap[model])
        if seg is None:
            result.not_monotone[model] = []
        else:
            below = seg[model].reshape(len(SEGMENT_CHECKS), config.rays)
            result.not_monotone[model] = np.flatnonzero(~below.all(axis=0)
                                                        & (lo[model] > 0)).tolist()
    result.interrupted = schedule.stopped
    result.retries = schedule.retries
    if m.system().m:
        result.singular = _singular_grid(vc, base, scales, names, region, a, b, config.s_max)
    result.timings["total"] = time.perf_counter() - t0
    return result


def _singular_grid(vc: SweepConfig, base, scales, names, region, a, b, s_max, n: int = 61):
    """Condition (3) of the initial state on a grid of the plane (n x n, physical
    deviations from -s_max h to +s_max h): (x, y, conditioning), NaN where the loop
    cannot close."""
    m = vc.mechanism
    xs = np.linspace(-s_max * scales[0], s_max * scales[0], n)
    ys = np.linspace(-s_max * scales[1], s_max * scales[1], n)
    X, Y = np.meshgrid(xs, ys)
    pts = np.tile(base, (n * n, 1))
    pts[:, names.index(region[a].name)] += X.ravel()
    pts[:, names.index(region[b].name)] += Y.ravel()
    nm = numeric_model(m)
    p = m.model.parameter_vector(vc.params)
    cond = np.full(n * n, np.nan)
    for k in range(n * n):
        try:
            z0 = start_of(m, vc.params, pts[k:k + 1]).z0
        except ValueError:
            continue
        cond[k] = conditioning(nm, z0[:, :len(m.coordinates)], p)[0]
    return np.stack([X, Y, cond.reshape(n, n)])
