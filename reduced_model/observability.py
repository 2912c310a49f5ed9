r"""Which sensors see which modes: a modal PBH test that survives a stiff pole.

(P, C) is observable iff no eigenvector v of P has C v = 0 (Popov-Belevitch-
Hautus), for every vector of every eigenspace: with a repeated eigenvalue the
test takes the smallest singular value of C times an orthonormal basis of its
eigenspace, not each returned eigenvector alone. A floating-point rank of the Kalman matrix [C; CP; ...; CP^{n-1}] is no
test here: with the armature pole at about -1.4e4 1/s its rows span ~1e17 in
scale, so its numerical rank drops although every mode is seen (the same trap
as for controllability). The test below works mode by mode instead:

* states are scaled by the design's physical tolerances ``scale`` (Bryson's
  rule: the LQR's own idea of what a unit deviation is), and the sensor rows are
  replaced by an orthonormal basis of their span, so every number is
  dimensionless and redundant sensors count once;
* for each eigenvector :math:`\tilde v_k` of the scaled :math:`\tilde P`, the
  *visibility* :math:`\|\tilde C \tilde v_k\| / \|\tilde v_k\|` lies in [0, 1]:
  the share of the mode's direction the readings cover (1: read directly);
* a mode is *seen* when its visibility exceeds :data:`SEEN_TOL`. The eigenvectors
  are computed twice, in double precision and in 50-digit arithmetic (mpmath);
  both visibilities are reported, and the decision uses the 50-digit one.

Observable: every mode seen. Detectable: every mode that is not seen is
asymptotically stable (Re lambda < 0), so an observer can still converge.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Mapping, Sequence

import mpmath
import numpy as np

__all__ = ["SEEN_TOL", "ModeVisibility", "ObservabilityResult", "observability",
           "sensor_subsets", "minimal_subsets"]

#: A mode whose visibility is below this is not seen. Double-precision
#: eigenvectors are accurate to ~1e-16 * cond(V) relative to their length
#: (cond(V) <= 1e3 for the stand), so 1e-9 sits well above what round-off can
#: fake and well below any structural coupling: on the stand the weakest seen
#: mode has visibility 1.2e-5 (the current pole seen through theta), the
#: weakest unseen one 5e-13 (the current pole seen through r, five
#: integrations away; the 50-digit eigenvector agrees to 3 digits).
SEEN_TOL = 1e-9


@dataclass(frozen=True)
class ModeVisibility:
    eigenvalue: complex
    visibility: float          # 50-digit eigenvector
    visibility_double: float   # double-precision eigenvector, for contrast
    seen: bool


@dataclass(frozen=True)
class ObservabilityResult:
    sensors: tuple[str, ...]
    observable: bool
    detectable: bool
    margin: float              # smallest visibility over the modes
    modes: tuple[ModeVisibility, ...]
    method: str = ("modal PBH: visibility |C v|/|v| of every eigenvector v of P in "
                   f"tolerance-scaled states, C an orthonormal basis of the sensor rows; seen "
                   f"when > {SEEN_TOL:g} "
                   "(eigenvectors in 50-digit arithmetic)")

    def as_dict(self) -> dict:
        return {"sensors": list(self.sensors), "observable": self.observable,
                "detectable": self.detectable, "margin": self.margin,
                "modes": [{"eigenvalue": [m.eigenvalue.real, m.eigenvalue.imag],
                           "visibility": m.visibility,
                           "visibility_double": m.visibility_double, "seen": m.seen}
                          for m in self.modes]}


class _Modes:
    """Eigen-decomposition of the scaled P, once in double and once in 50 digits."""

    def __init__(self, P: np.ndarray, scale: np.ndarray):
        self.scale = np.asarray(scale, dtype=float)
        Ps = P * self.scale[None, :] / self.scale[:, None]      # D^-1 P D
        self.eigenvalues, self.V = np.linalg.eig(Ps)
        lam = self.eigenvalues
        close = np.abs(lam[:, None] - lam[None, :]) <= 1e-8 * np.maximum(1.0, np.abs(lam))[:, None]
        #: Per mode, an orthonormal basis of its eigenspace when the eigenvalue repeats
        #: (null space of lambda I - P by SVD), else None.
        self.spaces = []
        for k in range(len(lam)):
            if close[k].sum() == 1:
                self.spaces.append(None)
                continue
            _, sv, Vh = np.linalg.svd(lam[k] * np.eye(len(lam)) - Ps)
            tol = 1e-8 * max(1.0, sv[0])
            self.spaces.append(Vh[sv <= tol].conj().T if np.any(sv <= tol) else
                               Vh[-1:].conj().T)
        with mpmath.workdps(50):
            E, ER = mpmath.eig(mpmath.matrix(Ps.tolist()))
            lam = np.array([complex(e) for e in E])
            # Pair each 50-digit eigenvector with the double-precision eigenvalue it belongs to.
            order = [int(np.argmin(np.abs(lam - w))) for w in self.eigenvalues]
            self.mp_vectors = [ER[:, j] for j in order]

    def visibility(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # An orthonormal basis of what the sensors read (in scaled states): the
        # visibility is then the share of the mode's direction the readings cover.
        _, sv, Vt = np.linalg.svd(C * self.scale[None, :], full_matrices=False)
        Cs = Vt[sv > 1e-12 * sv[0]]
        dbl = np.linalg.norm(Cs @ self.V, axis=0) / np.linalg.norm(self.V, axis=0)
        out = []
        with mpmath.workdps(50):
            Cm = mpmath.matrix(Cs.tolist())
            for k, v in enumerate(self.mp_vectors):
                if self.spaces[k] is not None:
                    # A repeated eigenvalue: the least visible direction of its eigenspace
                    # (double precision; the eigenspace is what it is to ~1e-8).
                    sv = np.linalg.svd(Cs @ self.spaces[k], compute_uv=False)
                    least = float(sv[-1]) if sv.size == self.spaces[k].shape[1] else 0.0
                    dbl[k] = least
                    out.append(least)
                    continue
                out.append(float(mpmath.norm(Cm * v) / mpmath.norm(v)))
        return np.array(out), dbl


def observability(P: np.ndarray, C: np.ndarray, scale: Sequence[float],
                  sensors: Sequence[str] = (), *, _modes: _Modes | None = None
                  ) -> ObservabilityResult:
    """The modal PBH test of (P, C); rows of C are sensors, columns states."""
    C = np.atleast_2d(np.asarray(C, dtype=float))
    if C.shape[1] != P.shape[0]:
        raise ValueError(f"C has {C.shape[1]} columns, P is {P.shape[0]} x {P.shape[0]}")
    if np.any(np.linalg.norm(C, axis=1) == 0):
        raise ValueError("a sensor row of C is zero: it measures nothing of the subsystem")
    modes = _modes or _Modes(P, scale)
    vis, dbl = modes.visibility(C)
    rows = tuple(ModeVisibility(complex(lam), float(v), float(d), bool(v > SEEN_TOL))
                 for lam, v, d in zip(modes.eigenvalues, vis, dbl))
    observable = all(m.seen for m in rows)
    detectable = all(m.seen or m.eigenvalue.real < 0 for m in rows)
    return ObservabilityResult(sensors=tuple(sensors), observable=observable,
                               detectable=detectable, margin=float(vis.min()), modes=rows)


def sensor_subsets(P: np.ndarray, rows: Mapping[str, np.ndarray], scale: Sequence[float],
                   names: Sequence[str] | None = None) -> list[ObservabilityResult]:
    """The test for every non-empty subset of `names` (default: every row), smallest first."""
    names = list(rows if names is None else names)
    modes = _Modes(P, scale)
    out = []
    for k in range(1, len(names) + 1):
        for subset in itertools.combinations(names, k):
            C = np.array([rows[s] for s in subset], dtype=float)
            out.append(observability(P, C, scale, subset, _modes=modes))
    return out


def minimal_subsets(results: Sequence[ObservabilityResult]) -> list[tuple[str, ...]]:
    """Observable subsets none of whose proper subsets is observable."""
    ok = [set(r.sensors) for r in results if r.observable]
    return [tuple(r.sensors) for r in results
            if r.observable and not any(o < set(r.sensors) for o in ok)]
