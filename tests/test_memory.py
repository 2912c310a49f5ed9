"""The process-tree memory sampler of `harness bench --memory` against known allocations.

A parent holds 150 MiB and starts a child holding 250 MiB (pages written, so they
are resident and private); both sleep while the sampler looks. The tree's PSS must
then reach at least their sum (plus two interpreters, ~10 MiB each) and not much more;
summed RSS is at least PSS (shared library pages count once per process there)."""

from __future__ import annotations

import sys

from harness.memory import run_sampled

CHILD = "import time; b = bytearray(250 * 2**20); b[::4096] = b'x' * len(b[::4096]); time.sleep(1.5)"
PARENT = (
    "import subprocess, sys, time\n"
    "a = bytearray(150 * 2**20); a[::4096] = b'x' * len(a[::4096])\n"
    f"p = subprocess.Popen([sys.executable, '-c', {CHILD!r}])\n"
    "p.wait()\n")


def test_tree_peak_counts_parent_and_child():
    m = run_sampled([sys.executable, "-c", PARENT], interval=0.05)
    assert m.returncode == 0 and m.samples >= 10
    assert 400 <= m.peak_pss_mib <= 400 + 60, m
    assert m.peak_rss_mib >= m.peak_pss_mib
