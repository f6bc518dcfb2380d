"""A light, reusable diagram for settling and measuring scenes: table, objects, camera.

Building the full station (arm, gripper, drivers) for every composition costs about a second
and slows settling. The rig holds the table, *every* catalog object and the station's camera,
built once per process and scenario: a scene puts its objects on the table and parks the rest
far below the floor, out of view (each falling freely, touching nothing). Renders and
settled poses are those of the station camera and plant configuration (stepped at
``SETTLE_TIME_STEP`` at least, or at the station's step for families that settle to
rest); only the arm, out of the camera's workspace view at home, is
absent. At 0.01 s a thin box (scissors, spatula, jello box: 2-3 cm) rocks on the table in a
4-step limit cycle (about +-0.4 mm and 3-5 rad/s; at 0.005 s it comes to rest), so the
stillness check seldom ends a settle before ``settle_seconds``: the settled poses are within
a millimetre of rest, and the station, stepped at 0.005 s, brings them to rest. That holds
for ``lean`` scenes, which are placed at rest. Objects dropped on a pile still tumble and
slide after 1 s, and objects stacked on objects jitter by millimetres at 0.01 s: the
``pile`` and ``packed`` families settle at the station's step until everything is at rest,
up to ``scene.settle_max_seconds``, and the rig reports what still moves (the generator
refuses it).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from station.sim.camera_io import render_label
from station.sim.catalog import get_object
from station.sim.object_sets import scenario_objects
from station.sim.plant_camera import add_plant_with_camera, add_table
from station.sim.scenario import Scenario
from station.sim.scene_spec import PlacedObject
from station.truth.occlusion import visible_counts

PARK_Z = -50.0  # m: parked objects start here, 1 m apart in x
MIN_SETTLE, SETTLE_CHECK = 0.3, 0.1  # s: settling stops early once everything is still
SETTLE_TIME_STEP = 0.01  # s: the rig's plant steps at least this long (settling only)
REST_WINDOW, REST_MOVE, REST_TURN = 0.2, 1e-3, 0.01  # s, m, rad: at rest over the window
WATCH_AT = 0.5  # s: when ``settle`` asks its ``watch`` whether to go on (dropped objects landed)


def _moving(history: list[list[RigidTransform]], names: list[str],
            rollers: list[bool]) -> list[str]:
    """Names whose pose changed by ``REST_MOVE`` / ``REST_TURN`` or more over the last
    ``REST_WINDOW`` s of ``history`` (poses every ``SETTLE_CHECK`` s): all of them while the
    history is shorter. A cylinder (``rollers``) that only rolls on its side counts as at
    rest: with its velocity zeroed, as a saved scene starts, it lies still where it is."""
    from planning.ik import pose_error

    back = round(REST_WINDOW / SETTLE_CHECK)
    if len(history) <= back:
        return list(names)
    now, then = history[-1], history[-1 - back]

    def moved(a: RigidTransform, b: RigidTransform) -> bool:
        shift, turn = pose_error(a, b)
        return shift >= REST_MOVE or turn >= REST_TURN

    return [n for n, a, b, roller in zip(names, now, then, rollers, strict=True)
            if not (roller and _only_rolls(a, b)) and moved(a, b)]


def _only_rolls(a: RigidTransform, b: RigidTransform) -> bool:
    """Whether a cylinder (axis: body z) went from pose ``b`` to ``a`` by rolling on its
    side: axis level and unturned, centre height and position along the axis unchanged."""
    axis, before = a.rotation().col(2), b.rotation().col(2)
    step = a.translation() - b.translation()
    return bool(abs(axis[2]) < 0.2 and float(np.dot(axis, before)) > math.cos(REST_TURN)
                and abs(step[2]) < REST_MOVE and abs(float(np.dot(step, axis))) < REST_MOVE)


def _still(V, speed: float = 0.005, rate: float = 0.05) -> bool:
    return bool(np.linalg.norm(V.translational()) < speed
                and np.linalg.norm(V.rotational()) < rate)


@dataclass
class SceneRig:
    """Handles of the rig diagram; ``objects`` are the names of the scenario's object set
    (one body each; poses given and returned are object poses X_WO). It
    answers like a ``Station`` where the camera helpers need one (``camera.label_image``,
    ``camera.depth_image`` ports, ``object_body`` / ``object_label``)."""

    diagram: object
    plant: object
    camera: object
    scenario: Scenario
    objects: list[str]
    _alone: object = None  # the context of the "alone" renders (see visible_fraction)

    def object_body(self, name: str):
        return self.plant.GetBodyByName(get_object(name).body,
                                        self.plant.GetModelInstanceByName(name))

    def object_pose(self, context, name: str) -> RigidTransform:
        """X_WO of object ``name`` in the root ``context``."""
        return get_object(name).object_pose(self.plant.EvalBodyPoseInWorld(
            self.plant.GetMyContextFromRoot(context), self.object_body(name)))

    def object_label(self, name: str) -> int:
        return int(self.object_body(name).index())

    def intrinsics(self) -> np.ndarray:
        return np.asarray(self.camera.default_color_render_camera().core().intrinsics()
                          .intrinsic_matrix())

    def camera_pose(self) -> RigidTransform:
        return self.camera.default_X_PB()

    def context_with(self, placed: list[PlacedObject]):
        """A fresh root context with ``placed`` at their poses and every other object parked."""
        context = self.diagram.CreateDefaultContext()
        self._set_poses(context, {o.name: o.pose() for o in placed})
        return context

    def _set_poses(self, context, poses: dict[str, RigidTransform]) -> None:
        """Objects named in ``poses`` at those poses, every other one parked, in ``context``."""
        plant_ctx = self.plant.GetMyMutableContextFromRoot(context)
        for k, name in enumerate(self.objects):
            X_WO = poses.get(name)
            self.plant.SetFreeBodyPose(plant_ctx, self.object_body(name), RigidTransform(
                [float(k), 0.0, PARK_Z]) if X_WO is None else get_object(name).body_pose(X_WO))

    def settle(self, placed: list[PlacedObject], seconds: float, to_rest: bool = False,
               watch=None):
        """Simulate from ``placed`` for at most ``seconds``, checking every ``SETTLE_CHECK``
        s after ``MIN_SETTLE`` s: it ends early once every object's velocity is still and,
        with ``to_rest``, once every object is at rest (its pose held over the last
        ``REST_WINDOW`` s: ``_moving``). ``watch(context)``, if given, is called once at
        ``WATCH_AT`` s; when it returns True the settle stops there (the objects still move:
        the caller asked for a look, not a scene). Returns (the simulated context, which
        also holds the contacts, the settled objects, the names of those still moving at
        the end: always empty without ``to_rest``)."""
        context = self.context_with(placed)
        plant_ctx = self.plant.GetMyMutableContextFromRoot(context)
        bodies = [self.object_body(o.name) for o in placed]
        names = [o.name for o in placed]
        rollers = [get_object(n).shape == "cylinder" for n in names]
        simulator = Simulator(self.diagram, context)
        history: list[list[RigidTransform]] = []
        t, moving = 0.0, list(names) if to_rest else []
        while t < seconds - 1e-9:
            t = min(seconds, t + SETTLE_CHECK)
            simulator.AdvanceTo(t)
            if to_rest:
                history.append([self.object_pose(context, n) for n in names])
            if watch is not None and abs(t - WATCH_AT) < 1e-9 and watch(context):
                moving = list(names)
                break
            if t < MIN_SETTLE:
                continue
            if all(_still(self.plant.EvalBodySpatialVelocityInWorld(plant_ctx, b))
                   for b in bodies):
                moving = []
                break
            if to_rest:
                moving = _moving(history, names, rollers)
                if not moving:
                    break
        settled = [PlacedObject.from_pose(o.name, self.object_pose(context, o.name))
                   for o in placed]
        return context, settled, moving

    def label(self, context) -> np.ndarray:
        return render_label(self, context)

    def depth(self, context) -> np.ndarray:
        image = self.diagram.GetOutputPort("camera.depth_image").Eval(context)
        return np.array(image.data[:, :, 0], dtype=np.float32)

    def visible_fraction(self, target: str, context) -> tuple[float, int, int, np.ndarray]:
        """(fraction, target pixels in the scene, target pixels alone, scene label image):
        the measure of ``station.truth.occlusion.visible_fraction``, with the "alone" render made
        in one context the rig keeps (the target at its pose there, every other object
        parked out of view) instead of a copy of ``context`` per call."""
        label = self.label(context)
        if self._alone is None:
            self._alone = self.diagram.CreateDefaultContext()
        self._set_poses(self._alone, {target: self.object_pose(context, target)})
        return (*visible_counts(label, self.label(self._alone), self.object_label(target)),
                label)


_RIGS: dict[str, SceneRig] = {}


def _rig_key(scenario: Scenario, time_step: float) -> str:
    from pydrake.common.yaml import yaml_dump_typed

    return (yaml_dump_typed(scenario.camera) + yaml_dump_typed(scenario.plant_config)
            + repr(time_step) + repr(scenario_objects(scenario)))


def scene_rig(scenario: Scenario, station_step: bool = False) -> SceneRig:
    """The process's rig for ``scenario``'s camera and plant configuration (built once per
    step): stepped at ``SETTLE_TIME_STEP`` at least, or with ``station_step`` at the
    station's own plant step (what a pile needs to come to rest)."""
    step = scenario.plant_config.time_step
    step = step if station_step else max(step, SETTLE_TIME_STEP)
    key = _rig_key(scenario, step)
    if key in _RIGS:
        return _RIGS[key]
    builder = DiagramBuilder()
    config = copy.deepcopy(scenario.plant_config)
    config.time_step = step
    names = list(scenario_objects(scenario).names)

    def populate(parser, plant) -> None:
        from station.sim.model_reader import add_object

        add_table(parser, plant)
        for name in names:
            add_object(parser, get_object(name))

    added = add_plant_with_camera(builder, scenario, populate, config)
    plant, camera = added.plant, added.camera
    diagram = builder.Build()
    _RIGS[key] = SceneRig(diagram, plant, camera, scenario, names)
    return _RIGS[key]

