"""A grasp source of your own: one grasp across the largest depth blob's short axis.

Run it:  occgrasp evaluate --methods ours,examples.custom_detector:make --episodes 3 --out out/mine
"""

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from perception.grasp import GraspCandidate
from perception.observation import GraspObservation


class BlobGrasp(LeafSystem):
    """Inputs ``depth_image``, ``X_WC``; output ``observation`` (a GraspObservation)."""

    def __init__(self, K: np.ndarray, min_height: float = 0.01) -> None:
        super().__init__()  # min_height: m above the table (z = 0) that is an object
        self._K, self._min_height = np.asarray(K, float), min_height
        self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractOutputPort("observation", lambda: AbstractValue.Make(
            GraspObservation()), self._calc)

    def _world(self, uv: np.ndarray, z: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
        rays = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(self._K).T
        return (rays * z[:, None]) @ X_WC[:3, :3].T + X_WC[:3, 3]

    def _calc(self, context, output) -> None:
        depth = np.asarray(self.get_input_port(0).Eval(context).data)[:, :, 0]
        X_WC = self.get_input_port(1).Eval(context).GetAsMatrix4()
        z, uv = np.where(np.isfinite(depth), depth, 0.0), np.indices(depth.shape)[::-1]
        height = self._world(uv.reshape(2, -1).T, z.ravel(), X_WC)[:, 2]
        mask = ((height.reshape(depth.shape) > self._min_height) & (z > 0)).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask)
        if n < 2:
            return output.set_value(GraspObservation((), "target_absent"))
        blob = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        ys, xs = np.nonzero(blob)
        (cx, cy), (w, h), angle = cv2.minAreaRect(np.column_stack([xs, ys]).astype(np.float32))
        a = np.radians(angle if w < h else angle + 90.0)  # the short side's direction
        ends = [[cx, cy]] + 0.5 * min(w, h) * np.array([[-1.0], [1.0]]) * [np.cos(a), np.sin(a)]
        top = self._world(ends, np.full(2, np.median(z[blob])), X_WC)
        (px, py, pz), span = top.mean(axis=0), top[1, :2] - top[0, :2]
        c, s = span / np.linalg.norm(span)  # G.x closing, G.y approach (down), G.z = x cross y
        X_WG = np.array([[c, 0, -s, px], [s, 0, c, py], [0, -1, 0, max(pz / 2, pz - 0.03)],
                         [0, 0, 0, 1]])
        grasp = GraspCandidate(X_WG, 1.0, float(np.linalg.norm(span)), "blob")
        pixels = np.column_stack([xs, ys])
        output.set_value(GraspObservation(  # outline, pixels and depth of what it grasps
            (grasp,), None, None, cv2.convexHull(pixels.astype(np.int32))[:, 0],
            pixels[:: max(1, len(xs) // 200)], float(np.median(z[blob]))))


def make(ctx) -> BlobGrasp:
    """The factory ``--methods examples.custom_detector:make`` calls with a SourceContext."""
    return BlobGrasp(ctx.intrinsics)
