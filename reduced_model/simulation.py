"""Integrating one form of a :class:`NumericModel` under a zero-order-hold law.

A :class:`FormRunner` is the redundant (Shulgin) or the multiplier form of a
system with one parameter vector: its right-hand side, the scheme that integrates
it at a given step, and the compiled period kernel (numba) when there is one.

Schemes: classical RK4 while the step times the stiffest actuator pole (an
armature's -Ra/La) stays within :data:`RK4_STIFFNESS`, ETDRK4 beyond it, which
integrates that pole exactly at any step (both fourth order; classical RK4 is
ETDRK4 with no linear part, :mod:`reduced_model.integrators`). A system whose forces
have kinks (a clamp) runs with every crossing located, so both keep their order
(:func:`~reduced_model.integrators.located_step`).

A runner with ``limits`` (a :class:`~reduced_model.unilateral.LimitRows`) integrates its
form as a hybrid system: the limits are unilateral constraints, with located impacts,
contact phases and releases (:mod:`reduced_model.unilateral`); the free cases still take
the batched step of the form. A runner with ``friction`` (a
:class:`~reduced_model.dry_friction.FrictionRows`, which carries the limits too) integrates
dry friction as switching rows (:mod:`reduced_model.dry_friction`). Complex (sensitivity)
runs ignore the limits and the friction. (A system with limits or friction and kinks: the
hybrid steps do not locate the kinks' crossings.)
"""

from __future__ import annotations

import os

import numpy as np
import sympy as sp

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
        # Actuator states with a range (MuJoCo's actrange): the projected ODE, stepped
        # by reduced_model.projection with its switches located; their runs take the
        # compiled period and redo the rows at or across a bound (period_kernel).
        ranged = [(int(numeric.layout.act[k]), r)
                  for k, r in enumerate(numeric.system.actuator_ranges) if r is not None]
        self.ranged = tuple(ranged)
        self.locate_switches = True
        self._holding_inputs = None
        if ranged:
            from .projection import projected_rhs
            self._projected = projected_rhs(self._rhs, [k for k, _ in ranged],
                                            [r for _, r in ranged])
            self._holding_inputs = self._inputs_holding(ranged)
        #: The unilateral rows (None: the form has no limits).
        self.limits = limits if limits is not None and limits.rows else None
        #: The dry-friction rows, with the limits (None: no friction).
        self.friction = friction if friction is not None and friction.kf else None

    def _inputs_holding(self, ranged):
        """Per ranged state, the one input its rate is affine in and that enters nothing
        else (checked on the generated right-hand side at a generic state), or None when
        some ranged state has no such input. A state held at its bound is then the
        unprojected ODE's with that input set where the rate is zero (period_kernel)."""
        s = self.system
        out = []
        for (k, _), x, rate, r in zip(
                ranged, [x for x, r in zip(s.actuator_states, s.actuator_ranges) if r],
                [e for e, r in zip(s.actuator_rates, s.actuator_ranges) if r], ranged):
            used = [j for j, u in enumerate(s.inputs) if u in sp.sympify(rate).free_symbols]
            if len(used) != 1 or sp.diff(rate, s.inputs[used[0]], 2) != 0:
                return None
            out.append(used[0])
        rng = np.random.default_rng(0)
        dim, nu = len(self.linear), len(s.inputs)        # the form's own state
        z = 0.1 * rng.standard_normal((2, dim))
        u = 0.1 * rng.standard_normal((2, nu))
        base = np.asarray(self._rhs(z.astype(self.p.dtype), u.astype(self.p.dtype)))
        for (k, _), j in zip(ranged, out):
            du = u.copy()
            du[:, j] += 1.0
            moved = np.asarray(self._rhs(z.astype(self.p.dtype), du.astype(self.p.dtype)))
            if not (np.all(np.isfinite(base)) and np.all(np.isfinite(moved))):
                return None
            changed = np.flatnonzero(np.any(moved != base, axis=0))
            if changed.tolist() != [k]:
                return None
        return tuple(out)

    @property
    def system(self):
        return self.numeric.system

    def rhs(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self.ranged:
            return self._projected(z, u, None)
        return self._rhs(z, u)

    def _rhs(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self.multiplier_form:
            return self.numeric.multiplier_rhs(z, u, self.p)
        return self.numeric.redundant_rhs(z, u, self.p)

    def stepper_factory(self):
        """The stepper class integrate_zoh uses: ETDRK4, or for a system with ranged
        actuator states the projected one (:mod:`reduced_model.projection`)."""
        if not self.ranged:
            return None
        from .projection import ProjectedStepper
        index, ranges = [k for k, _ in self.ranged], [r for _, r in self.ranged]

        def make(_rhs, linear, h):
            return ProjectedStepper(self._rhs, linear, h, index, ranges,
                                    locate=self.locate_switches)
        return make

    def stepper(self, h: float, scheme: str = "etdrk4"):
        """This form's stepper of step `h` (``step(z, u)``): ETDRK4 (`scheme` "etdrk4"),
        classical RK4 ("rk4"), or for a system with ranged actuator states the projected
        one of that scheme (:mod:`reduced_model.projection`), as :meth:`simulate` steps."""
        if scheme not in SCHEMES:
            raise ValueError(f"scheme={scheme!r}: valid schemes {', '.join(SCHEMES)}")
        linear = np.zeros_like(self.linear) if scheme == "rk4" else self.linear
        return (self.stepper_factory() or ETDRK4)(self.rhs, linear, h)

    def step(self, z: np.ndarray, u: np.ndarray, h: float, scheme: str = "etdrk4"
             ) -> np.ndarray:
        """One step of size `h` of rows `z` under inputs `u` (:meth:`stepper`)."""
        key = (float(h), scheme, self.locate_switches)
        cache = self.__dict__.setdefault("_steppers", {})
        if key not in cache:
            cache[key] = self.stepper(h, scheme)
        return cache[key].step(z, u)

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
        inside a compiled stretch or alone) is in numba's on-disk cache; True when the
        runner uses no kernels (REDUCED_MODEL_KERNELS=0: nothing to compile)."""
        if os.environ.get("REDUCED_MODEL_KERNELS", "1") == "0":
            return True
        name = "multiplier_period_rk4" if self.multiplier_form else "redundant_period_rk4"
        return is_compiled(self.system, self.numeric.state_order, name)

    def period_kernel(self):
        """The compiled ETDRK4 period of this form (its classical RK4 variant where the
        linear part is zero), or None (the NumPy path; also with REDUCED_MODEL_KERNELS=0).

        With ranged actuator states it takes the projected stepper (:meth:`stepper`) and
        runs the compiled period, which integrates the unprojected ODE, on every row: a
        state held at its bound (its rate there pointing out) with its input set where
        its rate is zero (:meth:`_inputs_holding`) and set back to the bound after; the
        rows with a ranged state neither so held nor strictly inside its range at both
        the period's start and end (leaving or crossing a bound, non-finite) are redone
        in NumPy by the stepper. A ranged rate depends on its own state and the held input only
        (ConstrainedSystem), so the state is monotone over the period: inside at both
        ends is inside throughout, where the projected ODE is the unprojected one."""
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
        if not self.ranged:
            return run

        holding = self._holding_inputs

        def ranged_run(z, u, nsteps, st):
            start = np.array(z, copy=True)      # the kernels step z in place
            a = start[:, st.idx].real
            held = np.zeros(a.shape, dtype=bool)
            uk = u
            rows = np.flatnonzero(np.any((a == st.lo) | (a == st.hi), axis=1))
            if holding is not None and rows.size:
                # A state at its bound with its rate pointing out is held there over the
                # period (its rate depends on it and its held input only): the compiled
                # period runs it with that input set where the rate is zero (the rate is
                # affine in it and it enters nothing else), the state set back after.
                rate = np.asarray(self._rhs(start[rows], u[rows]))[:, st.idx]
                ar = a[rows]
                held[rows] = (((ar == st.hi) & (rate.real > 0))
                              | ((ar == st.lo) & (rate.real < 0)))
                if held.any():
                    uk = np.array(u, copy=True)
                    for j, col in enumerate(holding):
                        hr = np.flatnonzero(held[:, j])
                        if hr.size == 0:
                            continue
                        r0 = rate[np.searchsorted(rows, hr), j]
                        up = np.array(u[hr], copy=True)
                        up[:, col] += 1.0
                        r1 = np.asarray(self._rhs(start[hr], up))[:, st.idx[j]]
                        uk[hr, col] = u[hr, col] - r0 / (r1 - r0)
            z1 = run(z, np.ascontiguousarray(uk), nsteps, st)
            if held.any():
                bound = np.where(a == st.hi, st.hi, st.lo)
                z1[:, st.idx] = np.where(held, bound, z1[:, st.idx])
            inside = (st.inside(start) & st.inside(z1)) | held
            redo = np.flatnonzero(~inside.all(axis=1))
            if redo.size:
                zr, ur = start[redo], u[redo]
                for _ in range(nsteps):
                    zr = st.step(zr, ur)
                z1[redo] = zr
            return z1
        return ranged_run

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
        if (self.complex or not isinstance(law, StateFeedback) or self.ranged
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
        switching = self.switching if self.numeric.kinks else None
        # A right-hand side with kinks runs period by period, every crossing located.
        stretch = (None if law is None or health is None or switching is not None
                   else self.interval_kernel(law))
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
                             period_kernel=self.period_kernel(),
                             stepper=self.stepper_factory(), switching=switching)

    def switching(self, z: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The switching functions of the right-hand side's kinks at form states `z`
        (:meth:`NumericModel.switching`), for the crossings' location."""
        return self.numeric.switching(z, u, self.p.real, multiplier_form=self.multiplier_form)

    def energy(self, z: np.ndarray) -> np.ndarray:
        T, Pi = self.numeric.energy_parts(z, self.p, multiplier_form=self.multiplier_form)
        return T + Pi
