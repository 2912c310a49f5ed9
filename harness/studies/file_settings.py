"""What a validate run says about MuJoCo at a file's own settings (a mechanism with a
``file_setup``, such as an imported MJCF): how far its loops open, how far its motion
strays from the exact model and how that falls with the timestep at the file's solref
(its work-precision line), against the harness's accurate setup.

Every figure is a largest value over the finished cases and the samples both models
ran (a case stops being compared when either fails): |F(q)| in the constraints' own
units (metres for a ``connect``), the discrepancy in the unit of the variable named.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..comparison import pair_key
from ..pipeline.verdicts import GATED_PAIR

__all__ = ["FileSettingsFindings", "file_settings_findings"]


@dataclass(frozen=True)
class WorkPrecisionLine:
    """One MuJoCo setup's levels: timesteps (s), steps per simulated second, and the
    largest |d| of `variable` against the redundant model extrapolated to zero step."""

    setup: str
    timesteps: list[float]
    steps_per_second: list[float]
    max_discrepancy: list[float]


@dataclass(frozen=True)
class FileSettingsFindings:
    variable: str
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
        u = self.unit
        text = (f"At the file's settings the loops open by {self.file_loop_opening:.3g} (max "
                f"|F(q)|, in the constraints' units: m for a connect) and the motion differs by "
                f"{self.file_discrepancy:.3g} {u} in {self.variable} within {self.horizon:g} s; "
                f"at dt = {self.accurate_timestep:g} s with solref = "
                f"({self.accurate_solref:g}, 1) it differs by {self.accurate_discrepancy:.3g} "
                f"{u} (loops open by {self.accurate_loop_opening:.3g}).")
        floor, line = self.floor, next((ln for ln in self.lines if ln.setup == "file"), None)
        if floor is not None:
            refined = 2 ** (len(line.timesteps) - 1)
            pure = refined ** -self.file_order
            text += (f" Refining the file's timestep {refined}x keeps {floor:.0%} of that "
                     f"discrepancy (a pure timestep error of order {self.file_order:g} would "
                     f"keep {pure:.0%})"
                     + (": the file's solref, not its timestep, sets most of it."
                        if floor > 2 * pure else "."))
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


def file_settings_findings(result) -> FileSettingsFindings | None:
    """The findings of a validate run (a :class:`~harness.studies.validate.ValidationResult`)
    with a ``mujoco_file`` model (None without one)."""
    cfg = result.config
    m = cfg.mechanism
    key_file, key_acc = pair_key("mujoco_file", "redundant"), GATED_PAIR
    if key_file not in result.pairs or key_acc not in result.pairs:
        return None
    idx = result.finished
    var = m.worst_by
    unit = m.variable(var).unit
    lines = []
    for name, setups, label in (("mujoco_file", cfg.file_setups, "file"),
                                ("mujoco", cfg.mujoco_setups, "accurate")):
        errs = result.level_errors.get(name, {}).get(var)
        if errs is None:
            continue
        dts = [s.timestep for s in setups]
        lines.append(WorkPrecisionLine(label, dts, [1.0 / h for h in dts],
                                       [_largest(errs[idx, k]) for k in range(len(dts))]))
    acc_dt = cfg.mujoco_timesteps[-1]
    return FileSettingsFindings(
        variable=var, unit=unit, horizon=float(cfg.duration),
        file_description=m.plant.file_setup.description, file_order=m.plant.file_setup.order,
        file_loop_opening=_largest(result.outcomes["mujoco_file"].max_residual[idx]),
        file_discrepancy=_largest(result.pairs[key_file].variables[var].max[idx]),
        accurate_description=cfg.plant_setup.description,
        accurate_timestep=acc_dt, accurate_solref=m.plant.solref_steps * acc_dt,
        accurate_loop_opening=_largest(result.outcomes["mujoco"].max_residual[idx]),
        accurate_discrepancy=_largest(result.pairs[key_acc].variables[var].max[idx]),
        file_verdicts=_verdicts(result.pairs[key_file], idx),
        accurate_verdicts=_verdicts(result.pairs[key_acc], idx),
        lines=lines)
