"""The reference configuration (a keyframe, or qpos0), where the constraint rows' rank,
the choice of independent coordinates and condition (3) are decided, and the numeric
value of expressions there."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import sympy as sp

from .. import codegen
from ..errors import ArgumentError
from .coordinates import Coordinates
from .reading import Reader, obj_name
from .symbols import ParameterTable


class Reference:
    """``name`` (``'qpos0'`` or the keyframe's), MuJoCo's full ``qpos`` there and ``q``,
    the coordinates' values (in coordinate order), and MuJoCo's ``act`` there (``act``:
    the keyframe's ``key_act``, zero for qpos0, as ``mj_resetData`` leaves it)."""

    def __init__(self, model, reader: Reader, keyframe: str | None, coords: Coordinates,
                 params: ParameterTable):
        if keyframe is None:
            self.name, self.qpos = "qpos0", np.array(model.qpos0, dtype=float)
            self.act = np.zeros(model.na)
        else:
            keys = [obj_name(model, reader.mj.mjtObj.mjOBJ_KEY, k, "key")
                    for k in range(model.nkey)]
            if keyframe not in keys:
                raise ArgumentError(f"reference={keyframe!r}: no such keyframe; keyframes: "
                                    f"{', '.join(keys) or 'none'}", argument="reference")
            self.name = keyframe
            self.qpos = np.array(model.key_qpos[keys.index(keyframe)], dtype=float)
            self.act = np.array(model.key_act[keys.index(keyframe)], dtype=float)
        self.q = np.array([self.qpos[c.qposadr] for c in coords])
        self._coords = coords
        self._params = params

    def evaluate(self, exprs: Sequence[sp.Expr], shape: tuple[int, ...]) -> np.ndarray:
        """The values of `exprs` (in the coordinates and the parameters) here, as an
        array of `shape`."""
        src = codegen.generate("_f", [("q", self._coords.q)], self._params.symbols, list(exprs),
                               shape)
        return codegen.compile_source(src, "_f")(self.q[None, :], self._params.vector())[0]
