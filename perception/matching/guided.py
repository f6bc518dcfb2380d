"""Guided matching: re-find the template features that the global ratio test lost.

Lowe's ratio test compares a template feature's best scene match with its second best over
the whole scene, so a correct match is lost whenever something similar appears anywhere else
(repeated texture, another object with the same print, the occluder's edge). Once a few
verified matches give a rough template -> scene map, each template feature only needs to be
looked up near where the map predicts it (Hartley & Zisserman, section 4.8): the nearest
scene feature in descriptor space within ``radius`` px of the prediction, accepted when its
descriptor distance is below an absolute bound (unrelated SIFT pairs almost never fall below
it: measured on the benchmark scenes, 0.1 % of a wrong template's lookups do at 250) and its
keypoint orientation turned by the seeds' common rotation. The search never extracts
features again: it runs on the shared scene features.
"""

from __future__ import annotations

import cv2
import numpy as np

from perception.features import SceneFeatures, TemplateFeatures
from perception.matching.geometry import apply_h

MAX_DESCRIPTOR_DIST = 250.0  # L2 between OpenCV SIFT descriptors (norm ~512)
MAX_ANGLE_DEG = 30.0  # keypoint orientation change allowed around the seeds' common one


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a, float) + 180.0) % 360.0 - 180.0


def seed_rotation_deg(template: TemplateFeatures, scene: SceneFeatures,
                      pairs: np.ndarray) -> float:
    """Circular mean of the keypoint orientation change over the seed ``pairs``."""
    d = np.radians(scene.angles[pairs[:, 1]] - template.angles[pairs[:, 0]])
    return float(np.degrees(np.arctan2(np.sin(d).mean(), np.cos(d).mean())))


def similarity_guide(template: TemplateFeatures, scene: SceneFeatures, pairs: np.ndarray,
                     thresh: float = 5.0, min_inliers: int = 3,
                     seed: int = 0) -> np.ndarray | None:
    """A 3x3 similarity fitted to ``pairs`` by RANSAC (2-point minimal set), or None when
    fewer than ``min_inliers`` pairs agree: the guide when too few seeds for a homography."""
    if len(pairs) < max(2, min_inliers):
        return None
    cv2.setRNGSeed(seed)
    A, mask = cv2.estimateAffinePartial2D(template.pts[pairs[:, 0]], scene.pts[pairs[:, 1]],
                                          method=cv2.RANSAC, ransacReprojThreshold=thresh)
    if A is None or mask is None or int(mask.sum()) < min_inliers:
        return None
    return np.vstack([A, [0.0, 0.0, 1.0]])


def guided_matches(template: TemplateFeatures, scene: SceneFeatures, M: np.ndarray,
                   rotation_deg: float, radius: float,
                   max_dist: float = MAX_DESCRIPTOR_DIST,
                   max_angle_deg: float = MAX_ANGLE_DEG) -> np.ndarray:
    """(K,2) (template idx, scene idx) pairs: each template feature's descriptor-nearest
    scene feature within ``radius`` px of ``M``'s prediction, kept when the distance is below
    ``max_dist`` and the orientation change is within ``max_angle_deg`` of ``rotation_deg``;
    a scene feature claimed twice keeps its closer match."""
    empty = np.zeros((0, 2), dtype=np.int64)
    if len(template) == 0 or len(scene) == 0:
        return empty
    with np.errstate(all="ignore"):
        pred = apply_h(M, template.pts)
    ok = np.all(np.isfinite(pred), axis=1)
    if not ok.any():
        return empty
    # Only scene features inside the predicted outline's box (+ radius) can be candidates.
    lo, hi = pred[ok].min(axis=0) - radius, pred[ok].max(axis=0) + radius
    s_idx = np.flatnonzero(np.all((scene.pts >= lo) & (scene.pts <= hi), axis=1))
    t_idx = np.flatnonzero(ok)
    if not len(s_idx):
        return empty
    P, Q = pred[t_idx].astype(np.float32), scene.pts[s_idx].astype(np.float32)
    d2 = (P * P).sum(1)[:, None] + (Q * Q).sum(1)[None, :] - 2.0 * (P @ Q.T)
    ti, sj = np.nonzero(d2 <= radius * radius)
    if not len(ti):
        return empty
    t, s = t_idx[ti], s_idx[sj]
    turn = np.abs(_wrap_deg(scene.angles[s] - template.angles[t] - rotation_deg))
    keep = turn <= max_angle_deg
    t, s = t[keep], s[keep]
    dist = np.linalg.norm(template.descriptors[t] - scene.descriptors[s], axis=1)
    keep = dist < max_dist
    t, s, dist = t[keep], s[keep], dist[keep]
    if not len(t):
        return empty
    order = np.argsort(dist, kind="stable")
    _, first_t = np.unique(t[order], return_index=True)  # best scene feature per template one
    sel = order[first_t]
    order = sel[np.argsort(dist[sel], kind="stable")]
    _, first_s = np.unique(s[order], return_index=True)  # each scene feature used once
    sel = np.sort(order[first_s])
    return np.c_[t[sel], s[sel]].astype(np.int64)


def union_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairs of ``a`` then those of ``b`` whose template and scene features are both new."""
    if not len(a):
        return b
    used_t, used_s = set(a[:, 0].tolist()), set(a[:, 1].tolist())
    extra = [p for p in b.tolist() if p[0] not in used_t and p[1] not in used_s]
    return np.vstack([a, np.asarray(extra, dtype=np.int64).reshape(-1, 2)]).astype(np.int64)
