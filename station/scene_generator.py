"""Seeded cluttered scenes in which the target is partly covered by objects resting on it.

The generator picks the objects and the target (a random target is elongated: see
``has_free_end``) from the seed, lays the target in its resting pose, drops an occluder
roughly along its long axis so that it rests on (or leans against) one end of it at an
offset ``d`` from its centre, scatters the remaining objects as distractors, lets physics
settle and *measures* the target's visible fraction from the label image. It searches
``d`` (bisection) until the fraction lands in the requested range within the tolerance;
when a composition cannot get there it retries with a new sub-seed and says so.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from perception.errors import InputError
from station.builder import build_station
from station.catalog import ObjectInfo, get_object, load_catalog
from station.occlusion import visible_fraction
from station.scenario import Scenario
from station.scene_spec import PlacedObject, SceneSpec

log = logging.getLogger(__name__)
FREE_END_ASPECT = 1.4  # random targets: long side / short side of the footprint at least this
OCCLUDER_YAW_SPREAD = 0.35  # rad: occluders lie within this of the target's long axis
END_OVERLAP = 0.01  # m: the least an occluder overlaps the target's end
FREE_END = 0.4  # this fraction of the target's length at its far end must stay visible
MIN_SETTLE, SETTLE_CHECK = 0.3, 0.1  # s: settling stops early once everything is still


@dataclass
class _Composition:
    target: ObjectInfo
    occluders: list[ObjectInfo]
    distractors: list[ObjectInfo]
    target_xy: np.ndarray
    target_yaw: float
    occluder_dirs: list[float]
    occluder_yaws: list[float]
    distractor_seed: int


def _yawed(info: ObjectInfo, yaw: float) -> RotationMatrix:
    return RotationMatrix(RollPitchYaw(0, 0, yaw)) @ RotationMatrix(info.resting_rotation())


def _footprint_radius(info: ObjectInfo) -> float:
    ext = np.sort(info.extents())
    return 0.5 * math.hypot(ext[1], ext[2])


def _half_extent_along(info: ObjectInfo, yaw: float, direction: float) -> float:
    """Half width of the object's footprint along a world direction (support function)."""
    R = _yawed(info, yaw).matrix()
    u = np.array([math.cos(direction), math.sin(direction), 0.0])
    return 0.5 * float(np.sum(np.abs(R.T @ u) * info.extents()))


def has_free_end(info: ObjectInfo, min_aspect: float = FREE_END_ASPECT) -> bool:
    """Whether the resting object is elongated enough that one end can be covered while the
    other stays graspable top-down (not an upright can or a near-square box)."""
    R = info.resting_rotation()
    horizontal = sorted(info.extents()[i] for i in range(3) if abs(R[2, i]) < 0.5)
    if info.shape == "cylinder" and abs(R[2, 2]) > 0.5:
        return False
    return horizontal[-1] >= min_aspect * horizontal[0]


def _long_axis_direction(info: ObjectInfo, yaw: float) -> float:
    """World heading of the object's longest horizontal extent in its resting pose."""
    R = _yawed(info, yaw).matrix()
    horizontal = [i for i in range(3) if abs(R[2, i]) < 0.5]
    axis = max(horizontal, key=lambda i: info.extents()[i])
    return math.atan2(R[1, axis], R[0, axis])


def _compose(scenario: Scenario, seed: int, subseed: int, target: str | None) -> _Composition:
    cfg = scenario.scene
    rng = np.random.default_rng([seed, subseed])
    names = sorted(cfg.objects or load_catalog().keys())
    for name in names:
        get_object(name)
    target_name = target or cfg.target or str(rng.choice(names))
    if not (target or cfg.target) and not has_free_end(get_object(target_name)):
        target_name = str(rng.choice([n for n in names if has_free_end(get_object(n))]))
    if target_name not in names:
        names.append(target_name)
    others = [n for n in names if n != target_name]
    n_objects = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
    n_objects = max(2, min(n_objects, len(others) + 1))
    chosen = [str(n) for n in rng.choice(others, size=n_objects - 1, replace=False)]
    rng.random()  # (was: one or two occluders; a pile of two was too tall for the palm)
    n_occ = 1
    target_info = get_object(target_name)
    target_yaw = float(rng.uniform(-math.pi, math.pi))
    # The occluder comes from one end of the target's long axis, lying roughly along it:
    # the other end stays uncovered, as in a real pile where a part is left to grasp, and
    # nothing overhangs the part left free.
    long_axis = _long_axis_direction(target_info, target_yaw)
    first_dir = long_axis + (math.pi if rng.random() < 0.5 else 0.0)
    dirs = [first_dir + float(rng.uniform(-0.15, 0.15)) for _ in range(n_occ)]
    center = np.asarray(cfg.workspace_center, dtype=float)
    return _Composition(
        target=target_info,
        occluders=[get_object(n) for n in chosen[:n_occ]],
        distractors=[get_object(n) for n in chosen[n_occ:]],
        target_xy=center + rng.uniform(-0.03, 0.03, size=2),
        target_yaw=target_yaw,
        occluder_dirs=dirs,
        occluder_yaws=[long_axis + OCCLUDER_YAW_SPREAD * float(rng.uniform(-1.0, 1.0))
                       for _ in range(n_occ)],
        distractor_seed=int(rng.integers(2**31)))


def _place(comp: _Composition, scenario: Scenario, d: float | None) -> list[PlacedObject]:
    """Initial (pre-settle) poses; ``d`` in [0, 1]: 0 = occluder centred on the target,
    1 = it just overlaps the target's end (leaning on it from the table);
    ``None`` = no occlusion (occluders become distractors)."""
    t = comp.target
    t_top = 2.0 * t.resting_height()
    placed = [PlacedObject.from_pose(t.name, RigidTransform(
        _yawed(t, comp.target_yaw), [*comp.target_xy, t.resting_height() + 1e-3]))]
    taken = [(comp.target_xy, _footprint_radius(t))]
    z_top = t_top  # occluders at one end pile up
    for occ, direction, yaw in zip(comp.occluders, comp.occluder_dirs, comp.occluder_yaws,
                                   strict=True):
        if d is None:
            continue
        # d = 1: the occluder overlaps the target's end by END_OVERLAP; beyond about 0.5 its
        # centre is past the end and it tips over, leaning on the end from the table
        reach = (_half_extent_along(t, comp.target_yaw, direction)
                 + _half_extent_along(occ, yaw, direction) - END_OVERLAP)
        xy = comp.target_xy + d * reach * np.array([math.cos(direction), math.sin(direction)])
        z = z_top + occ.resting_height() + 0.004
        z_top = z + occ.resting_height()
        placed.append(PlacedObject.from_pose(occ.name, RigidTransform(_yawed(occ, yaw), [*xy, z])))
        taken.append((xy, _footprint_radius(occ)))
    free = comp.distractors + (comp.occluders if d is None else [])
    placed += _scatter(free, taken, scenario, comp.distractor_seed)
    return placed


def _scatter(objects: list[ObjectInfo], taken: list, scenario: Scenario,
             seed: int) -> list[PlacedObject]:
    """Distractors at random non-overlapping spots in the workspace (rejection sampling)."""
    rng = np.random.default_rng(seed)
    center = np.asarray(scenario.scene.workspace_center, dtype=float)
    half = np.asarray(scenario.scene.workspace_half_extent, dtype=float) + 0.04
    placed = []
    for info in objects:
        radius = _footprint_radius(info)
        for _ in range(200):
            xy = center + rng.uniform(-half, half)
            if all(np.linalg.norm(xy - c) > radius + r + 0.01 for c, r in taken):
                break
        else:
            xy = center + np.array([0.0, half[1] + radius])  # crowded: push to the edge
        yaw = float(rng.uniform(-math.pi, math.pi))
        placed.append(PlacedObject.from_pose(info.name, RigidTransform(
            _yawed(info, yaw), [*xy, info.resting_height() + 1e-3])))
        taken.append((xy, radius))
    return placed


def _settle(station, placed: list[PlacedObject], seconds: float):
    """Simulate the scene from ``placed`` until every object is still (checked every
    ``SETTLE_CHECK`` s after ``MIN_SETTLE`` s) or ``seconds`` have passed; returns
    (context, settled objects)."""
    context = station.diagram.CreateDefaultContext()
    plant = station.plant
    plant_ctx = plant.GetMyMutableContextFromRoot(context)
    bodies = [station.object_body(obj.name) for obj in placed]
    for obj, body in zip(placed, bodies, strict=True):
        plant.SetFreeBodyPose(plant_ctx, body, obj.pose())
    simulator = Simulator(station.diagram, context)
    t = 0.0
    while t < seconds - 1e-9:
        t = min(seconds, t + SETTLE_CHECK)
        simulator.AdvanceTo(t)
        if t >= MIN_SETTLE and all(_still(plant.EvalBodySpatialVelocityInWorld(plant_ctx, b))
                                   for b in bodies):
            break
    settled = [PlacedObject.from_pose(o.name, plant.EvalBodyPoseInWorld(plant_ctx, b))
               for o, b in zip(placed, bodies, strict=True)]
    return context, settled


def _still(V, speed: float = 0.005, rate: float = 0.05) -> bool:
    return bool(np.linalg.norm(V.translational()) < speed
                and np.linalg.norm(V.rotational()) < rate)


def _free_end_visible(station, context, comp: _Composition, target: PlacedObject,
                      min_visible: float = 0.9) -> bool:
    """Whether the target's end away from the occluder (its last ``FREE_END`` of length,
    top face) is at least ``min_visible`` visible in the label image: a part to grasp."""
    import cv2

    from perception.labeler import project
    from station.camera_io import render_label

    X = target.pose()
    R, ext = X.rotation().matrix(), comp.target.extents()
    horizontal = [i for i in range(3) if abs(R[2, i]) < 0.5]
    axis = max(horizontal, key=lambda i: ext[i])
    across = min(horizontal, key=lambda i: ext[i])
    away = -np.array([math.cos(comp.occluder_dirs[0]), math.sin(comp.occluder_dirs[0]), 0.0])
    u = R[:, axis] * (1.0 if R[:, axis] @ away > 0 else -1.0)
    v = R[:, across]
    top = X.translation() + [0.0, 0.0, 0.5 * float(np.sum(np.abs(R[2, :]) * ext))]
    a0, a1, b = 0.5 * ext[axis] * (1 - 2 * FREE_END), 0.5 * ext[axis] - 0.003, 0.4 * ext[across]
    corners = np.array([top + s * u + t * v for s, t in ((a0, -b), (a1, -b), (a1, b), (a0, b))])
    mask = np.zeros((station.scenario.camera.height, station.scenario.camera.width), np.uint8)
    K, X_WC = station.intrinsics(), station.camera_pose().GetAsMatrix4()
    cv2.fillConvexPoly(mask, np.round(project(corners, K, X_WC)).astype(np.int32), 1)
    pixels = render_label(station, context)[mask.astype(bool)]
    label = station.object_label(comp.target.name)
    return pixels.size > 0 and float(np.mean(pixels == label)) >= min_visible


def _on_table(settled: list[PlacedObject], scenario: Scenario) -> bool:
    center = np.asarray(scenario.scene.workspace_center)
    return all(o.position[2] > 0.0 and np.linalg.norm(np.asarray(o.position[:2]) - center) < 0.35
               for o in settled)


def generate_scene(scenario: Scenario, seed: int, visible: tuple[float, float] | None = None,
                   target: str | None = None) -> SceneSpec:
    """A settled scene whose target's measured visible fraction lies in ``visible`` (+-tol).

    ``visible`` defaults to the scenario's range. Deterministic for a seed. Raises
    ``InputError`` for a bad range, ``RuntimeError`` when no sub-seed reaches it.
    """
    cfg = scenario.scene
    lo, hi = visible if visible is not None else cfg.visible_fraction
    if not 0.0 < lo <= hi <= 1.0:
        raise InputError(f"visible fraction range must satisfy 0 < lo <= hi <= 1, got {lo}..{hi}")
    goal, tol = 0.5 * (lo + hi), cfg.tolerance
    best = None
    for subseed in range(cfg.max_subseeds):
        comp = _compose(scenario, seed, subseed, target)
        spec = SceneSpec(seed=seed, target=comp.target.name, subseed=subseed)
        placed0 = _place(comp, scenario, None)
        station = build_station(scenario, SceneSpec(seed, comp.target.name, placed0),
                                arm_position_source=True)
        d_lo, d_hi, d = 0.0, 1.0, (None if goal >= 1.0 - tol else 0.5)
        for attempt in range(1, cfg.max_attempts + 1):
            context, settled = _settle(station, _place(comp, scenario, d), cfg.settle_seconds)
            frac, seen, alone = visible_fraction(station, context, comp.target.name)
            ok_pose = _on_table(settled, scenario) and alone > 200
            end_clear = d is None or _free_end_visible(station, context, comp, settled[0])
            log.debug("seed %d sub %d attempt %d d=%s visible=%.3f", seed, subseed, attempt,
                      d, frac)
            if ok_pose and end_clear and lo - tol <= frac <= hi + tol:
                spec.objects, spec.visible_fraction = settled, frac
                spec.target_pixels, spec.target_pixels_alone = seen, alone
                spec.attempts = attempt
                spec.occluders = [] if d is None else [o.name for o in comp.occluders]
                return spec
            if ok_pose and end_clear and (best is None or abs(frac - goal) < abs(best - goal)):
                best = frac
            if d is None or (d < 0.1 and frac > 0.99):
                break  # nothing to search / occluders slide off even when centred
            if not end_clear:  # the occluder reaches the far end: move it out
                d_lo = d
            elif not ok_pose or frac > hi:  # too visible (or slid off): cover more
                d_hi = d
            else:
                d_lo = d
            d = 0.5 * (d_lo + d_hi)
            if d_hi - d_lo < 0.01:
                break
        log.warning("scene seed %d: sub-seed %d could not reach visible fraction %.2f-%.2f "
                    "with a free end (closest %.2f); retrying with sub-seed %d", seed, subseed,
                    lo, hi, best if best is not None else float("nan"), subseed + 1)
    raise RuntimeError(f"scene seed {seed}: no composition reached visible fraction "
                       f"{lo:.2f}-{hi:.2f} within {tol} after {cfg.max_subseeds} sub-seeds")
