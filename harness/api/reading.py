"""The subcommands' options read into the harness's typed values, for the command line
and the Python API alike: the parameters, the design's set point and weights, the MuJoCo
setup, the sensors, a sweep's :class:`~harness.pipeline.config.SweepConfig`.

Each reader takes a namespace of the options (the CLI's argparse namespace, or the one
:mod:`harness.api` builds from keyword arguments: the same attribute names and defaults)
and raises :class:`~harness.api.arguments.CLIError` naming the flag at fault, or lets an
:class:`~reduced_model.errors.ArgumentError` from below through (its argument is turned
into the flag by :func:`~harness.api.arguments.blamed`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import parameters, sweep
from ..control import control_period_of
from ..equilibrium import resolved_setpoint
from ..mechanisms.base import Mechanism
from ..pipeline.config import check_delay
from ..tolerance import parse_tolerance
from .arguments import MJCF_COMMANDS, CLIError

__all__ = ["load_params", "params_label", "design_choice", "run_design", "plant_choice",
           "sensor_model_from", "sweep_config", "require", "DesignChoice", "parse_assignments",
           "mechanism_of_file", "import_plugins", "resolve_mechanism"]

def require(mechanism: Mechanism, what: str, command: str) -> None:
    """One line, exit 2, when `mechanism` cannot support `command`: it needs `what`
    ("control": a designed controller; "mujoco": an MJCF; "audit": a paper audit)."""
    if what == "control" and mechanism.control is None:
        why = ("its controller is a law of its own, with no design to study"
               if mechanism.controller is not None else "it has no controller to study")
        raise CLIError("--mechanism", f"{mechanism.name!r}: `harness {command}` needs a "
                                      f"controller designed by the paper's method, and {why} "
                                      "(its declaration has no ControlSpec)")
    if what == "mujoco" and not mechanism.has_mujoco:
        raise CLIError("--mechanism", f"{mechanism.name!r} has no MuJoCo model for "
                                      f"`harness {command}`")
    if what == "audit" and mechanism.model.audit is None:
        raise CLIError("--mechanism", f"{mechanism.name!r} has no paper audit (the "
                                      "Ball-and-Beam's is the paper's own example)")




def load_params(args, mechanism: Mechanism):
    if getattr(args, "params", None):
        return parameters.load(mechanism, args.params)
    return mechanism.preset(getattr(args, "preset", None))


def params_label(args, mechanism: Mechanism) -> str:
    return args.params or (args.preset or mechanism.model.default_preset)


@dataclass(frozen=True)
class DesignChoice:
    """The set point and weights of a design as the command line gives them."""

    setpoint: dict
    q: tuple | None
    r: tuple | None


def _numbers(text: str, argument: str, what: str) -> tuple:
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        raise CLIError(argument, f"{text!r}: {what} expected") from None
    return values


def design_choice(args, mechanism: Mechanism) -> DesignChoice:
    """The set point from its options, the weights from --q/--r, else the parameter
    file's [lqr] table, else Bryson's rule."""
    spec = mechanism.control
    setpoint = {}
    for opt in spec.options:
        text = getattr(args, opt.name, None)
        if text is None:
            continue
        try:
            setpoint[opt.name] = opt.value(text)
        except ValueError as exc:
            raise CLIError(opt.flag, f"{text!r}: {exc}") from None
    table = parameters.lqr_table(args.params) if getattr(args, "params", None) else {}
    q, r = table.get("q"), table.get("r")
    q_arg = "--params" if "q" in table else None
    r_arg = "--params" if "r" in table else None
    if getattr(args, "q", None) is not None:
        q, q_arg = _numbers(args.q, "--q", "comma-separated numbers"), "--q"
    if getattr(args, "r", None) is not None:
        r, r_arg = _numbers(args.r, "--r", "a number > 0 (or one per input)"), "--r"
    nc = len(mechanism.controlled_names)
    try:
        q = None if q is None else tuple(float(v) for v in np.atleast_1d(q))
        r = None if r is None else tuple(float(v) for v in np.atleast_1d(r))
    except (TypeError, ValueError):
        raise CLIError(q_arg or r_arg or "--params",
                       f"[lqr] q={q!r}, r={r!r}: q must be numbers and r a number") from None
    if q is not None:
        qa = np.asarray(q)
        if qa.shape != (nc,) or not np.all(np.isfinite(qa)) or np.any(qa < 0) or not np.any(qa > 0):
            raise CLIError(q_arg, f"{list(q)}: {nc} finite weights >= 0, not all zero, expected "
                                  "(one per controlled state)")
    if r is not None:
        ra = np.asarray(r)
        if ra.size not in (1, len(mechanism.inputs)) or not np.all(np.isfinite(ra) & (ra > 0)):
            raise CLIError(r_arg, f"{r[0] if len(r) == 1 else list(r)!r}: must be a finite "
                                  f"number > 0 (or {len(mechanism.inputs)} of them)")
    return DesignChoice(setpoint, q, r)


def run_design(mechanism: Mechanism, params, choice: DesignChoice,
               control_period: float | None = None):
    """The mechanism's design for the CLI; a failure blames what it names (no
    equilibrium: the set point or the parameters; an LQR that cannot be solved or does
    not stabilize: the weights or the parameters)."""
    from ..control import design
    return design(mechanism, params, choice.setpoint, choice.q, choice.r, control_period)


def plant_choice(args, mechanism: Mechanism, params):
    """The PlantSetup from --plant/--integrator, and the integrator, dt and reduced step.
    ``--integrator`` alone picks the setup of that integrator; otherwise the last setup
    whose drive accepts it (the legacy setups come last: `--integrator implicitfast`
    meant the dcmotor)."""
    from ..drives import DRIVE_INTEGRATORS
    plants = mechanism.plant_setups
    integrator = args.integrator.lower() if getattr(args, "integrator", None) else None
    name = args.plant
    if name is None:
        exact = [p for p in plants.values() if p.integrator == integrator]
        if integrator is None:
            name = mechanism.default_plant.name
        elif exact:
            name = exact[0].name
        else:
            ok = [p for p in plants.values()
                  if p.drive is None or integrator in DRIVE_INTEGRATORS.get(p.drive, ())]
            name = (ok[-1] if ok else mechanism.default_plant).name
    setup = plants[name]
    integrator = integrator or setup.integrator
    dt = getattr(args, "dt", None) or setup.dt
    return setup, integrator, dt, getattr(args, "reduced_step", None) or setup.reduced_step


def parse_assignments(text: str | None, argument: str, allowed, *, encoder: bool = False,
                      angles=(), positive: bool = False, sign: bool = False,
                      names: str = "") -> dict:
    """'NAME=VALUE,..' with NAME in `allowed` (None: any name, for the caller to check;
    `names` then says what a NAME is), VALUE a finite number >= 0 (> 0 with `positive`,
    any sign with `sign`); with `encoder`, VALUE may be N/rev for the `angles` (a step of
    2 pi / N)."""
    bound = "" if sign else "> 0" if positive else ">= 0"
    out = {}
    if text is None:
        return out
    allowed = None if allowed is None else list(allowed)
    for part in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = part.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or (allowed is not None and name not in allowed):
            raise CLIError(argument, f"{part!r}: expected NAME=VALUE"
                                     + (f" with NAME {names}" if allowed is None and names
                                        else "" if allowed is None else
                                        f" with NAME in {', '.join(allowed) or '(none)'}"))
        if name in out:
            raise CLIError(argument, f"{part!r}: {name} given twice")
        if encoder and value.endswith("/rev"):
            if name not in angles:
                raise CLIError(argument, f"{part!r}: N/rev (an encoder) applies to the angles "
                                         f"{', '.join(angles)} only; give {name}'s step in its "
                                         "unit")
            try:
                counts = float(value[:-4])
            except ValueError:
                counts = math.nan
            if not (math.isfinite(counts) and counts >= 1 and counts == int(counts)):
                raise CLIError(argument, f"{part!r}: N/rev needs an integer N >= 1 counts per "
                                         "revolution")
            out[name] = 2 * math.pi / counts
            continue
        try:
            number = float(value)
        except ValueError:
            raise CLIError(argument, f"{part!r}: {value!r} is not a number {bound}".rstrip()
                                     + (" (or N/rev for an angle)" if encoder else "")) from None
        if not (math.isfinite(number) and (sign or (number > 0 if positive else number >= 0))):
            raise CLIError(argument, f"{part!r}: must be a finite number {bound}".rstrip())
        out[name] = number
    return out


def sensor_model_from(args, mechanism: Mechanism, control_period: float, duration: float):
    """The SensorModel of the output-feedback options, or None with --feedback state
    (which rejects the sensor options, so that nothing given is silently ignored)."""
    from reduced_model.estimation import SensorModel
    if not hasattr(args, "feedback"):
        return None
    given = [name for name, value in (("--sensors", args.sensors), ("--noise", args.noise),
                                       ("--quantization", args.quantization))
             if value is not None] + (["--delay"] if args.delay else [])
    if args.observer is not None:
        given.append("--observer")
    if args.feedback == "state":
        if given:
            raise CLIError(given[0], "applies to --feedback observer only (the default "
                                     "--feedback state reads the full state)")
        return None
    spec = mechanism.control
    names = [v.name for v in mechanism.state_table]
    text = ",".join(spec.sensors) if args.sensors is None else args.sensors
    sensors = tuple(s.strip() for s in text.split(",") if s.strip())
    unknown = [s for s in sensors if s not in names]
    if not sensors or unknown or len(set(sensors)) != len(sensors):
        raise CLIError("--sensors", f"{args.sensors!r}: distinct names from {', '.join(names)}")
    angles = [v.name for v in mechanism.coordinates if v.unit == "rad"]
    noise = parse_assignments(args.noise, "--noise", sensors)
    quant = parse_assignments(args.quantization, "--quantization", sensors, encoder=True,
                              angles=angles)
    if args.noise is None:
        noise = {k: v for k, v in spec.sensor_noise.items() if k in sensors}
    if args.quantization is None:
        quant = {k: v for k, v in spec.sensor_quantization.items() if k in sensors}
    if args.seed < 0:
        raise CLIError("--seed", f"{args.seed}: must be >= 0")
    return SensorModel(sensors, noise=noise, quantization=quant,
                       delay=check_delay(args.delay, control_period, duration), seed=args.seed)


def sweep_config(args, mechanism: Mechanism, *, models: tuple | None = None, **overrides):
    """A SweepConfig from the sweep options: its own rules checked as it is built, then
    what builds the MuJoCo model, the design and the cases (``preflight``), before
    anything runs or is written."""
    from ..perturb import Perturbation, parse_perturbation
    from ..pipeline.config import SweepConfig
    from .runtime import worker_count
    require(mechanism, "mujoco", args.command)
    params = load_params(args, mechanism)
    perturb = Perturbation()
    if getattr(args, "perturb", None) is not None:
        perturb = parse_perturbation(args.perturb, params)
    setup, integrator, dt, reduced_step = plant_choice(args, mechanism, params)
    if args.ics and args.cases is not None:
        raise CLIError("--cases", f"{args.cases}: --ics gives the cases (one per row); "
                                  "drop --cases")
    if not 0 <= args.workers <= 256:
        raise CLIError("--workers", f"{args.workers}: must lie in 0..256")
    scheduler = getattr(args, "scheduler", None)
    if scheduler and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise CLIError("--scheduler", f"{scheduler!r}: expected tcp://HOST:PORT")
    if models is None and getattr(args, "models", None) is not None:
        models = tuple(m.strip() for m in args.models.split(",") if m.strip())
    duration = args.duration or mechanism.defaults.duration
    sample = args.sample or mechanism.defaults.sample_period
    choice = design_choice(args, mechanism) if mechanism.control is not None else None
    control_period = control_period_of(mechanism, params, getattr(args, "control_period", None))
    sensor_model = sensor_model_from(args, mechanism, control_period or sample, duration)
    ics = None
    if args.ics:
        try:
            ics = sweep.read_ics(args.ics, mechanism)
        except ValueError as exc:
            raise CLIError("--ics", str(exc)) from None
    n_cases = (len(ics) if ics is not None else
               mechanism.defaults.cases if args.cases is None else args.cases)
    workers = worker_count(args, n_cases)
    verdict_rules = {}
    if getattr(args, "tolerance_spec", None) is not None:
        units = {v: mechanism.variable(v).unit for v in mechanism.defaults.compared}
        verdict_rules["tolerance"] = parse_tolerance(args.tolerance_spec, units)
    if getattr(args, "gate", None) is not None:
        verdict_rules["gate"] = tuple(g.strip() for g in args.gate.split(",") if g.strip())
    if getattr(args, "assemble", False):
        verdict_rules["assemble"] = True
    config = SweepConfig(
        mechanism=mechanism, params=params, params_label=params_label(args, mechanism),
        setpoint=({} if choice is None else
                  dict(resolved_setpoint(mechanism, params, choice.setpoint))),
        q=None if choice is None else choice.q, r=None if choice is None else choice.r,
        cases=n_cases, sampler=args.sampler, seed=args.seed, ics=ics, ics_label=args.ics,
        duration=duration, dt=dt, levels=args.levels, control_period=control_period,
        sample_period=sample, reduced_step=reduced_step, models=models, plant=setup.name,
        integrator=integrator, perturb=perturb,
        feedback=getattr(args, "feedback", "state"), sensor_model=sensor_model,
        observer=getattr(args, "observer", None) or "kalman",
        nthread=1 if workers > 1 or scheduler else 0,
        chunk_size=args.chunk_size or max(1, min(128, -(-n_cases // workers))),
        keep_all=getattr(args, "log_cases", "") == "all", **verdict_rules, **overrides)
    return config.preflight()


def mechanism_of_file(options: dict[str, str]):
    """The mechanism of the import's `options` (:func:`mjcf_options`), registered."""
    from ..mechanisms import register
    from ..mechanisms.from_mjcf import mjcf_mechanism
    independent = None
    if options.get("independent"):
        independent = tuple(t.strip() for t in options["independent"].split(",") if t.strip())
    rank_tol = None
    if options.get("rank_tol") is not None:
        try:
            rank_tol = float(options["rank_tol"])
        except ValueError:
            raise CLIError("--rank-tol", f"{options['rank_tol']!r}: a number in (0, 1) "
                           "expected") from None
    mechanism = mjcf_mechanism(
        options["mjcf"], key=options.get("key"), independent=independent, rank_tol=rank_tol,
        ctrl=parse_assignments(options.get("ctrl"), "--ctrl", None, sign=True,
                               names="an actuator of the file"),
        region=parse_assignments(options.get("region"), "--region", None, sign=True,
                                 names="an independent coordinate (a joint) or its rate "
                                       "(JOINT_dot)"))
    return register(mechanism)


def import_plugins(modules) -> None:
    """Import each ``--plugin`` module (it registers more mechanisms), then the entry
    points' declarations; a module that cannot be imported, or raises anything on import,
    is a :class:`CLIError` in one line naming ``--plugin``."""
    import importlib

    from reduced_model.errors import ArgumentError

    from ..mechanisms import mechanism_names
    for module in modules or ():
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise CLIError("--plugin", f"{module!r}: cannot import ({exc})") from None
        except ArgumentError as exc:
            raise CLIError("--plugin", f"{module!r}: {exc}") from None
        except Exception as exc:       # the module's own error, in one line
            raise CLIError("--plugin", f"{module!r}: {type(exc).__name__}: "
                                       f"{' '.join(str(exc).split())}") from None
    mechanism_names()                  # the entry points' declarations, loaded here


def resolve_mechanism(command: str, name, imported: dict[str, str]):
    """The mechanism `command` runs, for the command line and the API alike: `name` (a
    registered mechanism's, None for the default, or a Mechanism declaration itself) or
    the MJCF import's options `imported` (``{"mjcf": FILE, "key": .., "ctrl": "NAME=V,.."}``,
    as text; empty without ``--mjcf``). Bad input is a :class:`CLIError` naming the flag
    at fault: an import option without ``--mjcf``, both ``--mjcf`` and ``--mechanism``, an
    MJCF for a subcommand that takes none, or what the import or the mechanism refuses."""
    from reduced_model.errors import ArgumentError

    from ..mechanisms import DEFAULT_MECHANISM, get_mechanism
    try:
        if imported:
            if "mjcf" not in imported:
                raise CLIError(f"--{next(iter(imported))}", "needs --mjcf FILE.xml")
            if name is not None:
                raise CLIError("--mjcf", "give either --mjcf or --mechanism")
            if command not in MJCF_COMMANDS:
                raise CLIError("--mjcf", f"`harness {command}` does not take an MJCF of your "
                                         f"own (these do: {', '.join(MJCF_COMMANDS)})")
            return mechanism_of_file(imported)
        if name is not None and not isinstance(name, str):
            return name                 # a Mechanism declaration passed as it is
        return get_mechanism(name or DEFAULT_MECHANISM)
    except CLIError:
        raise
    except ArgumentError as exc:
        # The import's own options, or the mechanism (a declaration or file at fault).
        flag = (f"--{exc.argument.replace('_', '-')}" if imported and exc.argument in imported
                else "--mjcf" if imported else "--mechanism")
        raise CLIError(flag, " ".join(str(exc).split())) from None
