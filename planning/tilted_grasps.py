"""Leaning grasps for objects beyond the arm's top-down reach.

Near the arm's base (about 0.35 m from it) and at the far edge of the table (about 0.82 m)
no wrist posture holds the gripper vertical over the object. A grasp there can still be
made with the approach leaned radially: outwards (the palm tilted back towards the base)
far away, inwards close by. The lean is a rotation about the horizontal axis perpendicular
to the direction from the base, through the grasp centre; where the closing axis has a
radial component it tilts with it, and the grasp is raised so that the lower jaw's tip
stays as high as it was. The planner tries leaning only after every candidate failed
top-down for reach (``out_of_reach``), so a top-down grasp always wins.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from perception.grasp import GraspCandidate
from planning.refusals import Refusal, code_of

MID_REACH = 0.6  # m from the base: lean outwards beyond it, inwards within it
JAW_CLEARANCE = 0.01  # m on each side of the object across the jaws (for the raise)


def arm_base_xy(plant, plant_context, arm) -> np.ndarray:
    """The world xy of the arm's base link: part of the static cell (welded to the world,
    the same in every context), not of the simulated scene's state."""
    body = plant.get_body(plant.GetBodyIndices(arm)[0])
    return np.asarray(plant.EvalBodyPoseInWorld(plant_context, body).translation()[:2])


def out_of_reach(reason) -> bool:
    """Whether a candidate's top-down failure (a ``planning.refusals.Refused``) is one of
    reach: no IK solution for the pregrasp, grasp or lift (not a blocked gripper, a
    collision, the jaws or the place). Decided by its code, never its wording."""
    return code_of(reason) is Refusal.OUT_OF_REACH


def lean_sign(X_WG: np.ndarray, base_xy: np.ndarray) -> float:
    """+1 (lean outwards) beyond ``MID_REACH`` from the base, else -1 (inwards)."""
    return 1.0 if np.linalg.norm(np.asarray(X_WG)[:2, 3] - base_xy) > MID_REACH else -1.0


def leaned(candidate: GraspCandidate, angle: float, base_xy: np.ndarray) -> GraspCandidate:
    """``candidate`` with its approach leaned by ``angle`` (rad; > 0 outwards, the
    approach's horizontal part pointing away from the base) and raised to keep the lower
    jaw's tip at its height. The source gets a ``+lean<deg>`` suffix."""
    X = RigidTransform(np.asarray(candidate.X_WG, dtype=float))
    radial = np.array([*(X.translation()[:2] - base_xy), 0.0])
    radial /= max(np.linalg.norm(radial), 1e-9)
    axis = np.cross([0.0, 0.0, -1.0], radial)  # turns -z (down) towards +radial
    R = RotationMatrix(AngleAxis(angle, axis / np.linalg.norm(axis))) @ X.rotation()
    closing = R.matrix()[:, 0]
    half = 0.5 * (candidate.opening or candidate.width + 2.0 * JAW_CLEARANCE)
    p = X.translation() + [0.0, 0.0, half * abs(closing[2])]
    return dataclasses.replace(candidate, X_WG=RigidTransform(R, p).GetAsMatrix4(),
                               source=f"{candidate.source}+lean{round(math.degrees(angle))}")
