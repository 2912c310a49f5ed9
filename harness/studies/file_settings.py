"""What a validate run says about MuJoCo at a file's own settings (a mechanism with a
``file_setup``, such as an imported MJCF): how far its loops open, how far its motion
strays from the exact model and how that falls with the timestep at the file's solref
(its work-precision line), against the harness's accurate setup.

Every figure is a largest value over the finished cases and the samples both models
ran (a case stops being compared when either fails): |F(q)| in the constraints' own
units (metres for a ``connect``), the discrepancy in the unit of the variable named.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..comparison import pair_key, worst_by_unit
from ..pipeline import verdicts
from ..pipeline.verdicts import FILE_MODEL, GATED_PAIR

__all__ = ["FileSettingsFindings", "UnitFindings", "WorkPrecisionLine", "file_settings_findings"]


@dataclass(frozen=True)
class WorkPrecisionLine:
    """One MuJoCo setup's levels in one unit: timesteps (s), steps per simulated second,
    and per level the largest |d| of any compared variable of `unit` against the
    redundant model extrapolated to zero step; `variable` is the one worst at the
    coarsest level."""

    setup: str
    timesteps: list[float]
    steps_per_second: list[float]
    max_discrepancy: list[float]
    unit: str = ""
    variable: str = ""


@dataclass(frozen=True)
class UnitFindings:
    """The worst compared variable of one unit at each setup: its name and largest |d|
    at the file's settings and at the accurate ones, and the tolerance of that unit's
    variables (None: none)."""

    variable: str
    file: float
    accurate: float
    accurate_variable: str
    tolerance: float | None
    #: The unit's tolerances as the sentence gives them: "0.001 rad", or per variable
    #: where they differ ("hip_L 0.001 rad, knee_L 0.002 rad"; '' where none has one).
    tolerance_text: str = ""


@dataclass(frozen=True)
class FileSettingsFindings:
    variable: str                  # the worst variable of the first unit (by_unit's first)
    unit: str
    horizon: float
    file_description: str
    file_order: float
    file_loop_opening: float
    file_discrepancy: float
    accurate_description: str
    accurate_timestep: float
    accurate_solref: float
    accurate_loop_opening: float
    accurate_discrepancy: float
    file_verdicts: dict
    accurate_verdicts: dict
    lines: list[WorkPrecisionLine]
    #: unit -> the worst variable there (every headline names these, never a first column).
    by_unit: dict = field(default_factory=dict)
    #: Finished cases in which the file's settings keep every bounded variable within its
    #: tolerance (None: no variable has one), of `cases`.
    within_tolerance: int | None = None
    cases: int = 0
    #: What MuJoCo's refsafe did to the file's equality solref (one line each), if anything.
    refsafe: list = field(default_factory=list)

    @property
    def floor(self) -> float | None:
        """The file line's finest-level discrepancy over its coarsest (near 1: the file's
        solref, not its timestep, sets the error; 2^-p when the timestep does)."""
        line = next((ln for ln in self.lines if ln.setup == "file"), None)
        if line is None or not line.max_discrepancy[0] > 0:
            return None
        return float(line.max_discrepancy[-1] / line.max_discrepancy[0])

    @property
    def sentence(self) -> str:
        worst = "; ".join(f"{f.file:.3g} {u} in {f.variable}" for u, f in self.by_unit.items())
        accurate = "; ".join(f"{f.accurate:.3g} {u} ({f.accurate_variable})"
                             for u, f in self.by_unit.items())
        text = (f"At the file's settings the loops open by {self.file_loop_opening:.3g} (max "
                f"|F(q)|, in the constraints' units: m for a connect) and the motion differs by "
                f"up to {worst} within {self.horizon:g} s; at dt = {self.accurate_timestep:g} "
                f"s with solref = ({self.accurate_solref:g}, 1) it differs by {accurate} "
                f"(loops open by {self.accurate_loop_opening:.3g}).")
        bounded = [f.tolerance_text for f in self.by_unit.values() if f.tolerance_text]
        if self.within_tolerance is not None and bounded:
            tol = ", ".join(bounded)
            text += (f" Held to the tolerance {tol}, the file's settings meet it in "
                     f"{self.within_tolerance} of {self.cases} cases"
                     + (": consistent verdicts there say the step error hides the rest, not "
                        "that the motion is accurate." if self.within_tolerance < self.cases
                        and self.file_verdicts.get("consistent") else "."))
        floor, line = self.floor, next((ln for ln in self.lines if ln.setup == "file"), None)
        if floor is not None:
            refined = 2 ** (len(line.timesteps) - 1)
            pure = refined ** -self.file_order
            text += (f" Refining the file's timestep {refined}x keeps {floor:.0%} of the "
                     f"discrepancy in {line.unit} (a pure timestep error of order "
                     f"{self.file_order:g} would keep {pure:.0%})"
                     + (": the file's solref, not its timestep, sets most of it."
                        if floor > 2 * pure else "."))
        for line in self.refsafe:
            text += f" {line}"
        return text

    def as_dict(self) -> dict:
        out = asdict(self)
        out["sentence"] = self.sentence
        out["floor"] = self.floor
        return out


def _largest(values) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else float("nan")


def _verdicts(pair, idx) -> dict:
    kinds, counts = np.unique(np.asarray(pair.verdict)[idx].astype(str), return_counts=True)
    return {str(k): int(c) for k, c in zip(kinds, counts)}


def _line(label: str, setups, errs: dict, names: list[str], unit: str, idx) -> WorkPrecisionLine:
    """The line of one setup in one unit: per level the worst of `names`."""
    dts = [s.timestep for s in setups]
    per_var = {v: [_largest(errs[v][idx, k]) for k in range(len(dts))] for v in names}
    worst = [max((per_var[v][k] for v in names), key=lambda x: -np.inf if np.isnan(x) else x)
             for k in range(len(dts))]
    first = max(names, key=lambda v: -np.inf if np.isnan(per_var[v][0]) else per_var[v][0])
    return WorkPrecisionLine(label, dts, [1.0 / h for h in dts], worst, unit, first)


def file_settings_findings(result) -> FileSettingsFindings | None:
    """The findings of a validate run (a :class:`~harness.studies.validate.ValidationResult`)
    with a ``mujoco_file`` model (None without one)."""
    cfg = result.config
    m = cfg.mechanism
    key_file, key_acc = pair_key(FILE_MODEL, "redundant"), GATED_PAIR
    if key_file not in result.pairs or key_acc not in result.pairs:
        return None
    idx = result.finished
    compared = list(m.defaults.compared)
    units = {v: m.variable(v).unit for v in compared}
    pf, pa = result.pairs[key_file], result.pairs[key_acc]
    file_max = {v: _largest(pf.variables[v].max[idx]) for v in compared}
    acc_max = {v: _largest(pa.variables[v].max[idx]) for v in compared}
    worst_file, worst_acc = worst_by_unit(file_max, units), worst_by_unit(acc_max, units)
    by_unit = {}
    for unit, (var, value) in worst_file.items():
        own = {v: cfg.tolerance.get(v) for v in compared
               if units[v] == unit and cfg.tolerance.get(v) is not None}
        tols = set(own.values())
        text = (f"{next(iter(tols)):g} {unit}" if len(tols) == 1 else
                ", ".join(f"{v} {t:g} {unit}" for v, t in own.items()))
        acc_var, acc_value = worst_acc.get(unit, (var, float("nan")))
        by_unit[unit] = UnitFindings(var, value, acc_value, acc_var,
                                     max(tols) if len(tols) == 1 else None, text)
    lines = []
    for name, setups, label in ((FILE_MODEL, cfg.file_setups, "file"),
                                ("mujoco", cfg.mujoco_setups, "accurate")):
        errs = result.level_errors.get(name)
        if not errs:
            continue
        for unit in by_unit:
            lines.append(_line(label, setups, errs, [v for v in compared if units[v] == unit],
                               unit, idx))
    head_unit = next(iter(by_unit), units[m.worst_by])
    head = by_unit.get(head_unit)
    variable = head.variable if head else m.worst_by
    within = verdicts.within_tolerance(pf, cfg.tolerance)
    acc_dt = cfg.mujoco_timesteps[-1]
    return FileSettingsFindings(
        variable=variable, unit=head_unit, horizon=float(cfg.duration),
        file_description=m.plant.file_setup.description,
        file_order=m.plant.order_of(m.plant.file_setup.integrator),
        file_loop_opening=_largest(result.outcomes[FILE_MODEL].max_residual[idx]),
        file_discrepancy=file_max[variable],
        accurate_description=cfg.plant_description,
        accurate_timestep=acc_dt, accurate_solref=m.plant.solref_steps * acc_dt,
        accurate_loop_opening=_largest(result.outcomes["mujoco"].max_residual[idx]),
        accurate_discrepancy=acc_max[variable],
        file_verdicts=_verdicts(pf, idx), accurate_verdicts=_verdicts(pa, idx),
        lines=lines, by_unit=by_unit,
        within_tolerance=None if within is None else int(np.sum(within[idx])),
        cases=int(len(idx)), refsafe=list(cfg.refsafe_lines["file"]))
