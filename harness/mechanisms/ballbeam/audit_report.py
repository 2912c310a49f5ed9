"""`harness audit`: one row per printed formula of the paper."""

from __future__ import annotations

from reduced_model.paper_audit import run_audit

__all__ = ["run_audit", "audit_text"]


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
