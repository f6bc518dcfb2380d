"""Model-free grasps on what no template explains: the grasp network on a depth blob.

Clearing a table, a template library does not see everything: an object with no template
view for the face it shows (a box on its end, a thin one on its side), or one whose texture
the camera sees too obliquely. When no template is detected, the depth image still shows
the objects left: pixels more than ``MIN_HEIGHT`` above the table inside the ``region``
(world xy). Each connected blob of them is an unknown object. The largest one is cropped
(a square ``CROP_FACTOR`` times its size), the grasp network predicts rectangles on the
crop as on a single-object image (Cornell style, which is what it was trained on), and the
rectangles whose centre lies on the blob become top-down 3D candidates like a detection's
(``perception.grasp3d.image_grasp_to_candidate``). The blob's pixels are the target's
points for the sensed planning scene (``target_outline`` and ``target_pixels``).

What the gripper cannot open around is not grasped: a blob whose smallest enclosing
rectangle (world xy) is wider than the stroke on both sides (a box lying flat; also two
objects touching, which a template usually explains) gets no grasp, and a rectangle is
dropped when the blob's points within half a pad length of its jaws' line span more than
the stroke along the closing axis. A blob with no grasp left is passed over for the next
largest (``diagnostics["too_wide_blobs"]`` and ``["too_wide_grasps"]`` count them).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import cv2
import numpy as np

from perception.detect_any import UNGRASPABLE
from perception.grasp import GraspDetections
from perception.grasp3d import image_grasp_to_candidate
from perception.gripper_model import GripperGeometry, default_gripper
from perception.scene_cloud import outline_mask, world_image

UNKNOWN = "unknown"  # the detections' target name
MIN_HEIGHT = 0.012  # m above the table
MAX_HEIGHT = 0.35  # m: above this it is not an object on the table (the arm)
MIN_BLOB_PX = 400
CROP_FACTOR = 2.0
MAX_GRASPS = 10
SEEDS = 300  # blob pixels handed on as the target's seed pixels
TOO_WIDE = ("too_wide_blobs", "too_wide_grasps")  # diagnostics: what the stroke cannot span


@dataclass
class UnknownObjects:
    """The network and where to look: ``region`` = (x_min, x_max, y_min, y_max) in the
    world, the table's top at ``table_z``."""

    net: object  # perception.network.grasp_net.GraspNet
    region: tuple[float, float, float, float]
    table_z: float = 0.0
    gripper: GripperGeometry = dataclasses.field(default_factory=default_gripper)

    def blobs(self, depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
              explained: np.ndarray | None = None,
              p_W: np.ndarray | None = None) -> list[np.ndarray]:
        """Boolean masks of the unknown objects in view, largest first; pixels of
        ``explained`` (a boolean image: objects a template recognised) are not unknown.
        ``p_W``: the depth image's ``world_image``, when the caller has it."""
        p_W = world_image(depth, K, X_WC) if p_W is None else p_W
        x0, x1, y0, y1 = self.region
        with np.errstate(invalid="ignore"):
            height = p_W[2] - self.table_z
            above = ((height > MIN_HEIGHT) & (height < MAX_HEIGHT) & (p_W[0] > x0)
                     & (p_W[0] < x1) & (p_W[1] > y0) & (p_W[1] < y1))
        if explained is not None:
            above &= ~explained
        above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(above, connectivity=8)
        order = sorted(range(1, n), key=lambda k: -stats[k, cv2.CC_STAT_AREA])
        return [labels == k for k in order if stats[k, cv2.CC_STAT_AREA] >= MIN_BLOB_PX]

    def detect(self, color: np.ndarray, depth: np.ndarray, K: np.ndarray,
               X_WC: np.ndarray, reason: str, diagnostics: dict | None = None
               ) -> GraspDetections:
        """Candidates on the largest unknown object; with none, an empty result that keeps
        ``reason`` (the template detection's) and ``diagnostics``. The objects that
        ``diagnostics[UNGRASPABLE]`` outlines (recognised in a pose no grasp holds) are not
        unknown."""
        depth = np.asarray(depth, dtype=np.float32)
        explained = np.zeros(depth.shape[:2], bool)
        for outline in (diagnostics or {}).get(UNGRASPABLE, []):
            explained |= outline_mask(np.asarray(outline, float), depth.shape)
        base = dict(diagnostics or {})
        wide = dict.fromkeys(TOO_WIDE, 0)
        p_W = world_image(depth, K, X_WC)
        for blob in self.blobs(depth, K, X_WC, explained, p_W):
            found = self.detect_blob(color, depth, K, X_WC, blob, reason, base, p_W)
            wide = {k: n + found.diagnostics.get(k, 0) for k, n in wide.items()}
            if found.candidates:
                return dataclasses.replace(found, diagnostics={**found.diagnostics, **wide})
        return GraspDetections([], reason, {**base, **wide} if any(wide.values()) else base)

    def detect_blob(self, color: np.ndarray, depth: np.ndarray, K: np.ndarray,
                    X_WC: np.ndarray, blob: np.ndarray, reason: str | None,
                    diagnostics: dict | None = None,
                    p_W: np.ndarray | None = None) -> GraspDetections:
        """Candidates on the object whose pixels are ``blob``; with none, an empty result
        that keeps ``reason`` and ``diagnostics`` (``p_W`` as in ``blobs``)."""
        t0 = time.perf_counter()
        base = dict(diagnostics or {})
        depth = np.asarray(depth, dtype=np.float32)
        ys, xs = np.nonzero(blob)
        blob_W = (world_image(depth, K, X_WC) if p_W is None else p_W)[:, ys, xs].T
        blob_W = blob_W[np.all(np.isfinite(blob_W), axis=1)]
        if len(blob_W) >= 3 and min(cv2.minAreaRect(blob_W[:, :2].astype(np.float32))[1]) \
                > self.gripper.max_opening:
            return GraspDetections([], reason, {**base, "too_wide_blobs": 1})
        candidates, dropped = self._grasps(color, depth, K, X_WC, blob, blob_W)
        if not candidates:
            return GraspDetections([], reason,
                                   {**base, "too_wide_grasps": dropped} if dropped else base)
        pick = np.linspace(0, len(xs) - 1, min(SEEDS, len(xs))).astype(int)
        hull = cv2.convexHull(np.column_stack([xs, ys]).astype(np.int32))[:, 0]
        return GraspDetections(candidates, None, {
            **base, "target": UNKNOWN, "fallback": "network", "template_reason": reason,
            "blob_px": int(len(xs)), "too_wide_grasps": dropped,
            "target_outline": hull.astype(float).tolist(),
            "target_pixels": np.column_stack([xs[pick], ys[pick]]).astype(float).tolist(),
            "wall_s": base.get("wall_s", 0.0) + time.perf_counter() - t0})

    def _grasps(self, color, depth, K, X_WC, mask, blob_W) -> tuple[list, int]:
        """(top-down candidates on the blob ``mask`` whose world points are ``blob_W``, how
        many were dropped as too wide)."""
        ys, xs = np.nonzero(mask)
        h, w = mask.shape
        side = int(CROP_FACTOR * max(np.ptp(xs), np.ptp(ys)) + 32)
        cx, cy = int(xs.mean()), int(ys.mean())
        x0, y0 = max(0, cx - side // 2), max(0, cy - side // 2)
        x1, y1 = min(w, x0 + side), min(h, y0 + side)
        crop_depth = np.where(np.isfinite(depth[y0:y1, x0:x1]), depth[y0:y1, x0:x1], 0.0)
        grasps = self.net.predict(np.ascontiguousarray(color[y0:y1, x0:x1]),
                                  crop_depth.astype(np.float32))
        near = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        out, dropped = [], 0
        for g in grasps:
            g = dataclasses.replace(g, x=g.x + x0, y=g.y + y0)
            u, v = int(round(g.x)), int(round(g.y))
            if not (0 <= u < w and 0 <= v < h and near[v, u]):
                continue
            cand = image_grasp_to_candidate(g, depth, K, X_WC, source="network",
                                            table_z=self.table_z)
            if cand is None:
                continue
            if self._span(cand.X_WG, blob_W) > self.gripper.max_opening:
                dropped += 1
                continue
            out.append(cand)
            if len(out) >= MAX_GRASPS:
                break
        return out, dropped

    def _span(self, X_WG: np.ndarray, points_W: np.ndarray) -> float:
        """How far ``points_W`` within half a pad length of the jaws' line of the grasp pose
        ``X_WG`` reach along its closing axis (grasp frame x; the line runs along z)."""
        X = np.asarray(X_WG, float)
        p = (points_W - X[:3, 3]) @ X[:3, :3]
        band = p[np.abs(p[:, 2]) <= 0.5 * self.gripper.pad_length, 0]
        return float(np.ptp(band)) if len(band) else 0.0
