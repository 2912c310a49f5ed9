"""`harness validate`: argument checking, progress, output directory, console summary."""

from __future__ import annotations

import json
import shutil
import signal
import sys
import time
from pathlib import Path

from reduced_model.integrators import steps_per
from reduced_model.stand import assemble_states

from ... import options as opt
from ... import sweep
from ...console import DEFAULT_LOGS, Progress, make_pool, worker_count
from ...options import CLIError
from . import initial_states
from . import options as stand_opt
from .mujoco_model import DEFAULT_PLANT, INTEGRATORS, PLANTS, ModelError, SimOptions, build_model
from .perturb import Perturbation, PerturbationError, parse_perturbation
from .validate import MODEL_NAMES, ValidateConfig, exit_code, run_validation

DEFAULT_CASES = 128


def add_parser(sub) -> None:
    p = sub.add_parser("validate", help="MuJoCo against the reduced models over many initial states",
                       description="Run every case on MuJoCo (two timesteps) and the reduced "
                                   "models under the same LQR law, and say where they agree.")
    add_sweep_options(p)
    p.add_argument("--models", default=",".join(MODEL_NAMES), metavar="LIST",
                   help=f"comma-separated, from {','.join(MODEL_NAMES)} (mujoco required)")
    p.add_argument("--perturb", metavar="SPEC",
                   help="give the reduced models (only) a modified parameter set: a comma list "
                        "of name*factor or name=value, names as in `harness params --toml`, "
                        "e.g. m*1.001,La*0.99")
    from .sensors_cli import add_feedback_options
    add_feedback_options(p)
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the chunks on a Dask distributed cluster (extra 'distributed')")
    p.add_argument("--log-cases", choices=("worst", "all"), default="worst",
                   help="cases whose trajectories go to run.mcap / run.rrd: the worst few per "
                        "pair and a typical one (default), or all")
    p.add_argument("--no-logs", action="store_true", help="write no run.mcap / run.rrd")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/<run-id>)")
    p.add_argument("--json", action="store_true",
                   help="print summary.json (without its timing key) to stdout")


def add_sweep_options(p) -> None:
    """The options that define a sweep (validate and power share them)."""
    stand_opt.add_parameter_options(p)
    stand_opt.add_design_options(p)
    p.add_argument("--cases", type=int, default=None, metavar="N",
                   help=f"number of cases ({DEFAULT_CASES}; not with --ics)")
    p.add_argument("--sampler", choices=sweep.SAMPLERS, default="sobol",
                   help="sampling of the IC region (sobol, scrambled)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the sampler (0); with --feedback observer also of the sensor "
                        "noise (one stream per case)")
    p.add_argument("--ics", metavar="FILE.csv",
                   help="cases from a CSV with columns r,rdot,theta,thetadot,i (absolute values)")
    p.add_argument("--duration", type=opt.positive_float("--duration"), default=2.0, metavar="S",
                   help="simulated time per case, s (2)")
    add_plant_options(p)
    p.add_argument("--levels", type=int, default=2, metavar="K",
                   help="MuJoCo timestep levels dt, dt/2, ... (2)")
    p.add_argument("--control-period", type=opt.positive_float("--control-period"), default=1e-3,
                   metavar="S", help="zero-order-hold period of the controller, s (0.001)")
    p.add_argument("--sample", type=opt.positive_float("--sample"), default=5e-3, metavar="S",
                   help="comparison sample period (5 ms)")
    p.add_argument("--ball", choices=("paper", "rolling"), default="paper",
                   help="ball model: paper (the paper's kinetic energy (10)) or rolling (paper)")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="local worker processes (0: one per CPU; 1: run inline)")
    p.add_argument("--chunk-size", type=int, default=0, metavar="N",
                   help="cases per chunk, each one MuJoCo batch (0: cases / workers, <= 128)")


def add_plant_options(p, *, reduced: bool = True) -> None:
    """--plant, --integrator, --dt[, --reduced-step] (validate, power, simulate)."""
    p.add_argument("--plant", choices=tuple(PLANTS), default=None,
                   help="MuJoCo setup: " + "; ".join(f"{k}: {v.description} (dt {v.dt * 1e6:g} "
                                                      f"us)" for k, v in PLANTS.items())
                        + f". Default {DEFAULT_PLANT}, or dcmotor-euler when --integrator names "
                          "a dcmotor integrator")
    p.add_argument("--integrator", default=None, metavar="NAME",
                   help=f"MuJoCo integrator within the plant ({', '.join(INTEGRATORS)})")
    p.add_argument("--dt", type=opt.positive_float("--dt"), default=None, metavar="S",
                   help="MuJoCo timestep of the coarse level (the plant's: "
                        + ", ".join(f"{k} {v.dt:g}" for k, v in PLANTS.items()) + ")")
    if not reduced:
        return
    p.add_argument("--reduced-step", type=opt.positive_float("--reduced-step"), default=None,
                   metavar="S", help="reduced models' coarse step (classical RK4; ETDRK4 where "
                                     "RK4 would be stiff); they also run at half of it (the plant's: "
                        + ", ".join(f"{k} {v.reduced_step:g}" for k, v in PLANTS.items()) + ")")


def plant_choice(args, params=None):
    """The PlantSetup from --plant/--integrator, and the effective integrator, dt, step;
    with `params`, also checks the timestep against the armature pole's stability."""
    name = args.plant
    integrator = args.integrator.lower() if args.integrator else None
    if name is None:
        # Before plants existed, --integrator euler|implicitfast|implicit meant the dcmotor.
        name = DEFAULT_PLANT if integrator in (None, "rk4") else "dcmotor-euler"
    setup = PLANTS[name]
    integrator = integrator or setup.integrator
    dt = args.dt or setup.dt
    try:
        SimOptions(timestep=dt, integrator=integrator, ball=args.ball, motor=setup.motor)
    except ModelError as exc:
        arg = "--integrator" if "integrator" in str(exc) else "--dt"
        raise CLIError(arg, str(exc)) from None
    if params is not None:
        _check_stability(setup, integrator, dt, params, args)
    return setup, integrator, dt, getattr(args, "reduced_step", None) or setup.reduced_step


def _config(args) -> ValidateConfig:
    params = stand_opt.load_params(args)
    perturb = None
    if getattr(args, "perturb", None) is not None:
        try:
            perturb = parse_perturbation(args.perturb, params)
        except PerturbationError as exc:
            raise CLIError("--perturb", str(exc)) from None
    setup, integrator, dt, reduced_step = plant_choice(args, params)
    choice = stand_opt.design_choice(args)
    if args.ics and args.cases is not None:
        raise CLIError("--cases", f"{args.cases}: --ics gives the cases (one per row); "
                                  "drop --cases")
    cases = DEFAULT_CASES if args.cases is None else args.cases
    if not 1 <= cases <= 1_000_000:
        raise CLIError("--cases", f"{cases}: must lie in 1..1000000")
    if args.seed < 0:
        raise CLIError("--seed", f"{args.seed}: must be >= 0")
    if not 2 <= args.levels <= 5:
        raise CLIError("--levels", f"{args.levels}: must lie in 2..5")
    if not 0 <= args.workers <= 256:
        raise CLIError("--workers", f"{args.workers}: must lie in 0..256")
    if not 0 <= args.chunk_size <= 100_000:
        raise CLIError("--chunk-size", f"{args.chunk_size}: must lie in 0..100000")
    scheduler = getattr(args, "scheduler", None)
    if scheduler and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise CLIError("--scheduler", f"{args.scheduler!r}: expected tcp://HOST:PORT")
    models_arg = getattr(args, "models", ",".join(MODEL_NAMES))
    models = tuple(m.strip() for m in models_arg.split(",") if m.strip())
    unknown = [m for m in models if m not in MODEL_NAMES]
    if unknown or "mujoco" not in models or len(models) < 2 or len(set(models)) != len(models):
        raise CLIError("--models", f"{models_arg!r}: a list of distinct names from "
                                   f"{', '.join(MODEL_NAMES)} with mujoco and one reduced model")
    if args.sample > args.duration:
        raise CLIError("--sample", f"{args.sample!r}: the comparison sample period must not "
                                   f"exceed --duration={args.duration!r}")
    for value, name, inner, iname in ((args.duration, "--duration", args.control_period,
                                       "--control-period"),
                                      (args.sample, "--sample", args.control_period,
                                       "--control-period"),
                                      (args.control_period, "--control-period", dt,
                                       "--dt (MuJoCo's coarse timestep)")):
        try:
            steps_per(value, inner, outer_name=name, inner_name=iname)
        except ValueError as exc:
            # A --dt the control period is no multiple of: the --dt given is at fault.
            at_fault = "--dt" if iname.startswith("--dt") and args.dt else name
            raise CLIError(at_fault, str(exc)) from None
    try:
        # The reduced models run at reduced_step and half of it: an integer number of
        # reduced steps per control period makes both whole.
        steps_per(args.control_period, reduced_step, outer_name="--control-period",
                  inner_name="the reduced models' step, --reduced-step")
    except ValueError as exc:
        raise CLIError("--reduced-step" if getattr(args, "reduced_step", None)
                       else "--control-period", str(exc)) from None
    # Build the MuJoCo model and design now, before anything is written: a failure
    # names the argument at fault (and the callback is built once, here).
    try:
        build_model(params, SimOptions(timestep=dt, integrator=integrator, ball=args.ball,
                                       motor=setup.motor))
    except ModelError as exc:
        at_fault = "--plant" if "motor=" in str(exc) else ("--params" if args.params
                                                          else "--preset")
        raise CLIError(at_fault, " ".join(str(exc).split())) from None
    eq, _ = stand_opt.run_design(params, choice, ball=args.ball)
    sensor_model = None
    if hasattr(args, "feedback"):
        from .sensors_cli import check_observable, sensor_model_from
        sensor_model = sensor_model_from(args, args.control_period)
        if sensor_model is not None:
            check_observable(params, choice, sensor_model, args.ball)
    ics = None
    if args.ics:
        try:
            ics = initial_states.read_ics(args.ics)
        except ValueError as exc:
            raise CLIError("--ics", str(exc)) from None
        bad = (ics[:, 0] <= 0) | (ics[:, 0] >= params.L)
        if bad.any():
            k = int(bad.argmax())
            raise CLIError("--ics", f"case {k}: r={ics[k, 0]!r} is off the chute, "
                                    f"0 < r < L={params.L}")
        try:
            assemble_states(params, ics)
        except ValueError:
            for k, row in enumerate(ics):       # name the first case that cannot close
                try:
                    assemble_states(params, row[None, :])
                except ValueError as exc:
                    raise CLIError("--ics", f"case {k}: {exc}") from None
    label = args.params or (args.preset or "quanser")
    n_cases = len(ics) if ics is not None else cases
    _check_memory(args, n_cases)
    workers = worker_count(args)
    chunk = args.chunk_size or max(1, min(128, -(-n_cases // workers)))
    return ValidateConfig(params=params, params_label=label, equilibrium=choice.equilibrium,
                          r0=eq.r, q=tuple(choice.q), r=choice.r,
                          cases=n_cases,
                          sampler=args.sampler, seed=args.seed, ics=ics, ics_label=args.ics,
                          duration=args.duration, dt=dt, levels=args.levels,
                          control_period=args.control_period, sample_period=args.sample,
                          reduced_step=reduced_step, plant=setup.name, motor=setup.motor,
                          perturb=perturb or Perturbation(),
                          feedback=getattr(args, "feedback", "state"), sensor_model=sensor_model,
                          observer=getattr(args, "observer", None) or "kalman",
                          models=models, ball=args.ball, integrator=integrator,
                          nthread=1 if workers > 1 or getattr(args, "scheduler", None) else 0,
                          chunk_size=chunk, keep_all=getattr(args, "log_cases", "") == "all")


#: Samples per case and bytes of one chunk's trajectories that a run may hold.
MAX_SAMPLES = 1_000_000
MAX_CHUNK_BYTES = 4 * 2**30


def _check_memory(args, n_cases: int) -> None:
    samples = int(round(args.duration / args.sample)) + 1
    if samples > MAX_SAMPLES:
        raise CLIError("--duration", f"{args.duration!r} s at --sample {args.sample!r} s is "
                                     f"{samples:.3g} samples per case; at most {MAX_SAMPLES:.0e} "
                                     "(raise --sample or shorten --duration)")
    chunk = args.chunk_size or max(1, min(128, -(-n_cases // worker_count(args))))
    # Each chunk holds every model's trajectories at both levels (8 states, 8 bytes).
    # Output feedback adds one full-state run per model (4).
    extra = 4 if getattr(args, "feedback", "state") == "observer" else 0
    nbytes = min(chunk, n_cases) * samples * 8 * 8 * (args.levels + 2 * 3 + extra)
    if nbytes > MAX_CHUNK_BYTES:
        raise CLIError("--duration", f"{args.duration!r} s: a chunk of {min(chunk, n_cases)} "
                                     f"cases would hold {nbytes / 2**30:.1f} GiB of "
                                     "trajectories (at most 4 GiB); shorten --duration or "
                                     "lower --chunk-size")


def _check_stability(setup, integrator, dt, params, args) -> None:
    """Explicit integrators of the current ODE need dt below their stability limit on the
    armature pole -Ra/La: 2.785 La/Ra for RK4, 2 La/Ra for Euler."""
    if setup.motor != "current-ode":
        return
    limit = {"rk4": 2.785, "euler": 2.0}[integrator] * params.La / params.Ra
    if limit < 1e-7:
        # No practical timestep: the stand's own armature is the problem.
        raise CLIError(getattr(args, "params", None) and "--params" or "--preset",
                       f"La={params.La!r} H, Ra={params.Ra!r} Ohm: the armature pole -Ra/La "
                       f"needs dt < {limit:.3g} s with {integrator}; use --plant dcmotor-euler "
                       "(exact current update) for such a stand")
    if dt >= limit:
        raise CLIError("--dt", f"{dt!r}: {integrator} on the armature current is unstable at "
                               f"dt >= {limit:.3g} s ({'2.785' if integrator == 'rk4' else '2'}"
                               f" La/Ra); use a smaller --dt or --plant dcmotor-euler")


def _run_dir(args, config) -> Path:
    if args.out:
        out = Path(args.out)
        # A lone .partial is what a killed run into this directory left: not content.
        if out.is_dir() and any(p.name != ".partial" for p in out.iterdir()):
            raise CLIError("--out", f"{args.out!r} exists and is not empty")
        return out
    source = (f"csv-{Path(config.ics_label).stem}" if config.ics is not None
              else f"{config.sampler}{config.seed}")
    stem = time.strftime("%Y%m%d-%H%M%S") + f"-{source}"
    out = DEFAULT_LOGS / stem
    k = 1
    while out.exists():
        out = DEFAULT_LOGS / f"{stem}-{k}"
        k += 1
    return out


def _staging(run_dir: Path, argument: str):
    """Where the run is written while it goes on, and how it is moved in place.

    A new run directory is written as a sibling ``<name>.partial`` and renamed at
    the end: an interrupted or failed run leaves nothing half-written under the
    run's name. An existing empty directory (say, a mount point, which cannot be
    renamed over) gets a ``.partial`` inside it whose files move up at the end.
    Refuses up front, naming `argument`, what cannot be written.
    """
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


def _warm_models(config: ValidateConfig) -> None:
    """Generate (first run) or load the reduced models' code in the parent, so the
    workers find it cached instead of each deriving it at once (0.6 s when warm)."""
    from reduced_model.stand import StandModel
    for name in config.reduced_models:
        StandModel(name, config.params, ball=config.ball)._period_kernel()


def run_study(args, validate_config: ValidateConfig, study, config, label: str):
    """`study(config, executor=, reporter=)` on the sweep's pool, with progress."""
    pool = make_pool(args, validate_config)
    progress = Progress(label=label)
    try:
        return study(config, executor=pool.executor, reporter=progress)
    finally:
        pool.shutdown()
        progress.close()


class _StopFlag:
    """Set by SIGINT/SIGTERM; the sweep stops after the chunks in flight are dropped."""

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


def run(args) -> int:
    from .report import CaseTable, console_table, write_run
    from .validate import kept_cases
    config = _config(args)
    run_dir = _run_dir(args, config)
    _warm_models(config)
    pool = make_pool(args, config)
    try:
        tmp, finish = _staging(run_dir, "--out" if args.out else "logs/")
    except BaseException:
        pool.shutdown()
        raise
    table = CaseTable(tmp, config.pair_keys)
    loggers = []
    if not args.no_logs:
        from .mcap_log import McapLog
        from .rerun_log import RerunLog
        loggers = [McapLog(tmp / "run.mcap", config.params, config.models, config.as_dict()),
                   RerunLog(tmp / "run.rrd", config.params, config.models)]

    def on_chunk(result, part):
        table.write_part(part)
        for log in loggers:
            log.write_chunk(part)

    progress = Progress()
    try:
        with _StopFlag() as stop:
            result = run_validation(config, reporter=progress, executor=pool.executor,
                                    on_chunk=on_chunk, stop=stop, respawn=pool.respawn,
                                    lost_worker_retries=pool.lost_worker_retries,
                                    worker_progress=pool.progress)
        interrupted = stop.signal is not None or not result.done.all()
        progress.close()
        kept = kept_cases(result) if result.kept else {}
        for log in loggers:
            log.close(kept=kept, interrupted=interrupted)
        summary = (write_run(result, tmp, interrupted=interrupted, cases=table)
                   if result.done.any() else None)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        pool.shutdown()
    finish()
    if summary is None:
        print(f"harness validate: interrupted before any case finished; {run_dir}/ holds the "
              "logs only", file=sys.stderr)
        return 130
    if args.json:
        json.dump(summary, sys.stdout, indent=2, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print(console_table(summary))
        print(f"wall time {result.timings['total']:.1f} s; run written to {run_dir}/ "
              f"(report.md, summary.json, cases.csv{', run.mcap, run.rrd' if loggers else ''}"
              f"{', output_feedback.png' if config.feedback == 'observer' else ''})")
    if interrupted:
        print(f"harness validate: interrupted; {summary['cases_finished']} of {config.cases} "
              "cases finished and reported", file=sys.stderr)
        return 130
    return exit_code(result)
