"""Image grasp rectangle + depth image -> a 3D top-down parallel-jaw ``GraspCandidate``.

The gripper approaches straight down (G.y = world -z); its closing axis G.x is the image
rectangle's closing axis back-projected onto the horizontal plane; the origin is the grasp
point above the rectangle's centre. The target's top surface comes from the median valid depth
over the rectangle's centre strip; the height follows :func:`grasp_point_height` (shared with
the oracle). Pure numpy; camera frame +z forward, +x right, +y down (Drake's convention).
"""

from __future__ import annotations

import math

import numpy as np

from perception.grasp import Grasp, GraspCandidate
from perception.gripper_model import default_gripper

FINGERTIP_BELOW = default_gripper().fingertip_below  # m, fingertips below the grasp point
PAD_CLEARANCE = 0.008  # m per side between an open pad and the object (labeler rectangles)
TALL_GRASP_DEPTH = 0.025  # m below the top surface for tall objects
TABLE_MARGIN = 0.008  # fingertips stay this far above the table (the planner keeps 5 mm)
MIN_WIDTH = 0.005  # m, narrowest object width reported


def grasp_point_height(top: float, bottom: float = 0.0,
                       fingertip_below: float = FINGERTIP_BELOW) -> float:
    """World z of the grasp point for an object spanning ``bottom``..``top`` (m).

    Mid-height for low objects, ``TALL_GRASP_DEPTH`` below the top for tall ones, never so low
    that the fingertips (``fingertip_below`` under the grasp point) reach the object's bottom
    or the table at z = 0.
    """
    z = max(0.5 * (top + bottom), top - TALL_GRASP_DEPTH)
    return max(z, bottom + fingertip_below + TABLE_MARGIN, fingertip_below + TABLE_MARGIN)


def backproject(uv: np.ndarray, z: float | np.ndarray, K: np.ndarray,
                X_WC: np.ndarray) -> np.ndarray:
    """(N,2) pixels at camera depth ``z`` (m, along the optical axis) -> (N,3) world points."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    rays = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(np.asarray(K, float)).T
    p_C = rays * np.asarray(z, dtype=float).reshape(-1, 1)
    X = np.asarray(X_WC, dtype=float)
    return p_C @ X[:3, :3].T + X[:3, 3]


def strip_depth(g: Grasp, depth: np.ndarray, fraction: float = 0.25) -> float | None:
    """Median valid depth (finite, > 0) over the rectangle's centre strip: ``fraction`` of w
    along the closing axis, the full h across; None when no pixel there is valid."""
    d = np.asarray(depth)
    h, w = d.shape[:2]
    u = g.closing_axis
    v = np.array([-u[1], u[0]])
    half_u, half_v = max(0.5, 0.5 * fraction * g.w), max(0.5, 0.5 * g.h)
    n_u, n_v = max(2, int(math.ceil(2 * half_u)) + 1), max(2, int(math.ceil(2 * half_v)) + 1)
    a, b = np.meshgrid(np.linspace(-half_u, half_u, n_u), np.linspace(-half_v, half_v, n_v))
    pts = g.center + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v
    ix, iy = np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)
    inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    z = d[iy[inside], ix[inside]].astype(float)
    z = z[np.isfinite(z) & (z > 0)]
    return float(np.median(z)) if len(z) else None


def top_down_frame(closing_xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """4x4 X_WG: G.x = horizontal closing axis, G.y = world -z (approach), G.z = x cross y."""
    x = np.array([closing_xy[0], closing_xy[1], 0.0], dtype=float)
    x /= np.linalg.norm(x)
    y = np.array([0.0, 0.0, -1.0])
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    X[:3, 3] = origin
    return X


def image_grasp_to_candidate(g: Grasp, depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
                             source: str = "", table_z: float = 0.0,
                             fingertip_below: float = FINGERTIP_BELOW,
                             clearance: float = PAD_CLEARANCE) -> GraspCandidate | None:
    """The top-down 3D grasp for image rectangle ``g`` (None when the depth under its centre
    strip is invalid or the closing axis is vertical in the world).

    The object is assumed to rest on the table (``table_z``), so its height spans
    ``table_z``..top; ``width`` = w x Z / f - 2 ``clearance`` (at least ``MIN_WIDTH``).
    """
    z_cam = strip_depth(g, depth)
    if z_cam is None:
        return None
    ends = backproject(np.array([g.center - 0.5 * g.closing_axis * max(g.w, 2.0),
                                 g.center + 0.5 * g.closing_axis * max(g.w, 2.0)]),
                       z_cam, K, X_WC)
    top = backproject(g.center, z_cam, K, X_WC)[0]
    closing = ends[1, :2] - ends[0, :2]
    if np.linalg.norm(closing) < 1e-9:
        return None
    f = 0.5 * (float(K[0][0]) + float(K[1][1]))
    width = max(MIN_WIDTH, g.w * z_cam / f - 2.0 * clearance)
    z = grasp_point_height(float(top[2]), table_z, fingertip_below)
    X_WG = top_down_frame(closing, np.array([top[0], top[1], z]))
    return GraspCandidate(X_WG, float(g.score), float(width), source, g)
