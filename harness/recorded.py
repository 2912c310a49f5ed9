"""Recorded motion for `harness fit`: a CSV, or one case of a run's MCAP.

A :class:`Recording` is a time column, any subset of a mechanism's state table (by
name or alias, in the table's SI units) and the mechanism's inputs, sampled at a
uniform period. The inputs are replayed by :class:`ReplayedInputs`, held over each
sample period (a zero-order hold at the record's rate: exact for a record sampled at
the control period of a sampled-data law, an approximation for a coarser one).

CSV: a header row, then one row per sample, comma separated; ``t`` (s) first or
anywhere; ``#`` lines are comments. MCAP: a run directory's ``run.mcap``, its channel
``/case<N>/<model>/signals`` (every state variable and the inputs).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reduced_model.errors import ArgumentError

from .mechanisms.base import Mechanism

__all__ = ["Recording", "RecordingError", "read_recording", "ReplayedInputs",
           "UNIFORM_TOLERANCE"]

#: How far a sample time may sit from the uniform grid, as a fraction of the period.
UNIFORM_TOLERANCE = 1e-6


class RecordingError(ArgumentError):
    """Data that cannot be fitted: names the file, the column or row, what is wrong, and
    the argument at fault (``--data``, or ``--case``/``--source`` for an MCAP's choice)."""

    def __init__(self, message: str, argument: str = "--data"):
        super().__init__(message, argument=argument)


@dataclass(frozen=True)
class Recording:
    """Samples at ``t`` (uniform period, ``t[0]`` the start): ``measured`` state
    variables (canonical names -> values) and ``inputs`` (nsample x mechanism inputs)."""

    source: str
    t: np.ndarray
    measured: dict[str, np.ndarray]
    inputs: np.ndarray

    @property
    def period(self) -> float:
        return float((self.t[-1] - self.t[0]) / (len(self.t) - 1))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


class ReplayedInputs:
    """The recorded inputs as a zero-order-hold law: at control instant t (relative to
    the record's start) the sample at t. No state feedback: its Jacobian is zero."""

    def __init__(self, inputs: np.ndarray, period: float):
        self.inputs = np.asarray(inputs, dtype=float)
        self.control_period = float(period)

    def _row(self, t: float) -> np.ndarray:
        k = min(int(round(t / self.control_period)), len(self.inputs) - 1)
        return self.inputs[k]

    def __call__(self, t: float, z: np.ndarray, measured=None) -> np.ndarray:
        return np.tile(self._row(t), (np.asarray(z).shape[0], 1))

    def jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z)
        return np.zeros((z.shape[0], self.inputs.shape[1], z.shape[1]))


def _names(mechanism: Mechanism) -> dict[str, str]:
    """Every accepted column name (state names, aliases) -> the canonical state name."""
    out = {}
    for var in mechanism.state_table:
        out[var.name] = var.name
        out.update({a: var.name for a in var.aliases})
    return out


def _columns_csv(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except OSError as exc:
        raise RecordingError(f"{str(path)!r}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise RecordingError(f"{str(path)!r}: not a CSV text file ({exc})") from None
    if len(rows) < 2:
        raise RecordingError(f"{str(path)!r}: expected a header row and samples; found "
                             f"{len(rows)} row(s)")
    header = [h.strip() for h in rows[0]]
    values = np.empty((len(rows) - 1, len(header)))
    for k, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise RecordingError(f"{str(path)!r} line {k}: {len(row)} fields; the header "
                                 f"has {len(header)}")
        for j, text in enumerate(row):
            try:
                values[k - 2, j] = float(text)
            except ValueError:
                raise RecordingError(f"{str(path)!r} line {k}, column {header[j]!r}: "
                                     f"{text.strip()!r} is not a number") from None
    return header, values


def _columns_mcap(path: Path, mechanism: Mechanism, case: int | None, model: str
                  ) -> tuple[list[str], np.ndarray]:
    import json

    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    prefix = "/case"
    suffix = f"/{model}/signals"
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            topics = sorted({c.topic for c in reader.get_summary().channels.values()}
                            if reader.get_summary() is not None else set())
            found = [tp for tp in topics if tp.startswith(prefix) and tp.endswith(suffix)]
            cases = sorted(int(tp[len(prefix):-len(suffix)]) for tp in found)
            if not cases:
                recorded = sorted({tp.split('/')[2] for tp in topics if tp.count('/') == 3})
                raise RecordingError(f"{str(path)!r}: no channel {prefix}<N>{suffix} (models "
                                     "recorded: " + (", ".join(recorded) or "none") + ")",
                                     "--source" if recorded else "--data")
            chosen = cases[0] if case is None else case
            if chosen not in cases:
                raise RecordingError(f"--case {case}: {str(path)!r} keeps cases "
                                     f"{', '.join(map(str, cases))} of model {model!r}",
                                     "--case")
            fh.seek(0)
            msgs = [json.loads(msg.data) for _s, _c, msg in make_reader(fh).iter_messages(
                topics=[f"{prefix}{chosen}{suffix}"])]
    except OSError as exc:
        raise RecordingError(f"{str(path)!r}: cannot read ({exc.strerror})") from None
    except (McapError, ValueError) as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{str(path)!r}: not a readable MCAP file ({exc})") from None
    if not msgs:
        raise RecordingError(f"{str(path)!r}: the channel {prefix}{chosen}{suffix} has no "
                             "samples")
    header = ["t"] + list(mechanism.state_names) + list(mechanism.inputs)
    missing = [h for h in header if h not in msgs[0]]
    if missing:
        raise RecordingError(f"{str(path)!r}: its signals have no {missing[0]!r}; they are "
                             f"another mechanism's ({', '.join(k for k in msgs[0] if k != 't')}),"
                             f" not {mechanism.name}'s (--mechanism)")
    msgs.sort(key=lambda r: r["t"])
    return header, np.array([[float(r[h]) for h in header] for r in msgs])


def read_recording(path, mechanism: Mechanism, *, case: int | None = None,
                   model: str = "mujoco") -> Recording:
    """A recording of `mechanism` from a CSV or a run's MCAP (its `case` of `model`;
    default the first kept case). Every column must be ``t``, a state variable or an
    input; every input must be there; times must increase uniformly; no value may be
    NaN or infinite."""
    path = Path(path)
    if path.suffix.lower() == ".mcap":
        header, values = _columns_mcap(path, mechanism, case, model)
    else:
        header, values = _columns_csv(path)
    where = repr(str(path))
    names = _names(mechanism)
    seen: dict[str, str] = {}
    for h in header:
        if h != "t" and h not in names and h not in mechanism.inputs:
            raise RecordingError(f"{where}: unknown column {h!r}; valid: t, "
                                 + ", ".join(v.name for v in mechanism.state_table)
                                 + (", " + ", ".join(mechanism.inputs) if mechanism.inputs
                                    else ""))
        key = names.get(h, h)
        if key in seen:
            raise RecordingError(f"{where}: columns {seen[key]!r} and {h!r} are both {key}")
        seen[key] = h
    if "t" not in header:
        raise RecordingError(f"{where}: no time column 't'")
    missing = [u for u in mechanism.inputs if u not in header]
    if missing:
        raise RecordingError(f"{where}: no column for the input(s) {', '.join(missing)} "
                             "(the fit replays the recorded inputs)")
    bad = ~np.isfinite(values)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise RecordingError(f"{where}: column {header[j]!r}, sample {k}: {values[k, j]!r} "
                             "(NaN or infinite)")
    t = values[:, header.index("t")]
    if len(t) < 3:
        raise RecordingError(f"{where}: {len(t)} samples; at least 3 are needed")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise RecordingError(f"{where}: times do not increase at sample {k} "
                             f"(t={t[k - 1]!r} then {t[k]!r})")
    period = (t[-1] - t[0]) / (len(t) - 1)
    off = np.abs(t - (t[0] + period * np.arange(len(t)))).max()
    if off > UNIFORM_TOLERANCE * period:
        k = int(np.argmax(np.abs(t - (t[0] + period * np.arange(len(t))))))
        raise RecordingError(f"{where}: times are not uniformly spaced (sample {k} at "
                             f"t={t[k]!r} is {off:.3g} s off the grid of period {period:.6g} s;"
                             " resample the record)")
    measured = {names[h]: values[:, j] for j, h in enumerate(header) if h in names}
    if not measured:
        raise RecordingError(f"{where}: no state variable measured; give at least one of "
                             + ", ".join(v.name for v in mechanism.state_table))
    inputs = np.stack([values[:, header.index(u)] for u in mechanism.inputs], axis=1) \
        if mechanism.inputs else np.zeros((len(t), 0))
    return Recording(source=str(path), t=t - t[0], measured=measured, inputs=inputs)
