"""What the stages of a derivation share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .coordinates import Coordinates
from .emit import Emitter
from .kinematics import Kinematics
from .reading import Reader
from .symbols import ParameterTable


@dataclass(frozen=True)
class Context:
    """The compiled model and its reader, the coordinates, the parameter table (which
    the stages fill, in the order they run), the emitter and the kinematics."""

    model: Any
    reader: Reader
    coords: Coordinates
    params: ParameterTable
    emitter: Emitter
    kinematics: Kinematics
