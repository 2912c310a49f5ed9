"""What every subcommand's command line shares: one-line errors naming the argument
(exit 2), the exits of a handler, positive numbers, the parser and its epilog.

Errors below the command line carry the argument they blame
(:class:`reduced_model.errors.ArgumentError`: ``params``, ``dt``, ``setpoint``, ...);
:func:`flag_of` turns it into the flag the user typed, without reading the message."""

from __future__ import annotations

import argparse
import sys

from reduced_model.errors import ArgumentError

from ..api.arguments import (CLIError, blamed, flag_of, given,  # noqa: F401  (shared with the API)
                             positive_float)

__all__ = ["CLIError", "run_command", "positive_float", "flag_of", "given", "Parser",
           "EXIT_CODES"]


def run_command(command: str, handler, args, mechanism=None) -> int:
    """Run a subcommand's handler with the CLI's exits: bad input one line and 2 (a
    :class:`CLIError`, or an ArgumentError from below, its flag from :func:`blamed`), an
    interrupt 130, a closed pipe (``harness params | head``) quietly 0."""
    try:
        return handler(args)
    except CLIError as exc:
        print(f"harness {command}: error: {exc}", file=sys.stderr)
        return 2
    except ArgumentError as exc:
        message = " ".join(str(exc).split())
        print(f"harness {command}: error: argument {blamed(exc, args, mechanism)}: {message}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"harness {command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        sys.stderr.close()
        return 0


EXIT_CODES = ("exit codes: 0 success (validate: every MuJoCo/redundant case consistent, "
              "up to the failure where both fail alike, or same_failure: both failing "
              "alike by the first sample); 1 validate: some case differs or only one "
              "side fails; fit: not converged; 2 bad input (one line naming the argument; nothing written); "
              "130 interrupted by SIGINT/SIGTERM (the files cover the finished cases)")


class Parser(argparse.ArgumentParser):
    """Usage errors in one line, like every other bad input (exit 2). Flags are spelled in
    full: the mechanism and the MJCF options are read before the parser exists (it is built
    for them), so an abbreviation (``--mech``) could not mean the same thing to both."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("epilog", EXIT_CODES)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
