"""The station's scenario: a dataclass loaded from YAML with Drake's ``yaml_load_typed``.

(No ``from __future__ import annotations`` here: ``yaml_load_typed`` needs real field types.)
"""


import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import Rgba
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig

from core.errors import InputError
from station.sim.paths import DEFAULT_LIBRARY, DEFAULT_SCENARIO

# The scene families a scenario may name (``station.scenes.FAMILIES`` implements each; a test
# keeps the two equal). Kept here so that the scenario imports nothing of the scenes.
SCENE_FAMILIES = ("lean", "pile", "packed")


def _default_camera() -> CameraConfig:
    """Overhead 640x480 RGB-D + label camera, 0.8 m above the workspace, looking down."""
    cam = CameraConfig()
    cam.name = "overhead"
    cam.width, cam.height = 640, 480
    cam.focal = CameraConfig.FovDegrees(y=40.0)
    cam.z_near, cam.z_far = 0.05, 3.0
    cam.clipping_near, cam.clipping_far = 0.05, 3.0
    cam.depth, cam.label, cam.rgb = True, True, True
    cam.fps = 10.0
    cam.renderer_name = "vtk"
    cam.background = Rgba(0.35, 0.38, 0.42, 1.0)
    cam.X_PB = Transform(RigidTransform(RollPitchYaw(np.radians([180.0, 0.0, -90.0])),
                                        [0.6, 0.0, 0.8]))
    return cam


def _default_plant() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=0.005, contact_model="hydroelastic_with_fallback",
                                discrete_contact_approximation="lagged")


@dataclass
class SceneConfig:
    """How the scene generator composes a cluttered scene."""

    family: str = "lean"  # scene family: lean | pile | packed (station.scenes.FAMILIES)
    objects: list[str] = field(default_factory=list)  # allowed catalog names; empty = all
    min_objects: int = 3
    max_objects: int = 8
    target: str = ""  # empty = drawn with the seed
    targets: list[str] = field(default_factory=list)  # targets drawn from these; empty = any
    visible_fraction: list[float] = field(default_factory=lambda: [0.4, 0.6])
    tolerance: float = 0.05
    workspace_center: list[float] = field(default_factory=lambda: [0.6, 0.0])
    workspace_half_extent: list[float] = field(default_factory=lambda: [0.14, 0.14])
    settle_seconds: float = 1.0
    settle_max_seconds: float = 3.0  # pile / packed: settle until at rest, at most this
    max_attempts: int = 8
    max_subseeds: int = 6


@dataclass
class Scenario:
    """Everything needed to build the station and compose scenes; load with ``load_scenario``."""

    robot: str = "bundled"  # "bundled" models, or "drake_models" (real iiwa14 + WSG 50)
    directives: str = "package://occgrasp/station.dmd.yaml"
    real_directives: str = "package://occgrasp/station_real.dmd.yaml"
    plant_config: MultibodyPlantConfig = field(default_factory=_default_plant)
    simulator_config: SimulatorConfig = field(default_factory=SimulatorConfig)
    camera: CameraConfig = field(default_factory=_default_camera)
    scene: SceneConfig = field(default_factory=SceneConfig)
    seed: int = 7
    arm_kp: list[float] = field(default_factory=lambda: [800.0] * 7)
    gripper_force_limit: float = 80.0
    # the WSG position controller's gain (N/m) on the opening error: closing on an object
    # with the fingers commanded shut presses with min(gain x opening, force limit)
    gripper_kp: float = 200.0
    # N: where the camera sees nothing lying on the target, the fingers are commanded past
    # shut to press with at least this (up to the force limit); 0: always commanded shut
    gripper_firm_force: float = 0.0
    # m: a target something lies on (gripped weakly) is held this far off its centre, away
    # from what lies on it, so that it pivots and that slides off (SensedSceneConfig
    # .shed_offset); 0: held near its visible centre like any other
    cover_shed_offset: float = 0.0
    visualization_publish_period: float = 1.0 / 32.0
    templates: str = ""  # template library folder for the perception methods ("": shipped)
    # the objects of its scenes: bundled | ycb | an object set file (station.sim.object_sets);
    # a relative file or package folder is relative to the scenario file
    object_set: str = "bundled"
    package_paths: dict[str, str] = field(default_factory=dict)  # package name -> folder


def template_library(scenario: Scenario, library: str | Path | None = None) -> str | Path:
    """The template library a run uses: ``library`` when given, else the scenario's
    ``templates``, else the shipped one."""
    return library or scenario.templates or DEFAULT_LIBRARY


def load_scenario(path: str | Path | None = None, overrides: str | None = None) -> Scenario:
    """Load a scenario YAML (default: the shipped ``default.yaml``); ``overrides`` is YAML text."""
    path = Path(path) if path else DEFAULT_SCENARIO
    if not path.exists():
        raise InputError(f"scenario file not found: {path}")
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(path))
        if overrides:
            scenario = yaml_load_typed(schema=Scenario, data=overrides, defaults=scenario)
    except (RuntimeError, ValueError, TypeError, AssertionError, yaml.YAMLError) as err:
        # yaml_load_typed: YAMLError for broken YAML, ValueError/AssertionError/TypeError
        # for a value of the wrong type (a number where a mapping belongs, ...)
        detail = " ".join(str(err).split())[:300]
        if isinstance(err, AssertionError):
            detail = f"a value has the wrong type (expected a mapping or a list: {detail})"
        raise InputError(f"invalid scenario {path}: {detail}") from err
    if scenario.robot not in ("bundled", "drake_models"):
        raise InputError(f"{path}: robot must be 'bundled' or 'drake_models', "
                         f"not {scenario.robot!r}")
    if scenario.scene.family not in SCENE_FAMILIES:
        raise InputError(f"{path}: scene.family must be one of {', '.join(SCENE_FAMILIES)}, "
                         f"not {scenario.scene.family!r}")
    lo, hi = scenario.scene.visible_fraction
    if not 0.0 < lo <= hi <= 1.0:
        raise InputError(f"{path}: scene.visible_fraction must satisfy 0 < lo <= hi <= 1")
    if not (scenario.gripper_kp > 0 and scenario.gripper_force_limit > 0
            and scenario.gripper_firm_force >= 0):
        raise InputError(f"{path}: gripper_kp and gripper_force_limit must be > 0 and "
                         f"gripper_firm_force >= 0 (got {scenario.gripper_kp}, "
                         f"{scenario.gripper_force_limit}, {scenario.gripper_firm_force})")
    if not 0.0 <= scenario.cover_shed_offset <= 1.0:
        raise InputError(f"{path}: cover_shed_offset must be 0..1 m (got "
                         f"{scenario.cover_shed_offset})")
    return with_object_set(scenario, base=path.parent)


def with_object_set(scenario: Scenario, object_set: str | None = None,
                    package_paths: dict[str, str] | None = None,
                    base: Path | None = None) -> Scenario:
    """``scenario`` with ``object_set`` / more ``package_paths`` (relative ones resolved
    against ``base``, default the working folder), its set loaded and checked (InputError
    naming the file when a model is bad)."""
    from station.sim.object_sets import BUNDLED, YCB, load_object_set

    base = base or Path.cwd()
    spec = object_set or scenario.object_set or BUNDLED
    if spec not in (BUNDLED, YCB):
        spec = str((base / spec).resolve())
    paths = {**{k: str((base / v).resolve()) for k, v in scenario.package_paths.items()},
             **(package_paths or {})}
    for name, folder in paths.items():
        if not Path(folder).is_dir():
            raise InputError(f"package_paths: {name}: folder not found: {folder}")
    scenario = dataclasses.replace(scenario, object_set=spec, package_paths=paths)
    load_object_set(scenario.object_set, scenario.package_paths)
    return scenario


def replace_scene(scenario: Scenario, **changes) -> Scenario:
    """A copy of ``scenario`` with some ``SceneConfig`` fields replaced."""
    return dataclasses.replace(scenario, scene=dataclasses.replace(scenario.scene, **changes))
