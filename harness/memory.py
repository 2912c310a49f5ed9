"""Peak memory of a command's whole process tree (Linux /proc), for `harness bench --memory`.

A sweep runs in a parent and its worker processes, which share the pages of the
libraries they map; the sum of their RSS counts those pages once per process. The
proportional set size (PSS: each shared page divided among its users) sums to what
the tree really holds, so both are sampled and PSS is the figure to compare with a
budget.
"""

from __future__ import annotations

import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["TreeMemory", "run_sampled"]


@dataclass(frozen=True)
class TreeMemory:
    returncode: int
    wall_s: float
    peak_pss_mib: float
    peak_rss_mib: float
    samples: int


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _tree(pid: int) -> list[int]:
    todo, seen = [pid], []
    while todo:
        p = todo.pop()
        seen.append(p)
        todo += _children(p)
    return seen


def _rollup(pid: int) -> tuple[int, int]:
    """(PSS, RSS) of one process in kB (0, 0 once it has gone)."""
    pss = rss = 0
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                pss = int(line.split()[1])
            elif line.startswith("Rss:"):
                rss = int(line.split()[1])
    except (OSError, ValueError):
        pass
    return pss, rss


def run_sampled(cmd: list[str], *, interval: float = 0.2, **popen) -> TreeMemory:
    """Run `cmd` to completion, sampling its process tree's summed PSS and RSS every
    `interval` seconds; the peaks of those sums."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, **popen)
    peak_pss = peak_rss = 0
    samples = 0
    while proc.poll() is None:
        pss = rss = 0
        for pid in _tree(proc.pid):
            a, b = _rollup(pid)
            pss, rss = pss + a, rss + b
        peak_pss, peak_rss = max(peak_pss, pss), max(peak_rss, rss)
        samples += 1
        time.sleep(interval)
    return TreeMemory(returncode=proc.returncode, wall_s=time.perf_counter() - t0,
                      peak_pss_mib=peak_pss / 1024, peak_rss_mib=peak_rss / 1024,
                      samples=samples)
