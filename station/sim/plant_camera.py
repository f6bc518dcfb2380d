"""The one place a plant with the station camera is built.

``build_station`` (the full cell), ``scenes.rig.scene_rig`` (settling and measuring scenes)
and ``procedural_render.build_scene`` (one procedural object on the table) all call
``add_plant_with_camera``: a MultibodyPlant + SceneGraph from the scenario's
``MultibodyPlantConfig``, a Parser that resolves the project's packages, the models a
callback adds, and an ``RgbdSensor`` from the scenario's ``CameraConfig`` whose ports are
exported as ``camera.color_image``, ``camera.depth_image``, ``camera.label_image`` and
``camera.X_WC``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from station.sim.paths import register_packages
from station.sim.scenario import Scenario

TABLE_URL = "package://occgrasp/table/table.urdf"


@dataclass
class PlantWithCamera:
    """Handles to what ``add_plant_with_camera`` added (structure only, no state)."""

    plant: MultibodyPlant
    scene_graph: Any
    camera: RgbdSensor
    models: Any  # what the populate callback returned


def add_camera(builder: DiagramBuilder, scene_graph, scenario: Scenario) -> RgbdSensor:
    """An RgbdSensor built from the scenario's CameraConfig.

    ``ApplyCameraConfig`` would also add an LCM image publisher that renders at ``fps``
    throughout the simulation; the station only renders when a camera port is evaluated,
    so the sensor is made directly from ``CameraConfig.MakeCameras()``.
    """
    cfg = scenario.camera
    if not scene_graph.HasRenderer(cfg.renderer_name):
        scene_graph.AddRenderer(cfg.renderer_name, MakeRenderEngineVtk(RenderEngineVtkParams()))
    color_camera, depth_camera = cfg.MakeCameras()
    sensor = RgbdSensor(parent_id=scene_graph.world_frame_id(),
                        X_PB=cfg.X_PB.GetDeterministicValue(),
                        color_camera=color_camera, depth_camera=depth_camera)
    sensor.set_name(f"rgbd_sensor_{cfg.name}")
    builder.AddSystem(sensor)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def add_table(parser: Parser, plant: MultibodyPlant) -> ModelInstanceIndex:
    """The bundled table, welded to the world with its top at z = 0."""
    (table,) = parser.AddModels(url=TABLE_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetBodyByName("table_link", table).body_frame())
    return table


def add_plant(builder: DiagramBuilder, scenario: Scenario,
              populate: Callable[[Parser, MultibodyPlant], Any],
              plant_config: MultibodyPlantConfig | None = None) -> tuple[MultibodyPlant, Any, Any]:
    """(plant, scene_graph, what ``populate`` returned): the plant (``plant_config``, default
    the scenario's) with a Parser that resolves the scenario's packages, the models
    ``populate(parser, plant)`` adds, finalized."""
    from station.sim.object_sets import scenario_packages

    plant, scene_graph = AddMultibodyPlant(plant_config or scenario.plant_config, builder)
    parser = Parser(plant)
    register_packages(parser.package_map(), scenario_packages(scenario))
    models = populate(parser, plant)
    plant.Finalize()
    return plant, scene_graph, models


def add_plant_with_camera(builder: DiagramBuilder, scenario: Scenario,
                          populate: Callable[[Parser, MultibodyPlant], Any],
                          plant_config: MultibodyPlantConfig | None = None) -> PlantWithCamera:
    """``add_plant``, then the camera with its ports exported."""
    plant, scene_graph, models = add_plant(builder, scenario, populate, plant_config)
    camera = add_camera(builder, scene_graph, scenario)
    builder.ExportOutput(camera.color_image_output_port(), "camera.color_image")
    builder.ExportOutput(camera.depth_image_32F_output_port(), "camera.depth_image")
    builder.ExportOutput(camera.label_image_output_port(), "camera.label_image")
    builder.ExportOutput(camera.body_pose_in_world_output_port(), "camera.X_WC")
    return PlantWithCamera(plant, scene_graph, camera, models)
