"""cases.csv and case_health.csv, streamed chunk by chunk and joined in case order at the end
(so the files do not depend on how the sweep was chunked).

cases.csv takes one of two layouts (``Mechanism.cases_layout``, a contract per mechanism):

* ``per_pair``: one row per case and model pair: the initial state (the design's state
  order, each variable under its short name: ``rdot0``), verdict, whether the pair passes
  its testcase (``passes``, the gate's rule: ``harness.pipeline.verdicts.passes``) and
  stays within the tolerance (``within_tolerance``), failed side, both outcomes, every metric of every compared variable (``max_theta``, ``t_max_theta``,
  ``rms_theta``, ``extrap_max_theta``, ``numerr_a_theta``, ``numerr_b_theta``,
  ``allowance_theta``), each side's final distance, settling time, largest |F(q)|, whether
  it saturated, and MuJoCo's observed order; every float as ``repr``;
* ``per_case``: one row per case: the region's deviations (``d_<axis>``), the initial
  state (every reported variable, ``<name>0``), each pair's verdict, largest
  discrepancy and allowance per compared variable, ``passes`` and ``within_tolerance``
  (``<pair>:<column>``), and the observed order.

case_health.csv (every mechanism): per case and model, the outcome, the failure time,
the smallest condition (3) measure over the run and when, the largest |F(q)|, and how far
the assembly moved the start: from the reference (keyframe, qpos0, nominal state) with the
case's independent offsets to the start that closes the loops, the largest move of a
dependent coordinate (``start_shift``, in its unit) and which (``start_shift_coordinate``);
for a mechanism with ranged actuator states (an activation's actrange) two more:
the first sample at which one sat at a bound, held there (its rate pointing out;
``act_range_at``, s; empty when none) and
its actuator (``act_range_actuator``).
then, for a mechanism with limits only (the others' files are unchanged), the limit
events (``limit_events``: the exact model's impacts, MuJoCo's entries; releases and
contacts are not counted), the first one's time (``first_event_time``), the largest
penetration past the exact bound over every event, a start beyond a limit's included
(``max_penetration``), and the first one's jump of the limit's rate (``velocity_jump``).
then, for a mechanism with dry friction (the others' files are unchanged), the exact
model's stick, slip and reversal events (``friction_events``; 0 for MuJoCo, whose friction
is regularized) and the first one's time (``first_friction_time``).
for a model with force clamps (an MJCF's ``forcerange``/``actuatorfrcrange``), then the
time a clamp was active (``clamped_time``, s, at the samples' resolution), how often a clamp
switched on or off between samples (``clamp_crossings``) and which (``clamped_by``).
"""

from __future__ import annotations

import csv
import shutil
from dataclasses import fields
from pathlib import Path

import numpy as np

from ..comparison import pair_models
from ..mechanisms.base import CasesLayout
from ..pipeline import verdicts
from ..runs import start_shift
from ..studies.validate import ChunkResult

__all__ = ["CaseTable", "initial_columns", "EVENT_COLUMNS", "FRICTION_COLUMNS"]

#: case_health.csv's limit-event columns (after every earlier column; only for a
#: mechanism with limits): :class:`~harness.pipeline.outcomes.CaseOutcomes`' fields.
EVENT_COLUMNS = ("limit_events", "first_event_time", "max_penetration", "velocity_jump")
#: case_health.csv's dry-friction columns (after the limit-event columns; only for a
#: mechanism with dry friction): :class:`~harness.pipeline.outcomes.CaseOutcomes`' fields.
FRICTION_COLUMNS = ("friction_events", "first_friction_time")


def initial_columns(mechanism) -> list[tuple[str, int]]:
    """(column name, reported column) of the per-pair layout's initial state."""
    spec = mechanism.control
    system = mechanism.system()
    order = (spec.state_order if spec is not None and spec.state_order else
             tuple(str(s) for s in system.coordinates + system.independent_velocities
                   + tuple(system.actuator_states)))
    out = []
    for name in order:
        var = mechanism.variable(name)
        out.append(((var.aliases[0] if var.aliases else var.name) + "0", mechanism.column[name]))
    return out


def _fmt(value):
    if isinstance(value, (float, np.floating)):
        return "" if not np.isfinite(value) else repr(float(value))
    return str(value)


def _range_columns(o, local: int, ranged: bool) -> dict:
    """case_health.csv's last columns for a mechanism with ranged actuator states: the
    first sample at which one sat at its range, and its actuator (empty when none)."""
    if not ranged:
        return {}
    at = o.act_range_at[local] if o.act_range_at is not None else np.nan
    who = o.act_range_actuator[local] if o.act_range_actuator is not None else ""
    return {"act_range_at": _fmt(at), "act_range_actuator": who}


class CaseTable:
    """The run's per-case tables, streamed: one part file per finished chunk."""

    def __init__(self, run_dir: Path, config, deviations: np.ndarray):
        self.dir = Path(run_dir) / ".cases"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.config = config
        self.mechanism = config.mechanism
        self.pair_keys = list(config.pair_keys)
        self.deviations = deviations
        self.headers: dict[str, list] = {}

    # -- rows --------------------------------------------------------------------------
    def _per_pair(self, part: ChunkResult):
        cols = initial_columns(self.mechanism)
        x0 = part.initial
        gate = self._gate(part)
        for local, case in enumerate(part.ids):
            for key in self.pair_keys:
                pr = part.pairs[key]
                a, b = pair_models(key)
                oa, ob = part.outcomes[a], part.outcomes[b]
                row = {"case": int(case), "pair": key}
                row.update({name: x0[local, k] for name, k in cols})
                row.update({"verdict": pr.verdict[local],
                            "failed_side": pr.failed_side[local],
                            "outcome_a": oa.outcome[local], "outcome_b": ob.outcome[local]})
                for name, v in pr.variables.items():
                    for metric in fields(v):
                        row[f"{metric.name}_{name}"] = getattr(v, metric.name)[local]
                for side, o in (("a", oa), ("b", ob)):
                    row[f"final_distance_{side}"] = o.final_distance[local]
                    row[f"settling_time_{side}"] = o.settling_time[local]
                    row[f"max_residual_{side}"] = o.max_residual[local]
                    row[f"saturated_{side}"] = bool(o.saturated[local])
                row["observed_order"] = part.orders[local] if part.orders is not None else ""
                # Columns added after the layout was published go last (readers by position).
                row["passes"], row["within_tolerance"] = gate[key][0][local], gate[key][1][local]
                yield {k: _fmt(v) for k, v in row.items()}

    def _gate(self, part: ChunkResult) -> dict[str, tuple[list, list]]:
        """Per pair, each case's testcase (``verdicts.passes``) and whether it stays within
        the tolerance ('' where no variable has one), as the cells write them."""
        tol = self.config.tolerance
        out = {}
        for key in self.pair_keys:
            pr = part.pairs[key]
            within = verdicts.within_tolerance(pr, tol)
            out[key] = (verdicts.passes(key, pr, tol).tolist(),
                        [""] * len(pr.verdict) if within is None else within.tolist())
        return out

    def _per_case(self, part: ChunkResult):
        m = self.mechanism
        axes = [a.name for a in self.config.region]
        gate = self._gate(part)
        for local, case in enumerate(part.ids):
            row = {"case": int(case)}
            row.update({f"d_{a}": repr(float(v)) for a, v in
                        zip(axes, self.deviations[int(case)])})
            row.update({f"{n}0": repr(float(v)) for n, v in zip(m.state_names,
                                                               part.initial[local])})
            for key in self.pair_keys:
                pr = part.pairs[key]
                row[f"{key}:verdict"] = pr.verdict[local]
                row.update({f"{key}:max_{c}": f"{pr.variables[c].max[local]:.6g}"
                            for c in m.defaults.compared})
            if part.orders is not None:
                row["observed_order"] = f"{part.orders[local]:.4f}"
            # Columns added after the layout was published go last (readers by position).
            for key in self.pair_keys:
                pr = part.pairs[key]
                row.update({f"{key}:allowance_{c}": f"{pr.variables[c].allowance[local]:.6g}"
                            for c in m.defaults.compared})
                row[f"{key}:passes"] = str(gate[key][0][local])
                row[f"{key}:within_tolerance"] = str(gate[key][1][local])
            yield row

    def _health(self, part: ChunkResult):
        shift, coordinate = start_shift(self.mechanism, self.config.nominal[0], part.initial)
        ranged = bool(self.mechanism.system().actuator_ranges)
        # The event columns for a mechanism with limits only (the others' files are
        # unchanged), empty for a model that records no events.
        events = any(o.limit_events is not None for o in part.outcomes.values())
        friction = any(o.friction_events is not None for o in part.outcomes.values())
        for local, case in enumerate(part.ids):
            for model, o in part.outcomes.items():
                yield {"case": int(case), "model": model, "outcome": o.outcome[local],
                       "failed_at": _fmt(o.failed_at[local]),
                       "min_conditioning": _fmt(o.min_conditioning[local]),
                       "t_min_conditioning": _fmt(o.t_min_conditioning[local]),
                       "max_residual": _fmt(o.max_residual[local]),
                       "failure_detail": (o.failure_detail[local]
                                          if o.failure_detail is not None else ""),
                       "start_shift": _fmt(shift[local]),
                       "start_shift_coordinate": coordinate[local],
                       **_range_columns(o, local, ranged),
                       **{name: ("" if getattr(o, name) is None else
                                 _fmt(getattr(o, name)[local]))
                          for name in (EVENT_COLUMNS if events else ())
                          + (FRICTION_COLUMNS if friction else ())},
                       # Columns added later go last, and only for a model with force
                       # clamps (the other mechanisms' files are unchanged).
                       **({} if o.clamped_time is None else {
                           "clamped_time": _fmt(o.clamped_time[local]),
                           "clamp_crossings": str(int(o.clamp_crossings[local])),
                           "clamped_by": o.clamped_by[local]})}

    # -- files -------------------------------------------------------------------------
    def write_part(self, part: ChunkResult) -> None:
        layout = self.mechanism.hints.cases_layout
        rows = self._per_pair(part) if layout == CasesLayout.PER_PAIR else self._per_case(part)
        for table, source in (("cases", rows), ("case_health", self._health(part))):
            path = self.dir / f"{table}-{int(part.ids[0]):010d}.csv"
            with path.open("w", newline="") as fh:
                writer = None
                for row in source:
                    if writer is None:
                        self.headers[table] = list(row)
                        writer = csv.DictWriter(fh, fieldnames=self.headers[table])
                    writer.writerow(row)

    def finish(self, run_dir: Path) -> None:
        # The bytes of each layout are its contract: per_pair's data rows end in "\n" (its
        # parts have always been joined in text mode, which reads the csv module's "\r\n"
        # as "\n"), per_case's in "\r\n"; every header row ends in "\r\n".
        binary = self.mechanism.hints.cases_layout == CasesLayout.PER_CASE
        for table in ("cases", "case_health"):
            with (Path(run_dir) / f"{table}.csv").open("w", newline="") as out:
                if table in self.headers:
                    csv.writer(out).writerow(self.headers[table])
                out.flush()
                for path in sorted(self.dir.glob(f"{table}-*.csv")):
                    if binary:
                        with path.open("rb") as fh:
                            shutil.copyfileobj(fh, out.buffer)
                    else:
                        with path.open() as fh:
                            shutil.copyfileobj(fh, out)
                    path.unlink()
        self.dir.rmdir()


# ----------------------------------------------------------------------------- reading back
