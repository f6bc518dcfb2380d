"""The ``oracle`` grasp source: analytic top-down grasps on the target's known geometry.

It reads the target's true pose from the plant and its primitive from the catalog, proposes
top-down parallel-jaw grasps across every horizontal extent that fits the gripper, at several
points along the object, and ranks them by how much of the gripper's footprint in the label
image is the target itself (free) rather than another object (blocked); a grasp with
something lying between its fingers is dropped (that object would come along). Given the
rendered depth, another object's pixel blocks a finger only where its surface rises above
the fingertips' lowest reach (``FINGER_CLEARANCE``): a target lying on a larger object, or
beside a lower one, is not blocked by it. It is the upper
bound in evaluations: perception is replaced by ground truth, planning and execution are not.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from perception.grasp import GraspCandidate
from perception.grasp3d import grasp_point_height
from perception.gripper_model import default_gripper
from perception.labeler import project
from perception.scene_cloud import world_image
from station.sim.catalog import ObjectInfo

MAX_OPENING = default_gripper().max_opening
FINGER_WIDTH = default_gripper().finger_width
FIT_MARGIN = 0.015  # the object must be this much narrower than the full opening
APPROACH_CLEARANCE = 0.03  # pregrasp opening = object width + this (capped at MAX_OPENING)
FINGER_THICKNESS = default_gripper().finger_thickness  # finger + pad, along the closing axis
MAX_BLOCKED = 0.35  # drop grasps with a finger region covered more than this ...
MAX_COVERED = 0.05  # ... or the object's span between the fingers covered more than this
END_MARGIN = 0.005  # m: the fingers' edge stays this far inside the object's end
FINGER_CLEARANCE = 0.005  # m: an obstacle surface this far below the fingertips is passed


def pregrasp_opening(width: float) -> float:
    """Finger opening to approach an object of ``width`` with (m)."""
    return float(min(MAX_OPENING, width + APPROACH_CLEARANCE))


def top_down_rotation(closing_axis_xy: np.ndarray) -> RotationMatrix:
    """R_WG for a vertical approach: G.x = closing axis (horizontal), G.y = -world z."""
    u = np.array([closing_axis_xy[0], closing_axis_xy[1], 0.0])
    u /= np.linalg.norm(u)
    y = np.array([0.0, 0.0, -1.0])
    return RotationMatrix(np.column_stack([u, y, np.cross(u, y)]))


def grasp_height(info: ObjectInfo, X_WO: RigidTransform, fingertip_below: float) -> float:
    """Height of the grasp point: mid-height of low objects, 2.5 cm below the top of tall ones,
    never so low that the fingertips (``fingertip_below`` under the grasp point) hit the table."""
    R = X_WO.rotation().matrix()
    half_height = 0.5 * float(np.sum(np.abs(R[2, :]) * info.extents()))
    top = X_WO.translation()[2] + half_height
    bottom = X_WO.translation()[2] - half_height
    return grasp_point_height(top, bottom, fingertip_below)


def _closing_options(info: ObjectInfo, X_WO: RigidTransform) -> list[tuple[np.ndarray, float,
                                                                           np.ndarray, float]]:
    """(closing dir xy, width, along dir xy, length) for each horizontal axis that fits."""
    R = X_WO.rotation().matrix()
    ext = info.extents()
    horizontal = [i for i in range(3) if abs(R[2, i]) < 0.5]
    options = []
    if info.shape == "cylinder" and abs(R[2, 2]) > 0.5:  # upright: any direction
        for yaw in np.linspace(0, math.pi, 4, endpoint=False):
            options.append((np.array([math.cos(yaw), math.sin(yaw)]), ext[0], np.zeros(2), 0.0))
        return options
    for i in horizontal:
        if ext[i] > MAX_OPENING - FIT_MARGIN:
            continue
        others = [j for j in horizontal if j != i]
        along = R[:2, others[0]] if others else np.zeros(2)
        length = ext[others[0]] if others else 0.0
        options.append((R[:2, i] / np.linalg.norm(R[:2, i]), ext[i], along, length))
    return options


def top_down_graspable(info: ObjectInfo, X_WO: RigidTransform) -> bool:
    """Whether a top-down grasp can hold the object resting in ``X_WO`` at all, whatever lies
    around it: a horizontal box axis, or a cylinder's diameter (horizontal in any pose: across
    its axis), that the gripper opens over."""
    if info.shape == "cylinder":
        return info.extents()[0] <= MAX_OPENING - FIT_MARGIN
    return any(width <= MAX_OPENING - FIT_MARGIN for _, width, _, _ in
               _closing_options(info, X_WO))


def oracle_candidates(info: ObjectInfo, X_WO: RigidTransform, label: np.ndarray,
                      target_label: int, obstacle_labels: list[int], K: np.ndarray,
                      X_WC: np.ndarray,
                      fingertip_below: float, finger_width: float = FINGER_WIDTH,
                      samples_along: int = 9,
                      heights: np.ndarray | None = None) -> list[GraspCandidate]:
    """Ranked top-down grasps on the target (best first).

    Grasps are dropped when either finger's path is mostly covered by another object or
    when something lies on the part between the fingers (it would be squeezed or lifted
    with the target); partly covered finger paths are kept but ranked down (the planner's
    collision checks decide). With ``heights`` (``pixel_heights`` of the camera's depth),
    an obstacle pixel lower than the fingertips' reach is no cover for a finger.
    """
    p_O = X_WO.translation()
    z = grasp_height(info, X_WO, fingertip_below)
    obstacles = np.isin(label, np.asarray(obstacle_labels, dtype=label.dtype))
    blocking = obstacles if heights is None else \
        obstacles & (heights > z - fingertip_below + FINGER_CLEARANCE)
    candidates = []
    for closing, width, along, length in _closing_options(info, X_WO):
        usable = max(0.0, 0.5 * length - 0.5 * finger_width - END_MARGIN)
        offsets = np.linspace(-usable, usable, samples_along) if usable > 0 else [0.0]
        for s in offsets:
            xy = p_O[:2] + s * along
            free, blocked, covered = _footprint_visibility(
                xy, closing, width, pregrasp_opening(width), finger_width, label,
                target_label, K, X_WC, obstacles, blocking)
            if blocked > MAX_BLOCKED or covered > MAX_COVERED:
                continue
            centred = 1.0 - (abs(s) / (0.5 * length) if length > 0 else 0.0)
            score = free * (0.7 + 0.3 * centred) * (1.0 - blocked) ** 4
            for sign in (1.0, -1.0):
                R = top_down_rotation(sign * closing)
                candidates.append(GraspCandidate(RigidTransform(R, [*xy, z]).GetAsMatrix4(),
                                                 score, width, "oracle",
                                                 opening=pregrasp_opening(width)))
    candidates.sort(key=lambda c: -c.score)
    return candidates


def pixel_heights(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
    """World z of every pixel's surface (-inf where the depth is missing): the
    ``heights`` of ``oracle_candidates``."""
    z = world_image(depth, K, np.asarray(X_WC, float))[2]
    return np.where(np.isfinite(z), z, -np.inf)


def _footprint_visibility(xy, closing, width, opening, finger_width, label, target_label,
                          K, X_WC, obstacles: np.ndarray,
                          blocking: np.ndarray) -> tuple[float, float, float]:
    """In the label image: (fraction of the grasp's central strip that is target, the larger
    fraction of a finger's region that is ``blocking`` pixels, fraction of the span between
    the fingers -- the object's width -- that is ``obstacles`` pixels, i.e. other objects)."""
    import cv2

    u = np.array([closing[0], closing[1], 0.0])
    v = np.array([-closing[1], closing[0], 0.0])
    c = np.array([xy[0], xy[1], 0.0])

    def rect_mask(u0: float, u1: float) -> np.ndarray:
        half_v = 0.5 * finger_width
        pts = np.array([c + a * u + b * half_v * v
                        for a, b in ((u0, -1), (u1, -1), (u1, 1), (u0, 1))])
        mask = np.zeros(label.shape, np.uint8)
        cv2.fillConvexPoly(mask, np.round(project(pts, K, X_WC)).astype(np.int32), 1)
        return mask.astype(bool)

    def covered(mask: np.ndarray, by: np.ndarray) -> float:
        return float(np.mean(by[mask])) if np.any(mask) else 1.0

    centre = label[rect_mask(-0.01, 0.01)]
    free = float(np.mean(centre == target_label)) if centre.size else 0.0
    outer = 0.5 * opening + FINGER_THICKNESS
    blocked = max(covered(rect_mask(0.5 * opening, outer), blocking),
                  covered(rect_mask(-outer, -0.5 * opening), blocking))
    return free, blocked, covered(rect_mask(-0.5 * width, 0.5 * width), obstacles)
