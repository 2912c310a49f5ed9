"""The tolerance a user holds MuJoCo to: per compared variable, a bound on its largest
discrepancy from the exact model, in the variable's own unit.

A verdict says whether a discrepancy is explained by the runs' numerical error; a
tolerance says whether it is small enough for the user's purpose. At a file's own
settings the two part: a coarse step makes the error estimate, and so the allowance,
large enough that ``consistent`` can sit beside a discrepancy no one would accept.

Syntax (validate's ``--tolerance``; roa's ``--tolerance`` is another thing, its bisection's
resolution in half-widths): ``TOL`` (every
compared variable), ``UNIT=TOL,..`` (every compared variable of that unit) and
``NAME=TOL,..`` (that variable), freely mixed. A name beats its unit, a unit beats a
bare TOL, and a variable none of them covers takes :data:`DEFAULT_TOLERANCE` for its
unit (no tolerance for a unit not listed there).
"""

from __future__ import annotations

import math
from typing import Mapping

from reduced_model.errors import ArgumentError

__all__ = ["DEFAULT_TOLERANCE", "parse_tolerance", "tolerance_text"]

#: The default bound per unit: 1 mrad (0.06 deg) and 0.1 mm on positions, ten times
#: that per second on rates, 1 mA on a current.
DEFAULT_TOLERANCE = {"rad": 1e-3, "m": 1e-4, "rad/s": 1e-2, "m/s": 1e-3, "A": 1e-3}


def _number(text: str, part: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ArgumentError(f"{part!r}: a tolerance is a finite number > 0", argument="tolerance")
    return value


def parse_tolerance(text: str | None, units: Mapping[str, str]) -> dict[str, float | None]:
    """Each compared variable's tolerance (None: none applies) from `text` (the syntax
    above; None or '': the defaults) over `units` (compared variable -> its unit); an
    ArgumentError blaming ``tolerance`` names what is wrong and what is valid."""
    bare, by_unit, by_name = None, {}, {}
    for part in filter(None, (t.strip() for t in (text or "").split(","))):
        key, sep, value = (s.strip() for s in part.partition("="))
        if not sep:
            if bare is not None:
                raise ArgumentError(f"{part!r}: a bare TOL given twice", argument="tolerance")
            bare = _number(key, part)
            continue
        if key in units:
            target = by_name
        elif key in units.values():
            target = by_unit
        else:
            raise ArgumentError(
                f"{part!r}: {key!r} is neither a compared variable ({', '.join(units)}) nor "
                f"the unit of one ({', '.join(dict.fromkeys(units.values()))})",
                argument="tolerance")
        if key in target:
            raise ArgumentError(f"{part!r}: {key} given twice", argument="tolerance")
        target[key] = _number(value, part)
    out = {}
    for name, unit in units.items():
        if name in by_name:
            out[name] = by_name[name]
        elif unit in by_unit:
            out[name] = by_unit[unit]
        elif bare is not None:
            out[name] = bare
        else:
            out[name] = DEFAULT_TOLERANCE.get(unit)
    return out


def tolerance_text(tolerance: Mapping[str, float | None], units: Mapping[str, str]) -> str:
    """'1e-3 rad (hip_L, hip_R), 1e-4 m (x)': the bounds grouped, as reports say them."""
    groups: dict[tuple[float | None, str], list[str]] = {}
    for name, tol in tolerance.items():
        groups.setdefault((tol, units[name]), []).append(name)
    parts = [(f"{tol:g} {unit}" if tol is not None else f"none ({unit})")
             + f" ({', '.join(names)})" for (tol, unit), names in groups.items()]
    return ", ".join(parts)
