"""The stand's reduced models, ready to simulate in the paper's state order.

Three models, one interface (:class:`StandModel`):

=============  ===============================================  ===========
model          equations                                        state dim
=============  ===============================================  ===========
redundant      Shulgin's form (8) + armature circuit (14)       2n+m+1 = 6
multipliers    Lagrange with multipliers (6) + (14), Lyapunov   2n+3m+1 = 8
linearized     (8) with the textbook constraint alpha = d/L th  6
=============  ===============================================  ===========

States go in and come out in the order of :data:`reduced_model.ballbeam.STATE_NAMES`
(r, r_dot, theta, theta_dot, i, alpha). The reported ``residual`` is F(q) of
the paper's (1) for every model: zero up to integration error for the exact
ones, and the textbook model's own geometric error for ``linearized``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import ballbeam as bb
from .fast_kernels import is_compiled, kernels_for
from .integrators import INTEGRATOR_ORDER, ZOHResult, integrate_zoh
from .numeric import NumericModel
from .params import StandParameters

__all__ = ["MODEL_KINDS", "StandModel", "StateError", "assemble_states"]

MODEL_KINDS = ("redundant", "multipliers", "linearized")


#: Classical RK4 is used while h * max|c| stays within this (its stability limit on
#: the negative real axis is 2.785; within 1.2 it is accurate on the armature pole,
#: which the default 62.5 us step puts at 0.90, and a 10 % smaller La at 1.00).
RK4_STIFFNESS = 1.2


class StateError(ValueError):
    """An initial state that cannot be assembled; the message names the value."""


@lru_cache(maxsize=None)
def _numeric(ball: str, constraint: str) -> NumericModel:
    return NumericModel(bb.stand_system(ball, constraint), bb.STATE_SYMBOLS)


def assemble_states(params: StandParameters, x5: np.ndarray, *,
                    constraint: str = "exact") -> np.ndarray:
    """Full states (batch x 6) from ``batch x 5`` (r, r_dot, theta, theta_dot, i).

    alpha is solved from the constraint on the assembly branch through the
    chosen equilibrium. Rejects states whose loop cannot close or whose ball
    is off the chute.
    """
    x5 = np.atleast_2d(np.asarray(x5, dtype=float))
    if x5.shape[1] != 5:
        raise StateError(f"initial states must have 5 columns (r, r_dot, theta, theta_dot, i), "
                         f"got shape {x5.shape}")
    r, theta = x5[:, 0], x5[:, 2]
    bad = np.flatnonzero((r < 0) | (r > params.L))
    if bad.size:
        raise StateError(f"r={float(r[bad[0]])!r}: the ball must be on the chute, 0 <= r <= L={params.L}")
    if constraint == "linearized":
        alpha = params.d / params.L * theta
    else:
        # The branch from the closed form, then the engine's generic Newton on F(q) = 0
        # (the same assembly every mechanism gets, harness.runs.assemble).
        alpha = bb.chute_angle_closed_form(params, theta)
        bad = np.flatnonzero(~np.isfinite(alpha))
        if bad.size:
            raise StateError(f"theta={float(theta[bad[0]])!r}: the loop cannot close at this wheel angle")
        q, _ = _numeric("paper", "exact").close_constraints(
            np.column_stack([r, theta, alpha]), bb.parameter_vector(params, "paper"))
        alpha = q[:, 2]
    z = np.empty((x5.shape[0], 6))
    z[:, [0, 1, 2, 3, 4]] = x5
    z[:, 5] = alpha
    return z


@dataclass
class StandTrajectories:
    """Sampled trajectories in the paper's order, batch x nsample x 6, plus extras."""

    model: str
    t: np.ndarray
    z: np.ndarray          # batch x nsample x 6
    e: np.ndarray          # batch x nsample (drive voltage held from each sample on)
    residual: np.ndarray   # batch x nsample, F(q) of (1), m^2
    failure: np.ndarray    # batch, '' | 'nan' | 'left_beam'
    failed_at: np.ndarray  # batch, s (NaN when healthy)
    steps: int


class StandModel:
    """One reduced model of the stand with a parameter set."""

    def __init__(self, kind: str, params: StandParameters, *, ball: str = "paper"):
        if kind not in MODEL_KINDS:
            raise ValueError(f"model={kind!r}: valid models {', '.join(MODEL_KINDS)}")
        self.kind = kind
        self.params = params
        self.ball = ball
        self.constraint = "linearized" if kind == "linearized" else "exact"
        self.numeric = _numeric(ball, self.constraint)
        self.p = bb.parameter_vector(params, ball)
        self.multiplier_form = kind == "multipliers"
        self.linear = self.numeric.linear_coefficients(self.p, multiplier_form=self.multiplier_form)
        self.order = INTEGRATOR_ORDER

    @property
    def system(self):
        return self.numeric.system

    @property
    def dimension(self) -> int:
        dims = self.system.dimensions
        return dims["multipliers_total" if self.multiplier_form else "redundant_total"]

    def rhs(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self.multiplier_form:
            return self.numeric.multiplier_rhs(z, u, self.p)
        return self.numeric.redundant_rhs(z, u, self.p)

    def internal_state(self, z6: np.ndarray) -> np.ndarray:
        z6 = np.atleast_2d(z6)
        return self.numeric.to_multiplier_state(z6, self.p) if self.multiplier_form else z6.copy()

    def assemble(self, x5) -> np.ndarray:
        return assemble_states(self.params, x5, constraint=self.constraint)

    def check(self, z: np.ndarray) -> np.ndarray:
        r = z[:, 0]
        return np.where((r < 0) | (r > self.params.L), "left_beam", "").astype(object)

    def integrator_for(self, h: float) -> str:
        """The scheme for step `h`: classical RK4 ("rk4") while h times the stiffest
        linear coefficient (the armature pole, -Ra/La) is within RK4_STIFFNESS, else
        ETDRK4 ("etdrk4", which integrates that pole exactly at any step). Both are
        fourth order; at the stand's default steps RK4 is the more accurate (its own
        error on theta 7e-11 rad at 62.5/31.25 us, ETDRK4's 2e-8 rad at half those
        steps, 128 cases x 2 s)."""
        return "rk4" if self.stiffness(h) <= RK4_STIFFNESS else "etdrk4"

    def stiffness(self, h: float) -> float:
        """h times the stiffest linear coefficient (RK4 is stable up to 2.785)."""
        return float(np.max(np.abs(self.linear))) * h

    def simulate(self, z0: np.ndarray, controller, *, duration: float, control_period: float,
                 substeps: int, sample_period: float, progress=None,
                 integrator: str | None = None) -> StandTrajectories:
        """Integrate a batch of full states (batch x 6) under a ZOH controller.

        `controller(t, z6)` returns drive voltages, ``batch x 1``. `integrator` is
        "rk4" or "etdrk4" (default: :meth:`integrator_for` this step; a study at two
        steps passes the coarse step's choice to both, so both use one scheme).
        """
        integrator = integrator or self.integrator_for(control_period / substeps)
        if integrator not in ("rk4", "etdrk4"):
            raise ValueError(f"integrator={integrator!r}: valid values rk4, etdrk4")
        # Classical RK4 is ETDRK4 with no linear part.
        linear = np.zeros_like(self.linear) if integrator == "rk4" else self.linear
        zi = self.internal_state(z0)
        ctrl = (lambda t, z: controller(t, z[:, :6])) if self.multiplier_form else controller
        res: ZOHResult = integrate_zoh(self.rhs, linear, zi, ctrl, duration=duration,
                                       control_period=control_period, substeps=substeps,
                                       sample_period=sample_period, check=self.check,
                                       progress=progress, period_kernel=self._period_kernel())
        z = res.z[..., :6]
        residual = bb.constraint_residual(self.params, z[..., 2], z[..., 5])
        return StandTrajectories(model=self.kind, t=res.t, z=z, e=res.u[..., 0],
                                 residual=residual, failure=res.failure,
                                 failed_at=res.failed_at, steps=res.steps)

    def kernel_compiled(self) -> bool:
        """Whether this model's compiled period is in numba's on-disk cache."""
        name = "multiplier_period" if self.multiplier_form else "redundant_period"
        return is_compiled(self.system, bb.STATE_SYMBOLS, name)

    def _period_kernel(self):
        """The compiled ETDRK4 period of this model's form, or None (NumPy path).

        Set REDUCED_MODEL_KERNELS=0 to force the NumPy path.
        """
        if os.environ.get("REDUCED_MODEL_KERNELS", "1") == "0":
            return None
        module = kernels_for(self.system, bb.STATE_SYMBOLS)
        if module is None:
            return None
        kernel = module.multiplier_period if self.multiplier_form else module.redundant_period
        p = self.p

        def run(z, u, nsteps, st):
            return kernel(z, u, p, nsteps, st.c, st.E, st.E2, st.Q, st.f1, st.f2, st.f3)
        return run

    def energy(self, z: np.ndarray) -> np.ndarray:
        T, Pi = self.numeric.energy_parts(z, self.p, multiplier_form=self.multiplier_form)
        return T + Pi

