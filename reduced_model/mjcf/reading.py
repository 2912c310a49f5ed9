"""Reading a compiled MuJoCo model: loading it, its elements' names and flags, which
elements enter the dynamics, the file's own settings, and the support checks (what is
supported and what is refused: see the package docstring), each refusal an
:class:`UnsupportedModelError` of one line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .records import ModelSettings


class UnsupportedModelError(ValueError):
    """The model holds an element the derivation does not support; the message (one
    line) names the element by name and index and says what is unsupported."""


class MjcfReadError(ValueError):
    """MuJoCo cannot read or compile the file: the message says where (the line) and what
    is wrong in words, with MuJoCo's own text after it."""


#: tinyxml2's parse errors (MuJoCo's "XML parse error"), in words.
_XML_ERRORS = {
    "XML_ERROR_MISMATCHED_ELEMENT": "the element <{element}> opened here is not closed "
                                    "before an enclosing element's end tag",
    "XML_ERROR_PARSING_ELEMENT": "an element cannot be read (a '<' or '>' missing or extra)",
    "XML_ERROR_PARSING_ATTRIBUTE": "an attribute cannot be read (a missing '=' or quote)",
    "XML_ERROR_PARSING_TEXT": "text between the elements cannot be read",
    "XML_ERROR_PARSING_COMMENT": "a comment is not closed ('-->' missing)",
    "XML_ERROR_PARSING_CDATA": "a CDATA section is not closed",
    "XML_ERROR_PARSING_DECLARATION": "the XML declaration cannot be read",
    "XML_ERROR_PARSING_UNKNOWN": "a '<!' construct cannot be read",
    "XML_ERROR_EMPTY_DOCUMENT": "the file holds no XML element",
    "XML_ERROR_PARSING": "the XML cannot be parsed",
}


def _read_error(text: str) -> str:
    """MuJoCo's load error as 'line N: what is wrong (MuJoCo: ...)'."""
    import re
    raw = " ".join(text.split())
    parse = re.search(r"Error=(XML_ERROR_\w+).*?Line number=(\d+)(?:: XMLElement name=(\w+))?",
                      raw)
    if parse:
        name, line, element = parse.group(1), parse.group(2), parse.group(3) or "?"
        words = _XML_ERRORS.get(name, "the XML cannot be parsed").format(element=element)
        return f"line {line}: {words} (MuJoCo: {name})"
    schema = re.search(r"Schema violation: (.*?)\s*Element '(\w+)', line (\d+)", raw)
    if schema:
        problem, element, line = schema.groups()
        return f"line {line}: element <{element}>: {problem.rstrip(': ')} (MuJoCo's schema)"
    located = re.search(r"^(?:XML )?Error:?\s*(.*?)\s*Element(?: name)? '?([\w-]*)'?,?"
                        r"(?: id \d+,)? line (\d+)", raw)
    if located:
        problem, element, line = located.groups()
        named = f"element {element!r}: " if element else ""
        return f"line {line}: {named}{problem.rstrip(': ')}"
    if "empty file" in raw:
        return "the file is empty"
    return raw


def load_model(source) -> Any:
    """A compiled ``mujoco.MjModel`` from a path, an XML string, an ``MjSpec`` or an
    ``MjModel`` (returned as is); :class:`MjcfReadError` (the line and the problem in
    words) when MuJoCo cannot read or compile it."""
    import mujoco
    if isinstance(source, mujoco.MjModel):
        return source
    try:
        if isinstance(source, mujoco.MjSpec):
            return source.compile()
        if isinstance(source, Path):
            return mujoco.MjModel.from_xml_path(str(source))
        if isinstance(source, str):
            if source.lstrip().startswith("<"):
                return mujoco.MjModel.from_xml_string(source)
            return mujoco.MjModel.from_xml_path(source)
    except ValueError as exc:
        raise MjcfReadError(_read_error(str(exc))) from None
    raise TypeError(f"source={type(source).__name__}: expected a path, an XML string, a "
                    "mujoco.MjSpec or a mujoco.MjModel")


def _mj():
    import mujoco
    return mujoco


def obj_name(model, objtype, i: int, prefix: str) -> str:
    """The element's name, or `prefix` and its index when it has none."""
    name = _mj().mj_id2name(model, objtype, int(i))
    return name if name else f"{prefix}{int(i)}"


def enum_name(enum, value) -> str:
    """The name of `value` in the MuJoCo enum `enum` (its number when unknown)."""
    try:
        return enum(int(value)).name
    except ValueError:
        return str(int(value))


def ACTIVATION_KINDS_OF(dyn_enum) -> dict[int, str]:
    """MuJoCo's dyntypes the exact model carries as one activation state, by value: the
    actuator kind each becomes (reduced_model.mjcf.actuators)."""
    return {int(dyn_enum.mjDYN_INTEGRATOR): "integrator", int(dyn_enum.mjDYN_FILTER): "filter",
            int(dyn_enum.mjDYN_FILTEREXACT): "filterexact"}


@dataclass(frozen=True)
class Scope:
    """What enters the system, as the support checks found it: the bodies of the
    mechanism, the joint ids of its coordinates, the active equalities, the enabled
    actuators, each tendon's roles (empty: the tendon carries nothing) and notes on what
    was left out."""

    bodies: list[int]
    joints: list[int]
    equalities: list[int]
    actuators: list[int]
    roles: dict[int, list[str]]
    notes: list[str]


class Reader:
    """Names, flags and the support checks of one compiled model."""

    def __init__(self, model):
        mj = _mj()
        self.m = model
        self.mj = mj
        O = mj.mjtObj
        self.body_name = [obj_name(model, O.mjOBJ_BODY, b, "body") for b in range(model.nbody)]
        self.joint_name = [obj_name(model, O.mjOBJ_JOINT, j, "joint") for j in range(model.njnt)]
        self.site_name = [obj_name(model, O.mjOBJ_SITE, s, "site") for s in range(model.nsite)]
        self.geom_name = [obj_name(model, O.mjOBJ_GEOM, g, "geom") for g in range(model.ngeom)]
        self.eq_name = [obj_name(model, O.mjOBJ_EQUALITY, e, "equality") for e in range(model.neq)]
        self.tendon_name = [obj_name(model, O.mjOBJ_TENDON, t, "tendon")
                            for t in range(model.ntendon)]
        self.act_name = [obj_name(model, O.mjOBJ_ACTUATOR, a, "actuator")
                         for a in range(model.nactuator)]
        names = bytes(model.names)
        self.model_name = names[:names.index(b"\0")].decode() if names else ""
        D = mj.mjtDisableBit
        self.disabled = int(model.opt.disableflags)
        self.flag = {k: bool(self.disabled & int(getattr(D, k))) for k in dir(D)
                     if k.startswith("mjDSBL_") and k != "mjDSBL_"}

    def off(self, flag: str) -> bool:
        return self.flag.get(f"mjDSBL_{flag}", False)

    def refuse(self, what: str, why: str):
        raise UnsupportedModelError(f"{what}: {why} is not supported by the MJCF import "
                                    "(reduced_model.mjcf)")

    # -- which elements enter the dynamics ---------------------------------------------
    def tendon_bodies(self, t: int) -> set[int]:
        m = self.m
        out = set()
        for w in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
            wt, obj = int(m.wrap_type[w]), int(m.wrap_objid[w])
            if wt == int(self.mj.mjtWrap.mjWRAP_JOINT):
                out.add(int(m.jnt_bodyid[obj]))
            elif wt == int(self.mj.mjtWrap.mjWRAP_SITE):
                out.add(int(m.site_bodyid[obj]))
            elif wt in (int(self.mj.mjtWrap.mjWRAP_SPHERE), int(self.mj.mjtWrap.mjWRAP_CYLINDER)):
                out.add(int(m.geom_bodyid[obj]))
        return out

    def active_equalities(self) -> list[int]:
        if self.off("EQUALITY") or self.off("CONSTRAINT"):
            return []
        return [e for e in range(self.m.neq) if self.m.eq_active0[e]]

    def actuators_on(self) -> list[int]:
        m = self.m
        if self.off("ACTUATION"):
            return []
        mask = int(getattr(m.opt, "disableactuator", 0))

        def disabled(a):
            group = int(m.actuator_group[a])
            return 0 <= group <= 30 and bool((mask >> group) & 1)
        return [a for a in range(m.nactuator) if not disabled(a)]

    def tendon_roles(self, actuators, equalities) -> dict[int, list[str]]:
        m, mj = self.m, self.mj
        roles: dict[int, list[str]] = {t: [] for t in range(m.ntendon)}
        for t in range(m.ntendon):
            spring = m.tendon_stiffness[t] != 0 or np.any(m.tendon_stiffnesspoly[t])
            if spring and not self.off("SPRING"):
                roles[t].append("spring")
            damper = m.tendon_damping[t] != 0 or np.any(m.tendon_dampingpoly[t])
            if damper and not self.off("DAMPER"):
                roles[t].append("damper")
            if m.tendon_armature[t] != 0:
                roles[t].append("armature")
            if m.tendon_limited[t] and not self.off("LIMIT"):
                roles[t].append("limit")
            if m.tendon_frictionloss[t] > 0 and not self.off("FRICTIONLOSS"):
                roles[t].append("frictionloss")
        for a in actuators:
            if m.actuator_trntype[a] == int(mj.mjtTrn.mjTRN_TENDON):
                roles[int(m.actuator_trnid[a, 0])].append("actuator")
        for e in equalities:
            if m.eq_type[e] == int(mj.mjtEq.mjEQ_TENDON):
                roles[int(m.eq_obj1id[e])].append("equality")
                if m.eq_obj2id[e] >= 0:
                    roles[int(m.eq_obj2id[e])].append("equality")
        return roles

    def equality_bodies(self, e: int) -> set[int]:
        m, mj = self.m, self.mj
        t = int(m.eq_type[e])
        ids = [int(m.eq_obj1id[e]), int(m.eq_obj2id[e])]
        if t in (int(mj.mjtEq.mjEQ_CONNECT), int(mj.mjtEq.mjEQ_WELD)):
            if m.eq_objtype[e] == int(mj.mjtObj.mjOBJ_SITE):
                return {int(m.site_bodyid[i]) for i in ids}
            return {i for i in ids if i >= 0}
        if t == int(mj.mjtEq.mjEQ_JOINT):
            return {int(m.jnt_bodyid[i]) for i in ids if i >= 0}
        if t == int(mj.mjtEq.mjEQ_TENDON):
            out = set()
            for i in ids:
                if i >= 0:
                    out |= self.tendon_bodies(i)
            return out
        return set()

    def check(self) -> Scope:
        """The support checks, and what enters the system."""
        m, mj = self.m, self.mj
        notes: list[str] = []
        if m.nflex:
            name = obj_name(m, mj.mjtObj.mjOBJ_FLEX, 0, "flex")
            self.refuse(f"flex {name!r} (index 0)", "a flex (deformable body)")
        if m.nplugin:
            self.refuse("plugin (index 0)", "an engine plugin")
        if m.opt.density > 0 or m.opt.viscosity > 0:
            self.refuse("option density/viscosity", "the fluid forces of a medium with "
                        f"density={float(m.opt.density)!r}, viscosity={float(m.opt.viscosity)!r}")
        equalities = self.active_equalities()
        for e in range(m.neq):
            if e not in equalities:
                notes.append(f"equality {self.eq_name[e]!r} (index {e}) is inactive "
                             "(eq_active0 false, or equalities disabled): left out")
        actuators = self.actuators_on()
        for a in range(m.nactuator):
            if a not in actuators:
                notes.append(f"actuator {self.act_name[a]!r} (index {a}) is disabled: left out")
        roles = self.tendon_roles(actuators, equalities)
        # Which kinematic trees are touched by an equality, tendon or actuator.
        touched: set[int] = set()
        for e in equalities:
            touched |= {int(m.body_rootid[b]) for b in self.equality_bodies(e) if b > 0}
        for t, r in roles.items():
            if r:
                touched |= {int(m.body_rootid[b]) for b in self.tendon_bodies(t) if b > 0}
        for a in actuators:
            if m.actuator_trntype[a] in (int(mj.mjtTrn.mjTRN_JOINT),
                                         int(mj.mjtTrn.mjTRN_JOINTINPARENT)):
                touched.add(int(m.body_rootid[m.jnt_bodyid[m.actuator_trnid[a, 0]]]))
        excluded_roots: set[int] = set()
        for j in range(m.njnt):
            jt = int(m.jnt_type[j])
            if jt in (int(mj.mjtJoint.mjJNT_FREE), int(mj.mjtJoint.mjJNT_BALL)):
                root = int(m.body_rootid[m.jnt_bodyid[j]])
                kind = "free" if jt == int(mj.mjtJoint.mjJNT_FREE) else "ball"
                if root in touched:
                    self.refuse(f"joint {self.joint_name[j]!r} (index {j})",
                                f"a {kind} joint in the mechanism (only hinge and slide joints)")
                excluded_roots.add(root)
        for root in sorted(excluded_roots):
            notes.append(f"kinematic tree of body {self.body_name[root]!r} holds a free or ball "
                         "joint and is coupled to nothing by an equality, tendon or actuator: "
                         "left out of the system (it can still touch the mechanism by contact)")
        bodies = [b for b in range(1, m.nbody) if int(m.body_rootid[b]) not in excluded_roots]
        for b in bodies:
            if m.body_mocapid[b] >= 0 and int(m.body_rootid[b]) in touched:
                self.refuse(f"body {self.body_name[b]!r} (index {b})",
                            "a mocap body in the mechanism (its pose is set at run time)")
        joints = [j for j in range(m.njnt)
                  if int(m.body_rootid[m.jnt_bodyid[j]]) not in excluded_roots]
        for j in joints:
            d = int(m.jnt_dofadr[j])
            what = f"joint {self.joint_name[j]!r} (index {j})"
            # frictionloss: dry friction, the exact model's switching rows
            # (reduced_model.dry_friction; watch.frictions).
            if m.jnt_springyield[j] > 0:
                self.refuse(what, f"springyield={float(m.jnt_springyield[j])!r} (a plastic spring)")
            if m.dof_dampingpoly[d, 0] != 0 and not self.off("DAMPER"):
                b = float(m.dof_dampingpoly[d, 0])
                self.refuse(what, f"damping with a quadratic term b={b!r} "
                            "(b v|v|)")
        for e in equalities:
            t = int(m.eq_type[e])
            if t not in (int(mj.mjtEq.mjEQ_CONNECT), int(mj.mjtEq.mjEQ_WELD),
                         int(mj.mjtEq.mjEQ_JOINT), int(mj.mjtEq.mjEQ_TENDON)):
                self.refuse(f"equality {self.eq_name[e]!r} (index {e})",
                            f"equality type {enum_name(mj.mjtEq, t)}")
        for t, r in roles.items():
            if not r:
                continue
            what = f"tendon {self.tendon_name[t]!r} (index {t})"
            for w in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
                wt = int(m.wrap_type[w])
                if wt not in (int(mj.mjtWrap.mjWRAP_JOINT), int(mj.mjtWrap.mjWRAP_SITE)):
                    self.refuse(what, f"a path through {enum_name(mj.mjtWrap, wt)} (wrapping "
                                "geoms and pulleys; only sites, or joints for a fixed tendon)")
            if m.tendon_springyield[t] > 0:
                self.refuse(what, f"springyield={float(m.tendon_springyield[t])!r} "
                            "(a plastic spring)")
            if "spring" in r and m.tendon_lengthspring[t, 0] != m.tendon_lengthspring[t, 1]:
                self.refuse(what, "a spring with a dead band, springlength="
                            f"{tuple(float(x) for x in m.tendon_lengthspring[t])!r}")
            if "damper" in r and m.tendon_dampingpoly[t, 0] != 0:
                self.refuse(what, "damping with a quadratic term b="
                            f"{float(m.tendon_dampingpoly[t, 0])!r} (b v|v|)")
        if m.nsensor:
            notes.append(f"{m.nsensor} sensor(s): not part of the dynamics, ignored")
        return Scope(bodies, joints, equalities, actuators, roles, notes)

    # -- actuators ---------------------------------------------------------------------
    def actuator_kind(self, a: int) -> str:
        m, mj = self.m, self.mj
        what = f"actuator {self.act_name[a]!r} (index {a})"
        trn = int(m.actuator_trntype[a])
        if trn not in (int(mj.mjtTrn.mjTRN_JOINT), int(mj.mjtTrn.mjTRN_JOINTINPARENT),
                       int(mj.mjtTrn.mjTRN_TENDON)):
            self.refuse(what, f"transmission {enum_name(mj.mjtTrn, trn)} (joint and tendon only)")
        if m.actuator_plugin[a] >= 0:
            self.refuse(what, "an actuator plugin")
        if m.actuator_delay[a] > 0:
            self.refuse(what, f"delay={float(m.actuator_delay[a])!r} s (a delayed control)")
        if m.actuator_history[a, 0] > 0:
            self.refuse(what, f"nsample={int(m.actuator_history[a, 0])} (a control history "
                        "buffer)")
        if m.actuator_ctrlnum[a] != 1:
            self.refuse(what, f"{int(m.actuator_ctrlnum[a])} controls (one control per actuator)")
        if m.actuator_dampingpoly[a, 0] != 0:
            self.refuse(what, "damping with a quadratic term b v|v|")
        dyn, gain, bias = (int(m.actuator_dyntype[a]), int(m.actuator_gaintype[a]),
                           int(m.actuator_biastype[a]))
        D, G, Bt = mj.mjtDyn, mj.mjtGain, mj.mjtBias
        affine = (gain in (int(G.mjGAIN_FIXED), int(G.mjGAIN_AFFINE))
                  and bias in (int(Bt.mjBIAS_NONE), int(Bt.mjBIAS_AFFINE)))
        if dyn == int(D.mjDYN_NONE) and affine:
            return "affine"
        if affine and dyn in ACTIVATION_KINDS_OF(D):
            return self._activation_kind(a, what, ACTIVATION_KINDS_OF(D)[dyn])
        if (dyn == int(D.mjDYN_DCMOTOR) or gain == int(G.mjGAIN_DCMOTOR)
                or bias == int(Bt.mjBIAS_DCMOTOR)):
            if not (dyn == int(D.mjDYN_DCMOTOR) and gain == int(G.mjGAIN_DCMOTOR)
                    and bias == int(Bt.mjBIAS_DCMOTOR)):
                self.refuse(what, "a partial DC motor (dyn/gain/bias types mixed)")
            extra = [f"dynprm[{k}]" for k in range(1, 10) if m.actuator_dynprm[a, k] != 0]
            extra += [f"gainprm[{k}]" for k in range(2, 10) if m.actuator_gainprm[a, k] != 0]
            extra += [f"biasprm[{k}]" for k in range(10) if m.actuator_biasprm[a, k] != 0]
            if int(m.actuator_ctrlspec[a]) != int(mj.mjtCtrlInput.mjINPUT_VOLTAGE):
                extra.append(f"input signature {int(m.actuator_ctrlspec[a])} (voltage only)")
            if extra:
                self.refuse(what, "a dcmotor beyond the plain voltage-driven motor (controller, "
                            "thermal, cogging, LuGre, rate or slew limits: nonzero "
                            f"{', '.join(extra)})")
            if m.actuator_actlimited[a]:
                self.refuse(what, "a clamped current (actlimited)")
            if m.actuator_dynprm[a, 0] > 0:
                if trn == int(mj.mjtTrn.mjTRN_TENDON):
                    self.refuse(what, "a DC motor with inductance on a tendon (a DCMotor drives "
                                "one coordinate)")
                return "dcmotor"
            return "dcmotor-algebraic"
        if (dyn == int(D.mjDYN_USER) and gain == int(G.mjGAIN_FIXED) and bias == int(Bt.mjBIAS_NONE)
                and m.actuator_actnum[a] == 1 and m.actuator_dynprm[a, 0] > 0
                and m.actuator_dynprm[a, 1] > 0):
            if trn == int(mj.mjtTrn.mjTRN_TENDON):
                self.refuse(what, "the harness's DC motor on a tendon (a DCMotor drives one "
                            "coordinate)")
            if m.actuator_actlimited[a]:
                self.refuse(what, "a clamped current (actlimited)")
            return "harness-dcmotor"
        self.refuse(what, f"dyntype {enum_name(D, dyn)} with gaintype {enum_name(G, gain)} and "
                    f"biastype {enum_name(Bt, bias)} (supported: none/fixed or affine/none or "
                    "affine, with dyntype none, integrator, filter or filterexact; the plain "
                    "dcmotor; the harness's DC motor: user/fixed/none with dynprm = (La, Ra, "
                    "k1))")

    def _activation_kind(self, a: int, what: str, kind: str) -> str:
        """An affine actuator with one activation state of dyntype integrator, filter or
        filterexact (reduced_model.mjcf.actuators): its kind, or the refusal of what the
        exact model does not carry."""
        m = self.m
        if int(m.actuator_actnum[a]) != 1:
            self.refuse(what, f"actdim={int(m.actuator_actnum[a])} (one activation per "
                        "actuator)")
        if kind != "integrator" and not m.actuator_dynprm[a, 0] > 0:
            # MuJoCo divides by max(mjMINVAL, dynprm[0]): a time constant of 1e-15 s, a
            # filter no fixed step resolves (and filterexact then holds act at ctrl).
            self.refuse(what, f"dyntype {kind} with time constant dynprm[0]="
                        f"{float(m.actuator_dynprm[a, 0])!r} (must be > 0)")
        if m.actuator_actlimited[a]:
            lo, hi = (float(x) for x in m.actuator_actrange[a])
            if not lo < hi:
                self.refuse(what, f"actrange=({lo!r}, {hi!r}) (empty: lower must be below "
                            "upper)")
        return kind

    # -- the file's own settings ---------------------------------------------------------
    def settings(self) -> ModelSettings:
        m, mj = self.m, self.mj
        E = mj.mjtEnableBit
        return ModelSettings(
            timestep=float(m.opt.timestep),
            integrator=enum_name(mj.mjtIntegrator, m.opt.integrator),
            solver=enum_name(mj.mjtSolver, m.opt.solver),
            iterations=int(m.opt.iterations), tolerance=float(m.opt.tolerance),
            cone=enum_name(mj.mjtCone, m.opt.cone),
            jacobian=enum_name(mj.mjtJacobian, m.opt.jacobian),
            impratio=float(m.opt.impratio),
            gravity=tuple(float(g) for g in m.opt.gravity),
            disabled=tuple(k for k, on in self.flag.items() if on and k != "mjNDISABLE"),
            enabled=tuple(k for k in dir(E) if k.startswith("mjENBL_")
                          and int(m.opt.enableflags) & int(getattr(E, k))),
            equality_solref={self.eq_name[e]: tuple(float(x) for x in m.eq_solref[e])
                             for e in range(m.neq)},
            equality_solimp={self.eq_name[e]: tuple(float(x) for x in m.eq_solimp[e])
                             for e in range(m.neq)})
