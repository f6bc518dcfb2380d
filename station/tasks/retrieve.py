"""Retrieving a named object from a pile (mechanical search) as an episode function.

In a pile the named target is often buried: what lies on and against it leaves no
collision-free grasp (the scene's ``graspable`` is False). A person moves those objects
first, and so does a retrieval episode, with at most ``declutter`` removal grasps:

1. look for the target and try to pick it (the single-target pick cycle);
2. when no grasp on it is executed (perception or planning found every grasp blocked, or the
   target is not seen), pick one of the objects next to it instead:

   * perception methods: any other template of the library (``GraspDetector`` with no target
     and the target excluded), preferring those whose outline lies within ``NEAR_PX`` of
     the target's last seen outline (the detector's ``near`` input);
   * ``oracle``: the most graspable object (ground truth, ``clear_task.oracle_choice``) of
     those whose label pixels lie within ``NEAR_PX`` of the target's;

   either takes any other object when none near it can be grasped;
3. look again and repeat, until the target is in the bin, ``max_failures`` consecutive
   executed grasps failed, the removal budget is spent, or nothing is left to pick.

The record is a single-target episode's (``pick_success``: the target went into the bin by
its own grasp, alone) plus ``attempts`` (``role``: ``target`` or ``remove``), ``removed``
(objects binned before the target), ``declutter`` (the budget) and ``end_reason``.
``occgrasp evaluate --task retrieve --declutter N`` runs ``run_retrieval`` with
``EpisodeConfig.declutter`` N (``task_params``; the batch's ``config.json`` keeps it).

Whose turn is next, what is skipped and the consecutive failures are decided from the cycle
(``placed``, ``executed``, the observation's target and outline); the judge scores each
attempt and ends the episode once the target is in the bin.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from core.errors import InputError, is_count
from perception.detector_system import NEAR_PX
from perception.scene_cloud import grown_mask
from planning.cell_model import bin_box
from station.sim.builder import Station, build_station
from station.sim.scenario import Scenario, load_scenario, template_library
from station.sim.scene_spec import SceneSpec
from station.tasks import single as episode
from station.tasks.attempts import (
    SimulationDiverged,
    advance_attempt,
    attempt_entry,
    placed_objects,
    sensed_simulator,
    truth_attempt,
)
from station.tasks.methods import build_source, resolve_method, resolve_planner
from station.truth.clear_judge import in_bin, judge_attempt, object_positions

MAX_DECLUTTER = 8
EPISODE_FN = f"{__name__}:run_retrieval"


@dataclass
class EpisodeConfig(episode.EpisodeConfig):
    """A single-target episode's config plus the removal budget and the stop rule."""

    declutter: int = 4  # removal grasps at most (executed ones)
    max_failures: int = 2  # consecutive failed executed grasps that end the episode


def task_params(declutter: int) -> dict:
    """The ``EpisodeConfig`` fields of retrieval with ``declutter`` removals (InputError
    outside 0..MAX_DECLUTTER): the batch's ``params``."""
    if not is_count(declutter, 0, MAX_DECLUTTER):
        raise InputError(f"--declutter takes 0..{MAX_DECLUTTER} removal grasps, got "
                         f"{declutter!r}")
    return {"declutter": int(declutter)}


class _Retrieval:
    """Bookkeeping: the attempts, whose turn it is (the target or a removal), the end."""

    def __init__(self, config: EpisodeConfig, target: str) -> None:
        self.config, self.target = config, target
        self.attempts: list[dict] = []
        self.removed: list[str] = []
        self.removals = self.failures = 0
        self.skip: list[str] = []  # objects whose removal could not be planned
        self.near: list | None = None  # the target's last seen outline (scene pixels)
        self.remove_next = False
        self.end: str | None = None
        self.picked = False  # the judge: the target went into the bin by its own grasp
        self.first: tuple | None = None  # (status, station) of the first look
        self.limit = 2 * config.declutter + 2 * config.max_failures + 2

    def add(self, attempt: dict, binned: list[str]) -> None:
        """Record ``attempt`` (its ``role`` set) given what is in the bin after it."""
        role = "remove" if self.remove_next else "target"
        attempt["role"] = role
        self.attempts.append(attempt)
        if self.target in binned:
            self.picked = bool(attempt["success"] and role == "target")
            self.end = "target picked" if self.picked else \
                f"target went into the bin with a {role} grasp: {attempt['reason']}"
            return
        if attempt["executed"]:  # the cycle's verdict decides; the judge's only scores
            self.removals += role == "remove"
            self.failures = 0 if attempt["placed"] else self.failures + 1
            if attempt["success"]:
                self.removed.append(attempt["object"])
            if attempt["placed"]:
                self.skip = []
            self.remove_next = False  # the scene changed: look at the target again
        elif role == "target":
            self.remove_next = True
        elif attempt["target"]:
            self.skip.append(attempt["target"])

    def go_on(self) -> bool:
        """Whether to attempt again (sets ``end`` when not)."""
        if self.end is None:
            if self.failures >= self.config.max_failures:
                self.end = f"{self.failures} consecutive failed grasps"
            elif self.remove_next and self.removals >= self.config.declutter:
                self.end = f"target still not graspable after {self.removals} removal grasps"
            elif len(self.attempts) >= self.limit:
                self.end = f"attempt limit ({self.limit})"
        return self.end is None


def retrieval_detector(config: EpisodeConfig, scenario: Scenario, station: Station):
    """The episode's grasp source: a built-in matcher's ``GraspDetector`` that may look for
    any template (its ``target`` input names the one in turn), or a user factory's system."""

    method = resolve_method(config.method)
    library = template_library(scenario, config.library)
    if method.matcher is None:
        return build_source(method, station.intrinsics(), library, None, scenario)
    from perception.detector_system import GraspDetector

    return GraspDetector(episode.worker_library(library), matcher=method.matcher,
                         intrinsics=station.intrinsics(), any_target=True)


def _perception_retrieval(config: EpisodeConfig, scenario: Scenario, scene: SceneSpec,
                          book: _Retrieval) -> tuple[Station, dict]:
    """Every attempt in one simulator; the detector's ``target``, ``exclude`` and ``near``
    inputs say what to look for. Returns the station and the final object positions."""
    station = build_station(scenario, scene)
    detector = retrieval_detector(config, scenario, station)
    simulator, cycle = sensed_simulator(scenario, station, detector, config.pick,
                                        resolve_planner(config.planner))
    context = simulator.get_mutable_context()
    plant_ctx = station.plant.GetMyContextFromRoot(context)
    detector_ctx = detector.GetMyContextFromRoot(context)
    box = bin_box(station.plant, station.scene_graph, plant_ctx)
    final = object_positions(station, plant_ctx)
    while book.go_on():
        if book.attempts:
            cycle.reset(cycle.GetMyContextFromRoot(context))
        removing = book.remove_next
        for port, value in (("target", "" if removing else book.target),
                            ("exclude", [book.target, *book.skip]),
                            ("near", (book.near or []) if removing else [])):
            if detector.HasInputPort(port):
                detector.GetInputPort(port).FixValue(detector_ctx, value)
        wall0, t0 = time.perf_counter(), context.get_time()
        start = final
        try:
            status = advance_attempt(simulator, cycle, t0 + config.max_sim_seconds)
        except SimulationDiverged as err:
            book.end = f"simulation diverged ({err})"
            break
        final = object_positions(station, plant_ctx)
        seen = status.observation
        name = seen.target if seen is not None else None
        if not removing:
            if seen is not None and seen.outline is not None:
                book.near = seen.outline.tolist()
            if not book.attempts:
                book.first = (status, station)
        elif name is None:
            book.end = f"nothing to remove ({status.reason})"
        book.add(attempt_entry(judge_attempt(start, final, box), status, name,
                               time.perf_counter() - wall0, context.get_time() - t0),
                 in_bin(final, box))
    return station, final


def near_objects(station: Station, label: np.ndarray, target: str) -> list[str] | None:
    """The objects whose label pixels lie within ``NEAR_PX`` of the target's; None when the
    target shows no pixel."""
    mine = label == station.object_label(target)
    if not np.any(mine):
        return None
    grown = grown_mask(mine, NEAR_PX)
    return [n for n in station.objects
            if n != target and np.any(grown & (label == station.object_label(n)))]


def _oracle_removal(station: Station, context, book: _Retrieval,
                    failed: dict[str, int]) -> str | None:
    """The object the oracle removes next: the most graspable one near the target, else
    the most graspable other one; None when no object has a ground-truth grasp."""
    from station.sim.camera_io import render_label
    from station.tasks.clear import oracle_choice

    near = near_objects(station, render_label(station, context), book.target)
    skip = [book.target, *book.skip]
    if near:
        choice = oracle_choice(station, context, failed,
                               skip + [n for n in station.objects if n not in near])
        if choice is not None:
            return choice[0]
    choice = oracle_choice(station, context, failed, skip)
    return None if choice is None else choice[0]


def _oracle_retrieval(config: EpisodeConfig, scenario: Scenario, scene: SceneSpec,
                      book: _Retrieval) -> tuple[Station, dict]:
    """Per attempt: a station from the current poses and the truth cycle on the target or
    on the oracle's removal choice."""
    station = build_station(scenario, scene)
    box = bin_box(station.plant, station.scene_graph)
    final = object_positions(station, station.plant.CreateDefaultContext())
    failed: dict[str, int] = {}
    placed = list(scene.objects)
    while book.go_on():
        wall0 = time.perf_counter()
        if book.attempts:  # the objects where the last attempt left them
            station = build_station(scenario, dataclasses.replace(scene, objects=placed))
        default = station.diagram.CreateDefaultContext()
        name = book.target
        if book.remove_next:
            name = _oracle_removal(station, default, book, failed)
            if name is None:
                book.end = "nothing to remove (no other object has a ground-truth grasp)"
                break
        start = final
        try:
            status, context = truth_attempt(scenario, station, name, config.library,
                                            config.pick, config.max_sim_seconds)
        except SimulationDiverged as err:
            book.end = f"simulation diverged ({err})"
            break
        plant_ctx = station.plant.GetMyContextFromRoot(context)
        final = object_positions(station, plant_ctx)
        placed = placed_objects(station, plant_ctx)
        entry = attempt_entry(judge_attempt(start, final, box), status, name,
                              time.perf_counter() - wall0, context.get_time())
        if not entry["placed"]:
            failed[name] = failed.get(name, 0) + 1
        if not book.attempts:
            book.first = (status, station)
        book.add(entry, in_bin(final, box))
    return station, final


def run_retrieval(config: EpisodeConfig, seed: int) -> dict:
    """Run one seeded retrieval episode and return its record (module docstring)."""
    wall0 = time.perf_counter()
    method = resolve_method(config.method)
    task_params(config.declutter)
    scenario = load_scenario(config.scenario)
    scene = episode.episode_scene(config, scenario, seed)
    scene_wall = time.perf_counter() - wall0
    book = _Retrieval(config, scene.target)
    run = _oracle_retrieval if method.truth else _perception_retrieval
    station, final = run(config, scenario, scene, book)
    detected = None if book.first is None else episode.detection_success(
        book.first[1], book.first[0], scene)
    attempts = book.attempts
    last = next((a for a in reversed(attempts) if a["role"] == "target"), attempts[-1] if
                attempts else None)
    box = bin_box(station.plant, station.scene_graph)
    success = book.picked
    perceive = sum(a["perceive_wall_s"] for a in attempts)
    plan = sum(a["plan_wall_s"] for a in attempts)
    sim_wall = sum(a["wall_s"] for a in attempts)
    return {
        "task": "retrieve", "method": config.method, "seed": seed, "target": scene.target,
        "visible_fraction": scene.visible_fraction, "occluders": scene.occluders,
        "scene_family": scene.family, "graspable": scene.graspable,
        "touching": list(scene.touching), "pick_success": success,
        "target_in_bin": scene.target in in_bin(final, box),
        "collateral": None if last is None else last["collateral"],
        "detection_success": detected,
        "occluder_disturbed": None, "occluder_lifted": None,  # removing them is the point
        "retries": sum(a["retries"] for a in attempts),
        "reason": None if success else book.end,
        "final_mode": None if last is None else last["final_mode"],
        "grasp_source": None if last is None else last["grasp_source"],
        "declutter": config.declutter, "removed": list(book.removed),
        "removal_grasps": book.removals, "attempts": attempts, "end_reason": book.end,
        "stages": {"scene": {"wall_s": scene_wall}, "perceive": {"wall_s": perceive},
                   "plan": {"wall_s": plan},
                   "execute": {"wall_s": max(0.0, sim_wall - perceive - plan)}},
        "sim_seconds": sum(a["sim_s"] for a in attempts),
        "wall_seconds": time.perf_counter() - wall0,
    }
