"""A validate run's sweep identity: what makes two runs the same sweep, stored in its
summary.json (``sweep_identity``) so that ``harness compare`` can match a renamed or re-tuned
file by what it is rather than by its name.

Five parts, each compared on its own so that a refusal can say which differs:

* ``structure``: the model. For a mechanism imported from an MJCF, its compiled MuJoCo
  model's static data (the body tree, the joints' types, axes, ranges, springs, damping and
  armature, the masses and inertias, the equalities' types and anchors, the tendons, the
  actuators' transmissions, gears, gains and ranges, gravity), a hash per section and a
  readable summary; for a registered mechanism, its name, its parameter values and its model
  options. Numbers are rounded to 9 significant digits (and below 1e-12 to 0), so round-off
  (another MuJoCo, another platform) does not break equality. What a comparison pins is left
  out: the timestep, the integrator, solref/solimp, the solver and MuJoCo's version, and the
  names of the file, the model and its bodies.
* ``cases``: a hash of the initial states (and, to read, their count, sampler, seed, CSV).
* ``duration``: the horizon, in s.
* ``controls``: what drives the model: a designed controller's set point, weights, hold
  period and feedback, or the inputs held open loop (``--ctrl``, after clamping to
  ``ctrlrange``).
* ``region``: the sweep region's axes (None for cases read from a CSV).

:func:`sweep_identity` computes it from a run's configuration (it may compile the MJCF:
static data only, never a step); :func:`identity_differences` compares two stored ones and
imports nothing that builds or compiles (``harness compare`` reads run files only).
"""

from __future__ import annotations

import hashlib
import json
import math

__all__ = ["IDENTITY_FORMAT", "sweep_identity", "structure_of", "identity_differences",
           "rounded", "digest"]

#: The layout of ``sweep_identity`` (raised when a part changes meaning).
IDENTITY_FORMAT = 1
#: Significant digits the numbers keep; smaller magnitudes are 0.
DIGITS = 9
TINY = 1e-12

#: The sections of an MJCF's structure, as a refusal names them.
SECTIONS = {"bodies": "the body tree", "joints": "the joints",
            "inertias": "the masses and inertias", "equalities": "the loops (equalities)",
            "tendons": "the tendons", "actuators": "the actuators", "gravity": "gravity"}


def rounded(value, digits: int = DIGITS):
    """`value` JSON-ready with every number rounded to `digits` significant digits (and
    magnitudes below 1e-12 to 0): nested dicts, lists, tuples and numpy arrays."""
    if isinstance(value, dict):
        return {str(k): rounded(v, digits) for k, v in value.items()}
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return rounded(value.tolist(), digits)
    if isinstance(value, (list, tuple)):
        return [rounded(v, digits) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return repr(value)
        if abs(value) < TINY:
            return 0.0
        return float(f"{value:.{digits}g}")
    return str(value)


def digest(value) -> str:
    """A short stable hash of a JSON-ready `value`."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# -- computing it (a validate run) ---------------------------------------------------------

def _trimmed(rows) -> list:
    """Each row of a fixed-width parameter array without its trailing zeros: MuJoCo's
    releases widen some (``eq_data``, ``gainprm``, ...) with zero padding."""
    out = []
    for row in rows:
        row = list(row) if isinstance(row, (list, tuple)) else [row]
        while row and row[-1] == 0:
            row.pop()
        out.append(row)
    return out


def _mjcf_sections(model) -> tuple[dict, dict]:
    """(sections, summary) of a compiled MjModel's static data."""
    import mujoco

    def names(kind, n):
        return [mujoco.mj_id2name(model, kind, k) or f"#{k}" for k in range(n)]

    def get(field, default=()):
        value = getattr(model, field, default)
        return _trimmed(rounded(value)) if getattr(value, "ndim", 1) == 2 else value
    joint_names = names(mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    actuator_names = names(mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)
    equality_names = names(mujoco.mjtObj.mjOBJ_EQUALITY, model.neq)
    dof = [int(model.jnt_dofadr[k]) for k in range(model.njnt)]
    # Sites are anchors where an equality, a tendon or an actuator names them.
    sites = set()
    for k in range(model.neq):
        if int(model.eq_objtype[k]) == int(mujoco.mjtObj.mjOBJ_SITE):
            sites.update((int(model.eq_obj1id[k]), int(model.eq_obj2id[k])))
    for k in range(model.nwrap):
        if int(model.wrap_type[k]) == int(mujoco.mjtWrap.mjWRAP_SITE):
            sites.add(int(model.wrap_objid[k]))
    for k in range(model.nu):
        if int(model.actuator_trntype[k]) == int(mujoco.mjtTrn.mjTRN_SITE):
            sites.add(int(model.actuator_trnid[k][0]))
    sites.discard(-1)
    sections = {
        "bodies": {"parent": get("body_parentid"), "pos": get("body_pos"),
                   "quat": get("body_quat")},
        "joints": {"name": joint_names, "type": get("jnt_type"), "body": get("jnt_bodyid"),
                   "axis": get("jnt_axis"), "pos": get("jnt_pos"),
                   "limited": get("jnt_limited"), "range": get("jnt_range"),
                   "stiffness": get("jnt_stiffness"), "springref": get("qpos_spring"),
                   "damping": [model.dof_damping[d] for d in dof],
                   "armature": [model.dof_armature[d] for d in dof],
                   "frictionloss": [model.dof_frictionloss[d] for d in dof]},
        "inertias": {"mass": get("body_mass"), "inertia": get("body_inertia"),
                     "ipos": get("body_ipos"), "iquat": get("body_iquat")},
        "equalities": {"type": get("eq_type"), "objtype": get("eq_objtype"),
                       "obj1": get("eq_obj1id"), "obj2": get("eq_obj2id"),
                       "data": get("eq_data"), "active": get("eq_active0"),
                       "anchors": {str(s): [int(model.site_bodyid[s]),
                                            model.site_pos[s].tolist(),
                                            model.site_quat[s].tolist()]
                                   for s in sorted(sites)}},
        "tendons": {"adr": get("tendon_adr"), "num": get("tendon_num"),
                    "wrap_type": get("wrap_type"), "wrap_obj": get("wrap_objid"),
                    "wrap_prm": get("wrap_prm"), "limited": get("tendon_limited"),
                    "range": get("tendon_range"), "stiffness": get("tendon_stiffness"),
                    "damping": get("tendon_damping"),
                    "lengthspring": get("tendon_lengthspring")},
        "actuators": {"name": actuator_names, "trntype": get("actuator_trntype"),
                      "trnid": get("actuator_trnid"), "gear": get("actuator_gear"),
                      "ctrllimited": get("actuator_ctrllimited"),
                      "ctrlrange": get("actuator_ctrlrange"),
                      "forcelimited": get("actuator_forcelimited"),
                      "forcerange": get("actuator_forcerange"),
                      "dyntype": get("actuator_dyntype"), "gaintype": get("actuator_gaintype"),
                      "biastype": get("actuator_biastype"), "dynprm": get("actuator_dynprm"),
                      "gainprm": get("actuator_gainprm"), "biasprm": get("actuator_biasprm")},
        "gravity": model.opt.gravity,
    }

    def kind(enum, value, prefix):
        try:
            return enum(int(value)).name.removeprefix(prefix).lower()
        except ValueError:
            return str(int(value))
    summary = {
        "bodies": int(model.nbody) - 1,
        "mass": rounded(float(sum(model.body_mass))),
        "joints": {n: kind(mujoco.mjtJoint, t, "mjJNT_")
                   for n, t in zip(joint_names, model.jnt_type)},
        "equalities": {n: kind(mujoco.mjtEq, t, "mjEQ_")
                       for n, t in zip(equality_names, model.eq_type)},
        "tendons": int(model.ntendon),
        "actuators": actuator_names,
    }
    return sections, summary


def structure_of(mechanism, params) -> dict:
    """The ``structure`` part (module docstring) of `mechanism` at `params`."""
    if mechanism.hints.source and mechanism.plant.mjcf_spec is not None:
        model = mechanism.plant.mjcf_spec(params).compile()
        sections, summary = _mjcf_sections(model)
        sections = {k: rounded(v) for k, v in sections.items()}
        hashes = {k: digest(v) for k, v in sections.items()}
        return {"kind": "mjcf", "hash": digest(hashes), "sections": hashes,
                "summary": summary}
    body = {"mechanism": mechanism.name, "parameters": rounded(params.as_dict()),
            "options": rounded(dict(mechanism.option_values))}
    return {"kind": "registered", "hash": digest(body), **body}


def _controls(config) -> dict:
    """What drives the model: a designed controller, a law of the mechanism's own, or the
    inputs held open loop (module docstring)."""
    m = config.mechanism
    out: dict = {}
    d = config.design
    if d is not None:
        out["setpoint"] = dict(d.setpoint)
        out["q"] = None if config.q is None else list(config.q)
        out["r"] = None if config.r is None else list(config.r)
        out["feedback"] = config.feedback
        if config.feedback == "observer":
            out["observer"] = config.observer
            out["sensors"] = config.sensor_model.as_dict()
    law = config.law
    if law is not None:
        values = getattr(law, "values", None)
        if d is not None or values is None:
            # A controller's hold period is part of the law; held inputs' period is only
            # how often they are checked (an imported file's timestep: a setting).
            out["control_period"] = float(law.control_period)
        if d is None and values is not None:      # inputs held open loop
            values = [float(v) for v in values]
            names = list(m.plant.actuators)
            if len(names) != len(values):
                names = [f"u{k}" for k in range(len(values))]
            out["held"] = dict(zip(names, values))
    return rounded(out)


def _cases(config) -> dict:
    _, x = config.initial_values()
    states = rounded(x, 12)
    return {"hash": digest(states), "count": int(len(x)),
            "sampler": config.sampler if config.ics is None else "csv",
            "seed": config.seed if config.ics is None else None, "ics": config.ics_label}


def _error(exc: Exception) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def sweep_identity(config) -> dict | None:
    """The run's ``sweep_identity`` (module docstring), from its configuration. The run
    itself never fails on it: a model whose structure cannot be read gives ``structure:
    None`` and ``structure_error`` (compare then matches the model by the mechanism's name);
    any other part that cannot be computed gives None (compare then falls back to the check
    of a run stored before identities, with a warning)."""
    out = {"format": IDENTITY_FORMAT}
    try:
        out["structure"] = structure_of(config.mechanism, config.params)
    except Exception as exc:                    # noqa: BLE001 - never the run's failure
        out["structure"] = None
        out["structure_error"] = _error(exc)
    try:
        out["cases"] = _cases(config)
        out["duration"] = rounded(float(config.duration))
        out["controls"] = _controls(config)
        out["region"] = (None if config.ics is not None else
                         {a.name: rounded([-a.low, a.half_width]) for a in config.region})
    except Exception:                           # noqa: BLE001 - never the run's failure
        return None
    return out


# -- comparing two (harness compare) -------------------------------------------------------

def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items()) + "}"
    return str(value)


def _dict_differences(a: dict | None, b: dict | None, limit: int = 3) -> str:
    """The first keys whose values differ, ``key A -> B`` each."""
    a, b = a or {}, b or {}
    keys = [k for k in dict.fromkeys([*a, *b]) if a.get(k) != b.get(k)]
    text = ", ".join(f"{k} {_fmt(a.get(k, '-'))} -> {_fmt(b.get(k, '-'))}"
                     for k in keys[:limit])
    return text + (f" and {len(keys) - limit} more" if len(keys) > limit else "")


def _structure_difference(a: dict, b: dict) -> str | None:
    if a.get("hash") == b.get("hash"):
        return None
    if a.get("kind") != b.get("kind"):
        def what(s):
            return ("an MJCF file" if s.get("kind") == "mjcf" else
                    f"the registered mechanism {s.get('mechanism')}")
        return f"the model ({what(a)} -> {what(b)})"
    if a.get("kind") == "mjcf":
        sa, sb = a.get("sections", {}), b.get("sections", {})
        differ = [SECTIONS.get(k, k) for k in dict.fromkeys([*sa, *sb])
                  if sa.get(k) != sb.get(k)]
        return f"the model's structure ({', '.join(differ) or 'its hash'})"
    if a.get("mechanism") != b.get("mechanism"):
        return f"the model (mechanism {a.get('mechanism')} -> {b.get('mechanism')})"
    parts = []
    for key in ("parameters", "options"):
        if a.get(key) != b.get(key):
            parts.append(f"{key} {_dict_differences(a.get(key), b.get(key))}")
    return f"the model's {'; '.join(parts) or 'structure'}"


def identity_differences(a: dict, b: dict) -> list[str]:
    """What differs between two stored ``sweep_identity`` records `a` (RUN_A's) and `b`,
    each a phrase naming the part (the model's structure, the cases, the duration, the
    controls, the region) and how; empty when they are the same sweep. A missing structure
    (``None``) is not compared here (the caller matches the mechanism's name instead)."""
    out = []
    if a.get("structure") and b.get("structure"):
        text = _structure_difference(a["structure"], b["structure"])
        if text:
            out.append(text)
    ca, cb = a.get("cases") or {}, b.get("cases") or {}
    if ca.get("hash") != cb.get("hash"):
        if ca.get("count") != cb.get("count"):
            how = f"{ca.get('count')} initial states -> {cb.get('count')}"
        else:
            how = _dict_differences({k: ca.get(k) for k in ("sampler", "seed", "ics")},
                                    {k: cb.get(k) for k in ("sampler", "seed", "ics")})
            how = f"other initial states{': ' + how if how else ''}"
        out.append(f"the cases ({how})")
    if a.get("duration") != b.get("duration"):
        out.append(f"the duration ({_fmt(a.get('duration'))} s -> "
                   f"{_fmt(b.get('duration'))} s)")
    if a.get("controls") != b.get("controls"):
        out.append(f"the controls ({_dict_differences(a.get('controls'), b.get('controls'))})")
    if a.get("region") != b.get("region"):
        ra, rb = a.get("region"), b.get("region")
        how = ("cases from a CSV -> a region" if ra is None else
               "a region -> cases from a CSV" if rb is None else _dict_differences(ra, rb))
        out.append(f"the region ({how})")
    return out
