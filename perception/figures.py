"""The Fig.-8-style detection figure and the ``occgrasp detect`` JSON record.

Figure (one PNG, drawn with OpenCV): top row = template (with its grasps) | scene, joined by
the inlier match lines, the template outline mapped into the scene; bottom row = the scene with
occluded windows shaded, every transferred grasp (thin) and the best one (thick).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.grasp import Grasp
from perception.matching.geometry import apply_h

JAW = (0, 0, 255)  # BGR: the jaw (h) edges red, the opening (w) edges blue, as Cornell plots
OPEN = (255, 128, 0)
BEST = (0, 255, 255)


def _bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor(np.ascontiguousarray(img[:, :, :3]), cv2.COLOR_RGB2BGR)


def draw_grasp(canvas: np.ndarray, g: Grasp, offset=(0.0, 0.0), thickness: int = 1,
               jaw_color=JAW) -> None:
    """Draw ``g`` in place (corners shifted by ``offset``)."""
    c = np.round(g.corners() + np.asarray(offset, float)).astype(np.int32)
    for i in range(4):
        color = OPEN if i % 2 == 0 else jaw_color
        cv2.line(canvas, tuple(map(int, c[i])), tuple(map(int, c[(i + 1) % 4])), color,
                 thickness, cv2.LINE_AA)


def detection_figure(template_image: np.ndarray, template_grasps, scene_image: np.ndarray,
                     detection, max_lines: int = 80) -> np.ndarray:
    """The figure as a BGR uint8 array (``detection``: a ``transfer.Detection``)."""
    t, s = _bgr(template_image), _bgr(scene_image)
    th, tw = t.shape[:2]
    sh, sw = s.shape[:2]
    top = np.full((max(th, sh), tw + sw, 3), 255, np.uint8)
    top[:th, :tw], top[:sh, tw:] = t, s
    for g in template_grasps:
        draw_grasp(top, g)
    res = detection.match
    if res.ok:
        outline = apply_h(res.M, np.array([[0, 0], [tw - 1, 0], [tw - 1, th - 1], [0, th - 1]]))
        cv2.polylines(top, [np.round(outline + [tw, 0]).astype(np.int32)], True, (0, 200, 0), 2)
        tf = detection.template_features
        step = max(1, len(res.pairs) // max_lines)
        for ti, si in res.pairs[::step]:
            p = tuple(int(v) for v in np.round(tf.pts[ti]))
            q = tuple(int(v) for v in np.round(detection.scene_features.pts[si] + [tw, 0]))
            cv2.line(top, p, q, (0, 220, 0), 1, cv2.LINE_AA)
            cv2.circle(top, q, 2, (0, 160, 0), -1)
    bottom = s.copy()
    if res.ok and res.occluded.any():  # shade occluded windows inside the target's outline
        region = np.zeros((sh, sw), np.uint8)
        cv2.fillConvexPoly(region, np.round(outline).astype(np.int32), 1)
        shade = bottom.copy()
        shade[res.occluded & (region > 0)] = (40, 40, 160)
        bottom = cv2.addWeighted(bottom, 0.6, shade, 0.4, 0)
    for sg in detection.grasps[1:]:
        draw_grasp(bottom, sg.grasp)
    if detection.grasps:
        draw_grasp(bottom, detection.grasps[0].grasp, thickness=3, jaw_color=BEST)
    text = (f"{res.diagnostics.get('matcher', '?')}: {res.n_inliers} inliers, "
            f"{len(detection.grasps)} grasps" + (f", {detection.reason}"
                                                 if detection.reason else ""))
    cv2.putText(bottom, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3)
    cv2.putText(bottom, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
    pad = np.full((bottom.shape[0], top.shape[1] - sw, 3), 255, np.uint8)
    return np.vstack([top, np.hstack([pad[:, : (top.shape[1] - sw) // 2], bottom,
                                      pad[:, (top.shape[1] - sw) // 2:]])])


def save_figure(path: str | Path, figure: np.ndarray) -> None:
    """Write the BGR figure (creating the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), figure):
        raise OSError(f"could not write figure {path}")


def detection_record(target: str, matcher: str, detection) -> dict:
    """The ``occgrasp detect --json`` record (grasps best first)."""
    res = detection.match
    return {"target": target, "matcher": matcher,
            "homography": None if res.M is None else np.asarray(res.M).tolist(),
            "inliers": res.n_inliers,
            "grasps": [dict(sg.grasp.as_dict(), template_index=sg.template_index)
                       for sg in detection.grasps],
            "reason": detection.reason,
            "diagnostics": {k: v for k, v in res.diagnostics.items()
                            if isinstance(v, int | float | str | list) or v is None}}
