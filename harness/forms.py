"""A mechanism's reduced models as the engine derives them: which there are, their
systems, their numeric functions and their integrators (each derived and generated once
per system in a process, and cached on disk by the engine).

The reduced models of a mechanism are the two exact forms of its statement
(:data:`~reduced_model.simulation.FORMS`: Shulgin's redundant form and the multiplier
form) and its variants (further statements on the same coordinates, run in redundant
form); :func:`all_models` adds MuJoCo, and MuJoCo at a file's own settings.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from reduced_model.constrained_system import RedundantForm
from reduced_model.numeric import NumericModel
from reduced_model.simulation import FORMS, RK4_UNSTABLE, FormRunner
from reduced_model.unilateral import LimitRows

from .mechanisms.base import Mechanism, MechanismError

__all__ = ["FORMS", "REDUCED_ORDER", "model_system", "reduced_models", "all_models",
           "numeric_model", "redundant_form", "runner", "limit_rows", "friction_rows", "scheme_for",
           "columns_of"]

#: Classical RK4 and ETDRK4 are both fourth order.
REDUCED_ORDER = 4


@lru_cache(maxsize=None)
def _numeric(system) -> NumericModel:
    return NumericModel(system, system.coordinates + system.independent_velocities
                        + system.actuator_states)


@lru_cache(maxsize=None)
def redundant_form(system) -> RedundantForm:
    """A system's redundant form, derived symbolically once per process (for its
    equilibria and first approximations)."""
    return RedundantForm(system)


def model_system(mechanism: Mechanism, model: str = "redundant"):
    """The engine's statement a reduced model integrates: the mechanism's, or a variant's."""
    if model in FORMS:
        return mechanism.system()
    try:
        return mechanism.model.variants[model].system()
    except KeyError:
        raise MechanismError(f"model={model!r}: valid reduced models "
                             f"{', '.join(reduced_models(mechanism))}", argument="model") from None


def reduced_models(mechanism: Mechanism) -> tuple[str, ...]:
    return FORMS + tuple(mechanism.model.variants)


def all_models(mechanism: Mechanism) -> tuple[str, ...]:
    """Every model a validate of `mechanism` can run: MuJoCo, MuJoCo at the file's own
    settings (a mechanism with a ``file_setup``), the reduced models."""
    extra = ("mujoco_file",) if mechanism.plant.file_setup is not None else ()
    return ("mujoco",) + extra + reduced_models(mechanism)


def numeric_model(mechanism: Mechanism, model: str = "redundant") -> NumericModel:
    """The numeric functions of `model`'s system (cached per system)."""
    return _numeric(model_system(mechanism, model))


@lru_cache(maxsize=None)
def _limit_rows(nm: NumericModel, limits: tuple) -> LimitRows:
    return LimitRows(nm, limits)


def limit_rows(mechanism: Mechanism, model: str, params) -> LimitRows | None:
    """The unilateral rows of the mechanism's limits (``ModelSpec.limits``) on `model`'s
    coordinates, or None when it declares none."""
    if mechanism.model.limits is None:
        return None
    limits = tuple(mechanism.model.limits(params))
    return _limit_rows(numeric_model(mechanism, model), limits) if limits else None


@lru_cache(maxsize=None)
def _friction_rows(nm: NumericModel, friction: tuple, limits: tuple):
    from reduced_model.dry_friction import FrictionRows
    return FrictionRows(nm, friction, limits)


def friction_rows(mechanism: Mechanism, model: str, params):
    """The dry-friction rows (``ModelSpec.friction``) with the limits on `model`'s
    coordinates (:class:`reduced_model.dry_friction.FrictionRows`), or None when the
    mechanism declares no friction."""
    spec = getattr(mechanism.model, "friction", None)
    if spec is None:
        return None
    friction = tuple(spec(params))
    if not friction:
        return None
    limits = tuple(mechanism.model.limits(params)) if mechanism.model.limits else ()
    return _friction_rows(numeric_model(mechanism, model), friction, limits)


def runner(mechanism: Mechanism, model: str, params) -> FormRunner:
    """The integrator of reduced model `model` with `params` (a hybrid one when the
    mechanism declares limits or dry friction)."""
    return FormRunner(numeric_model(mechanism, model), mechanism.model.parameter_vector(params),
                      "multipliers" if model == "multipliers" else "redundant",
                      limits=limit_rows(mechanism, model, params),
                      friction=friction_rows(mechanism, model, params))


def scheme_for(mechanism: Mechanism, model: str, params, step: float, true_params=None) -> str:
    """The scheme of `model` at both of its steps (one scheme for both, or Richardson is
    meaningless): chosen at the coarse `step` from the true parameter set, so that an
    injected model error does not switch it (and the allowance with it) mid-study; ETDRK4
    only when the perturbed model would take RK4 near its stability limit."""
    base = runner(mechanism, model, params if true_params is None else true_params)
    scheme = base.integrator_for(step)
    if scheme == "rk4" and runner(mechanism, model, params).stiffness(step) > RK4_UNSTABLE:
        scheme = "etdrk4"
    return scheme


def columns_of(nm: NumericModel, z: np.ndarray, p, multiplier_form: bool) -> np.ndarray:
    """Every coordinate, every rate, every actuator state, from a form's states
    (... x dim)."""
    lay = nm.layout
    flat = z.reshape(-1, z.shape[-1])
    q = flat[:, lay.coords]
    if multiplier_form:
        w = np.concatenate([flat[:, lay.vel_ind], flat[:, lay.vel_dep]], axis=1)
    else:
        w = nm.all_velocities(flat, p)
    return np.concatenate([q, w, flat[:, lay.act]], axis=1).reshape(z.shape[:-1] + (-1,))
