"""Keyword arguments -> the namespace the options' readers take, as the CLI's parser
would have built it from the same options.

Each subcommand's options, their attribute names and defaults, are listed here once for
the API (``tests/test_api.py`` checks them against the parser of every registered
mechanism); the mechanism-dependent ones (its model options, its design's set point, the
LQR weights, the held inputs, MuJoCo's plant options) apply where the parser would add
them. A value is given as Python values (numbers, sequences, mappings) and written in the
CLI's syntax, so that the same readers check it and blame the same flag."""

from __future__ import annotations

import argparse
import numbers
from collections.abc import Mapping, Sequence

from .arguments import CLIError, UsageError, positive_float

__all__ = ["COMMON", "COMMANDS", "namespace", "defaults_for", "text_of"]

#: What every subcommand with a mechanism takes.
COMMON = {"mechanism": None, "plugin": []}
_MJCF = {"mjcf": None, "key": None, "independent": None, "ctrl": None, "region": None,
         "rank_tol": None}
_PARAMS = {"preset": None, "params": None}
_PLANT = {"plant": None, "integrator": None, "dt": None}
_SWEEP = {**_PARAMS, "cases": None, "sampler": "sobol", "seed": 0, "ics": None,
          "duration": None, **_PLANT, "reduced_step": None, "levels": 2,
          "sample": None, "workers": 0, "chunk_size": 0}
_FEEDBACK = {"feedback": "state", "sensors": None, "observer": None, "noise": None,
             "quantization": None, "delay": 0.0}

#: Subcommand -> {attribute: default} of the options every mechanism gets (not ``--json``,
#: which only says how the CLI prints the result a function returns).
COMMANDS = {
    "validate": {**_SWEEP, "models": None, "perturb": None,
                 "tolerance_spec": None, "gate": None, "assemble": False, "scheduler": None,
                 "log_cases": "worst", "no_logs": False, "out": None,
                 "junit": None, **_MJCF},
    "simulate": {**_PARAMS, "model": "redundant", "ic": None, "duration": None,
                 "sample": None, "step": None, "csv": None,
                 **_MJCF},
    "params": {**_PARAMS, "toml": False, **_MJCF},
    "power": {**_SWEEP, "parameters": None, "share": 0.95, "method": "sensitivity",
              "iterations": 4, "out": None},
    "roa": {**_PARAMS, **_PLANT, "reduced_step": None, "plane": None, "rays": 32,
            "models": None, "tolerance": 0.02, "s_max": 20.0, "horizon": None, "workers": 0,
            "out": None},
    "sensors": {**_PARAMS, "rates": False},
    "design": {**_PARAMS},
    "fit": {**_PARAMS, "data": None, "parameters": None, "model": "redundant", "noise": None,
            "hold": None, "case": None, "source": "mujoco", "step": None, "richardson": None,
            "richardson_ratio": None, "richardson_order": None, "max_iterations": 40,
            "out": None},
    "compare": {"run_a": None, "run_b": None, "factor": 2.0, "strict": False},
    # tune's searched integrators and loop bound as harness.studies.tune has them
    # (INTEGRATORS, DEFAULT_LOOP_TOLERANCE; tests/test_api.py checks them against its
    # parser), written here so that reading this table imports no study.
    "tune": {"tolerance_spec": None, "loop_tolerance": 1e-4,
             "integrators": "euler,implicitfast,implicit,rk4,discrete", "write": None,
             "cases": None, "sampler": "sobol", "seed": 0, "duration": None, "sample": None,
             "assemble": False, "no_revalidate": False, "out": None, **_MJCF},
}

#: The options whose presence depends on the mechanism, per subcommand.
_DESIGNED = ("validate", "simulate", "power", "roa", "sensors", "design")
_PLANTED = ("simulate",)            # validate, power, roa: always in their tables


def defaults_for(command: str, mechanism) -> dict:
    """{attribute: default} of `command`'s options for `mechanism`, as its parser has them
    (without ``mechanism`` and ``plugin``)."""
    out = dict(COMMANDS[command])
    if command in ("compare",):
        return out
    if command != "params":
        for opt in mechanism.model.options:
            out[opt.name] = None
    if command in _DESIGNED and mechanism.control is not None:
        for opt in mechanism.control.options:
            out[opt.name] = None
        out["q"] = None
        out["r"] = None
        if command in ("validate", "power"):
            out["control_period"] = None
        if command in ("validate", "simulate"):
            out.update(_FEEDBACK)
        if command == "simulate":
            out["seed"] = 0
    if command == "simulate":
        if mechanism.inputs:
            out["inputs"] = None
        if len(mechanism.inputs) == 1:
            out["voltage"] = None
        if mechanism.control is not None:
            out["control_period"] = None
        if mechanism.has_mujoco:
            out.update(_PLANT)
    return out


def text_of(value, keyword: str) -> str | None:
    """A Python value in the CLI's syntax: a mapping as ``NAME=V,..``, a sequence or an
    array (numpy's, via ``tolist()``) as ``A,B,..``, an integer (int, numpy's) as its
    digits, a real number (float, numpy's) exactly (``repr(float(v))``: ``0.05``, not
    ``np.float64(0.05)``), a path as its text, a string as it is."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, bool) or type(value).__name__ == "bool_":
        raise CLIError(flag(keyword), f"{value!r}: a value expected, not a bool")
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, Mapping):
        return ",".join(f"{k}={text_of(v, keyword)}" for k, v in value.items())
    if hasattr(value, "tolist") and not isinstance(value, Sequence):    # an ndarray
        listed = value.tolist()
        return text_of(listed if isinstance(listed, list) else [listed], keyword)
    if isinstance(value, (Sequence, set, frozenset)):
        return ",".join(text_of(v, keyword) for v in value)
    if hasattr(value, "__fspath__"):
        import os
        return os.fspath(value)
    return str(value)


def flag(keyword: str) -> str:
    return "--tolerance" if keyword == "tolerance_spec" else "--" + keyword.replace("_", "-")


#: Options that are numbers on the command line (argparse's type), checked as it would.
_POSITIVE = ("dt", "reduced_step", "control_period", "sample", "duration", "step", "horizon",
             "richardson_ratio", "richardson_order", "loop_tolerance")
_INTS = ("cases", "seed", "levels", "workers", "chunk_size", "iterations", "rays",
         "max_iterations", "case")
_FLOATS = ("delay", "share", "s_max", "factor", "voltage", "tolerance")


def number_of(value, keyword: str, kind):
    if value is None:
        return None
    if isinstance(value, bool):
        raise CLIError(flag(keyword), f"{value!r}: a number expected")
    try:
        number = kind(value)
        if kind is int and number != value and not isinstance(value, str):
            raise ValueError
    except (TypeError, ValueError):
        what = "an integer" if kind is int else "a number"
        raise CLIError(flag(keyword), f"{value!r}: {what} expected") from None
    return number


def _models(mechanism):
    from ..forms import reduced_models
    return reduced_models(mechanism) + (("mujoco",) if mechanism.has_mujoco else ())


def _samplers(mechanism):
    from ..sweep import SAMPLERS
    return tuple(SAMPLERS)


def _observers(mechanism):
    from reduced_model.observer import OBSERVERS
    return tuple(OBSERVERS)


def _reduced(mechanism):
    from ..forms import reduced_models
    return reduced_models(mechanism)


#: Options with a fixed set of values (argparse's choices), as the CLI's parser has them.
_CHOICES = {"sampler": _samplers, "log_cases": lambda m: ("worst", "all"),
            "feedback": lambda m: ("state", "observer"),
            "method": lambda m: ("sensitivity", "bisection"),
            "plant": lambda m: tuple(m.plant_setups), "observer": _observers}
#: Per subcommand, the options argparse requires.
_REQUIRED = {"fit": ("data", "parameters")}


class _Parser(argparse.ArgumentParser):
    """argparse's checks and words, raised (a :class:`UsageError` naming the flag)
    instead of printed with exit 2."""

    def error(self, message):
        if message.startswith("argument "):
            raise UsageError(message[len("argument "):].split(":", 1)[0].split("/")[0],
                             message)
        required = "the following arguments are required: "
        if message.startswith(required):
            raise UsageError(message[len(required):].split(",")[0].strip(), message)
        raise UsageError(f"harness {self.prog}", message)


def _parser(command: str, mechanism, defaults: dict) -> tuple[_Parser, dict]:
    """`command`'s options for `mechanism` in argparse, typed and checked as the CLI's
    parser has them (types, choices, required, --preset/--params exclusive); with
    {attribute: flag}."""
    parser = _Parser(prog=command, add_help=False, allow_abbrev=False)
    own = {o.name: o for o in mechanism.model.options}
    if mechanism.control is not None and command != "params":
        own.update({o.name: o for o in mechanism.control.options})
    flags = {attr: own[attr].flag if attr in own else flag(attr) for attr in defaults}
    exclusive = parser.add_mutually_exclusive_group()
    for attr, default in defaults.items():
        where = exclusive if attr in ("preset", "params") else parser
        kw = {"dest": attr, "default": default}
        if isinstance(default, bool):
            kw["action"] = "store_true"
        elif attr == "ic":
            kw["action"] = "append"
        elif attr in _INTS:
            kw["type"] = int
        elif attr in _POSITIVE:
            kw["type"] = positive_float(flags[attr])
        elif attr in _FLOATS:
            kw["type"] = float
        if attr in _CHOICES:
            kw["choices"] = _CHOICES[attr](mechanism)
        elif attr == "model":
            kw["choices"] = _reduced(mechanism) if command == "fit" else _models(mechanism)
        elif attr in own and own[attr].choices:
            kw["choices"] = own[attr].choices
        if attr in _REQUIRED.get(command, ()):
            kw["required"] = True
        where.add_argument(flags[attr], **kw)
    return parser, flags


def namespace(command: str, mechanism, given: dict) -> argparse.Namespace:
    """The namespace of `command` for `mechanism` with the keyword arguments `given` (the
    API's names: ``tolerance`` is validate's ``--tolerance`` spec; mappings, sequences and
    arrays in Python), parsed by argparse from the command line they spell (so that its
    errors are the CLI's words), with ``argv`` listing the flags given (what an error
    blames)."""
    defaults = defaults_for(command, mechanism)
    parser, flags = _parser(command, mechanism, defaults)
    argv = []
    for keyword, value in given.items():
        attr = ("tolerance_spec" if (command in ("validate", "tune") and keyword == "tolerance")
                else keyword)
        if attr not in defaults:
            known = sorted("tolerance" if k == "tolerance_spec" else k for k in defaults)
            raise CLIError(f"--{keyword.replace('_', '-')}",
                           f"harness {command} has no option {keyword!r} for mechanism "
                           f"{getattr(mechanism, 'name', '')!r} (keywords: {', '.join(known)})")
        if value is None:
            continue
        if isinstance(defaults[attr], bool):
            if not isinstance(value, bool):
                raise CLIError(flags[attr], f"{value!r}: True or False expected")
            if value:
                argv.append(flags[attr])
            continue
        argv.append(f"{flags[attr]}={text_of(value, attr)}")
    ns = parser.parse_args(argv)
    ns.command = command
    ns.argv = argv
    return ns
