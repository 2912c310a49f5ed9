"""The symbols of a derivation: valid, distinct names, and the parameter table (every
number of the expressions is a parameter symbol, its value in the parameter vector)."""

from __future__ import annotations

import builtins
import keyword
import re

import numpy as np
import sympy as sp

from .records import ParameterInfo

#: Names a symbol must not take: the generated code's own argument and module names
#: (q, v, w, x, u, p, z, np, math, njit), numpy's names (the NumPy rendering binds its
#: functions by name), Python keywords and builtins (range, abs, ... in the kernels).
RESERVED_NAMES = (frozenset({"q", "v", "w", "x", "u", "p", "z", "np", "numpy", "math",
                             "njit", "range", "abs"})
                  | frozenset(n for n in dir(np) if not n.startswith("_"))
                  | frozenset(dir(builtins)) | frozenset(keyword.kwlist))


class Names:
    """Allocates distinct valid identifiers (see :data:`RESERVED_NAMES`)."""

    def __init__(self):
        self.used: set[str] = set()

    def take(self, base: str) -> str:
        name = re.sub(r"\W", "_", base or "").lstrip("_") or "e"
        if name[0].isdigit():
            name = "n" + name
        if name in RESERVED_NAMES:
            name += "_"
        candidate, k = name, 2
        while candidate in self.used or candidate in RESERVED_NAMES:
            candidate = f"{name}_{k}"
            k += 1
        self.used.add(candidate)
        return candidate


class ParameterTable:
    """The parameter table: every number of the expressions is a symbol here.

    ``named`` is for the model's own numbers (one symbol each, named after where it
    comes from); ``derived`` for coefficients computed here (named ``c<k>``, one symbol
    per distinct magnitude). Exact integers are written as integers instead. The
    symbols are numbered in the order they are asked for, so the stages of the
    derivation ask in a fixed order.
    """

    def __init__(self, names: Names):
        self.names = names
        self.symbols: list[sp.Symbol] = []
        self.values: list[float] = []
        self.sources: list[str] = []
        self._derived: dict[float, sp.Symbol] = {}

    @staticmethod
    def _exact(value: float):
        if value == 0.0:
            return sp.Integer(0)
        if float(value).is_integer() and abs(value) <= 2.0**31:
            return sp.Integer(int(value))
        return None

    def _new(self, base: str, value: float, source: str) -> sp.Symbol:
        sym = sp.Symbol(self.names.take(base), real=True)
        self.symbols.append(sym)
        self.values.append(float(value))
        self.sources.append(source)
        return sym

    def named(self, base: str, value: float, source: str) -> sp.Expr:
        value = float(value)
        exact = self._exact(value)
        return exact if exact is not None else self._new(base, value, source)

    def derived(self, value: float) -> sp.Expr:
        value = float(value)
        exact = self._exact(value)
        if exact is not None:
            return exact
        mag = abs(value)
        sym = self._derived.get(mag)
        if sym is None:
            sym = self._new(f"c{len(self._derived)}", mag,
                            "derived: kinematic coefficient computed from the model's numbers")
            self._derived[mag] = sym
        return sym if value > 0 else -sym

    def vector(self) -> np.ndarray:
        """The parameter vector: the values in the symbols' order."""
        return np.array(self.values, dtype=float)

    def info(self) -> tuple[ParameterInfo, ...]:
        return tuple(ParameterInfo(s, v, src)
                     for s, v, src in zip(self.symbols, self.values, self.sources))
