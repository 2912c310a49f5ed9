"""A pair of models compared on a batch of cases by the verdict rules
(:mod:`harness.comparison`), the gate a sweep's exit code and its CI report follow, and
the cases a run keeps for its logs."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..comparison import REFERENCE_MODEL, PairMetrics, Verdict, compare_pair, pair_key, pair_models
from ..outcome import Outcome
from ..trajectories import Trajectories
from .config import SweepConfig
from .outcomes import CaseOutcomes

__all__ = ["compare_models", "GATED_PAIR", "FILE_MODEL", "passes", "within_tolerance",
           "held_to_tolerance", "exit_code", "KEEP_WORST", "kept_cases"]

#: The pair whose verdicts decide a sweep's exit code (and its JUnit failures) unless a
#: gate names others: MuJoCo at the harness's accurate settings against the exact
#: redundant model.
GATED_PAIR = pair_key(REFERENCE_MODEL, "redundant")
#: The MuJoCo model at a file's own settings (``PlantSpec.file_setup``).
FILE_MODEL = "mujoco_file"
#: Candidates a chunk keeps per model pair (largest discrepancy of `rank_by`).
KEEP_WORST = 3


def compare_models(config: SweepConfig, a: Trajectories, b: Trajectories, oa: CaseOutcomes,
                   ob: CaseOutcomes, ea: np.ndarray, eb: np.ndarray, fs: float,
                   running: np.ndarray, undecided: np.ndarray | None) -> PairMetrics:
    """The pair (a, b) of finest runs, with their outcomes and error estimates, over the
    samples both are `running`, by the mechanism's compared variables and floors; a
    controlled mechanism's pair also records where one side converges and the other does
    not."""
    m = config.mechanism
    floors = m.defaults.compared
    pr = compare_pair(a.z, b.z, ea, eb, columns={v: m.column[v] for v in floors},
                      floors=floors, t=a.t, fs=fs, running=running,
                      fail_a=oa.failure_labels(), fail_b=ob.failure_labels(),
                      failed_at_a=oa.failed_at, failed_at_b=ob.failed_at, undecided=undecided)
    if m.control is not None:
        pr.disagree_on_convergence = ((oa.outcome == Outcome.CONVERGED.value)
                                      != (ob.outcome == Outcome.CONVERGED.value))
    return pr


def within_tolerance(pr: PairMetrics, tolerance: Mapping[str, float | None]
                     ) -> np.ndarray | None:
    """Per case, whether every compared variable that has a tolerance keeps its largest
    discrepancy within it (None: no variable has one)."""
    bounded = [(v, t) for v, t in tolerance.items() if t is not None and v in pr.variables]
    if not bounded:
        return None
    ok = np.ones(len(pr.verdict), dtype=bool)
    for name, tol in bounded:
        # Over every sample: the event window is for error estimates, not tolerances.
        worst = (pr.tolerance_max[name] if pr.tolerance_max is not None
                 else pr.variables[name].max)
        ok &= worst <= tol
    return ok


def held_to_tolerance(key: str) -> bool:
    """Is pair `key` judged by the tolerance (MuJoCo at a file's own settings, whose
    coarse step can make a large discrepancy ``consistent``) rather than its verdict?"""
    return pair_models(key)[0] == FILE_MODEL


def passes(key: str, pr: PairMetrics, tolerance: Mapping[str, float | None]) -> np.ndarray:
    """Per case, whether pair `key` passes its testcase: it agrees (consistent, or both
    failing alike); or, for a pair held to the tolerance, neither side fails alone and
    every bounded variable stays within its tolerance (over every sample, the event
    window not applied), or both sides fail alike (its verdict when no variable has a
    tolerance); and, for a MuJoCo pair of a mechanism with limits, its limit events
    agree with the exact model's (:attr:`PairMetrics.events_ok`)."""
    if held_to_tolerance(key):
        within = within_tolerance(pr, tolerance)
        if within is not None:
            alike = pr.verdict.astype(str) == Verdict.SAME_FAILURE.value
            ok = (within | alike) & (pr.failed_side.astype(str) == "")
            return ok if pr.events_ok is None else ok & pr.events_ok
    return pr.agrees() if pr.events_ok is None else pr.agrees() & pr.events_ok


def exit_code(pairs: dict[str, PairMetrics], finished: np.ndarray, gated: list[str],
              tolerance: Mapping[str, float | None]) -> int:
    """0 when every finished case of every `gated` pair passes, else 1: the one rule of
    the exit code and of a JUnit file's failures (the run writes :func:`passes` per case
    and pair to cases.csv)."""
    ok = all(np.all(passes(k, pairs[k], tolerance)[finished]) for k in gated if k in pairs)
    return 0 if ok else 1


def kept_cases(kept, pairs: dict[str, PairMetrics], worst_by: str, typical: int,
               keep_all: bool) -> dict[str, list[int]]:
    """The cases a run keeps (`kept`: the cases it holds trajectories of): the worst few
    per pair by `worst_by`, and one typical case; or all of them."""
    if keep_all:
        return {"all": sorted(kept)}
    out = {}
    candidates = np.array(sorted(kept), dtype=int)
    for key, pr in pairs.items():
        vals = pr.variables[worst_by].max[candidates]
        out[f"worst {key}"] = candidates[np.argsort(-vals, kind="stable")[:KEEP_WORST]].tolist()
    if typical in kept:
        out["typical"] = [int(typical)]
    return out
