"""How a run of one case ends: the one list of outcome labels, with what each means.

Every model's run of a case ends in one :class:`Outcome` or in a failure of the
mechanism's own (its failure check's label: ``left_beam``, ``joint_limit``, ...). A
failure label may carry a detail after ``:`` (the MuJoCo warning, the limit or contact by
name): ``mujoco_warning:mjWARN_BADQACC``. The labels are plain strings in the run files;
:data:`MESSAGES` says what each means, for reports (``{bound}``: the mechanism's
singular bound, ``ModelSpec.singular_bound``).
"""

from __future__ import annotations

import enum

__all__ = ["Outcome", "HEALTHY", "MESSAGES", "label_of", "detail_of", "failure_label"]


class Outcome(str, enum.Enum):
    """A run's end, per case and model (a mechanism's own failures are further labels)."""

    CONVERGED = "converged"
    UNSETTLED = "unsettled"
    DIVERGED = "diverged"
    COMPLETED = "completed"
    NAN = "nan"
    MUJOCO_WARNING = "mujoco_warning"
    NEAR_SINGULAR = "near_singular"
    DRIFTED = "drifted"
    START_OUTSIDE_LIMIT = "start_outside_limit"
    LCP_FAILED = "lcp_failed"
    ZENO = "zeno"
    SINGULAR_CONTACT = "singular_contact"
    CONTACT_DRIFT = "contact_drift"


#: The outcomes of a healthy run (the others, and a mechanism's own labels, are failures).
HEALTHY = (Outcome.CONVERGED.value, Outcome.UNSETTLED.value, Outcome.COMPLETED.value)

MESSAGES = {
    Outcome.CONVERGED: "a closed loop within its settle band of the equilibrium at the horizon",
    Outcome.UNSETTLED: "a closed loop, healthy and closer to the equilibrium than at the start, "
                       "not yet within its settle band",
    Outcome.DIVERGED: "a closed loop no closer to the equilibrium at the horizon than at the "
                      "start",
    Outcome.COMPLETED: "an open-loop run (or one under a law of the mechanism's own) that ran "
                       "to the horizon",
    Outcome.NAN: "the state went non-finite",
    Outcome.MUJOCO_WARNING: "MuJoCo warned (the warning by name after ':'), and the case was "
                            "stopped there",
    Outcome.NEAR_SINGULAR: "came near a singularity of the constraints (condition (3), "
                           "sigma_min/sigma_max of dF/dq_d below {bound:g}): there the "
                           "dependent coordinates are not functions of the independent ones, "
                           "and no model's verdict is a statement about the mechanism",
    Outcome.DRIFTED: "drifted off the constraints beyond the tolerance (a reduced model's own "
                     "|F(q)|): refine --reduced-step",
    Outcome.START_OUTSIDE_LIMIT: "the start lies beyond a joint or tendon limit (the limit "
                                 "by name after ':') by more than round-off (ON_LIMIT), "
                                 "so no model's run from it is of the mechanism: every model "
                                 "fails the case at t = 0, its violation in max_penetration",
    Outcome.LCP_FAILED: "the exact model's impact or contact LCP had no complementary "
                        "solution (the case stopped there; the others ran on)",
    Outcome.ZENO: "the exact model met more events in one step than it takes (a Zeno run of "
                  "impacts or an event loop; the case stopped there)",
    Outcome.SINGULAR_CONTACT: "the exact model's held limit rows or mass matrix were "
                              "singular (the case stopped there)",
    Outcome.CONTACT_DRIFT: "a limit row the exact model held in contact drifted off its "
                           "limit (|g| beyond ON_LIMIT) or moved into it while held (the "
                           "case stopped there; a hold must keep g and its rate at "
                           "round-off)",
}


def failure_label(outcome: Outcome, detail: str = "") -> str:
    """The label a run records for a failure: the outcome, and its detail after ':'."""
    return outcome.value + (f":{detail}" if detail else "")


def label_of(reason: str) -> str:
    """The outcome label of a recorded reason (its part before ':')."""
    return reason.split(":")[0]


def detail_of(reason: str) -> str:
    """What failed, beyond the label (its part after ':'), '' when none."""
    return reason.partition(":")[2]
