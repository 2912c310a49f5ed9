"""Where runs and studies are written, and how they are read back: a validate run's
per-case table (for `harness compare` and the JUnit report, from the run's own files), and
the latest study of the same settings (a validate report shows the latest `harness power`
and `harness roa` made for its settings; studies are found and read back by their JSON
files only)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from ..comparison import REFERENCE_MODEL, pair_models

__all__ = ["DEFAULT_LOGS", "studies", "latest_study", "read_cases", "variables_of"]

#: Where runs go without --out.
DEFAULT_LOGS = Path("logs")


def studies(kind: str, settings: dict, logs: Path | None = None):
    """The finished studies of `kind` (``power``, ``roa``: directories ``<kind>-<time>``
    holding ``<kind>.json``) under `logs` whose recorded settings equal `settings`, newest
    first: (its directory, its JSON document) each. An unreadable or interrupted study is
    passed over, never an error of the run asking."""
    logs = DEFAULT_LOGS if logs is None else Path(logs)
    want = json.loads(json.dumps(settings))
    for path in sorted(logs.glob(f"{kind}-*/{kind}.json"), reverse=True):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and doc.get("settings") == want and not doc.get("interrupted"):
            yield path.parent, doc


def latest_study(kind: str, settings: dict, logs: Path | None = None) -> tuple[Path, dict] | None:
    """The newest of :func:`studies`, or None."""
    return next(studies(kind, settings, logs), None)


def read_cases(run_dir: Path) -> list[dict]:
    """One row per case and pair of a run's ``cases.csv``, whichever of its two layouts
    the run has: a row per case and pair (``case,pair,<start>,verdict,...``) or a row per
    case with ``<pair>:<column>`` columns. Each row also carries ``start``, the case's
    initial-state columns (a tuple of their text), to tell whether two runs are the same
    sweep."""
    with open(Path(run_dir) / "cases.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return []
    keys = list(rows[0])
    if "pair" in keys and "verdict" in keys:
        start = keys[2:keys.index("verdict")]
        return [{**r, "start": tuple(r[k] for k in start)} for r in rows]
    pairs = list(dict.fromkeys(k.split(":", 1)[0] for k in keys if ":" in k))
    start = [k for k in keys if ":" not in k and k not in ("case", "observed_order")]
    out = []
    for r in rows:
        for pair in pairs:
            cols = {k.split(":", 1)[1]: v for k, v in r.items() if k.startswith(pair + ":")}
            if pair_models(pair)[0] == REFERENCE_MODEL and r.get("observed_order"):
                cols["observed_order"] = r["observed_order"]
            out.append({"case": r["case"], "pair": pair, **cols,
                        "start": tuple(r[k] for k in start)})
    return out


def variables_of(row: dict) -> list[str]:
    """The compared variables of a cases.csv row (its ``max_<name>`` columns)."""
    return [k[4:] for k in row if k.startswith("max_") and not k.startswith("max_residual")]
