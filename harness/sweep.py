"""Regions of initial states and their sampling: grid, Sobol, Latin hypercube, random.

A region is a box of deviations from a mechanism's nominal (or equilibrium) state
in some of its independent state variables; the dependent ones follow from the
constraints when the cases are assembled. Each mechanism says which variables and
how far (``SweepDefaults.region``). Cases may also come from a CSV (:func:`read_ics`).
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import qmc

__all__ = ["Region", "sample", "SAMPLERS", "read_ics"]

SAMPLERS = ("grid", "sobol", "lhs", "random")


@dataclass(frozen=True)
class Region:
    """A deviation box: from ``-below`` to ``+half_widths`` per coordinate (``below``
    defaults to the half-widths, a symmetric box). The half-widths are also the
    region's scales (units of the typical case, and of `harness roa`'s plane)."""

    half_widths: tuple[float, ...]
    below: tuple[float, ...] | None = None

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        h = np.asarray(self.half_widths, dtype=float)
        lo = h if self.below is None else np.asarray(self.below, dtype=float)
        return -lo, h


def sample(region: Region, n: int, sampler: str, seed: int) -> np.ndarray:
    """``n x len(region.half_widths)`` deviations, sampled within the box."""
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler={sampler!r}: valid samplers {', '.join(SAMPLERS)}")
    lo, hi = region.bounds()
    dim = len(lo)
    if sampler == "grid":
        per_axis = max(2, math.ceil(n ** (1.0 / dim) - 1e-9))
        axes = [np.linspace(a, b, per_axis) for a, b in zip(lo, hi)]
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
        if len(mesh) > n:  # a deterministic, evenly spread subset
            mesh = mesh[np.linspace(0, len(mesh) - 1, n).round().astype(int)]
        return mesh
    if sampler == "sobol":
        with warnings.catch_warnings():
            # Sobol' balance is best at n = 2^k (the default 128 is); other n are still
            # a valid low-discrepancy prefix, so the warning is noise here.
            warnings.simplefilter("ignore", UserWarning)
            unit = qmc.Sobol(dim, scramble=True, seed=seed).random(n)
    elif sampler == "lhs":
        unit = qmc.LatinHypercube(dim, seed=seed).random(n)
    else:
        unit = np.random.default_rng(seed).random((n, dim))
    return qmc.scale(unit, lo, hi)


def read_ics(path: str | Path, mechanism) -> np.ndarray:
    """Absolute initial states (rows x ``mechanism.independent_names``: independent
    coordinates, their rates, actuator states) from a CSV with a header row naming
    them (or their aliases). The independent coordinates are required; a missing or
    blank optional column is 0."""
    path = Path(path)
    names = list(mechanism.independent_names)
    required = [v.name for v in mechanism.coordinates[:mechanism.n_independent]]
    lookup = {n: n for n in names}
    for n in names:
        lookup.update({a: n for a in mechanism.variable(n).aliases})
    where = f"ics={str(path)!r}"
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            columns = [lookup.get(c) for c in header]
            missing = [c for c in required if c not in columns]
            if missing:
                raise ValueError(f"{where}: missing column(s) {', '.join(missing)}; columns: "
                                 f"{', '.join(names)} (all but {', '.join(required)} optional)")
            unknown = [c for c, n in zip(header, columns) if n is None]
            if unknown or len(set(columns)) != len(columns):
                raise ValueError(f"{where}: unknown or repeated column(s) "
                                 f"{', '.join(map(repr, unknown)) or 'in the header'}; "
                                 f"columns: {', '.join(names)}")
            rows = []
            for line, row in enumerate(reader, start=2):
                # A short row leaves fields None, a long one puts the rest under None.
                if None in row or any(row[c] is None for c in header):
                    raise ValueError(f"{where}: line {line}: expected {len(header)} fields "
                                     f"({', '.join(header)})")
                values = dict.fromkeys(names, 0.0)
                try:
                    for c, n in zip(header, columns):
                        # A blank optional cell is 0, as a missing column.
                        if row[c].strip() or n in required:
                            values[n] = float(row[c])
                except ValueError:
                    raise ValueError(f"{where}: line {line}: not a number") from None
                rows.append([values[n] for n in names])
    except FileNotFoundError:
        raise ValueError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{where}: is a directory, not a CSV file") from None
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not a text CSV file") from None
    except OSError as exc:
        raise ValueError(f"{where}: cannot read ({exc.strerror})") from None
    if not rows:
        raise ValueError(f"{where}: no cases")
    x = np.asarray(rows, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{where}: values must be finite")
    return x
