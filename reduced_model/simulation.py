"""Integrating one form of a :class:`NumericModel` under a zero-order-hold law.

A :class:`FormRunner` is the redundant (Shulgin) or the multiplier form of a
system with one parameter vector: its right-hand side, the scheme that integrates
it at a given step, and the compiled period kernel (numba) when there is one.

Schemes: classical RK4 while the step times the stiffest actuator pole (an
armature's -Ra/La) stays within :data:`RK4_STIFFNESS`, ETDRK4 beyond it, which
integrates that pole exactly at any step (both fourth order; classical RK4 is
ETDRK4 with no linear part, :mod:`reduced_model.integrators`).
"""

from __future__ import annotations

import os

import numpy as np

from .fast_kernels import is_compiled, kernels_for
from .integrators import INTEGRATOR_ORDER, ZOHResult, integrate_zoh
from .numeric import NumericModel

__all__ = ["FormRunner", "FORMS", "RK4_STIFFNESS", "RK4_UNSTABLE", "SCHEMES"]

FORMS = ("redundant", "multipliers")
SCHEMES = ("rk4", "etdrk4")

#: Classical RK4 is used while h * max|c| stays within this (its stability limit on
#: the negative real axis is 2.785; within 1.2 it is accurate on an armature pole,
#: which the stand's default 62.5 us step puts at 0.90, and a 10 % smaller La at 1.00).
RK4_STIFFNESS = 1.2
#: Beyond this h * max|c| classical RK4 is close to its stability limit: a model with
#: perturbed parameters there runs ETDRK4 whatever the true one uses.
RK4_UNSTABLE = 2.5


class FormRunner:
    """One form of `numeric` with parameter vector `p`, ready to integrate.

    States are the form's own (``numeric.state_order``, and for the multiplier form
    the dependent rates appended)."""

    def __init__(self, numeric: NumericModel, p: np.ndarray, form: str = "redundant"):
        if form not in FORMS:
            raise ValueError(f"form={form!r}: valid forms {', '.join(FORMS)}")
        self.numeric = numeric
        # A complex parameter vector carries a complex step (reduced_model.sensitivity):
        # the runs are then complex throughout, on the complex kernels; the linear part
        # ETDRK4 integrates exactly is the real one.
        self.complex = bool(np.iscomplexobj(p))
        self.p = np.asarray(p, dtype=complex if self.complex else float)
        self.form = form
        self.multiplier_form = form == "multipliers"
        self.linear = numeric.linear_coefficients(self.p.real,
                                                  multiplier_form=self.multiplier_form)
        self.order = INTEGRATOR_ORDER

    @property
    def system(self):
        return self.numeric.system

    def rhs(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self.multiplier_form:
            return self.numeric.multiplier_rhs(z, u, self.p)
        return self.numeric.redundant_rhs(z, u, self.p)

    def internal_state(self, z: np.ndarray) -> np.ndarray:
        """The form's state from a redundant-form state (batch rows)."""
        z = np.atleast_2d(z)
        return self.numeric.to_multiplier_state(z, self.p) if self.multiplier_form else z.copy()

    def stiffness(self, h: float) -> float:
        """h times the stiffest linear coefficient (RK4 is stable up to 2.785)."""
        return float(np.max(np.abs(self.linear), initial=0.0)) * h

    def integrator_for(self, h: float) -> str:
        """"rk4" while h times the stiffest pole is within RK4_STIFFNESS, else "etdrk4"."""
        return "rk4" if self.stiffness(h) <= RK4_STIFFNESS else "etdrk4"

    def kernel_compiled(self) -> bool:
        """Whether this form's compiled period is in numba's on-disk cache."""
        name = "multiplier_period" if self.multiplier_form else "redundant_period"
        return is_compiled(self.system, self.numeric.state_order, name)

    def period_kernel(self):
        """The compiled ETDRK4 period of this form, or None (the NumPy path; also with
        REDUCED_MODEL_KERNELS=0)."""
        if os.environ.get("REDUCED_MODEL_KERNELS", "1") == "0":
            return None
        module = kernels_for(self.system, self.numeric.state_order, self.complex)
        if module is None:
            return None
        kernel = module.multiplier_period if self.multiplier_form else module.redundant_period
        p = self.p

        def run(z, u, nsteps, st):
            return kernel(z, u, p, nsteps, st.c, st.E, st.E2, st.Q, st.f1, st.f2, st.f3)
        return run

    def simulate(self, z0: np.ndarray, controller, *, duration: float, control_period: float,
                 substeps: int, sample_period: float, scheme: str, check=None,
                 progress=None) -> ZOHResult:
        """Integrate form states `z0` (batch rows) under `controller(t, z) -> u` (on the
        form's states), held over each control period; `scheme` "rk4" or "etdrk4"."""
        if scheme not in SCHEMES:
            raise ValueError(f"scheme={scheme!r}: valid schemes {', '.join(SCHEMES)}")
        linear = np.zeros_like(self.linear) if scheme == "rk4" else self.linear
        return integrate_zoh(self.rhs, linear, z0, controller, duration=duration,
                             control_period=control_period, substeps=substeps,
                             sample_period=sample_period, check=check, progress=progress,
                             period_kernel=self.period_kernel())

    def energy(self, z: np.ndarray) -> np.ndarray:
        T, Pi = self.numeric.energy_parts(z, self.p, multiplier_form=self.multiplier_form)
        return T + Pi
