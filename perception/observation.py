"""``GraspObservation``: what every grasp source outputs on its ``observation`` port.

The contract between a grasp source (the ``GraspDetector``, the oracle, a user's own
LeafSystem) and the pick cycle (``planning.pick_cycle.PickCycle``, input ``observation``)::

    GraspObservation(
        candidates,          # tuple[GraspCandidate, ...], best first (world-frame X_WG)
        reason=None,         # short tag when there is none ("target_absent", ...)
        target=None,         # the name of the object the candidates are on (None: unnamed)
        outline=None,        # (P, 2) scene pixels (x, y): the target's outline in the image
        pixels=None,         # (N, 2) scene pixels on the target's visible surface
        depth=None,          # camera z (m) of the target's visible surface
        wall_s=None,         # the source's own compute time (s)
        diagnostics={})      # free-form, for records only: no behaviour may read it

The camera-only cycle marks the target's points in its depth cloud from ``outline``,
``pixels`` and ``depth`` (``perception.scene_cloud.sense_cloud``). A source may leave all
three out: ``target_region`` then takes the convex hull of the candidates' jaw rectangles
(their ``image_grasp``, or the candidates projected into the image) as the outline and
their centres as the pixels, so a source that only outputs grasps still gets planned.
Plain numpy: no pydrake.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np

from perception.grasp import GraspCandidate, GraspDetections

_DIAG_KEYS = ("target", "target_outline", "target_pixels", "target_depth", "wall_s")


def _points(value) -> np.ndarray | None:
    if value is None:
        return None
    pts = np.asarray(value, float).reshape(-1, 2)
    return pts if len(pts) else None


@dataclass(frozen=True, eq=False)
class GraspObservation:
    """A grasp source's output: ranked candidates plus what it saw of the target."""

    candidates: tuple[GraspCandidate, ...] = ()
    reason: str | None = None
    target: str | None = None
    outline: np.ndarray | None = None
    pixels: np.ndarray | None = None
    depth: float | None = None
    wall_s: float | None = None
    diagnostics: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "candidates", tuple(self.candidates))
        object.__setattr__(self, "outline", _points(self.outline))
        object.__setattr__(self, "pixels", _points(self.pixels))
        object.__setattr__(self, "depth", None if self.depth is None else float(self.depth))
        object.__setattr__(self, "diagnostics", dict(self.diagnostics or {}))

    @classmethod
    def from_detections(cls, det: GraspDetections) -> GraspObservation:
        """The observation of a perception-core result (its target keys lifted out of the
        diagnostics, which keep the rest)."""
        diag = dict(det.diagnostics or {})
        return cls(tuple(det.candidates), det.reason, diag.get("target") or None,
                   diag.get("target_outline"), diag.get("target_pixels"),
                   diag.get("target_depth"), diag.get("wall_s"),
                   {k: v for k, v in diag.items() if k not in _DIAG_KEYS})


def as_observation(value) -> GraspObservation:
    """A ``GraspObservation`` from what a source may put on the port: an observation, a
    ``GraspDetections``, a list of candidates or a ``(list, reason)`` pair."""
    if isinstance(value, GraspObservation):
        return value
    if value is None:
        return GraspObservation((), "no_candidates")
    if isinstance(value, GraspDetections):
        return GraspObservation.from_detections(value)
    if isinstance(value, tuple) and len(value) == 2 and not isinstance(value[0],
                                                                       GraspCandidate):
        return GraspObservation(tuple(value[0]), value[1])
    return GraspObservation(tuple(value))


def project(points_W: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of world points (N, 3) in the camera ``K`` at pose ``X_WC`` (4x4)."""
    X_CW = np.linalg.inv(np.asarray(X_WC, float))
    p = np.asarray(points_W, float).reshape(-1, 3) @ X_CW[:3, :3].T + X_CW[:3, 3]
    uv = p @ np.asarray(K, float).T
    return uv[:, :2] / uv[:, 2:3]


def candidate_corners(c: GraspCandidate, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
    """(4, 2) pixels of a candidate's jaw rectangle: its ``image_grasp`` corners, else its
    world jaws (opening along G.x, finger width along G.z) projected into the image."""
    if c.image_grasp is not None:
        return c.image_grasp.corners()
    X = np.asarray(c.X_WG, float)
    half_w, half_h = 0.5 * (c.opening or c.width), 0.01
    corners = [X[:3, 3] + a * half_w * X[:3, 0] + b * half_h * X[:3, 2]
               for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return project(np.array(corners), K, X_WC)


def target_region(obs: GraspObservation, K: np.ndarray, X_WC: np.ndarray
                  ) -> tuple[np.ndarray | None, np.ndarray | None, float | None]:
    """(outline, pixels, depth) of the target for the sensed cloud: the observation's own,
    or, when it gives no outline, the hull of its candidates' jaw rectangles and their
    centres (``depth`` None: the surface is found from the pixels)."""
    if obs.outline is not None:
        return obs.outline, obs.pixels, obs.depth
    if not obs.candidates:
        return None, obs.pixels, obs.depth
    corners = np.vstack([candidate_corners(c, K, X_WC) for c in obs.candidates])
    hull = cv2.convexHull(corners.astype(np.float32))[:, 0].astype(float)
    centres = np.array([corners[4 * k:4 * k + 4].mean(axis=0)
                        for k in range(len(obs.candidates))])
    pixels = obs.pixels if obs.pixels is not None else centres
    return hull, pixels, obs.depth
