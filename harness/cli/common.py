"""The option groups every subcommand shares, for any mechanism, and their reading.

The groups follow the mechanism: its model options (``--ball``), its design's set point
(``--r0``, ``--target``), its MuJoCo setups (``--plant``), its sensors. What the options
mean is checked where it is defined (a sweep's rules by
:class:`~harness.pipeline.config.SweepConfig`, a parameter file by the engine), before
anything is written; each error names the argument it blames, which
:func:`~harness.cli.options.flag_of` turns into the flag (one line, exit 2). What is the
command line's own (a list's syntax, the workers, a scheduler's address) is checked here.
The options' values are read by :mod:`harness.api.reading`, which the API shares.
"""

from __future__ import annotations

import sys


from .. import sweep
from ..mechanisms.base import Mechanism
from ..pipeline.config import GATES, MAX_DELAY, START_SHIFT_BOUND
from ..tolerance import DEFAULT_TOLERANCE
from .options import CLIError, positive_float  # noqa: F401  (common.CLIError)

__all__ = ["add_verdict_options", "add_parameter_options", "add_model_options",
           "add_design_options", "add_plant_options", "add_sweep_options",
           "add_feedback_options", "configured"]


def add_verdict_options(p, mechanism: Mechanism) -> None:
    """What a run is held to: the tolerance and the gated pairs (validate)."""
    defaults = ", ".join(f"{u} {t:g}" for u, t in DEFAULT_TOLERANCE.items())
    p.add_argument("--tolerance", dest="tolerance_spec", metavar="TOL|UNIT=TOL|NAME=TOL,..",
                   help="the largest discrepancy from the exact model you accept, per compared "
                        "variable in its unit: TOL for all, UNIT=TOL (rad=1e-3) or NAME=TOL, "
                        f"mixed (default per unit: {defaults}); reported for every pair, "
                        "and the pass rule of MuJoCo at a file's own settings")
    p.add_argument("--gate", metavar="LIST",
                   help="the pairs the exit code and --junit failures count: "
                        + "; ".join(f"{k}: {v}" for k, v in GATES.items())
                        + "; or pair keys such as mujoco~multipliers (default exact)")
    p.add_argument("--assemble", action="store_true",
                   help="run from the start the assembly closes even when it moves the "
                        f"reference ({'keyframe or qpos0' if mechanism.hints.source else 'the nominal state'}) "
                        f"by more than {START_SHIFT_BOUND:g} (rad or m)")


# ----------------------------------------------------------------------------- groups
def add_parameter_options(p, mechanism: Mechanism) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument("--preset", metavar="NAME",
                       help=f"named parameter set ({', '.join(sorted(mechanism.model.presets))}; "
                            f"default {mechanism.model.default_preset})")
    group.add_argument("--params", metavar="FILE.toml",
                       help="parameter file (TOML; `harness params --toml` prints one)")


def add_model_options(p, mechanism: Mechanism) -> None:
    for opt in mechanism.model.options:
        p.add_argument(opt.flag, dest=opt.name, choices=opt.choices, default=None,
                       metavar=opt.metavar, help=opt.help)


def add_design_options(p, mechanism: Mechanism) -> None:
    spec = mechanism.control
    if spec is None:
        return
    controlled = mechanism.controlled_names
    order = spec.state_order or tuple(v for v in mechanism.state_names if v in controlled)
    names = [n for n in order if n in controlled]
    for opt in spec.options:
        p.add_argument(opt.flag, dest=opt.name, default=None,
                       choices=opt.choices, metavar=opt.metavar, help=opt.help)
    p.add_argument("--q", metavar="Q1,..", default=None,
                   help="LQR state weights, one per controlled state ("
                        + ", ".join(names) + "); default Bryson's rule 1/tol^2 with tol "
                        + ", ".join(f"{spec.tolerances[n]:g}" for n in names))
    p.add_argument("--r", metavar="R[,..]", default=None,
                   help="LQR input weight(s), one per input (" + ", ".join(mechanism.inputs)
                        + "); default 1/tol^2 with tol "
                        + ", ".join(f"{spec.input_tolerances[n]:g}" for n in mechanism.inputs))


def add_plant_options(p, mechanism: Mechanism, *, reduced: bool = True) -> None:
    """--plant, --integrator, --dt[, --reduced-step]."""
    plants = mechanism.plant_setups
    default = mechanism.default_plant
    p.add_argument("--plant", choices=tuple(plants), default=None,
                   help="MuJoCo setup: " + "; ".join(f"{k}: {v.description} (dt {v.dt:g} s)"
                                                     for k, v in plants.items())
                        + f". Default {default.name}, or the setup of the --integrator given")
    p.add_argument("--integrator", default=None, metavar="NAME",
                   help="MuJoCo integrator within the plant (rk4, euler, implicitfast, "
                        "implicit, discrete)")
    p.add_argument("--dt", type=positive_float("--dt"), default=None, metavar="S",
                   help="MuJoCo timestep of the coarse level (the plant's: "
                        + ", ".join(f"{k} {v.dt:g}" for k, v in plants.items()) + ")")
    if reduced:
        p.add_argument("--reduced-step", type=positive_float("--reduced-step"), default=None,
                       metavar="S",
                       help="reduced models' coarse step (classical RK4; ETDRK4 where RK4 "
                            "would be stiff); they also run at half of it (the plant's: "
                            + ", ".join(f"{k} {v.reduced_step:g}" for k, v in plants.items())
                            + ")")


def add_sweep_options(p, mechanism: Mechanism) -> None:
    """The options that define a sweep (validate, power, bench share them)."""
    add_parameter_options(p, mechanism)
    add_model_options(p, mechanism)
    add_design_options(p, mechanism)
    p.add_argument("--cases", type=int, default=None, metavar="N",
                   help=f"number of cases ({mechanism.defaults.cases}; not with --ics)")
    p.add_argument("--sampler", choices=sweep.SAMPLERS, default="sobol",
                   help="sampling of the region of initial states (sobol, scrambled)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the sampler (0); with --feedback observer also of the sensor "
                        "noise (one stream per case)")
    p.add_argument("--ics", metavar="FILE.csv",
                   help="cases from a CSV with columns " + ",".join(mechanism.independent_names)
                        + " (absolute values; the independent coordinates required)")
    p.add_argument("--duration", type=positive_float("--duration"), default=None, metavar="S",
                   help=f"simulated time per case, s ({mechanism.defaults.duration:g})")
    add_plant_options(p, mechanism)
    p.add_argument("--levels", type=int, default=2, metavar="K",
                   help="MuJoCo timestep levels dt, dt/2, ... (2)")
    if mechanism.control is not None:
        p.add_argument("--control-period", type=positive_float("--control-period"),
                       default=None, metavar="S",
                       help="zero-order-hold period of the controller, s "
                            f"({mechanism.control.control_period:g})")
    p.add_argument("--sample", type=positive_float("--sample"), default=None, metavar="S",
                   help=f"comparison sample period, s ({mechanism.defaults.sample_period:g})")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="local worker processes (0: one per CPU, inline below 16 cases; 1: "
                        "run inline); the results do not depend on it")
    p.add_argument("--chunk-size", type=int, default=0, metavar="N",
                   help="cases per chunk, each one MuJoCo batch (0: cases / workers, <= 128)")


def add_feedback_options(p, mechanism: Mechanism, *, seed: bool = False) -> None:
    """The output-feedback options; `seed` adds --seed (validate has its sampler's)."""
    spec = mechanism.control
    if spec is None:
        return
    from reduced_model.observer import OBSERVERS
    names = [v.name for v in mechanism.state_table]
    if seed:
        p.add_argument("--seed", type=int, default=0, metavar="S",
                       help="seed of the sensor noise (0)")
    p.add_argument("--feedback", choices=("state", "observer"), default="state",
                   help="what the controller reads: the full state (default) or an observer's "
                        "estimate from --sensors")
    p.add_argument("--sensors", metavar="LIST", default=None,
                   help=f"measured quantities, comma-separated from {','.join(names)} "
                        f"(with --feedback observer; default {','.join(spec.sensors)})")
    p.add_argument("--observer", choices=OBSERVERS, default=None,
                   help="kalman: steady-state filter on the first approximation; ekf: extended "
                        "filter on the nonlinear redundant model (kalman)")
    noise = ",".join(f"{k}={v:g}" for k, v in spec.sensor_noise.items()) or "none"
    quant = ",".join(f"{k}={v:g}" for k, v in spec.sensor_quantization.items()) or "none"
    p.add_argument("--noise", metavar="NAME=SD,..", default=None,
                   help="white noise standard deviation per sensor, in its unit, >= 0; given, "
                        f"it replaces the whole default table ({noise}; unlisted sensors "
                        "noiseless)")
    p.add_argument("--quantization", metavar="NAME=STEP,..", default=None,
                   help="quantization step per sensor, in its unit, or N/rev (an encoder of N "
                        "counts per revolution, integer N >= 1; angles only); given, it "
                        f"replaces the whole default table ({quant})")
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help=f"measurement delay, s: a multiple of the control period in "
                        f"[0, {MAX_DELAY:g}] and shorter than --duration (0)")


def configured(args, mechanism: Mechanism) -> Mechanism:
    """The mechanism with the model options given on the command line; what its import
    has to say (a control clamped to its range, ...) on stderr, once per command."""
    for warning in mechanism.hints.warnings:
        print(f"harness {getattr(args, 'command', None) or 'harness'}: warning: {warning}",
              file=sys.stderr)
    return mechanism.configured({o.name: getattr(args, o.name, None)
                                 for o in mechanism.model.options})
