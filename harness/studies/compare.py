"""Two stored runs side by side, case by case: which verdicts changed, which cases left or
entered agreement, and where a pair's discrepancy grew or shrank by more than a factor.
What a user pins a MuJoCo upgrade or a change of settings against (``harness compare RUN_A
RUN_B``).

The runs must be the same sweep: the same model's structure, cases, duration, controls and
region, as each run's ``sweep_identity`` in summary.json records them
(:mod:`harness.pipeline.fingerprint`). The settings a comparison pins (timestep, integrator,
solref/solimp, solver, MuJoCo's version) and the names (of the file, the model) may differ,
so a renamed or re-tuned copy of a file compares with the original. A run stored before
runs recorded their identity is matched as before: by the mechanism's name and each case's
initial state, with a warning. Rows are then matched by (case, pair).

Reads the runs' files only: nothing here (nor in what it imports) builds a model or
compiles code.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from reduced_model.errors import ArgumentError

from ..comparison import AGREE
from ..pipeline.fingerprint import identity_differences
from ..pipeline.store import read_cases, variables_of

__all__ = ["CompareError", "Change", "Comparison", "compare_runs", "ROUND_OFF"]

#: Discrepancies at or below this (in the variable's units) are round-off: never growth,
#: never shrinkage.
ROUND_OFF = 1e-15


class CompareError(ArgumentError):
    """Two runs that cannot be compared (naming the argument at fault: RUN_A or RUN_B)."""

    def __init__(self, argument: str, message: str):
        super().__init__(message, argument=argument)


@dataclass(frozen=True)
class Change:
    case: int
    pair: str
    kind: str                       # "verdict", "grew" or "shrank"
    verdict_a: str
    verdict_b: str
    variable: str | None = None     # the variable whose discrepancy grew (shrank) the most
    max_a: float | None = None
    max_b: float | None = None
    ratio: float | None = None      # max_b / max_a (None: grew from exactly zero)
    #: For a verdict change: "regression" (left agreement), "improvement" (entered it) or
    #: "other" (from one disagreement to another, or between the two agreements).
    direction: str | None = None


def _direction(verdict_a: str, verdict_b: str) -> str:
    if verdict_a in AGREE and verdict_b not in AGREE:
        return "regression"
    if verdict_a not in AGREE and verdict_b in AGREE:
        return "improvement"
    return "other"


@dataclass
class Comparison:
    run_a: str
    run_b: str
    factor: float
    strict: bool = False
    rows: int = 0
    changes: list[Change] = field(default_factory=list)
    #: How the runs were matched: "sweep_identity", or "legacy" (a run stored before runs
    #: recorded it: mechanism name and initial states).
    matched_by: str = "sweep_identity"
    warnings: list[str] = field(default_factory=list)
    mechanisms: tuple[str | None, str | None] = (None, None)

    def of(self, kind: str) -> list[Change]:
        return [c for c in self.changes if c.kind == kind]

    @property
    def changed(self) -> bool:
        """Some verdict changed or some discrepancy grew by more than the factor (the
        exit-1 rule before this release, and under ``--strict``)."""
        return any(c.kind in ("verdict", "grew") for c in self.changes)

    @property
    def improvements(self) -> list[Change]:
        """The rows that entered agreement."""
        return [c for c in self.of("verdict") if c.direction == "improvement"]

    @property
    def regressions(self) -> list[Change]:
        """The rows that fail the comparison: those that left agreement and those whose
        discrepancy grew by more than the factor; under ``strict``, every verdict change
        and every growth."""
        if self.strict:
            return [c for c in self.changes if c.kind in ("verdict", "grew")]
        return [c for c in self.changes if c.kind == "grew" or
                (c.kind == "verdict" and c.direction == "regression")]

    @property
    def exit_code(self) -> int:
        return 1 if self.regressions else 0

    def as_json(self) -> dict:
        def rows(changes):
            return [asdict(c) for c in changes]
        return {"run_a": self.run_a, "run_b": self.run_b, "factor": self.factor,
                "rows_compared": self.rows,
                "verdict_changed": rows(self.of("verdict")),
                "discrepancy_grew": rows(self.of("grew")),
                "changed": self.changed,
                # Added with the regression rule:
                "discrepancy_shrank": rows(self.of("shrank")),
                "regressions": rows(self.regressions),
                "improvements": rows(self.improvements),
                "regressed": bool(self.regressions), "strict": self.strict,
                "exit_code": self.exit_code, "matched_by": self.matched_by,
                "mechanism_a": self.mechanisms[0], "mechanism_b": self.mechanisms[1],
                "warnings": list(self.warnings)}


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
    if not isinstance(summary, dict):
        raise CompareError(argument, f"{str(run)!r}: summary.json is not a run's summary")
    if not rows or "verdict" not in rows[0]:
        raise CompareError(argument, f"{str(run)!r}: cases.csv has no verdict rows")
    return summary, rows


def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _same_sweep(sa: dict, sb: dict, out: Comparison) -> None:
    """Refuse runs of different sweeps (CompareError naming what differs, in one line);
    record how they were matched and the warnings on `out`. Without a recorded identity
    (or structure) the model is matched by the mechanism's name, as before; the cases are
    then checked row by row by the caller."""
    ia, ib = sa.get("sweep_identity"), sb.get("sweep_identity")
    differ: list[str] = []
    if not (isinstance(ia, dict) and isinstance(ib, dict)):
        missing = " and ".join(n for n, i in (("RUN_A", ia), ("RUN_B", ib))
                               if not isinstance(i, dict))
        out.matched_by = "legacy"
        out.warnings.append(f"{missing} stored no sweep identity (a run made before runs "
                            "recorded one, or one that could not record it): matched by the "
                            "mechanism's name and each case's initial state only")
        by_name = True
    else:
        differ = identity_differences(ia, ib)
        by_name = not (ia.get("structure") and ib.get("structure"))
        if by_name:
            out.warnings.append("a run could not record its model's structure: the model "
                                "is matched by the mechanism's name")
    if by_name and sa.get("mechanism") != sb.get("mechanism"):
        differ.insert(0, f"the mechanism ({sa.get('mechanism')} -> {sb.get('mechanism')}; "
                         "a run without a recorded structure is matched by its mechanism's "
                         "name: run it again to match a renamed file by its structure)")
    if differ:
        raise CompareError("RUN_B", "not the same sweep as RUN_A: " + "; ".join(differ))


def _extreme(ra: dict, rb: dict, factor: float, grew: bool):
    """The variable whose largest discrepancy grew (or shrank) the most beyond `factor`:
    (name, max_a, max_b, max_b / max_a), or None."""
    worst = None
    for name in variables_of(ra):
        ma, mb = _float(ra[f"max_{name}"]), _float(rb.get(f"max_{name}", "nan"))
        if grew:
            if not (mb > ROUND_OFF and mb > factor * max(ma, ROUND_OFF)):
                continue
            ratio = mb / ma if ma > 0 else math.inf
            better = worst is None or ratio > worst[3]
        else:
            if not (ma > ROUND_OFF and ma > factor * max(mb, ROUND_OFF)):
                continue
            ratio = mb / ma
            better = worst is None or ratio < worst[3]
        if better:
            worst = (name, ma, mb, ratio)
    return worst


def compare_runs(run_a: Path, run_b: Path, factor: float = 2.0, *,
                 strict: bool = False) -> Comparison:
    """Every (case, pair) of `run_a` and `run_b` compared: whose verdict changed (and in
    which direction: left agreement, entered it, other), whose largest discrepancy in some
    variable grew or shrank by more than `factor` (discrepancies at or below round-off,
    1e-15 in the variable's units, never count). A row may be listed both for its verdict
    and for its discrepancy. Runs of different sweeps are refused (CompareError)."""
    if not factor > 1.0 or not math.isfinite(factor):
        raise CompareError("--factor", f"{factor!r}: must be a finite number > 1")
    sa, ra = _load(run_a, "RUN_A")
    sb, rb = _load(run_b, "RUN_B")
    out = Comparison(str(run_a), str(run_b), factor, strict=strict,
                     mechanisms=(sa.get("mechanism"), sb.get("mechanism")))
    _same_sweep(sa, sb, out)
    a = {(r["case"], r["pair"]): r for r in ra}
    b = {(r["case"], r["pair"]): r for r in rb}
    common = [k for k in a if k in b]
    if not common:
        raise CompareError("RUN_B", "no (case, pair) in common with RUN_A")
    for key in common:
        if a[key]["start"] != b[key]["start"]:
            raise CompareError("RUN_B", f"case {key[0]} starts elsewhere than in RUN_A: not the "
                                        "same sweep (same --seed, --cases, region and --ics)")
    out.rows = len(common)
    for key in sorted(common, key=lambda k: (int(k[0]), k[1])):
        ra_, rb_ = a[key], b[key]
        base = dict(case=int(key[0]), pair=key[1], verdict_a=ra_["verdict"],
                    verdict_b=rb_["verdict"])
        if ra_["verdict"] != rb_["verdict"]:
            out.changes.append(Change(kind="verdict", **base,
                                      direction=_direction(ra_["verdict"], rb_["verdict"])))
        for kind, grew in (("grew", True), ("shrank", False)):
            worst = _extreme(ra_, rb_, factor, grew)
            if worst is not None:
                out.changes.append(Change(kind=kind, variable=worst[0], max_a=worst[1],
                                          max_b=worst[2],
                                          ratio=worst[3] if math.isfinite(worst[3]) else None,
                                          **base))
    return out
