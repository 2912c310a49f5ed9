"""What a run needs around its study, for the command line and the Python API alike: the
worker pool, the run directory under logs/ (written as ``<name>.partial`` and renamed when
done). No signal handler is installed here: the CLI's stop flag is its own."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from .. import executors
from ..pipeline.store import DEFAULT_LOGS
from .arguments import CLIError

__all__ = ["POOL_FROM_CASES", "worker_count", "make_pool", "study_dir", "run_dir_for", "staging"]


#: Below this many cases `--workers 0` (one per core) runs inline: starting a pool costs
#: more than the cases save.
POOL_FROM_CASES = 16


def worker_count(args, cases: int | None = None) -> int:
    """--workers; 0 means one per core, or this process alone for fewer than
    POOL_FROM_CASES cases."""
    if args.workers:
        return args.workers
    if cases is not None and cases < POOL_FROM_CASES:
        return 1
    return os.cpu_count() or 1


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
    n = worker_count(args, config.cases)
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


def run_dir_for(args, stem: str) -> Path:
    """The run directory of a validate run: --out (an empty or absent directory; a lone
    .partial is what a killed run into it left, not content), or logs/<time>-<stem>."""
    if args.out:
        out = Path(args.out)
        if out.is_dir() and any(p.name != ".partial" for p in out.iterdir()):
            raise CLIError("--out", f"{args.out!r} exists and is not empty")
        return out
    stem = time.strftime("%Y%m%d-%H%M%S") + f"-{stem}"
    out = DEFAULT_LOGS / stem
    k = 1
    while out.exists():
        out = DEFAULT_LOGS / f"{stem}-{k}"
        k += 1
    return out


def staging(run_dir: Path, argument: str):
    """Where a run is written while it goes on, and how it is moved in place.

    A new run directory is written as a sibling ``<name>.partial`` and renamed at the
    end: an interrupted or failed run leaves nothing half-written under the run's name.
    An existing empty directory (say, a mount point, which cannot be renamed over) gets
    a ``.partial`` inside it whose files move up at the end. Refuses up front, naming
    `argument`, what cannot be written."""
    if run_dir.exists() and not run_dir.is_dir():
        raise CLIError(argument, f"{str(run_dir)!r} exists and is not a directory")
    inside = run_dir.is_dir()
    tmp = run_dir / ".partial" if inside else run_dir.with_name(run_dir.name + ".partial")
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
    except OSError as exc:
        raise CLIError(argument, f"cannot write under {str(tmp.parent)!r}: "
                                 f"{exc.strerror or exc}") from None

    def finish():
        if inside:
            for child in sorted(tmp.iterdir()):
                child.rename(run_dir / child.name)
            tmp.rmdir()
        else:
            tmp.rename(run_dir)
    return tmp, finish
