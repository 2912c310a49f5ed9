"""`harness bench`: throughput of the sweep against the machine's limit and a plain baseline.

All figures come from one run on this machine, so their ratios are meaningful
even when the machine is noisy:

* raw MuJoCo step cost at the validate settings (a C loop: ``Batch.step(nstep)``
  on one thread, no Python per step) and the machine's limit, cores / cost;
* MuJoCo inside a validate sweep: simulation steps per second of the MuJoCo side
  (the batched closed loop with the controller in NumPy, per control period);
* the reduced models' throughput (case-seconds of simulated time per second);
* the whole validate throughput (case-seconds per wall second, all models, both
  timestep levels, metrics);
* a competent plain baseline doing the same work (:mod:`harness.mechanisms.ballbeam.baseline`): one
  MjData per case in a Python loop, and per reduced model the faster of
  ``solve_ivp`` (LSODA or DOP853, per control period) and NumPy RK4 vectorized
  over the cases at the harness's steps; timed on subsets, per case-second, and
  granted the machine's cores with perfect scaling. Against it, the whole
  ``harness validate`` as a new process (start to files written);
* scaling: time per case-second at three case counts and three horizons.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from reduced_model.params import PRESETS
from reduced_model.stand import StandModel

from .mujoco_model import SimOptions, build_model
from .validate import ValidateConfig, run_validation


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="throughput against the machine's limit and a plain baseline")
    p.add_argument("--cases", type=int, default=None, metavar="N",
                   help="sweep size (128; with --precision 8)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="horizon, s (2; with --precision 1)")
    p.add_argument("--baseline-cases", type=int, default=2, metavar="N",
                   help="cases of the plain baseline's MuJoCo loop (2)")
    p.add_argument("--baseline-duration", type=float, default=0.25, metavar="S",
                   help="horizon of the plain baseline's MuJoCo loop (0.25 s; compared per "
                        "case-second)")
    p.add_argument("--no-scaling", action="store_true", help="skip the scaling measurements")
    p.add_argument("--precision", action="store_true",
                   help="instead: MuJoCo's work-precision diagram (error against a reference "
                        "vs cost per simulated second, per setup and timestep)")
    p.add_argument("--figure", metavar="FILE.png", default="docs/work_precision.png",
                   help="where --precision writes its figure (docs/work_precision.png)")
    p.add_argument("--memory", metavar="N,N,..", default=None,
                   help="instead: peak memory (PSS, whole process tree) of `harness validate "
                        "--cases N --duration S` as new processes, with an affine fit in N")
    p.add_argument("--memory-duration", type=float, default=0.5, metavar="S",
                   help="horizon of the --memory runs (0.5 s)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def _cores() -> int:
    return os.cpu_count() or 1


def raw_step_cost(model: mujoco.MjModel, steps: int = 2000, nsim: int = 32) -> float:
    """Seconds per mj_step on one thread, from a C loop over `nsim` simulations."""
    sim = mjbatch.Batch(model, nsim, nthread=1)
    sim.bind("ctrl")[:] = 0.5
    sim.step(None, 100)
    t0 = time.perf_counter()
    sim.step(None, steps)
    return (time.perf_counter() - t0) / (steps * nsim)


def _executor(workers):
    if workers <= 1:
        return None, (lambda: None)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    # Warm the workers (imports, compiled kernels) so start-up is not billed to the sweep.
    list(pool.map(_warm, range(workers)))
    return pool, (lambda: pool.shutdown(wait=True))


def _warm(_):
    from reduced_model import stand
    for kind in stand.MODEL_KINDS:
        StandModel(kind, PRESETS["quanser"])._period_kernel()
    return True


def _sweep(cases, duration, workers, executor):
    config = ValidateConfig(params=PRESETS["quanser"], params_label="quanser", cases=cases,
                            duration=duration, nthread=1 if workers > 1 else 0,
                            chunk_size=max(1, min(128, -(-cases // workers))))
    t0 = time.perf_counter()
    result = run_validation(config, executor=executor)
    return config, result, time.perf_counter() - t0


def _fixed_costs(config, result, pool_start: float) -> dict:
    """Seconds of what does not scale with cases x horizon: interpreter start and imports,
    the worker pool (start and warm-up), the control design, writing the run's files."""
    import tempfile
    from pathlib import Path

    from .report import write_run
    from .validate import prepare
    t0 = time.perf_counter()
    modules = ("harness.cli, harness.mechanisms.ballbeam.validate, "
               "harness.mechanisms.ballbeam.report")
    subprocess.run([sys.executable, "-c", f"import {modules}"], check=True)
    start = time.perf_counter() - t0
    t0 = time.perf_counter()
    prepare(config)
    design = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_run(result, Path(tmp))
        files = time.perf_counter() - t0
    return {"process_start_and_imports": start, "pool_start": pool_start, "design": design,
            "writing_files": files}


def _end_to_end(cases: int, duration: float) -> float:
    """Wall seconds of `harness validate --cases N --duration S` as a new process, from
    process start to files written (code caches warm, as on a second run)."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "harness.cli", "validate", "--cases",
                               str(cases), "--duration", str(duration), "--out", f"{tmp}/run"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, 1):       # 1: some case differs, still a whole run
            raise RuntimeError(f"harness validate failed (exit {proc.returncode}): "
                               f"{proc.stderr.strip().splitlines()[-1:]}")
        return wall


def _run_precision(args) -> int:
    from dataclasses import asdict
    from pathlib import Path

    from .precision import figure, work_precision
    cases, duration = args.cases, args.duration
    rows = work_precision(cases, duration)
    path = Path(args.figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure(rows, path)
    base = next(r.cost for r in rows if r.integrator == "euler" and r.motor == "dcmotor"
                and r.dt == 5e-4)
    if args.json:
        json.dump({"cases": cases, "duration": duration, "figure": str(path),
                   "rows": [asdict(r) for r in rows],
                   "cost_unit": "wall s per simulated case-second, one thread"},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"MuJoCo work-precision: {cases} cases x {duration} s under LQR; error = max |theta - "
          "reference| (redundant model, RK4 at 128 steps per ms); cost relative to "
          "dcmotor + Euler at 500 us, measured in this run")
    print(f"{'setup':<34} {'dt [us]':>8} {'err theta':>10} {'err r':>10} {'order':>6} "
          f"{'cost':>7}")
    for r in rows:
        order = "" if r.observed_order is None else f"{r.observed_order:.2f}"
        err = "NaN" if r.failed else f"{r.max_error_theta:.2e}"
        err_r = "NaN" if r.failed else f"{r.max_error_r:.2e}"
        print(f"{r.setup:<34} {r.dt * 1e6:>8.4g} {err:>10} {err_r:>10} {order:>6} "
              f"{r.cost / base:>6.1f}x")
    print(f"figure written to {path}")
    return 0


def _check(args) -> None:
    from ...options import CLIError
    for name, value, lo, hi in (("--cases", args.cases, 1, 100_000),
                                ("--baseline-cases", args.baseline_cases, 1, 64)):
        if value is not None and not lo <= value <= hi:
            raise CLIError(name, f"{value}: must lie in {lo}..{hi}")
    for name, value in (("--duration", args.duration),
                        ("--baseline-duration", args.baseline_duration)):
        if value is not None and not (np.isfinite(value) and 0 < value <= 60):
            raise CLIError(name, f"{value!r}: must lie in (0, 60] s")


def _memory_cases(text: str) -> list[int]:
    from ...options import CLIError
    try:
        cases = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CLIError("--memory", f"{text!r}: expected case counts N,N,.. (integers)") from None
    if len(cases) < 2 or any(not 1 <= n <= 100_000 for n in cases) or len(set(cases)) < 2:
        raise CLIError("--memory", f"{text!r}: give at least two different case counts in "
                                   "1..100000")
    return cases


def _run_memory(args) -> int:
    """Peak PSS of whole validate runs at several case counts; the fit says what grows
    with the cases (per-case results kept for the files) and what does not (the
    models, the workers, one chunk's trajectories)."""
    import tempfile

    from ...memory import run_sampled
    cases = _memory_cases(args.memory)
    if not 0 < args.memory_duration <= 10:
        from ...options import CLIError
        raise CLIError("--memory-duration", f"{args.memory_duration!r}: must be in (0, 10] s")
    rows = []
    for n in cases:
        print(f"bench: harness validate --cases {n} --duration {args.memory_duration} "
              "(memory sampled every 0.2 s)", file=sys.stderr)
        with tempfile.TemporaryDirectory() as tmp, open(f"{tmp}/stderr", "w+") as err:
            m = run_sampled([sys.executable, "-m", "harness.cli", "validate", "--cases", str(n),
                             "--duration", str(args.memory_duration), "--out", f"{tmp}/run"],
                            stdout=subprocess.DEVNULL, stderr=err)
            if m.returncode not in (0, 1):      # 1: some case differs, still a whole run
                err.seek(0)
                last = [ln for ln in err.read().splitlines() if ln.strip()][-1:]
                raise RuntimeError(f"harness validate --cases {n} failed (exit "
                                   f"{m.returncode}): {' '.join(last)}")
        rows.append({"cases": n, "duration": args.memory_duration, "wall_s": m.wall_s,
                     "peak_pss_mib": m.peak_pss_mib, "peak_rss_mib": m.peak_rss_mib})
    x = np.array([r["cases"] for r in rows], dtype=float)
    y = np.array([r["peak_pss_mib"] for r in rows])
    slope, intercept = np.polyfit(x, y, 1)
    w = np.array([r["wall_s"] for r in rows])
    wslope, wintercept = np.polyfit(x, w, 1)
    out = {"memory": rows, "pss_affine_fit": {"fixed_mib": float(intercept),
                                              "kib_per_case": float(slope * 1024)},
           "wall_affine_fit": {"fixed_s": float(wintercept), "s_per_case": float(wslope)},
           "extrapolated_1e5_cases": {"peak_pss_mib": float(intercept + slope * 1e5),
                                      "wall_s": float(wintercept + wslope * 1e5)}}
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    for r in rows:
        print(f"{r['cases']:>7} cases x {r['duration']} s: peak PSS {r['peak_pss_mib']:.0f} MiB "
              f"(summed RSS {r['peak_rss_mib']:.0f} MiB), {r['wall_s']:.1f} s")
    e = out["extrapolated_1e5_cases"]
    print(f"affine fit: {intercept:.0f} MiB + {slope * 1024:.2f} KiB per case; "
          f"{wintercept:.1f} s + {wslope * 1e3:.1f} ms per case; at 1e5 cases: "
          f"{e['peak_pss_mib']:.0f} MiB, {e['wall_s'] / 3600:.2f} h")
    return 0


def run(args) -> int:
    _check(args)
    if args.memory is not None:
        return _run_memory(args)
    if args.precision:
        args.cases = 8 if args.cases is None else args.cases
        args.duration = 1.0 if args.duration is None else args.duration
        return _run_precision(args)
    args.cases = 128 if args.cases is None else args.cases
    args.duration = 2.0 if args.duration is None else args.duration
    cores = _cores()
    out = {"cores": cores}
    params = PRESETS["quanser"]
    options = SimOptions()
    model = build_model(params, options)
    cost = raw_step_cost(model)
    out["mujoco_step_cost_us"] = cost * 1e6
    out["machine_limit_steps_per_s"] = cores / cost
    print(f"bench: raw mj_step {cost * 1e6:.2f} us -> machine limit "
          f"{cores / cost:,.0f} steps/s on {cores} cores", file=sys.stderr)
    t0 = time.perf_counter()
    executor, shutdown = _executor(cores)
    pool_start = time.perf_counter() - t0
    try:
        config, result, wall = _sweep(args.cases, args.duration, cores, executor)
        out["fixed_costs_s"] = _fixed_costs(config, result, pool_start)
        # Steps MuJoCo actually took: a case that fails (the ball leaves the chute) is
        # frozen from then on (its finest level's failure time, for every level).
        failed_at = result.outcomes["mujoco"].failed_at[result.finished]
        ran = np.where(np.isnan(failed_at), args.duration, failed_at).sum()
        mj_steps = sum(ran / dt for dt in config.mujoco_timesteps)
        mj_seconds = result.timings["mujoco"] / cores        # worker-seconds spread on cores
        red_seconds = sum(result.timings[m] for m in config.reduced_models) / cores
        case_seconds = args.cases * args.duration
        out["sweep"] = {"cases": args.cases, "duration": args.duration, "wall_s": wall,
                        "mujoco_wall_share_s": mj_seconds, "reduced_wall_share_s": red_seconds}
        out["mujoco_steps_per_s_in_sweep"] = mj_steps / mj_seconds
        out["mujoco_fraction_of_limit"] = out["mujoco_steps_per_s_in_sweep"] / out["machine_limit_steps_per_s"]
        out["reduced_case_seconds_per_s"] = {
            m: case_seconds * 2 / (result.timings[m] / cores) for m in config.reduced_models}
        out["reduced_over_mujoco_wall"] = red_seconds / mj_seconds
        out["validate_case_seconds_per_wall_s"] = case_seconds / wall
        print(f"bench: sweep of {args.cases} cases x {args.duration} s in {wall:.1f} s", file=sys.stderr)
        from .baseline import measure_baseline
        n = max(1, args.baseline_cases)
        base = measure_baseline(config, mujoco_cases=n, mujoco_duration=args.baseline_duration,
                                progress=lambda text: print(f"bench: {text}", file=sys.stderr))
        print(f"bench: harness validate --cases {args.cases} --duration {args.duration} as a "
              "new process", file=sys.stderr)
        e2e = _end_to_end(args.cases, args.duration)
        per_case_base = base.total * args.duration / cores      # perfect scaling on all cores
        per_case_harness = e2e / args.cases
        out["baseline"] = {**base.as_dict(), "cores_granted": cores,
                           "s_per_case": per_case_base,
                           "s_per_case_second": base.total / cores}
        out["validate_end_to_end"] = {"cases": args.cases, "duration": args.duration,
                                      "wall_s": e2e, "s_per_case": per_case_harness}
        out["speedup_over_baseline_per_case"] = per_case_base / per_case_harness
        print(f"bench: plain baseline {base.total / cores:.3f} s per case-second on {cores} "
              "cores", file=sys.stderr)
        if not args.no_scaling:
            scaling = {"cases": [], "duration": []}
            for n_cases in (32, 64, 128):
                _, _, w = _sweep(n_cases, 1.0, cores, executor)
                scaling["cases"].append({"cases": n_cases, "duration": 1.0, "wall_s": w,
                                         "s_per_case_second": w / n_cases})
            for dur in (0.5, 1.0, 2.0):
                _, _, w = _sweep(64, dur, cores, executor)
                scaling["duration"].append({"cases": 64, "duration": dur, "wall_s": w,
                                            "s_per_case_second": w / (64 * dur)})
            for key in ("cases", "duration"):
                rows = scaling[key]
                x = np.array([r["cases"] * r["duration"] for r in rows])
                y = np.array([r["wall_s"] for r in rows])
                slope, intercept = np.polyfit(x, y, 1)
                fit = slope * x + intercept
                scaling[f"{key}_affine_fit"] = {
                    "s_per_case_second": float(slope), "fixed_s": float(intercept),
                    "max_relative_residual": float(np.max(np.abs(fit - y) / y))}
            out["scaling"] = scaling
    finally:
        shutdown()
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"cores: {cores}; raw mj_step {out['mujoco_step_cost_us']:.2f} us; machine limit "
              f"{out['machine_limit_steps_per_s']:,.0f} steps/s")
        print(f"MuJoCo in the sweep: {out['mujoco_steps_per_s_in_sweep']:,.0f} steps/s = "
              f"{out['mujoco_fraction_of_limit']:.2f} of the limit")
        print("reduced models: " + ", ".join(f"{m} {v:,.0f} case-s/s"
                                              for m, v in out["reduced_case_seconds_per_s"].items())
              + f"; reduced side / MuJoCo side wall time = {out['reduced_over_mujoco_wall']:.2f}")
        b = out["baseline"]
        print(f"validate (in-process sweep): {out['validate_case_seconds_per_wall_s']:.1f} "
              "case-seconds per wall second")
        print(f"plain baseline per case-second, one core: MuJoCo loop "
              f"{b['mujoco_s_per_case_second']:.3f} s; "
              + ", ".join(f"{m} {r['s_per_case_second']:.3f} s ({r['method']})"
                          for m, r in b["reduced"].items())
              + "; solve_ivp: " + ", ".join(
                  f"{m} " + "/".join(f"{k} {v:.2f} s" for k, v in d.items())
                  for m, d in b["solve_ivp_s_per_case_second"].items()))
        f = out["fixed_costs_s"]
        print("fixed costs: " + ", ".join(f"{k.replace('_', ' ')} {v:.2f} s" for k, v in f.items()))
        e = out["validate_end_to_end"]
        print(f"whole harness validate ({e['cases']} cases x {e['duration']} s, new process, "
              f"files written): {e['wall_s']:.1f} s = {e['s_per_case']:.3f} s per case; the "
              f"baseline on {cores} cores (perfect scaling): {b['s_per_case']:.3f} s per case; "
              f"validate is {out['speedup_over_baseline_per_case']:.2f}x faster per case")
        if "scaling" in out:
            for key in ("cases", "duration"):
                rows = ", ".join(f"{r[key]}: {r['s_per_case_second'] * 1e3:.2f} ms"
                                 for r in out["scaling"][key])
                fit = out["scaling"][f"{key}_affine_fit"]
                print(f"scaling in {key} (wall per case-second): {rows}; affine fit "
                      f"{fit['fixed_s']:.2f} s + {fit['s_per_case_second'] * 1e3:.1f} ms per "
                      f"case-second, max residual {fit['max_relative_residual']:.1%}")
    return 0
