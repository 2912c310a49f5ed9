"""`harness audit`: the paper's printed formulas against the derivation, one row each
(for a mechanism that carries a paper audit: the Ball-and-Beam)."""

from __future__ import annotations

import json
import sys

from reduced_model.linear_design import EquilibriumError

from ..api.reading import load_params, require
from . import common
from .options import CLIError

__all__ = ["add_parser", "run", "audit_text"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("audit", help="the paper's printed formulas against the derivation")
    common.add_parameter_options(p, mechanism)
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def audit_text(rows: list[dict]) -> str:
    lines = [f"{'formula':<16} {'verdict':<8} {'max rel. diff':>13}  where / note"]
    for row in rows:
        lines.append(f"{row['formula']:<16} {row['verdict']:<8} "
                     f"{row['max_relative_difference']:>13.3g}  {row['where']}")
        if row["note"]:
            lines.append(f"{'':<39}{row['note']}")
    lines.append("")
    lines.append("Printed code (as typeset) and derived quantity per row: harness audit --json")
    return "\n".join(lines)


def run(args, mechanism) -> int:
    require(mechanism, "audit", "audit")
    params = load_params(args, mechanism)
    try:
        rows = mechanism.model.audit(params)
    except (EquilibriumError, ValueError) as exc:
        raise CLIError("--params" if args.params else "--preset",
                       " ".join(str(exc).split())) from None
    if args.json:
        json.dump({"rows": rows}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(audit_text(rows))
    return 0
