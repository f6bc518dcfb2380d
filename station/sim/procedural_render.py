"""Rendering a procedural object alone on the table with the station camera.

The catalog path (``station.sim.single_object``) builds a full station per object; a procedural
object is new for (almost) every image, so it gets a light diagram instead: MultibodyPlant +
SceneGraph from the scenario's plant configuration, the table, the object parsed from its
URDF text and the station camera (``station.sim.plant_camera.add_plant_with_camera``).
Building one takes ~15 ms against ~90 ms for its first render (measured on this machine),
so diagrams are built per object and the last few are kept for redraws of the same object
(a pose without a positive grasp).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from station.sim.builder import OBJECT_BODY
from station.sim.camera_io import CameraFrame, capture
from station.sim.plant_camera import add_plant_with_camera, add_table
from station.sim.procedural_objects import ProceduralObject
from station.sim.scenario import Scenario, load_scenario


@dataclass
class ProceduralScene:
    """One object on the table with the camera; answers ``capture`` like a ``Station``."""

    diagram: object
    plant: object
    camera: object
    body: object
    context: object

    def intrinsics(self) -> np.ndarray:
        """3x3 pinhole intrinsics of the color camera."""
        return np.asarray(self.camera.default_color_render_camera().core().intrinsics()
                          .intrinsic_matrix())

    def camera_pose(self) -> RigidTransform:
        """The scenario's camera pose X_WC."""
        return self.camera.default_X_PB()

    @property
    def object_label(self) -> int:
        """The object's render label in the label image."""
        return int(self.body.index())


def build_scene(obj: ProceduralObject, scenario: Scenario) -> ProceduralScene:
    """The light diagram of ``obj`` on the table (see the module docstring)."""
    builder = DiagramBuilder()

    def populate(parser, plant):
        add_table(parser, plant)
        (instance,) = parser.AddModelsFromString(obj.urdf(), "urdf")
        return instance

    added = add_plant_with_camera(builder, scenario, populate)
    plant, camera, instance = added.plant, added.camera, added.models
    diagram = builder.Build()
    return ProceduralScene(diagram, plant, camera, plant.GetBodyByName(OBJECT_BODY, instance),
                           diagram.CreateDefaultContext())


class ProceduralRenderer:
    """Renders procedural objects one at a time; keeps the last ``keep`` diagrams."""

    def __init__(self, scenario: Scenario | None = None, keep: int = 4) -> None:
        self.scenario = scenario or load_scenario()
        self.keep = keep
        self._scenes: OrderedDict[str, ProceduralScene] = OrderedDict()

    def scene(self, obj: ProceduralObject) -> ProceduralScene:
        """The (cached) diagram of ``obj``, keyed by its URDF text."""
        key = obj.urdf()
        if key in self._scenes:
            self._scenes.move_to_end(key)
        else:
            self._scenes[key] = build_scene(obj, self.scenario)
            while len(self._scenes) > self.keep:
                self._scenes.popitem(last=False)
        return self._scenes[key]

    def render(self, obj: ProceduralObject, X_WO: RigidTransform,
               X_WC: RigidTransform | None = None) -> tuple[CameraFrame, int]:
        """(camera frame, the object's render label) with ``obj`` at ``X_WO``."""
        scene = self.scene(obj)
        context = scene.context
        scene.plant.SetFreeBodyPose(scene.plant.GetMyMutableContextFromRoot(context),
                                    scene.body, X_WO)
        scene.camera.SetX_PB(scene.camera.GetMyMutableContextFromRoot(context),
                             X_WC if X_WC is not None else scene.camera_pose())
        return capture(scene, context), scene.object_label
