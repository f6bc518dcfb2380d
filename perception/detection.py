"""One template -> scene detection as 3D grasp candidates (the GraspDetector's core).

``detect_candidates`` extracts the scene's features once with the matcher (``matcher.extract``:
SIFT, or XFeat for ``xfeat``/``xfeat+lg``; or takes shared ``scene_features`` of that kind),
matches the target's template, transfers its grasps and lifts them to top-down 3D grasps with
the depth image. It never raises on bad data: failures come back as an empty
``GraspDetections`` with a reason (``no_features``, ``too_few_matches``, ``target_absent``,
``implausible_homography``, ``no_transferable_grasp``, ``depth_invalid``).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from perception.features import SceneFeatures
from perception.grasp import GraspDetections
from perception.grasp3d import image_grasp_to_candidate
from perception.matching import NO_FEATURES, make_matcher
from perception.matching.base import Matcher
from perception.matching.geometry import apply_h
from perception.templates import Template
from perception.transfer import Detection, detect, matched_view, target_surface_depth

DEPTH_INVALID = "depth_invalid"
NO_TEMPLATE = "no_template"


def depth_is_valid(depth: np.ndarray | None) -> bool:
    """True when ``depth`` has at least one finite, positive pixel."""
    if depth is None:
        return False
    d = np.asarray(depth)
    return bool(d.size and np.any(np.isfinite(d) & (d > 0)))


def target_outline(det: Detection, template: Template) -> np.ndarray | None:
    """The matched view's object outline (its mask's outer contour, else the image border)
    mapped into the scene through the homography: (P, 2) scene pixels, or None."""
    if det.match.M is None:
        return None
    view = matched_view(template, det)
    if view.mask is not None and np.any(view.mask):
        contours, _ = cv2.findContours((np.asarray(view.mask) > 0).astype(np.uint8),
                                       cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        pts = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(float)
    else:
        h, w = view.image.shape[:2]
        pts = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    return apply_h(np.asarray(det.match.M), pts)


def _diagnostics(det: Detection | None, template: Template, matcher: str,
                 t0: float) -> dict:
    diag: dict = {"target": template.name, "matcher": matcher}
    if det is not None:
        res = det.match
        diag.update({k: v for k, v in res.diagnostics.items()
                     if isinstance(v, int | float | str | list) or v is None})
        diag["homography"] = None if res.M is None else np.asarray(res.M).tolist()
        diag["transferred"] = len(det.grasps)
        diag["template_indices"] = [sg.template_index for sg in det.grasps]
        outline = target_outline(det, template)  # also when no grasp transferred
        diag["target_outline"] = None if outline is None else outline.round(1).tolist()
    diag["wall_s"] = time.perf_counter() - t0
    return diag


def detect_candidates(template: Template, color: np.ndarray, depth: np.ndarray | None,
                      K: np.ndarray, X_WC: np.ndarray, matcher: str | Matcher = "ours",
                      scene_features: SceneFeatures | None = None) -> GraspDetections:
    """Ranked 3D grasps (best first) on ``template``'s object in the scene, or a reason.

    Every candidate keeps its image rectangle; ``diagnostics`` holds the match counts, the
    homography, ``template_indices`` (the template grasp each candidate came from; those
    lost to invalid depth are dropped) and ``wall_s``.
    """
    t0 = time.perf_counter()
    m = make_matcher(matcher) if isinstance(matcher, str) else matcher
    if not depth_is_valid(depth):
        return GraspDetections([], DEPTH_INVALID, _diagnostics(None, template, m.name, t0))
    fs = scene_features if scene_features is not None else m.extract(color)
    if len(fs) < 4:
        return GraspDetections([], NO_FEATURES, _diagnostics(None, template, m.name, t0))
    det = detect(template, color, depth, m, scene_features=fs)
    return lift_detection(det, template, depth, K, X_WC, m.name, t0)


def lift_detection(det: Detection, template: Template, depth: np.ndarray, K: np.ndarray,
                   X_WC: np.ndarray, matcher: str, t0: float) -> GraspDetections:
    """``det`` (a ``transfer.detect`` result of ``template``) as ranked 3D grasps with the
    diagnostics of ``detect_candidates``; ``t0`` is when the detection began."""
    fs = det.scene_features
    if det.reason is not None:
        return GraspDetections([], det.reason, _diagnostics(det, template, matcher, t0))
    candidates, kept = [], []
    for sg in det.grasps:
        c = image_grasp_to_candidate(sg.grasp, depth, K, X_WC, source=matcher)
        if c is not None:
            candidates.append(c)
            kept.append(sg.template_index)
    diag = _diagnostics(det, template, matcher, t0)
    diag["template_indices"] = kept
    pairs = det.match.pairs
    diag["target_depth"] = (target_surface_depth(np.asarray(depth), fs.pts[pairs[:, 1]])
                            if len(pairs) else None)
    diag["target_pixels"] = np.asarray(fs.pts[pairs[:, 1]], float).round(1).tolist()
    return GraspDetections(candidates, None if candidates else DEPTH_INVALID, diag)
