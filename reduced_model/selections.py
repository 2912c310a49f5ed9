"""The exact selections of a force clamp, one definition for every rendering.

A clamp (MuJoCo's ``forcerange``, ``actuatorfrcrange``) is ``Min``/``Max`` in the
expressions; a tendon's ``actuatorfrcrange`` with a zero end also needs :class:`Step`
(MuJoCo scales the tendon's forces by 0 / total beyond that end: a factor 0 or 1).
:class:`SelectionPrinter` prints them as calls of ``_max``, ``_min`` and ``_step``, which
select one operand (or 0.0/1.0) exactly, comparing real parts (a complex step keeps the
imaginary part of the branch taken), a NaN passing through; :data:`SCALAR_SOURCE` defines
them for numba (float64 and complex128 alike) and :data:`NUMPY_SOURCE` for NumPy arrays,
so every rendering selects the same operand bit for bit.
"""

from __future__ import annotations

import sympy as sp

__all__ = ["NUMPY_SOURCE", "SCALAR_SOURCE", "SelectionPrinter", "Step", "numpy_functions"]


class Step(sp.Function):
    """1 where the argument is >= 0 (or NaN), else 0: MuJoCo's factor 0 / total beyond a
    zero end of a tendon's ``actuatorfrcrange`` (``Step(total)`` for a low end 0: the
    forces are scaled only where total < 0). Its derivative is 0 (it is constant on each
    side; its switching function, the argument, is located in a run)."""

    nargs = 1

    @classmethod
    def eval(cls, x):
        if x.is_number and x.is_extended_real:
            return sp.S.Zero if x < 0 else sp.S.One
        return None

    def fdiff(self, argindex=1):
        return sp.S.Zero


class SelectionPrinter:
    """Mixin for a NumPyPrinter: Min/Max as nested ``_max``/``_min`` of two operands and
    :class:`Step` as ``_step``."""

    def _minmax(self, expr, fn: str) -> str:
        args = [self._print(a) for a in expr.args]
        out = args[-1]
        for a in reversed(args[:-1]):
            out = f"{fn}({a}, {out})"
        return out

    def _print_Max(self, expr):
        return self._minmax(expr, "_max")

    def _print_Min(self, expr):
        return self._minmax(expr, "_min")

    def _print_Step(self, expr):
        return f"_step({self._print(expr.args[0])})"


#: numba's scalar selections (``.real`` is the number itself on a float64).
SCALAR_SOURCE = '''
@njit(cache=True, error_model="numpy")
def _max(a, b):
    return a if (a.real > b.real or a.real != a.real) else b


@njit(cache=True, error_model="numpy")
def _min(a, b):
    return a if (a.real < b.real or a.real != a.real) else b


@njit(cache=True, error_model="numpy")
def _step(x):
    return 0.0 if x.real < 0.0 else 1.0
'''

#: The same selections on NumPy arrays (``np`` bound by the module that runs it).
NUMPY_SOURCE = '''
def _max(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.where((a.real > b.real) | (a.real != a.real), a, b)


def _min(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.where((a.real < b.real) | (a.real != a.real), a, b)


def _step(x):
    return np.where(np.asarray(x).real < 0.0, 0.0, 1.0)
'''


def numpy_functions() -> dict:
    """``_max``, ``_min`` and ``_step`` of :data:`NUMPY_SOURCE`, for a namespace."""
    import numpy as np
    namespace = {"np": np}
    exec(compile(NUMPY_SOURCE, "<reduced_model.selections>", "exec"), namespace)
    return {k: namespace[k] for k in ("_max", "_min", "_step")}
