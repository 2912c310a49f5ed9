"""The Ball-and-Beam's initial states: the region of deviations the sweeps sample, and
cases read from a CSV.

A region is a box of deviations from the chosen equilibrium in the five
controlled states (r - r0, r_dot, theta - theta_eq, theta_dot, i - i0); alpha
always follows from the constraint. The default box is scaled to the chute
length so it means the same on every stand.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from reduced_model.params import StandParameters

from ...sweep import Region

__all__ = ["default_region", "read_ics", "IC_COLUMNS", "DEVIATION_NAMES", "UNITS"]

IC_COLUMNS = ("r", "rdot", "theta", "thetadot", "i")
DEVIATION_NAMES = ("r - r0", "r_dot", "theta - theta_eq", "theta_dot", "i - i0")
UNITS = ("m", "m/s", "rad", "rad/s", "A")


def default_region(params: StandParameters, r0: float) -> Region:
    """Large deviations: the ball anywhere from 0.3 L short of r0 to the last 3 % of
    the chute, up to 0.1 L per second, the wheel up to 0.6 rad (far outside the
    textbook linearization alpha = d/L theta) at up to 4 rad/s, 0.3 A of current.

    The region reaches the boundary of the closed loop's region of attraction, which
    lies toward the chute's far end: there some cases lose the ball on MuJoCo and the
    exact models while the linearized-constraint model (whose region is larger,
    `harness roa`) holds it. Toward the hinge the closed loop recovers the ball from
    r = 0 on every model (`harness roa`), so the box stops at 0.3 L short of r0
    there: closer to the hinge the loop constraint carries little load, MuJoCo's
    O(dt^2) constraint bias no longer dominates its RK4 error, and its observed order
    would drift above 2 with nothing to learn about the region."""
    low = max(min(0.3 * params.L, r0 - 0.1 * params.L), 0.02 * params.L)
    high = max(min(0.47 * params.L, 0.97 * params.L - r0), 0.02 * params.L)
    rest = (0.1 * params.L, 0.6, 4.0, 0.3)
    return Region((high, *rest), below=(low, *rest))


def read_ics(path: str | Path) -> np.ndarray:
    """Absolute initial states (r, rdot, theta, thetadot, i) from a CSV with a header row."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            missing = [c for c in ("r", "theta") if c not in header]
            if missing:
                raise ValueError(f"ics={str(path)!r}: missing column(s) {', '.join(missing)}; "
                                 f"columns: {', '.join(IC_COLUMNS)} (rdot, thetadot, i optional)")
            unknown = [c for c in header if c not in IC_COLUMNS]
            if unknown or len(set(header)) != len(header):
                raise ValueError(f"ics={str(path)!r}: unknown or repeated column(s) "
                                 f"{', '.join(map(repr, unknown)) or 'in the header'}; "
                                 f"columns: {', '.join(IC_COLUMNS)}")
            rows = []
            for line, row in enumerate(reader, start=2):
                # A short row leaves fields None, a long one puts the rest under None.
                if None in row or any(row[c] is None for c in header):
                    raise ValueError(f"ics={str(path)!r}: line {line}: expected "
                                     f"{len(header)} fields ({', '.join(header)})")
                try:
                    # A blank optional cell (rdot, thetadot, i) is 0, as a missing column.
                    rows.append([float(row[c]) if c in row and (row[c].strip() or c in
                                                                 ("r", "theta")) else 0.0
                                 for c in IC_COLUMNS])
                except ValueError:
                    raise ValueError(f"ics={str(path)!r}: line {line}: not a number") from None
    except FileNotFoundError:
        raise ValueError(f"ics={str(path)!r}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"ics={str(path)!r}: is a directory, not a CSV file") from None
    except UnicodeDecodeError:
        raise ValueError(f"ics={str(path)!r}: not a text CSV file") from None
    except OSError as exc:
        raise ValueError(f"ics={str(path)!r}: cannot read ({exc.strerror})") from None
    if not rows:
        raise ValueError(f"ics={str(path)!r}: no cases")
    x = np.asarray(rows, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"ics={str(path)!r}: values must be finite")
    return x
