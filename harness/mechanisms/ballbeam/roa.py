r"""`harness roa`: where each model's closed loop holds, found along rays.

In a plane of two initial deviations from the equilibrium (default r - r0 and
theta - theta_eq, the others at the equilibrium), each ray at angle
:math:`\varphi` is the family of initial states
:math:`s\,(h_a\cos\varphi,\ h_b\sin\varphi)`, with :math:`h_a, h_b` the default
validate region's half-widths in those coordinates (so s = 1 is the edge of the
validate sweep; for r its reach beyond r0, the box being shorter on the hinge side). For every model, under the same LQR law, voltage limit and
control period as `harness validate`, the largest s from which the closed loop
still converges is found by bisection to ``tolerance`` in s. A case that leaves
the chute, diverges, or has not settled (``CONVERGED_WITHIN``) by the horizon
counts as not converging. The horizon follows from the closed loop's slowest
stable pole :math:`\sigma`: :math:`T = 10/|\sigma|` (a decay of e^-10 = 4.5e-5,
enough to bring the largest sampled deviation inside the settling band, plus the
saturated phase).

A ray is capped where the ball would start off the chute (0 < r < L); a ray that
converges up to its cap reports the cap (``capped``). Regions need not be
star-shaped: after the bisection, every ray's segment below its boundary is
checked at 1/4, 1/2 and 3/4 of it, and rays where it fails there are reported.

Cost: every bisection level is one batch per model across all rays (MuJoCo at
the plant's coarse timestep, the reduced models at their fine step), the batches
split in chunks over the sweep's executor.

Areas are in the plane's physical units (m rad by default), from the polar sums
:math:`A = \sum_k \tfrac12 s_k^2\,\Delta\varphi\,h_a h_b`; the symmetric
difference of two regions on the same rays is
:math:`\sum_k \tfrac12 |s_{a,k}^2 - s_{b,k}^2|\,\Delta\varphi\,h_a h_b`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from reduced_model.stand_control import LQRController
from reduced_model.stand_control import design as stand_design

from ... import executors
from ...comparison import chunks
from . import initial_states
from .validate import Design, Outcome, ValidateConfig, _outcome, simulate_mujoco, warm_up

__all__ = ["PLANE_COORDINATES", "RoaConfig", "RoaResult", "run_roa", "horizon_for"]

PLANE_COORDINATES = ("r", "rdot", "theta", "thetadot", "i")
#: Checks of the segment below a boundary, as fractions of it.
SEGMENT_CHECKS = (0.25, 0.5, 0.75)


@dataclass(frozen=True)
class RoaConfig:
    validate: ValidateConfig          # design, plant, steps, models (cases unused)
    plane: tuple[str, str] = ("r", "theta")
    rays: int = 32
    tolerance: float = 0.02           # in s (units of the validate region's half-widths)
    s_max: float = 3.0
    horizon: float | None = None      # None: from the slowest closed-loop pole

    @property
    def axes(self) -> tuple[int, int]:
        return tuple(PLANE_COORDINATES.index(c) for c in self.plane)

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
    cap: np.ndarray                    # rays: largest s on the chute
    radius: dict = field(default_factory=dict)       # model -> rays (s)
    capped: dict = field(default_factory=dict)       # model -> rays (bool)
    not_monotone: dict = field(default_factory=dict)  # model -> ray indices
    timings: dict = field(default_factory=dict)
    evaluations: int = 0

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
                         "not_monotone_rays": self.not_monotone[m]}
        disagreement = {}
        if "mujoco" in self.radius:
            ref = self.area("mujoco")
            for m in self.radius:
                if m != "mujoco":
                    disagreement[f"mujoco~{m}"] = {
                        "symmetric_difference_share": self.symmetric_difference("mujoco", m)
                        / ref if ref > 0 else None,
                        "rays_disagreeing": self.disagreeing_rays("mujoco", m)}
        return {"plane": list(self.config.plane), "rays": self.angles.tolist(),
                "scales": self.scales.tolist(), "units": "s (multiples of the validate "
                "region's half-widths along each plane axis); boundary in physical units",
                "tolerance": self.config.tolerance, "horizon": self.horizon,
                "slowest_pole": [self.slowest_pole.real, self.slowest_pole.imag],
                "cap": self.cap.tolist(), "models": models, "disagreement": disagreement}


def horizon_for(eigenvalues: np.ndarray) -> tuple[float, complex]:
    """10 / |Re| of the slowest stable closed-loop pole (the critical zero root aside)."""
    lam = np.asarray(eigenvalues)
    stable = lam[lam.real < -1e-9 * max(1.0, np.max(np.abs(lam)))]
    slowest = stable[np.argmax(stable.real)]
    return 10.0 / abs(slowest.real), complex(slowest)


# ----------------------------------------------------------------------------- tasks
def _converges(config: ValidateConfig, design_: Design, model: str, x5: np.ndarray,
               horizon: float) -> np.ndarray:
    """Per initial state (batch x 5): does `model`'s closed loop converge by `horizon`?
    MuJoCo at the plant's coarse timestep, a reduced model at its fine step."""
    from reduced_model.stand import StandModel, assemble_states
    p = config.params
    controller = LQRController(design_.equilibrium, design_.K, p.voltage_limit)
    kw = dict(duration=horizon, control_period=config.control_period,
              sample_period=config.sample_period)
    if model == "mujoco":
        tr = simulate_mujoco(p, assemble_states(p, x5), controller,
                             options=config.sim_options[0], nthread=config.nthread, **kw)
    else:
        m = StandModel(model, p, ball=config.ball)
        substeps = 2 * int(round(config.control_period / config.reduced_step))
        tr = m.simulate(m.assemble(x5), controller, substeps=substeps,
                        integrator=m.integrator_for(config.reduced_step), **kw)
    return _outcome(tr, design_.equilibrium.state, p).outcome == Outcome.CONVERGED.value


def run_roa(config: RoaConfig, *, executor=None, reporter=None) -> RoaResult:
    vc = config.validate
    t0 = time.perf_counter()
    eq, des = stand_design(vc.params, vc.equilibrium, vc.r0,
                           q_weights=None if vc.q is None else np.asarray(vc.q),
                           r_weight=vc.r, ball=vc.ball)
    design_ = Design(eq, des.K, 0.1, 0)
    warm_up(executor, vc, design_, vc.models)
    horizon, slowest = horizon_for(des.closed_loop_eigenvalues)
    if config.horizon is not None:
        horizon = config.horizon
    horizon = vc.control_period * max(1, round(horizon / vc.control_period))
    horizon = vc.sample_period * max(1, round(horizon / vc.sample_period))
    region = initial_states.default_region(vc.params, eq.r)
    a, b = config.axes
    scales = np.array([region.half_widths[a], region.half_widths[b]])
    angles = config.angles
    direction = np.zeros((config.rays, 5))
    direction[:, a] = scales[0] * np.cos(angles)
    direction[:, b] = scales[1] * np.sin(angles)
    # Cap each ray where the ball would start off the chute (a margin of 1e-6 L).
    cap = np.full(config.rays, config.s_max)
    dr = direction[:, 0]
    lo_margin, hi_margin = eq.r - 1e-6 * vc.params.L, vc.params.L * (1 - 1e-6) - eq.r
    with np.errstate(divide="ignore"):
        cap = np.where(dr > 0, np.minimum(cap, hi_margin / dr), cap)
        cap = np.where(dr < 0, np.minimum(cap, lo_margin / -dr), cap)
    result = RoaResult(config=config, angles=angles, scales=scales, horizon=horizon,
                       slowest_pole=slowest, cap=cap)
    models = [m for m in vc.models]
    levels = int(np.ceil(np.log2(config.s_max / config.tolerance))) + 2
    total = levels + 1
    done = [0]

    def evaluate(points: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
        """model -> (rays, s) -> converged; one batch per model (MuJoCo's in two chunks)."""
        futures = []
        for m, (rays, s) in points.items():
            if not len(s):
                continue
            x5 = eq.state[:5] + s[:, None] * direction[rays]
            for ids in chunks(len(s), max(1, -(-len(s) // 2)) if m == "mujoco" else len(s)):
                args = (vc, design_, m, x5[ids], horizon)
                futures.append((m, ids, executors.submit(executor, _converges, *args)))
        out = {m: np.zeros(len(s), dtype=bool) for m, (_, s) in points.items()}
        for m, ids, f in futures:
            out[m][ids] = f.result()
        result.evaluations += sum(len(s) for _, s in points.values())
        done[0] += 1
        if reporter:
            reporter("rays", min(1.0, done[0] / total))
        return out

    every = np.arange(config.rays)
    hi = {m: cap.copy() for m in models}
    at_cap = evaluate({m: (every, cap.copy()) for m in models})
    lo = {m: np.where(at_cap[m], cap, 0.0) for m in models}
    for _ in range(levels):
        open_rays = {m: np.flatnonzero(hi[m] - lo[m] > config.tolerance) for m in models}
        if not any(len(v) for v in open_rays.values()):
            break
        mids = {m: (r, 0.5 * (lo[m][r] + hi[m][r])) for m, r in open_rays.items()}
        ok = evaluate(mids)
        for m, (r, s) in mids.items():
            lo[m][r] = np.where(ok[m], s, lo[m][r])
            hi[m][r] = np.where(ok[m], hi[m][r], s)
    checks = {m: (np.tile(every, len(SEGMENT_CHECKS)),
                  np.concatenate([f * lo[m] for f in SEGMENT_CHECKS])) for m in models}
    seg = evaluate(checks)
    for m in models:
        result.radius[m] = lo[m]
        result.capped[m] = at_cap[m]
        below = seg[m].reshape(len(SEGMENT_CHECKS), config.rays)
        result.not_monotone[m] = np.flatnonzero(~below.all(axis=0) & (lo[m] > 0)).tolist()
    result.timings["total"] = time.perf_counter() - t0
    return result

