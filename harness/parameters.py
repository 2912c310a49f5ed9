"""Parameter sets of any mechanism as TOML: the keys are the dataclass's field names."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

from reduced_model.params import ParameterError, read_toml

from .mechanisms.base import Mechanism

__all__ = ["to_toml", "load", "from_mapping"]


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
    base = mechanism.preset(str(data.pop("preset", mechanism.default_preset)))
    names = [f.name for f in fields(mechanism.parameters)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ParameterError(f"{source}: unknown key(s) {', '.join(unknown)} for mechanism "
                             f"{mechanism.name}; valid keys: preset, {', '.join(names)}")
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ParameterError(f"{source}: {key} = {value!r}: must be a finite number")
    return base.replace(**{k: float(v) for k, v in data.items()})


def load(mechanism: Mechanism, path: str | Path):
    return from_mapping(mechanism, read_toml(path), source=f"params={str(Path(path))!r}")
