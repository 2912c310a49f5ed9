"""The mechanisms the harness knows, by name (``--mechanism NAME``): the registry.

Three ways a mechanism joins:

* built in: a declaration module here (``ballbeam``, ``andrews``, ``fivebar``), next to
  its engine statement (``reduced_model/mechanisms/<name>.py``) and its MJCF
  (``mjcf/<name>.xml``);
* an installed package: an entry point in the group ``harness.mechanisms`` (in its
  ``pyproject.toml``: ``[project.entry-points."harness.mechanisms"] fourbar =
  "mypkg.fourbar:MECHANISM"``) naming a :class:`Mechanism` (or a callable returning
  one); installing the package is registering it;
* a module of your own that calls :func:`register`, imported with ``harness --plugin
  MODULE ...``.

Every mechanism is checked when it is first handed out (:mod:`.checks`: the state
table against the engine's coordinates and against the MJCF's joints, actuators and
equalities); a mismatch is one line naming it. A registered mechanism travels to
worker processes by reference: the module that registered it and its name.
"""

from __future__ import annotations

import importlib
import sys

from .base import (CasesLayout, ControlLaw, ControlSpec, DCDrive, EquilibriumProblem, Mechanism,
                   MechanismError, ModelError, ModelSpec, Option, OutputHints, PlantSetup,
                   PlantSpec, RegionAxis, Role, SetpointError, StateVariable, SweepDefaults,
                   Variant, dc_plants, travels_by)
from .checks import check_declaration

__all__ = ["ControlLaw", "ControlSpec", "DCDrive", "EquilibriumProblem", "Mechanism",
           "ModelSpec", "PlantSpec", "SweepDefaults", "OutputHints", "Option", "PlantSetup",
           "RegionAxis", "Role", "StateVariable", "Variant", "CasesLayout", "dc_plants", "travels_by",
           "register", "get_mechanism", "mechanism_names", "by_reference", "DEFAULT_MECHANISM",
           "ENTRY_POINT_GROUP", "MechanismError", "ModelError", "SetpointError"]

#: The mechanism of a command that names none.
DEFAULT_MECHANISM = "ballbeam"
ENTRY_POINT_GROUP = "harness.mechanisms"
_BUILTIN = ("ballbeam", "andrews", "fivebar")
_REGISTRY: dict[str, Mechanism] = {}
_CHECKED: set[str] = set()
_LOADED: list[bool] = []


def _registered(mechanism: Mechanism, module: str) -> Mechanism:
    """`mechanism`, marked to be found again in a worker (import `module`, look it up by
    name), unless it carries a recipe of its own (one imported from a file)."""
    if "_recipe" in mechanism.__dict__:
        return mechanism
    return travels_by(mechanism, by_reference, (mechanism.name, module))


def register(mechanism: Mechanism, *, check: bool = True) -> Mechanism:
    """Make `mechanism` available under its name (a later one of the same name replaces
    it), checked against its engine and MJCF first (MechanismError naming a mismatch).
    Returns it."""
    _load()
    if check:
        check_declaration(mechanism)
        _CHECKED.add(mechanism.name)
    out = _registered(mechanism, sys._getframe(1).f_globals.get("__name__", ""))
    _REGISTRY[mechanism.name] = out
    return out


def by_reference(name: str, module: str) -> Mechanism:
    """In a worker: import `module` (which registers `name`), then the mechanism."""
    if module and module != "__main__":
        importlib.import_module(module)
    return get_mechanism(name, check=False)


def _load() -> None:
    if _LOADED:
        return
    _LOADED.append(True)
    for name in _BUILTIN:
        module = importlib.import_module(f"{__name__}.{name}")
        _REGISTRY.setdefault(name, _registered(module.MECHANISM, module.__name__))
    from importlib.metadata import entry_points
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:
            continue
        try:
            found = ep.load()
        except Exception as exc:       # a broken plugin must not break the harness
            print(f"harness: warning: entry point {ep.name!r} ({ep.value}) of group "
                  f"{ENTRY_POINT_GROUP} cannot be loaded: {exc}", file=sys.stderr)
            continue
        mechanism = found() if callable(found) and not isinstance(found, Mechanism) else found
        if not isinstance(mechanism, Mechanism) or mechanism.name != ep.name:
            print(f"harness: warning: entry point {ep.name!r} ({ep.value}) is not a Mechanism "
                  f"named {ep.name!r}", file=sys.stderr)
            continue
        _REGISTRY[ep.name] = _registered(mechanism, ep.value.split(":")[0])


def mechanism_names() -> list[str]:
    _load()
    return list(_REGISTRY)


def get_mechanism(name: str, *, check: bool = True) -> Mechanism:
    """The mechanism `name` (checked on first use), or a MechanismError listing the known
    ones and the ways to register another."""
    _load()
    try:
        mechanism = _REGISTRY[name]
    except KeyError:
        raise MechanismError(
            f"mechanism={name!r}: unknown; known mechanisms: {', '.join(_REGISTRY)}. To add "
            f"one: install a package with an entry point in the group {ENTRY_POINT_GROUP!r}, "
            "or pass --plugin MODULE (a module calling harness.mechanisms.register), or "
            "--mjcf FILE.xml for a closed-chain MJCF of your own") from None
    if check and name not in _CHECKED:
        check_declaration(mechanism)
        _CHECKED.add(name)
    return mechanism
