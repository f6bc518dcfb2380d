"""Leaning grasps for objects beyond the arm's top-down reach.

Near the arm's base (about 0.35 m from it) and at the far edge of the table (about 0.82 m)
no wrist posture holds the gripper vertical over the object. A grasp there can still be
made with the approach leaned radially: outwards (the palm tilted back towards the base)
far away, inwards close by. The lean is a rotation about the horizontal axis perpendicular
to the direction from the base, through the grasp centre; where the closing axis has a
radial component it tilts with it, and the grasp is raised so that the lower jaw's tip
stays as high as it was. The planner tries leaning only after every candidate failed
top-down for reach (``out_of_reach``), so a top-down grasp always wins.

A grasp whose palm or gripper body meets a neighbour leaning over the target (``blocked``:
the palm check, a blocked gripper at a stage pose, a collision on a path) can instead be
tilted *sideways*: turned about its closing axis, so that the palm swings along the pads
away from the neighbour. The pads keep their normal, so they close on the same two faces
(a box's sides, a lying can's flanks); the grasp is raised so that the lowest fingertip
corner stays as high as it was, and the planner lifts it back out along its approach
(``PlannerConfig.lift_along_approach``: straight up, the turned fingers graze the
neighbour). Tried after every top-down and leaned candidate failed, both ways, by each of
``PlannerConfig.tilt_angles``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from perception.grasp import GraspCandidate
from perception.gripper_model import GripperGeometry
from planning.refusals import Refusal, code_of

MID_REACH = 0.6  # m from the base: lean outwards beyond it, inwards within it
JAW_CLEARANCE = 0.01  # m on each side of the object across the jaws (for the raise)
BLOCKED_ABOVE = (Refusal.PALM, Refusal.GRIPPER_BLOCKED, Refusal.COLLISION)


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


def blocked(reason) -> bool:
    """Whether a candidate's failure (a ``planning.refusals.Refused``) is the palm or the
    gripper meeting something (``BLOCKED_ABOVE``): a sideways tilt may clear it. By code."""
    return code_of(reason) in BLOCKED_ABOVE


def tilted_sideways(candidate: GraspCandidate, angle: float,
                    geometry: GripperGeometry) -> GraspCandidate:
    """``candidate`` turned by ``angle`` (rad) about its closing axis (G.x) through the grasp
    frame's origin, raised so that its lowest fingertip corner (``geometry``) is no lower
    than before. The source gets a ``+tilt<deg>`` suffix."""
    X = np.asarray(candidate.X_WG, dtype=float)
    R = X[:3, :3] @ RotationMatrix.MakeXRotation(angle).matrix()
    half = 0.5 * geometry.finger_width
    corners = np.array([[0.0, geometry.fingertip_below, z] for z in (-half, half)])
    lowest = float(np.min(corners @ X[:3, :3].T, axis=0)[2])
    raise_by = max(0.0, lowest - float(np.min(corners @ R.T, axis=0)[2]))
    out = X.copy()
    out[:3, :3] = R
    out[2, 3] += raise_by
    return dataclasses.replace(candidate, X_WG=out,
                               source=f"{candidate.source}+tilt{round(math.degrees(angle))}")
