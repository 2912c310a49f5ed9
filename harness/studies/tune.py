"""`harness tune`: the cheapest MuJoCo settings of a user's MJCF that keep its motion within
a tolerance of the exact model on every case of a region, written back into the file.

What is searched (module constants; every figure against the exact model):

* ``integrator``: Euler, implicitfast, implicit, RK4 and discrete (:data:`INTEGRATORS`);
* ``timestep``: the grid ``sample_period / k`` for k in :data:`GRID_DIVISORS`, so every
  step divides the comparison's sample interval (the crank-rocker's 20 ms: 20, 10, 5, 4,
  2.5, 2, 1.25, 1, 0.5, 0.25 ms), every (integrator, step) in increasing cost, each
  integrator up to its first step that meets the tolerance (finer ones cost more), the
  whole search up to :data:`FRONT_REACH` times the cheapest meeting cost (the front's
  reach) or the cost of the harness's accurate settings;
* the equalities' ``solref`` time constant, one for all first: the file's own and
  :data:`SOLREF_FACTORS` of it (damping ratio the file's). **refsafe**: with MuJoCo's
  ``refsafe`` on (its default) a time constant below 2 timesteps runs as 2 timesteps, so
  the ladder is floored there and the floor itself is a candidate; the tuned file writes
  the value that runs. With ``refsafe`` disabled in the file the ladder is not floored,
  and a setting that goes unstable there is named, not skipped. A case counts as failing
  where either side fails alone (MuJoCo, or the exact model at a limit or singularity
  MuJoCo does not share), as validate's pair does. Under ``discrete`` the
  ladder is not floored either: there refsafe leaves equality rows as authored (it
  replaces only contact and limit rows stiffer than the step resolves; MuJoCo's
  computation/index.rst, "Discrete-time"), which :func:`harness.plant.refsafe_raises`
  follows and the tests check against runs with the flag disabled;
* ``solimp``: the file's own and the tighter :data:`SOLIMP_LADDER` (dmin, dmax; width,
  midpoint and power the file's);
* per equality, as a refinement of the chosen settings (a file with more than one): each
  equality returned to its own solref/solimp where the tolerance still holds at no extra
  cost, so the tuned file changes only the loops that need it;
* the solver's ``tolerance`` and ``iterations``: the grid :data:`SOLVER_TOLERANCES` x
  :data:`SOLVER_ITERATIONS` with the file's own of each, on each integrator's cheapest
  meeting setting whose cost without any solver iteration could still beat the cheapest
  found (a bound: only those can gain); an iteration cap at or above the most iterations
  the candidate ever takes in a step is not run (it would run identically). The line
  search's ``ls_tolerance``/``ls_iterations`` are kept as the file has them: the solver's
  iteration count is what sets the solver's share of the cost. Where no setting meets the
  tolerance, the best of each integrator again with :data:`TIGHT_SOLVER`.

**Cheapest** is a deterministic cost model that sees the solver: per integrator, the
per-step cost on this model (one ``mj_step`` of one ``MjData``, single-threaded, the
fastest of repeated timings) less its solver iterations, plus a per-solver-iteration cost
(measured once, at tolerance 0 with two iteration caps), times each candidate's own mean
solver iterations per step (``data.solver_niter`` over a plain ``mj_step`` loop of the
region's first case, held controls, the whole duration; RK4 solves four times a step and
is counted so), times the steps per simulated second. The timings are measured once per
file and MuJoCo version and kept in the harness's cache; MuJoCo is deterministic, so
the iteration counts are too: the choice is deterministic per machine. Costs within
:data:`COST_TIE` (2 %) of the cheapest are ties, broken by the fixed integrator order then
the largest margin (:func:`choose`), so integrators of near-equal measured cost do not swap
from one machine to another. The wall time per simulated second of the chosen settings is measured and
reported beside it, never used to choose.

The exact model's runs are reused: the redundant form's trajectories of the region's
cases are computed once (two steps, its own error estimate reported); only MuJoCo is run
per candidate, one batch of all cases each. The held controls are applied over the sample
period there (every grid step divides it), so MuJoCo's limits, contacts and forcerange are
checked once per sample in the search; the re-validation checks them at every file
timestep, as validate does.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from reduced_model.codegen import cache_dir
from reduced_model.control import HeldInputs
from reduced_model.errors import ArgumentError

from ..comparison import limit_event_warning, running_samples, worst_by_unit
from ..pipeline.cases import prepare
from ..pipeline.config import SweepConfig
from ..pipeline.levels import mujoco_start, reduced_levels
from ..plant import MujocoSetup, mujoco_state, refsafe_raises, simulate_mujoco
from ..tolerance import DEFAULT_TOLERANCE
from .tune_edit import edit_mjcf_files, format_number, mjcf_diff

__all__ = ["INTEGRATORS", "GRID_DIVISORS", "SOLREF_FACTORS", "SOLIMP_LADDER", "TIGHT_SOLVER",
           "SOLVER_TOLERANCES", "SOLVER_ITERATIONS", "CostModel", "solver_iterations",
           "DEFAULT_LOOP_TOLERANCE", "Settings", "Evaluation", "TuneResult", "TuneError",
           "tune", "choose", "COST_TIE", "per_step_costs", "mujoco_model_of", "timestep_grid"]

#: The integrators searched, by MuJoCo's name (lower case).
INTEGRATORS = ("euler", "implicitfast", "implicit", "rk4", "discrete")
#: The timestep grid: the sample period over each k.
GRID_DIVISORS = (1, 2, 4, 5, 8, 10, 16, 20, 40, 80)
#: The one-for-all solref time constants, as fractions of the file's.
SOLREF_FACTORS = (1.0, 0.5, 0.2, 0.1, 0.05, 0.02)
#: The tighter solimp (dmin, dmax) searched beside the file's own.
SOLIMP_LADDER = ((0.99, 0.999), (0.9999, 0.9999))
#: How far past the cheapest meeting cost the front is drawn (a multiple of it).
FRONT_REACH = 4.0
#: The solver tried where nothing meets the tolerance: (tolerance, least iterations).
TIGHT_SOLVER = (1e-10, 100)
#: The solver's tolerances searched beside the file's own (MuJoCo's default is 1e-8).
SOLVER_TOLERANCES = (1e-6, 1e-4, 1e-3, 1e-2)
#: The solver's iteration caps searched beside the file's own (MuJoCo's default is 100).
SOLVER_ITERATIONS = (10, 3)
#: Constraint solves per mj_step: RK4 runs the forward dynamics at each of its 4 stages.
SOLVES_PER_STEP = {"rk4": 4}
#: The default bound on the loops' opening, max |F(q)| in m: the position tolerance.
DEFAULT_LOOP_TOLERANCE = DEFAULT_TOLERANCE["m"]
#: MuJoCo's names of the integrators, as the tuned file writes them.
MJCF_INTEGRATOR = {"euler": "Euler", "implicitfast": "implicitfast", "implicit": "implicit",
                   "rk4": "RK4", "discrete": "discrete"}
#: A failure label that says MuJoCo went unstable (not a limit the exact model lacks).
UNSTABLE = ("nan", "mujoco_warning")


class TuneError(ArgumentError):
    default_argument = "mjcf"


@dataclass(frozen=True)
class Settings:
    """One point of the search. `solref` (time constant s, damping ratio) and `solimp`
    (5 numbers) are given to every equality, except those in `per_equality` (index ->
    (solref, solimp), a refinement)."""

    integrator: str
    timestep: float
    solref: tuple
    solimp: tuple
    solver_tolerance: float
    iterations: int
    per_equality: tuple = ()

    def equality(self, k: int) -> tuple[tuple, tuple]:
        for j, ref, imp in self.per_equality:
            if j == k:
                return ref, imp
        return self.solref, self.solimp

    @property
    def text(self) -> str:
        return self.describe()

    def describe(self, names: list[str] | None = None) -> str:
        """The settings in words; `names` the equalities' names by index."""
        names = names or []
        out = (f"{self.integrator} at dt {self.timestep:g} s, solref ({self.solref[0]:g}, "
               f"{self.solref[1]:g}), solimp ({', '.join(f'{v:g}' for v in self.solimp)}), "
               f"solver tolerance {self.solver_tolerance:g}, {self.iterations} iterations")
        if self.per_equality:
            out += "; " + "; ".join(
                f"equality {names[j] if j < len(names) and names[j] else f'#{j}'} solref "
                f"({r[0]:g}, {r[1]:g}), solimp ({', '.join(f'{v:g}' for v in i)})"
                for j, r, i in self.per_equality)
        return out

    def as_dict(self, names: list[str] | None = None) -> dict:
        names = names or []
        return {"integrator": self.integrator, "timestep": self.timestep,
                "solref": list(self.solref), "solimp": list(self.solimp),
                "solver_tolerance": self.solver_tolerance, "iterations": self.iterations,
                "per_equality": {(names[j] if j < len(names) and names[j] else f"#{j}"):
                                 {"solref": list(r), "solimp": list(i)}
                                 for j, r, i in self.per_equality}}


@dataclass(frozen=True)
class Evaluation:
    """One candidate run on every case: its cost (s of one core per simulated s), the
    largest |d| of each compared variable against the exact model, the loops' largest
    opening max |F(q)|, and its status: ``meets``, ``beyond tolerance``, ``loop open``,
    ``unstable: LABEL`` (NaN or a MuJoCo warning) or ``fails: LABEL`` (a case ended where
    the exact model's did not)."""

    settings: Settings
    cost: float
    discrepancy: dict
    loop_opening: float
    status: str
    ratio: float                # max over variables of |d| / tolerance (inf: failed)
    worst_variable: str
    worst_case: int
    refsafe: tuple = ()
    stage: str = "grid"
    #: Mean constraint-solver iterations per solve (``data.solver_niter``) and the most in
    #: one step, over the region's first case: what the cost model charges the solver.
    solver_iterations: float = float("nan")
    max_solver_iterations: int = 0

    @property
    def meets(self) -> bool:
        return self.status == "meets"

    @property
    def margin(self) -> float:
        """The share of the tolerance left by the worst variable (and of the loop
        tolerance by the loop's opening): 1 - the largest |d| / TOL."""
        return 1.0 - self.ratio

    def row(self) -> dict:
        return {"integrator": self.settings.integrator, "timestep": self.settings.timestep,
                "solref": list(self.settings.solref), "solimp": list(self.settings.solimp),
                "solver_tolerance": self.settings.solver_tolerance,
                "iterations": self.settings.iterations,
                "cost_s_per_simulated_s": self.cost,
                "discrepancy": self.worst_value, "variable": self.worst_variable,
                "ratio": self.ratio,
                "loop_opening": self.loop_opening, "status": self.status,
                "worst_case": self.worst_case, "stage": self.stage,
                "refsafe": list(self.refsafe),
                "solver_iterations_per_step": self.solver_iterations,
                "max_solver_iterations": self.max_solver_iterations}

    @property
    def worst_value(self) -> float:
        return float(self.discrepancy.get(self.worst_variable, float("nan")))


@dataclass
class TuneResult:
    mjcf: str
    tolerance: dict
    units: dict
    loop_tolerance: float
    per_step_cost: dict            # integrator -> s per step
    cost_source: str
    reference_error: float
    chosen: Evaluation | None
    best: Evaluation | None
    accurate_cost: float
    neighbour: Evaluation | None
    neighbours: list
    evaluations: list
    equality_names: list
    grid: list
    refsafe_on: bool
    tuned_mjcf: str | None = None
    #: Every file written: the tuned main file, then the tuned copies of included files.
    tuned_files: list = field(default_factory=list)
    diff: str = ""
    revalidation: dict | None = None
    wall_s_per_simulated_s: float | None = None
    wall: float = 0.0
    cases: int = 0
    duration: float = 0.0
    warnings: list = field(default_factory=list)
    #: The chosen settings again with :data:`TIGHT_SOLVER`: whether the solver sets any of
    #: the discrepancy (None: nothing chosen, or the file's solver is that tight already).
    solver_check: Evaluation | None = None
    #: The cost model's per-solver-iteration cost (s) and each integrator's per-step cost
    #: with no solver iteration (s), and the solver grid searched.
    per_iteration_cost: float = 0.0
    base_cost: dict = field(default_factory=dict)
    solver_grid: list = field(default_factory=list)

    @property
    def front(self) -> dict:
        """Per integrator, the Pareto front of cost against discrepancy over its grid and
        solver-search settings: each kept where no cheaper (or equally cheap) setting of
        that integrator did as well, both measured by the ratio (the largest of each
        variable's worst over its tolerance and the loops' opening over the loop tolerance):
        a Pareto front in (cost, ratio), the axes tune.png plots."""
        out = {}
        for integ in INTEGRATORS:
            rows = [e for e in self.evaluations if e.settings.integrator == integ
                    and e.stage in ("grid", "solver")]
            if not rows:
                continue
            line, floor = [], np.inf
            for e in sorted(rows, key=lambda e: (e.cost, e.ratio, -e.settings.timestep)):
                if e.ratio < floor:
                    line.append(e)
                    floor = e.ratio
            out[integ] = line
        return out

    @property
    def unstable(self) -> list[Evaluation]:
        return [e for e in self.evaluations if e.status.startswith(("unstable", "fails"))]

    def binds(self, e: Evaluation) -> str:
        """What sets `e`'s margin: 'the loops' opening' or its worst variable's name."""
        if e.ratio > 0 and e.loop_opening / self.loop_tolerance >= e.ratio * (1 - 1e-12):
            return "the loops' opening"
        return e.worst_variable

    @property
    def cheaper_than_accurate(self) -> float | None:
        return None if self.chosen is None else self.accurate_cost / self.chosen.cost

    def discrepancy_by_unit(self, e: Evaluation) -> dict:
        worst = worst_by_unit(e.discrepancy, self.units)
        return {u: {"variable": v, "max": x,
                    "tolerance": self.tolerance.get(v)} for u, (v, x) in worst.items()}

    @property
    def headline(self) -> str:
        tol = _tolerance_words(self.tolerance, self.units)
        if self.chosen is None:
            b = self.best
            reached = ("no setting ran stably" if b is None or not np.isfinite(b.ratio) else
                       f"the best reached is {b.worst_value:.3g} {self.units[b.worst_variable]} "
                       f"in {b.worst_variable} (loops open by {b.loop_opening:.3g}) at "
                       f"{b.settings.describe(self.equality_names)}")
            return (f"no searched setting meets the tolerance {tol} (loops within "
                    f"{self.loop_tolerance:g} m) on every case of the region: {reached}")
        c = self.chosen
        return (f"the cheapest settings meeting {tol} (loops within {self.loop_tolerance:g} m) "
                f"on all {self.cases} cases: {c.settings.describe(self.equality_names)}; cost {c.cost:.3g} s per "
                f"simulated s, {self.cheaper_than_accurate:.3g}x cheaper than the accurate "
                f"settings ({self.accurate_cost:.3g}); worst {c.worst_value:.3g} "
                f"{self.units[c.worst_variable]} in {c.worst_variable}, loops open by "
                f"{c.loop_opening:.3g} m; margin {c.margin:.0%} (set by {self.binds(c)})")

    def as_dict(self) -> dict:
        c = self.chosen
        names = self.equality_names
        return {
            "mjcf": self.mjcf, "tolerance": dict(self.tolerance),
            "loop_tolerance": self.loop_tolerance,
            "settings": None if c is None else c.settings.as_dict(names),
            "cost_s_per_simulated_s": None if c is None else c.cost,
            "wall_s_per_simulated_s": self.wall_s_per_simulated_s,
            "discrepancy": None if c is None else self.discrepancy_by_unit(c),
            "loop_opening": None if c is None else c.loop_opening,
            "margin": None if c is None else c.margin,
            "margin_set_by": None if c is None else self.binds(c),
            "meets": c is not None,
            "best": None if self.best is None else self.best.row(),
            "accurate_cost_s_per_simulated_s": self.accurate_cost,
            "cheaper_than_accurate": self.cheaper_than_accurate,
            "cheapest_rejected_neighbour": None if self.neighbour is None else self.neighbour.row(),
            "neighbours": [e.row() for e in self.neighbours],
            "solver_check": None if self.solver_check is None else self.solver_check.row(),
            "unstable": [e.row() for e in self.unstable],
            "front": {k: [e.row() for e in v] for k, v in self.front.items()},
            "per_step_cost_s": dict(self.per_step_cost), "cost_source": self.cost_source,
            "per_iteration_cost_s": self.per_iteration_cost,
            "per_step_base_cost_s": dict(self.base_cost),
            "solver_iterations_per_step": None if c is None else c.solver_iterations,
            "solver_grid": [list(g) for g in self.solver_grid],
            "timestep_grid": list(self.grid), "refsafe": self.refsafe_on,
            "reference_error": self.reference_error,
            "tuned_mjcf": self.tuned_mjcf, "tuned_files": list(self.tuned_files),
            "diff": self.diff,
            "revalidation": self.revalidation, "evaluations": len(self.evaluations),
            "cases": self.cases, "duration": self.duration, "wall_s": self.wall,
            "warnings": list(self.warnings), "headline": self.headline,
        }


def _rank(e: Evaluation) -> tuple:
    return (0 if e.meets else 1, e.ratio)


def _tolerance_words(tolerance: Mapping, units: Mapping) -> str:
    groups: dict = {}
    for v, t in tolerance.items():
        if t is not None:
            groups.setdefault((t, units[v]), []).append(v)
    if len(groups) == 1:
        (t, u), _ = next(iter(groups.items()))
        return f"{t:g} {u}"
    return ", ".join(f"{t:g} {u} ({', '.join(vs)})" for (t, u), vs in groups.items())


def timestep_grid(sample_period: float) -> list[float]:
    return [sample_period / k for k in GRID_DIVISORS]


# ----------------------------------------------------------------------------- models
@dataclass(frozen=True)
class _FileSettings:
    timestep: float
    integrator: str
    solref: np.ndarray         # neq x 2
    solimp: np.ndarray         # neq x 5
    solver_tolerance: float
    iterations: int
    refsafe: bool
    names: list


def _file_settings(mechanism, params) -> _FileSettings:
    import mujoco
    model = mechanism.plant.mjcf_spec(params).compile()
    integ = mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_").lower()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, k) or ""
             for k in range(model.neq)]
    return _FileSettings(float(model.opt.timestep), integ, np.array(model.eq_solref),
                         np.array(model.eq_solimp), float(model.opt.tolerance),
                         int(model.opt.iterations),
                         not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_REFSAFE, names)


def mujoco_model_of(mechanism, params, s: Settings):
    """The file's MuJoCo model at settings `s` (MjSpec edits of the file, compiled)."""
    import mujoco
    spec = mechanism.plant.mjcf_spec(params)
    spec.option.timestep = s.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{s.integrator.upper()}")
    spec.option.tolerance = s.solver_tolerance
    spec.option.iterations = s.iterations
    for k, eq in enumerate(spec.equalities):
        ref, imp = s.equality(k)
        eq.solref = list(ref)
        eq.solimp = list(imp)
    return spec.compile()


def _cost_key(mechanism) -> str:
    from ..versions import version_of
    from .tune_edit import model_texts
    # Every file of the model (its <include>d files too): an edit to one changes the cost.
    text = b"".join(t.encode() for t in model_texts(mechanism.hints.source))
    return hashlib.sha256(text + (version_of("mujoco") or "").encode()).hexdigest()[:24]


def _niter(data) -> int:
    """The constraint solver's iterations in the last solve, summed over its islands."""
    return int(np.sum(data.solver_niter[:max(1, int(data.nisland))]))


@dataclass(frozen=True)
class CostModel:
    """Seconds of one core per mj_step of each integrator on this model: ``step`` the
    measured per-step cost at the file's settings, ``niter`` the mean solver iterations per
    solve during that timing, ``per_iteration`` the measured cost of one solver iteration.
    A candidate's cost per simulated second is (step - per_iteration x niter x solves +
    per_iteration x its own iterations x solves) / dt."""

    step: dict
    niter: dict
    per_iteration: float

    def base(self, integ: str) -> float:
        """The per-step cost with no solver iteration (never below zero)."""
        solves = SOLVES_PER_STEP.get(integ, 1)
        return max(0.0, self.step[integ] - self.per_iteration * self.niter[integ] * solves)

    def cost(self, integ: str, timestep: float, iterations: float) -> float:
        solves = SOLVES_PER_STEP.get(integ, 1)
        return (self.base(integ) + self.per_iteration * iterations * solves) / timestep

    def lower_bound(self, integ: str, timestep: float) -> float:
        """The cost with no solver iteration at all: what no solver setting can go below."""
        return self.base(integ) / timestep


def _start_data(mechanism, params, model, start_row, law=None):
    import mujoco
    data = mujoco.MjData(model)
    qpos, qvel, act = mujoco_state(mechanism, params, model, start_row[None, :])
    data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
    if model.na:
        data.act[:] = act[0]
    if law is not None and len(mechanism.plant.actuators):
        from ..mechanisms.state_map import ids_of
        ids = ids_of(model, mujoco.mjtObj.mjOBJ_ACTUATOR, mechanism.plant.actuators,
                     "actuator", mechanism)
        data.ctrl[ids] = np.asarray(law.values, dtype=float)
    return data


def solver_iterations(mechanism, params, model, start_row: np.ndarray, law,
                      duration: float) -> tuple[float, int]:
    """The mean solver iterations per step of `model` and the most in one step: a plain
    ``mj_step`` loop of one MjData from `start_row` with the held controls of `law`, over
    `duration` (deterministic: MuJoCo is)."""
    import mujoco
    data = _start_data(mechanism, params, model, start_row, law)
    n = max(1, int(round(duration / model.opt.timestep)))
    counts = np.empty(n)
    for k in range(n):
        mujoco.mj_step(model, data)
        counts[k] = _niter(data)
    return float(np.mean(counts)), int(counts.max())


def _time_steps(mechanism, params, model, start_row, steps: int = 400,
                repeats: int = 5) -> tuple[float, float]:
    """(the fastest of `repeats` timings of `steps` mj_step, s per step; the mean solver
    iterations over those steps)."""
    import mujoco
    best, counts = np.inf, []
    for _ in range(repeats):
        data = _start_data(mechanism, params, model, start_row)
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        best = min(best, (time.perf_counter() - t0) / steps)
    data = _start_data(mechanism, params, model, start_row)
    for _ in range(steps):
        mujoco.mj_step(model, data)
        counts.append(_niter(data))
    return best, float(np.mean(counts))


#: The iteration caps of the per-iteration timing (at solver tolerance 0, so each runs to
#: its cap or to the solver's own stall).
_ITERATION_TIMING = (4, 24)


def cost_model(mechanism, params, start_row: np.ndarray, file: _FileSettings,
               integrators=INTEGRATORS, *, refresh: bool = False) -> tuple[CostModel, str]:
    """The :class:`CostModel` of this model: each integrator's per-step cost (one MjData,
    one thread, at the file's timestep and settings, from the region's first start; the
    fastest of five timings of 400 steps) and the mean solver iterations in it, and the
    cost of one solver iteration (the file's integrator at solver tolerance 0 with caps
    :data:`_ITERATION_TIMING`: the difference of the two timings over the difference of
    their iteration counts), read from the cache where this file and MuJoCo version were
    measured before. Returns (the model, 'measured' or 'cached FILE')."""
    path = cache_dir() / "tune-costs" / f"{_cost_key(mechanism)}.json"
    cached = {}
    if path.is_file() and not refresh:
        try:
            cached = json.loads(path.read_text())
        except (OSError, ValueError):
            cached = {}
    steps, niters = cached.get("step", {}), cached.get("niter", {})
    missing = [i for i in integrators if i not in steps or i not in niters]
    per_iteration = cached.get("per_iteration")
    if not missing and per_iteration is not None:
        return (CostModel({i: float(steps[i]) for i in integrators},
                          {i: float(niters[i]) for i in integrators}, float(per_iteration)),
                f"cached {path}")

    def file_model(integ, **solver):
        s = Settings(integ, file.timestep, tuple(file.solref[0]) if len(file.solref) else
                     (0.02, 1.0), tuple(file.solimp[0]) if len(file.solimp) else
                     (0.9, 0.95, 0.001, 0.5, 2.0),
                     solver.get("tolerance", file.solver_tolerance),
                     solver.get("iterations", file.iterations))
        model = mujoco_model_of(mechanism, params, s)
        # Every equality as the file has it: the cost of the file's own constraints.
        model.eq_solref[:] = file.solref
        model.eq_solimp[:] = file.solimp
        return model

    for integ in missing:
        steps[integ], niters[integ] = _time_steps(mechanism, params, file_model(integ),
                                                  start_row)
    if per_iteration is None:
        integ = file.integrator if file.integrator in INTEGRATORS else "euler"
        (t1, n1), (t2, n2) = (
            _time_steps(mechanism, params, file_model(integ, tolerance=0.0, iterations=k),
                        start_row) for k in _ITERATION_TIMING)
        solves = SOLVES_PER_STEP.get(integ, 1)
        # No iterations to time (no constraint rows, or a solver that stops at once): the
        # solver costs nothing the timestep does not already carry.
        per_iteration = max(0.0, (t2 - t1) / ((n2 - n1) * solves)) if n2 - n1 >= 1 else 0.0
    cached = {"step": steps, "niter": niters, "per_iteration": per_iteration}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(cached, indent=1, sort_keys=True))
        os.replace(tmp, path)
    except OSError:
        pass
    return (CostModel({i: float(steps[i]) for i in integrators},
                      {i: float(niters[i]) for i in integrators}, float(per_iteration)),
            "measured")


def per_step_costs(mechanism, params, start_row: np.ndarray, file: _FileSettings,
                   integrators=INTEGRATORS, *, refresh: bool = False) -> tuple[dict, str]:
    """Seconds per ``mj_step`` of each integrator on this model at the file's settings
    (:func:`cost_model`'s ``step``). Returns (costs, 'measured' or 'cached FILE')."""
    model, source = cost_model(mechanism, params, start_row, file, integrators,
                               refresh=refresh)
    return dict(model.step), source


def _wall_per_second(mechanism, params, s: Settings, start_row: np.ndarray) -> float:
    """Measured wall time of one core per simulated second at `s` (one MjData, 1 s or 2000
    steps, the fastest of three)."""
    import mujoco
    model = mujoco_model_of(mechanism, params, s)
    data = mujoco.MjData(model)
    qpos, qvel, act = mujoco_state(mechanism, params, model, start_row[None, :])
    n = int(min(2000, max(1, round(1.0 / s.timestep))))
    best = np.inf
    for _ in range(3):
        data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
        if model.na:
            data.act[:] = act[0]
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(model, data)
        best = min(best, (time.perf_counter() - t0) / (n * s.timestep))
    return float(best)


# ----------------------------------------------------------------------------- search
class _Search:
    """The reference computed once; MuJoCo per candidate, each evaluated once."""

    def __init__(self, config: SweepConfig, tolerance, loop_tolerance, costs, progress):
        self.config = config
        self.m = config.mechanism
        self.params = config.params
        self.tolerance = tolerance
        self.loop_tolerance = loop_tolerance
        self.costs = costs
        self.progress = progress
        _, _, x = prepare(config)
        self.start = mujoco_start(config, x)
        law = config.law
        # The same held controls over the sample period: every grid step divides it.
        self.law = None if law is None else HeldInputs(law.values, config.sample_period,
                                                       law.lo, law.hi)
        ref = reduced_levels(config, "redundant", config.reduced_params, x, law)
        self.reference = ref[-1]
        self.ref_running = running_samples(ref)
        self.compared = list(self.m.defaults.compared)
        self.cols = [self.m.column[v] for v in self.compared]
        both = self.ref_running[:, :, None]
        d = np.where(both, np.abs(ref[0].z - ref[1].z), 0.0)[:, :, self.cols]
        # RK4/ETDRK4 order 4: the finer run's error is the difference over 2^4 - 1.
        self.reference_error = float(d.max() / 15.0) if d.size else 0.0
        self.done: dict = {}

    def evaluate(self, s: Settings, stage: str = "grid") -> Evaluation:
        key = s
        if key in self.done:
            return self.done[key]
        model = mujoco_model_of(self.m, self.params, s)
        raised = tuple(f"{n} {given:g} -> {used:g}" for n, given, used in refsafe_raises(model))
        tr = simulate_mujoco(self.m, self.params, self.start, duration=self.config.duration,
                             sample_period=self.config.sample_period,
                             setup=MujocoSetup(s.timestep, s.integrator), law=self.law,
                             model=model, nthread=self.config.nthread)
        niter, most = solver_iterations(self.m, self.params, model, self.start[0], self.law,
                                        self.config.duration)
        cost = self.costs.cost(s.integrator, s.timestep, niter)
        ref = self.reference
        # A case fails alone where either side fails and the other does not fail alike
        # (the pair's failed_side, which validate's passes() rejects): MuJoCo's failure, or
        # the exact model's (a limit, a singularity) that MuJoCo does not share.
        tr_fail = tr.failure.astype(str) != ""
        ref_fail = np.asarray(ref.failure).astype(str) != ""
        same = tr_fail & ref_fail & (np.asarray(ref.failure).astype(str)
                                     == tr.failure.astype(str))
        alone = (tr_fail | ref_fail) & ~same
        both = running_samples([tr]) & self.ref_running
        dz = np.where(both[:, :, None], np.abs(tr.z[:, :, self.cols] - ref.z[:, :, self.cols]),
                      0.0)
        per_case = dz.max(axis=1) if dz.shape[1] else np.zeros((len(dz), len(self.cols)))
        disc = {v: float(per_case[:, j].max()) for j, v in enumerate(self.compared)}
        res = np.where(both, tr.residual, 0.0)
        loop = float(np.nanmax(res)) if res.size else 0.0
        ratios = {v: disc[v] / t for v, t in self.tolerance.items() if t is not None}
        worst_var = max(ratios, key=ratios.get) if ratios else self.compared[0]
        ratio = max([ratios[worst_var], loop / self.loop_tolerance])
        case_ratio = np.max([per_case[:, j] / self.tolerance[v]
                             for j, v in enumerate(self.compared)
                             if self.tolerance.get(v) is not None], axis=0)
        worst_case = int(np.argmax(case_ratio))
        if alone.any():
            first = int(np.flatnonzero(alone)[0])
            label = (str(tr.failure[first]) if tr_fail[first] else
                     f"the exact model's {ref.failure[first]}")
            kind = "unstable" if label.split(":")[0] in UNSTABLE else "fails"
            status = f"{kind}: {label} in {int(alone.sum())} of {len(alone)} cases"
            ratio = np.inf
            worst_case = int(np.flatnonzero(alone)[0])
        elif not all(np.isfinite(list(disc.values()))):
            status, ratio = "unstable: nan", np.inf
        elif any(disc[v] > t for v, t in self.tolerance.items() if t is not None):
            status = "beyond tolerance"
        elif loop > self.loop_tolerance:
            status = "loop open"
        else:
            status = "meets"
        e = Evaluation(s, cost, disc, loop, status, float(ratio), worst_var, worst_case,
                       raised, stage, niter, most)
        self.done[key] = e
        if self.progress is not None:
            self.progress(e)
        return e


def _floored(file: _FileSettings, integ: str) -> bool:
    """Whether MuJoCo's refsafe raises an equality's solref below 2 dt: with the flag on,
    under every integrator but discrete (which leaves equality rows as authored)."""
    return file.refsafe and integ != "discrete"


def _solref_ladder(file: _FileSettings, dt: float, integ: str) -> list[tuple]:
    base = float(np.max(file.solref[:, 0])) if len(file.solref) else 0.02
    ratio = float(file.solref[0, 1]) if len(file.solref) else 1.0
    if base <= 0:           # a file in direct stiffness/damping: the default's ladder
        base = 0.02
    values = [base * f for f in SOLREF_FACTORS]
    if _floored(file, integ):
        values = sorted({max(v, 2 * dt) for v in values}, reverse=True)
    out = []
    for v in values:
        if not any(np.isclose(v, o[0], rtol=1e-9) for o in out):
            out.append((float(v), ratio))
    return out


def _solimp_ladder(file: _FileSettings) -> list[tuple]:
    own = tuple(float(v) for v in file.solimp[0]) if len(file.solimp) else (
        0.9, 0.95, 0.001, 0.5, 2.0)
    out = [own]
    for dmin, dmax in SOLIMP_LADDER:
        if dmin > own[0] or dmax > own[1]:
            out.append((max(dmin, own[0]), max(dmax, own[1])) + own[2:])
    return out


def tune(config: SweepConfig, *, import_options: Mapping | None = None,
         loop_tolerance: float = DEFAULT_LOOP_TOLERANCE, write: str | Path | None = None,
         integrators=INTEGRATORS, revalidate: bool = True,
         progress: Callable[[Evaluation], None] | None = None) -> TuneResult:
    """Search the settings of the MJCF behind ``config.mechanism`` (an imported file), with
    the tolerance ``config.tolerance`` (variable -> rad or m) and `loop_tolerance` (m);
    with a setting meeting them, write the tuned file to `write` (default FILE.tuned.xml)
    and, with `revalidate`, run validate's sweep of that file at its own settings on the
    same cases. `import_options` are the file's import options (key, independent, ctrl,
    region) for that re-validation. Nothing is written when nothing meets."""
    t_start = time.perf_counter()
    m = config.mechanism
    source = m.hints.source
    if not source or m.plant.file_setup is None:
        raise TuneError(f"{m.name!r}: `harness tune` tunes an MJCF of your own (--mjcf FILE)",
                        argument="mechanism")
    if not (np.isfinite(loop_tolerance) and loop_tolerance > 0):
        raise TuneError(f"{loop_tolerance!r}: the loop tolerance is a length in m > 0",
                        argument="loop_tolerance")
    bad = [i for i in integrators if i not in INTEGRATORS]
    if bad or not integrators:
        raise TuneError(f"{','.join(bad) or '(none)'}: the integrators searched are "
                        f"{', '.join(INTEGRATORS)}", argument="integrators")
    src = Path(source)
    target = Path(write) if write is not None else src.with_name(src.stem + ".tuned.xml")
    if target.resolve() == src.resolve():
        raise TuneError(f"{str(target)!r}: is the file being tuned; name another",
                        argument="write")
    if target.is_dir() or not target.parent.is_dir():
        raise TuneError(f"{str(target)!r}: not a file in an existing directory",
                        argument="write")
    params = config.params
    file = _file_settings(m, params)
    units = {v: m.variable(v).unit for v in m.defaults.compared}
    tolerance = {v: config.tolerance.get(v) for v in units}
    if not any(t is not None for t in tolerance.values()):
        raise TuneError(f"no compared variable ({', '.join(units)}) has a tolerance: "
                        "nothing to tune against", argument="tolerance")
    # The edit is checked before the search: an equality the files' text does not hold, an
    # unreadable include or a copy that would overwrite a file of the model is refused.
    # (Every element tune may set is given a value here, so that each file concerned is
    # checked; the tuned model writes only those whose values change.)
    edit_mjcf_files(src, target, {"timestep": "0"},
                    {k: {"solref": "0"} for k in range(len(file.names))}, file.names)
    order = sorted(integrators, key=INTEGRATORS.index)
    probe = _Search(config, tolerance, loop_tolerance, {}, progress)
    model_of_cost, cost_source = cost_model(m, params, probe.start[0], file, order)
    probe.costs = model_of_cost
    costs = dict(model_of_cost.step)
    search = probe
    rk4 = costs["rk4"] if "rk4" in costs else cost_model(
        m, params, search.start[0], file, ("rk4",))[0].step["rk4"]
    accurate_cost = rk4 / config.dt
    grid = timestep_grid(config.sample_period)
    solimps = _solimp_ladder(file)
    solver = (file.solver_tolerance, file.iterations)
    best_per_integrator: dict[str, Evaluation] = {}
    # Every (integrator, timestep) in increasing cost: the first that meets is the
    # cheapest; the front goes on to FRONT_REACH times its cost (or the accurate cost),
    # each integrator's line ending where it meets.
    pairs = sorted(((costs[i] / dt, order.index(i), i, dt) for i in order for dt in grid))
    ended: set = set()
    reach = accurate_cost
    for cost, _, integ, dt in pairs:
        if cost > reach:
            break
        if integ in ended:
            continue
        at_dt = [search.evaluate(Settings(integ, dt, ref, imp, *solver))
                 for ref in _solref_ladder(file, dt, integ) for imp in solimps]
        best = min(at_dt, key=_rank)
        if integ not in best_per_integrator or _rank(best) < _rank(best_per_integrator[integ]):
            best_per_integrator[integ] = best
        if best.meets:
            ended.add(integ)
            reach = min(reach, FRONT_REACH * cost)
    warnings = []
    _search_solver(search, file, model_of_cost)
    if not any(e.meets for e in search.done.values()):
        # The solver's own tolerance may be what is left: the best of each integrator with
        # a tight solver.
        for e in sorted(best_per_integrator.values(), key=_rank):
            if np.isfinite(e.ratio):
                search.evaluate(replace(e.settings, solver_tolerance=TIGHT_SOLVER[0],
                                        iterations=max(TIGHT_SOLVER[1], file.iterations)),
                                stage="solver")
    meeting = [e for e in search.done.values() if e.meets]
    chosen = choose(meeting, file)
    finite = [e for e in search.done.values() if np.isfinite(e.ratio)]
    best = min(finite, key=lambda e: e.ratio) if finite else None
    neighbours, neighbour = [], None
    if chosen is not None and len(file.names) > 1:
        chosen = _refine_per_equality(search, chosen, file)
    solver_check = None
    if chosen is not None:
        # Does the solver set any of it? The chosen settings again with a tight solver.
        tight = replace(chosen.settings, solver_tolerance=TIGHT_SOLVER[0],
                        iterations=max(TIGHT_SOLVER[1], file.iterations))
        if tight != chosen.settings:
            solver_check = search.evaluate(tight, stage="solver check")
        neighbours = _neighbours(search, chosen, file, grid, solimps, order, costs)
        failing = [e for e in neighbours if not e.meets]
        neighbour = min(failing, key=lambda e: (e.cost, -e.ratio)) if failing else None
    limits_note = limit_event_warning(search.reference.events, "tune")
    if limits_note:
        warnings.append(limits_note)
    if search.reference_error > 0.01 * min(t for t in tolerance.values() if t is not None):
        warnings.append(f"the exact model's own error estimate {search.reference_error:.3g} is "
                        "more than 1 % of the tolerance: the discrepancies carry it")
    result = TuneResult(
        mjcf=str(src), tolerance=tolerance, units=units, loop_tolerance=loop_tolerance,
        per_step_cost=costs, cost_source=cost_source, reference_error=search.reference_error,
        chosen=chosen, best=best, accurate_cost=accurate_cost, neighbour=neighbour,
        neighbours=neighbours, evaluations=list(search.done.values()),
        equality_names=list(file.names), grid=grid, refsafe_on=file.refsafe,
        cases=len(search.start), duration=float(config.duration), warnings=warnings,
        solver_check=solver_check, per_iteration_cost=model_of_cost.per_iteration,
        base_cost={i: model_of_cost.base(i) for i in order}, solver_grid=_solver_grid(file))
    if chosen is not None:
        result.wall_s_per_simulated_s = _wall_per_second(m, params, chosen.settings,
                                                         search.start[0])
        edited = edit_mjcf_files(src, target, *_edits(chosen.settings, file))
        _write_all(edited)
        result.tuned_mjcf = str(target)
        result.tuned_files = [str(e.target) for e in edited]
        result.diff = "".join(mjcf_diff(e.before, e.after, str(e.source), str(e.target))
                              for e in edited)
        if revalidate:
            result.revalidation = revalidate_file(config, target, dict(import_options or {}),
                                                  tolerance, loop_tolerance)
    result.wall = time.perf_counter() - t_start
    return result


def _write_all(edited) -> None:
    """The tuned files written so that none is left half-written: each to a temporary name
    beside it, then, once all are written, each renamed into place (a failure writing
    them removes the temporaries and leaves no tuned file)."""
    temps = []
    # The included copies are renamed into place first and the main file last: until the
    # main file is in place no tuned model refers to any copy, so a failure part-way leaves
    # no half set under the main file's name (only copies nothing includes yet, removed).
    order = list(edited[1:]) + list(edited[:1])
    placed = []
    e = order[0] if order else None
    try:
        for e in order:
            tmp = e.target.with_name(f".{e.target.name}.{os.getpid()}.tmp")
            temps.append(tmp)
            # newline="": every byte as the edit has it (a CRLF file stays CRLF).
            tmp.write_text(e.after, encoding="utf-8", newline="")
        for e, tmp in zip(order, temps):
            existed = e.target.exists()
            os.replace(tmp, e.target)
            if not existed:
                placed.append(e.target)
    except Exception as exc:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        # The main file (renamed last) did not land: the new copies renamed before it
        # belong to no model and are removed.
        for p in placed:
            p.unlink(missing_ok=True)
        raise TuneError(f"{e.target}: cannot write the tuned file "
                        f"({getattr(exc, 'strerror', None) or exc})", argument="write") from None


#: Costs within this share of the cheapest meeting cost are ties: measured per-step costs
#: of integrators this close (euler and implicitfast) can swap order on another machine.
COST_TIE = 0.02


def choose(meeting: list[Evaluation], file: _FileSettings) -> Evaluation | None:
    """The chosen settings among those that meet: of those costing within :data:`COST_TIE`
    of the cheapest, the first integrator in :data:`INTEGRATORS`'s fixed order, then the
    largest margin; then (equal margins) the file's own solver (a solver setting is
    written only where it gains), the cheaper, the softer solref."""
    if not meeting:
        return None
    cheapest = min(e.cost for e in meeting)
    ties = [e for e in meeting if e.cost <= cheapest * (1 + COST_TIE)]
    return min(ties, key=lambda e: (INTEGRATORS.index(e.settings.integrator), e.ratio,
                                    _solver_changed(e.settings, file), e.cost,
                                    -e.settings.solref[0]))


def _solver_changed(s: Settings, file: _FileSettings) -> bool:
    return (s.solver_tolerance, s.iterations) != (file.solver_tolerance, file.iterations)


def _solver_grid(file: _FileSettings) -> list[tuple[float, int]]:
    """(tolerance, iterations) searched: :data:`SOLVER_TOLERANCES` and the file's own, by
    :data:`SOLVER_ITERATIONS` and the file's own, the file's pair first."""
    tols = [file.solver_tolerance] + [t for t in SOLVER_TOLERANCES if t != file.solver_tolerance]
    its = [file.iterations] + [k for k in SOLVER_ITERATIONS if k != file.iterations]
    return [(t, k) for t in tols for k in its]


def _search_solver(search: _Search, file: _FileSettings, costs: CostModel) -> None:
    """The solver's tolerance and iterations on the solver grid, at each integrator's
    cheapest meeting setting whose cost with no solver iteration at all could still beat
    the cheapest meeting cost found (cheapest first, the bound rechecked as the cheapest
    falls). An iteration cap at or above the most iterations the setting takes in a step
    runs identically and is not run."""
    meeting = [e for e in search.done.values() if e.meets]
    if not meeting:
        return
    per_integ: dict = {}
    for e in meeting:
        i = e.settings.integrator
        if i not in per_integ or e.cost < per_integ[i].cost:
            per_integ[i] = e
    cheapest = min(e.cost for e in meeting)
    for e in sorted(per_integ.values(),
                    key=lambda e: costs.lower_bound(e.settings.integrator, e.settings.timestep)):
        if costs.lower_bound(e.settings.integrator, e.settings.timestep) >= cheapest:
            break
        for tol, its in _solver_grid(file)[1:]:
            if its < file.iterations and its >= e.max_solver_iterations:
                continue
            trial = search.evaluate(replace(e.settings, solver_tolerance=tol, iterations=its),
                                    stage="solver")
            if trial.meets:
                cheapest = min(cheapest, trial.cost)


def _edits(s: Settings, file: _FileSettings) -> tuple[dict, dict, list]:
    """The attributes the tuned file sets: <option>'s where they differ from the file's,
    and each equality's solref/solimp where its own differ."""
    option = {}
    if not np.isclose(s.timestep, file.timestep, rtol=1e-12, atol=0):
        option["timestep"] = format_number(s.timestep)
    if s.integrator != file.integrator:
        option["integrator"] = MJCF_INTEGRATOR[s.integrator]
    if s.solver_tolerance != file.solver_tolerance:
        option["tolerance"] = format_number(s.solver_tolerance)
    if s.iterations != file.iterations:
        option["iterations"] = str(int(s.iterations))
    equalities = {}
    for k in range(len(file.names)):
        ref, imp = s.equality(k)
        values = {}
        if not np.allclose(ref, file.solref[k], rtol=1e-12, atol=0):
            values["solref"] = " ".join(format_number(v) for v in ref)
        if not np.allclose(imp, file.solimp[k], rtol=1e-12, atol=0):
            values["solimp"] = " ".join(format_number(v) for v in imp)
        if values:
            equalities[k] = values
    return option, equalities, list(file.names)


def _refine_per_equality(search: _Search, chosen: Evaluation, file: _FileSettings) -> Evaluation:
    """Each equality in turn returned to the file's own solref/solimp, kept where the
    tolerance still holds (a deterministic order: the file's)."""
    current = chosen
    for k in range(len(file.names)):
        own = (tuple(float(v) for v in file.solref[k]), tuple(float(v) for v in file.solimp[k]))
        if own == current.settings.equality(k):
            continue
        per = tuple(p for p in current.settings.per_equality if p[0] != k) + ((k, *own),)
        trial = search.evaluate(replace(current.settings, per_equality=tuple(sorted(per))),
                                stage="per-equality")
        # Kept only where it still meets at no extra cost: returning a loop to its own
        # settings must not make the choice dearer. At equal cost it is kept (the smaller
        # edit) even with less margin: the trial is the file's own, and a margin
        # tie-break would refuse nearly every return (the two-loop test: equal cost,
        # margin 0.50 against 0.63).
        if trial.meets and trial.cost <= current.cost:
            current = trial
    return current


def _neighbours(search: _Search, chosen: Evaluation, file: _FileSettings, grid, solimps,
                order, costs) -> list[Evaluation]:
    """The settings one grid step cheaper or looser than `chosen` in one coordinate: the
    next coarser timestep, the next softer solref, the next looser solimp, the next
    cheaper integrator (by per-step cost), each evaluated."""
    s = chosen.settings
    out = []
    k = min(range(len(grid)), key=lambda j: abs(grid[j] - s.timestep))
    if k > 0:
        coarser = grid[k - 1]
        ref = (max(s.solref[0], 2 * coarser) if _floored(file, s.integrator) else s.solref[0],
               s.solref[1])
        out.append(replace(s, timestep=coarser, solref=ref))
    ladder = _solref_ladder(file, s.timestep, s.integrator)
    j = next((i for i, r in enumerate(ladder) if np.isclose(r[0], s.solref[0])), None)
    if j is not None and j > 0:
        out.append(replace(s, solref=ladder[j - 1]))
    i = next((i for i, imp in enumerate(solimps) if np.allclose(imp, s.solimp)), None)
    if i is not None and i > 0:
        out.append(replace(s, solimp=solimps[i - 1]))
    # The next looser solver tolerance of the grid, and the next lower iteration cap.
    looser = sorted(t for t in {file.solver_tolerance, *SOLVER_TOLERANCES}
                    if t > s.solver_tolerance)
    if looser:
        out.append(replace(s, solver_tolerance=looser[0]))
    fewer = sorted(k for k in {file.iterations, *SOLVER_ITERATIONS} if k < s.iterations)
    if fewer:
        out.append(replace(s, iterations=fewer[-1]))
    cheaper = [g for g in sorted(order, key=lambda g: costs[g]) if costs[g] < costs[s.integrator]]
    if cheaper:
        out.append(replace(s, integrator=cheaper[-1]))
    return [search.evaluate(n, stage="neighbour") for n in out]


def revalidate_file(config: SweepConfig, path: Path, import_options: dict, tolerance,
                    loop_tolerance: float) -> dict:
    """validate's sweep of the tuned file at its own settings, on the same cases (sampler,
    seed, duration, sample period): whether ``mujoco_file~redundant`` keeps every case
    within the tolerance and the loops within `loop_tolerance`."""
    from ..mechanisms import register
    from ..mechanisms.from_mjcf import mjcf_mechanism
    from ..pipeline import verdicts
    from ..pipeline.verdicts import FILE_MODEL
    from ..comparison import pair_key
    from .validate import run_validation
    t0 = time.perf_counter()
    tuned = register(mjcf_mechanism(path, **import_options))
    tcfg = SweepConfig(
        mechanism=tuned, params=tuned.model.presets[tuned.model.default_preset],
        params_label=config.params_label, cases=config.cases, sampler=config.sampler,
        seed=config.seed, ics=config.ics, ics_label=config.ics_label,
        duration=config.duration, sample_period=config.sample_period,
        models=("mujoco", "mujoco_file", "redundant"), tolerance=tolerance,
        assemble=getattr(config, "assemble", False), nthread=config.nthread,
        chunk_size=config.cases).preflight()
    result = run_validation(tcfg)
    pf = result.pairs[pair_key(FILE_MODEL, "redundant")]
    idx = result.finished
    # validate's own rule of the exit code (passes: within the tolerance and no side
    # failing alone), so that "meets" agrees with the printed command's exit code.
    ok = verdicts.passes(pair_key(FILE_MODEL, "redundant"), pf, tolerance)
    n_within = int(np.sum(ok[idx]))
    fs = result.file_settings
    loop = float(fs.file_loop_opening) if fs is not None else float("nan")
    by_unit = ({u: {"variable": f.variable, "max": f.file, "tolerance": f.tolerance}
                for u, f in fs.by_unit.items()} if fs is not None else {})
    meets = n_within == len(idx) == config.cases and loop <= loop_tolerance
    opts = "".join(
        f" --{k} {','.join(v) if k == 'independent' else ','.join(f'{a}={b:g}' for a, b in v.items()) if isinstance(v, dict) else v}"
        for k, v in import_options.items())
    tol = ",".join(f"{v}={t:g}" for v, t in tolerance.items() if t is not None)
    command = (f"harness validate --mjcf {path}{opts} --cases {config.cases} --sampler "
               f"{config.sampler} --seed {config.seed} --duration {config.duration:g} --sample "
               f"{config.sample_period:g} --tolerance {tol} --gate exact,file"
               + (" --assemble" if getattr(config, "assemble", False) else ""))
    return {"meets": bool(meets), "command": command, "within_tolerance": n_within, "passing": n_within, "cases": int(len(idx)),
            "discrepancy": by_unit, "loop_opening": loop,
            "file_plant": tcfg.mechanism.plant.file_setup.description,
            "sentence": fs.sentence if fs is not None else "",
            "wall_s": time.perf_counter() - t0}
