"""Bad arguments, for the command line and the Python API alike: the one error of the
options' readers (:class:`CLIError`, naming the flag), and how an
:class:`~reduced_model.errors.ArgumentError` from below, which names the argument as the
harness spells it (``params``, ``dt``, ``setpoint``), is turned into the flag the user gave
(:func:`blamed`). The API turns both into :class:`HarnessArgumentError` (a ValueError)
whose ``argument`` is the keyword argument and whose message is the CLI's."""

from __future__ import annotations

import argparse
import math

from reduced_model.errors import ArgumentError

__all__ = ["MJCF_COMMANDS", "CLIError", "UsageError", "HarnessArgumentError", "flag_of", "given", "blamed",
           "keyword_of", "positive_float"]


#: The subcommands that take a closed-chain MJCF of the user's own (``--mjcf FILE.xml``,
#: with the import's ``--key``, ``--independent``, ``--ctrl``, ``--region``): the command
#: line's and the API's one list.
MJCF_COMMANDS = ("validate", "simulate", "params", "tune")


class CLIError(Exception):
    """Bad input: printed as one line naming the argument; exit code 2."""

    def __init__(self, argument: str, message: str):
        super().__init__(f"argument {argument}: {message}")
        self.argument = argument


class UsageError(CLIError):
    """argparse's own message about `argument` (``argument --cases: invalid int value:
    'x'``, ``the following arguments are required: --data``), as it words it."""

    def __init__(self, argument: str, message: str):
        Exception.__init__(self, message)
        self.argument = argument


def positive_float(name: str):
    """argparse's type of a finite number > 0, the message naming `name` and the text given
    (``--dt=0: must be a finite number > 0``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{name}={text}: must be a finite number > 0")
        return value
    return parse


#: Arguments whose flag is not ``--`` and the argument's name with dashes.
_FLAGS = {"sample_period": "--sample", "drive": "--plant", "initial_state": "--ic",
          "reference": "--key"}


def given(args, flag: str) -> bool:
    """Did the command line give `flag` (``--flag V`` or ``--flag=V``)?"""
    return any(a == flag or a.startswith(flag + "=") for a in getattr(args, "argv", ()))


def _params_flag(args) -> str:
    return "--params" if getattr(args, "params", None) else "--preset"


def flag_of(argument: str, args, mechanism=None) -> str:
    """The command-line flag of an error's `argument`: itself when it is one already (or a
    positional such as RUN_A); the parameter options for ``params``; the set-point option
    given (or the parameters) for ``setpoint``; the weights given (or the parameters) for
    ``weights``; the mechanism's own option for a model option; else ``--name``."""
    if argument.startswith("-") or argument.isupper():
        return argument
    if argument in ("params", "preset"):
        return _params_flag(args)
    if argument == "mechanism":
        return "--mjcf" if getattr(args, "mjcf", None) else "--mechanism"
    if argument == "setpoint":
        spec = getattr(mechanism, "control", None)
        flags = [o.flag for o in (spec.options if spec is not None else ())]
        return next((f for f in flags if given(args, f)), _params_flag(args))
    if argument == "weights":
        return next((f for f in ("--r", "--q") if given(args, f)), _params_flag(args))
    if mechanism is not None:
        for option in mechanism.model.options:
            if option.name == argument:
                return option.flag
    return _FLAGS.get(argument) or "--" + argument.replace("_", "-")


def blamed(exc: ArgumentError, args, mechanism=None) -> str:
    """The flag an error blames: its argument's, unless the user gave none of that and did
    give one of the rule's other arguments (``ConfigError.alternatives``)."""
    flags = [flag_of(a, args, mechanism)
             for a in (exc.argument, *getattr(exc, "alternatives", ()))]
    if not given(args, flags[0]):
        return next((f for f in flags[1:] if given(args, f)), flags[0])
    return flags[0]


class HarnessArgumentError(ArgumentError):
    """Bad input to a :mod:`harness` function (a ValueError): ``argument`` is the keyword
    argument at fault (``"cases"``, ``"mjcf"``), ``flag`` the CLI's flag for it
    (``"--cases"``); the message is the CLI's one line (``argument --cases: ...``)."""

    def __init__(self, message: str, *, argument: str, flag: str):
        super().__init__(message, argument=argument)
        self.flag = flag


#: Flags whose keyword argument is not the flag's name with underscores.
_KEYWORDS = {"--tolerance": "tolerance", "RUN_A": "run_a", "RUN_B": "run_b",
             "logs/": "out"}


def keyword_of(flag: str) -> str:
    """The API's keyword argument of a CLI flag: ``--reduced-step`` -> ``reduced_step``."""
    if flag in _KEYWORDS:
        return _KEYWORDS[flag]
    return flag.lstrip("-").replace("-", "_")
