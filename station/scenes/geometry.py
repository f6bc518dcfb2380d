"""Footprint geometry of resting catalog objects and non-overlapping placement on the table."""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from station.sim.catalog import ObjectInfo
from station.sim.scenario import Scenario
from station.sim.scene_spec import PlacedObject

FREE_END_ASPECT = 1.4  # lean targets: long side / short side of the footprint at least this
TABLE_RADIUS = 0.35  # m: a settled object farther than this from the workspace centre fell off


def yawed(info: ObjectInfo, yaw: float, roll: float = 0.0, pitch: float = 0.0) -> RotationMatrix:
    """The resting rotation turned by ``yaw`` about world z (tilted by roll / pitch first)."""
    return (RotationMatrix(RollPitchYaw(roll, pitch, yaw))
            @ RotationMatrix(info.resting_rotation()))


def footprint_radius(info: ObjectInfo) -> float:
    """Radius of the disc that holds the resting object's footprint at any yaw."""
    ext = np.sort(info.extents())
    return 0.5 * math.hypot(ext[1], ext[2])


def half_extent_along(info: ObjectInfo, yaw: float, direction: float) -> float:
    """Half width of the object's footprint along a world direction (support function)."""
    R = yawed(info, yaw).matrix()
    u = np.array([math.cos(direction), math.sin(direction), 0.0])
    return 0.5 * float(np.sum(np.abs(R.T @ u) * info.extents()))


def horizontal_axes(info: ObjectInfo, R: np.ndarray) -> list[int]:
    """Body axes that lie (nearly) horizontal under rotation ``R``."""
    return [i for i in range(3) if abs(R[2, i]) < 0.5]


def has_free_end(info: ObjectInfo, min_aspect: float = FREE_END_ASPECT) -> bool:
    """Whether the resting object is elongated enough that one end can be covered while the
    other stays graspable top-down (not an upright can or a near-square box)."""
    R = info.resting_rotation()
    horizontal = sorted(info.extents()[i] for i in horizontal_axes(info, R))
    if info.shape == "cylinder" and abs(R[2, 2]) > 0.5:
        return False
    return horizontal[-1] >= min_aspect * horizontal[0]


def long_axis_direction(info: ObjectInfo, yaw: float) -> float:
    """World heading of the object's longest horizontal extent in its resting pose."""
    R = yawed(info, yaw).matrix()
    axis = max(horizontal_axes(info, R), key=lambda i: info.extents()[i])
    return math.atan2(R[1, axis], R[0, axis])


def resting(info: ObjectInfo, xy, yaw: float, lift: float = 1e-3) -> PlacedObject:
    """``info`` in its resting pose at ``xy`` and ``yaw``, ``lift`` above the table."""
    return PlacedObject.from_pose(info.name, RigidTransform(
        yawed(info, yaw), [float(xy[0]), float(xy[1]), info.resting_height() + lift]))


def scatter(objects: list[ObjectInfo], taken: list, scenario: Scenario,
            seed: int) -> list[PlacedObject]:
    """Objects at random non-overlapping spots in the workspace (rejection sampling);
    ``taken`` holds (xy, radius) discs already used and is extended."""
    rng = np.random.default_rng(seed)
    center = np.asarray(scenario.scene.workspace_center, dtype=float)
    half = np.asarray(scenario.scene.workspace_half_extent, dtype=float) + 0.04
    placed = []
    for info in objects:
        radius = footprint_radius(info)
        for _ in range(200):
            xy = center + rng.uniform(-half, half)
            if all(np.linalg.norm(xy - c) > radius + r + 0.01 for c, r in taken):
                break
        else:
            xy = center + np.array([0.0, half[1] + radius])  # crowded: push to the edge
        yaw = float(rng.uniform(-math.pi, math.pi))
        placed.append(resting(info, xy, yaw))
        taken.append((xy, radius))
    return placed


def on_table(settled: list[PlacedObject], scenario: Scenario,
             radius: float = TABLE_RADIUS) -> bool:
    """Every object above the table top and within ``radius`` of the workspace centre."""
    center = np.asarray(scenario.scene.workspace_center)
    return all(o.position[2] > 0.0 and np.linalg.norm(np.asarray(o.position[:2]) - center)
               < radius for o in settled)
