"""The harness's verdicts as pytest assertions (docs/api.md, docs/verdict.md's CI section).

>>> import harness, harness.testing as ht
>>> run = harness.validate(mjcf="my_robot.xml", cases=16, seed=1, out=tmp_path / "run")
>>> ht.assert_consistent(run)
>>> ht.assert_no_regression(run, "tests/runs/my_robot", factor=2)
>>> ht.assert_meets(run, "rad=1e-3")

Each raises AssertionError whose message names every failing case, its pair and the
figures (the largest discrepancy, its allowance or tolerance, in the variable's unit).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["assert_consistent", "assert_no_regression", "assert_meets"]

#: How many failing rows a message lists before it says how many more there are.
LISTED = 20


def _run(run):
    from .api import Run, read_run
    if isinstance(run, Run):
        return run
    return read_run(run)


def _unit(run, variable: str) -> str:
    return ((run.summary.get("tolerance") or {}).get(variable) or {}).get("unit", "")


def _worst(run, row) -> str:
    """The row's variable ranked worst (:func:`harness.api.results.severity`: its
    discrepancy over its allowance, by the raw discrepancy where it has none), with its
    figures."""
    from .api.results import worst_variable
    best = worst_variable(row, run.variables)
    if best is None:
        return "no discrepancy recorded"
    return (f"max |d{best}| {row[f'max_{best}']:.3g} {_unit(run, best)} > allowance "
            f"{row.get(f'allowance_{best}') or 0:.3g}")


def _message(head: str, lines: list[str]) -> str:
    shown = lines[:LISTED]
    more = f"\n  ... and {len(lines) - LISTED} more" if len(lines) > LISTED else ""
    return head + "\n  " + "\n  ".join(shown) + more


def assert_consistent(run) -> None:
    """Every case of every gated pair passes (what exit code 0 means): fails naming each
    failing case, pair, verdict, the failing side if one failed alone, and its worst
    variable's discrepancy against its allowance. `run` is a :class:`harness.Run` or a run
    directory."""
    run = _run(run)
    bad = run.failing()
    if not bad and run.exit_code == 0:
        return
    if not bad:
        raise AssertionError(f"{run.mechanism}: exit code {run.exit_code} "
                             f"({'interrupted' if run.exit_code == 130 else 'not consistent'})"
                             f", but no gated case is listed as failing")
    lines = [f"case {r['case']} {r['pair']}: {r.get('verdict')}"
             + (f" ({r['failed_side']} failed alone)" if r.get("failed_side") else "")
             + f"; {_worst(run, r)}" for r in bad]
    n = len({r["case"] for r in run.cases})
    raise AssertionError(_message(f"{run.mechanism}: {len(bad)} of {n} cases fail the gate "
                                  f"({', '.join(run.gated)}):", lines))


def assert_no_regression(run, stored_run_dir, factor: float = 2.0, *,
                         strict: bool = False) -> None:
    """No regression from the stored run `stored_run_dir` (the same sweep) to `run`, by
    ``harness compare``'s rule: a verdict leaving agreement, or a discrepancy growing more
    than `factor`-fold, fails; improvements pass (``strict``: every change fails). `run`
    must have kept its files (a Run with a run_dir, or a directory)."""
    from .api import compare
    result = compare(Path(stored_run_dir), run, factor=factor, strict=strict)
    if result.exit_code == 0:
        return
    changes = result.comparison["regressions"] if not strict else (
        result.comparison["verdict_changed"] + result.comparison["discrepancy_grew"]
        + result.comparison["discrepancy_shrank"])
    lines = []
    for c in changes:
        if c["kind"] == "verdict":
            lines.append(f"case {c['case']} {c['pair']}: verdict {c['verdict_a']} -> "
                         f"{c['verdict_b']}")
        else:
            how = f"x{c['ratio']:.3g}" if c["ratio"] is not None else "from 0"
            lines.append(f"case {c['case']} {c['pair']}: max |d{c['variable']}| "
                         f"{c['max_a']:.3g} -> {c['max_b']:.3g} ({how}; {c['kind']})")
    raise AssertionError(_message(
        f"{len(changes)} {'changes' if strict else 'regressions'} from {stored_run_dir} "
        f"(factor {factor:g}):", lines))


def assert_meets(run, tolerance, *, pairs=None) -> None:
    """MuJoCo's discrepancy from the exact model stays within `tolerance` on every case:
    `tolerance` in validate's syntax (a number for every compared variable in its unit,
    ``"rad=1e-3"``, ``"theta=1e-3,m=1e-4"``, or a mapping), over the gated pairs (or
    `pairs`). A case where one side failed alone fails too. Fails naming each case, pair,
    variable, its discrepancy and its tolerance."""
    from .api import HarnessArgumentError
    from .api.options import text_of
    from .tolerance import parse_tolerance
    from reduced_model.errors import ArgumentError
    run = _run(run)
    units = {v: _unit(run, v) for v in run.variables}
    try:
        bound = parse_tolerance(text_of(tolerance, "tolerance"), units)
    except ArgumentError as exc:
        raise HarnessArgumentError(f"argument tolerance: {exc}", argument="tolerance",
                                   flag="--tolerance") from None
    chosen = list(pairs) if pairs is not None else run.gated
    lines = []
    for r in run.cases:
        if r["pair"] not in chosen:
            continue
        if r.get("failed_side"):
            lines.append(f"case {r['case']} {r['pair']}: {r['failed_side']} failed alone "
                         f"({r.get('verdict')})")
            continue
        for v, tol in bound.items():
            d = r.get(f"max_{v}")
            if tol is not None and d is not None and d > tol:
                lines.append(f"case {r['case']} {r['pair']}: max |d{v}| {d:.3g} {units[v]} "
                             f"> tolerance {tol:g}")
    if lines:
        raise AssertionError(_message(f"{run.mechanism}: {len(lines)} discrepancies beyond "
                                      f"the tolerance ({', '.join(chosen)}):", lines))
