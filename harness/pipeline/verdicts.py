"""A pair of models compared on a batch of cases by the verdict rules
(:mod:`harness.comparison`), the gate a sweep's exit code and its CI report follow, and
the cases a run keeps for its logs."""

from __future__ import annotations

import numpy as np

from ..comparison import REFERENCE_MODEL, PairMetrics, compare_pair, pair_key
from ..outcome import Outcome
from ..trajectories import Trajectories
from .config import SweepConfig
from .outcomes import CaseOutcomes

__all__ = ["compare_models", "GATED_PAIR", "passes", "exit_code", "KEEP_WORST", "kept_cases"]

#: The pair whose verdicts decide a sweep's exit code (and its JUnit failures): MuJoCo at
#: the harness's accurate settings against the exact redundant model.
GATED_PAIR = pair_key(REFERENCE_MODEL, "redundant")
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


def passes(pairs: dict[str, PairMetrics], key: str) -> np.ndarray | None:
    """Per case, whether pair `key` agrees (consistent, or failing alike), or None when the
    run has no such pair."""
    return pairs[key].agrees() if key in pairs else None


def exit_code(pairs: dict[str, PairMetrics], finished: np.ndarray) -> int:
    """0 when every finished case of the gated pair agrees (or there is none), else 1."""
    ok = passes(pairs, GATED_PAIR)
    return 0 if ok is None or np.all(ok[finished]) else 1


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
