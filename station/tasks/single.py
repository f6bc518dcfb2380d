"""One pick episode as a pure function of (config, seed): the unit of batch evaluation.

scene generator -> station diagram + grasp source (GraspDetector or oracle) + PickCycle ->
simulate until the cycle is DONE/FAILED -> an episode record (JSON-ready dict).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder

from core.errors import InputError
from station.scenes import generate_scene
from station.scenes.cache import cached_scene
from station.sim.builder import Station, build_station
from station.sim.recording import start_recording, write_recording
from station.sim.scenario import Scenario, load_scenario
from station.sim.scene_spec import SceneSpec
from station.tasks.config import TaskConfig
from station.tasks.methods import (  # noqa: F401  (worker_library: imported from here too)
    build_source,
    connect_source_camera,
    resolve_method,
    resolve_planner,
    worker_library,
)
from station.truth.outcome import pick_outcome

log = logging.getLogger(__name__)


@dataclass
class EpisodeConfig(TaskConfig):
    """A single-target pick: ``TaskConfig`` plus the target (None: the scene's seeded one)
    and the tolerance around the requested ``visible_fraction``."""

    target: str | None = None
    visible_tolerance: float = 0.05


def visible_range(config: EpisodeConfig, scenario: Scenario) -> tuple[float, float]:
    """The (lo, hi) visible-fraction range to ask the scene generator for."""
    if config.visible_fraction is None:
        lo, hi = scenario.scene.visible_fraction
        return float(lo), float(hi)
    v = float(config.visible_fraction)
    if not 0.0 < v <= 1.0:
        raise InputError(f"visible fraction must be in (0, 1], got {v}")
    return max(0.05, v - config.visible_tolerance), min(1.0, v + config.visible_tolerance)


def episode_scene(config: EpisodeConfig, scenario: Scenario, seed: int) -> SceneSpec:
    """The seed's settled single-target scene: from the batch's scene cache when the config
    names one (``station.scenes.cache``), else generated."""
    if config.scene_cache:
        return cached_scene(config.scene_cache, scenario, seed, visible_range(config, scenario),
                            config.target, config.scene_family)
    return generate_scene(scenario, seed, visible_range(config, scenario), config.target,
                          config.scene_family)


def add_grasp_source(builder: DiagramBuilder, station: Station, station_system, method: str,
                     target: str | None, library: str | None):
    """Add the grasp source of ``method`` (a method string, ``station.tasks.methods``) wired
    to the station camera; returns the system (its ``observation`` output is the cycle's)."""
    resolved = resolve_method(method)
    if resolved.truth:
        from station.truth.oracle_system import OracleGraspSource

        source = builder.AddSystem(OracleGraspSource(station, target))
        builder.Connect(station_system.GetOutputPort("camera.label_image"),
                        source.GetInputPort("label_image"))
        builder.Connect(station_system.GetOutputPort("body_poses"),
                        source.GetInputPort("body_poses"))
        builder.Connect(station_system.GetOutputPort("camera.depth_image"),
                        source.GetInputPort("depth_image"))
        return source
    from station.sim.paths import DEFAULT_LIBRARY

    source = builder.AddSystem(build_source(resolved, station.intrinsics(),
                                            library or DEFAULT_LIBRARY, target,
                                            station.scenario))
    connect_source_camera(builder, station_system, source)
    return source


def build_episode_diagram(station: Station, method: str, target: str,
                          library: str | None = None, pick: dict | None = None,
                          planner=None):
    """(diagram, station subsystem, grasp source, pick cycle) for one episode; ``pick``
    overrides fields of the cycle's ``PickConfig``; ``planner``: the cycle's
    ``planning.planner.GraspPlanner`` (default ``plan_pick``)."""
    from planning.pick_modes import pick_config
    from planning.run_pick import add_pick_cycle

    builder = DiagramBuilder()
    station_system = builder.AddSystem(station.diagram)
    source = add_grasp_source(builder, station, station_system, method, target, library)
    cycle = add_pick_cycle(builder, station, target, station_system=station_system,
                           config=pick_config(pick), truth=resolve_method(method).truth,
                           planner=planner)
    builder.Connect(source.GetOutputPort("observation"), cycle.GetInputPort("observation"))
    diagram = builder.Build()
    diagram.set_name(f"episode_{method}")
    return diagram, station_system, source, cycle


def simulate_until_done(diagram, cycle, max_sim_seconds: float, chunk: float = 0.25,
                        simulator_config=None):
    """Advance until the cycle reports DONE/FAILED; returns (context, status, wall seconds)."""
    simulator = Simulator(diagram)
    if simulator_config is not None:
        ApplySimulatorConfig(simulator_config, simulator)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    start = time.perf_counter()
    status = cycle.GetOutputPort("status").Eval(cycle.GetMyContextFromRoot(context))
    while not status.done and context.get_time() < max_sim_seconds:
        simulator.AdvanceTo(context.get_time() + chunk)
        status = cycle.GetOutputPort("status").Eval(cycle.GetMyContextFromRoot(context))
    return context, status, time.perf_counter() - start


def run_episode(config: EpisodeConfig, seed: int, meshcat=None,
                scene: SceneSpec | None = None, out_dir: str | Path | None = None) -> dict:
    """Run one seeded pick episode and return its record.

    ``meshcat`` adds a visualizer (and, with ``out_dir``, an HTML recording of the episode);
    ``out_dir`` also receives the camera images and the perception figure.
    """
    wall0 = time.perf_counter()
    scenario = load_scenario(config.scenario)
    resolve_method(config.method)  # InputError before any scene is made
    if scene is None:
        scene = episode_scene(config, scenario, seed)
    scene_wall = time.perf_counter() - wall0
    station = build_station(scenario, scene, meshcat=meshcat)
    library = config.library or scenario.templates or None
    diagram, station_system, _, cycle = build_episode_diagram(
        station, config.method, scene.target, library, config.pick,
        planner=resolve_planner(config.planner))
    visualizer = start_recording(diagram) if (meshcat is not None and out_dir) else None
    if out_dir:
        save_camera_images(station, out_dir, config.method, scene.target, library)
    context, status, sim_wall = simulate_until_done(diagram, cycle, config.max_sim_seconds,
                                                    simulator_config=scenario.simulator_config)
    if visualizer is not None:
        write_recording(meshcat, visualizer, Path(out_dir) / "recording.html")
    outcome = pick_outcome(station, station_system, context, scene)
    perceive_wall = float(status.perceive_wall_s)
    plan_wall = float(status.plan_wall_s)
    record = {
        "method": config.method, "seed": seed, "target": scene.target,
        "visible_fraction": scene.visible_fraction, "occluders": scene.occluders,
        "scene_family": scene.family,
        "graspable": scene.graspable,
        "touching": list(scene.touching),
        "pick_success": bool(outcome["strict_success"] and status.mode == "DONE"),
        "target_in_bin": bool(outcome["in_bin"]),
        "collateral": outcome["collateral"],
        "detection_success": detection_success(station, status, scene),
        "occluder_disturbed": outcome["occluder_disturbed"],
        "occluder_lifted": outcome["occluder_lifted"],
        "retries": int(status.retries), "reason": status.reason,
        "misses": list(status.misses),
        "looks": int(status.perceptions), "firm_grips": int(status.firm_grips),
        "raised_carries": int(status.raised_carries),
        "released_over_bin": bool(status.released_over_bin),
        "final_mode": status.mode, "grasp_source": status.grasp_source,
        "stages": {"scene": {"wall_s": scene_wall},
                   "perceive": {"wall_s": perceive_wall,
                                "grasps": int(status.n_candidates)},
                   "plan": {"wall_s": plan_wall},
                   "execute": {"wall_s": max(0.0, sim_wall - perceive_wall - plan_wall)}},
        "sim_seconds": float(context.get_time()),
        "wall_seconds": time.perf_counter() - wall0,
    }
    if not record["pick_success"] and (record["reason"] is None or status.mode == "DONE"):
        record["reason"] = outcome["reason"]
    record["failure"] = episode_failure(record["pick_success"], status, outcome)
    return record


def episode_failure(picked: bool, status, outcome: dict) -> str | None:
    """The typed code of how a failed episode ended (None when it picked).

    The cycle's ``Failure`` when it ended FAILED (at its last look: ``looks`` in the record);
    ``timeout`` when it never ended; the judge's ``target_not_in_bin`` or ``collateral`` when
    the cycle ended DONE but the pick does not count.
    """
    if picked:
        return None
    if status.mode == "FAILED":
        return status.failure.value if status.failure is not None else "other"
    if status.mode != "DONE":
        return "timeout"
    return "target_not_in_bin" if not outcome["in_bin"] else "collateral"


def detection_success(station: Station, status, scene: SceneSpec) -> bool | None:
    """Cornell metric of the first look's best grasp vs the scene's visible ground truth.

    The first look sees the scene as generated, whose ground truth is known; a re-look after a
    miss sees a disturbed scene, so it is not scored (the record's ``looks`` counts them, and
    ``reason``/``failure`` describe how the last one ended).
    """
    from perception.metric import is_correct
    from station.sim.catalog import get_object
    from station.truth.ground_truth import candidate_image_grasp, visible_ground_truth

    candidates = list(status.perceived)
    if not candidates:
        return False
    target_label = station.object_label(scene.target)
    obstacles = station.obstacle_labels(scene.target)
    target_pose = next(o for o in scene.objects if o.name == scene.target).pose()
    gt = visible_ground_truth(get_object(scene.target), target_pose.GetAsMatrix4(),
                              scene_label(station), target_label, obstacles,
                              station.intrinsics(), station.camera_pose().GetAsMatrix4(),
                              seed=scene.seed)
    if not gt:
        return None
    best = max(candidates, key=lambda c: c.score)
    return bool(is_correct(candidate_image_grasp(best, station.intrinsics(),
                                                 station.camera_pose().GetAsMatrix4()), gt))


def scene_label(station: Station) -> np.ndarray:
    """The label image of the settled scene (the station's default context holds it)."""
    from station.sim.camera_io import render_label

    return render_label(station, station.diagram.CreateDefaultContext())


def save_camera_images(station: Station, out_dir: str | Path, method: str = "oracle",
                       target: str | None = None,
                       library: str | None = None) -> dict[str, str]:
    """The settled scene as the camera sees it before the pick (color/depth/label PNGs) and,
    for the perception methods, the paper's Fig.-8-style matching figure (``perception.png``).
    """
    from station.sim.camera_io import capture, save_frame

    frame = capture(station, station.diagram.CreateDefaultContext())
    paths = save_frame(frame, out_dir)
    matcher = resolve_method(method).matcher
    if matcher is not None and target:
        from perception.figures import detection_figure, save_figure
        from perception.transfer import detect
        from station.sim.paths import DEFAULT_LIBRARY

        template = worker_library(library or DEFAULT_LIBRARY).get(target)
        det = detect(template, frame.color, frame.depth, matcher)
        paths["perception"] = str(Path(out_dir) / "perception.png")
        view = template.all_views[det.view]  # the view that matched
        save_figure(paths["perception"], detection_figure(view.image, view.grasps,
                                                          frame.color, det))
    return paths


def save_record(record: dict, path: str | Path) -> None:
    """Write a record as pretty JSON (atomically)."""
    from core.atomic_io import atomic_write_json

    atomic_write_json(path, record, indent=2, default=float)
