"""The files of a validate run, written together at its end: params.toml, cases.csv and
case_health.csv (streamed during the run, joined here), the figures, summary.json
(everything but its ``timing``/``timings_s`` keys identical for the same seed, whatever
the executor and chunking; its ``sweep_identity`` is what ``harness compare`` matches two runs
by: :mod:`harness.pipeline.fingerprint`) and report.md. run.mcap and run.rrd are the
loggers'."""

from __future__ import annotations

import json
from pathlib import Path

from .. import parameters
from ..pipeline.fingerprint import sweep_identity
from . import figures
from .cases import CaseTable
from .report import report_md
from .summary import summary

__all__ = ["write_run"]


def write_run(result, run_dir: Path, *, table: CaseTable | None, interrupted: bool = False,
              warnings: list[str] | None = None) -> dict:
    """Write the run's files into `run_dir` (which exists); returns the summary."""
    run_dir = Path(run_dir)
    cfg = result.config
    (run_dir / "params.toml").write_text(parameters.to_toml(cfg.mechanism, cfg.params))
    if table is not None:
        table.finish(run_dir)
    names = figures.write_all(result, run_dir)
    summ = {**summary(result, interrupted=interrupted, warnings=warnings),
            "sweep_identity": sweep_identity(cfg)}
    with (run_dir / "summary.json").open("w") as fh:
        json.dump({**summ, "timing": {"seconds": result.timings},
                   "timings_s": result.timings}, fh, indent=2, sort_keys=True)
    (run_dir / "report.md").write_text(report_md(result, summ, names, run_dir))
    return summ
