"""``build_station``: the Drake diagram of the grasping station.

MultibodyPlant (discrete) + SceneGraph from ``MultibodyPlantConfig``, the layout from model
directives, the arm driven by Drake's ``SimIiwaDriver`` (position mode, inverse dynamics on a
controller plant with the gripper lumped onto the flange), the gripper by
``SchunkWsgPositionController``, an RGB-D + label ``RgbdSensor`` made from the scenario's
``CameraConfig`` and, when a Meshcat is given, a ``MeshcatVisualizer``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
)
from pydrake.manipulation import (
    IiwaDriver,
    MakeMultibodyStateToWsgStateSystem,
    SchunkWsgPositionController,
    SimIiwaDriver,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import (
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.sensors import RgbdSensor

from core.errors import InputError
from perception.gripper_model import default_gripper
from station.sim.cell import build_cell, station_directives
from station.sim.paths import register_packages
from station.sim.plant_camera import add_plant_with_camera
from station.sim.scenario import Scenario
from station.sim.scene_spec import SceneSpec

ARM = "iiwa"
GRIPPER = "wsg"
OBJECT_BODY = "base_link"  # the bundled objects' body (a model file names its own)
FLANGE_BODY = "iiwa_link_7"


@dataclass
class Station:
    """Handles to a built station. Structure only: all state lives in the diagram's Context."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: object
    camera: RgbdSensor
    controller_plant: MultibodyPlant
    scenario: Scenario
    objects: list[str] = field(default_factory=list)
    arm: ModelInstanceIndex | None = None
    gripper: ModelInstanceIndex | None = None

    def object_body(self, name: str):
        """The rigid body of a scene object (InputError when it is not in this scene)."""
        if name not in self.objects:
            raise InputError(f"object {name!r} is not in this scene ({', '.join(self.objects)})")
        from station.sim.catalog import get_object

        return self.plant.GetBodyByName(get_object(name).body,
                                        self.plant.GetModelInstanceByName(name))

    def object_pose(self, plant_context, name: str) -> RigidTransform:
        """X_WO (the catalog entry's object frame) of object ``name``."""
        from station.sim.catalog import get_object

        return get_object(name).object_pose(
            self.plant.EvalBodyPoseInWorld(plant_context, self.object_body(name)))

    def object_label(self, name: str) -> int:
        """The render label of an object's body in the label image."""
        return int(self.object_body(name).index())

    def obstacle_labels(self, target: str) -> list[int]:
        """Render labels of every scene object except ``target``."""
        return [self.object_label(n) for n in self.objects if n != target]

    def intrinsics(self) -> np.ndarray:
        """3x3 pinhole intrinsics of the color camera."""
        return np.asarray(self.camera.default_color_render_camera().core().intrinsics()
                          .intrinsic_matrix())

    def camera_pose(self) -> RigidTransform:
        """X_WC of the camera (it is welded to the world)."""
        return self.camera.default_X_PB()

    def static_cell(self):
        """The static cell of this station's scenario (robot, table, bin; no scene object):
        what the camera-only planner plans in (``station.sim.cell.build_cell``)."""
        return build_cell(self.scenario)


def _arm_url(directives: ModelDirectives) -> str:
    for d in directives.directives:
        if d.add_model and d.add_model.name == ARM:
            return d.add_model.file
    raise InputError(f"the station directives have no model named {ARM!r}")


def _add_scene_objects(parser: Parser, plant: MultibodyPlant,
                       scene: SceneSpec | None) -> tuple[list[str], list]:
    """(names, bodies) of the scene's objects, added to ``plant``."""
    if scene is None:
        return [], []
    names, bodies = [], []
    for placed in scene.objects:
        from station.sim.catalog import get_object
        from station.sim.model_reader import add_object

        info = get_object(placed.name)
        body = add_object(parser, info)
        plant.SetDefaultFloatingBaseBodyPose(body, info.body_pose(placed.pose()))
        names.append(placed.name)
        bodies.append(body)
    return names, bodies


def _make_controller_plant(sim_plant: MultibodyPlant, arm_url: str, time_step: float,
                           packages: tuple = ()):
    """The arm alone with the gripper lumped as one rigid body on the flange (for ID control)."""
    from pydrake.multibody.tree import SpatialInertia  # noqa: F401  (documented type)

    controller = MultibodyPlant(time_step)
    parser = Parser(controller)
    register_packages(parser.package_map(), packages)
    (arm,) = parser.AddModels(url=arm_url)
    controller.WeldFrames(controller.world_frame(), controller.GetFrameByName("iiwa_link_0", arm))
    ctx = sim_plant.CreateDefaultContext()
    gripper = sim_plant.GetModelInstanceByName(GRIPPER)
    flange = sim_plant.GetFrameByName(FLANGE_BODY)
    lumped = sim_plant.CalcSpatialInertia(ctx, flange, sim_plant.GetBodyIndices(gripper))
    body = controller.AddRigidBody("gripper_lumped", arm, lumped)
    controller.WeldFrames(controller.GetFrameByName(FLANGE_BODY, arm), body.body_frame())
    controller.Finalize()
    return controller


def build_station(scenario: Scenario, scene: SceneSpec | None = None, meshcat=None,
                  arm_position_source: bool = False) -> Station:
    """Build the station diagram for ``scenario`` with the objects of ``scene`` (may be None).

    Exported input ports: ``iiwa.position`` (7 desired joint positions), ``wsg.position``
    (desired finger opening, m), ``wsg.force_limit`` (N). With ``arm_position_source`` the
    arm and gripper inputs are held at the home configuration / open by constant sources
    instead (for scenes that only settle and render).
    Exported output ports: ``iiwa.position_measured``, ``iiwa.velocity_estimated``,
    ``iiwa.state_estimated``, ``wsg.state_measured`` (opening, opening rate),
    ``camera.color_image``, ``camera.depth_image``, ``camera.label_image``, ``camera.X_WC``,
    ``body_poses``, ``plant_state``, ``query_object``, ``contact_results``.
    """
    builder = DiagramBuilder()
    directives = station_directives(scenario)

    def populate(parser: Parser, plant: MultibodyPlant) -> dict:
        from station.sim.model_reader import exclude_point_contacts_from

        ProcessModelDirectives(directives, plant, parser)
        names, bodies = _add_scene_objects(parser, plant, scene)
        exclude_point_contacts_from(parser.scene_graph(), plant, bodies,
                                    plant.GetModelInstanceByName(GRIPPER))
        return names

    added = add_plant_with_camera(builder, scenario, populate)
    plant, scene_graph, camera, objects = (added.plant, added.scene_graph, added.camera,
                                           added.models)
    arm = plant.GetModelInstanceByName(ARM)
    gripper = plant.GetModelInstanceByName(GRIPPER)

    from station.sim.object_sets import scenario_packages

    controller_plant = _make_controller_plant(plant, _arm_url(directives),
                                              scenario.plant_config.time_step,
                                              scenario_packages(scenario))
    driver = SimIiwaDriver.AddToBuilder(
        builder=builder, plant=plant, iiwa_instance=arm,
        driver_config=IiwaDriver(control_mode="position_only", hand_model_name=GRIPPER,
                                 desired_kp_gains=np.asarray(scenario.arm_kp)),
        controller_plant=controller_plant)
    wsg = builder.AddSystem(SchunkWsgPositionController(
        kp_command=scenario.gripper_kp, default_force_limit=scenario.gripper_force_limit))
    builder.Connect(plant.get_state_output_port(gripper), wsg.get_state_input_port())
    builder.Connect(wsg.get_generalized_force_output_port(),
                    plant.get_actuation_input_port(gripper))
    wsg_state = builder.AddSystem(MakeMultibodyStateToWsgStateSystem())
    builder.Connect(plant.get_state_output_port(gripper), wsg_state.get_input_port())

    if arm_position_source:
        q_home = plant.GetDefaultPositions(arm)
        src = builder.AddSystem(ConstantVectorSource(q_home))
        builder.Connect(src.get_output_port(), driver.GetInputPort("position"))
        open_src = builder.AddSystem(ConstantVectorSource([default_gripper().open_width]))
        builder.Connect(open_src.get_output_port(), wsg.get_desired_position_input_port())
    else:
        builder.ExportInput(driver.GetInputPort("position"), "iiwa.position")
        builder.ExportInput(wsg.get_desired_position_input_port(), "wsg.position")
        builder.ExportInput(wsg.get_force_limit_input_port(), "wsg.force_limit")
    for name in ("position_measured", "velocity_estimated", "state_estimated",
                 "position_commanded"):
        builder.ExportOutput(driver.GetOutputPort(name), f"iiwa.{name}")
    builder.ExportOutput(wsg_state.get_output_port(), "wsg.state_measured")

    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration,
                                    publish_period=scenario.visualization_publish_period))
    diagram = builder.Build()
    diagram.set_name("occgrasp_station")
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph, camera=camera,
                   controller_plant=controller_plant, scenario=scenario, objects=objects,
                   arm=arm, gripper=gripper)
