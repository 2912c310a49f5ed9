"""What every subcommand's command line shares: one-line errors naming the argument
(exit 2), the exits of a handler, positive numbers, the parser and its epilog."""

from __future__ import annotations

import argparse
import math


class CLIError(Exception):
    """Bad input: printed as one line naming the argument; exit code 2."""

    def __init__(self, argument: str, message: str):
        super().__init__(f"argument {argument}: {message}")
        self.argument = argument


def run_command(command: str, handler, *args) -> int:
    """Run a subcommand's handler with the CLI's exits: bad input one line and 2, an
    interrupt 130, a closed pipe (``harness params | head``) quietly 0."""
    import sys
    try:
        return handler(*args)
    except CLIError as exc:
        print(f"harness {command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"harness {command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        sys.stderr.close()
        return 0


def positive_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{name}={text}: must be a finite number > 0")
        return value
    return parse


EXIT_CODES = ("exit codes: 0 success (validate: every MuJoCo/redundant case consistent, "
              "up to the failure where both fail alike, or same_failure: both failing "
              "alike by the first sample); 1 validate: some case differs or only one "
              "side fails; fit: not converged; 2 bad input (one line naming the argument; nothing written); "
              "130 interrupted by SIGINT/SIGTERM (the files cover the finished cases)")


class Parser(argparse.ArgumentParser):
    """Usage errors in one line, like every other bad input (exit 2)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("epilog", EXIT_CODES)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
