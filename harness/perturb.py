"""Injected model errors: a modified parameter set for the reduced models only.

A specification is a comma list of ``name*factor`` (relative) or ``name=value``
(absolute), with the names of ``harness params --toml`` of any mechanism, for example
``m*1.001,La*0.99`` or ``b0=0.02``. MuJoCo keeps the true parameters, so the pair
MuJoCo/redundant then measures how large a model error the verdict sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from reduced_model.errors import ArgumentError
from reduced_model.parameters import ParameterError

__all__ = ["Perturbation", "PerturbationError", "parse_perturbation", "Change"]


class PerturbationError(ArgumentError):
    """A specification that names no parameter or gives no valid value."""

    default_argument = "perturb"


@dataclass(frozen=True)
class Change:
    name: str
    op: str          # "*" relative, "=" absolute
    value: float

    def __str__(self) -> str:
        return f"{self.name}{self.op}{self.value!r}"


@dataclass(frozen=True)
class Perturbation:
    """An ordered set of parameter changes (empty: the true model)."""

    changes: tuple[Change, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.changes)

    @property
    def label(self) -> str:
        return ",".join(str(c) for c in self.changes) or "none"

    def apply(self, params):
        if not self.changes:
            return params
        values = {}
        for c in self.changes:
            base = values.get(c.name, getattr(params, c.name))
            values[c.name] = base * c.value if c.op == "*" else c.value
        try:
            return params.replace(**values)
        except ParameterError as exc:
            raise PerturbationError(f"{self.label}: the perturbed set is invalid ({exc})") from None

    def relative(self, params) -> dict[str, float]:
        """Each changed parameter's relative change against `params`."""
        new = self.apply(params)
        return {c.name: getattr(new, c.name) / getattr(params, c.name) - 1.0
                for c in self.changes if getattr(params, c.name) != 0}

    def as_dict(self) -> dict | None:
        if not self.changes:
            return None
        return {"spec": self.label,
                "changes": [{"name": c.name, "op": c.op, "value": c.value} for c in self.changes]}


def parse_perturbation(spec: str, params) -> Perturbation:
    """Parse ``name*factor,name=value,...`` for the fields of `params` (a parameter
    dataclass), and check that the perturbed set is valid."""
    names = tuple(f.name for f in fields(params))
    changes = []
    seen = set()
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        op = "*" if "*" in part else "=" if "=" in part else None
        if op is None:
            raise PerturbationError(f"{part!r}: expected name*factor or name=value")
        name, _, text = (s.strip() for s in part.partition(op))
        if name not in names:
            raise PerturbationError(f"{part!r}: unknown parameter {name!r}; valid names "
                                    f"{', '.join(names)}")
        if name in seen:
            raise PerturbationError(f"{part!r}: {name} is changed twice")
        try:
            value = float(text)
        except ValueError:
            raise PerturbationError(f"{part!r}: {text!r} is not a number") from None
        if not math.isfinite(value) or (op == "*" and value <= 0):
            raise PerturbationError(f"{part!r}: a factor must be a finite number > 0, "
                                    "a value a finite number")
        seen.add(name)
        changes.append(Change(name, op, value))
    if not changes:
        raise PerturbationError(f"{spec!r}: no change given (e.g. m*1.001,La*0.99)")
    pert = Perturbation(tuple(changes))
    pert.apply(params)
    return pert


def parameter_changes(name: str, factor: float) -> Perturbation:
    """The perturbation scaling parameter `name` (or a `a+b` group) by `factor`."""
    return Perturbation(tuple(Change(n, "*", factor) for n in name.split("+")))
