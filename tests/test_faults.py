"""Faults a local sweep survives: a killed worker, a killed parent, an interrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.cli import run_cli, run_process

#: A sweep of 8 cases in chunks of 2 on two workers, long enough per chunk (about a
#: second) to kill something while it runs: the stand and the squeezer alike (one
#: scheduler for every mechanism).
ARGS = {"ballbeam": ["--duration", "0.5"],
        "andrews": ["--mechanism", "andrews", "--duration", "0.01"]}
CASES = 8
COMMON = ["--cases", str(CASES), "--models", "mujoco,redundant", "--no-logs", "--chunk-size", "2",
          "--workers", "2"]
#: The squeezer's runs repeat the stand's scenarios on a second mechanism (same scheduler
#: code path), so they sit in the slow tier; the stand's run in the quick one.
SLOW = pytest.mark.slow
MECHANISMS = pytest.mark.parametrize("mechanism", ["ballbeam", pytest.param("andrews", marks=SLOW)])


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _validate(mechanism: str) -> list[str]:
    return ["validate", *ARGS[mechanism], *COMMON]


def _start(out: Path, *argv):
    return subprocess.Popen([sys.executable, "-m", "harness.cli", *argv, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_chunks(run_partial: Path, count: int, timeout: float = 180) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        parts = list((run_partial / ".cases").glob("*.csv")) if run_partial.exists() else []
        if len(parts) >= count:
            return
        time.sleep(0.1)
    raise AssertionError("the sweep did not get going")


@pytest.mark.slow      # a pool killed mid-sweep and rerun, 12-24 s
@MECHANISMS
def test_killed_worker_chunk_is_rerun_and_counted(tmp_path, mechanism):
    ref = run_cli(*_validate(mechanism), "--out", tmp_path / "ref")     # undisturbed
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "run"
    proc = _start(out, *_validate(mechanism))
    _wait_for_chunks(out.with_name("run.partial"), 1)
    workers = [p for p in _children(proc.pid)
               if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()]
    assert workers, "no worker process found"
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["chunk_retries"] >= 1 and summary["cases_finished"] == CASES
    rows = (out / "cases.csv").read_text().splitlines()
    cases = [int(line.split(",")[0]) for line in rows[1:]]
    # every case exactly once (the stand's layout has a row per case and pair)
    per_case = len(cases) // CASES
    assert sorted(cases) == sorted(list(range(CASES)) * per_case)
    # Results equal an undisturbed run: bit-identical per-case rows.
    assert (out / "cases.csv").read_text() == (tmp_path / "ref" / "cases.csv").read_text()
    reference = json.loads((tmp_path / "ref" / "summary.json").read_text())
    for s in (summary, reference):
        s.pop("timing"), s.pop("timings_s", None), s.pop("chunk_retries")
    assert summary == reference


@pytest.mark.slow      # a killed parent, ~8 s per mechanism; the quick tier kills a worker
@MECHANISMS
def test_workers_exit_with_their_parent(tmp_path, mechanism):
    out = tmp_path / "run"
    proc = _start(out, *_validate(mechanism))
    _wait_for_chunks(out.with_name("run.partial"), 1)
    workers = _children(proc.pid)
    assert workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    # Each worker polls its parent once a second and exits when it is gone.
    deadline = time.time() + 15
    while time.time() < deadline and any(Path(f"/proc/{p}").exists() for p in workers):
        time.sleep(0.2)
    alive = [p for p in workers if Path(f"/proc/{p}").exists()
             and "zombie" not in Path(f"/proc/{p}/status").read_text()]
    for p in alive:
        os.kill(p, signal.SIGKILL)
    assert not alive, f"workers left behind: {alive}"


@MECHANISMS
@pytest.mark.parametrize("sig", [pytest.param(signal.SIGINT, marks=SLOW), signal.SIGTERM],
                         ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_reports_the_exit_code_it_returns(tmp_path, mechanism, sig):
    out = tmp_path / "run"
    proc = _start(out, *_validate(mechanism))
    _wait_for_chunks(out.with_name("run.partial"), 1)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["exit_code"] == 130
    assert 0 < summary["cases_finished"] < CASES


def _wait_for(path: Path, timeout: float = 240) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline and not path.exists():
        time.sleep(0.1)
    assert path.exists(), f"{path} never appeared"


@pytest.mark.parametrize("command,args", [
    ("power", ["--cases", "16", "--duration", "0.5", "--workers", "2", "--chunk-size", "2"]),
    pytest.param("roa", ["--rays", "8", "--workers", "2"], marks=SLOW)])
@pytest.mark.parametrize("sig", [pytest.param(signal.SIGINT, marks=SLOW), signal.SIGTERM],
                         ids=["SIGINT", "SIGTERM"])
def test_power_and_roa_keep_what_they_found_when_stopped(tmp_path, command, args, sig):
    """SIGTERM during power and roa is handled like Ctrl-C: exit 130, the study
    directory written with what was found so far and marked interrupted."""
    out = tmp_path / "study"
    proc = _start(out, command, *args)
    # Once the workers report progress the study is under way; stop it in the middle.
    deadline = time.time() + 240
    err_lines = []
    while time.time() < deadline:
        line = proc.stderr.readline()
        err_lines.append(line)
        if "% done" in line and int(line.split("%")[0].split()[-1]) > 0:
            break
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, "".join(err_lines) + err
    doc = json.loads((out / f"{command}.json").read_text())
    assert doc["interrupted"] is True
    assert (out / f"{command}.md").exists()


@SLOW      # ~6 s: a bind mount and a process
@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to bind-mount a directory")
def test_out_may_be_an_empty_mount_point(tmp_path):
    """A container volume is an empty directory that cannot be renamed over: the run
    is written inside it (rename within the mount), not into a sibling."""
    target = tmp_path / "volume"
    source = tmp_path / "backing"
    target.mkdir()
    source.mkdir()
    if subprocess.run(["mount", "--bind", str(source), str(target)]).returncode != 0:
        pytest.skip("mount --bind is not permitted here")
    try:
        res = subprocess.run([sys.executable, "-m", "harness.cli", "validate", "--cases", "2",
                              "--duration", "0.1", "--models", "mujoco,redundant", "--no-logs",
                              "--workers", "1", "--out", str(target)],
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
        assert (target / "summary.json").exists() and (target / "report.md").exists()
        assert not list(tmp_path.glob("*.partial")) and not (target / ".partial").exists()
    finally:
        subprocess.run(["umount", str(target)])


@pytest.mark.slow      # two 0.3 s chunks on a pool, ~10 s; progress order is checked quickly by test_reported_progress_never_goes_back
def test_progress_moves_within_chunks(tmp_path):
    """Two chunks on two workers: without in-chunk reports the only lines would be 0 %,
    50 % and 100 %; the workers' reports put lines in between, in increasing order."""
    res = subprocess.run([sys.executable, "-m", "harness.cli", "validate", "--cases", "4",
                          "--duration", "0.3", "--models", "mujoco,redundant", "--no-logs",
                          "--chunk-size", "2", "--workers", "2", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    shares = [int(line.split("%")[0].split()[-1]) for line in res.stderr.splitlines()
              if line.startswith("validate:") and "% done" in line]
    assert shares == sorted(shares) and shares[-1] == 100
    assert any(s not in (0, 50, 100) for s in shares), shares


def test_first_code_generation_is_announced(tmp_path, monkeypatch, capsys):
    from reduced_model import codegen
    monkeypatch.setenv("REDUCED_MODEL_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "_announced", [])
    assert codegen.cached_module("test-key", lambda: "x = 1\n") == "x = 1\n"
    assert "deriving and generating" in capsys.readouterr().err
    assert codegen.cached_module("test-key", lambda: "never built\n") == "x = 1\n"  # cached


def test_documented_dask_commands_listen_on_loopback():
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    lines = [ln for ln in readme.splitlines() if "dask scheduler" in ln or "dask worker" in ln]
    assert lines
    for line in lines:
        assert "--host 127.0.0.1" in line, line
        assert "--dashboard-address 127.0.0.1" in line or "--no-dashboard" in line, line


@MECHANISMS
def test_reported_progress_never_goes_back(mechanism):
    """Every fraction the sweep reports, within chunks and at their completion, in order.
    The parent collects the workers' reports when a chunk finishes or every 0.5 s, so a
    chunk must run well over 0.5 s for a report from within it to be seen: 2 cases x 2 s
    of the stand take about 1 s (0.3 s, 0.2 s of wall, passed only when a poll fell
    inside a chunk)."""
    from harness.executors import local_pool
    from harness.mechanisms import get_mechanism
    from harness.pipeline.config import SweepConfig
    from harness.studies.validate import run_validation
    m = get_mechanism(mechanism)
    config = SweepConfig(mechanism=m, params=m.preset(), params_label="default", cases=6,
                         duration=2.0 if mechanism == "ballbeam" else 0.005,
                         models=("mujoco", "redundant"), chunk_size=2, nthread=1)
    seen = []
    pool = local_pool(2)
    try:
        result = run_validation(config, reporter=lambda stage, f: seen.append(f),
                                executor=pool.executor, respawn=pool.respawn,
                                worker_progress=pool.progress)
    finally:
        pool.shutdown()
    assert result.done.all()
    assert seen == sorted(seen) and seen[-1] == 1.0
    assert any(0 < f < 1 and f not in (1 / 3, 2 / 3) for f in seen), seen   # within chunks


def test_a_failing_chunk_is_not_rerun():
    """A chunk that fails for what it computes (here a state whose loop cannot close,
    smuggled past the CLI's checks) raises at once: a rerun would only repeat it."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    from harness.mechanisms import get_mechanism
    from harness.pipeline.config import SweepConfig
    from harness.studies.validate import run_chunk, run_validation
    from reduced_model.mechanisms.ballbeam import PRESETS
    p = PRESETS["quanser"].replace(d=0.1, l=0.101)
    # r, theta, r_dot, theta_dot, i: theta = -3 rad cannot close with d so close to l.
    config = SweepConfig(mechanism=get_mechanism("ballbeam"), params=p, params_label="tight",
                         ics=np.array([[0.2, -3.0, 0, 0, 0]]), duration=0.1,
                         models=("mujoco", "redundant"))

    class Counting(ThreadPoolExecutor):
        submitted = 0

        def submit(self, fn, *args, **kwargs):
            # Chunks only (the sweep's kernel warm-up is submitted too, once per model).
            Counting.submitted += fn is run_chunk
            return super().submit(fn, *args, **kwargs)

    with Counting(max_workers=1) as ex:
        with pytest.raises(ValueError, match="constraints cannot be closed"):
            run_validation(config, executor=ex)
    assert Counting.submitted == 1


@SLOW      # ~8 s each: a run that makes MuJoCo warn, inline and on a pool
@pytest.mark.parametrize("workers", ["0", "2"])
def test_mujocos_log_goes_into_the_run_directory(tmp_path, workers):
    """A MuJoCo run that blows up (the pendulum plugin thrown at 1e11 m/s) makes MuJoCo
    write its warning log; it lands in the run directory, from the parent and from
    worker processes alike, and nothing is left in the working directory."""
    (tmp_path / "ics.csv").write_text("px,px_dot\n0.1,1e11\n0.1,0.0\n")
    res = run_process("validate", "--plugin", "fixtures.pendulum_plugin", "--mechanism",
                      "pendulum", "--ics", "ics.csv", "--duration", "0.1", "--no-logs",
                      "--workers", workers, "--chunk-size", "1", "--out", "run", cwd=tmp_path,
                      timeout=300)
    # The thrown case fails differently on the two sides: MuJoCo stops it at its warning,
    # the reduced forms' RK4 at 1e11 m/s goes non-finite (nan). Different failures differ,
    # so the gated pair differs on it (exit 1); the case at rest is consistent, and the
    # two reduced forms fail alike (same_failure: nan by the first sample).
    assert res.returncode == 1, res.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    outcomes = {name: o["counts"] for name, o in summary["outcomes"].items()}
    assert outcomes == {"mujoco": {"mujoco_warning": 1, "completed": 1},
                        "redundant": {"nan": 1, "completed": 1},
                        "multipliers": {"nan": 1, "completed": 1}}, outcomes
    verdicts = {pair: p["verdicts"] for pair, p in summary["pairs"].items()}
    assert verdicts == {"mujoco~redundant": {"differs": 1, "consistent": 1},
                        "mujoco~multipliers": {"differs": 1, "consistent": 1},
                        "redundant~multipliers": {"same_failure": 1, "consistent": 1}}, verdicts
    log = (tmp_path / "run" / "MUJOCO_LOG.TXT").read_text()
    assert "Nan, Inf or huge value" in log
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ics.csv", "run"]


#: Ctrl-C delivered from inside a stage before the study (this process signals itself
#: there), then the command line run as `python -m harness.cli` would run it.
_CTRL_C_IN = """
import os, signal, sys
import {module} as where
original = where.{name}
def interrupted(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGINT)
    return original(*args, **kwargs)
where.{name} = interrupted
from harness.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("command,module,name,args", [
    # validate: during the first run's code generation (the reduced models warmed up)
    ("validate", "harness.api.commands", "_warm_models", ["--cases", "4", "--duration", "0.1"]),
    # power: while its pool starts
    ("power", "harness.api.runtime", "make_pool",
     ["--cases", "4", "--duration", "0.1", "--parameters", "Ra"])])
def test_ctrl_c_before_the_study_stops_at_once_writing_nothing(tmp_path, command, module,
                                                                name, args):
    """The stop flag is armed around the study alone: Ctrl-C in the preflight, code
    generation or pool start is KeyboardInterrupt, exit 130 at once with one line, no run
    written (not noted and run on into a logs-only directory or empty study files)."""
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", _CTRL_C_IN.format(module=module, name=name),
                           command, *args, "--workers", "1", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == f"harness {command}: interrupted"
    assert not out.with_name("run.partial").exists()
    assert not (out / "summary.json").exists() and not (out / f"{command}.json").exists()
    assert not out.exists() or not any(out.iterdir())
