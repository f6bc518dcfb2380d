"""Signed distances between a point cloud and Drake collision shapes, in numpy.

The sensed planning scene checks the robot against the camera's points (and a carried object's
points against the static cell) with signed-distance queries of the shapes at the points:
boxes, spheres, cylinders and capsules, all points of one shape at once. Each shape has a
bounding sphere, so only the points near it are evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Sphere


@dataclass(frozen=True)
class ShapeAt:
    """One collision shape: its kind, parameters and pose ``X_BS`` in body ``body``'s frame
    (``body`` None: the pose is in the world)."""

    name: str
    kind: str  # box, sphere, cylinder, capsule
    params: tuple[float, ...]  # box: half extents; sphere: r; cylinder/capsule: r, half length
    X_BS: np.ndarray  # 4x4
    body: int | None
    gripper: bool = False

    @property
    def radius(self) -> float:
        """Radius of a sphere about the shape's origin that holds the whole shape."""
        p = self.params
        if self.kind == "box":
            return float(np.linalg.norm(p))
        if self.kind == "sphere":
            return float(p[0])
        if self.kind == "capsule":
            return float(p[0] + p[1])
        return float(np.hypot(p[0], p[1]))


def shape_from_drake(name: str, shape, X_BS: np.ndarray, body: int | None,
                     gripper: bool = False) -> ShapeAt | None:
    """A ``ShapeAt`` for a Drake Box / Sphere / Cylinder / Capsule (None for other shapes)."""
    if isinstance(shape, Box):
        return ShapeAt(name, "box", (shape.width() / 2, shape.depth() / 2, shape.height() / 2),
                       X_BS, body, gripper)
    if isinstance(shape, Sphere):
        return ShapeAt(name, "sphere", (shape.radius(),), X_BS, body, gripper)
    if isinstance(shape, Cylinder):
        return ShapeAt(name, "cylinder", (shape.radius(), shape.length() / 2), X_BS, body,
                       gripper)
    if isinstance(shape, Capsule):
        return ShapeAt(name, "capsule", (shape.radius(), shape.length() / 2), X_BS, body,
                       gripper)
    return None


def local_signed_distance(kind: str, params: tuple[float, ...], p: np.ndarray) -> np.ndarray:
    """Signed distance (m, negative inside) of points ``p`` (N, 3, in the shape's frame)."""
    if kind == "box":
        q = np.abs(p) - np.asarray(params)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)
    if kind == "sphere":
        return np.linalg.norm(p, axis=1) - params[0]
    r, half = params
    if kind == "capsule":
        axis = np.c_[np.zeros(len(p)), np.zeros(len(p)), np.clip(p[:, 2], -half, half)]
        return np.linalg.norm(p - axis, axis=1) - r
    d = np.c_[np.hypot(p[:, 0], p[:, 1]) - r, np.abs(p[:, 2]) - half]
    return np.minimum(d.max(axis=1), 0.0) + np.linalg.norm(np.maximum(d, 0.0), axis=1)


@dataclass
class Closest:
    """The nearest (shape, point) pair found: signed distance, shape, point index."""

    distance: float
    shape: ShapeAt
    point: int


class HeightMap:
    """The highest point per ``cell`` x ``cell`` column of a cloud: a cheap test that a shape
    lies entirely above every point below its footprint."""

    def __init__(self, points: np.ndarray, cell: float = 0.01):
        self.cell = cell
        self.lo = points[:, :2].min(axis=0)
        idx = np.floor((points[:, :2] - self.lo) / cell).astype(int)
        self.top = np.full(idx.max(axis=0) + 1, -np.inf)
        np.maximum.at(self.top, (idx[:, 0], idx[:, 1]), points[:, 2])

    def below(self, centres: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """(S,) highest cloud z within each sphere's xy square (-inf where there is none)."""
        lo = np.floor((centres[:, :2] - reach[:, None] - self.lo) / self.cell).astype(int)
        hi = np.floor((centres[:, :2] + reach[:, None] - self.lo) / self.cell).astype(int) + 1
        shape = np.array(self.top.shape)
        lo, hi = np.clip(lo, 0, shape), np.clip(hi, 0, shape)
        out = np.full(len(centres), -np.inf)
        for k in range(len(centres)):
            if np.all(hi[k] > lo[k]):
                out[k] = self.top[lo[k, 0]:hi[k, 0], lo[k, 1]:hi[k, 1]].max()
        return out


class ShapeSet:
    """Shapes stacked for batched poses: ``closest`` evaluates them against a cloud."""

    def __init__(self, shapes: list[ShapeAt]):
        self.shapes = list(shapes)
        self.X_BS = np.array([s.X_BS for s in self.shapes]).reshape(-1, 4, 4)
        self.bodies = sorted({s.body for s in self.shapes if s.body is not None})
        slot = {b: k for k, b in enumerate(self.bodies)}
        self.slot = np.array([slot.get(s.body, -1) for s in self.shapes], dtype=int)
        self.reach = np.array([s.radius for s in self.shapes])

    def __len__(self) -> int:
        return len(self.shapes)

    def world_poses(self, body_poses: np.ndarray | None) -> np.ndarray:
        """(S, 4, 4) X_WS for body poses (B, 4, 4) in ``self.bodies`` order."""
        if body_poses is None or not len(self.bodies):
            return self.X_BS
        fixed = self.slot < 0
        X = body_poses[np.maximum(self.slot, 0)] @ self.X_BS
        X[fixed] = self.X_BS[fixed]
        return X

    def closest(self, body_poses: np.ndarray | None, points: np.ndarray, max_distance: float,
                bounds: tuple[np.ndarray, np.ndarray] | None = None,
                heights: HeightMap | None = None) -> Closest | None:
        """The pair of smallest signed distance below ``max_distance`` between the shapes
        (their bodies at ``body_poses``) and ``points`` (N, 3 world), or None. ``bounds``:
        the points' (min, max) corners and ``heights`` their ``HeightMap``, when the caller
        has them (shapes wholly above the points below them are skipped)."""
        if not len(points) or not self.shapes:
            return None
        lo, hi = bounds if bounds is not None else (points.min(axis=0), points.max(axis=0))
        X = self.world_poses(body_poses)
        reach = self.reach + max_distance
        centres = X[:, :3, 3]
        near_box = np.all((centres + reach[:, None] >= lo) & (centres - reach[:, None] <= hi),
                          axis=1)
        if heights is not None and near_box.any():
            k = np.flatnonzero(near_box)
            near_box[k] &= centres[k, 2] - reach[k] <= heights.below(centres[k], reach[k])
        best: Closest | None = None
        for k in np.flatnonzero(near_box):  # only shapes whose bounding sphere meets the box
            s, centre = self.shapes[k], centres[k]
            near = np.flatnonzero(np.sum((points - centre) ** 2, axis=1) < reach[k] ** 2)
            if not len(near):
                continue
            local = (points[near] - centre) @ X[k, :3, :3]
            d = local_signed_distance(s.kind, s.params, local)
            i = int(np.argmin(d))
            if d[i] < max_distance and (best is None or d[i] < best.distance):
                best = Closest(float(d[i]), s, int(near[i]))
        return best


def body_shapes(plant, scene_graph, bodies, gripper_instance=None) -> list[ShapeAt]:
    """The collision shapes of ``bodies`` (Drake bodies) in their body frames."""
    inspector = scene_graph.model_inspector()
    out = []
    for body in bodies:
        is_gripper = gripper_instance is not None and body.model_instance() == gripper_instance
        for gid in plant.GetCollisionGeometriesForBody(body):
            name = f"{plant.GetModelInstanceName(body.model_instance())}::{body.name()}"
            X_BS = inspector.GetPoseInFrame(gid).GetAsMatrix4()
            shape = shape_from_drake(name, inspector.GetShape(gid), X_BS, int(body.index()),
                                     is_gripper)
            if shape is not None:
                out.append(shape)
    return out


def world_shapes(shapes: list[ShapeAt], poses: dict[int, np.ndarray]) -> list[ShapeAt]:
    """``shapes`` re-expressed in the world (``body`` None) for fixed body ``poses``."""
    return [ShapeAt(s.name, s.kind, s.params,
                    s.X_BS if s.body is None else poses[s.body] @ s.X_BS, None, s.gripper)
            for s in shapes]
