"""The static cell as the model files define it: the bin's pose and inner box.

The planner's place pose and the judge's "in the bin" both read the bin from the plant (its
welded pose and its collision boxes), so moving or resizing the bin model moves both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import InputError

BIN_MODEL = "bin"


@dataclass(frozen=True)
class BinBox:
    """The bin's inside, in the world: centre xy, half extents xy, floor and rim heights."""

    center: np.ndarray
    half: np.ndarray
    floor_z: float
    top_z: float

    def covers(self, position: np.ndarray, margin: float = 0.0) -> bool:
        """Whether a point's xy lies over the inside, ``margin`` inside the walls."""
        return bool(np.all(np.abs(np.asarray(position, float)[:2] - self.center)
                           < self.half - margin))

    def contains(self, position: np.ndarray, above_rim: float = 0.01) -> bool:
        """Whether a point lies inside the walls, below the rim (+ ``above_rim``)."""
        return self.covers(position) and float(position[2]) < self.top_z + above_rim


def bin_box(plant, scene_graph, plant_context=None) -> BinBox:
    """The ``bin`` model's inner box from its collision boxes (floor + walls) in the plant."""
    from pydrake.geometry import Box

    if not plant.HasModelInstanceNamed(BIN_MODEL):
        raise InputError(f"the station has no {BIN_MODEL!r} model to place objects in")
    ctx = plant_context or plant.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    lo, hi, tops, floor = [], [], [], []
    X_WB = None
    for index in plant.GetBodyIndices(plant.GetModelInstanceByName(BIN_MODEL)):
        body = plant.get_body(index)
        X = body.EvalPoseInWorld(ctx)
        X_WB = X if X_WB is None else X_WB
        for gid in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(gid)
            if not isinstance(shape, Box):
                continue
            X_BG = X_WB.inverse() @ X @ inspector.GetPoseInFrame(gid)
            half = 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
            c = X_BG.translation()
            extent = np.abs(X_BG.rotation().matrix()) @ half
            tops.append(c[2] + extent[2])
            if extent[2] < min(extent[0], extent[1]):  # flat: the floor
                floor.append(c[2] + extent[2])
                continue
            lo.append(c)
            hi.append(extent)
    if not lo or X_WB is None:
        raise InputError("the bin model has no wall boxes")
    centres, extents = np.array(lo), np.array(hi)
    inner_lo, inner_hi = np.zeros(2), np.zeros(2)
    for k in range(2):  # walls thin along k bound the inside along k with their inner faces
        thin = extents[:, k] < extents[:, 1 - k]
        plus, minus = thin & (centres[:, k] > 0), thin & (centres[:, k] < 0)
        if not plus.any() or not minus.any():
            raise InputError("the bin model lacks a wall on each side")
        inner_hi[k] = np.min(centres[plus, k] - extents[plus, k])
        inner_lo[k] = np.max(centres[minus, k] + extents[minus, k])
    centre_B = np.r_[0.5 * (inner_hi + inner_lo), 0.0]
    centre_W = X_WB.multiply(centre_B)
    z0 = X_WB.translation()[2]
    return BinBox(center=centre_W[:2].copy(), half=0.5 * (inner_hi - inner_lo),
                  floor_z=float(z0 + (max(floor) if floor else 0.0)),
                  top_z=float(z0 + max(tops)))
