"""The grasp rectangle g = (x, y, w, h, theta, s) and Cornell's 4-corner form.

Angle convention (used everywhere in occgrasp):
  * image coordinates: x to the right, y down, pixels;
  * ``theta`` is the direction of the gripper's *closing* axis (the ``w`` edge), measured from
    the image +x axis towards +y (clockwise as displayed), radians, wrapped to [-pi/2, pi/2)
    because a parallel-jaw grasp is symmetric under a half turn;
  * ``w`` is the opening (length along the closing axis), ``h`` the jaw (finger) size.
Cornell rectangles list 4 corners ``p0..p3``; the first edge p0->p1 runs along the closing
axis, so ``w = |p1 - p0|`` and ``h = |p2 - p1|`` (checked on the real Cornell samples, where
the first edge is the long one that spans the object).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


def wrap_angle(theta: float) -> float:
    """Wrap an angle to [-pi/2, pi/2) (grasps are symmetric under a half turn)."""
    return (theta + math.pi / 2) % math.pi - math.pi / 2


def angle_difference(a: float, b: float) -> float:
    """Smallest absolute difference of two grasp angles modulo pi, in [0, pi/2]."""
    d = abs(wrap_angle(a - b))
    return min(d, math.pi - d)


@dataclass(frozen=True)
class Grasp:
    """An image-space parallel-jaw grasp rectangle with a confidence score."""

    x: float
    y: float
    w: float
    h: float
    theta: float
    score: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "theta", wrap_angle(float(self.theta)))

    @property
    def center(self) -> np.ndarray:
        return np.array([self.x, self.y], dtype=float)

    @property
    def closing_axis(self) -> np.ndarray:
        """Unit vector along the closing (``w``) direction in image coordinates."""
        return np.array([math.cos(self.theta), math.sin(self.theta)])

    def corners(self) -> np.ndarray:
        """The 4 corners (4x2, Cornell order: p0->p1 along the closing axis)."""
        u = self.closing_axis
        v = np.array([-u[1], u[0]])
        c = self.center
        hw, hh = self.w / 2.0, self.h / 2.0
        return np.array([c - hw * u - hh * v, c + hw * u - hh * v,
                         c + hw * u + hh * v, c - hw * u + hh * v])

    @classmethod
    def from_corners(cls, pts: np.ndarray, score: float = 1.0) -> Grasp:
        """Build from 4 Cornell-ordered corners (any parallelogram; uses mean edge lengths)."""
        p = np.asarray(pts, dtype=float).reshape(4, 2)
        if not np.all(np.isfinite(p)):
            raise ValueError("grasp rectangle has non-finite corners")
        e01 = p[1] - p[0]
        e32 = p[2] - p[3]
        w = 0.5 * (np.linalg.norm(e01) + np.linalg.norm(e32))
        h = 0.5 * (np.linalg.norm(p[2] - p[1]) + np.linalg.norm(p[3] - p[0]))
        d = e01 + e32
        theta = math.atan2(d[1], d[0])
        c = p.mean(axis=0)
        return cls(float(c[0]), float(c[1]), float(w), float(h), theta, float(score))

    def with_score(self, score: float) -> Grasp:
        return replace(self, score=float(score))

    def as_dict(self) -> dict:
        """JSON-friendly form with degrees and corners (the CLI's output schema)."""
        return {"x": self.x, "y": self.y, "w": self.w, "h": self.h,
                "theta_deg": math.degrees(self.theta), "score": self.score,
                "corners": self.corners().round(3).tolist()}


@dataclass(frozen=True)
class GraspCandidate:
    """A 3D parallel-jaw grasp for the planner: gripper ``grasp_frame`` pose in the world.

    ``X_WG`` is 4x4 (G.x = closing axis, G.y = approach direction, origin midway between the
    finger pads); ``width`` the object width across the jaws (m); ``image_grasp`` the image
    rectangle it came from (None for the oracle); ``source`` names the method; ``opening``
    the finger opening to approach with (None: the gripper's full open width).
    """

    X_WG: np.ndarray
    score: float
    width: float
    source: str = ""
    image_grasp: Grasp | None = None
    opening: float | None = None


@dataclass
class GraspDetections:
    """What a grasp source (GraspDetector, oracle) outputs: ranked candidates or a reason.

    ``reason`` is None when candidates were found, else a short tag such as
    ``"no_features"``, ``"too_few_matches"``, ``"target_absent"``, ``"depth_invalid"``.
    """

    candidates: list[GraspCandidate]
    reason: str | None = None
    diagnostics: dict | None = None
