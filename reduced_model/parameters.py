"""What every mechanism's parameters share: a frozen dataclass of real fields, each with a
unit and a description (:class:`ParameterSet`, :func:`field_doc`), checked on
construction (:func:`check_real_fields`, :class:`ParameterError` naming the field, the
value and the valid range), and read from TOML (:func:`read_toml`).

A mechanism's parameters, as a new mechanism declares them::

    @dataclass(frozen=True)
    class FourBarParameters(ParameterSet):
        l1: float = field(metadata=field_doc("l_1", "m", "crank length"))
        ...
        def __post_init__(self):
            check_real_fields(self)          # finite reals, stored as float
            if self.l1 <= 0:
                raise ParameterError(f"l1={self.l1!r}: must be > 0")
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from .errors import ArgumentError

__all__ = ["ParameterError", "ParameterSet", "check_real_fields", "field_doc", "read_toml"]


class ParameterError(ArgumentError):
    """An invalid parameter value or file; the message names the field, value and range."""

    default_argument = "params"


def check_real_fields(params) -> None:
    """Every field of a parameter dataclass a finite real number, stored as float."""
    for f in fields(params):
        value = getattr(params, f.name)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ParameterError(f"{f.name}={value!r}: must be a real number")
        if not math.isfinite(value):
            raise ParameterError(f"{f.name}={value!r}: must be finite")
        object.__setattr__(params, f.name, float(value))


def field_doc(symbol: str, unit: str, text: str) -> dict[str, str]:
    """Field metadata: ``field(metadata=field_doc("k_1", "V s/rad", "back-EMF constant"))``."""
    return {"symbol": symbol, "unit": unit, "doc": text}


class ParameterSet:
    """What every frozen parameter dataclass offers: its fields with units and docs
    (``symbol``/``unit``/``doc`` metadata; the symbol defaults to the field's name)."""

    def replace(self, **changes: float):
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def field_table(cls) -> list[tuple[str, str, str, str]]:
        """(name, symbol, unit, description) for every field."""
        return [(f.name, f.metadata.get("symbol") or f.name, f.metadata["unit"],
                 f.metadata["doc"]) for f in fields(cls)]


def read_toml(path: str | Path) -> dict[str, Any]:
    """A parameter file's table, or a ParameterError naming the file and what is wrong."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"params={str(path)!r}: no such file") from None
    except IsADirectoryError:
        raise ParameterError(f"params={str(path)!r}: is a directory, not a TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"params={str(path)!r}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ParameterError(f"params={str(path)!r}: cannot read ({exc.strerror})") from None
    return data
