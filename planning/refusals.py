"""Typed reasons: why the planner refused a candidate, and why a pick cycle failed.

Every refusal is a ``Refused``: the message a person reads (a ``str``, so it prints and
joins as before) with a ``Refusal`` code beside it. What the robot does next depends only on
the code -- a push when a jaw lands on a neighbour (``planning.push_planner.needs_push``), a
leaning grasp when the top-down one is out of reach (``planning.tilted_grasps``) -- never on
the wording. A cycle that ends FAILED carries a ``Failure`` in its status
(``PickStatus.failure``) for the same reason.
"""

from __future__ import annotations

from enum import Enum


class Refusal(str, Enum):
    """Why a candidate was refused."""

    FEW_TARGET_POINTS = "few_target_points"  # the detected target has (almost) no points
    TOO_WIDE = "too_wide"  # wider than the gripper opens
    PALM = "palm"  # the palm would hit sensed points
    BETWEEN_JAWS = "between_jaws"  # something foreign lies between the jaws
    JAW_ON_NEIGHBOUR = "jaw_on_neighbour"  # a jaw lands on sensed points: a push may help
    NO_OPENING = "no_opening"  # no opening fits
    PADS_OFF_TARGET = "pads_off_target"  # the target is not square between the pads
    OUT_OF_REACH = "out_of_reach"  # no IK for the pregrasp, grasp or lift: leaning may help
    GRIPPER_BLOCKED = "gripper_blocked"  # the gripper is inside something at a stage pose
    PLACE = "place"  # no IK for the place pose
    COLLISION = "collision"  # a planned path collides
    OTHER = "other"  # a reason given without a code (a user's planning scene)


class Refused(str):
    """A refusal message with its ``code`` (a ``Refusal``)."""

    code: Refusal

    def __new__(cls, code: Refusal, message: str) -> Refused:
        obj = super().__new__(cls, message)
        obj.code = Refusal(code)
        return obj

    def __reduce__(self):
        return Refused, (self.code, str(self))

    def prefixed(self, prefix: str) -> Refused:
        """The same refusal with ``prefix`` before its message."""
        return Refused(self.code, f"{prefix}{self}")


def code_of(reason) -> Refusal | None:
    """The ``Refusal`` of ``reason`` (None for a plain string)."""
    return getattr(reason, "code", None)


class Failure(str, Enum):
    """Why a pick cycle ended FAILED (``PickStatus.failure``)."""

    PERCEPTION = "perception"  # the source gave no candidate (or every one repeats a miss)
    PLANNING_ERROR = "planning_error"  # a solver or query raised
    NO_FEASIBLE_GRASP = "no_feasible_grasp"  # the planner refused every candidate
    NO_PUSH = "no_push"  # ... and the push that might have helped found no way
    MISSED = "missed"  # a grasp missed and the retry budget is spent
