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
import math
from collections.abc import Mapping

from .arguments import CLIError

__all__ = ["COMMON", "COMMANDS", "namespace", "defaults_for", "text_of"]

#: What every subcommand with a mechanism takes.
COMMON = {"mechanism": None, "plugin": []}
_MJCF = {"mjcf": None, "key": None, "independent": None, "ctrl": None, "region": None}
_PARAMS = {"preset": None, "params": None}
_PLANT = {"plant": None, "integrator": None, "dt": None}
_SWEEP = {**_PARAMS, "cases": None, "sampler": "sobol", "seed": 0, "ics": None,
          "duration": None, **_PLANT, "reduced_step": None, "levels": 2,
          "sample": None, "workers": 0, "chunk_size": 0}
_FEEDBACK = {"feedback": "state", "sensors": None, "observer": None, "noise": None,
             "quantization": None, "delay": 0.0}

#: Subcommand -> {attribute: default} of the options every mechanism gets.
COMMANDS = {
    "validate": {**_SWEEP, "models": None, "perturb": None,
                 "tolerance_spec": None, "gate": None, "assemble": False, "scheduler": None,
                 "log_cases": "worst", "no_logs": False, "out": None, "json": False,
                 "junit": None, **_MJCF},
    "simulate": {**_PARAMS, "model": "redundant", "ic": None, "duration": None,
                 "sample": None, "step": None, "csv": None,
                 "json": False, **_MJCF},
    "params": {**_PARAMS, "toml": False, **_MJCF},
    "power": {**_SWEEP, "parameters": None, "share": 0.95, "method": "sensitivity",
              "iterations": 4, "out": None, "json": False},
    "roa": {**_PARAMS, **_PLANT, "reduced_step": None, "plane": None, "rays": 32,
            "models": None, "tolerance": 0.02, "s_max": 20.0, "horizon": None, "workers": 0,
            "out": None, "json": False},
    "sensors": {**_PARAMS, "rates": False, "json": False},
    "design": {**_PARAMS, "json": False},
    "fit": {**_PARAMS, "data": None, "parameters": None, "model": "redundant", "noise": None,
            "hold": None, "case": None, "source": "mujoco", "step": None, "richardson": None,
            "richardson_ratio": None, "richardson_order": None, "max_iterations": 40,
            "out": None, "json": False},
    "compare": {"run_a": None, "run_b": None, "factor": 2.0, "strict": False, "json": False},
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
    """A Python value in the CLI's syntax: a mapping as ``NAME=V,..``, a sequence as
    ``A,B,..``, a number exactly (``repr``), a string as it is."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, bool):
        raise CLIError(flag(keyword), f"{value!r}: a value expected, not a bool")
    if isinstance(value, Mapping):
        return ",".join(f"{k}={text_of(v, keyword)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ",".join(text_of(v, keyword) for v in value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int) or hasattr(value, "__float__"):
        return repr(float(value)) if not isinstance(value, int) else str(value)
    if hasattr(value, "__fspath__"):
        import os
        return os.fspath(value)
    return str(value)


def flag(keyword: str) -> str:
    return "--tolerance" if keyword == "tolerance_spec" else "--" + keyword.replace("_", "-")


#: Options that are numbers on the command line (argparse's type), checked as it would.
_POSITIVE = ("dt", "reduced_step", "control_period", "sample", "duration", "step", "horizon",
             "richardson_ratio", "richardson_order")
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


#: Options with a fixed set of values (argparse's choices).
_CHOICES = {"sampler": _samplers, "log_cases": lambda m: ("worst", "all"),
            "feedback": lambda m: ("state", "observer"),
            "method": lambda m: ("sensitivity", "bisection"),
            "plant": lambda m: tuple(m.plant_setups)}


def namespace(command: str, mechanism, given: dict) -> argparse.Namespace:
    """The namespace of `command` for `mechanism` with the keyword arguments `given` (the
    API's names: ``tolerance`` is validate's ``--tolerance`` spec; mappings and sequences
    in Python), with ``argv`` listing the flags given (what an error blames)."""
    defaults = defaults_for(command, mechanism)
    values = dict(defaults)
    argv = []
    for keyword, value in given.items():
        attr = "tolerance_spec" if (command == "validate" and keyword == "tolerance") else keyword
        if attr not in defaults:
            known = sorted("tolerance" if k == "tolerance_spec" else k for k in defaults)
            raise CLIError(f"--{keyword.replace('_', '-')}",
                           f"harness {command} has no option {keyword!r} for mechanism "
                           f"{getattr(mechanism, 'name', '')!r} (keywords: {', '.join(known)})")
        if value is None:
            continue
        if attr in _INTS:
            value = number_of(value, attr, int)
        elif attr in _POSITIVE:
            value = number_of(value, attr, float)
            if not (math.isfinite(value) and value > 0):
                raise CLIError(flag(attr), f"{flag(attr)}={value!r}: must be a finite number > 0")
        elif attr in _FLOATS:
            value = number_of(value, attr, float)
        elif isinstance(defaults[attr], bool):
            if not isinstance(value, bool):
                raise CLIError(flag(attr), f"{value!r}: True or False expected")
        elif attr == "ic":
            items = value.items() if isinstance(value, Mapping) else None
            value = ([f"{k}={text_of(v, attr)}" for k, v in items] if items is not None
                     else [text_of(value, attr)])
        elif attr in _CHOICES:
            choices = _CHOICES[attr](mechanism)
            if value not in choices:
                raise CLIError(flag(attr), f"invalid choice: {value!r} (choose from "
                                           f"{', '.join(map(repr, choices))})")
        elif attr == "plugin":
            value = list(value)
        else:
            value = text_of(value, attr)
        values[attr] = value
        argv += [flag(attr), str(value)]
    ns = argparse.Namespace(**values)
    ns.command = command
    ns.argv = argv
    return ns
