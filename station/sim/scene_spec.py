"""A composed scene as data: which objects, where, which is the target (JSON round-trip)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix


@dataclass
class PlacedObject:
    """A catalog object and its pose X_WO: position (m) and quaternion (w, x, y, z)."""

    name: str
    position: list[float]
    quaternion: list[float]

    def pose(self) -> RigidTransform:
        q = np.asarray(self.quaternion, dtype=float)
        return RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(self.position))

    @classmethod
    def from_pose(cls, name: str, pose: RigidTransform) -> PlacedObject:
        q = RotationMatrix(pose.rotation()).ToQuaternion()
        return cls(name, [float(v) for v in pose.translation()],
                   [float(q.w()), float(q.x()), float(q.y()), float(q.z())])


@dataclass
class SceneSpec:
    """A settled scene: objects with their settled poses, the target and its visibility."""

    seed: int
    target: str
    objects: list[PlacedObject] = field(default_factory=list)
    occluders: list[str] = field(default_factory=list)
    visible_fraction: float = 1.0
    target_pixels: int = 0
    target_pixels_alone: int = 0
    subseed: int = 0
    attempts: int = 0
    family: str = "lean"  # the scene family that composed it (station.scenes.FAMILIES)
    graspable: bool | None = None  # the oracle has a collision-free top-down grasp (None: unknown)
    clear_grasps: int = 0  # how many of the oracle's grasps are collision-free
    touching: list[str] = field(default_factory=list)  # objects within 2 mm of the target

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SceneSpec:
        data = dict(data)
        data["objects"] = [PlacedObject(**o) for o in data.get("objects", [])]
        return cls(**data)
