"""JUnit XML of a finished run: one testcase per case and pair, so that a CI server shows the
verdicts. Read back from the run's own files (``cases.csv``, ``summary.json``), so the
same XML comes from a run written today or one stored long ago.

A testcase fails when its pair does not agree on the case (a verdict other than
``consistent`` or ``same_failure``); the failure carries the pair's figures for every
compared variable: the largest discrepancy, the allowance the verdict used and the
discrepancy extrapolated to zero step.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from ..comparison import AGREE
from ..pipeline.store import read_cases, variables_of

__all__ = ["junit_xml", "write_junit"]


def _figures(row: dict) -> str:
    """The row's figures as text: whichever of the columns the run's layout holds."""
    head = [f"verdict {row['verdict']}"]
    if row.get("outcome_a") or row.get("outcome_b"):
        head.append(f"outcomes {row.get('outcome_a', '')} / {row.get('outcome_b', '')}")
    if row.get("failed_side"):
        head.append(f"failed side {row['failed_side']}")
    lines = ["; ".join(head)]
    for name in variables_of(row):
        parts = [f"{name}: max |d| {row[f'max_{name}']}"]
        for column, label in ((f"t_max_{name}", "at t = {} s"),
                              (f"allowance_{name}", "allowance {}"),
                              (f"extrap_max_{name}", "extrapolated {}")):
            if row.get(column):
                parts.append(label.format(row[column]))
        lines.append(", ".join(parts))
    if row.get("observed_order"):
        lines.append(f"observed MuJoCo order {row['observed_order']}")
    return "\n".join(lines)


def junit_xml(run_dir: Path) -> str:
    """The JUnit XML document of the run in `run_dir`."""
    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    name = str(summary.get("mechanism", "mechanism"))
    rows = read_cases(run_dir)
    failures = [r for r in rows if r["verdict"] not in AGREE]
    suites = ET.Element("testsuites", name="harness validate", tests=str(len(rows)),
                        failures=str(len(failures)))
    suite = ET.SubElement(suites, "testsuite", name=f"harness validate {name} ({run_dir.name})",
                          tests=str(len(rows)), failures=str(len(failures)), errors="0",
                          skipped="0")
    for row in rows:
        case = ET.SubElement(suite, "testcase", classname=f"{name}.{row['pair']}",
                             name=f"case {row['case']}")
        if row["verdict"] not in AGREE:
            worst = max(variables_of(row), key=lambda v: _ratio(row, v), default=None)
            message = row["verdict"] + ("" if worst is None else
                                        f": {worst} differs by {row[f'max_{worst}']} "
                                        f"(allowance {row.get(f'allowance_{worst}', '')})")
            failure = ET.SubElement(case, "failure", message=message, type=row["verdict"])
            failure.text = _figures(row)
        else:
            ET.SubElement(case, "system-out").text = _figures(row)
    ET.indent(suites)
    return ET.tostring(suites, encoding="unicode", xml_declaration=True) + "\n"


def _ratio(row: dict, name: str) -> float:
    try:
        return float(row[f"max_{name}"]) / float(row[f"allowance_{name}"])
    except (KeyError, ValueError, ZeroDivisionError):
        return 0.0


def write_junit(run_dir: Path, path: Path) -> None:
    """Write the run's JUnit XML to `path` (whole or not at all)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(junit_xml(run_dir))
    os.replace(tmp, path)
