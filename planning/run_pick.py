"""Wiring ``PickCycle`` to the station's exported ports in an outer ``DiagramBuilder``.

Usage (the grasp source -- a detector, the oracle, a constant -- is the caller's; its
``observation`` output is a ``perception.observation.GraspObservation``)::

    builder = DiagramBuilder()
    station_sys = builder.AddSystem(station.diagram)
    cycle = add_pick_cycle(builder, station, "mustard_bottle", station_system=station_sys)
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(
        GraspObservation(candidates, target="mustard_bottle"))))
    builder.Connect(source.get_output_port(), cycle.GetInputPort("observation"))
    diagram = builder.Build()

``station.testing`` wraps this for tests (``run_cycle``).
"""

from __future__ import annotations

import dataclasses

from pydrake.systems.framework import DiagramBuilder

from perception.scene_cloud import Workspace
from planning.pick_cycle import PickCycle
from planning.pick_modes import PickConfig
from planning.planner import GraspPlanner

CYCLE_TO_STATION = ("iiwa.position", "wsg.position")
MEASURED = ("iiwa.position_measured", "wsg.state_measured")
CAMERA = {"camera.depth_image": "depth_image", "camera.X_WC": "X_WC"}
WORKSPACE_MARGIN = 0.24  # m around the scene area: the camera's whole view of the table
TABLE_CUT = 0.004  # m: cloud points lower than this are the table (a static model)


def station_workspace(station) -> Workspace:
    """The sensed cloud's crop box: the scenario's scene area grown by a margin, from just
    above the table to 0.6 m. The margin takes in all the overhead camera sees of the table
    (+-0.39 m at 0.8 m): objects roll out of the scene area, and one detected beyond the
    box would have no points to plan with, its neighbours none to avoid."""
    scene = station.scenario.scene
    c, h = scene.workspace_center, scene.workspace_half_extent
    m = WORKSPACE_MARGIN
    return Workspace((c[0] - h[0] - m, c[1] - h[1] - m, TABLE_CUT),
                     (c[0] + h[0] + m, c[1] + h[1] + m, 0.60))


def add_pick_cycle(builder: DiagramBuilder, station, target_name: str | None = None,
                   station_system=None, config: PickConfig | None = None,
                   truth: bool = False, planner: GraspPlanner | None = None) -> PickCycle:
    """Add a ``PickCycle`` to ``builder`` and connect it to ``station``'s ports.

    ``station`` is a ``station.sim.builder.Station``; ``station_system`` the system its diagram
    was added as in ``builder`` (default: ``station.diagram`` itself, added here when it is
    not yet in ``builder``). Connects the cycle's arm/gripper commands to the station's
    ``iiwa.position`` / ``wsg.position`` inputs and the measured arm and gripper state to the
    cycle. A sensed cycle (the default: every perception method) also gets the camera's
    ``depth_image`` and ``X_WC``, and nothing that carries object poses, and plans in
    contexts of the static cell alone (``station.sim.cell``: no scene object in them); only
    ``truth`` (the oracle) plans on the plant's ``body_poses`` of ``target_name``.
    ``observation`` is left to the caller; ``wsg.force_limit`` stays unconnected (the
    controller's default applies).
    ``planner``: the cycle's ``planning.planner.GraspPlanner`` (default ``plan_pick``).
    """
    scenario = station.scenario
    config = config or PickConfig()
    if scenario.gripper_firm_force > 0 and not config.firm_squeeze:
        config = dataclasses.replace(
            config, firm_squeeze=scenario.gripper_firm_force / scenario.gripper_kp)
    if scenario.cover_shed_offset > 0 and not config.shed_offset:
        config = dataclasses.replace(config, shed_offset=scenario.cover_shed_offset)
    if station_system is None:
        station_system = station.diagram
        if station_system not in builder.GetSystems():
            builder.AddSystem(station_system)
    if truth:
        if target_name is None:
            raise ValueError("a ground-truth pick cycle needs the target's name")
        cycle = PickCycle(station.plant, station.scene_graph, station.diagram, config,
                          truth_target_index=station.object_body(target_name).index(),
                          planner=planner)
        inputs = {"body_poses": "body_poses"}
    else:  # plans in the static cell's contexts: no free body's true pose is in them
        cell = station.static_cell()
        cycle = PickCycle(cell.plant, cell.scene_graph, cell.diagram, config,
                          intrinsics=station.intrinsics(), workspace=station_workspace(station),
                          planner=planner)
        inputs = dict(CAMERA)
    builder.AddSystem(cycle)
    for name in CYCLE_TO_STATION:
        builder.Connect(cycle.GetOutputPort(name), station_system.GetInputPort(name))
    inputs.update({name: name for name in MEASURED})
    for out, into in inputs.items():
        builder.Connect(station_system.GetOutputPort(out), cycle.GetInputPort(into))
    return cycle
