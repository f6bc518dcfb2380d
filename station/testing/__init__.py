"""``station.testing``: a harness to unit-test Drake systems -- yours and the project's -- on
the station.

* ``place`` / ``staged_scene`` / ``staged_station``: a station on a hand-made scene (named
  catalog objects resting on the table at given xy and yaw; not settled, not generated);
* ``capture_frame``: the camera's images of the scene; ``fix_inputs``: fix a system's input
  ports by name in a context; ``source_output``: evaluate a grasp source alone on the
  station's camera image;
* ``sensed_scene``: the camera-only planning scene of the camera's frame, the target
  detected as the sensed ``PickCycle`` would see it (for planner and grasp-check tests);
* ``run_cycle``: the station + a grasp source (your LeafSystem, a method string, or fixed
  candidates / a ``GraspObservation``) + a ``PickCycle`` (your planner optional), simulated
  until the cycle ends or ``timeout`` simulated seconds; returns a ``CycleOutcome``.

pytest fixtures (re-export them from your ``conftest.py``: ``from station.testing import
occgrasp_scenario, staged  # noqa: F401``): ``occgrasp_scenario`` (the shipped scenario,
once per session) and ``staged`` (``staged_station`` on it). Worked examples:
``docs/testing.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from perception.observation import GraspObservation, as_observation
from planning.cell_model import bin_box
from station.sim.builder import Station, build_station
from station.sim.camera_io import CameraFrame, capture
from station.sim.catalog import get_object
from station.sim.scenario import Scenario, load_scenario, template_library
from station.sim.scene_spec import PlacedObject, SceneSpec
from station.truth.clear_judge import object_positions


def place(name: str, xy: Sequence[float], yaw: float = 0.0, lift: float = 0.0) -> PlacedObject:
    """Catalog object ``name`` resting on the table at ``xy`` (m), turned by ``yaw`` (rad)
    about world z, ``lift`` (m) above its resting height."""
    info = get_object(name)
    R = RotationMatrix.MakeZRotation(yaw) @ RotationMatrix(info.resting_rotation())
    return PlacedObject.from_pose(name, RigidTransform(
        R, [float(xy[0]), float(xy[1]), info.resting_height() + lift]))


def staged_scene(*objects: PlacedObject, target: str | None = None) -> SceneSpec:
    """A scene of ``objects`` as placed; ``target`` defaults to the first one's name."""
    if not objects:
        raise ValueError("a staged scene needs at least one object")
    return SceneSpec(0, target or objects[0].name, list(objects))


def staged_station(*objects: PlacedObject, target: str | None = None,
                   scenario: Scenario | None = None, meshcat=None) -> Station:
    """The station (``station.sim.builder.build_station``) on ``staged_scene(*objects)``;
    ``scenario`` defaults to the shipped one."""
    return build_station(scenario or load_scenario(), staged_scene(*objects, target=target),
                         meshcat=meshcat)


def capture_frame(station: Station) -> CameraFrame:
    """The camera's colour, depth and label images, K and X_WC of the scene as built."""
    return capture(station, station.diagram.CreateDefaultContext())


def sensed_scene(station: Station, target: str | None = None, *, matcher: str = "ours",
                 library: str | None = None, workspace=None, config=None):
    """(``SensedPlanningScene``, the detections): ``target`` (default: the scene's) detected
    by ``matcher`` with its template in ``library`` (default: ``template_library``: the
    scenario's, else the shipped one) on the camera's frame, and the cloud sensed from it
    as the sensed ``PickCycle`` does
    (``target_region``, ``sense_cloud``; ``workspace`` defaults to the station's), in the
    static cell with the arm at its default joints; ``config``: a ``SensedSceneConfig``.
    A detection without the target's outline is a ValueError giving its reason."""
    from perception.detection import detect_candidates
    from perception.observation import target_region
    from perception.scene_cloud import sense_cloud
    from perception.templates import TemplateLibrary
    from planning.run_pick import station_workspace
    from planning.sensed_scene import SensedPlanningScene
    from station.sim.cell import build_cell

    target = target or station_target(station)
    frame = capture_frame(station)
    library = template_library(station.scenario, library)
    found = detect_candidates(TemplateLibrary.load(library).get(target),
                              frame.color, frame.depth, frame.K, frame.X_WC, matcher)
    obs = GraspObservation.from_detections(found)
    if obs.outline is None:
        raise ValueError(f"{target} detected without an outline: {found.reason}")
    outline, seeds, depth = target_region(obs, frame.K, frame.X_WC)
    cloud = sense_cloud(frame.depth, frame.K, frame.X_WC,
                        workspace or station_workspace(station), outline, depth, seeds=seeds)
    cell = build_cell(station.scenario)
    q0 = station.plant.GetDefaultPositions(station.arm)
    return SensedPlanningScene(cell.diagram, cell.plant, cell.scene_graph, q0, cloud,
                               config=config), found


def fix_inputs(system, context, **values) -> None:
    """Fix ``system``'s input ports named by the keywords to their values in ``context``
    (the system's own context, or a root context holding it). An abstract port takes any
    Python value, a vector port a sequence of floats."""
    own = system.GetMyContextFromRoot(context)  # its own context is its own root
    for name, value in values.items():
        system.GetInputPort(name).FixValue(own, value)


def camera_inputs(frame: CameraFrame) -> dict:
    """``fix_inputs`` keywords feeding ``frame`` to a grasp source's ``color_image``,
    ``depth_image`` and ``X_WC`` inputs."""
    from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

    h, w = frame.depth.shape
    color, depth = ImageRgba8U(w, h), ImageDepth32F(w, h)
    color.mutable_data[:, :, :3] = frame.color
    color.mutable_data[:, :, 3] = 255
    depth.mutable_data[:, :, 0] = frame.depth
    return {"color_image": color, "depth_image": depth, "X_WC": RigidTransform(frame.X_WC)}


def source_output(source, station: Station, port: str = "observation"):
    """The value of a grasp ``source``'s output ``port`` on ``station``'s camera image (the
    scene as built), in a context of its own with its camera inputs fixed: ``source`` is a
    LeafSystem (it stays free to be added to a diagram) or a non-oracle method string."""
    if isinstance(source, str):
        from station.tasks.methods import build_source, resolve_method

        source = build_source(resolve_method(source), station.intrinsics(),
                              template_library(station.scenario),
                              station_target(station), station.scenario)
    context = source.CreateDefaultContext()
    inputs = camera_inputs(capture_frame(station))
    fix_inputs(source, context, **{k: v for k, v in inputs.items() if source.HasInputPort(k)})
    return source.GetOutputPort(port).Eval(context)


def station_target(station: Station) -> str | None:
    """The first object of the station's scene (a staged scene's default target)."""
    return station.objects[0] if station.objects else None


@dataclass
class CycleOutcome:
    """What ``run_cycle`` returns: the cycle's final status, where every object ended, and
    the handles to look further (the root ``context`` is the simulator's)."""

    status: object  # planning.pick_modes.PickStatus
    positions: dict[str, np.ndarray]
    station: Station
    diagram: object
    cycle: object
    source: object
    context: object
    in_bin: list[str] = field(default_factory=list)

    @property
    def done(self) -> bool:
        """The cycle ended (DONE or FAILED) before the timeout."""
        return bool(self.status.done)

    @property
    def mode(self) -> str:
        return self.status.mode

    @property
    def reason(self) -> str | None:
        return self.status.reason


def _add_source(builder, station, station_system, source, target):
    from station.tasks.methods import connect_source_camera
    from station.tasks.single import add_grasp_source

    if isinstance(source, str):
        return add_grasp_source(builder, station, station_system, source, target, None)
    if hasattr(source, "get_input_port") and hasattr(source, "HasOutputPort"):
        builder.AddSystem(source)
        connect_source_camera(builder, station_system, source)
        return source
    value = as_observation(source) if source is not None else GraspObservation()
    return builder.AddSystem(ConstantValueSource(AbstractValue.Make(value)))


def run_cycle(station: Station, source=None, *, target: str | None = None, planner=None,
              pick: dict | None = None, truth: bool | None = None, timeout: float = 30.0,
              chunk: float = 0.25, stop: Callable[[object], bool] | None = None
              ) -> CycleOutcome:
    """Simulate ``station`` with a grasp ``source`` and a ``PickCycle`` until the cycle is
    DONE/FAILED or ``timeout`` simulated seconds.

    ``source``: a LeafSystem with an ``observation`` output (camera inputs connected by
    name), a method string (``station.tasks.methods``), or a value fed by a constant source
    (a ``GraspObservation``, a ``GraspDetections``, a list of ``GraspCandidate``).
    ``truth``: the oracle's cycle, planning on the plant's body poses of ``target``
    (default: True for ``"oracle"``, else False: the camera-only cycle). ``planner``: a
    ``planning.planner.GraspPlanner``; ``pick``: ``PickConfig`` overrides; ``stop``: a
    predicate of the cycle's ``PickStatus`` that ends the run early (checked every
    ``chunk`` simulated seconds, e.g. ``lambda s: s.mode == "PLACE"``)."""
    from planning.pick_modes import pick_config
    from planning.run_pick import add_pick_cycle
    from station.tasks.methods import resolve_method

    target = target or station_target(station)
    if truth is None:
        truth = isinstance(source, str) and resolve_method(source).truth
    builder = DiagramBuilder()
    station_system = builder.AddSystem(station.diagram)
    system = _add_source(builder, station, station_system, source, target)
    cycle = add_pick_cycle(builder, station, target, station_system=station_system,
                           config=pick_config(pick), truth=truth, planner=planner)
    out = system.GetOutputPort("observation") if system.HasOutputPort("observation") \
        else system.get_output_port()
    builder.Connect(out, cycle.GetInputPort("observation"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(station.scenario.simulator_config, simulator)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    cycle_ctx = cycle.GetMyContextFromRoot(context)
    status = cycle.GetOutputPort("status").Eval(cycle_ctx)
    while not status.done and context.get_time() < timeout and not (stop and stop(status)):
        simulator.AdvanceTo(min(timeout, context.get_time() + chunk))
        status = cycle.GetOutputPort("status").Eval(cycle_ctx)
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    box = bin_box(station.plant, station.scene_graph)  # inside the walls, below the rim
    positions = object_positions(station, plant_ctx)  # the judge's object frames
    return CycleOutcome(status, positions, station, diagram, cycle, system, context,
                        sorted(n for n, p in positions.items() if box.contains(p, 0.0)))


try:  # the fixtures need pytest (a dev dependency); the functions above do not
    import pytest
except ImportError:  # pragma: no cover
    pytest = None

if pytest is not None:
    @pytest.fixture(scope="session")
    def occgrasp_scenario() -> Scenario:
        """The shipped scenario, loaded once per test session."""
        return load_scenario()

    @pytest.fixture
    def staged(occgrasp_scenario):
        """``staged_station`` on the shipped scenario: ``staged(place("sponge", (0.6, 0)))``."""
        def make(*objects: PlacedObject, target: str | None = None) -> Station:
            return staged_station(*objects, target=target, scenario=occgrasp_scenario)

        return make
