"""Clear-the-table rounds (VGN / GIGA clutter removal) as an episode function of the runner.

One round: a seeded scene of ``objects`` objects (family ``pile`` or ``packed``, every
object at rest inside the camera's view), picked until the table is clear, after
``max_failures`` consecutive failed attempts, or when nothing is detected. No target is
named:

* perception methods (``sift``, ``paper``, ``ours``): one station diagram and one simulator
  for the whole round; a ``GraspDetector(any_target=True)`` picks the best-supported
  template in each new image and the sensed ``PickCycle`` picks it; between attempts the
  cycle is reset to HOME (``PickCycle.reset``) and the camera looks again;
* ``oracle``: before each attempt it chooses the most graspable object by ground truth (its
  best analytic grasp's score; objects it already failed on last) and runs the truth cycle
  on it in a station rebuilt from the current object poses (its cycle takes a target body).

An attempt is one grasp, as VGN counts them (``EpisodeConfig.retries``, default 0): a
missed grasp ends it, the judge scores it on its own, and the next attempt looks again
without repeating a grasp that missed (``PickCycle.reset(keep_missed=True)``, until the
cycle places an object). An attempt whose plan fails executes no grasp: it is no failed
grasp, and its object is skipped by the next looks until then; with ``retries`` > 0, so is the
object of a retry's look (after a missed grasp, which may find another object) when the
planner refused all its grasps (the attempt's ``blocked``). After each attempt the judge
(``station.truth.clear_judge``) reads the simulator. The record has ``task: "clear"``,
``family``, ``objects`` (names), ``attempts`` (one dict each: object, success, reason,
collateral, executed, placed -- the cycle's own verdict --, grasps, wall_s, sim_s, ...),
``cleared`` (fraction of the objects in the bin at the end), ``grasp_success_rate`` (picks /
executed grasps), ``picks`` and ``left_on_table`` (name: world position of each object
neither in the bin nor fallen at the end); ``pick_success`` (the runner's required flag) is
True when the table was cleared. ``--task clear --objects N --retries R --pushes P`` runs
``run_round`` with those fields of ``EpisodeConfig``
(``task_params``; the batch's ``config.json`` keeps them).

What the next attempt does is decided from the cycle alone (``station.tasks.attempts``): a
grasp that missed is not repeated until the cycle places an object, the objects whose
grasps the planner refused are skipped until then, and the consecutive failures that end a
round are executed grasps after which the cycle did not place anything. The judge scores
each attempt and ends the round when the table is clear.

An object whose every grasp is refused because a jaw would land on a touching neighbour is
first slid out of its row (``EpisodeConfig.pushes``, default 1 per attempt: the cycle's PUSH,
``planning.push_planner``), then looked at again; the attempt records what it pushed.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import InputError, is_count
from planning.cell_model import bin_box
from station.scenes import generate_scene
from station.sim.builder import Station, build_station
from station.sim.scenario import Scenario, load_scenario, replace_scene, template_library
from station.sim.scene_spec import SceneSpec
from station.tasks.attempts import (
    SimulationDiverged,
    advance_attempt,
    attempt_entry,
    nothing_detected,
    placed_objects,
    sensed_simulator,
    truth_attempt,
)
from station.tasks.clear_round import Round, RoundEnd
from station.tasks.config import TaskConfig
from station.tasks.methods import build_source, resolve_method, resolve_planner
from station.tasks.single import worker_library
from station.truth.clear_judge import (
    in_bin,
    judge_attempt,
    object_positions,
    on_table,
    ungraspable_at_rest,
)

log = logging.getLogger(__name__)
FAMILIES = ("pile", "packed")
GRASPS_REFUSED = "nothing left to try"  # the end of a round whose objects left were all skipped
VISIBLE = (0.05, 1.0)  # no target is named: any visibility of the generator's anchor object
PILE_MIN = 5  # the families put at least 4 others around their anchor object
MAX_OBJECTS = 9  # ... and at most 8
MAX_RETRIES = 3  # missed grasps an attempt may retry inside itself (--retries)
MAX_PUSHES = 3  # singulating pushes an attempt may make (--pushes)
PUSHES = 1  # the default
UNKNOWN_REACH = 0.32  # m around the workspace centre where unknown objects are looked for
_NET: dict = {}


EPISODE_FN = f"{__name__}:run_round"


@dataclass
class EpisodeConfig(TaskConfig):
    """What a round runs: ``TaskConfig`` (``visible_fraction`` unused: no target;
    ``scene_family`` None: pile) plus the round's own fields."""

    objects: int = 5
    max_failures: int = 2  # consecutive failed attempts that end a round
    max_attempts: int | None = None  # None: 3 x objects
    retries: int = 0  # missed grasps retried inside an attempt (0: every grasp is one)
    pushes: int = PUSHES  # singulating pushes per attempt (see the module docstring)
    unknown_objects: bool = True  # what no template explains: the network on depth blobs
    on_top_first: bool = True  # ... and on what lies on the detected object, picked first


def task_params(objects: int, retries: int = 0, pushes: int = PUSHES) -> dict:
    """The ``EpisodeConfig`` fields of a round of ``objects`` objects whose attempts retry a
    missed grasp ``retries`` times and push up to ``pushes`` times (InputError outside 1..9
    / 0..``MAX_RETRIES`` / 0..``MAX_PUSHES``): the batch's ``params``."""
    check_objects(objects)
    if not is_count(retries, 0, MAX_RETRIES):
        raise InputError(f"--retries takes 0..{MAX_RETRIES} retries of a missed grasp, got "
                         f"{retries!r}")
    if not is_count(pushes, 0, MAX_PUSHES):
        raise InputError(f"--pushes takes 0..{MAX_PUSHES} pushes per attempt, got {pushes!r}")
    return {"objects": int(objects), "retries": int(retries), "pushes": int(pushes)}


def attempt_pick(config: EpisodeConfig) -> dict:
    """The ``PickConfig`` overrides of an attempt: ``config.retries`` retries of a missed
    grasp, ``config.pushes`` pushes, and a firm grip (where the scenario has one) even on an
    object something lies on, which then goes into the bin too (``config.pick`` may
    override them)."""
    return {"max_retries": int(config.retries), "max_pushes": int(config.pushes),
            "firm_under_cover": True, **(config.pick or {})}


def check_objects(objects: int) -> int:
    """``objects`` if a round can hold that many; InputError otherwise."""
    if not is_count(objects, 1, MAX_OBJECTS):
        raise InputError(f"a clear-the-table round takes 1..{MAX_OBJECTS} objects, got "
                         f"{objects!r}")
    return objects


def clear_scenario(scenario: Scenario, objects: int, seed: int) -> Scenario:
    """``scenario`` made to compose scenes of exactly ``objects`` objects: the families'
    count range for 5..9; below 5 a seeded pool of ``objects`` names (the families take at
    least 4 others, clipped to what the pool holds)."""
    if check_objects(objects) >= PILE_MIN:
        return replace_scene(scenario, min_objects=objects, max_objects=objects)
    from station.sim.object_sets import scenario_objects

    pool = sorted(scenario.scene.objects or scenario_objects(scenario).names)
    if len(pool) < objects:
        raise InputError(f"the scenario allows {len(pool)} objects, the round needs {objects}")
    rng = np.random.default_rng([int(seed), 13])
    chosen = [str(n) for n in rng.choice(pool, size=objects, replace=False)]
    return replace_scene(scenario, objects=sorted(chosen))


def round_scene(config: EpisodeConfig, scenario: Scenario, seed: int) -> SceneSpec:
    """The round's settled scene (deterministic for ``seed``), every object in the camera's
    view: no method can pick what it cannot see."""
    family = config.scene_family or "pile"
    if family not in FAMILIES:
        raise InputError(f"clear-the-table scenes are {' or '.join(FAMILIES)}, got {family!r}")
    return generate_scene(clear_scenario(scenario, config.objects, seed), seed, VISIBLE,
                          None, family, in_view=True)


def _diverged(book: Round, err: SimulationDiverged) -> None:
    book.finish(RoundEnd.DIVERGED, f"simulation diverged ({err})")
    log.error("clear-the-table round: %s; the round ends after %d attempts", book.end,
              len(book.attempts))


def unknown_grasper(scenario: Scenario):
    """The model-free fallback (``perception.unknown_objects``) with the shipped network,
    loaded once per process, looking at the table within ``UNKNOWN_REACH`` of the
    workspace centre (the bin lies beyond it)."""
    from perception.network.grasp_net import GraspNet
    from perception.unknown_objects import UnknownObjects
    from station.sim.paths import DEFAULT_WEIGHTS

    if "net" not in _NET:
        _NET["net"] = GraspNet.load_weights(DEFAULT_WEIGHTS)
    cx, cy = scenario.scene.workspace_center
    return UnknownObjects(_NET["net"], (cx - UNKNOWN_REACH, cx + UNKNOWN_REACH,
                                        cy - UNKNOWN_REACH, cy + UNKNOWN_REACH))


def round_detector(config: EpisodeConfig, scenario: Scenario, station: Station):
    """The round's grasp source: a built-in matcher's ``GraspDetector`` over every template
    (with the unknown-object fallback), or a user factory's system with no target."""

    method = resolve_method(config.method)
    library = template_library(scenario, config.library)
    if method.matcher is None:
        return build_source(method, station.intrinsics(), library, None, scenario)
    from perception.detector_system import GraspDetector

    return GraspDetector(
        worker_library(library), matcher=method.matcher, intrinsics=station.intrinsics(),
        any_target=True, unknown=unknown_grasper(scenario) if config.unknown_objects else None,
        on_top_first=config.on_top_first)


def _perception_round(config: EpisodeConfig, scenario: Scenario, scene: SceneSpec,
                      book: Round) -> Station:
    """Every attempt in one simulator: reset the cycle, look, pick, judge."""
    station = build_station(scenario, scene)
    detector = round_detector(config, scenario, station)
    simulator, cycle = sensed_simulator(scenario, station, detector, attempt_pick(config),
                                        resolve_planner(config.planner))
    context = simulator.get_mutable_context()
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    box = bin_box(station.plant, station.scene_graph, plant_ctx)
    book.observe(station, plant_ctx)
    while book.go_on(on_table(book.final, box)):
        if book.attempts:  # grasps that missed are not repeated until the cycle places one
            cycle.reset(cycle.GetMyContextFromRoot(context),
                        keep_missed=not book.attempts[-1]["placed"])
        if detector.HasInputPort("exclude"):
            detector.GetInputPort("exclude").FixValue(detector.GetMyContextFromRoot(context),
                                                      list(book.skip))
        wall0, t0 = time.perf_counter(), context.get_time()
        start = object_positions(station, plant_ctx)
        try:
            status = advance_attempt(simulator, cycle, t0 + config.max_sim_seconds)
        except SimulationDiverged as err:
            _diverged(book, err)
            break
        if nothing_detected(status):
            if book.skip:
                book.finish(RoundEnd.REFUSED, f"{GRASPS_REFUSED}: the planner refused every "
                            f"grasp of {', '.join(book.skip)} ({status.reason} on the rest)")
            else:
                book.finish(RoundEnd.NOTHING, f"nothing detected ({status.reason})")
            break
        book.observe(station, plant_ctx)
        judged = judge_attempt(start, book.final, box)
        target = status.observation.target if status.observation is not None else None
        book.add(attempt_entry(judged, status, target, time.perf_counter() - wall0,
                          context.get_time() - t0))
    return station


def oracle_choice(station: Station, context, failures: dict[str, int],
                  skip: Sequence[str] = ()) -> tuple[str, float] | None:
    """(object, best grasp score) the oracle picks next in the station's root ``context``:
    of the objects on the table but ``skip``, the one with the best analytic grasp (label
    image + true pose), those it failed on more often last; None when none has a grasp."""
    from perception.grasp3d import FINGERTIP_BELOW
    from station.sim.camera_io import render_label
    from station.sim.catalog import get_object
    from station.truth.oracle import oracle_candidates, pixel_heights

    plant = station.plant
    plant_ctx = plant.GetMyContextFromRoot(context)
    box = bin_box(plant, station.scene_graph, plant_ctx)
    label = render_label(station, context)
    K, X_WC = station.intrinsics(), station.camera_pose().GetAsMatrix4()
    heights = pixel_heights(np.asarray(station.diagram.GetOutputPort("camera.depth_image")
                                       .Eval(context).data)[:, :, 0], K, X_WC)
    options = []
    for name in on_table(object_positions(station, plant_ctx), box):
        if name in skip:
            continue
        mine = station.object_label(name)
        if not np.any(label == mine):
            continue
        X_WO = station.object_pose(plant_ctx, name)
        grasps = oracle_candidates(get_object(name), X_WO, label, mine,
                                   station.obstacle_labels(name), K, X_WC,
                                   fingertip_below=FINGERTIP_BELOW, heights=heights)
        if grasps:
            options.append((failures.get(name, 0), -grasps[0].score, name))
    if not options:
        return None
    _, score, name = min(options)
    return name, -score


def _oracle_round(config: EpisodeConfig, scenario: Scenario, scene: SceneSpec,
                  book: Round) -> Station:
    """Per attempt: a station from the current poses, the oracle's choice, the truth cycle."""
    station = build_station(scenario, scene)
    box = bin_box(station.plant, station.scene_graph)
    book.observe(station, station.plant.CreateDefaultContext())
    failed: dict[str, int] = {}
    placed = list(scene.objects)
    while book.go_on(on_table(book.final, box)):
        wall0 = time.perf_counter()
        if book.attempts:  # the objects where the last attempt left them
            station = build_station(scenario, dataclasses.replace(scene, objects=placed))
        default = station.diagram.CreateDefaultContext()
        start = object_positions(station, station.plant.GetMyContextFromRoot(default))
        choice = oracle_choice(station, default, failed, book.skip)
        if choice is None:
            book.finish(RoundEnd.NOTHING, "nothing detected (no object has a ground-truth "
                        "grasp)")
            break
        target = choice[0]
        try:
            status, context = truth_attempt(scenario, station, target, config.library,
                                            attempt_pick(config), config.max_sim_seconds)
        except SimulationDiverged as err:
            _diverged(book, err)
            break
        plant_ctx = station.plant.GetMyContextFromRoot(context)
        book.observe(station, plant_ctx)
        placed = placed_objects(station, plant_ctx)
        judged = judge_attempt(start, book.final, box)
        entry = attempt_entry(judged, status, target, time.perf_counter() - wall0,
                              context.get_time())
        if not entry["placed"]:
            failed[target] = failed.get(target, 0) + 1
        book.add(entry)
    return station


def run_round(config: EpisodeConfig, seed: int) -> dict:
    """Run one seeded clear-the-table round and return its record (module docstring)."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    method = resolve_method(config.method)
    task_params(config.objects, config.retries, config.pushes)
    scenario = load_scenario(config.scenario)
    scene = round_scene(config, scenario, seed)
    scene_wall = time.perf_counter() - wall0
    book = Round(config)
    run = _oracle_round if method.truth else _perception_round
    station = run(config, scenario, scene, book)
    box = bin_box(station.plant, station.scene_graph)
    binned = in_bin(book.final, box)
    attempts = book.attempts
    picks = sum(a["success"] for a in attempts)
    executed = sum(a["executed"] for a in attempts)
    grasps = sum(a["grasps"] for a in attempts)
    perceive = sum(a["perceive_wall_s"] for a in attempts)
    plan = sum(a["plan_wall_s"] for a in attempts)
    sim_wall = sum(a["wall_s"] for a in attempts)
    left = on_table(book.final, box)
    cleared = not left
    return {
        "task": "clear", "method": config.method, "seed": seed, "family": scene.family,
        "objects": [o.name for o in scene.objects], "n_objects": len(scene.objects),
        "attempts": attempts, "picks": picks, "in_bin": binned,
        "left_on_table": {n: [round(float(v), 4) for v in book.final[n]] for n in left},
        "cleared": len(binned) / len(scene.objects),
        "ungraspable": ungraspable_at_rest({n: book.poses[n] for n in left}),
        "grasp_success_rate": picks / grasps if grasps else None,
        "executed": executed, "grasps": grasps, "skipped": len(attempts) - executed,
        "pick_success": cleared, "table_clear": cleared, "end_reason": book.end,
        "end_kind": None if book.end_kind is None else book.end_kind.value,
        "reason": None if cleared else book.end, "target": None, "visible_fraction": None,
        "retries": sum(a["retries"] for a in attempts),
        "scene": {"subseed": scene.subseed, "graspable": scene.graspable,
                  "touching": scene.touching, "anchor": scene.target},
        "stages": {"scene": {"wall_s": scene_wall}, "perceive": {"wall_s": perceive},
                   "plan": {"wall_s": plan},
                   "execute": {"wall_s": max(0.0, sim_wall - perceive - plan)}},
        "sim_seconds": sum(a["sim_s"] for a in attempts),
        "wall_seconds": time.perf_counter() - wall0,
        "cpu_seconds": time.process_time() - cpu0,  # this process's CPU: wall when uncontended
    }
