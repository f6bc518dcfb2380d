"""``GraspDetector``: the template-matching grasp source as a Drake LeafSystem.

The only perception module that imports pydrake. Inputs: ``color_image`` (ImageRgba8U),
``depth_image`` (ImageDepth32F, metres), ``X_WC`` (abstract RigidTransform, the camera pose)
and the optional abstract ``target`` (object name; when unconnected the constructor's target
is used). With ``any_target=True`` and no name given, every template of the library is
matched against one shared scene SIFT pass and the best-supported detection is output
(``perception.detect_any``; ``diagnostics["target"]`` names the template), leaving out the
templates named in the optional abstract ``exclude`` input (a list of names) and preferring
those within ``NEAR_PX`` of the optional abstract ``near`` input (a scene-pixel outline,
(P, 2) as a list: the object being retrieved, ``station.tasks.retrieve``); with an
``UnknownObjects`` grasper, what no template explains is grasped model-free
(``perception.unknown_objects``, ``diagnostics["target"] == "unknown"``), and so is what
lies on the detected object (``perception.on_top``: it is picked first; when it has no
grasp, or ``"unknown"`` is excluded, the next detection with nothing on it is). Outputs:
``observation`` (``perception.observation.GraspObservation``: the grasp-source contract the
pick cycle reads), ``candidates`` (the same as the perception core's GraspDetections, best
first, its diagnostics untouched) and ``best_X_WG`` (abstract RigidTransform; identity when
there is no candidate — the reason is in ``observation``).
The detection is cached on the inputs only, so the scene's SIFT runs once per new image.
It never raises inside a simulation: any failure is an empty list with a reason.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import CameraConfig, ImageDepth32F, ImageRgba8U

from core.errors import InputError
from perception.detect_any import detect_any
from perception.detection import DEPTH_INVALID, NO_TEMPLATE, detect_candidates
from perception.grasp import GraspDetections
from perception.matching import MATCHERS, make_matcher
from perception.observation import GraspObservation
from perception.on_top import covering_blob
from perception.scene_cloud import grown_mask, outline_mask
from perception.templates import TemplateLibrary
from perception.unknown_objects import UNKNOWN, UnknownObjects

log = logging.getLogger(__name__)
DETECTOR_ERROR = "detector_error"
NEAR_PX = 40  # px (about 5 cm on the table) around the ``near`` outline


def near_mask(outline, shape: tuple[int, int], grow_px: int = NEAR_PX) -> np.ndarray | None:
    """The filled ``outline`` (scene pixels) grown by ``grow_px``, as a boolean image; None
    for an empty or missing outline."""
    if outline is None or len(outline) < 3:
        return None
    return grown_mask(outline_mask(np.asarray(outline, float), shape), grow_px)


def camera_matrix(intrinsics) -> np.ndarray:
    """3x3 K from a K-like array or a Drake ``CameraConfig`` (its color camera)."""
    if intrinsics is None:
        raise InputError("GraspDetector needs the camera intrinsics: a 3x3 K or the "
                         "scenario's CameraConfig")
    if isinstance(intrinsics, CameraConfig):
        color, _ = intrinsics.MakeCameras()
        return np.asarray(color.core().intrinsics().intrinsic_matrix())
    K = np.asarray(intrinsics, float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"bad camera intrinsics {K.tolist()}: fx and fy must be positive")
    return K


class GraspDetector(LeafSystem):
    """Finds the target's template in the camera image and outputs its transferred grasps."""

    def __init__(self, library: TemplateLibrary | str | Path, matcher: str = "ours",
                 target: str | None = None, intrinsics=None, any_target: bool = False,
                 unknown: UnknownObjects | None = None, on_top_first: bool = True,
                 **matcher_params) -> None:
        """``intrinsics``: the camera's 3x3 K, or the ``CameraConfig`` it is made from (the
        scenario's camera: ``Station.intrinsics()`` or ``scenario.camera``). ``any_target``:
        with no target named, detect the best-supported template of the library, and when
        none is, grasp the largest unknown object with ``unknown``'s network (unless
        ``"unknown"`` is in the ``exclude`` input), and with ``on_top_first`` what lies on
        the detected object, with the same network, before it."""
        super().__init__()
        self._lib = library if isinstance(library, TemplateLibrary) else TemplateLibrary.load(
            library)
        if matcher not in MATCHERS:
            raise InputError(f"unknown matcher {matcher!r}; choose from {sorted(MATCHERS)}")
        self._matcher = make_matcher(matcher, **matcher_params)
        self._target = target or ""
        self._any_target = bool(any_target)
        self._unknown = unknown
        self._on_top_first = bool(on_top_first)
        if self._target:
            self._lib.get(self._target)  # InputError now, not inside the simulation
        self._K = camera_matrix(intrinsics)
        self._color = self.DeclareAbstractInputPort("color_image",
                                                    AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image",
                                                    AbstractValue.Make(ImageDepth32F()))
        self._pose = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        self._target_port = self.DeclareAbstractInputPort("target", AbstractValue.Make(""))
        self._exclude_port = self.DeclareAbstractInputPort("exclude", AbstractValue.Make([]))
        self._near_port = self.DeclareAbstractInputPort("near", AbstractValue.Make([]))
        inputs = {self.all_input_ports_ticket()}
        self._candidates = self.DeclareAbstractOutputPort(
            "candidates", lambda: AbstractValue.Make(GraspDetections([])),
            self._calc_candidates, prerequisites_of_calc=inputs)
        self.DeclareAbstractOutputPort(
            "observation", lambda: AbstractValue.Make(GraspObservation()),
            self._calc_observation, prerequisites_of_calc=inputs)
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
        if not name and self._any_target:
            skip = set(self._exclude_port.Eval(context)) if self._exclude_port.HasValue(
                context) else set()
            color, depth, X_WC = self._images(context)
            near = near_mask(self._near_port.Eval(context), depth.shape) \
                if self._near_port.HasValue(context) else None
            on_top = None
            if self._unknown is not None and self._on_top_first:
                def on_top(found: GraspDetections) -> GraspDetections | None:
                    return self._lift_on_top(found, color, depth, X_WC, UNKNOWN not in skip)
            found = detect_any(self._lib, color, depth, self._K, X_WC, self._matcher,
                               [n for n in self._lib.names() if n not in skip], near=near,
                               accept=on_top)
            if self._unknown is None or UNKNOWN in skip or found.reason == DEPTH_INVALID \
                    or found.candidates:
                return found
            return self._unknown.detect(color, depth, self._K, X_WC, found.reason,
                                        found.diagnostics)
        if not name or name not in self._lib:
            return GraspDetections([], NO_TEMPLATE, {"target": name, "library": str(
                self._lib.root)})
        color, depth, X_WC = self._images(context)
        return detect_candidates(self._lib.get(name), color, depth,
                                 self.intrinsics(color.shape), X_WC, self._matcher)

    def _lift_on_top(self, found: GraspDetections, color: np.ndarray, depth: np.ndarray,
                     X_WC: np.ndarray, grasp_it: bool = True) -> GraspDetections | None:
        """``found`` when nothing lies on its object (``perception.on_top``); else, with
        ``grasp_it``, the unknown-object grasps of what does (``diagnostics["on_top_of"]``
        names the object under); None when what lies on it has no grasp (or ``grasp_it`` is
        False): picking the object under would carry it along, so another detection is
        taken (``detect_any``'s ``accept``)."""
        diag = found.diagnostics
        blob = covering_blob(depth, self._K, X_WC, diag.get("target_outline"),
                             diag.get("target_pixels"), self._unknown.table_z)
        if blob is None:
            return found
        if not grasp_it:
            return None
        on_top = self._unknown.detect_blob(color, depth, self._K, X_WC, blob, None, {
            "matcher": diag.get("matcher"), "templates": diag.get("templates"),
            "on_top_of": diag.get("target"), "ranking": diag.get("ranking")})
        return on_top if on_top.candidates else None

    def _images(self, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(RGB image, depth in metres, X_WC 4x4) from the inputs."""
        color = np.asarray(self._color.Eval(context).data)[:, :, :3]
        depth = np.asarray(self._depth.Eval(context).data)[:, :, 0]
        return color, depth, self._pose.Eval(context).GetAsMatrix4()

    def intrinsics(self, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """The camera's K (``shape`` is accepted for callers that pass the image's)."""
        return self._K

    def _calc_candidates(self, context, output) -> None:
        try:
            result = self._detect(context)
        except Exception as err:  # noqa: BLE001  (never raise inside a simulation)
            log.exception("GraspDetector failed")
            result = GraspDetections([], DETECTOR_ERROR, {"error": f"{type(err).__name__}: "
                                                                   f"{err}"})
        output.set_value(result)

    def _calc_observation(self, context, output) -> None:
        output.set_value(GraspObservation.from_detections(self._candidates.Eval(context)))

    def _calc_best(self, context, output) -> None:
        det: GraspDetections = self._candidates.Eval(context)
        output.set_value(RigidTransform(np.asarray(det.candidates[0].X_WG)) if det.candidates
                         else RigidTransform())
