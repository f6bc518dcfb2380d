"""``OracleGraspSource``: a LeafSystem that outputs ground-truth grasps on the target.

Same outputs as the GraspDetector (``observation``: a ``GraspObservation``, the contract the
pick cycle reads; ``candidates``: ``GraspDetections``), so the pick cycle cannot tell them
apart; only the source of the grasps differs (the plant's true target pose and the
label image -- and, when its ``depth_image`` input is connected, the rendered depth, so that
an object lower than the fingertips does not block them -- instead of SIFT matching).
"""

from __future__ import annotations

import time

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

from perception.grasp import GraspDetections
from perception.grasp3d import FINGERTIP_BELOW
from perception.observation import GraspObservation
from station.sim.catalog import get_object
from station.truth.oracle import oracle_candidates, pixel_heights


class OracleGraspSource(LeafSystem):
    """Inputs ``label_image``, ``body_poses`` and the optional ``depth_image``; outputs
    ``observation`` (GraspObservation: the candidates, the target's name and its label
    pixels' outline) and ``candidates`` (GraspDetections)."""

    def __init__(self, station, target: str, fingertip_below: float = FINGERTIP_BELOW) -> None:
        super().__init__()
        self._info = get_object(target)
        self._target_index = station.object_body(target).index()
        self._target_label = station.object_label(target)
        self._obstacles = station.obstacle_labels(target)
        self._K = station.intrinsics()
        self._X_WC = station.camera_pose().GetAsMatrix4()
        self._fingertip_below = fingertip_below
        self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._depth = self.DeclareAbstractInputPort("depth_image",
                                                    AbstractValue.Make(ImageDepth32F()))
        self._name = target
        self._candidates = self.DeclareAbstractOutputPort("candidates", lambda: AbstractValue.Make(
            GraspDetections([])), self._calc_candidates)
        self.DeclareAbstractOutputPort("observation", lambda: AbstractValue.Make(
            GraspObservation()), self._calc_observation)

    def _calc_observation(self, context, output) -> None:
        det: GraspDetections = self._candidates.Eval(context)
        label = np.asarray(self.get_input_port(0).Eval(context).data[:, :, 0]) \
            == self._target_label
        outline = pixels = None
        if label.any():
            contours, _ = cv2.findContours(label.astype(np.uint8), cv2.RETR_EXTERNAL,
                                           cv2.CHAIN_APPROX_SIMPLE)
            outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(float)
            ys, xs = np.nonzero(label)
            pick = np.linspace(0, len(xs) - 1, min(200, len(xs))).astype(int)
            pixels = np.column_stack([xs[pick], ys[pick]]).astype(float)
        output.set_value(GraspObservation(tuple(det.candidates), det.reason, self._name,
                                          outline, pixels, None,
                                          (det.diagnostics or {}).get("wall_s")))

    def _calc_candidates(self, context, output) -> None:
        start = time.perf_counter()
        label = np.array(self.get_input_port(0).Eval(context).data[:, :, 0], dtype=np.int32)
        X_WB = self.get_input_port(1).Eval(context)[int(self._target_index)]
        X_WO = self._info.object_pose(X_WB)
        if not np.any(label == self._target_label):
            output.set_value(GraspDetections([], "target_absent"))
            return
        heights = pixel_heights(np.asarray(self._depth.Eval(context).data)[:, :, 0], self._K,
                                self._X_WC) if self._depth.HasValue(context) else None
        candidates = oracle_candidates(self._info, X_WO, label, self._target_label,
                                       self._obstacles, self._K, self._X_WC,
                                       fingertip_below=self._fingertip_below, heights=heights)
        output.set_value(GraspDetections(candidates, None if candidates else "all_blocked",
                                         {"wall_s": time.perf_counter() - start}))
