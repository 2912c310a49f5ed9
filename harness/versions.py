"""The versions every run file and ``harness --version`` record: Python's, the harness's
and the numerical packages'."""

from __future__ import annotations

import importlib.metadata
import platform

__all__ = ["DISTRIBUTION", "versions", "version_of"]

#: The harness's distribution name (pyproject.toml).
DISTRIBUTION = "ballbeam-harness"
_PACKAGES = ("mujoco", "numpy", "scipy", "sympy", "control", "matplotlib")


def version_of(name: str) -> str | None:
    """An installed distribution's version, or None."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def versions() -> dict:
    """Python's, the harness's and the numerical packages' versions."""
    out = {"python": platform.python_version()}
    for name in (DISTRIBUTION,) + _PACKAGES:
        out[name] = version_of(name)
    return out
