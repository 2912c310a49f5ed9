"""`harness params`: print a parameter set (as TOML to edit and feed back with --params)."""

from __future__ import annotations

import sys

from .. import parameters
from . import common

__all__ = ["add_parser", "run"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("params", help="print a parameter set")
    common.add_parameter_options(p, mechanism)
    p.add_argument("--toml", action="store_true", help="print as TOML, ready to edit and feed back")


def run(args, mechanism) -> int:
    from ..api.commands import params_run
    params, label = params_run(args, mechanism)
    if args.toml:
        sys.stdout.write(parameters.to_toml(mechanism, params,
                                            preset=None if args.params else label))
        return 0
    print(f"mechanism: {mechanism.name}; parameter set: {label}")
    if not args.params:
        print(f"provenance: {mechanism.model.provenance.get(label, '')}")
    for name, unit, doc in mechanism.field_table():
        print(f"  {name:<12} {getattr(params, name):<14.6g} {unit:<10} {doc}")
    if not mechanism.field_table():
        # An imported MJCF: its numbers are the file's; what was derived is the news.
        print(mechanism.hints.notes + ".")
        _print_state_table(mechanism)
    return 0


def _print_state_table(mechanism) -> None:
    """The state table: column, name, unit, role, where MuJoCo keeps it."""
    print("state table:")
    for k, var in enumerate(mechanism.state_table):
        where = var.actuator and f"act[{var.actuator}]" or (
            "+".join(var.joint) if isinstance(var.joint, tuple) else var.joint or "")
        kind = var.role.value + (" (independent)" if var.independent else "")
        print(f"  {k:>2} {var.name:<28} {var.unit:<6} {kind:<26} {where}")
