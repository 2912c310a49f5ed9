"""Generic runs of any :class:`~harness.mechanisms.base.Mechanism`, open loop or under
its control law (:func:`control_law`, held over each control period on every model).

* :func:`assemble`: initial states on the constraint manifold F(q) = 0 by a
  Newton solve for the dependent coordinates on the engine's constraint
  Jacobian, and the dependent rates from (7), qdot_d = B qdot_i.
* :func:`simulate_reduced`: the engine's redundant (Shulgin) or multiplier form,
  classical RK4 at a fixed step (the compiled kernels when numba is there).
* :func:`simulate_mujoco`: the mechanism's MJCF on ``mujoco.batch.Batch``.

All return :class:`~harness.mechanisms.base.Trajectories` with every
coordinate, every rate and every actuator state (``Mechanism.state_names``), so the
models compare column by column.
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from reduced_model.fast_kernels import kernels_for
from reduced_model.integrators import ETDRK4, integrate_zoh, steps_per
from reduced_model.numeric import NumericModel

from .mechanisms.base import Mechanism, Trajectories

__all__ = ["numeric_model", "assemble", "simulate_reduced", "simulate_mujoco", "REDUCED_FORMS",
           "StateError", "REDUCED_ORDER"]

REDUCED_FORMS = ("redundant", "multipliers")
#: Classical RK4 (ETDRK4 with no linear part).
REDUCED_ORDER = 4
#: The largest h |c| allowed on an actuator state's linear pole (RK4's real-axis
#: stability limit is 2.785; the margin keeps the pole's error small).
RK4_STABLE = 2.5


class StateError(ValueError):
    """An initial state that cannot be assembled on the constraints."""


@lru_cache(maxsize=None)
def numeric_model(mechanism: Mechanism) -> NumericModel:
    system = mechanism.system()
    return NumericModel(system, system.coordinates + system.independent_velocities
                        + system.actuator_states)


def assemble(mechanism: Mechanism, params, q_independent, rates_independent,
             guess=None, *, actuators=None, tol: float = 1e-14,
             iterations: int = 60) -> np.ndarray:
    """Redundant-form states (batch x (2n+m+k)) from the independent coordinates and
    rates (batch x n each) and the actuator states (batch x k; default the nominal
    state's). The dependent coordinates solve F(q) = 0 by Newton's method from
    `guess` (batch x m; default the mechanism's nominal state), so the branch of
    assembly is the guess's."""
    nm = numeric_model(mechanism)
    s = nm.system
    n, m = s.n, s.m
    p = mechanism.parameter_vector(params)
    qi = np.atleast_2d(np.asarray(q_independent, dtype=float))
    vi = np.atleast_2d(np.asarray(rates_independent, dtype=float))
    batch = qi.shape[0]
    if guess is None or actuators is None:
        q0, _, x0 = mechanism.nominal_state(params)
    if guess is None:
        guess = np.broadcast_to(q0[n:], (batch, m))
    x = (np.broadcast_to(x0, (batch, len(x0))) if actuators is None
         else np.atleast_2d(np.asarray(actuators, dtype=float)))
    q, F = nm.close_constraints(np.concatenate([qi, np.array(guess, dtype=float)], axis=1), p,
                                tol=tol, iterations=iterations)
    bad = np.flatnonzero(~np.isfinite(F) | (F > 1e-10))
    if bad.size:
        k = int(bad[0])
        raise StateError(f"{mechanism.name}: the constraints cannot be closed at "
                         + ", ".join(f"{c.name}={float(v)!r}" for c, v in
                                     zip(mechanism.coordinates, qi[k]))
                         + f" (residual {F[k]:.3g} after Newton's method)")
    return np.concatenate([q, vi, x], axis=1)


def _columns(nm: NumericModel, z: np.ndarray, p, multiplier_form: bool) -> np.ndarray:
    """Every coordinate, every rate, every actuator state, from a form's state
    (batch x nsample x dim)."""
    lay = nm.layout
    flat = z.reshape(-1, z.shape[-1])
    q = flat[:, lay.coords]
    if multiplier_form:
        w = np.concatenate([flat[:, lay.vel_ind], flat[:, lay.vel_dep]], axis=1)
    else:
        w = nm.all_velocities(flat, p)
    return np.concatenate([q, w, flat[:, lay.act]], axis=1).reshape(z.shape[:-1] + (-1,))


def _zero_input(nm: NumericModel):
    nu = len(nm.system.inputs)
    return lambda t, z: np.zeros((z.shape[0], nu))


@lru_cache(maxsize=8)
def control_law(mechanism: Mechanism, params):
    """The mechanism's control law for `params` (its controller hook, designed once per
    parameter set and process), or None when it runs open loop."""
    if mechanism.controller is None:
        return None
    law = mechanism.controller(params)
    period = getattr(law, "control_period", None)
    if not (isinstance(period, (int, float)) and period > 0):
        raise ValueError(f"{mechanism.name}: the controller hook's law has control_period="
                         f"{period!r}; it must be a positive number of seconds")
    return law


def _inputs(law, t: float, z: np.ndarray, nu: int, name: str) -> np.ndarray:
    u = np.asarray(law(t, z), dtype=float)
    if u.shape != (z.shape[0], nu):
        raise ValueError(f"{name}: the control law returned shape {u.shape}; expected "
                         f"{(z.shape[0], nu)} (batch x inputs)")
    return u


def _check(mechanism: Mechanism, params, z: np.ndarray) -> np.ndarray:
    """The mechanism's failure reasons on reported columns ('' healthy)."""
    reason = np.asarray(mechanism.failure(params, z), dtype=object)
    if reason.shape != (z.shape[0],):
        raise ValueError(f"{mechanism.name}: the failure check returned shape {reason.shape}; "
                         f"expected ({z.shape[0]},)")
    return reason


def check_reduced_step(mechanism: Mechanism, params, step: float) -> None:
    """A ValueError when RK4 at `step` is beyond RK4_STABLE on an actuator state's pole."""
    nm = numeric_model(mechanism)
    poles = np.abs(nm.linear_coefficients(mechanism.parameter_vector(params)))
    if poles.size and step * poles.max() > RK4_STABLE:
        raise ValueError(f"step={step!r}: an actuator state's pole {poles.max():.4g} 1/s puts "
                         f"RK4 at h|c| = {step * poles.max():.3g}, beyond {RK4_STABLE} (its "
                         f"stability limit is 2.785); take a step <= "
                         f"{RK4_STABLE / poles.max():.3g} s")


def simulate_reduced(mechanism: Mechanism, form: str, params, z0: np.ndarray, *,
                     duration: float, sample_period: float, step: float,
                     progress=None) -> Trajectories:
    """Integrate redundant-form states `z0` (batch x (2n+m+k)) in `form` by RK4 at `step`,
    open loop or under the mechanism's control law."""
    if form not in REDUCED_FORMS:
        raise ValueError(f"model={form!r}: valid reduced models {', '.join(REDUCED_FORMS)}")
    nm = numeric_model(mechanism)
    p = mechanism.parameter_vector(params)
    multiplier_form = form == "multipliers"
    z0 = np.atleast_2d(np.asarray(z0, dtype=float))
    zi = nm.to_multiplier_state(z0, p) if multiplier_form else z0.copy()
    rhs = ((lambda z, u: nm.multiplier_rhs(z, u, p)) if multiplier_form
           else (lambda z, u: nm.redundant_rhs(z, u, p)))
    # Classical RK4: ETDRK4's scheme with no linear part, even where an actuator state
    # has one (REDUCED_ORDER; the step must then resolve its pole).
    linear = np.zeros(zi.shape[1])
    check_reduced_step(mechanism, params, step)
    law = control_law(mechanism, params)
    period = law.control_period if law is not None else sample_period
    substeps = steps_per(period, step, outer_name="control_period" if law else "sample_period",
                         inner_name="step")

    def columns(z):
        return _columns(nm, z[:, None, :], p, multiplier_form)[:, 0]
    nu = len(nm.system.inputs)
    controller = (_zero_input(nm) if law is None else
                  (lambda t, z: _inputs(law, t, columns(z), nu, mechanism.name)))
    def check(z):
        # The mechanism's check on the finite rows (a NaN row is failed already).
        reason = np.full(z.shape[0], "", dtype=object)
        ok = np.all(np.isfinite(z), axis=1)
        if ok.any():
            reason[ok] = _check(mechanism, params, columns(z[ok]))
        return reason
    period_kernel = None
    module = (kernels_for(nm.system, nm.state_order)
              if os.environ.get("REDUCED_MODEL_KERNELS", "1") != "0" else None)
    if module is not None:
        fn = module.multiplier_period if multiplier_form else module.redundant_period

        def period_kernel(z, u, nsteps, st: ETDRK4):
            return fn(z, u, p, nsteps, st.c, st.E, st.E2, st.Q, st.f1, st.f2, st.f3)
    res = integrate_zoh(rhs, linear, zi, controller, duration=duration,
                        control_period=period, substeps=substeps, sample_period=sample_period,
                        check=None if mechanism.failure is None else check,
                        progress=progress, period_kernel=period_kernel)
    z = _columns(nm, res.z, p, multiplier_form)
    return Trajectories(model=form, t=res.t, z=z, residual=_residual(nm, z, p),
                        failure=res.failure, failed_at=res.failed_at, steps=res.steps)


def _residual(nm: NumericModel, z: np.ndarray, p) -> np.ndarray:
    ncoord = len(nm.system.coordinates)
    q = z[..., :ncoord].reshape(-1, ncoord)
    with np.errstate(invalid="ignore"):
        return np.abs(nm.constraints(q, p)).max(axis=1).reshape(z.shape[:-1])


def joint_addresses(mechanism: Mechanism, model) -> tuple[np.ndarray, np.ndarray]:
    """qpos and qvel addresses of every coordinate's joint in `model`."""
    import mujoco
    qadr, vadr = [], []
    for var in mechanism.coordinates:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, var.joint)
        if jid < 0:
            raise ValueError(f"{mechanism.name}: the MJCF has no joint {var.joint!r} "
                             f"for coordinate {var.name}")
        qadr.append(model.jnt_qposadr[jid])
        vadr.append(model.jnt_dofadr[jid])
    return np.array(qadr), np.array(vadr)


def act_addresses(mechanism: Mechanism, model) -> np.ndarray:
    """``act`` addresses of every actuator state's MuJoCo actuator in `model`."""
    import mujoco
    out = []
    for var in mechanism.actuator_states:
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, var.actuator or "")
        if aid < 0 or model.actuator_actadr[aid] < 0:
            raise ValueError(f"{mechanism.name}: the MJCF has no actuator with an activation "
                             f"named {var.actuator!r} for actuator state {var.name}")
        out.append(model.actuator_actadr[aid])
    return np.array(out, dtype=int)


def mujoco_state(mechanism: Mechanism, params, model, z: np.ndarray):
    """qpos, qvel, act (batch rows) of reported states `z`: the mechanism's own
    mapping when it has one, else each coordinate's joint and actuator state's act."""
    if mechanism.mujoco_state is not None:
        return mechanism.mujoco_state(params, model, z)
    qadr, vadr = joint_addresses(mechanism, model)
    ncoord = len(mechanism.coordinates)
    n = z.shape[0]
    qpos = np.tile(model.qpos0, (n, 1))
    qpos[:, qadr] = z[:, :ncoord]
    qvel = np.zeros((n, model.nv))
    qvel[:, vadr] = z[:, ncoord:2 * ncoord]
    act = np.zeros((n, model.na))
    act[:, act_addresses(mechanism, model)] = z[:, 2 * ncoord:]
    return qpos, qvel, act


def _actuator_ids(mechanism: Mechanism, model, nu: int) -> np.ndarray:
    import mujoco
    if len(mechanism.actuators) != nu:
        raise ValueError(f"{mechanism.name}: {len(mechanism.actuators)} MuJoCo actuators named "
                         f"for {nu} engine inputs")
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in mechanism.actuators]
    missing = [a for a, i in zip(mechanism.actuators, ids) if i < 0]
    if missing:
        raise ValueError(f"{mechanism.name}: the MJCF has no actuator {missing[0]!r}")
    return np.array(ids)


def simulate_mujoco(mechanism: Mechanism, params, z0: np.ndarray, *, duration: float,
                    sample_period: float, dt: float, integrator: str | None = None,
                    nthread: int = 0, progress=None) -> Trajectories:
    """Run redundant-form states `z0` on the mechanism's MJCF (mujoco.batch.Batch).

    MuJoCo's joints start at the assembled coordinates and at every rate (the
    dependent ones from (7)). Under a control law, the actuators' ``ctrl`` is set
    from MuJoCo's own state at the start of every control period and held. Cases
    that produce NaN, a MuJoCo warning or the mechanism's failure are frozen and
    marked.
    """
    from mujoco import batch as mjbatch
    nm = numeric_model(mechanism)
    p = mechanism.parameter_vector(params)
    model = mechanism.build_model(params, dt, integrator or mechanism.mujoco_integrator)
    qadr, vadr = joint_addresses(mechanism, model)
    aadr = act_addresses(mechanism, model)
    start = _columns(nm, np.atleast_2d(z0)[:, None, :], p, False)[:, 0]
    n = start.shape[0]
    law = control_law(mechanism, params)
    period = law.control_period if law is not None else sample_period
    substeps = steps_per(period, dt, outer_name="control_period" if law else "sample_period",
                         inner_name="dt")
    per_sample = steps_per(sample_period, period, outer_name="sample_period",
                           inner_name="control_period")
    steps_per(duration, sample_period, outer_name="duration", inner_name="sample_period")
    periods = steps_per(duration, period, outer_name="duration", inner_name="control_period")
    sim = mjbatch.Batch(model, n, nthread=nthread)
    qpos, qvel, act = sim.bind("qpos"), sim.bind("qvel"), sim.bind("act")
    if law is not None:
        nu = len(nm.system.inputs)
        inputs = _actuator_ids(mechanism, model, nu)
        ctrl = sim.bind("ctrl")
    q0, v0, a0 = mujoco_state(mechanism, params, model, start)
    qpos[:], qvel[:] = q0, v0
    if model.na:
        act[:] = a0

    def state():
        return np.concatenate([np.asarray(qpos)[:, qadr], np.asarray(qvel)[:, vadr],
                               np.asarray(act)[:, aadr]], axis=1)
    Z = np.empty((n, periods // per_sample + 1, start.shape[1]))
    Z[:, 0] = start
    z = start.copy()
    failure = np.full(n, "", dtype=object)
    failed_at = np.full(n, np.nan)
    alive = np.ones(n, dtype=bool)
    for k in range(periods):
        if alive.any():
            if law is not None:
                u = np.array(ctrl)
                u[:, inputs] = _inputs(law, k * period, z, nu, mechanism.name)
                ctrl[:] = u
            sim.step(alive if not alive.all() else None, substeps)
        now = state()
        bad = alive & ~np.all(np.isfinite(now), axis=1)
        warned = alive & _warned(sim, model, n)
        marks = [(bad, "nan"), (warned & ~bad, "mujoco_warning")]
        if mechanism.failure is not None:
            reason = np.full(n, "", dtype=object)
            ok = alive & ~bad & ~warned
            if ok.any():
                reason[ok] = _check(mechanism, params, now[ok])
            marks.append((reason != "", None))
        for mask, label in marks:
            failure[mask] = reason[mask] if label is None else label
            failed_at[mask] = (k + 1) * period
        newly = np.zeros(n, dtype=bool)
        for mask, _ in marks:
            newly |= mask
        alive &= ~newly
        z[alive] = now[alive]                  # a failed case stays at its last healthy state
        if (k + 1) % per_sample == 0:
            Z[:, (k + 1) // per_sample] = z
        if progress is not None and (k + 1) % per_sample == 0:
            progress((k + 1) / periods)
    return Trajectories(model="mujoco", t=np.arange(Z.shape[1]) * sample_period, z=Z,
                        residual=_residual(nm, Z, p), failure=failure, failed_at=failed_at,
                        steps=periods * substeps)


def _warned(sim, model, n) -> np.ndarray:
    """Per case: has MuJoCo raised any warning since the start (counts in sim.warning)?"""
    return sim.warning[:, :, 1].sum(axis=1) > 0
