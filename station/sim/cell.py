"""``build_cell``: the static cell alone -- robot, table, bin -- as a plant + SceneGraph diagram.

What a real cell knows without looking: the model files of the scenario's directives, no scene
object. The sensed pick cycle plans in contexts of this diagram (``planning.run_pick``), so no
free body's true pose is ever in them. One per scenario per process (contexts are cheap).
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.multibody.parsing import (
    LoadModelDirectives,
    ModelDirectives,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from core.errors import InputError
from station.sim.paths import resolve_package_url
from station.sim.plant_camera import add_plant
from station.sim.scenario import Scenario


@dataclass(frozen=True)
class Cell:
    """The static cell's diagram and its plant and SceneGraph (structure only)."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: object


def station_directives(scenario: Scenario) -> ModelDirectives:
    """The model directives of the scenario's robot (``bundled`` or ``drake_models``)."""
    url = scenario.directives if scenario.robot == "bundled" else scenario.real_directives
    path = resolve_package_url(url)
    if not path.exists():
        raise InputError(f"model directives not found: {path}")
    return LoadModelDirectives(str(path))


_CELLS: dict[int, tuple[Scenario, Cell]] = {}


def build_cell(scenario: Scenario) -> Cell:
    """The cell of ``scenario`` (its directives and plant config; no scene objects)."""
    cached = _CELLS.get(id(scenario))
    if cached is not None and cached[0] is scenario:
        return cached[1]
    builder = DiagramBuilder()
    directives = station_directives(scenario)
    plant, scene_graph, _ = add_plant(
        builder, scenario, lambda parser, plant: ProcessModelDirectives(directives, plant, parser))
    diagram = builder.Build()
    diagram.set_name("occgrasp_cell")
    cell = Cell(diagram, plant, scene_graph)
    _CELLS.clear()
    _CELLS[id(scenario)] = (scenario, cell)
    return cell
