"""Integrating one form of a :class:`NumericModel` under a zero-order-hold law.

A :class:`FormRunner` is the redundant (Shulgin) or the multiplier form of a
system with one parameter vector: its right-hand side, the scheme that integrates
it at a given step, and the compiled period kernel (numba) when there is one.

Schemes: classical RK4 while the step times the stiffest actuator pole (an
armature's -Ra/La) stays within :data:`RK4_STIFFNESS`, ETDRK4 beyond it, which
integrates that pole exactly at any step (both fourth order; classical RK4 is
ETDRK4 with no linear part, :mod:`reduced_model.integrators`).

A runner with ``limits`` (a :class:`~reduced_model.unilateral.LimitRows`) integrates its
form as a hybrid system: the limits are unilateral constraints, with located impacts,
contact phases and releases (:mod:`reduced_model.unilateral`); the free cases still take
the batched step of the form. A runner with ``friction`` (a
:class:`~reduced_model.dry_friction.FrictionRows`, which carries the limits too) integrates
dry friction as switching rows (:mod:`reduced_model.dry_friction`). Complex (sensitivity)
runs ignore the limits and the friction.
"""

from __future__ import annotations

import os

import numpy as np

from .fast_kernels import is_compiled, kernels_for
from .integrators import (ETDRK4, INTEGRATOR_ORDER, ZOHResult, integrate_zoh,
                          integrate_zoh_stretches)
from .numeric import NumericModel

__all__ = ["FormRunner", "FORMS", "RK4_FIRST", "RK4_STIFFNESS", "RK4_UNSTABLE", "SCHEMES"]

FORMS = ("redundant", "multipliers")
SCHEMES = ("rk4", "etdrk4")

#: Classical RK4 is used while h * max|c| stays within this (its stability limit on
#: the negative real axis is 2.785; within 1.2 it is accurate on an armature pole,
#: which the stand's default 62.5 us step puts at 0.90, and a 10 % smaller La at 1.00).
RK4_STIFFNESS = 1.2
#: Classical RK4's stiffness at which its Richardson error estimate still holds in a
#: pair of steps 4/3 apart: the stand's first pair (83.3 us, 62.5 us) puts the armature
#: pole at 1.20 and 0.90, and there the estimate is within 0.48-2.8 of the true error of
#: the finer run (32 cases x 2 s, against RK4 at a sixteenth of the step), as it is
#: within 0.13-2.3 for the pair (62.5 us, 31.25 us).
RK4_FIRST = 1.25
#: Beyond this h * max|c| classical RK4 is close to its stability limit: a model with
#: perturbed parameters there runs ETDRK4 whatever the true one uses.
RK4_UNSTABLE = 2.5


class FormRunner:
    """One form of `numeric` with parameter vector `p`, ready to integrate.

    States are the form's own (``numeric.state_order``, and for the multiplier form
    the dependent rates appended)."""

    def __init__(self, numeric: NumericModel, p: np.ndarray, form: str = "redundant",
                 limits=None, friction=None):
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
        #: The unilateral rows (None: the form has no limits).
        self.limits = limits if limits is not None and limits.rows else None
        #: The dry-friction rows, with the limits (None: no friction).
        self.friction = friction if friction is not None and friction.kf else None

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
        """Whether this form's compiled RK4 period (which every run at an RK4 step uses,
        inside a compiled stretch or alone) is in numba's on-disk cache."""
        name = "multiplier_period_rk4" if self.multiplier_form else "redundant_period_rk4"
        return is_compiled(self.system, self.numeric.state_order, name)

    def period_kernel(self):
        """The compiled ETDRK4 period of this form (its classical RK4 variant where the
        linear part is zero), or None (the NumPy path; also with REDUCED_MODEL_KERNELS=0)."""
        if os.environ.get("REDUCED_MODEL_KERNELS", "1") == "0":
            return None
        module = kernels_for(self.system, self.numeric.state_order, self.complex)
        if module is None:
            return None
        form = "multiplier" if self.multiplier_form else "redundant"
        kernel = getattr(module, f"{form}_period")
        kernel_rk4 = getattr(module, f"{form}_period_rk4")
        p = self.p

        def run(z, u, nsteps, st):
            if not np.any(st.c):
                return kernel_rk4(z, u, p, nsteps, st.Q, st.f1, st.f2, st.f3)
            return kernel(z, u, p, nsteps, st.c, st.E, st.E2, st.Q, st.f1, st.f2, st.f3)
        return run

    def law_indices(self, columns) -> np.ndarray | None:
        """The form's state indices of reported-state `columns` (coordinates, all
        velocities, actuator states: harness.runs.columns_of), or None when one of them is
        not a state of this form (a dependent velocity of the redundant form)."""
        lay = self.numeric.layout
        s = self.system
        nc, n, m = len(s.coordinates), s.n, s.m
        out = []
        for col in np.asarray(columns, dtype=int):
            if col < nc:
                out.append(lay.coords[col])
            elif col < nc + n:
                out.append(lay.vel_ind[col - nc])
            elif col < nc + n + m:
                if not self.multiplier_form:
                    return None
                out.append(lay.vel_dep[col - nc - n])
            else:
                out.append(lay.act[col - nc - n - m])
        return np.asarray(out, dtype=np.int64)

    def interval_kernel(self, law):
        """The compiled stretch of control periods under `law`, a
        :class:`~reduced_model.control.StateFeedback` on reported states, as
        ``run(z, nper, substeps, stepper) -> states after each period (nper x batch x
        dim)``; None without numba (or REDUCED_MODEL_KERNELS=0), for complex runs, and for
        any other law, which then runs period by period."""
        from .control import StateFeedback
        if (self.complex or not isinstance(law, StateFeedback)
                or os.environ.get("REDUCED_MODEL_KERNELS", "1") == "0"):
            return None
        idx = self.law_indices(law.columns)
        if idx is None or len(idx) == 0:
            return None
        module = kernels_for(self.system, self.numeric.state_order)
        if module is None:
            return None
        kernel = module.multiplier_interval if self.multiplier_form else module.redundant_interval
        p = self.p
        K, ref, u0, lo, hi = (np.ascontiguousarray(a, dtype=float) for a in (
            np.atleast_2d(law.K), law.reference, law.u0, law.lo, law.hi))

        def run(z, nper, nsteps, st):
            out = np.empty((nper,) + z.shape)
            return kernel(z, p, nper, nsteps, not np.any(st.c), st.c, st.E, st.E2, st.Q,
                          st.f1, st.f2, st.f3, K, idx, ref, u0, lo, hi, out)
        return run

    def simulate(self, z0: np.ndarray, controller, *, duration: float, control_period: float,
                 substeps: int, sample_period: float, scheme: str, check=None,
                 progress=None, law=None, health=None, probes=()) -> ZOHResult:
        """Integrate form states `z0` (batch rows) under `controller(t, z) -> u` (on the
        form's states), held over each control period; `scheme` "rk4" or "etdrk4".

        With `law` (the controller's law on reported states) and `health` (a pure,
        row-wise ``z -> (reason, condition (3))`` on the form's states) the periods run
        in compiled stretches when the law allows it (:meth:`interval_kernel`,
        :func:`~reduced_model.integrators.integrate_zoh_stretches`; the same result);
        otherwise period by period under `controller` and `check`. `probes` (a runner
        with limits): the delays at which each impact's rate change is also recorded
        (:func:`~reduced_model.unilateral.integrate_hybrid`)."""
        if scheme not in SCHEMES:
            raise ValueError(f"scheme={scheme!r}: valid schemes {', '.join(SCHEMES)}")
        linear = np.zeros_like(self.linear) if scheme == "rk4" else self.linear
        if self.friction is not None and not self.complex:
            from .dry_friction import FrictionStepper, integrate_friction
            stepper = FrictionStepper(self.numeric, self.p, self.friction,
                                      multiplier_form=self.multiplier_form, rhs=self.rhs,
                                      linear=linear, h=control_period / substeps)
            return integrate_friction(stepper, z0, controller, duration=duration,
                                      control_period=control_period, substeps=substeps,
                                      sample_period=sample_period, check=check,
                                      progress=progress, probes=probes)
        if self.limits is not None and not self.complex:
            from .unilateral import HybridStepper, integrate_hybrid
            stepper = HybridStepper(self.numeric, self.p, self.limits,
                                    multiplier_form=self.multiplier_form, rhs=self.rhs,
                                    linear=linear, h=control_period / substeps)
            return integrate_hybrid(stepper, z0, controller, duration=duration,
                                    control_period=control_period, substeps=substeps,
                                    sample_period=sample_period, check=check,
                                    progress=progress, period_kernel=self.period_kernel(),
                                    probes=probes)
        stretch = None if law is None or health is None else self.interval_kernel(law)
        if stretch is not None and sample_period >= control_period:
            return integrate_zoh_stretches(
                stretch, lambda z: controller(0.0, z), z0, duration=duration,
                control_period=control_period, substeps=substeps,
                sample_period=sample_period,
                stepper=ETDRK4(self.rhs, linear, control_period / substeps), health=health,
                progress=progress)
        return integrate_zoh(self.rhs, linear, z0, controller, duration=duration,
                             control_period=control_period, substeps=substeps,
                             sample_period=sample_period, check=check, progress=progress,
                             period_kernel=self.period_kernel())

    def energy(self, z: np.ndarray) -> np.ndarray:
        T, Pi = self.numeric.energy_parts(z, self.p, multiplier_form=self.multiplier_form)
        return T + Pi
