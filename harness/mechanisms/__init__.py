"""The mechanisms the harness knows, by name (``--mechanism NAME``): the registry.

Three ways a mechanism joins:

* built in: a declaration module here (``<name>.py``, defining ``MECHANISM``), next to
  its engine statement (``reduced_model/mechanisms/<name>.py``) and its MJCF
  (``mjcf/<name>.xml``); every such module is found, none is listed;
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
import pkgutil
import sys

from .base import (CasesLayout, ControlLaw, ControlSpec, DCDrive, EquilibriumProblem, Mechanism,
                   MechanismError, ModelError, ModelSpec, Option, OutputHints, PlantSetup,
                   PlantSpec, RegionAxis, Role, SetpointError, StateVariable, SweepDefaults,
                   Variant, dc_plants, travels_by)
from .checks import check_declaration

__all__ = ["ControlLaw", "ControlSpec", "DCDrive", "EquilibriumProblem", "Mechanism",
           "ModelSpec", "PlantSpec", "SweepDefaults", "OutputHints", "Option", "PlantSetup",
           "RegionAxis", "Role", "StateVariable", "Variant", "CasesLayout", "dc_plants",
           "travels_by",
           "register", "get_mechanism", "mechanism_names", "origin", "by_reference",
           "DEFAULT_MECHANISM",
           "ENTRY_POINT_GROUP", "MechanismError", "ModelError", "SetpointError"]

#: The mechanism of a command that names none.
DEFAULT_MECHANISM = "ballbeam"
ENTRY_POINT_GROUP = "harness.mechanisms"
#: The modules of this package that are its machinery, not declarations.
_MACHINERY = ("base", "checks", "state_map", "from_mjcf")
_REGISTRY: dict[str, Mechanism] = {}
#: Name -> how it joined: "builtin", "entry point" or "registered" (by a module's
#: register call, a --plugin or a file), and the module that declared it.
_ORIGIN: dict[str, tuple[str, str]] = {}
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
    module = sys._getframe(1).f_globals.get("__name__", "")
    out = _registered(mechanism, module)
    _REGISTRY[mechanism.name] = out
    _ORIGIN[mechanism.name] = ("registered", module)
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
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name not in _MACHINERY)
    # The default first, the others by name: the order `harness mechanisms` lists them in.
    for name in sorted(names, key=lambda n: (n != DEFAULT_MECHANISM, n)):
        module = importlib.import_module(f"{__name__}.{name}")
        if module.MECHANISM.name not in _REGISTRY:
            _REGISTRY[module.MECHANISM.name] = _registered(module.MECHANISM, module.__name__)
            _ORIGIN[module.MECHANISM.name] = ("builtin", module.__name__)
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
        _ORIGIN[ep.name] = ("entry point", ep.value.split(":")[0])


def mechanism_names(*, joined: tuple[str, ...] | None = None) -> list[str]:
    """The registered mechanisms' names (those that `joined` as "builtin", "entry point"
    or "registered", when given)."""
    _load()
    return [n for n in _REGISTRY if joined is None or _ORIGIN[n][0] in joined]


def origin(name: str) -> tuple[str, str]:
    """How mechanism `name` joined ("builtin", "entry point", "registered") and the module
    that declared it: what a new process imports (``--plugin MODULE``) to find it."""
    _load()
    return _ORIGIN[name]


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
