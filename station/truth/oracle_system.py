"""``OracleGraspSource``: a LeafSystem that outputs ground-truth grasps on the target.

Same output type as the GraspDetector (``GraspDetections``), so the pick cycle cannot tell
them apart; only the source of the grasps differs (the plant's true target pose and the
label image -- and, when its ``depth_image`` input is connected, the rendered depth, so that
an object lower than the fingertips does not block them -- instead of SIFT matching).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

from perception.grasp import GraspDetections
from perception.grasp3d import FINGERTIP_BELOW
from station.sim.catalog import get_object
from station.truth.oracle import oracle_candidates, pixel_heights


class OracleGraspSource(LeafSystem):
    """Inputs ``label_image``, ``body_poses`` and the optional ``depth_image``; output
    ``candidates`` (GraspDetections)."""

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
        self.DeclareAbstractOutputPort("candidates", lambda: AbstractValue.Make(
            GraspDetections([])), self._calc_candidates)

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
