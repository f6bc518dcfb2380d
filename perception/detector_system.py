"""``GraspDetector``: the template-matching grasp source as a Drake LeafSystem.

The only perception module that imports pydrake. Inputs: ``color_image`` (ImageRgba8U),
``depth_image`` (ImageDepth32F, metres), ``X_WC`` (abstract RigidTransform, the camera pose)
and the optional abstract ``target`` (object name; when unconnected the constructor's target
is used). Outputs: ``candidates`` (GraspDetections, best first) and ``best_X_WG`` (abstract
RigidTransform; identity when there is no candidate — the reason is in ``candidates``).
The detection is cached on the inputs only, so the scene's SIFT runs once per new image.
It never raises inside a simulation: any failure is an empty list with a reason.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from perception.detection import NO_TEMPLATE, detect_candidates
from perception.errors import InputError
from perception.grasp import GraspDetections
from perception.matching import MATCHERS, make_matcher
from perception.templates import TemplateLibrary

log = logging.getLogger(__name__)
DETECTOR_ERROR = "detector_error"
DEFAULT_FOV_Y_DEG = 40.0  # the station camera (docs/architecture.md)


class GraspDetector(LeafSystem):
    """Finds the target's template in the camera image and outputs its transferred grasps."""

    def __init__(self, library: TemplateLibrary | str | Path, matcher: str = "ours",
                 target: str | None = None, intrinsics: np.ndarray | None = None,
                 fov_y_deg: float = DEFAULT_FOV_Y_DEG, **matcher_params) -> None:
        """``intrinsics``: the camera's 3x3 K; without it K is a centred pinhole with
        ``fov_y_deg`` for the incoming image size (the station camera's model)."""
        super().__init__()
        self._K = None if intrinsics is None else np.asarray(intrinsics, float).reshape(3, 3)
        self._fov_y = math.radians(fov_y_deg)
        self._lib = library if isinstance(library, TemplateLibrary) else TemplateLibrary.load(
            library)
        if matcher not in MATCHERS:
            raise InputError(f"unknown matcher {matcher!r}; choose from {sorted(MATCHERS)}")
        self._matcher = make_matcher(matcher, **matcher_params)
        self._target = target or ""
        if self._target:
            self._lib.get(self._target)  # InputError now, not inside the simulation
        self._color = self.DeclareAbstractInputPort("color_image",
                                                    AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image",
                                                    AbstractValue.Make(ImageDepth32F()))
        self._pose = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self._target_port = self.DeclareAbstractInputPort("target", AbstractValue.Make(""))
        inputs = {self.all_input_ports_ticket()}
        self._candidates = self.DeclareAbstractOutputPort(
            "candidates", lambda: AbstractValue.Make(GraspDetections([])),
            self._calc_candidates, prerequisites_of_calc=inputs)
        self.DeclareAbstractOutputPort(
            "best_X_WG", lambda: AbstractValue.Make(RigidTransform()), self._calc_best,
            prerequisites_of_calc=inputs)

    @property
    def library(self) -> TemplateLibrary:
        return self._lib

    @property
    def matcher_name(self) -> str:
        return self._matcher.name

    def target(self, context) -> str:
        """The target in effect: the ``target`` input when connected, else the constructor's."""
        if self._target_port.HasValue(context):
            name = self._target_port.Eval(context)
            if name:
                return str(name)
        return self._target

    def _detect(self, context) -> GraspDetections:
        name = self.target(context)
        if not name or name not in self._lib:
            return GraspDetections([], NO_TEMPLATE, {"target": name, "library": str(
                self._lib.root)})
        color = np.asarray(self._color.Eval(context).data)[:, :, :3]
        depth = np.asarray(self._depth.Eval(context).data)[:, :, 0]
        X_WC = self._pose.Eval(context).GetAsMatrix4()
        return detect_candidates(self._lib.get(name), color, depth,
                                 self.intrinsics(color.shape), X_WC, self._matcher)

    def intrinsics(self, shape: tuple[int, ...]) -> np.ndarray:
        """K for an image of ``shape`` (the given one, else the fov_y pinhole)."""
        if self._K is not None:
            return self._K
        h, w = shape[:2]
        f = 0.5 * h / math.tan(0.5 * self._fov_y)
        return np.array([[f, 0.0, 0.5 * w], [0.0, f, 0.5 * h], [0.0, 0.0, 1.0]])

    def _calc_candidates(self, context, output) -> None:
        try:
            result = self._detect(context)
        except Exception as err:  # noqa: BLE001  (never raise inside a simulation)
            log.exception("GraspDetector failed")
            result = GraspDetections([], DETECTOR_ERROR, {"error": f"{type(err).__name__}: "
                                                                   f"{err}"})
        output.set_value(result)

    def _calc_best(self, context, output) -> None:
        det: GraspDetections = self._candidates.Eval(context)
        output.set_value(RigidTransform(np.asarray(det.candidates[0].X_WG)) if det.candidates
                         else RigidTransform())
