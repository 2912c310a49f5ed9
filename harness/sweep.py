"""Regions of initial states and their sampling: grid, Sobol, Latin hypercube, random.

A region is a box of deviations from a mechanism's nominal (or equilibrium) state
in some of its independent state variables; the dependent ones follow from the
constraints when the cases are assembled. Each mechanism says which variables and
how far (the Ball-and-Beam: :mod:`harness.mechanisms.ballbeam.initial_states`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

__all__ = ["Region", "sample", "SAMPLERS", "LevelsAndPairs"]

SAMPLERS = ("grid", "sobol", "lhs", "random")


class LevelsAndPairs:
    """What a sweep configuration derives from ``dt``, ``levels`` and ``models``: MuJoCo's
    timestep levels, the reduced models, and the model pairs compared."""

    @property
    def mujoco_timesteps(self) -> list[float]:
        return [self.dt / 2**k for k in range(self.levels)]

    @property
    def reduced_models(self) -> list[str]:
        return [m for m in self.models if m != "mujoco"]

    @property
    def pair_keys(self) -> list[str]:
        keys = [f"mujoco~{m}" for m in self.reduced_models] if "mujoco" in self.models else []
        if "redundant" in self.models and "multipliers" in self.models:
            keys.append("redundant~multipliers")
        return keys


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
