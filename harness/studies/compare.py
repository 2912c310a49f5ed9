"""Two stored runs side by side, case by case: which verdicts changed, and where a pair's
discrepancy grew by more than a factor. What a user pins a MuJoCo upgrade or a change of
settings against (``harness compare RUN_A RUN_B``).

Rows are matched by (case, pair). A case is the same case in both runs only when its
initial state is the same, so runs of different sweeps (seed, region, cases) are refused
rather than compared row by row.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from reduced_model.errors import ArgumentError

from ..pipeline.store import read_cases, variables_of

__all__ = ["CompareError", "Change", "Comparison", "compare_runs"]


class CompareError(ArgumentError):
    """Two runs that cannot be compared (naming the argument at fault: RUN_A or RUN_B)."""

    def __init__(self, argument: str, message: str):
        super().__init__(message, argument=argument)


@dataclass(frozen=True)
class Change:
    case: int
    pair: str
    kind: str                       # "verdict" or "grew"
    verdict_a: str
    verdict_b: str
    variable: str | None = None     # the variable whose discrepancy grew the most
    max_a: float | None = None
    max_b: float | None = None
    ratio: float | None = None


@dataclass
class Comparison:
    run_a: str
    run_b: str
    factor: float
    rows: int = 0
    changes: list[Change] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return bool(self.changes)

    def as_json(self) -> dict:
        return {"run_a": self.run_a, "run_b": self.run_b, "factor": self.factor,
                "rows_compared": self.rows,
                "verdict_changed": [asdict(c) for c in self.changes if c.kind == "verdict"],
                "discrepancy_grew": [asdict(c) for c in self.changes if c.kind == "grew"],
                "changed": self.changed}


def _load(run: Path, argument: str) -> tuple[dict, list[dict]]:
    run = Path(run)
    if not (run / "cases.csv").is_file() or not (run / "summary.json").is_file():
        raise CompareError(argument, f"{str(run)!r}: not a finished run directory (needs "
                                     "cases.csv and summary.json)")
    try:
        summary = json.loads((run / "summary.json").read_text())
        rows = read_cases(run)
    except (OSError, ValueError) as exc:
        raise CompareError(argument, f"{str(run)!r}: cannot read the run ({exc})") from None
    if not rows or "verdict" not in rows[0]:
        raise CompareError(argument, f"{str(run)!r}: cases.csv has no verdict rows")
    return summary, rows


def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def compare_runs(run_a: Path, run_b: Path, factor: float = 2.0) -> Comparison:
    """Cases whose verdict changed from `run_a` to `run_b`, or whose largest discrepancy
    in some variable grew by more than `factor` (discrepancies at or below round-off,
    1e-15 in the variable's units, never count as growth)."""
    if not factor > 1.0 or not math.isfinite(factor):
        raise CompareError("--factor", f"{factor!r}: must be a finite number > 1")
    sa, ra = _load(run_a, "RUN_A")
    sb, rb = _load(run_b, "RUN_B")
    if sa.get("mechanism") != sb.get("mechanism"):
        raise CompareError("RUN_B", f"mechanism {sb.get('mechanism')!r} against RUN_A's "
                                    f"{sa.get('mechanism')!r}: not the same sweep")
    a = {(r["case"], r["pair"]): r for r in ra}
    b = {(r["case"], r["pair"]): r for r in rb}
    common = [k for k in a if k in b]
    if not common:
        raise CompareError("RUN_B", "no (case, pair) in common with RUN_A")
    for key in common:
        if a[key]["start"] != b[key]["start"]:
            raise CompareError("RUN_B", f"case {key[0]} starts elsewhere than in RUN_A: not the "
                                        "same sweep (same --seed, --cases, region and --ics)")
    out = Comparison(str(run_a), str(run_b), factor, rows=len(common))
    for key in sorted(common, key=lambda k: (int(k[0]), k[1])):
        ra_, rb_ = a[key], b[key]
        base = dict(case=int(key[0]), pair=key[1], verdict_a=ra_["verdict"],
                    verdict_b=rb_["verdict"])
        if ra_["verdict"] != rb_["verdict"]:
            out.changes.append(Change(kind="verdict", **base))
            continue
        worst = None
        for name in variables_of(ra_):
            ma, mb = _float(ra_[f"max_{name}"]), _float(rb_.get(f"max_{name}", "nan"))
            if not (mb > 1e-15 and mb > factor * max(ma, 1e-15)):
                continue
            ratio = mb / ma if ma > 0 else math.inf
            if worst is None or ratio > worst[3]:
                worst = (name, ma, mb, ratio)
        if worst is not None:       # ratio None: grew from exactly zero
            out.changes.append(Change(kind="grew", variable=worst[0], max_a=worst[1],
                                      max_b=worst[2],
                                      ratio=worst[3] if math.isfinite(worst[3]) else None,
                                      **base))
    return out
