"""`harness bench`: throughput of a mechanism's validate sweep against the machine's limit
and a plain baseline, and the peak memory of whole runs.

All figures come from one run on this machine, so their ratios are meaningful even when
the machine is noisy:

* raw MuJoCo step cost at the validate settings (a C loop: ``Batch.step(nstep)`` on one
  thread, no Python per step) and the machine's limit, cores / cost;
* MuJoCo inside a validate sweep: simulation steps per second of the MuJoCo side;
* the reduced models' throughput (case-seconds of simulated time per second) and their
  share of MuJoCo's wall time;
* a competent plain baseline doing the same work (:mod:`harness.studies.baseline`),
  granted the machine's cores with perfect scaling, against the whole ``harness
  validate`` as a new process (start to files written);
* scaling: time per case-second at three case counts and three horizons.

MuJoCo's work-precision diagram is :mod:`harness.studies.precision`'s.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..control import design
from ..forms import reduced_models, runner
from ..memory import run_sampled
from ..mechanisms import origin
from ..mechanisms.base import Mechanism
from ..pipeline.config import SweepConfig
from ..plant import mujoco_model
from .baseline import measure_baseline
from .validate import run_validation

__all__ = ["raw_step_cost", "bench_config", "measure_throughput", "measure_memory", "cores"]


def cores() -> int:
    return os.cpu_count() or 1


def raw_step_cost(model, steps: int = 2000, nsim: int = 32) -> float:
    """Seconds per mj_step on one thread, from a C loop over `nsim` simulations."""
    from mujoco import batch as mjbatch
    sim = mjbatch.Batch(model, nsim, nthread=1)
    sim.step(None, 100)
    t0 = time.perf_counter()
    sim.step(None, steps)
    return (time.perf_counter() - t0) / (steps * nsim)


def bench_config(mechanism: Mechanism, params, label: str, cases: int, duration: float,
                 workers: int) -> SweepConfig:
    """The default validate sweep of `mechanism` at `cases` x `duration`."""
    d = design(mechanism, params) if mechanism.control is not None else None
    return SweepConfig(mechanism=mechanism, params=params, params_label=label, cases=cases,
                       duration=duration, setpoint=dict(d.setpoint) if d else {},
                       nthread=1 if workers > 1 else 0,
                       chunk_size=max(1, min(128, -(-cases // workers))))


def _executor(workers: int, mechanism: Mechanism):
    if workers <= 1:
        return None, (lambda: None)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    # Warm the workers (imports, compiled kernels) so start-up is not billed to the sweep.
    list(pool.map(_warm, [mechanism] * workers))
    return pool, (lambda: pool.shutdown(wait=True))


def _warm(mechanism: Mechanism) -> bool:
    for kind in reduced_models(mechanism):
        runner(mechanism, kind, mechanism.preset()).period_kernel()
    return True


def _sweep(mechanism, params, label, cases, duration, workers, executor):
    config = bench_config(mechanism, params, label, cases, duration, workers)
    t0 = time.perf_counter()
    result = run_validation(config, executor=executor)
    return config, result, time.perf_counter() - t0


def _fixed_costs(config: SweepConfig, result, pool_start: float, write_files) -> dict:
    """Seconds of what does not scale with cases x horizon: interpreter start and imports,
    the worker pool (start and warm-up), the control design, writing the run's files
    (`write_files(result, directory)`)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import harness.cli, harness.studies.validate, "
                    "harness.outputs.run_files"], check=True)
    start = time.perf_counter() - t0
    m = config.mechanism
    t0 = time.perf_counter()
    if m.control is not None:
        design(m, config.params, cached=False)     # the design itself, not the cache
    d = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_files(result, Path(tmp))
        files = time.perf_counter() - t0
    return {"process_start_and_imports": start, "pool_start": pool_start, "design": d,
            "writing_files": files}


def _validate_command(mechanism: Mechanism, cases: int, duration: float, out: str) -> list[str]:
    """`harness validate` of `mechanism` as a new process: a mechanism a module registered
    (a --plugin) is found there by importing that module first."""
    joined, module = origin(mechanism.name)
    plugin = ["--plugin", module] if joined == "registered" and module != "__main__" else []
    return [sys.executable, "-m", "harness.cli", *plugin, "validate", "--mechanism",
            mechanism.name, "--cases", str(cases), "--duration", str(duration), "--out", out]


def _end_to_end(mechanism: Mechanism, cases: int, duration: float) -> float:
    """Wall seconds of `harness validate` as a new process, from process start to files
    written (code caches warm, as on a second run)."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(_validate_command(mechanism, cases, duration, f"{tmp}/run"),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, 1):       # 1: some case differs, still a whole run
            raise RuntimeError(f"harness validate failed (exit {proc.returncode}): "
                               f"{proc.stderr.strip().splitlines()[-1:]}")
        return wall


def measure_throughput(mechanism: Mechanism, params, label: str, *, cases: int,
                       duration: float, write_files, baseline_cases: int = 2,
                       baseline_duration: float | None = None, scaling: bool = True,
                       say=lambda text: None) -> dict:
    """The throughput figures (`harness bench --json`; its keys are a contract).
    `write_files(result, directory)` writes a validate run's files (timed as a fixed
    cost)."""
    n_cores = cores()
    out = {"mechanism": mechanism.name, "cores": n_cores}
    cost = raw_step_cost(mujoco_model(mechanism, params, mechanism.default_plant))
    out["mujoco_step_cost_us"] = cost * 1e6
    out["machine_limit_steps_per_s"] = n_cores / cost
    say(f"raw mj_step {cost * 1e6:.2f} us -> machine limit {n_cores / cost:,.0f} steps/s on "
        f"{n_cores} cores")
    t0 = time.perf_counter()
    executor, shutdown = _executor(n_cores, mechanism)
    pool_start = time.perf_counter() - t0
    try:
        config, result, wall = _sweep(mechanism, params, label, cases, duration, n_cores,
                                      executor)
        out["fixed_costs_s"] = _fixed_costs(config, result, pool_start, write_files)
        # Steps MuJoCo actually took: a failed case is frozen from then on.
        failed_at = result.outcomes["mujoco"].failed_at[result.finished]
        ran = np.where(np.isnan(failed_at), duration, failed_at).sum()
        mj_steps = sum(ran / dt for dt in config.mujoco_timesteps)
        mj_seconds = result.timings["mujoco"] / n_cores      # worker-seconds spread on cores
        red_seconds = sum(result.timings[m] for m in config.reduced_models) / n_cores
        case_seconds = cases * duration
        out["sweep"] = {"cases": cases, "duration": duration, "wall_s": wall,
                        "mujoco_wall_share_s": mj_seconds, "reduced_wall_share_s": red_seconds}
        out["mujoco_steps_per_s_in_sweep"] = mj_steps / mj_seconds
        out["mujoco_fraction_of_limit"] = (out["mujoco_steps_per_s_in_sweep"]
                                           / out["machine_limit_steps_per_s"])
        out["reduced_case_seconds_per_s"] = {
            m: case_seconds * 2 / (result.timings[m] / n_cores) for m in config.reduced_models}
        out["reduced_over_mujoco_wall"] = red_seconds / mj_seconds
        out["validate_case_seconds_per_wall_s"] = case_seconds / wall
        say(f"sweep of {cases} cases x {duration} s in {wall:.1f} s")
        base = measure_baseline(config, mujoco_cases=max(1, baseline_cases),
                                mujoco_duration=baseline_duration or duration / 8,
                                progress=say)
        say(f"harness validate --cases {cases} --duration {duration} as a new process")
        e2e = _end_to_end(mechanism, cases, duration)
        per_case_base = base.total * duration / n_cores      # perfect scaling on all cores
        per_case_harness = e2e / cases
        out["baseline"] = {**base.as_dict(), "cores_granted": n_cores,
                           "s_per_case": per_case_base, "s_per_case_second": base.total / n_cores}
        out["validate_end_to_end"] = {"cases": cases, "duration": duration, "wall_s": e2e,
                                      "s_per_case": per_case_harness}
        out["speedup_over_baseline_per_case"] = per_case_base / per_case_harness
        if scaling:
            out["scaling"] = _scaling(mechanism, params, label, cases, duration, n_cores,
                                      executor)
    finally:
        shutdown()
    return out


def _scaling(mechanism, params, label, cases, full, n_cores, executor) -> dict:
    scaling = {"cases": [], "duration": []}
    for n_cases in (cases // 4, cases // 2, cases):
        _, _, w = _sweep(mechanism, params, label, max(1, n_cases), full / 2, n_cores, executor)
        scaling["cases"].append({"cases": n_cases, "duration": full / 2, "wall_s": w,
                                 "s_per_case_second": w / (n_cases * full / 2)})
    for dur in (full / 4, full / 2, full):
        _, _, w = _sweep(mechanism, params, label, max(1, cases // 2), dur, n_cores, executor)
        scaling["duration"].append({"cases": cases // 2, "duration": dur, "wall_s": w,
                                    "s_per_case_second": w / (cases // 2 * dur)})
    for key in ("cases", "duration"):
        rows = scaling[key]
        xs = np.array([r["cases"] * r["duration"] for r in rows])
        ys = np.array([r["wall_s"] for r in rows])
        slope, intercept = np.polyfit(xs, ys, 1)
        fit = slope * xs + intercept
        scaling[f"{key}_affine_fit"] = {
            "s_per_case_second": float(slope), "fixed_s": float(intercept),
            "max_relative_residual": float(np.max(np.abs(fit - ys) / ys))}
    return scaling


def measure_memory(mechanism: Mechanism, cases: list[int], duration: float,
                   say=lambda text: None) -> dict:
    """Peak PSS of whole validate runs at several case counts; the fit says what grows
    with the cases (per-case results kept for the files) and what does not (the models,
    the workers, one chunk's trajectories)."""
    rows = []
    for n in cases:
        say(f"harness validate --mechanism {mechanism.name} --cases {n} --duration "
            f"{duration} (memory sampled every 0.2 s)")
        with tempfile.TemporaryDirectory() as tmp, open(f"{tmp}/stderr", "w+") as err:
            m = run_sampled(_validate_command(mechanism, n, duration, f"{tmp}/run"),
                            stdout=subprocess.DEVNULL, stderr=err)
            if m.returncode not in (0, 1):      # 1: some case differs, still a whole run
                err.seek(0)
                last = [ln for ln in err.read().splitlines() if ln.strip()][-1:]
                raise RuntimeError(f"harness validate --cases {n} failed (exit "
                                   f"{m.returncode}): {' '.join(last)}")
        rows.append({"cases": n, "duration": duration, "wall_s": m.wall_s,
                     "peak_pss_mib": m.peak_pss_mib, "peak_rss_mib": m.peak_rss_mib})
    x = np.array([r["cases"] for r in rows], dtype=float)
    y = np.array([r["peak_pss_mib"] for r in rows])
    slope, intercept = np.polyfit(x, y, 1)
    w = np.array([r["wall_s"] for r in rows])
    wslope, wintercept = np.polyfit(x, w, 1)
    return {"mechanism": mechanism.name, "memory": rows,
            "pss_affine_fit": {"fixed_mib": float(intercept), "kib_per_case": float(slope * 1024)},
            "wall_affine_fit": {"fixed_s": float(wintercept), "s_per_case": float(wslope)},
            "extrapolated_1e5_cases": {"peak_pss_mib": float(intercept + slope * 1e5),
                                       "wall_s": float(wintercept + wslope * 1e5)}}
