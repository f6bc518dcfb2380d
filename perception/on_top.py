"""What lies on a detected object, to be picked before it.

A top-down grasp on an object that something rests on carries that something along: into
the bin with it (a failed pick) or off the table. Clearing a table, a person lifts what lies
on top first. The detection names the object under it: its template outline mapped into the
scene, and its inlier features on the visible top. The depth pixels inside that outline that
rise more than ``ABOVE_M`` over the highest inlier (so not a tilted part of the object
itself) and belong to one connected region of at least ``MIN_ON_TOP_PX`` are the object on
top; the whole connected region of pixels above the target's top is its blob (it may reach
beyond the outline), handed to the unknown-object grasp network
(``perception.unknown_objects``).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from perception.scene_cloud import outline_mask, world_image

ABOVE_M = 0.02  # m above the target's highest visible feature
TOP_PERCENTILE = 95  # of the inliers' heights: the target's highest visible point
MIN_ON_TOP_PX = 300  # pixels of the region inside the outline: less is noise or an edge
MAX_ABOVE_TABLE = 0.35  # m: higher is the arm, not an object


def covering_blob(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
                  outline: Sequence | None, inliers: Sequence | None,
                  table_z: float = 0.0) -> np.ndarray | None:
    """Boolean mask of the object lying on the detected one (module docstring), or None."""
    if outline is None or inliers is None or len(inliers) < 4:
        return None
    depth = np.asarray(depth, dtype=np.float32)
    z = world_image(depth, K, X_WC)[2]
    h, w = z.shape
    uv = np.round(np.asarray(inliers, float)).astype(int)
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)]
    seen = z[uv[:, 1], uv[:, 0]]
    seen = seen[np.isfinite(seen)]
    if len(seen) < 4:
        return None
    with np.errstate(invalid="ignore"):
        above = (z > float(np.percentile(seen, TOP_PERCENTILE)) + ABOVE_M) \
            & (z < table_z + MAX_ABOVE_TABLE)
    above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    inside = outline_mask(np.asarray(outline, float), (h, w))
    n, labels = cv2.connectedComponents(above, connectivity=8)
    best, best_px = None, MIN_ON_TOP_PX - 1
    for k in range(1, n):
        blob = labels == k
        px = int(np.count_nonzero(blob & inside))
        if px > best_px:
            best, best_px = blob, px
    return best
