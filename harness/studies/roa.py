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

The search widens on its own. Every ray starts with the bracket s in (0, 3] (``FIRST_REACH``,
or ``s_max`` if smaller); where a model still converges at the bracket's upper end, that
ray's bracket is doubled (6, 12, ...) up to ``s_max`` (default 20), until the model fails
there (then the bisection takes over between the last converging and the failing s), or the
ray meets a physical limit, or ``s_max``. A physical limit is a start that already fails:
the loop cannot close (``assembly``), condition (3) near-singular (``near_singular``), or the
mechanism's own failure check (the ball off the chute: ``left_beam``; a joint limit). The
start's health is scanned outward along each ray at the bisection's tolerance (at most
1000 points over ``s_max``), batched, and the first failing start is then bisected to 1e-9
relative; the ray's search ends just inside it (``cap``, its reason ``cap_reason``). A
model that converges up to a physical limit reports it (``limited_rays``, with the reason);
one that converges up to ``s_max`` is capped (``capped_rays``): its region there is larger
than found, and its area a lower bound (``area_is_lower_bound``). ``capped`` marks both, per
ray. Regions need not be star-shaped: after the bisection, every ray's segment below its
boundary is checked at 1/4, 1/2 and 3/4 of it, and rays where it fails there are reported.

Cost: every level is one batch per model across the rays still open, the rays that widen
alongside those that bisect (MuJoCo at the plant's coarse timestep, the reduced models at
their fine step), split in tasks over the sweep's executor (:mod:`harness.scheduler`:
retries, progress, and a clean stop that keeps the brackets found so far).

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
           "MAX_HORIZON", "S_MAX", "FIRST_REACH", "HEALTH_SCAN_POINTS", "ASSEMBLY", "AT_S_MAX"]

#: Checks of the segment below a boundary, as fractions of it.
SEGMENT_CHECKS = (0.25, 0.5, 0.75)
#: The longest horizon a study may ask for, s.
MAX_HORIZON = 600.0
#: The widest search a study may ask for (``s_max``, in half-widths), also its default.
S_MAX = 20.0
#: Where every ray's search starts: s in (0, FIRST_REACH], doubled while a model converges.
FIRST_REACH = 3.0
#: The start's health is scanned at the tolerance, at most this many points over s_max.
HEALTH_SCAN_POINTS = 1000
#: The reason a ray's search ends where the loop cannot close from the start.
ASSEMBLY = "assembly"
#: The reason a ray's search ends at s_max, the start still healthy.
AT_S_MAX = "s_max"


@dataclass(frozen=True)
class RoaConfig:
    """A region-of-attraction study: the validate configuration it shares (design, plant,
    steps, models; its cases unused), the plane, the rays, the bisection's tolerance, the
    widest search (``s_max``: the widening's cap), the horizon (None: from the slowest
    closed-loop pole). Its rules are checked as it is built (ArgumentError naming the
    field)."""

    validate: SweepConfig
    plane: tuple[str, str]
    rays: int = 32
    tolerance: float = 0.02          # in s (units of the region's half-widths)
    s_max: float = S_MAX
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
        if not (np.isfinite(self.s_max) and 0 < self.s_max <= S_MAX):
            raise ArgumentError(f"{self.s_max!r}: must lie in (0, {S_MAX:g}]",
                                argument="s_max")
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

    @property
    def first_reach(self) -> float:
        """The upper end of every ray's first bracket."""
        return min(FIRST_REACH, self.s_max)

    @property
    def scan_spacing(self) -> float:
        """The spacing in s at which a ray's start is checked for health."""
        return max(self.tolerance, self.s_max / HEALTH_SCAN_POINTS)


@dataclass
class RoaResult:
    config: RoaConfig
    angles: np.ndarray
    scales: np.ndarray                 # h_a, h_b
    horizon: float
    slowest_pole: complex
    cap: np.ndarray                    # rays: where the search ended (a limit, s_max, or
    #                                    the widest bracket any model needed)
    cap_reason: list = field(default_factory=list)    # rays: ASSEMBLY, a start's failure,
    #                                    AT_S_MAX, or None (no model converged up to it)
    radius: dict = field(default_factory=dict)        # model -> rays (s)
    capped: dict = field(default_factory=dict)        # model -> rays (bool)
    not_monotone: dict = field(default_factory=dict)  # model -> ray indices
    bracket_high: dict = field(default_factory=dict)  # model -> rays: smallest s that fails
    singular: np.ndarray | None = None                # grid of condition (3) in the plane
    timings: dict = field(default_factory=dict)
    evaluations: int = 0
    levels: int = 0                                   # batches run (one per model each)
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

    def capped_rays(self, model: str) -> list[int]:
        """Rays on which `model` still converges at s_max: its region reaches further."""
        return [k for k in np.flatnonzero(self.capped[model]).tolist()
                if self.cap_reason[k] == AT_S_MAX]

    def limited_rays(self, model: str) -> dict[int, str]:
        """Rays on which `model` converges up to a physical limit: ray -> the reason the
        start fails just beyond it."""
        return {k: self.cap_reason[k] for k in np.flatnonzero(self.capped[model]).tolist()
                if self.cap_reason[k] not in (None, AT_S_MAX)}

    def area_is_lower_bound(self, model: str) -> bool:
        """Whether `model`'s region reaches beyond the area found: a ray capped at s_max,
        or (interrupted) one whose widening had not ended."""
        return any(self.capped[model][k] and self.cap_reason[k] in (None, AT_S_MAX)
                   for k in range(len(self.angles)))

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
                         "bracket_high": self.bracket_high[m].tolist(),
                         "capped_rays": self.capped_rays(m),
                         "limited_rays": {str(k): v for k, v in self.limited_rays(m).items()},
                         "area_is_lower_bound": self.area_is_lower_bound(m)}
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
                "cap": self.cap.tolist(), "cap_reason": list(self.cap_reason),
                "s_max": self.config.s_max, "first_reach": self.config.first_reach,
                "scan_spacing": self.config.scan_spacing,
                "area_is_lower_bound": any(d["area_is_lower_bound"] for d in models.values()),
                "models": models, "model_order": list(models),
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


def _starts(config: SweepConfig, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(redundant-form starts, NaN rows where the loop cannot close; per row '' where the
    start is healthy, else why it already fails: ASSEMBLY, or the health check's reason)
    of absolute initial values (rows x independent_names). Batched; a batch that cannot
    be assembled is split, so a row that cannot close fails alone."""
    try:
        start = start_of(config.mechanism, config.params, x)
    except ValueError:       # StateError, or a singular Newton step
        if len(x) == 1:
            q0, _, x0 = config.nominal          # z0: q, the independent rates, actuators
            width = len(q0) + config.mechanism.n_independent + len(x0)
            return np.full((1, width), np.nan), np.array([ASSEMBLY], dtype=object)
        h = len(x) // 2
        (za, wa), (zb, wb) = _starts(config, x[:h]), _starts(config, x[h:])
        return np.concatenate([za, zb]), np.concatenate([wa, wb])
    return start.z0, np.asarray(start.failure, dtype=object)


def _health(config: SweepConfig, x: np.ndarray) -> np.ndarray:
    """Per row of absolute initial values: '' where the start is healthy, else why not."""
    return _starts(config, x)[1]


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


def _reach(config: SweepConfig, base: np.ndarray, direction: np.ndarray, s_from: float,
           s_to: float, spacing: float, block: int = 64) -> tuple[float, str | None]:
    """Along one ray (base + s direction) whose start is healthy at `s_from`: (how far the
    start stays healthy up to `s_to`, why it fails beyond: None if it does not). The start
    is checked at points no further apart than `spacing`, outward in blocks; between the
    last healthy and the first failing point, the limit is bisected to 1e-9 relative, less
    a margin of 1e-6 of it (never below `s_from`)."""
    n = max(1, int(np.ceil((s_to - s_from) / spacing - 1e-9)))
    s = s_from + (s_to - s_from) * np.arange(1, n + 1) / n
    for k in range(0, n, block):
        why = _health(config, base + s[k:k + block, None] * direction)
        bad = np.flatnonzero(why != "")
        if not bad.size:
            continue
        j = k + int(bad[0])
        lo, hi, reason = (s[j - 1] if j else s_from), s[j], str(why[bad[0]])
        for _ in range(60):
            if hi - lo <= 1e-9 * hi:
                break
            mid = 0.5 * (lo + hi)
            got = _health(config, (base + mid * direction)[None])[0]
            if got == "":
                lo = mid
            else:
                hi, reason = mid, str(got)
        return max(s_from, lo * (1 - 1e-6)), reason
    return float(s_to), None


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
    rays = config.rays
    names = list(m.independent_names)
    q, qd, x = vc.nominal
    nominal = np.concatenate([q, qd, x])
    base = nominal[[m.column[n] for n in names]]
    direction = np.zeros((rays, len(names)))
    direction[:, names.index(region[a].name)] = scales[0] * np.cos(angles)
    direction[:, names.index(region[b].name)] = scales[1] * np.sin(angles)
    # Per ray: how far the start's health is known (`scanned`), where the search ends
    # (`cap`: just inside a physical limit, at s_max, or at `scanned`) and why.
    scanned = np.zeros(rays)
    cap = np.zeros(rays)
    reason: list = [None] * rays

    def widen(which, to) -> None:
        for k, s_to in zip(which, to):
            cap[k], why = _reach(vc, base, direction[k], scanned[k], s_to, config.scan_spacing)
            scanned[k] = s_to if why is None else cap[k]
            reason[k] = why if why is not None else (AT_S_MAX if s_to >= config.s_max
                                                     else None)
    every = np.arange(rays)
    widen(every, np.full(rays, config.first_reach))
    result = RoaResult(config=config, angles=angles, scales=scales, horizon=horizon,
                       slowest_pole=slowest, cap=cap, cap_reason=reason)
    models = list(vc.models)
    widenings = max(0, int(np.ceil(np.log2(config.s_max / config.first_reach) - 1e-9)))
    levels = int(np.ceil(np.log2(config.s_max / config.tolerance))) + 2
    total = 1 + widenings + levels + 1
    done = [0]
    schedule = Schedule()

    def evaluate(points: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray] | None:
        """model -> (rays, s) -> converged; one batch per model (MuJoCo's in two chunks);
        None when stopped."""
        tasks, where, out = [], {}, {}
        for model, (which, s) in points.items():
            out[model] = np.zeros(len(s), dtype=bool)
            if not len(s):
                continue
            xs = base + s[:, None] * direction[which]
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
        result.levels += 1
        done[0] += 1
        if reporter:
            reporter("rays", min(1.0, done[0] / total))
        return out

    # Per model and ray: the largest s known to converge (lo), the smallest known to fail
    # or, while `probe`, the search's end, not yet run (hi); `at_cap`: converges at cap.
    lo = {model: np.zeros(rays) for model in models}
    hi = {model: cap.copy() for model in models}
    probe = {model: np.ones(rays, dtype=bool) for model in models}
    at_cap = {model: np.zeros(rays, dtype=bool) for model in models}
    for _ in range(1 + widenings + levels):
        points = {}
        for model in models:
            run_at_cap = np.flatnonzero(probe[model])
            halve = np.flatnonzero(~probe[model] & (hi[model] - lo[model] > config.tolerance))
            points[model] = (np.concatenate([run_at_cap, halve]),
                             np.concatenate([cap[run_at_cap],
                                             0.5 * (lo[model][halve] + hi[model][halve])]))
        if not any(len(r) for r, _ in points.values()):
            break
        ok = evaluate(points)
        if ok is None:
            break
        grow = np.zeros(rays, dtype=bool)
        for model, (which, s) in points.items():
            good = ok[model]
            lo[model][which] = np.where(good, s, lo[model][which])
            hi[model][which] = np.where(good, hi[model][which], s)
            ran = probe[model][which]            # the runs at the search's end
            at_cap[model][which[ran]] = good[ran]
            probe[model][which[ran]] = False
            wants = which[ran & good]
            grow[wants[[reason[k] is None for k in wants]]] = True
        if grow.any():                           # double the brackets still converging
            which = np.flatnonzero(grow)
            widen(which, np.minimum(2 * scanned[which], config.s_max))
            for model in models:
                more = np.flatnonzero(grow & at_cap[model])
                fresh = more[cap[more] > lo[model][more]]
                hi[model][more] = np.maximum(cap[more], lo[model][more])
                probe[model][fresh] = True
                at_cap[model][fresh] = False
    seg = None
    if not schedule.stopped:
        checks = {model: (np.tile(every, len(SEGMENT_CHECKS)),
                          np.concatenate([f * lo[model] for f in SEGMENT_CHECKS]))
                  for model in models}
        seg = evaluate(checks)
    for model in models:
        result.radius[model] = lo[model]
        result.bracket_high[model] = hi[model]
        result.capped[model] = at_cap[model]
        if seg is None:
            result.not_monotone[model] = []
        else:
            below = seg[model].reshape(len(SEGMENT_CHECKS), rays)
            result.not_monotone[model] = np.flatnonzero(~below.all(axis=0)
                                                        & (lo[model] > 0)).tolist()
    result.interrupted = schedule.stopped
    result.retries = schedule.retries
    if m.system().m:        # over the box the search spanned, in each axis
        reach = np.array([np.abs(cap * np.cos(angles)).max(), np.abs(cap * np.sin(angles)).max()])
        reach = np.where(reach > 0, 1.05 * reach, config.first_reach)
        result.singular = _singular_grid(vc, base, scales, names, region, a, b, reach)
    result.timings["total"] = time.perf_counter() - t0
    return result


def _singular_grid(vc: SweepConfig, base, scales, names, region, a, b, reach, n: int = 61):
    """Condition (3) of the initial state on a grid of the plane (n x n, physical
    deviations from -reach h to +reach h in each axis: the study's widest search): (x, y,
    conditioning), NaN where the loop cannot close."""
    m = vc.mechanism
    xs = np.linspace(-reach[0] * scales[0], reach[0] * scales[0], n)
    ys = np.linspace(-reach[1] * scales[1], reach[1] * scales[1], n)
    X, Y = np.meshgrid(xs, ys)
    pts = np.tile(base, (n * n, 1))
    pts[:, names.index(region[a].name)] += X.ravel()
    pts[:, names.index(region[b].name)] += Y.ravel()
    nm = numeric_model(m)
    p = m.model.parameter_vector(vc.params)
    cond = np.full(n * n, np.nan)
    for k in range(0, n * n, n):            # a grid row per batch
        z0, _ = _starts(vc, pts[k:k + n])
        closed = np.isfinite(z0[:, 0])
        if closed.any():
            cond[k + np.flatnonzero(closed)] = conditioning(
                nm, z0[closed, :len(m.coordinates)], p, m.model.constraint_scale)
    return np.stack([X, Y, cond.reshape(n, n)])
