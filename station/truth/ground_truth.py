"""Image-level ground truth of a scene: the target's analytic grasps that are really usable.

The antipodal labeler's positives for the target's true primitive and pose, projected into
the scene camera, keeping those whose centre lies on visible target pixels and whose finger
regions are not covered by another object (in the label image). Also the projection of a
3D grasp candidate back to an image rectangle, so every method is scored the same way.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from perception.grasp import Grasp, GraspCandidate
from perception.labeler import AntipodalLabeler, Gripper, diverse_subset, project
from station.sim.catalog import ObjectInfo

FINGER_WIDTH = Gripper.finger_width  # m, the rectangle's h: the gripper's pad width
PAD_CLEARANCE = Gripper.clearance  # m per side, as the labeler's rectangles


def _pixels_in(label: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Label values under the polygon as cv2.fillConvexPoly fills it, rasterised only over
    its bounding box (2 px margin, clipped to the image): integer vertices, so the same pixels."""
    pts = np.round(corners).astype(np.int32)
    x0, y0 = np.maximum(pts.min(axis=0) - 2, 0)
    x1, y1 = np.minimum(pts.max(axis=0) + 3, (label.shape[1], label.shape[0]))
    if x1 <= x0 or y1 <= y0:
        return label[:0, 0]
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, pts - np.array([x0, y0], np.int32), 1)
    return label[y0:y1, x0:x1][mask.astype(bool)]


def grasp_is_usable(g: Grasp, label: np.ndarray, target_label: int,
                    obstacle_labels: list[int], max_blocked: float = 0.05,
                    min_visible: float = 0.6) -> bool:
    """Centre strip mostly visible target, finger end-regions free of other objects."""
    u, v = g.closing_axis, np.array([-g.closing_axis[1], g.closing_axis[0]])
    c, hw, hh = g.center, g.w / 2, g.h / 2

    def rect(a0: float, a1: float) -> np.ndarray:
        return np.array([c + a0 * u - hh * v, c + a1 * u - hh * v,
                         c + a1 * u + hh * v, c + a0 * u + hh * v])

    strip = _pixels_in(label, rect(-0.25 * hw, 0.25 * hw))
    ends = np.concatenate([_pixels_in(label, rect(0.7 * hw, hw)),
                           _pixels_in(label, rect(-hw, -0.7 * hw))])
    if strip.size == 0 or ends.size == 0:
        return False
    visible = float(np.mean(strip == target_label))
    obstacles = np.asarray(obstacle_labels, dtype=label.dtype).reshape(1, -1)
    blocked = float(np.mean((ends[:, None] == obstacles).any(axis=1)))  # np.isin, cheaper
    return visible >= min_visible and blocked <= max_blocked


def visible_ground_truth(info: ObjectInfo, X_WO: np.ndarray, label: np.ndarray,
                         target_label: int, obstacle_labels: list[int], K: np.ndarray,
                         X_WC: np.ndarray, seed: int = 0,
                         n_samples: int = 800) -> list[Grasp]:
    """The target's analytic positives (of ``n_samples`` sampled grasps) that are visible
    and unblocked in this scene, near-duplicates thinned out after the check."""
    # Filter every sampled positive first, then thin out near-duplicates: thinning first
    # would drop a usable rectangle whenever its near-duplicate kept in its place is blocked.
    positives, _ = AntipodalLabeler().sample(info.labeler_shape(), X_WO, K, X_WC,
                                             image_size=(label.shape[1], label.shape[0]),
                                             n_samples=n_samples, seed=seed)
    usable = [g for g in positives if grasp_is_usable(g, label, target_label, obstacle_labels)]
    return diverse_subset(usable, 40)


def candidate_image_grasp(candidate: GraspCandidate, K: np.ndarray, X_WC: np.ndarray,
                          max_opening: float = Gripper.max_opening) -> Grasp:
    """The image rectangle of a 3D candidate (its own ``image_grasp`` when it has one)."""
    if candidate.image_grasp is not None:
        return candidate.image_grasp
    X = np.asarray(candidate.X_WG)
    p, x_axis = X[:3, 3], X[:3, 0]
    y_perp = X[:3, 2]
    half = min(max_opening, candidate.width + 2 * PAD_CLEARANCE) / 2
    uv = project(np.array([p - half * x_axis, p + half * x_axis,
                           p - FINGER_WIDTH / 2 * y_perp, p + FINGER_WIDTH / 2 * y_perp]),
                 K, X_WC)
    d = uv[1] - uv[0]
    centre = 0.5 * (uv[0] + uv[1])
    return Grasp(float(centre[0]), float(centre[1]), float(np.linalg.norm(d)),
                 float(np.linalg.norm(uv[3] - uv[2])), math.atan2(d[1], d[0]),
                 candidate.score)
