"""The harness's command line as the tests run it: in this process (no interpreter
start-up per call), or as a new process for what needs one (signals, the exit of workers,
an environment of its own)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Result", "run_cli", "run_process", "TESTS"]

#: The tests' directory: on PYTHONPATH of a new process, so that it finds the helpers,
#: references and fixtures as the tests do.
TESTS = Path(__file__).resolve().parent.parent


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


def run_cli(*args, cwd=None) -> Result:
    """`harness ARGS` in this process: its exit code, stdout and stderr."""
    from harness.cli import main
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:          # argparse's usage errors and --help
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        os.chdir(old)
    return Result(int(code), out.getvalue(), err.getvalue())


def process_env(env=None) -> dict:
    """`env` (default this process's) with the tests' directory on PYTHONPATH."""
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TESTS), env.get("PYTHONPATH", "")]))
    return env


def run_process(*args, cwd=None, timeout=600, env=None) -> subprocess.CompletedProcess:
    """`harness ARGS` as a new process (for what needs one: signals, exit of workers)."""
    return subprocess.run([sys.executable, "-m", "harness.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env=process_env(env))
