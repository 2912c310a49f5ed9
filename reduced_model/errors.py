"""The engine's one error for bad input: it names the argument it blames.

``argument`` is the keyword, field or option at fault as the caller's interface spells
it (``"params"``, ``"delay"``, ``"dt"``), so that a front end maps it onto its own
spelling (a command-line flag) without reading the message, which is for people.
"""

from __future__ import annotations

__all__ = ["ArgumentError"]


class ArgumentError(ValueError):
    """Bad input: the message names the value and the valid range, ``argument`` what is
    at fault."""

    #: Blamed when the raiser names nothing else.
    default_argument = "input"

    def __init__(self, message: str, *, argument: str | None = None):
        super().__init__(message)
        self.argument = argument or self.default_argument
