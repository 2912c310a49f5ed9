"""`harness simulate`: one run of one model, under the mechanism's closed loop or with its
inputs held (`--inputs e1=V,e2=V`)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from reduced_model.control import HeldInputs
from reduced_model.integrators import steps_per

from ..forms import reduced_models
from ..runs import StateError, nominal, start_of
from . import common
from .options import CLIError, positive_float

__all__ = ["add_parser", "run", "parse_ic"]


def add_parser(sub, mechanism) -> None:
    p = sub.add_parser("simulate", help="one run of one model (held inputs, or the mechanism's "
                                        "closed loop)")
    common.add_parameter_options(p, mechanism)
    common.add_model_options(p, mechanism)
    common.add_design_options(p, mechanism)
    models = reduced_models(mechanism) + (("mujoco",) if mechanism.has_mujoco else ())
    p.add_argument("--model", choices=models, default="redundant",
                   help="which model to run (redundant)")
    settable = [v.name for v in mechanism.coordinates + mechanism.rates if v.independent] + [
        v.name for v in mechanism.actuator_states]
    p.add_argument("--ic", metavar="NAME=V,..", action="append",
                   help="initial values of " + ", ".join(settable) + " (unlisted "
                        "coordinates from the nominal state, rates and actuator states 0; "
                        "the dependent coordinates and rates from the constraints on the "
                        "nominal branch)")
    if mechanism.inputs:
        p.add_argument("--inputs", metavar="NAME=V,..", default=None,
                       help="hold the inputs (" + ", ".join(mechanism.inputs) + ") at these "
                            "values, open loop, instead of the controller (unlisted ones at 0)")
    if len(mechanism.inputs) == 1:
        p.add_argument("--voltage", type=float, metavar="V", default=None,
                       help=f"hold the input {mechanism.inputs[0]} at V (as --inputs "
                            f"{mechanism.inputs[0]}=V)")
    p.add_argument("--duration", type=positive_float("--duration"), default=None, metavar="S",
                   help=f"simulated time, s ({mechanism.defaults.duration:g})")
    p.add_argument("--sample", type=positive_float("--sample"), default=None, metavar="S",
                   help=f"output sample period, s "
                        f"({_sample_default(mechanism):g})")
    p.add_argument("--step", type=positive_float("--step"), default=None, metavar="S",
                   help=f"a reduced model's step ({mechanism.default_plant.reduced_step / 2:g}: "
                        "the finer of validate's two); MuJoCo's is --dt")
    if mechanism.control is not None:
        p.add_argument("--control-period", type=positive_float("--control-period"),
                       default=None, metavar="S",
                       help=f"zero-order-hold period, s ({mechanism.control.control_period:g})")
    if mechanism.has_mujoco:
        common.add_plant_options(p, mechanism, reduced=False)
    common.add_feedback_options(p, mechanism, seed=True)
    p.add_argument("--csv", metavar="FILE",
                   help="also write the run as CSV (t, every state variable, the inputs): "
                        "what `harness fit --data` reads")
    p.add_argument("--json", action="store_true", help="print JSON to stdout")


def _sample_default(mechanism) -> float:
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


def _held(args, mechanism, params, period) -> HeldInputs | None:
    values = {}
    if getattr(args, "voltage", None) is not None:
        if getattr(args, "inputs", None):
            raise CLIError("--voltage", "give either --voltage or --inputs")
        values = {mechanism.inputs[0]: args.voltage}
        flag = "--voltage"
    elif getattr(args, "inputs", None):
        flag = "--inputs"
        values = common.parse_assignments(args.inputs, flag, mechanism.inputs, sign=True)
    else:
        return None
    if mechanism.control is not None:
        limits = mechanism.control.limits(params)
        for name, v in values.items():
            lo, hi = limits[name]
            if not lo <= v <= hi:
                raise CLIError(flag, f"{name}={v!r}: must lie within its limits [{lo:g}, {hi:g}]")
    return HeldInputs(np.array([values.get(n, 0.0) for n in mechanism.inputs]), period)


def run(args, mechanism) -> int:
    from ..control import (check_observable, control_period_of, observer_design, observer_law,
                           own_law)
    from ..drives import check_stability
    from ..equilibrium import rest_point
    from ..pipeline.config import MAX_SAMPLES, MAX_STEPS
    from ..plant import MujocoSetup, mujoco_model
    from ..studies.simulate import EstimateRecorder, simulate_one
    params = common.load_params(args, mechanism)
    duration = args.duration or mechanism.defaults.duration
    sample = args.sample or _sample_default(mechanism)
    if sample > duration:
        raise CLIError("--sample", f"{sample!r}: must not exceed --duration={duration!r}")
    model = args.model
    setup = None
    if model == "mujoco":
        plant, integrator, dt, _ = common.plant_choice(args, mechanism, params)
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
        choice = common.design_choice(args, mechanism)
        if held is None:
            design = common.run_design(mechanism, params, choice, period)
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
    sensor_model = common.sensor_model_from(args, mechanism, period, duration)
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
    if sensor_model is not None:
        est = law.at(rec.t)
        rec.estimate = {name: est[:, k].tolist() for k, name in enumerate(design.controlled)}
        for name in list(rec.estimate):
            var = mechanism.variable(name)
            for alias in var.aliases:
                rec.estimate[alias] = rec.estimate[name]
    if args.csv:
        write_csv(Path(args.csv), rec, mechanism)
    if args.json:
        json.dump(rec.as_json(mechanism, params), sys.stdout)
        sys.stdout.write("\n")
        return 0
    names = [c.name for c in mechanism.coordinates]
    print(f"mechanism: {mechanism.name}  model: {model}  step: {step:g} s"
          + (f"  failure: {rec.failure}" if rec.failure else ""))
    print(f"{'t [s]':>10} " + " ".join(f"{nm:>12}" for nm in names)
          + "".join(f" {nm:>9}" for nm in mechanism.inputs) + f" {'|F(q)|':>10}")
    every = max(1, len(rec.t) // 40)
    for k in range(0, len(rec.t), every):
        print(f"{rec.t[k]:10.5f} " + " ".join(f"{v:12.7f}" for v in rec.z[k, :len(names)])
              + "".join(f" {v:9.4f}" for v in rec.u[k]) + f" {rec.residual[k]:10.2e}")
    return 0
