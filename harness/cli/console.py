"""What the subcommands share at run time on a terminal: progress on stderr and the stop
flag Ctrl-C and SIGTERM set (the worker pool and the run directory are
:mod:`harness.api.runtime`'s)."""

from __future__ import annotations

import signal
import sys
import time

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


class StopFlag:
    """Set by SIGINT/SIGTERM: a study stops after the tasks in flight are dropped, and
    writes what it has (exit 130)."""

    def __init__(self):
        self.signal = None
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.signal = signum

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)

    def __call__(self) -> bool:
        return self.signal is not None
