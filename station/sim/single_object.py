"""Rendering one catalog object alone on the table with the station camera.

Used for template images (canonical resting pose) and for the synthetic grasp dataset
(random poses and camera jitter). One station per object is built lazily and reused.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from station.sim.builder import Station, build_station
from station.sim.camera_io import CameraFrame, capture
from station.sim.catalog import get_object
from station.sim.scenario import Scenario, load_scenario
from station.sim.scene_spec import PlacedObject, SceneSpec


class SingleObjectRenderer:
    """Renders catalog objects one at a time, each in its own cached station."""

    def __init__(self, scenario: Scenario | None = None) -> None:
        self.scenario = scenario or load_scenario()
        self._stations: dict[str, tuple[Station, object]] = {}

    def station(self, name: str) -> tuple[Station, object]:
        """(station, its context) holding only object ``name`` (arm parked at home)."""
        if name not in self._stations:
            center = self.scenario.scene.workspace_center
            placed = [PlacedObject.from_pose(name, RigidTransform([*center, 0.1]))]
            station = build_station(self.scenario, SceneSpec(0, name, placed),
                                    arm_position_source=True)
            self._stations[name] = (station, station.diagram.CreateDefaultContext())
        return self._stations[name]

    def canonical_pose(self, name: str, yaw: float = 0.0) -> RigidTransform:
        """The object resting at the workspace centre with the given yaw."""
        info = get_object(name)
        R = RotationMatrix(RollPitchYaw(0, 0, yaw)) @ RotationMatrix(info.resting_rotation())
        center = self.scenario.scene.workspace_center
        return RigidTransform(R, [center[0], center[1], info.resting_height()])

    def render(self, name: str, X_WO: RigidTransform | None = None,
               X_WC: RigidTransform | None = None) -> tuple[CameraFrame, int]:
        """(camera frame, the object's render label) with the object at ``X_WO``."""
        station, context = self.station(name)
        X_WO = X_WO if X_WO is not None else self.canonical_pose(name)
        plant_ctx = station.plant.GetMyMutableContextFromRoot(context)
        station.plant.SetFreeBodyPose(plant_ctx, station.object_body(name),
                                      get_object(name).body_pose(X_WO))
        camera_ctx = station.camera.GetMyMutableContextFromRoot(context)
        station.camera.SetX_PB(camera_ctx, X_WC if X_WC is not None else station.camera_pose())
        return capture(station, context), station.object_label(name)


def object_mask(frame: CameraFrame, label: int) -> np.ndarray:
    """uint8 mask (255 on the object) from a frame's label image."""
    return np.where(frame.label == label, 255, 0).astype(np.uint8)
