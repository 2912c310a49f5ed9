"""The `harness` command.

``--mechanism NAME`` picks the mechanism (default ``ballbeam``). A mechanism that
brings its own command line (:attr:`~harness.mechanisms.base.Mechanism.commands`,
the Ball-and-Beam's: :mod:`harness.mechanisms.ballbeam.cli`) gets every subcommand;
any other gets the generic ones (:mod:`harness.commands`). ``--plugin MODULE``
imports MODULE first (it registers more mechanisms).
"""

from __future__ import annotations

import importlib
import sys

from .mechanisms import DEFAULT_MECHANISM, get_mechanism


def _peek(argv: list[str], option: str) -> list[str]:
    """Every value of `option` in argv (``--opt V`` or ``--opt=V``), before parsing."""
    out = []
    for k, arg in enumerate(argv):
        if arg == option and k + 1 < len(argv):
            out.append(argv[k + 1])
        elif arg.startswith(option + "="):
            out.append(arg.split("=", 1)[1])
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), "harness")
    for module in _peek(argv, "--plugin"):
        try:
            importlib.import_module(module)
        except ImportError as exc:
            print(f"harness {command}: error: argument --plugin: {module!r}: cannot import "
                  f"({exc})", file=sys.stderr)
            return 2
    names = _peek(argv, "--mechanism")
    try:
        mechanism = get_mechanism(names[-1] if names else DEFAULT_MECHANISM)
    except ValueError as exc:
        print(f"harness {command}: error: argument --mechanism: {exc}", file=sys.stderr)
        return 2
    if mechanism.commands is not None:
        return mechanism.commands(argv)
    from . import commands
    return commands.main(mechanism, argv)


if __name__ == "__main__":
    sys.exit(main())
