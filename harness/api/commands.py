"""What each subcommand computes, from its options' namespace to a typed result, without
printing: the command line (``harness/cli/``) prints these results, the Python API
(:mod:`harness.api`) returns them. Neither installs a signal handler here: the CLI passes
its stop flag's factory (``stopping``, entered around the study alone) and progress bar
(``reporter``), the API passes none."""

from __future__ import annotations

import argparse
import contextlib
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

from .arguments import CLIError

__all__ = ["simulate_run", "parse_ic", "write_csv", "sample_default", "fit_run",
           "ValidateOutcome", "validate_run", "power_config", "power_run", "roa_config",
           "roa_run", "params_run", "design_run", "sensors_run",
           "compare_run", "StudyOutcome", "never_stopping", "unconfirmed_thresholds",
           "tune_run", "tune_exit_code", "tune_import_options", "tune_integrators", "tune_target", "TUNE_FIXED"]


@contextlib.contextmanager
def never_stopping():
    """The stop flag of a call without one (the API's): a callable that never says stop.
    The CLI passes :class:`harness.cli.console.StopFlag` instead, armed only around the
    study itself: a signal before it (preflight, code generation, the pool's start) or
    after it (the files written) interrupts at once, as KeyboardInterrupt, exit 130."""
    yield lambda: False


# ----------------------------------------------------------------------------- validate
@dataclass
class ValidateOutcome:
    """A validate run as it ended: the study's result (None if nothing was run), the
    summary write_run returned (None when interrupted before any case finished), the run
    directory, whether the run was interrupted, whether run.mcap/run.rrd were written."""

    config: object
    result: object
    summary: dict | None
    run_dir: Path
    interrupted: bool
    logged: bool

    @property
    def exit_code(self) -> int:
        if self.summary is None or self.interrupted:
            return 130
        return self.result.exit_code


def check_junit(path: str | None) -> None:
    """Before the run: a --junit file must be writable where it is named."""
    import os
    if path is None:
        return
    target = Path(path)
    if target.is_dir():
        raise CLIError("--junit", f"{path!r}: is a directory; name the XML file")
    if not target.parent.is_dir():
        raise CLIError("--junit", f"{path!r}: no directory {str(target.parent)!r}")
    if not os.access(target.parent, os.W_OK):
        raise CLIError("--junit", f"{path!r}: directory not writable")


def _warm_models(config) -> None:
    """Generate (first run) or load the reduced models' code in the parent, so the
    workers find it cached instead of each deriving it at once."""
    from ..forms import runner
    for name in config.reduced_models:
        runner(config.mechanism, name, config.params).period_kernel()


def validate_run(args, mechanism, *, reporter=None, stopping=never_stopping, warn=None,
                 run_dir: Path | None = None) -> ValidateOutcome:
    """The sweep of `args` for `mechanism`, its files written into its run directory
    (`run_dir`, else --out, else logs/<run-id>); `stopping()` a context manager around the
    study alone giving a callable that says when to stop, `reporter(stage, fraction)` the
    progress, `warn(text)` each warning of the configuration."""
    from ..mechanisms import DEFAULT_MECHANISM
    from ..plant import mujoco_log
    from . import reading
    from .runtime import make_pool, run_dir_for, staging
    check_junit(args.junit)
    config = reading.sweep_config(args, mechanism)
    stem = (f"csv-{Path(config.ics_label).stem}" if config.ics is not None
            else f"{config.sampler}{config.seed}")
    if mechanism.name != DEFAULT_MECHANISM:
        stem = f"{mechanism.name}-{stem}"
    run_dir = run_dir if run_dir is not None else run_dir_for(args, stem)
    for warning in config.warnings():       # also in summary.json
        if warn is not None:
            warn(f"warning: {warning}")
    _warm_models(config)
    tmp, finish = staging(run_dir, "--out" if args.out else "logs/")
    with mujoco_log(tmp / "MUJOCO_LOG.TXT"):       # the workers inherit the route
        try:
            pool = make_pool(args, config)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return _validate(args, config, run_dir, tmp, finish, pool, reporter, stopping)


def _validate(args, config, run_dir, tmp, finish, pool, reporter, stopping) -> ValidateOutcome:
    from ..outputs.cases import CaseTable
    from ..outputs.mcap import McapLog
    from ..outputs.rerun import RerunLog
    from ..outputs.run_files import write_run
    from ..studies.validate import run_validation
    tables = {}
    loggers = []
    try:
        if not args.no_logs:
            loggers = [McapLog(tmp / "run.mcap", config.mechanism, config.params, config.models,
                               config.as_dict(), config.pair_keys),
                       RerunLog(tmp / "run.rrd", config.mechanism, config.params,
                                config.models)]
    except BaseException:
        pool.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
        raise

    def on_chunk(result, part):
        if "cases" not in tables:
            tables["cases"] = CaseTable(tmp, config, result.deviations)
        tables["cases"].write_part(part)
        for log in loggers:
            log.write_chunk(part)

    try:
        with stopping() as stop:
            result = run_validation(config, reporter=reporter, executor=pool.executor,
                                    on_chunk=on_chunk, stop=stop, respawn=pool.respawn,
                                    lost_worker_retries=pool.lost_worker_retries,
                                    worker_progress=pool.progress)
        interrupted = stop() or not result.done.all()
        if reporter is not None and hasattr(reporter, "close"):
            reporter.close()
        kept = result.kept_cases() if result.kept else {}
        for log in loggers:
            log.close(kept=kept, interrupted=interrupted)
        summary = (write_run(result, tmp, table=tables.get("cases"), interrupted=interrupted)
                   if result.done.any() else None)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        pool.shutdown()
    finish()
    if summary is not None and args.junit:
        from ..outputs.junit import write_junit
        write_junit(run_dir, Path(args.junit))
    return ValidateOutcome(config, result, summary, run_dir, bool(interrupted), bool(loggers))


# ----------------------------------------------------------------------------- studies
@dataclass
class StudyOutcome:
    """A study (power, roa) as it ended: its result, the document its files hold, its
    directory."""

    result: object
    doc: dict
    out: Path


def power_config(args, mechanism):
    from ..studies.power import PowerConfig, default_parameters
    from . import reading
    vc = reading.sweep_config(args, mechanism, models=("mujoco", "redundant"))
    names = (tuple(n.strip() for n in args.parameters.split(",") if n.strip())
             if args.parameters else default_parameters(mechanism))
    return PowerConfig(validate=vc, parameters=names, share=args.share,
                       iterations=args.iterations, method=args.method)


def _pooled_study(args, config, prefix: str, run, write, reporter, stopping) -> StudyOutcome:
    """A study over the worker pool (power, roa): `run(config, executor=..., reporter=...,
    stop=..., respawn=..., lost_worker_retries=...)` with the stop flag armed around it
    alone, its files by `write(result, directory)` in logs/<prefix>-<time> (or --out),
    MuJoCo's log (if it warns) there."""
    from ..plant import mujoco_log
    from .runtime import make_pool, study_dir
    out = study_dir(args, prefix)
    with mujoco_log(out / "MUJOCO_LOG.TXT"):
        pool = make_pool(args, config.validate)
        try:
            with stopping() as stop:
                result = run(config, executor=pool.executor, reporter=reporter, stop=stop,
                             respawn=pool.respawn,
                             lost_worker_retries=pool.lost_worker_retries)
        finally:
            pool.shutdown()
            if reporter is not None and hasattr(reporter, "close"):
                reporter.close()
        doc = write(result, out)
    return StudyOutcome(result, doc, out)


def power_run(args, mechanism, *, reporter=None, stopping=never_stopping) -> StudyOutcome:
    """`harness power`: the study, its files (power.json, power.md, power.png) in its
    directory, with MuJoCo's log (if it warns) there."""
    from ..outputs.power_files import write_power
    from ..studies.power import run_power
    return _pooled_study(args, power_config(args, mechanism), "power", run_power, write_power,
                         reporter, stopping)


def unconfirmed_thresholds(result) -> list[str]:
    """The power thresholds the linear prediction missed (``Ra+``, ...): measured by
    bisection from it instead."""
    return [f"{p}{s}" for p, c in result.confirmation.items() for s in "+-"
            if c[s]["predicted"] is not None and not c[s]["confirmed"]]


def plane_default(mechanism) -> str:
    coords = [v.name for v in mechanism.coordinates if v.independent]
    return ",".join((coords + [v.name for v in mechanism.rates if v.independent])[:2])


def roa_config(args, mechanism):
    from ..studies.roa import RoaConfig
    from . import reading
    reading.require(mechanism, "control", "roa")
    # The validate configuration the study shares (design, plant, steps); sweep-only
    # options at their defaults.
    ns = argparse.Namespace(**vars(args))
    for key, value in (("cases", None), ("sampler", "sobol"), ("seed", 0), ("ics", None),
                       ("duration", None), ("levels", 2), ("control_period", None),
                       ("sample", None), ("chunk_size", 0), ("perturb", None)):
        setattr(ns, key, value)
    vc = reading.sweep_config(ns, mechanism)
    lookup = {}
    for axis in vc.region:
        lookup.update({al: axis.name for al in mechanism.variable(axis.name).aliases})
    text = args.plane or plane_default(mechanism)
    plane = tuple(lookup.get(c.strip(), c.strip()) for c in text.split(","))
    return RoaConfig(validate=vc, plane=plane, rays=args.rays, tolerance=args.tolerance,
                     s_max=args.s_max, horizon=args.horizon)


def roa_run(args, mechanism, *, reporter=None, stopping=never_stopping) -> StudyOutcome:
    """`harness roa`: the study, its files (roa.json, roa.md, roa.png) in its directory."""
    from ..outputs.roa_files import write_roa
    from ..studies.roa import run_roa
    return _pooled_study(args, roa_config(args, mechanism), "roa", run_roa, write_roa,
                         reporter, stopping)


#: The keys of roa's --json (of roa.json).
ROA_JSON_KEYS = ("plane", "rays", "models", "disagreement", "horizon", "scales", "tolerance",
                 "interrupted", "s_max", "cap", "cap_reason", "area_is_lower_bound")


def params_run(args, mechanism):
    """`harness params`: (the parameter set, its label: the preset's name or the file)."""
    from . import reading
    return reading.load_params(args, mechanism), reading.params_label(args, mechanism)


def design_run(args, mechanism):
    """`harness design`: (the design, its --json document)."""
    from ..studies.design import design_json
    from . import reading
    reading.require(mechanism, "control", "design")
    params = reading.load_params(args, mechanism)
    design = reading.run_design(mechanism, params, reading.design_choice(args, mechanism))
    return design, design_json(mechanism, design)


def sensors_run(args, mechanism):
    """`harness sensors`: (the design, the study's --json document)."""
    from ..studies.sensors import sensor_study
    from . import reading
    reading.require(mechanism, "control", "sensors")
    params = reading.load_params(args, mechanism)
    design = reading.run_design(mechanism, params, reading.design_choice(args, mechanism))
    return design, sensor_study(mechanism, design, rates=args.rates)


def compare_run(args):
    """`harness compare`: the Comparison of two stored runs."""
    from ..studies.compare import CompareError, compare_runs
    try:
        return compare_runs(Path(args.run_a), Path(args.run_b), args.factor, strict=args.strict)
    except CompareError as exc:
        raise CLIError(exc.argument, str(exc)) from None


# ----------------------------------------------------------------------------- simulate
def sample_default(mechanism) -> float:
    return mechanism.defaults.simulate_sample_period or mechanism.defaults.sample_period


def write_csv(path: Path, rec, mechanism) -> None:
    """The run's samples as CSV, written whole or not at all (a sibling .partial renamed)."""
    names = [v.name for v in mechanism.state_table]
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "w") as fh:
        fh.write(",".join(["t"] + names + list(mechanism.inputs)) + "\n")
        for k in range(len(rec.t)):
            row = [float(rec.t[k])] + [float(rec.z[k, mechanism.column[n]]) for n in names] + [
                float(v) for v in rec.u[k]]
            fh.write(",".join(repr(v) for v in row) + "\n")
    tmp.replace(path)


def parse_ic(text, mechanism) -> dict:
    """'NAME=V,..' (repeatable) -> {state name: value} for the settable states (aliases
    accepted)."""
    allowed = {}
    for v in mechanism.coordinates + mechanism.rates + mechanism.actuator_states:
        if v.independent or v.role.value == "actuator":
            allowed[v.name] = v.name
            allowed.update({a: v.name for a in v.aliases})
    out = {}
    items = [i for t in (text or []) for i in t.split(",")]     # --ic may repeat
    for item in items:
        if not item.strip():
            raise CLIError("--ic", f"{','.join(text)!r}: an empty item; expected NAME=VALUE,..")
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in allowed:
            raise CLIError("--ic", f"{item!r}: expected NAME=VALUE with NAME one of "
                                   f"{', '.join(dict.fromkeys(allowed.values()))}")
        key = allowed[name]
        if key in out:
            raise CLIError("--ic", f"{item!r}: {key} is given twice")
        try:
            out[key] = float(value)
        except ValueError:
            raise CLIError("--ic", f"{item!r}: {value!r} is not a number") from None
        if not math.isfinite(out[key]):
            raise CLIError("--ic", f"{item!r}: must be finite")
    return out


def _held(args, mechanism, params, period):
    import numpy as np

    from reduced_model.control import HeldInputs
    from . import reading
    values = {}
    if getattr(args, "voltage", None) is not None:
        if getattr(args, "inputs", None):
            raise CLIError("--voltage", "give either --voltage or --inputs")
        values = {mechanism.inputs[0]: args.voltage}
        flag = "--voltage"
    elif getattr(args, "inputs", None):
        flag = "--inputs"
        values = reading.parse_assignments(args.inputs, flag, mechanism.inputs, sign=True)
    else:
        return None
    if mechanism.control is not None:
        limits = mechanism.control.limits(params)
        for name, v in values.items():
            lo, hi = limits[name]
            if not lo <= v <= hi:
                raise CLIError(flag, f"{name}={v!r}: must lie within its limits [{lo:g}, {hi:g}]")
    return HeldInputs(np.array([values.get(n, 0.0) for n in mechanism.inputs]), period)


def simulate_run(args, mechanism) -> tuple:
    """`harness simulate`: one run of one model; (the record, the parameters, the model,
    the step in s). Writes --csv when given."""
    from ..control import (check_observable, control_period_of, observer_design, observer_law,
                           own_law)
    from ..drives import check_stability
    from ..equilibrium import rest_point
    from ..pipeline.config import MAX_SAMPLES, MAX_STEPS
    from ..plant import MujocoSetup, mujoco_model
    import numpy as np

    from reduced_model.integrators import steps_per

    from ..runs import StateError, nominal, start_of
    from ..studies.simulate import EstimateRecorder, simulate_one
    from . import reading
    params = reading.load_params(args, mechanism)
    duration = args.duration or mechanism.defaults.duration
    sample = args.sample or sample_default(mechanism)
    if sample > duration:
        raise CLIError("--sample", f"{sample!r}: must not exceed --duration={duration!r}")
    model = args.model
    setup = None
    if model == "mujoco":
        plant, integrator, dt, _ = reading.plant_choice(args, mechanism, params)
        MujocoSetup(dt, integrator, plant.drive)      # an integrator the drive cannot take
        if plant.drive == "current-ode":
            check_stability(mechanism.plant.drives, params, integrator, dt)
        step = dt
    else:
        step = args.step or mechanism.default_plant.reduced_step / 2
    design = None
    period = control_period_of(mechanism, params, getattr(args, "control_period", None))
    period = sample if period is None else period
    held = _held(args, mechanism, params, period if mechanism.closed_loop else sample)
    if held is not None and getattr(args, "feedback", "state") == "observer":
        raise CLIError("--inputs" if getattr(args, "inputs", None) else "--voltage",
                       "held inputs are open loop; drop them for --feedback observer")
    point = None
    if mechanism.control is not None:
        choice = reading.design_choice(args, mechanism)
        if held is None:
            design = reading.run_design(mechanism, params, choice, period)
            point = design.point
        else:
            # Open loop: the run starts at the set point's rest point and no controller
            # is designed; the held inputs were checked against its input limits above.
            point = rest_point(mechanism, params, choice.setpoint).values
    if getattr(args, "seed", 0) and getattr(args, "feedback", "state") == "state":
        raise CLIError("--seed", f"{args.seed}: seeds the sensor noise, which only "
                                 "--feedback observer has")
    period = held.control_period if held is not None else (
        period if mechanism.closed_loop else sample)
    for outer, oname, inner, iname, flag in (
            (duration, "--duration", sample, "--sample", "--duration"),
            (sample, "--sample", period, "the control period", "--sample"),
            (period, "the control period", step, "--step" if model != "mujoco" else "--dt",
             "--step" if model != "mujoco" else "--dt")):
        try:
            steps_per(outer, inner, outer_name=oname, inner_name=iname)
        except ValueError as exc:
            raise CLIError(flag, str(exc)) from None
    if duration / step > MAX_STEPS or duration / sample > MAX_SAMPLES:
        raise CLIError("--duration", f"{duration!r} s at step {step!r} s is "
                                     f"{duration / step:.3g} steps and {duration / sample:.3g} "
                                     f"samples; at most {MAX_STEPS:.0e} steps and "
                                     f"{MAX_SAMPLES:.0e} samples")
    sensor_model = reading.sensor_model_from(args, mechanism, period, duration)
    law = held
    if held is None:
        if design is not None:
            law = design.law
        elif mechanism.controller is not None:
            law = own_law(mechanism, params)
    if sensor_model is not None:
        check_observable(mechanism, design, sensor_model.sensors)
        obs = observer_design(mechanism, design, sensor_model, args.observer or "kalman")
        law = EstimateRecorder(observer_law(mechanism, params, design, obs, [0], duration))
    if args.csv:            # refuse an unwritable place now, not after the run
        target = Path(args.csv)
        if target.is_dir():
            raise CLIError("--csv", f"{args.csv!r} is a directory")
        probe = target.with_name(target.name + ".partial")
        try:
            probe.touch()
            probe.unlink()
        except OSError as exc:
            raise CLIError("--csv", f"cannot write {args.csv!r}: {exc.strerror or exc}") from None
    ic = parse_ic(args.ic, mechanism)
    q0, v0, x0 = nominal(mechanism, params, point)
    n = mechanism.n_independent
    # Unlisted: coordinates from the nominal state, rates and actuator states 0 (a run
    # starts at rest, its drives unpowered, unless --ic says otherwise).
    qi, vi, xi = q0[:n].copy(), np.zeros(n), np.zeros_like(x0)
    for k in range(n):
        qi[k] = ic.get(mechanism.coordinates[k].name, qi[k])
        vi[k] = ic.get(mechanism.rates[k].name, vi[k])
    for k, var in enumerate(mechanism.actuator_states):
        xi[k] = ic.get(var.name, xi[k])
    variant = model if model in mechanism.model.variants else "redundant"
    initial = np.concatenate([qi, vi, xi])[None]
    try:
        start = start_of(mechanism, params, initial, model=variant)
        why = start.failure[0]
    except StateError as exc:
        raise CLIError("--ic", str(exc)) from None
    except np.linalg.LinAlgError as exc:        # a singular constraint Jacobian
        raise CLIError("--params", f"the initial state cannot be assembled with this "
                                   f"parameter set: {exc}") from None
    if why:
        raise CLIError("--ic", f"{','.join(args.ic or ['the nominal state'])}: the initial "
                               f"state already fails ({why})")
    if model == "mujoco":
        sensors = {}
        if sensor_model is not None:
            sensors = {"sensor_delay": sensor_model.delay,
                       "sensor_noise": tuple(sensor_model.noise.items())}
        setup = MujocoSetup(dt, integrator, plant.drive, **sensors)
        # Before the run: a model MuJoCo cannot build names what is at fault.
        mujoco_model(mechanism, params, setup)
    rec = simulate_one(mechanism, params, model, start, law=law, duration=duration,
                       sample=sample, step=step, setup=setup)
    moved = _start_moved(mechanism, params, q0, variant)
    if moved:
        rec.warnings.insert(0, moved)
    if sensor_model is not None:
        est = law.at(rec.t)
        rec.estimate = {name: est[:, k].tolist() for k, name in enumerate(design.controlled)}
        for name in list(rec.estimate):
            var = mechanism.variable(name)
            for alias in var.aliases:
                rec.estimate[alias] = rec.estimate[name]
    if args.csv:
        write_csv(Path(args.csv), rec, mechanism)
    return rec, params, model, step


def _start_moved(mechanism, params, q0, variant) -> str:
    """The warning of a reference that does not close the loops (its assembly moves a
    dependent coordinate beyond round-off), '' otherwise: validate refuses such a
    reference beyond START_SHIFT_BOUND unless --assemble; one run says so and runs. Only
    the reference's own opening counts: --ic offsets of the independent coordinates move
    the dependent ones by construction."""
    import numpy as np

    from ..runs import start_of, start_shift
    n = mechanism.n_independent
    base = np.concatenate([q0[:n], np.zeros(n), np.zeros(len(mechanism.actuator_states))])
    reported = start_of(mechanism, params, base[None], model=variant).reported
    shift, coordinate = start_shift(mechanism, q0, reported)
    if not shift[0] > 1e-9:
        return ""
    var = mechanism.variable(str(coordinate[0]))
    ref = mechanism.hints.reference or "the nominal state"
    return (f"the reference {ref!r} does not close the loops: the assembly moved "
            f"{var.name} by {shift[0]:.3g} {var.unit} to close them, and the run starts "
            "from the assembled state (MuJoCo's own run of the unassembled reference would "
            "start with a closing transient of that size)")


# ----------------------------------------------------------------------------- fit
def fit_run(args, mechanism, *, warn=None, progress=None) -> tuple:
    """`harness fit`: the fit and its files (fit.json, fit.md, ...) in its directory;
    (the fit's result, the record, the fit.json document, the directory). `warn(text)`
    says each warning, `progress(iteration, chi2, lam)` each iteration."""
    from ..recorded import RecordingError, read_recording
    from ..studies.fit import FitError, fit
    from ..outputs.fit_files import write_fit
    from . import reading
    from .runtime import staging, study_dir
    warn = warn or (lambda text: None)
    params = reading.load_params(args, mechanism)
    if not 1 <= args.max_iterations <= 1000:
        raise CLIError("--max-iterations", f"{args.max_iterations}: must lie in 1..1000")
    if Path(args.data).suffix.lower() != ".mcap":
        for flag, value, default in (("--case", args.case, None), ("--source", args.source,
                                                                   "mujoco")):
            if value != default:
                raise CLIError(flag, f"{value!r}: applies to a run's MCAP only; {args.data!r} "
                                     "is read as CSV")
    try:
        rec = read_recording(args.data, mechanism, case=args.case, model=args.source)
    except RecordingError as exc:
        raise CLIError(exc.argument, str(exc)) from None
    companion = None
    if args.richardson is None:
        for flag, value in (("--richardson-ratio", args.richardson_ratio),
                            ("--richardson-order", args.richardson_order)):
            if value is not None:
                raise CLIError(flag, f"{value:g}: applies with --richardson FILE only")
    else:
        from ..studies.fit import Companion
        mcap = Path(args.richardson).suffix.lower() == ".mcap"
        try:
            other = read_recording(args.richardson, mechanism,
                                   case=args.case if mcap else None,
                                   model=args.source if mcap else "mujoco")
        except RecordingError as exc:
            raise CLIError("--richardson", str(exc)) from None
        # The plant's order; 1 with ranged actuator states (a fit has no per-case mask
        # from the first sample at the range, outcomes.first_order_from: the recording
        # may sit at it, where MuJoCo is first order).
        order = mechanism.plant.order_of(mechanism.default_plant.integrator)
        if mechanism.system().actuator_ranges:
            order = min(order, 1.0)
        companion = Companion(other, 0.5 if args.richardson_ratio is None
                              else args.richardson_ratio,
                              order if args.richardson_order is None
                              else args.richardson_order)
    noise = reading.parse_assignments(args.noise, "--noise", list(rec.measured), positive=True)
    if companion is not None and noise:
        warn("warning: --richardson with --noise: the companion's difference "
              "from the record is taken for the step's alone, so the record's noise enters "
              "the systematic floor (4/3 of its own effect at ratio 0.5); the companion is "
              "meant for a noise-free simulated record")
    hold = None
    if args.hold is not None:
        hold = tuple(h.strip() for h in args.hold.split(",") if h.strip())
    names = [n.strip() for n in args.parameters.split(",")]
    period = rec.period
    control = mechanism.control.control_period if mechanism.control is not None else None
    if control is not None and period > control * (1 + 1e-9):
        warn(f"warning: the record's sample period {period:g} s is longer than "
              f"the control period {control:g} s: its inputs are replayed held over each "
              "sample, which only approximates what drove the motion")
    if args.step is not None:
        from reduced_model.integrators import steps_per
        try:
            steps_per(period, args.step, outer_name="the record's sample period",
                      inner_name="--step")
        except ValueError as exc:
            raise CLIError("--step", str(exc)) from None
    # The run directory before the fit (an unwritable place is refused now, not after
    # it), removed again if the fit refuses its data.
    existed = args.out is not None and Path(args.out).exists()
    out = study_dir(args, "fit")
    try:
        res = fit(mechanism, params, rec, names, model=args.model, step=args.step,
                  noise=noise, hold=hold, max_iterations=args.max_iterations,
                  progress=progress, companion=companion)
    except FitError as exc:
        if not existed:
            out.rmdir()
        raise CLIError(exc.argument, str(exc)) from None
    doc = res.as_json()
    for c in res.correlated_residuals:
        warn(f"warning: the residuals of {c} are not white (lag-one "
              f"autocorrelation {res.autocorrelation[c]:.2f}): the record differs from the "
              "model by more than independent noise; its standard errors count it as "
              f"{res.effective_samples[c]:.3g} effective samples of {res.samples}"
              + ("" if companion is not None else
                 ", and a bias the residuals cannot show (a simulated record's step "
                 "error) is not in them: give --richardson FILE"))
    for c in res.overstated_floor:
        warn(f"warning: --richardson: its estimate of the record's error in "
              f"{c} is {res.systematic['residual_ratio'][c]:.3g} times the residual the fit "
              "leaves (equal for a right estimate): the companion is not in its "
              "integrator's asymptotic range, and the systematic floor overstates (a "
              "companion at a finer step does not)")
    tmp, finish = staging(out, "--out")
    doc["run_dir"] = str(out)
    write_fit(res, tmp, doc)
    finish()
    return res, rec, doc, out


# ----------------------------------------------------------------------------- tune
#: What tune runs with, whatever is given: the sweep options it does not search.
TUNE_FIXED = {"plant": None, "integrator": None, "dt": None, "reduced_step": None,
              "levels": 2, "workers": 1, "chunk_size": 0, "ics": None, "params": None,
              "preset": None}


def tune_integrators(text: str) -> tuple[str, ...]:
    """The integrators `--integrators` names (CLIError for one tune does not search)."""
    from ..studies.tune import INTEGRATORS
    names = tuple(t.strip().lower() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in INTEGRATORS]
    if bad or not names:
        raise CLIError("--integrators", f"{text!r}: choose from {', '.join(INTEGRATORS)}")
    return names


def tune_target(args) -> Path:
    """Where the tuned file goes: --write, or FILE.tuned.xml beside FILE."""
    src = Path(args.mjcf)
    target = Path(args.write) if args.write else src.with_name(src.stem + ".tuned.xml")
    if target.resolve() == src.resolve():
        raise CLIError("--write", f"{str(target)!r}: is the file being tuned; name another")
    if target.is_dir() or not target.parent.is_dir():
        raise CLIError("--write", f"{str(target)!r}: not a file in an existing directory")
    return target


def tune_import_options(given: dict) -> dict:
    """The file's import options as tune re-imports the tuned file with, from their
    command-line texts (``key``, ``independent``, ``ctrl``, ``region``; None or absent:
    not given)."""
    from .reading import parse_assignments
    out = {}
    if given.get("key"):
        out["key"] = given["key"]
    if given.get("independent"):
        out["independent"] = tuple(t.strip() for t in given["independent"].split(",")
                                   if t.strip())
    for name in ("ctrl", "region"):
        if given.get(name):
            out[name] = parse_assignments(given[name], f"--{name}", None, sign=True)
    if given.get("rank_tol"):
        out["rank_tol"] = float(given["rank_tol"])
    return out


def tune_run(args, mechanism, *, import_options: dict, warn=None, progress=None) -> tuple:
    """`harness tune`: the search (:func:`harness.studies.tune.tune`), its files (tune.md,
    tune.png, tune.json) in its directory and the tuned MJCF; (result, doc, directory).
    `import_options` are the file's import options as the tuned file is re-imported
    with (``key``, ``independent``, ``ctrl``, ``region``); bad input raises before
    anything is written, and leaves no directory behind."""
    from ..outputs.tune_files import write_tune
    from ..plant import mujoco_log
    from ..studies.tune import tune
    from . import reading
    from .runtime import study_dir
    for key, value in TUNE_FIXED.items():
        if not hasattr(args, key):
            setattr(args, key, value)
    if not getattr(args, "mjcf", None):
        raise CLIError("--mjcf", "`harness tune` tunes an MJCF of your own: give --mjcf FILE.xml")
    integrators = tune_integrators(args.integrators)
    if not math.isfinite(args.loop_tolerance):
        raise CLIError("--loop-tolerance", f"{args.loop_tolerance}: must be finite")
    target = tune_target(args)
    config = reading.sweep_config(args, mechanism, models=("mujoco", "mujoco_file",
                                                           "redundant"))
    if warn is not None:
        for warning in config.warnings():
            warn(f"warning: {warning}")
    existed = args.out is not None and Path(args.out).exists()
    made = [p for p in (Path(args.out) if args.out else Path("logs/x")).parents
            if not p.exists()]
    out = study_dir(args, "tune")
    try:
        # MuJoCo's warnings (the unstable candidates') go to the report's MUJOCO_LOG.TXT,
        # not the terminal: the report names every unstable setting itself.
        with mujoco_log(out / "MUJOCO_LOG.TXT"):
            import mujoco
            log = mujoco.MjLogConfig.get()
            log.logto_console = False           # mujoco_log restores it afterwards
            log.set()
            res = tune(config, import_options=import_options,
                       loop_tolerance=args.loop_tolerance, write=target,
                       integrators=integrators, revalidate=not args.no_revalidate,
                       progress=progress)
    except BaseException:
        # Bad input found by the study (an equality the text does not hold): nothing
        # left behind, not even the report directory made for it.
        for d in ([] if existed else [out]) + made:
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        raise
    doc = res.as_dict()
    doc["run_dir"] = str(out)
    write_tune(res, out, doc)
    return res, doc, out


def tune_exit_code(res) -> int:
    """1 when no searched setting meets the tolerance, or the tuned file does not when
    re-validated; else 0."""
    if res.chosen is None:
        return 1
    return 1 if res.revalidation is not None and not res.revalidation["meets"] else 0
