"""The generic `harness` subcommands, for every mechanism without a command line of
its own (open loop, or under the mechanism's control law).

``harness SUBCOMMAND --mechanism NAME ...``: `params`, `simulate`, `validate`,
`view` and `mechanisms` work for every registered mechanism through
:mod:`harness.mechanisms`; the Ball-and-Beam's own studies (design, audit, sensors,
power, roa, bench: :data:`CLOSED_LOOP_ONLY`) say that they are its own.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np

from reduced_model.params import ParameterError

from . import parameters
from .mechanisms import Mechanism, get_mechanism, mechanism_names
from .options import CLIError, positive_float, run_command

__all__ = ["main", "list_mechanisms", "CLOSED_LOOP_ONLY"]

CLOSED_LOOP_ONLY = ("design", "audit", "sensors", "power", "roa", "bench")


def list_mechanisms(as_json: bool) -> int:
    rows = []
    for name in mechanism_names():
        m = get_mechanism(name)
        rows.append({"name": m.name, "title": m.title, "coordinates": [c.name for c in
                                                                        m.coordinates],
                     "presets": sorted(m.presets), "default_preset": m.default_preset,
                     "closed_loop": m.controller is not None,
                     "mjcf": m.build_model is not None,
                     "actuator_states": [a.name for a in m.actuator_states],
                     # A mechanism with its own command line runs its own pipeline.
                     "pipeline": "generic" if m.commands is None else m.name})
    if as_json:
        json.dump({"mechanisms": rows}, sys.stdout)
        sys.stdout.write("\n")
    else:
        for r in rows:
            print(f"{r['name']:<10} {r['title']}")
            print(f"{'':<10} coordinates: {', '.join(r['coordinates'])}; presets: "
                  f"{', '.join(r['presets'])}")
    return 0


def _parser(mechanism: Mechanism):
    from .options import Parser
    parser = Parser(prog="harness", description=f"{mechanism.title}: MuJoCo against the "
                                                 "engine's reduced models, "
                                                 + ("open loop." if mechanism.controller is None
                                                    else "under its control law."))
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("--mechanism", required=True, metavar="NAME",
                       help=f"the mechanism ({mechanism.name}; see `harness mechanisms`)")
        p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                       help="import MODULE first (it registers more mechanisms)")
        g = p.add_mutually_exclusive_group()
        g.add_argument("--preset", metavar="NAME",
                       help=f"named parameter set ({', '.join(sorted(mechanism.presets))}; "
                            f"default {mechanism.default_preset})")
        g.add_argument("--params", metavar="FILE.toml", help="parameter file (TOML)")

    p = sub.add_parser("params", help="print a parameter set")
    common(p)
    p.add_argument("--toml", action="store_true", help="print as TOML, ready to edit and feed back")

    p = sub.add_parser("simulate", help="one run of one model (open loop, or under the "
                       "mechanism's control law)")
    common(p)
    p.add_argument("--model", choices=("redundant", "multipliers", "mujoco"),
                   default="redundant", help="which model (redundant)")
    p.add_argument("--ic", metavar="NAME=V,..", action="append",
                   help="independent coordinates/rates (and actuator states) to change from "
                        "the nominal state ("
                        + ", ".join([v.name for v in mechanism.coordinates + mechanism.rates
                                     if v.independent]
                                    + [v.name for v in mechanism.actuator_states])
                        + "); the rest from the constraints")
    p.add_argument("--duration", type=positive_float("--duration"), default=None, metavar="S",
                   help=f"simulated time, s ({mechanism.duration:g})")
    p.add_argument("--sample", type=positive_float("--sample"), default=None, metavar="S",
                   help=f"output sample period, s ({mechanism.sample_period:g})")
    p.add_argument("--step", type=positive_float("--step"), default=None, metavar="S",
                   help=f"integration step: reduced RK4 ({mechanism.reduced_step:g}) or "
                        f"MuJoCo ({mechanism.dt:g})")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")

    p = sub.add_parser("validate", help="MuJoCo against the reduced models over a region")
    common(p)
    p.add_argument("--cases", type=int, default=32, metavar="N", help="number of cases (32)")
    p.add_argument("--sampler", choices=("grid", "sobol", "lhs", "random"), default="sobol",
                   help="sampling of the region of initial states (sobol, scrambled)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the sampler (0)")
    p.add_argument("--duration", type=positive_float("--duration"), default=None, metavar="S",
                   help=f"simulated time per case, s ({mechanism.duration:g})")
    p.add_argument("--sample", type=positive_float("--sample"), default=None, metavar="S",
                   help=f"comparison sample period, s ({mechanism.sample_period:g})")
    p.add_argument("--dt", type=positive_float("--dt"), default=None, metavar="S",
                   help=f"MuJoCo's coarse timestep ({mechanism.dt:g})")
    p.add_argument("--levels", type=int, default=2, metavar="K",
                   help="MuJoCo timestep levels dt, dt/2, ... (2)")
    p.add_argument("--reduced-step", type=positive_float("--reduced-step"), default=None,
                   metavar="S",
                   help=f"reduced models' coarse RK4 step ({mechanism.reduced_step:g})")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes (1: this process, MuJoCo's batch on every core; "
                        "0: one per core); the results do not depend on it")
    p.add_argument("--chunk-size", type=int, default=0, metavar="N",
                   help="cases per task on the workers (default: an equal share each)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the chunks on a Dask cluster (needs the 'distributed' extra)")
    p.add_argument("--out", metavar="DIR", help="run directory (default logs/<mechanism>-<time>)")
    p.add_argument("--no-logs", action="store_true",
                   help="write no run.mcap / run.rrd (the kept cases' trajectories, poses from "
                        "MuJoCo's kinematics)")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p = sub.add_parser("mechanisms", help="list the mechanisms")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")
    p.add_argument("--mechanism", metavar="NAME", help="ignored: every mechanism is listed")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first (it registers more mechanisms)")
    from . import view
    view.add_parser(sub)
    viewer = sub.choices["view"]
    viewer.add_argument("--mechanism", required=True, metavar="NAME",
                        help=f"the mechanism ({mechanism.name}; see `harness mechanisms`)")
    viewer.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                        help="import MODULE first (it registers more mechanisms)")
    return parser


def _params(mechanism, args):
    try:
        if args.params:
            return parameters.load(mechanism, args.params), args.params
        return mechanism.preset(args.preset), args.preset or mechanism.default_preset
    except ParameterError as exc:
        raise CLIError("--params" if args.params else "--preset", str(exc)) from None


def _parse_ic(mechanism, text):
    allowed = {v.name: v for v in mechanism.coordinates + mechanism.rates if v.independent}
    allowed.update({v.name: v for v in mechanism.actuator_states})
    out = {}
    items = [i for t in (text or []) for i in t.split(",")]     # --ic may repeat
    for item in items:
        if not item.strip():
            raise CLIError("--ic", f"{','.join(text)!r}: an empty item; expected NAME=VALUE,..")
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in allowed:
            raise CLIError("--ic", f"{item!r}: expected NAME=VALUE with NAME one of "
                                   f"{', '.join(allowed)}")
        if name in out:
            raise CLIError("--ic", f"{item!r}: {name} is given twice")
        try:
            out[name] = float(value)
        except ValueError:
            raise CLIError("--ic", f"{item!r}: {value!r} is not a number") from None
        if not np.isfinite(out[name]):
            raise CLIError("--ic", f"{item!r}: must be finite")
    return out


def _cmd_params(mechanism, args) -> int:
    params, label = _params(mechanism, args)
    if args.toml:
        sys.stdout.write(parameters.to_toml(
            mechanism, params, preset=None if args.params else label))
        return 0
    print(f"mechanism: {mechanism.name}; parameter set: {label}")
    if not args.params:
        print(f"provenance: {mechanism.provenance.get(label, '')}")
    for name, unit, doc in mechanism.field_table():
        print(f"  {name:<8} {getattr(params, name):<14.6g} {unit:<8} {doc}")
    return 0


def _steps(name, duration, sample, step, step_name="--step"):
    """--duration a multiple of --sample, and that of the step (`step_name` describes it:
    the flag first, the one an error names)."""
    from reduced_model.integrators import steps_per
    flag = step_name.split()[0]
    for outer, oname, inner, iname, blame in (
            (duration, "--duration", sample, "--sample", "--duration"),
            (sample, "--sample", step, step_name, flag)):
        try:
            steps_per(outer, inner, outer_name=oname, inner_name=iname)
        except ValueError as exc:
            raise CLIError(blame, str(exc)) from None
    if duration / step > 5e7:
        raise CLIError("--duration", f"{duration!r} s at step {step!r} s is "
                                     f"{duration / step:.3g} steps; at most 5e7")


def _control_steps(mechanism, params, sample, steps) -> None:
    """Under the mechanism's control law: the sample period a multiple of its control
    period, and that a multiple of every (step, flag) in `steps`."""
    from reduced_model.integrators import steps_per

    from . import runs as mr
    try:
        law = mr.control_law(mechanism, params)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise CLIError("--params", f"{mechanism.name}: the controller design failed for this "
                                   f"parameter set: {exc}") from None
    if law is None:
        return
    checks = [(sample, "--sample", law.control_period, "the control period", "--sample")]
    checks += [(law.control_period, "the control period", step, flag, flag)
               for step, flag in steps]
    for outer, oname, inner, iname, flag in checks:
        try:
            steps_per(outer, inner, outer_name=oname, inner_name=iname)
        except ValueError as exc:
            raise CLIError(flag, str(exc)) from None


def _check_mujoco(mechanism, params, dt) -> None:
    """MuJoCo compiles the model with these parameters (a negative mass does not)."""
    try:
        mechanism.build_model(params, dt, mechanism.mujoco_integrator)
    except ValueError as exc:
        raise CLIError("--params", f"MuJoCo refuses this parameter set: "
                                   f"{' '.join(str(exc).split())}") from None


def _cmd_simulate(mechanism, args) -> int:
    from . import runs as mr
    params, _ = _params(mechanism, args)
    duration = args.duration or mechanism.duration
    sample = args.sample or mechanism.sample_period
    step = args.step or (mechanism.dt if args.model == "mujoco" else mechanism.reduced_step)
    if sample > duration:
        raise CLIError("--sample", f"{sample!r}: must not exceed --duration={duration!r}")
    _control_steps(mechanism, params, sample, [(step, "--step")])
    _steps(mechanism.name, duration, sample, step)
    if args.model != "mujoco":
        try:
            mr.check_reduced_step(mechanism, params, step)
        except ValueError as exc:
            raise CLIError("--step", str(exc)) from None
    ic = _parse_ic(mechanism, args.ic)
    q0, v0, x0 = mechanism.nominal_state(params)
    n = mechanism.n_independent
    qi, vi, xi = q0[:n].copy(), v0[:n].copy(), x0.copy()
    for k in range(n):
        qi[k] = ic.get(mechanism.coordinates[k].name, qi[k])
        vi[k] = ic.get(mechanism.rates[k].name, vi[k])
    for k, var in enumerate(mechanism.actuator_states):
        xi[k] = ic.get(var.name, xi[k])
    try:
        z0 = mr.assemble(mechanism, params, qi[None], vi[None], actuators=xi[None])
    except mr.StateError as exc:
        raise CLIError("--ic", str(exc)) from None
    except ValueError as exc:           # e.g. a singular constraint Jacobian (l = 0)
        raise CLIError("--params", f"the initial state cannot be assembled with this "
                                   f"parameter set: {exc}") from None
    if args.model == "mujoco":
        _check_mujoco(mechanism, params, step)
        tr = mr.simulate_mujoco(mechanism, params, z0, duration=duration, sample_period=sample,
                                dt=step)
    else:
        tr = mr.simulate_reduced(mechanism, args.model, params, z0, duration=duration,
                                 sample_period=sample, step=step)
    if args.json:
        out = {"mechanism": mechanism.name, "model": args.model, "step": step,
               "params": params.as_dict(), "t": tr.t.tolist()}
        for k, name in enumerate(mechanism.state_names):
            out[name] = tr.z[0, :, k].tolist()
        out["residual"] = tr.residual[0].tolist()
        out["failure"] = str(tr.failure[0])
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0
    names = [c.name for c in mechanism.coordinates]
    print(f"mechanism: {mechanism.name}  model: {args.model}  step: {step:g} s"
          + (f"  failure: {tr.failure[0]}" if tr.failure[0] else ""))
    print(f"{'t [s]':>10} " + " ".join(f"{n:>12}" for n in names) + f" {'|F(q)|':>10}")
    every = max(1, len(tr.t) // 40)
    for k in range(0, len(tr.t), every):
        print(f"{tr.t[k]:10.5f} " + " ".join(f"{v:12.7f}" for v in tr.z[0, k, :len(names)])
              + f" {tr.residual[0, k]:10.2e}")
    return 0


#: What the generic validate may hold of trajectories: it keeps every case's finest run
#: and error estimate of every model, and a chunk's levels while it runs.
MAX_TRAJECTORY_BYTES = 8 * 2**30


def _check_memory(mechanism, config, workers: int) -> None:
    cols = len(mechanism.state_names) + 1                  # the states and |F(q)|
    per_case = (config.samples + 1) * cols * 8
    held = config.cases * per_case * 2 * len(config.models)
    chunk = min(config.chunk_size or config.cases, config.cases)
    running = min(workers, -(-config.cases // chunk)) * chunk * per_case * (
        config.levels + 2 * len(config.reduced_models))
    if held + running > MAX_TRAJECTORY_BYTES:
        raise CLIError("--cases", f"{config.cases} cases x {config.samples + 1} samples would "
                                  f"hold {(held + running) / 2**30:.1f} GiB of trajectories "
                                  f"(at most {MAX_TRAJECTORY_BYTES / 2**30:.0f} GiB; this "
                                  "pipeline keeps every case's): fewer --cases, a shorter "
                                  "--duration or a longer --sample")


def _cmd_validate(mechanism, args) -> int:
    from . import runs as mr
    from . import validate as mv
    from .console import Progress, make_pool, study_dir, worker_count
    params, label = _params(mechanism, args)
    if mechanism.build_model is None:
        raise CLIError("--mechanism", f"{mechanism.name!r} has no MuJoCo model to validate")
    if not 1 <= args.cases <= 100_000:
        raise CLIError("--cases", f"{args.cases!r}: must be in 1..100000")
    if not 2 <= args.levels <= 5:
        raise CLIError("--levels", f"{args.levels!r}: must be in 2..5")
    if args.workers < 0 or args.workers > 256:
        raise CLIError("--workers", f"{args.workers!r}: must be in 0..256 (0: one per core)")
    if args.chunk_size < 0:
        raise CLIError("--chunk-size",
                       f"{args.chunk_size!r}: must be >= 0 (0: an equal share per worker)")
    workers = worker_count(args)
    pooled = workers > 1 or bool(args.scheduler)
    chunk = args.chunk_size or (-(-args.cases // workers) if pooled else 0)
    config = mv.SweepConfig(mechanism=mechanism, params=params, params_label=label,
                               cases=args.cases, sampler=args.sampler, seed=args.seed,
                               duration=args.duration, sample_period=args.sample, dt=args.dt,
                               levels=args.levels, reduced_step=args.reduced_step,
                               chunk_size=chunk)
    if args.seed < 0:
        raise CLIError("--seed", f"{args.seed}: must be >= 0")
    _control_steps(mechanism, params, config.sample_period,
                   [(dt, "--dt") for dt in config.mujoco_timesteps]
                   + [(h, "--reduced-step") for h in (config.reduced_step,
                                                      config.reduced_step / 2)])
    finest = config.dt / 2 ** (config.levels - 1)
    _steps(mechanism.name, config.duration, config.sample_period, finest,
           f"--dt (its finest level, dt/2^{config.levels - 1})")
    _steps(mechanism.name, config.duration, config.sample_period, config.reduced_step / 2,
           "--reduced-step (its half step)")
    try:
        mr.check_reduced_step(mechanism, params, config.reduced_step)
    except ValueError as exc:
        raise CLIError("--reduced-step", str(exc)) from None
    _check_mujoco(mechanism, params, config.dt)
    try:       # a region that cannot be assembled fails now, before any file is written
        mv._initial_states(config, np.zeros((1, len(config.region))))
    except ValueError as exc:
        raise CLIError("--params" if args.params else "--mechanism", str(exc)) from None
    _check_memory(mechanism, config, workers if pooled else 1)
    pool = make_pool(args, config) if pooled else None
    try:
        out = study_dir(args, mechanism.name)
    except BaseException:
        if pool is not None:
            pool.shutdown()
        raise
    for warning in config.warnings():       # also in summary.json
        print(f"harness validate: warning: {warning}", file=sys.stderr)
    if pool is not None and pool.executor is not None:
        # One thread per worker process; inline, MuJoCo's batch keeps every core.
        config = dataclasses.replace(config, nthread=1)
    progress = Progress(sys.stderr)
    import signal

    def terminated(signum, frame):
        raise KeyboardInterrupt
    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        result = mv.run(config, reporter=progress, executor=pool.executor if pool else None)
    except KeyboardInterrupt:
        # The generic pipeline writes its files when the sweep ends: an interrupted run
        # leaves nothing, not an empty directory.
        if out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        print("harness validate: interrupted; nothing written (this mechanism's validate "
              "writes its files when the sweep ends)", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        progress.close()
        if pool is not None:
            pool.shutdown()
    from .outputs import write_run
    summ = write_run(result, out, logs=not args.no_logs)
    if args.json:
        json.dump(summ, sys.stdout)
        sys.stdout.write("\n")
    else:
        for key, entry in summ["pairs"].items():
            print(f"{key:<24} " + ", ".join(f"{k} {v}" for k, v in entry["verdicts"].items()))
        if "observed_order" in summ:
            o = summ["observed_order"]
            print(f"MuJoCo observed order {o['min']:.3g}..{o['max']:.3g} (nominal "
                  f"{o['nominal']:g})")
        print(f"run directory: {out}")
    return mv.exit_code(result)


def main(mechanism: Mechanism, argv: list[str]) -> int:
    command = next((a for a in argv if not a.startswith("-")), "")
    if command in CLOSED_LOOP_ONLY:
        print(f"harness {command}: error: argument --mechanism: {mechanism.name!r}: `harness "
              f"{command}` works on the Ball-and-Beam's own plant and design (mechanism "
              "ballbeam); other mechanisms have params, simulate, validate and view",
              file=sys.stderr)
        return 2
    feedback = [a.split("=")[0] for a in argv if a.split("=")[0] in (
        "--feedback", "--sensors", "--observer", "--noise", "--quantization", "--delay")]
    if command == "validate" and feedback:
        print(f"harness validate: error: argument {feedback[0]}: output feedback needs the "
              f"Ball-and-Beam's observer (mechanism ballbeam); {mechanism.name!r} runs "
              + ("open loop" if mechanism.controller is None else "its own state feedback"),
              file=sys.stderr)
        return 2
    parser = _parser(mechanism)
    args = parser.parse_args(argv)
    if args.command == "mechanisms":
        return run_command("mechanisms", list_mechanisms, args.json)
    from . import view
    handler = {"params": _cmd_params, "simulate": _cmd_simulate, "validate": _cmd_validate,
               "view": lambda mech, a: view.run(a)}[args.command]
    return run_command(args.command, handler, mechanism, args)
