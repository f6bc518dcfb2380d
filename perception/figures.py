"""The Fig.-8-style detection figure and the ``occgrasp detect`` JSON record.

Figure (one PNG, drawn with OpenCV): top row = template (with its grasps) | scene, joined by
the inlier match lines, the template outline mapped into the scene; bottom row = the scene with
occluded windows shaded, every transferred grasp (thin) and the best one (thick).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from core.atomic_io import write_image
from perception.grasp import Grasp
from perception.matching.geometry import apply_h

JAW = (0, 0, 255)  # BGR: the jaw (h) edges red, the opening (w) edges blue, as Cornell plots
OPEN = (255, 128, 0)
BEST = (0, 255, 255)
MAX_SCENE_PIXELS = 2_000_000  # larger scenes are shrunk for detection (peak memory ~0.6 GB)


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
    caption = np.full((28, sw, 3), 255, np.uint8)  # drawn once, on a strip of its own
    cv2.putText(caption, text, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1,
                cv2.LINE_AA)
    bottom = np.vstack([caption, bottom])
    pad = np.full((bottom.shape[0], top.shape[1] - sw, 3), 255, np.uint8)
    return np.vstack([top, np.hstack([pad[:, : (top.shape[1] - sw) // 2], bottom,
                                      pad[:, (top.shape[1] - sw) // 2:]])])


def captioned_panel(image_rgb: np.ndarray, text: str, width: int = 320,
                    font_scale: float = 0.45) -> np.ndarray:
    """``image_rgb`` resized to ``width`` (4:3) as BGR, under a white caption strip (above
    the image, hiding nothing) holding ``text``: one panel of a side-by-side figure."""
    img = cv2.resize(_bgr(image_rgb), (width, width * 3 // 4))
    caption = np.full((22, width, 3), 255, np.uint8)
    cv2.putText(caption, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, font_scale, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.vstack([caption, img])


def save_figure(path: str | Path, figure: np.ndarray) -> None:
    """Write the BGR figure atomically (creating the folder; InputError for a path that
    cannot hold an image)."""
    write_image(path, figure)


def downscale_scene(image: np.ndarray, depth: np.ndarray | None = None,
                    max_pixels: int = MAX_SCENE_PIXELS
                    ) -> tuple[np.ndarray, np.ndarray | None, float]:
    """(image, depth, scale): a scene above ``max_pixels`` shrunk (area filter; depth by
    nearest neighbour) so detection and its figure stay small; ``scale`` < 1 then."""
    h, w = image.shape[:2]
    if h * w <= max_pixels:
        return image, depth, 1.0
    scale = math.sqrt(max_pixels / (h * w))
    size = (max(1, int(w * scale)), max(1, int(h * scale)))
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    if depth is not None:
        depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
    return small, depth, size[0] / w


def detection_record(target: str, matcher: str, detection, scale: float = 1.0) -> dict:
    """The ``occgrasp detect --json`` record (grasps best first); ``scale`` is the factor the
    scene was shrunk by (``downscale_scene``): coordinates are given in the original image."""
    res = detection.match
    inv = 1.0 / scale
    M = None if res.M is None else np.diag([inv, inv, 1.0]) @ np.asarray(res.M)
    grasps = [Grasp(g.x * inv, g.y * inv, g.w * inv, g.h * inv, g.theta, g.score)
              for g in (sg.grasp for sg in detection.grasps)]
    return {"target": target, "matcher": matcher,
            "homography": None if M is None else M.tolist(),
            "inliers": res.n_inliers,
            "grasps": [dict(g.as_dict(), template_index=sg.template_index)
                       for g, sg in zip(grasps, detection.grasps, strict=True)],
            "reason": detection.reason, "scene_scale": scale,
            "diagnostics": {k: v for k, v in res.diagnostics.items()
                            if isinstance(v, int | float | str | list) or v is None}}
