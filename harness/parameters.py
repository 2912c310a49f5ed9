"""Parameter sets of any mechanism as TOML: the keys are the dataclass's field names, an
optional ``preset`` the set the others change, and for a controlled mechanism an
optional ``[lqr]`` table (``q = [..]``, ``r = ..``) of LQR weights."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

from reduced_model.parameters import ParameterError, read_toml

from .mechanisms.base import Mechanism

__all__ = ["to_toml", "load", "from_mapping", "lqr_table"]


def to_toml(mechanism: Mechanism, params, *, preset: str | None = None) -> str:
    """TOML text that :func:`load` reads back to the same values."""
    lines = [f"# {mechanism.title}", "# Parameters, SI units; keys are the field names."]
    if preset is not None:
        lines.append(f'preset = "{preset}"')
    for name, unit, doc in mechanism.field_table():
        lines.append(f"{name} = {getattr(params, name)!r}  # [{unit}] {doc}")
    return "\n".join(lines) + "\n"


def from_mapping(mechanism: Mechanism, data, *, source: str = "parameters"):
    data = dict(data)
    base = mechanism.preset(str(data.pop("preset", mechanism.model.default_preset)))
    data.pop("lqr", None)
    names = [f.name for f in fields(mechanism.model.parameters)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ParameterError(f"{source}: unknown key(s) {', '.join(unknown)} for mechanism "
                             f"{mechanism.name}; valid keys: preset, {', '.join(names)}"
                             + (", [lqr]" if mechanism.control is not None else ""))
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ParameterError(f"{source}: {key} = {value!r}: must be a finite number")
    return base.replace(**{k: float(v) for k, v in data.items()})


def load(mechanism: Mechanism, path: str | Path):
    return from_mapping(mechanism, read_toml(path), source=f"params={str(Path(path))!r}")


def lqr_table(path: str | Path | None) -> dict:
    """The ``[lqr]`` table of a parameter file (empty when absent)."""
    if path is None:
        return {}
    table = read_toml(path).get("lqr", {})
    if not isinstance(table, dict):
        raise ParameterError(f"params={str(path)!r}: [lqr] must be a table")
    return table
