"""Wiring ``PickCycle`` to the station's exported ports in an outer ``DiagramBuilder``.

Usage (the candidate source -- a detector, the oracle, a constant -- is the caller's)::

    builder = DiagramBuilder()
    station_sys = builder.AddSystem(station.diagram)
    cycle = add_pick_cycle(builder, station, "mustard_bottle", station_system=station_sys)
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(candidates)))
    builder.Connect(source.get_output_port(), cycle.GetInputPort("candidates"))
    diagram = builder.Build()
"""

from __future__ import annotations

from pydrake.systems.framework import DiagramBuilder

from planning.pick_cycle import PickCycle
from planning.pick_modes import PickConfig

CYCLE_TO_STATION = ("iiwa.position", "wsg.position")
STATION_TO_CYCLE = ("iiwa.position_measured", "wsg.state_measured", "body_poses")


def add_pick_cycle(builder: DiagramBuilder, station, target_name: str, station_system=None,
                   config: PickConfig | None = None) -> PickCycle:
    """Add a ``PickCycle`` for ``station``'s object ``target_name`` and connect it.

    ``station`` is a ``station.builder.Station``; ``station_system`` the system its diagram
    was added as in ``builder`` (default: ``station.diagram`` itself, added here when it is
    not yet in ``builder``). Connects the cycle's arm/gripper commands to the station's
    ``iiwa.position`` / ``wsg.position`` inputs and the station's ``iiwa.position_measured``,
    ``wsg.state_measured`` and ``body_poses`` outputs to the cycle; leaves ``candidates`` to
    the caller. ``wsg.force_limit`` stays unconnected (the controller's default applies).
    """
    if station_system is None:
        station_system = station.diagram
        if station_system not in builder.GetSystems():
            builder.AddSystem(station_system)
    target = station.object_body(target_name)
    cycle = builder.AddSystem(PickCycle(station.plant, station.scene_graph, station.diagram,
                                        target.index(), config))
    for name in CYCLE_TO_STATION:
        builder.Connect(cycle.GetOutputPort(name), station_system.GetInputPort(name))
    for name in STATION_TO_CYCLE:
        builder.Connect(station_system.GetOutputPort(name), cycle.GetInputPort(name))
    return cycle
