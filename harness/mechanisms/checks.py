"""A declaration checked on arrival: its state table against the engine's statement and
against its MJCF, before anything runs (a table in the wrong order would start MuJoCo
from a torn-open loop and print mislabelled columns).

Each check raises :class:`~harness.mechanisms.base.MechanismError` with one line naming
the mismatch. It needs the engine's statement and MuJoCo's compiler only (the MJCF as the
declaration builds it, before the harness applies a setup). What is checked:

* the engine: the coordinates, rates and actuator states by name and in the engine's
  order; the independent ones first, as many as the engine's; the inputs one MuJoCo
  actuator each; the compared variables, the order scales and the region axes are
  state variables (the region's independent ones);
* the MJCF (when the mechanism has one): every coordinate's joint (or chain of joints,
  whose values add: a body nested on a turning one) exists, a hinge for an angle (rad)
  and a slide for a length (m), the chains determine the joints; a rate's joints are
  its coordinate's;
  every actuator state's actuator exists and has an activation; every input's
  actuator exists; the model's degrees of freedom, joints less the rank of its
  equality constraints at qpos0 (where they hold), are the engine's independent ones;
  it has a MuJoCo setup to run.
"""

from __future__ import annotations

import numpy as np

from .base import Mechanism, MechanismError
from .state_map import addresses

__all__ = ["check_declaration"]


def _fail(mechanism: Mechanism, message: str):
    raise MechanismError(f"mechanism {mechanism.name!r}: {message}")


def _names(kind: str, table, expected, mechanism) -> None:
    got = [v.name for v in table]
    if got != list(expected):
        _fail(mechanism, f"its {kind} are ({', '.join(got) or 'none'}) but the engine's, in "
                         f"order, are ({', '.join(expected) or 'none'}): the state table must "
                         "list them by the engine's names in the engine's order")


def check_declaration(mechanism: Mechanism) -> None:
    s = mechanism.system()
    _names("coordinates", mechanism.coordinates, [str(q) for q in s.coordinates], mechanism)
    _names("rates", mechanism.rates, [str(s.velocities[q]) for q in s.coordinates], mechanism)
    _names("actuator states", mechanism.actuator_states, [str(x) for x in s.actuator_states],
           mechanism)
    flags = [v.independent for v in mechanism.coordinates]
    if flags != [True] * s.n + [False] * s.m:
        _fail(mechanism, f"its independent coordinates are "
                         f"({', '.join(v.name for v in mechanism.coordinates if v.independent)})"
                         f" but the engine's are ({', '.join(map(str, s.independent))})")
    for rate, coord in zip(mechanism.rates, mechanism.coordinates):
        if rate.independent != coord.independent:
            _fail(mechanism, f"rate {rate.name} is marked independent={rate.independent}, its "
                             f"coordinate {coord.name} independent={coord.independent}")
    names = set(mechanism.column)
    defaults = mechanism.defaults
    for kind, table in (("compared variable", defaults.compared),
                        ("order scale", {} if callable(defaults.order_scales)
                         else defaults.order_scales or {})):
        for name in table:
            if name not in names:
                _fail(mechanism, f"{kind} {name!r} is not in the state table "
                                 f"({', '.join(mechanism.state_names)})")
    if not defaults.compared:
        _fail(mechanism, "it compares no variable (SweepDefaults.compared is empty)")
    if defaults.rank_by is not None and defaults.rank_by not in defaults.compared:
        _fail(mechanism, f"rank_by={defaults.rank_by!r} is not a compared variable")
    if not callable(defaults.region):
        for axis in defaults.region:
            if axis.name not in mechanism.independent_names:
                _fail(mechanism, f"region axis {axis.name!r} is not an independent coordinate,"
                                 f" rate or actuator state ({', '.join(mechanism.independent_names)})")
    plant = mechanism.plant
    if mechanism.has_mujoco and s.inputs and len(plant.actuators) != len(s.inputs):
        _fail(mechanism, f"{len(plant.actuators)} MuJoCo actuators named for the engine's "
                         f"{len(s.inputs)} inputs ({', '.join(map(str, s.inputs))})")
    if mechanism.has_mujoco and not plant.setups:
        _fail(mechanism, "it has an MJCF but no MuJoCo setup (PlantSpec.setups is empty)")
    if mechanism.control is not None:
        controlled = list(mechanism.controlled_names)
        for name in mechanism.control.tolerances:
            if name not in controlled:
                _fail(mechanism, f"control tolerance {name!r} is not a controlled state "
                                 f"({', '.join(controlled)})")
        missing = [c for c in controlled if c not in mechanism.control.tolerances]
        if missing:
            _fail(mechanism, f"the control spec gives no tolerance for {', '.join(missing)}")
    if mechanism.has_mujoco:
        _check_mjcf(mechanism, s)


def _compiled(mechanism: Mechanism):
    """The declaration's MJCF for its default preset, compiled as the declaration builds
    it (the harness's setups change steps, solref and drives, not joints or actuators)."""
    plant, params = mechanism.plant, mechanism.preset()
    if plant.mjcf_spec is not None:
        return plant.mjcf_spec(params).compile()
    setup = plant.setups[0]
    return plant.build_model(params, setup.dt, setup.integrator.upper())


def _check_mjcf(mechanism: Mechanism, s) -> None:
    import mujoco
    try:
        model = _compiled(mechanism)
    except ValueError as exc:
        _fail(mechanism, f"its MJCF does not compile: {' '.join(str(exc).split())}")
    kinds = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}
    own_map = mechanism.plant.mujoco_state is not None
    for var in mechanism.coordinates:
        chain = var.joints
        if not chain and not own_map:
            _fail(mechanism, f"coordinate {var.name}: no joint named (and no mujoco_state "
                             "mapping of its own)")
        for joint in chain:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
            if jid < 0:
                if not own_map:
                    _fail(mechanism, f"coordinate {var.name}: the MJCF has no joint {joint!r}")
                continue
            kind = kinds.get(int(model.jnt_type[jid]), "other")
            want = {"rad": "hinge", "m": "slide"}.get(var.unit)
            if want is not None and kind != want:
                _fail(mechanism, f"coordinate {var.name} [{var.unit}] is on joint {joint!r}, "
                                 f"a {kind} (a {want} expected)")
    for rate, coord in zip(mechanism.rates, mechanism.coordinates):
        if rate.joints != coord.joints:
            _fail(mechanism, f"rate {rate.name} is on joint {rate.joint!r}, its coordinate "
                             f"{coord.name} on {coord.joint!r}")
    if not own_map:
        try:
            addresses(mechanism, model)
        except ValueError as exc:
            _fail(mechanism, str(exc).removeprefix(f"{mechanism.name}: "))
    for var in mechanism.actuator_states:
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, var.actuator or "")
        if aid < 0 or model.actuator_actadr[aid] < 0:
            _fail(mechanism, f"actuator state {var.name}: the MJCF has no actuator "
                             f"{var.actuator!r} with an activation")
    for name in mechanism.plant.actuators:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) < 0:
            _fail(mechanism, f"input actuator {name!r}: not in the MJCF")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rows = data.efc_type == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    if not rows.any() and s.m:
        _fail(mechanism, f"the engine has {s.m} constraints but the MJCF no active equality")
    if rows.any() and np.abs(data.efc_pos[rows]).max() < 1e-6:
        J = np.asarray(data.efc_J).reshape(data.nefc, model.nv)[rows] if data.nefc else None
        tol = mechanism.model.rank_tolerance * max(1.0, np.abs(J).max())
        rank = int(np.linalg.matrix_rank(J, tol=tol))
        dof = model.nv - rank
        if dof != s.n:
            _fail(mechanism, f"its MJCF has {model.nv} degrees of freedom less {rank} "
                             f"independent equality rows at qpos0 = {dof}, the engine "
                             f"{s.n} independent coordinates")
