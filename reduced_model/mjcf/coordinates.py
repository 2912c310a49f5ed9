"""The system's coordinates: the mechanism's hinge and slide joints, in joint order,
with their position and velocity symbols."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .reading import Reader
from .symbols import Names
from .trigpoly import BASE


@dataclass
class Coord:
    joint_id: int
    name: str
    kind: str                 # "hinge" | "slide"
    symbol: sp.Symbol
    velocity: sp.Symbol
    qposadr: int
    dofadr: int
    qpos0: float
    unit: int                 # key unit: BASE**index within its kind
    index: int                # index within its kind


class Coordinates:
    """The coordinates (iterable, indexable), their symbols ``q`` and velocities ``v``
    (lists, in the same order), ``position`` (joint id -> index) and ``hinges`` /
    ``slides`` (the coordinates of each kind, in order)."""

    def __init__(self, model, reader: Reader, joint_ids, names: Names):
        items: list[Coord] = []
        nh = ns = 0
        for j in joint_ids:
            kind = "hinge" if model.jnt_type[j] == int(reader.mj.mjtJoint.mjJNT_HINGE) else "slide"
            sym = sp.Symbol(names.take(reader.joint_name[j]), real=True)
            index = nh if kind == "hinge" else ns
            items.append(Coord(j, reader.joint_name[j], kind, sym, sym, int(model.jnt_qposadr[j]),
                               int(model.jnt_dofadr[j]), float(model.qpos0[model.jnt_qposadr[j]]),
                               BASE**index, index))
            if kind == "hinge":
                nh += 1
            else:
                ns += 1
        # The velocities are named after every position is, so that a joint named like
        # another's velocity keeps its own name.
        for c in items:
            c.velocity = sp.Symbol(names.take(f"{c.symbol}_dot"), real=True)
        self._items = items
        self.position = {c.joint_id: k for k, c in enumerate(items)}
        self.q = [c.symbol for c in items]
        self.v = [c.velocity for c in items]
        self.hinges = [c for c in items if c.kind == "hinge"]
        self.slides = [c for c in items if c.kind == "slide"]

    def __iter__(self):
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, k: int) -> Coord:
        return self._items[k]

    def rate(self, expr: sp.Expr) -> sp.Expr:
        """d expr / dt along the coordinates' velocities."""
        return sp.Add(*[sp.diff(expr, q) * v for q, v in zip(self.q, self.v)])

    def generalized_force(self, length: sp.Expr, force: sp.Expr) -> list[tuple[sp.Symbol, sp.Expr]]:
        """The generalized forces of `force` acting along `length`: (q, force dlength/dq)
        for every coordinate q that `length` depends on."""
        out = []
        for q in self.q:
            dq = sp.diff(length, q)
            if dq != 0:
                out.append((q, force * dq))
        return out
