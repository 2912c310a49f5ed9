"""JUnit XML of a finished run: one testcase per case and pair, so that a CI server shows the
verdicts. Read back from the run's own files (``cases.csv``, ``summary.json``), so the
same XML comes from a run written today or one stored long ago.

A testcase fails exactly when the run's exit code counts it: its pair is gated
(summary.json's ``gate``; ``--gate``) and the case does not pass (cases.csv's ``passes``,
written by :func:`harness.pipeline.verdicts.passes`). Every other testcase carries its
verdict as properties, not as a failure. A failure's message names the worst compared
variable of each unit (its largest discrepancy) with that discrepancy, the allowance the
verdict used and the tolerance, the unit furthest beyond its bound first; its text holds
the pair's figures for every variable.
A run stored before the gate was written gates ``mujoco~redundant`` on its verdicts, the
rule its exit code followed.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from ..comparison import AGREE
from ..pipeline.store import read_cases, variables_of
from ..pipeline.verdicts import GATED_PAIR

__all__ = ["junit_xml", "write_junit"]


def _float(row: dict, column: str) -> float | None:
    try:
        return float(row[column])
    except (KeyError, TypeError, ValueError):
        return None


def _figures(row: dict, units: dict) -> str:
    """The row's figures as text: whichever of the columns the run's layout holds."""
    head = [f"verdict {row['verdict']}"]
    if row.get("outcome_a") or row.get("outcome_b"):
        head.append(f"outcomes {row.get('outcome_a', '')} / {row.get('outcome_b', '')}")
    if row.get("failed_side"):
        head.append(f"failed side {row['failed_side']}")
    lines = ["; ".join(head)]
    for name in variables_of(row):
        unit = f" {units[name]}" if units.get(name) else ""
        parts = [f"{name}: max |d| {row[f'max_{name}']}{unit}"]
        for column, label in ((f"t_max_{name}", "at t = {} s"),
                              (f"allowance_{name}", "allowance {}" + unit),
                              (f"extrap_max_{name}", "extrapolated {}" + unit)):
            if row.get(column):
                parts.append(label.format(row[column]))
        lines.append(", ".join(parts))
    if row.get("observed_order"):
        lines.append(f"observed MuJoCo order {row['observed_order']}")
    return "\n".join(lines)


def _message(row: dict, tolerance: dict, held: bool) -> str:
    """'differs: knee_R differs by 0.00526 rad (allowance 0.0011 rad; tolerance 0.001
    rad); r differs by ...': the worst compared variable of each unit (its largest
    discrepancy), the unit furthest beyond its bound first (the tolerance for a pair held
    to it, else the allowance; the discrepancy itself where neither was recorded)."""
    head = ("beyond tolerance" if held and row["verdict"] in AGREE else row["verdict"])
    worst: dict[str, str] = {}
    for name in variables_of(row):
        d = _float(row, f"max_{name}")
        if d is None:
            continue
        unit = tolerance.get(name, {}).get("unit") or ""
        if unit not in worst or d > _float(row, f"max_{worst[unit]}"):
            worst[unit] = name
    if not worst:
        return head

    def bound(name):
        b = (tolerance.get(name, {}).get("value") if held
             else _float(row, f"allowance_{name}"))
        return b if b else None

    def excess(name):
        d, b = _float(row, f"max_{name}"), bound(name)
        return (1, d / b) if b else (0, d)

    parts = []
    for name in sorted(worst.values(), key=excess, reverse=True):
        tol = tolerance.get(name, {})
        unit = f" {tol['unit']}" if tol.get("unit") else ""
        allowance = _float(row, f"allowance_{name}")
        allowance = "not recorded" if allowance is None else f"{allowance:.3g}{unit}"
        limit = "none" if tol.get("value") is None else f"{tol['value']:g}{unit}"
        parts.append(f"{name} differs by {_float(row, f'max_{name}'):.3g}{unit} (allowance "
                     f"{allowance}; tolerance {limit})")
    return f"{head}: " + "; ".join(parts)


def _passes(row: dict) -> bool:
    if row.get("passes") in ("True", "False"):
        return row["passes"] == "True"
    return row["verdict"] in AGREE          # a run stored before the column was written


def junit_xml(run_dir: Path) -> str:
    """The JUnit XML document of the run in `run_dir`."""
    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    name = str(summary.get("mechanism", "mechanism"))
    gate = summary.get("gate", {}).get("pairs", [GATED_PAIR])
    tolerance = summary.get("tolerance", {})
    units = {v: t.get("unit") for v, t in tolerance.items()}
    held = {k for k, p in summary.get("pairs", {}).items() if p.get("held_to_tolerance")}
    rows = read_cases(run_dir)
    failing = [r for r in rows if r["pair"] in gate and not _passes(r)]
    suites = ET.Element("testsuites", name="harness validate", tests=str(len(rows)),
                        failures=str(len(failing)))
    suite = ET.SubElement(suites, "testsuite", name=f"harness validate {name} ({run_dir.name})",
                          tests=str(len(rows)), failures=str(len(failing)), errors="0",
                          skipped="0")
    for row in rows:
        case = ET.SubElement(suite, "testcase", classname=f"{name}.{row['pair']}",
                             name=f"case {row['case']}")
        props = ET.SubElement(case, "properties")
        for key, value in (("verdict", row["verdict"]), ("gated", row["pair"] in gate),
                           ("passes", _passes(row)),
                           ("within_tolerance", row.get("within_tolerance", ""))):
            ET.SubElement(props, "property", name=key, value=str(value))
        if row["pair"] in gate and not _passes(row):
            beyond = row["pair"] in held and row["verdict"] in AGREE
            failure = ET.SubElement(case, "failure",
                                    type="beyond_tolerance" if beyond else row["verdict"],
                                    message=_message(row, tolerance, row["pair"] in held))
            failure.text = _figures(row, units)
        else:
            ET.SubElement(case, "system-out").text = _figures(row, units)
    ET.indent(suites)
    return ET.tostring(suites, encoding="unicode", xml_declaration=True) + "\n"


def write_junit(run_dir: Path, path: Path) -> None:
    """Write the run's JUnit XML to `path` (whole or not at all)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(junit_xml(run_dir))
    os.replace(tmp, path)
