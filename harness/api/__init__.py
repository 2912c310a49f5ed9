"""The harness as a Python library: one function per subcommand, keyword arguments named
as the subcommand's options, typed results (docs/api.md).

>>> import harness
>>> run = harness.validate(mjcf="mjcf/examples/crank_rocker.xml", cases=8, duration=0.5)
>>> run.consistent, run.exit_code, run.worst(3)

Every function takes ``mechanism="NAME"`` (a registered mechanism; default the stand) or,
for ``validate``, ``simulate``, ``params`` and ``tune``, ``mjcf="FILE.xml"`` with the import's
``key``, ``independent``, ``ctrl`` and ``region``. Option values are Python values: a
mapping for ``NAME=V,..`` options (``ctrl={"motor": 0.2}``, ``inputs={"e": 1.0}``,
``ic={"theta": 0.1}``, ``region``, ``noise``, ``quantization``), a sequence for lists
(``models=("mujoco", "redundant")``, ``independent``, ``gate``, ``sensors``, ``q``), a number
or a string in the CLI's syntax. Units are the state's (SI: m, rad, m/s, rad/s, A, V, s).

What the CLI reports with exit 1 (a case differs, a fit that did not converge, a
regression) is returned (``exit_code`` 1), not raised. Bad arguments raise
:class:`HarnessArgumentError`, a ValueError whose ``argument`` is the keyword at fault
and whose message is the CLI's. A call installs no signal handler (Ctrl-C raises
KeyboardInterrupt as usual), writes no MUJOCO_LOG.TXT in the working directory, and
restores MuJoCo's ``mjcb_act_dyn`` callback as it found it."""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path

from .arguments import MJCF_COMMANDS, CLIError, HarnessArgumentError, keyword_of
from .results import (CompareResult, DesignResult, FitResult, ParamsResult, PowerResult,
                      RoaResult, Run, SensorsResult, TuneResult, read_run)

__all__ = ["validate", "simulate", "params", "power", "roa", "sensors", "design", "fit",
           "tune", "compare", "read_run", "Run", "PowerResult", "RoaResult", "FitResult",
           "TuneResult", "CompareResult", "DesignResult", "SensorsResult", "ParamsResult",
           "HarnessArgumentError"]

_IMPORT = ("key", "independent", "ctrl", "region", "rank_tol")


def _error(exc, command: str, args=None, mechanism=None) -> HarnessArgumentError:
    """A CLIError or an ArgumentError from below as the API's error, the CLI's message."""
    from .arguments import blamed
    if isinstance(exc, CLIError):
        flag = exc.argument
        message = str(exc)
    else:
        flag = blamed(exc, args, mechanism) if args is not None else f"--{exc.argument}"
        message = f"argument {flag}: {' '.join(str(exc).split())}"
    return HarnessArgumentError(message, argument=keyword_of(flag), flag=flag)


def _mechanism(command: str, mechanism, mjcf, imported: dict, plugin):
    """The mechanism a call names, found as the CLI's main() finds it (the one
    resolution, :func:`harness.api.reading.resolve_mechanism`: plugins, entry points,
    --mjcf and its options), configured later with the model options."""
    from .options import text_of
    from .reading import import_plugins, resolve_mechanism
    if isinstance(plugin, str):
        plugin = [plugin]
    import_plugins(plugin)
    options = {k: text_of(v, k) for k, v in imported.items() if v is not None}
    if mjcf is not None:
        options = {"mjcf": text_of(mjcf, "mjcf"), **options}
    return resolve_mechanism(command, mechanism, options)


def _caller_level() -> int:
    """The `stacklevel` that attributes a warning said by the function calling this one
    to the first frame outside the harness package: the user's code that called the
    API (Python 3.12's ``skip_file_prefixes``, computed on 3.11 as well)."""
    import sys
    package = str(Path(__file__).resolve().parent.parent)
    frame = sys._getframe(2)            # the caller of the function saying the warning
    level = 2
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(
            package + "/"):
        frame = frame.f_back
        level += 1
    return level


@contextlib.contextmanager
def _mujoco_left_alone(route_log: bool = True):
    """MuJoCo as the call found it: its act_dyn callback restored, its log (no
    MUJOCO_LOG.TXT in the working directory) restored."""
    import mujoco

    from ..plant import mujoco_log
    before = mujoco.get_mjcb_act_dyn()
    try:
        with mujoco_log(None) if route_log else contextlib.nullcontext():
            yield
    finally:
        mujoco.set_mjcb_act_dyn(before)


def _call(command: str, options: dict, body, *, mujoco: bool = True):
    """Run `body(args, mechanism)` for `command` with keyword `options` as the CLI would:
    the mechanism found and configured, the namespace built, errors as the API's."""
    from reduced_model.errors import ArgumentError

    from .options import namespace
    options = dict(options)
    mechanism = options.pop("mechanism", None)
    mjcf = options.pop("mjcf", None)
    plugin = options.pop("plugin", None)
    imported = {k: options.pop(k, None) for k in _IMPORT} if command in MJCF_COMMANDS else {}
    args = None
    mech = None
    try:
        mech = _mechanism(command, mechanism, mjcf, imported, plugin)
        args = namespace(command, mech, options)
        for warning in mech.hints.warnings:
            warnings.warn(f"harness {command}: warning: {warning}", UserWarning,
                          stacklevel=_caller_level())
        mech = mech.configured({o.name: getattr(args, o.name, None) for o in mech.model.options})
        with _mujoco_left_alone():
            return body(args, mech)
    except CLIError as exc:
        raise _error(exc, command) from None
    except ArgumentError as exc:
        if isinstance(exc, HarnessArgumentError):
            raise
        raise _error(exc, command, args, mech) from None


# ----------------------------------------------------------------------------- validate
def validate(*, mechanism=None, mjcf=None, out=None, no_logs=False, **options) -> Run:
    """``harness validate``: every case on MuJoCo (two timesteps) and the reduced models
    under the same law, a verdict per case and pair; returns a :class:`Run`.

    Keywords are validate's options with underscores (``cases``, ``duration`` in s,
    ``seed``, ``sampler``, ``ics`` a CSV path, ``models`` a sequence with ``"mujoco"``,
    ``perturb`` (``"Ra*1.01"``: the reduced models get the modified parameters),
    ``preset``/``params``, ``dt``, ``integrator``, ``plant``, ``reduced_step``, ``levels``,
    ``control_period``, ``sample`` (s), ``workers`` (0: one per core, inline below 16
    cases), ``chunk_size``, ``scheduler``, ``feedback``, ``sensors``, ``noise``,
    ``quantization``, ``delay``, ``observer``, ``gate`` (pair keys or a gate's name),
    ``assemble``, ``log_cases``, ``junit`` (a path), the mechanism's own options (``ball``,
    ``r0``, ``target``, ``q``, ``r``) and, with ``mjcf=``, ``key``, ``independent``,
    ``ctrl`` ({actuator: control}) and ``region`` ({joint or JOINT_dot: half-width}).

    ``tolerance``: the largest discrepancy from the exact model accepted per compared
    variable, in its unit (a number for all, ``"rad=1e-3"``, ``{"theta": 1e-3}``, or
    ``"UNIT=TOL,NAME=TOL"``): the CLI's ``--tolerance``. (Not roa's ``tolerance``, which is
    the resolution of its bisection.)

    Files: the run directory is ``out`` (an empty or absent directory) or
    ``logs/<run-id>``, as the CLI's; ``no_logs=True`` writes no run.mcap/run.rrd, and
    without ``out`` keeps no files at all: the run is staged in a temporary directory,
    read back and removed, and ``Run.run_dir`` is None. A run that differs is returned
    (``exit_code`` 1, ``consistent`` False), not raised."""
    import shutil
    import tempfile

    from .commands import validate_run
    from .results import read_cases
    options.update(no_logs=no_logs)
    if out is not None:
        options["out"] = str(out)
    keep = not (no_logs and out is None)

    def body(args, mech):
        scratch = None if keep else Path(tempfile.mkdtemp(prefix="harness-run-"))
        try:
            outcome = validate_run(args, mech, warn=_warn("validate"),
                                   run_dir=None if keep else scratch / "run")
            if outcome.summary is None:         # no stop flag here: every case lost
                raise RuntimeError("harness validate: the run ended with no case finished")
            import json
            summary = json.loads((outcome.run_dir / "summary.json").read_text())
            return Run(summary, read_cases(outcome.run_dir), outcome.exit_code,
                       outcome.run_dir if keep else None)
        finally:
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
    return _call("validate", {"mechanism": mechanism, "mjcf": mjcf, **options}, body)


def _warn(command):
    """What the CLI prints as ``harness COMMAND: warning: ...``, as a UserWarning
    attributed to the user's line that called the API."""
    def warn(text):
        warnings.warn(f"harness {command}: {text}", UserWarning, stacklevel=_caller_level())
    return warn


# ----------------------------------------------------------------------------- simulate
def simulate(*, mechanism=None, mjcf=None, **options) -> dict:
    """``harness simulate``: one run of one model; returns its ``--json`` dict: ``t``
    (samples, s), each state variable's samples by name in its unit (the coordinates,
    rates, actuator states and their aliases), the inputs' (V), ``residual`` |F(q)| per
    sample, ``failure`` (None or why the run stopped), the model, the step and the
    parameters; with ``feedback="observer"`` also ``estimate``.

    Keywords: ``model`` (``"redundant"``, ``"multipliers"``, ``"mujoco"``, ...), ``ic``
    ({state: value}: the independent coordinates, rates and actuator states; the others from
    the constraints), ``inputs`` ({input: V} held, open loop; ``voltage`` for a single
    input), ``duration``, ``sample``, ``step`` (the reduced model's step, s), ``dt``,
    ``integrator``, ``plant`` (MuJoCo's), ``control_period``, ``csv`` (also write the
    samples there), ``preset``/``params``, the design's options and, with ``mjcf=``,
    ``key``, ``independent``, ``ctrl`` and ``region``."""
    from .commands import simulate_run

    def body(args, mech):
        rec, params, _, _ = simulate_run(args, mech)
        return rec.as_json(mech, params)
    return _call("simulate", {"mechanism": mechanism, "mjcf": mjcf, **options}, body)


# ----------------------------------------------------------------------------- params
def params(*, mechanism=None, mjcf=None, preset=None, params=None, **options) -> ParamsResult:
    """``harness params``: a parameter set (``preset`` by name, or ``params`` a TOML file)
    as a :class:`ParamsResult` (values in their units, the units, the label, and the TOML
    text ``--toml`` prints)."""
    from .. import parameters
    from .commands import params_run

    def body(args, mech):
        ps, label = params_run(args, mech)
        table = mech.field_table()
        return ParamsResult({name: getattr(ps, name) for name, _, _ in table},
                            {name: unit for name, unit, _ in table}, label,
                            parameters.to_toml(mech, ps, preset=None if args.params else label))
    return _call("params", {"mechanism": mechanism, "mjcf": mjcf, "preset": preset,
                            "params": params, **options}, body)


# ----------------------------------------------------------------------------- studies
def power(*, mechanism=None, out=None, **options) -> PowerResult:
    """``harness power``: per parameter and sign, the smallest relative error in the
    reduced model that the MuJoCo/redundant verdict flags in ``share`` (0.95) of the
    cases; a :class:`PowerResult` whose ``power`` is the ``--json`` content. Keywords:
    validate's sweep options (``cases``, ``duration``, ``seed``, ``workers``, ...),
    ``parameters`` (names, ``"a+b"`` a group), ``share`` in (0, 1], ``method``
    (``"sensitivity"`` or ``"bisection"``), ``iterations`` (halvings of a decade, 1..10).
    Files in ``out`` or logs/power-<time>."""
    from .commands import power_run, unconfirmed_thresholds
    if out is not None:
        options["out"] = str(out)

    def body(args, mech):
        o = power_run(args, mech)
        return PowerResult(o.doc["power"], o.doc, o.out, unconfirmed_thresholds(o.result),
                           130 if o.result.interrupted else 0)
    return _call("power", {"mechanism": mechanism, **options}, body)


def roa(*, mechanism=None, out=None, **options) -> RoaResult:
    """``harness roa``: each model's region of attraction along ``rays`` (32) rays in the
    ``plane`` (two state names, ``"r,theta"``) of initial deviations; a
    :class:`RoaResult` whose ``roa`` is the ``--json`` content. ``tolerance`` here is the
    resolution of each ray's bisection, in units of the region's half-widths (0.02), not
    validate's per-variable bound; ``s_max`` the widest amplitude searched (20),
    ``horizon`` the run's length (s), ``models`` a sequence. Files in ``out`` or
    logs/roa-<time>."""
    from .commands import ROA_JSON_KEYS, roa_run
    if out is not None:
        options["out"] = str(out)

    def body(args, mech):
        o = roa_run(args, mech)
        return RoaResult({k: o.doc[k] for k in ROA_JSON_KEYS}, o.doc, o.out,
                         130 if o.result.interrupted else 0)
    return _call("roa", {"mechanism": mechanism, **options}, body)


def design(*, mechanism=None, **options) -> DesignResult:
    """``harness design``: equilibrium, first approximation, controllability, LQR gain and
    closed-loop eigenvalues (1/s) as ``DesignResult.design`` (the ``--json`` content).
    Keywords: the set point's options (``r0``, ``target``), ``q``, ``r`` (weights),
    ``preset``/``params``."""
    from .commands import design_run
    return _call("design", {"mechanism": mechanism, **options},
                 lambda args, mech: DesignResult(design_run(args, mech)[1]))


def sensors(*, mechanism=None, **options) -> SensorsResult:
    """``harness sensors``: which sensor subsets make the LQR's controlled subsystem
    observable (``rates=True``: the rates may be measured too); ``SensorsResult.sensors``
    is the ``--json`` content."""
    from .commands import sensors_run
    return _call("sensors", {"mechanism": mechanism, **options},
                 lambda args, mech: SensorsResult(sensors_run(args, mech)[1]))


def fit(*, mechanism=None, data=None, parameters=None, out=None, **options) -> FitResult:
    """``harness fit``: the reduced model's ``parameters`` (names or ``"a+b"`` groups)
    fitted to the recording ``data`` (a CSV as ``simulate(csv=...)`` writes, or a run's
    run.mcap with ``case`` and ``source``), with standard errors. Keywords: ``model``,
    ``noise`` ({variable: standard deviation in its unit}), ``hold``, ``step`` (s),
    ``richardson`` (a companion record), ``richardson_ratio``, ``richardson_order``,
    ``max_iterations``. A fit that did not converge is returned (``exit_code`` 1)."""
    from .commands import fit_run
    options.update(data=data, parameters=parameters)    # required: argparse's words if not
    if out is not None:
        options["out"] = str(out)

    def body(args, mech):
        res, _, doc, out_dir = fit_run(args, mech, warn=_warn("fit"))
        return FitResult(doc, out_dir, bool(res.converged), 0 if res.converged else 1)
    return _call("fit", {"mechanism": mechanism, **options}, body)


# ----------------------------------------------------------------------------- tune
def tune(*, mjcf=None, out=None, **options) -> TuneResult:
    """``harness tune``: the cheapest MuJoCo settings of the file ``mjcf`` (timestep,
    integrator, the equalities' solref/solimp, the solver's tolerance and iterations)
    whose discrepancy from the exact model stays within ``tolerance`` on every case of
    the region, written as FILE.tuned.xml (or ``write``) and re-validated; a
    :class:`TuneResult`. ``tolerance`` is validate's per-variable bound (``1e-3``,
    ``{"rad": 1e-3}``, ``"crank=1e-3"``), ``loop_tolerance`` the loops' largest opening
    in m (1e-4), ``integrators`` a sequence of those searched; the import's ``key``,
    ``independent``, ``ctrl``, ``region`` and validate's ``cases``, ``sampler``,
    ``seed``, ``duration`` (s), ``sample`` (s), ``assemble``; ``no_revalidate`` skips
    the re-validation. Files in ``out`` or logs/tune-<time>. No setting meeting the
    tolerance is returned (``exit_code`` 1), not raised."""
    from .commands import tune_exit_code, tune_import_options, tune_run
    from .options import text_of
    if out is not None:
        options["out"] = str(out)
    texts = {k: options.get(k) for k in _IMPORT}

    def body(args, mech):
        args.mjcf = text_of(mjcf, "mjcf")
        given = {k: text_of(v, k) for k, v in texts.items() if v is not None}
        res, doc, out_dir = tune_run(args, mech, import_options=tune_import_options(given),
                                     warn=_warn("tune"))
        return TuneResult(doc, out_dir, None if res.chosen is None else Path(res.tuned_mjcf),
                          tune_exit_code(res))
    return _call("tune", {"mjcf": mjcf, **options}, body)


# ----------------------------------------------------------------------------- compare
def compare(run_a, run_b, *, factor: float = 2.0, strict: bool = False) -> CompareResult:
    """``harness compare RUN_A RUN_B``: the cases whose verdict changed between two stored
    runs of the same sweep (directories, or :class:`Run` objects with a run_dir), or whose
    discrepancy grew or shrank more than ``factor``-fold; ``exit_code`` 1 on regressions
    only (``strict``: any change), returned, not raised. Loads no mechanism nor MuJoCo."""
    import argparse

    from .commands import compare_run
    dirs = []
    for name, run in (("run_a", run_a), ("run_b", run_b)):
        path = getattr(run, "run_dir", run)
        if path is None:
            raise HarnessArgumentError(f"argument {name.upper()}: this Run kept no files "
                                       "(validate with out=DIR or without no_logs)",
                                       argument=name, flag=name.upper())
        dirs.append(str(path))
    from .options import number_of
    try:
        args = argparse.Namespace(run_a=dirs[0], run_b=dirs[1],
                                  factor=number_of(factor, "factor", float), strict=bool(strict))
        result = compare_run(args)
    except CLIError as exc:
        raise _error(exc, "compare") from None
    doc = result.as_json()
    return CompareResult(doc, doc["regressions"], doc["improvements"], list(result.warnings),
                         result.exit_code)
