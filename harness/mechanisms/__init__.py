"""The mechanisms the harness knows, by name (``--mechanism NAME``).

Each is declared once, in a module (or a package, when it brings code of its own,
as the Ball-and-Beam does) of its own name here, next to its engine statement
(``reduced_model/<name>.py``) and its MJCF (``mjcf/<name>.xml``). A mechanism
defined elsewhere (a user's module, a test) joins with :func:`register`;
``harness --plugin MODULE ...`` imports such a module first.
"""

from __future__ import annotations

import importlib
import sys

from .base import ControlLaw, Mechanism, RegionAxis, Role, StateVariable, Trajectories

__all__ = ["ControlLaw", "Mechanism", "RegionAxis", "Role", "StateVariable", "Trajectories",
           "register", "get_mechanism", "mechanism_names", "DEFAULT_MECHANISM"]

DEFAULT_MECHANISM = "ballbeam"
_REGISTRY: dict[str, Mechanism] = {}


_LOADED: list[bool] = []


#: Name -> the module that registered it: a worker process imports that module and
#: looks the mechanism up by name, so a mechanism travels to workers by reference
#: (its callables need not be picklable; see Mechanism.__reduce__).
_ORIGIN: dict[str, str] = {}


def register(mechanism: Mechanism) -> Mechanism:
    """Make `mechanism` available under its name (a later one of the same name replaces it)."""
    _builtin()
    _REGISTRY[mechanism.name] = mechanism
    _ORIGIN[mechanism.name] = sys._getframe(1).f_globals.get("__name__", "")
    return mechanism


def by_reference(name: str, module: str) -> Mechanism:
    """In a worker: import `module` (which registers `name`), then the mechanism."""
    if module and module != "__main__":
        importlib.import_module(module)
    return get_mechanism(name)


def _builtin() -> None:
    if not _LOADED:
        _LOADED.append(True)
        from . import andrews, ballbeam
        _REGISTRY.setdefault("ballbeam", ballbeam.MECHANISM)
        _REGISTRY.setdefault("andrews", andrews.MECHANISM)
        _ORIGIN.setdefault("ballbeam", __name__)
        _ORIGIN.setdefault("andrews", __name__)


def mechanism_names() -> list[str]:
    _builtin()
    return list(_REGISTRY)


def get_mechanism(name: str) -> Mechanism:
    """The mechanism `name`, or a ValueError listing the known ones."""
    _builtin()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"mechanism={name!r}: unknown; known mechanisms: "
                         f"{', '.join(_REGISTRY)}") from None
