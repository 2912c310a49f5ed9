"""`harness sensors`, and the output-feedback options of `harness validate`.

``harness sensors`` prints, at one equilibrium, which sensor subsets the
controlled subsystem is observable (and detectable) from, with the margin of
the modal test (:mod:`reduced_model.observability`), and names the smallest
subsets that suffice.

Sensor options of validate: ``--feedback state|observer``, ``--sensors r,theta``,
``--observer kalman|ekf``, ``--noise r=5e-4``, ``--quantization theta=4096/rev``
(or a step in the sensor's unit), ``--delay S``. With ``--feedback observer`` and
no ``--noise``/``--quantization``, the Quanser stand's sensors are assumed:
:data:`DEFAULT_NOISE`, :data:`DEFAULT_QUANTIZATION`.
"""

from __future__ import annotations

import json
import math
import sys

from reduced_model.estimation import SensorModel, SensorModelError
from reduced_model.stand_observer import (OBSERVERS, POSITION_SENSORS, SENSOR_UNITS, SENSORS,
                                          UnobservableError, check_sensors, sensor_table)

from ...options import CLIError
from . import options as stand_opt

#: A resistive strip's noise, m (standard deviation; an assumption, stated in the report).
DEFAULT_NOISE = {"r": 5e-4}
#: The Quanser encoder, 4096 counts per revolution.
DEFAULT_QUANTIZATION = {"theta": 2 * math.pi / 4096}
#: Longest measurement delay accepted, s.
MAX_DELAY = 0.1
ANGLES = ("theta", "alpha")


def add_parser(sub) -> None:
    p = sub.add_parser("sensors", help="observability of the controlled subsystem per sensor set",
                       description="Which subsets of the sensors r, theta, alpha, i (and, "
                                   "with --rates, the velocities) the LQR's controlled "
                                   "subsystem is observable from, at one equilibrium.")
    stand_opt.add_parameter_options(p)
    # The equilibrium matters; the LQR weights do not (observability is a property of the
    # first approximation and the sensors), so --q/--r are not offered here.
    from reduced_model.stand_control import EQUILIBRIA
    p.add_argument("--equilibrium", choices=EQUILIBRIA, default="zero",
                   help="equilibrium to examine (default zero)")
    p.add_argument("--r0", type=float, metavar="M", help="ball set point r0, m (default L/2)")
    p.set_defaults(q=None, r=None)
    p.add_argument("--ball", choices=("paper", "rolling"), default="paper",
                   help="ball model: paper (the paper's kinetic energy (10)) or rolling (paper)")
    p.add_argument("--rates", action="store_true",
                   help="include r_dot, theta_dot, alpha_dot in the subsets (127 of them)")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def add_feedback_options(p, *, seed: bool = False) -> None:
    """The output-feedback options; `seed` adds --seed (validate has its sampler's)."""
    if seed:
        p.add_argument("--seed", type=int, default=0, metavar="S",
                       help="seed of the sensor noise (0)")
    p.add_argument("--feedback", choices=("state", "observer"), default="state",
                   help="what the LQR reads: the full state (default) or an observer's "
                        "estimate from --sensors")
    p.add_argument("--sensors", metavar="LIST", default=None,
                   help=f"measured quantities, comma-separated from {','.join(SENSORS)} "
                        "(with --feedback observer; default r,theta)")
    p.add_argument("--observer", choices=OBSERVERS, default=None,
                   help="kalman: steady-state filter on the first approximation; ekf: extended "
                        "filter on the nonlinear redundant model (kalman)")
    p.add_argument("--noise", metavar="NAME=SD,..", default=None,
                   help="white noise standard deviation per sensor, in its unit, >= 0; given, "
                        "it replaces the whole default table (r=5e-4 m: a resistive strip; "
                        "unlisted sensors noiseless)")
    p.add_argument("--quantization", metavar="NAME=STEP,..", default=None,
                   help="quantization step per sensor, in its unit, or N/rev (an encoder of N "
                        "counts per revolution, integer N >= 1; angles theta, alpha only); "
                        "given, it replaces the whole default table (theta=4096/rev)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help=f"measurement delay, s: a multiple of the control period in "
                        f"[0, {MAX_DELAY:g}] and shorter than --duration (0)")


def _parse_table(text: str | None, argument: str, sensors, *, encoder: bool) -> dict:
    out = {}
    if text is None:
        return out
    for part in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = part.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or name not in SENSORS:
            raise CLIError(argument, f"{part!r}: expected NAME=VALUE with NAME in "
                                     f"{', '.join(SENSORS)}")
        if name not in sensors:
            raise CLIError(argument, f"{part!r}: {name} is not among --sensors "
                                     f"{','.join(sensors)}")
        if name in out:
            raise CLIError(argument, f"{part!r}: {name} given twice")
        if encoder and value.endswith("/rev"):
            if name not in ANGLES:
                raise CLIError(argument, f"{part!r}: N/rev (an encoder) applies to the angles "
                                         f"{', '.join(ANGLES)} only; give {name}'s step in "
                                         f"{SENSOR_UNITS[name]}")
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
            raise CLIError(argument, f"{part!r}: {value!r} is not a number >= 0"
                                     + (" (or N/rev for an angle)" if encoder else "")) from None
        if not (math.isfinite(number) and number >= 0):
            raise CLIError(argument, f"{part!r}: must be a finite number >= 0")
        out[name] = number
    return out


def sensor_model_from(args, control_period: float) -> SensorModel | None:
    """The SensorModel of validate's options, or None with --feedback state (which
    rejects the sensor options, so that nothing given is silently ignored)."""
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
    sensors = tuple(s.strip() for s in ("r,theta" if args.sensors is None else args.sensors)
                    .split(",") if s.strip())
    unknown = [s for s in sensors if s not in SENSORS]
    if not sensors or unknown or len(set(sensors)) != len(sensors):
        raise CLIError("--sensors", f"{args.sensors!r}: distinct names from {', '.join(SENSORS)}")
    noise = _parse_table(args.noise, "--noise", sensors, encoder=False)
    quant = _parse_table(args.quantization, "--quantization", sensors, encoder=True)
    if args.noise is None:
        noise = {k: v for k, v in DEFAULT_NOISE.items() if k in sensors}
    if args.quantization is None:
        quant = {k: v for k, v in DEFAULT_QUANTIZATION.items() if k in sensors}
    valid = (f"a multiple of --control-period {control_period:g} s in [0, {MAX_DELAY:g}] s, "
             "shorter than --duration")
    if not (math.isfinite(args.delay) and 0 <= args.delay <= MAX_DELAY
            and args.delay < args.duration):
        raise CLIError("--delay", f"{args.delay!r}: must be {valid}")
    try:
        periods = SensorModel(sensors, delay=args.delay).delay_periods(control_period)
        if args.delay and periods == 0:
            raise SensorModelError(f"delay={args.delay!r}: shorter than one control period")
        if args.seed < 0:
            raise CLIError("--seed", f"{args.seed}: must be >= 0")
        model = SensorModel(sensors, noise=noise, quantization=quant,
                            delay=periods * control_period, seed=args.seed)
    except SensorModelError as exc:
        if "delay" in str(exc):
            raise CLIError("--delay", f"{args.delay!r}: must be {valid}") from None
        raise CLIError("--sensors", str(exc)) from None
    return model


def check_observable(params, choice, sensor_model: SensorModel, ball: str) -> None:
    """Reject an unobservable --sensors set before anything is written."""
    _, des = stand_opt.run_design(params, choice, ball=ball)
    try:
        check_sensors(des, sensor_model.sensors)
    except UnobservableError as exc:
        raise CLIError("--sensors", str(exc)) from None


def run(args) -> int:
    params = stand_opt.load_params(args)
    choice = stand_opt.design_choice(args)
    eq, des = stand_opt.run_design(params, choice, ball=args.ball)
    names = SENSORS if args.rates else POSITION_SENSORS
    table = sensor_table(des, names)
    doc = {"equilibrium": {"kind": eq.kind, **eq.as_dict()},
           "subsystem": ["r", "r_dot", "theta", "theta_dot", "i"],
           "method": table["method"],
           "eigenvalues": [[complex(m.eigenvalue).real, complex(m.eigenvalue).imag]
                           for m in table["results"][0].modes],
           "subsets": [{"sensors": list(r.sensors), "observable": r.observable,
                        "detectable": r.detectable, "margin": r.margin,
                        "visibility": [m.visibility for m in r.modes]}
                       for r in table["results"]],
           "minimal": table["minimal"], "minimal_detectable": table["minimal_detectable"]}
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    lam = [complex(*e) for e in doc["eigenvalues"]]
    print(f"equilibrium {eq.kind}: r0={eq.r:.4g} m, theta={eq.theta:.4g} rad")
    print("states estimated: r, r_dot, theta, theta_dot, i (the subsystem the LQR is designed "
          "on; alpha follows from the loop constraint)")
    print(f"test: {doc['method']}")
    labels = [f"{z.real:.4g}{z.imag:+.2g}j" if z.imag else f"{z.real:.4g}" for z in lam]
    print("modes (eigenvalues, 1/s): " + ", ".join(f"m{k + 1} = {v}" for k, v in enumerate(labels)))
    width = max(len(",".join(s["sensors"])) for s in doc["subsets"]) + 2
    print(f"{'sensors':<{width}} observable detectable margin    visibility of "
          + " ".join(f"{'m' + str(k + 1):<7}" for k in range(len(lam))))
    for s in doc["subsets"]:
        vis = " ".join(f"{v:<7.1e}" for v in s["visibility"])
        print(f"{','.join(s['sensors']):<{width}} {str(s['observable']):<10} "
              f"{str(s['detectable']):<10} {s['margin']:<9.2e} {vis}")
    print("smallest sets that suffice (observable): "
          + "; ".join(",".join(m) for m in doc["minimal"]))
    print("smallest detectable sets (unseen modes stable): "
          + "; ".join(",".join(m) for m in doc["minimal_detectable"]))
    print("units: " + ", ".join(f"{k} [{SENSOR_UNITS[k]}]" for k in names))
    return 0


__all__ = ["add_parser", "add_feedback_options", "sensor_model_from", "check_observable",
           "run", "DEFAULT_NOISE", "DEFAULT_QUANTIZATION"]
