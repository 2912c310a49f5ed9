"""What the subcommands share at run time: progress on stderr, the worker pool, and
the run directory under logs/."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from . import executors
from .options import CLIError

#: Where runs go without --out.
DEFAULT_LOGS = Path("logs")


def worker_count(args) -> int:
    """--workers, 0 meaning one per core."""
    return args.workers or (os.cpu_count() or 1)


class Progress:
    """A bar on a terminal; plain lines every 10 % of each stage elsewhere (CI logs)."""

    def __init__(self, stream=sys.stderr, label: str = "validate"):
        self.stream = stream
        self.tty = stream.isatty()
        self.label = label
        self.start = time.perf_counter()
        self.stage = None
        self.stage_start = self.start
        self.last_decile = -1

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.perf_counter()
        if stage != self.stage:
            self.stage, self.stage_start, self.last_decile = stage, now, -1
        elapsed = now - self.start
        in_stage = now - self.stage_start
        eta = in_stage / fraction * (1 - fraction) if fraction > 0 else float("nan")
        if self.tty:
            width = 30
            filled = int(width * fraction)
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {fraction:5.1%} "
                              f"{stage:<22} {elapsed:6.1f}s, ~{eta:5.0f}s left ")
            self.stream.flush()
        else:
            decile = int(fraction * 10)
            if decile > self.last_decile:
                self.last_decile = decile
                print(f"{self.label}: {fraction:4.0%} done ({stage}), {elapsed:.1f} s elapsed",
                      file=self.stream, flush=True)

    def close(self):
        if self.tty:
            self.stream.write("\n")


def make_pool(args, config) -> executors.Pool:
    """The pool a sweep of `config` (its `cases`, `chunk_size`) runs on: a Dask
    cluster (--scheduler), processes (--workers), or inline."""
    if getattr(args, "scheduler", None):
        try:
            from distributed import Client
        except ImportError:
            raise CLIError("--scheduler", "needs the 'distributed' extra: "
                                          "pip install -e '.[distributed]'") from None
        try:
            client = Client(args.scheduler, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise CLIError("--scheduler", f"{args.scheduler!r}: cannot connect ({exc})") from None
        return executors.dask_pool(client)
    n = worker_count(args)
    chunks = -(-config.cases // config.chunk_size) if config.chunk_size else 1
    if n <= 1 or chunks <= 1:
        return executors.inline()
    return executors.local_pool(min(n, chunks))


def study_dir(args, prefix: str) -> Path:
    """The run directory of a study (power, roa): --out, or logs/<prefix>-<time>; an
    existing one must be an empty directory."""
    if args.out:
        out = Path(args.out)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise CLIError("--out", f"{str(out)!r} exists and is not an empty directory")
    else:
        stem = DEFAULT_LOGS / f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}"
        out, k = stem, 1
        while out.exists():
            out, k = stem.with_name(f"{stem.name}-{k}"), k + 1
    try:                     # refuse an unwritable place now, not after the study
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError("--out" if args.out else "logs/",
                       f"cannot write {str(out)!r}: {exc.strerror or exc}") from None
    return out
