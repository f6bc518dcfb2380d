"""The ``lean`` family (the original scenes): one occluder resting on or leaning against one
end of an elongated target near the workspace centre, the other end left free.

The occluder comes from one end of the target's long axis, lying roughly along it, at an
offset ``d`` (searched by the generator): 0 = centred on the target, 1 = just overlapping its
end (leaning on it from the table). The far end (``FREE_END`` of the length) must stay
visible, so a part is left to grasp. Distractors are scattered around.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from station.scenes.geometry import (
    footprint_radius,
    half_extent_along,
    has_free_end,
    horizontal_axes,
    long_axis_direction,
    resting,
    scatter,
    yawed,
)
from station.sim.catalog import ObjectInfo, base_objects, get_object
from station.sim.object_sets import scenario_objects
from station.sim.scenario import Scenario
from station.sim.scene_spec import PlacedObject

OCCLUDER_YAW_SPREAD = 0.35  # rad: occluders lie within this of the target's long axis
END_OVERLAP = 0.01  # m: the least an occluder overlaps the target's end
FREE_END = 0.4  # this fraction of the target's length at its far end must stay visible


def never_drawn(scenario: Scenario) -> list[str]:
    """The scenario's ``scene.targets`` that a ``lean`` scene never makes its target: an
    object whose resting footprint is too near square (or an upright can) has no free end to
    leave uncovered, and ``compose`` draws one of the others in its place."""
    pool = sorted(scenario.scene.targets)
    scenario_objects(scenario)  # (loads the set's catalog entries)
    free = _with_free_end(pool)
    return [n for n in pool if n not in free] if free else []


def _with_free_end(names: list[str]) -> list[str]:
    """Those of ``names`` a ``lean`` scene can make its target (``has_free_end``)."""
    return [n for n in names if has_free_end(get_object(n))]


@dataclass
class LeanComposition:
    target: ObjectInfo
    occluders: list[ObjectInfo]
    distractors: list[ObjectInfo]
    target_xy: np.ndarray
    target_yaw: float
    occluder_dirs: list[float]
    occluder_yaws: list[float]
    distractor_seed: int


class Lean:
    """Composition, placement and the free-end check of the ``lean`` family."""

    name = "lean"
    settle_to_rest = False  # placed at rest: settle_seconds at the rig's 0.01 s step
    fresh_when_far = False
    searchable = True
    min_cover = 0.0  # (an occluder that slid off is judged by the visible range alone)

    def compose(self, scenario: Scenario, seed: int, subseed: int,
                target: str | None) -> LeanComposition:
        cfg = scenario.scene
        rng = np.random.default_rng([seed, subseed])
        names = sorted(cfg.objects or base_objects(list(scenario_objects(scenario).names)))
        for name in names:
            get_object(name)
        pool = sorted(cfg.targets) or names
        target_name = target or cfg.target or str(rng.choice(pool))
        free = _with_free_end(pool)
        if not (target or cfg.target) and not has_free_end(get_object(target_name)) and free:
            target_name = str(rng.choice(free))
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
        long_axis = long_axis_direction(target_info, target_yaw)
        first_dir = long_axis + (math.pi if rng.random() < 0.5 else 0.0)
        dirs = [first_dir + float(rng.uniform(-0.15, 0.15)) for _ in range(n_occ)]
        center = np.asarray(cfg.workspace_center, dtype=float)
        return LeanComposition(
            target=target_info,
            occluders=[get_object(n) for n in chosen[:n_occ]],
            distractors=[get_object(n) for n in chosen[n_occ:]],
            target_xy=center + rng.uniform(-0.03, 0.03, size=2),
            target_yaw=target_yaw,
            occluder_dirs=dirs,
            occluder_yaws=[long_axis + OCCLUDER_YAW_SPREAD * float(rng.uniform(-1.0, 1.0))
                           for _ in range(n_occ)],
            distractor_seed=int(rng.integers(2**31)))

    def place(self, comp: LeanComposition, scenario: Scenario,
              d: float | None) -> list[PlacedObject]:
        """Initial (pre-settle) poses; ``d`` None = no occlusion (occluders scattered)."""
        t = comp.target
        placed = [resting(t, comp.target_xy, comp.target_yaw)]
        taken = [(comp.target_xy, footprint_radius(t))]
        z_top = 2.0 * t.resting_height()
        for occ, direction, yaw in zip(comp.occluders, comp.occluder_dirs, comp.occluder_yaws,
                                       strict=True):
            if d is None:
                continue
            reach = (half_extent_along(t, comp.target_yaw, direction)
                     + half_extent_along(occ, yaw, direction) - END_OVERLAP)
            xy = comp.target_xy + d * reach * np.array([math.cos(direction),
                                                        math.sin(direction)])
            z = z_top + occ.resting_height() + 0.004
            z_top = z + occ.resting_height()
            placed.append(PlacedObject.from_pose(occ.name, RigidTransform(yawed(occ, yaw),
                                                                          [*xy, z])))
            taken.append((xy, footprint_radius(occ)))
        free = comp.distractors + (comp.occluders if d is None else [])
        return placed + scatter(free, taken, scenario, comp.distractor_seed)

    def occluders(self, comp: LeanComposition, d: float | None) -> list[str]:
        return [] if d is None else [o.name for o in comp.occluders]

    def impossible(self, comp: LeanComposition, partly_hidden: bool) -> str | None:
        """Why this composition can never pass (None: it may): an upright cylinder has no
        end to keep free while an occluder rests on it."""
        R = comp.target.resting_rotation()
        if partly_hidden and comp.target.shape == "cylinder" and abs(R[2, 2]) > 0.5:
            return (f"lean keeps one end of the target free, and {comp.target.name} (an upright "
                    "cylinder) has none")
        return None

    def check(self, rig, comp: LeanComposition, settled: list[PlacedObject],
              label: np.ndarray, d: float | None) -> str | None:
        """None when the target's far end is free, else why not."""
        if d is None or _free_end_visible(rig, comp, settled[0], label):
            return None
        return "the occluder covers the target's free end"


def _free_end_visible(rig, comp: LeanComposition, target: PlacedObject, label: np.ndarray,
                      min_visible: float = 0.9) -> bool:
    """Whether the target's end away from the occluder (its last ``FREE_END`` of length,
    top face) is at least ``min_visible`` visible in the label image: a part to grasp."""
    import cv2

    from perception.labeler import project

    X = target.pose()
    R, ext = X.rotation().matrix(), comp.target.extents()
    horizontal = horizontal_axes(comp.target, R)
    axis = max(horizontal, key=lambda i: ext[i])
    across = min(horizontal, key=lambda i: ext[i])
    away = -np.array([math.cos(comp.occluder_dirs[0]), math.sin(comp.occluder_dirs[0]), 0.0])
    u = R[:, axis] * (1.0 if R[:, axis] @ away > 0 else -1.0)
    v = R[:, across]
    top = X.translation() + [0.0, 0.0, 0.5 * float(np.sum(np.abs(R[2, :]) * ext))]
    a0, a1, b = 0.5 * ext[axis] * (1 - 2 * FREE_END), 0.5 * ext[axis] - 0.003, 0.4 * ext[across]
    corners = np.array([top + s * u + t * v for s, t in ((a0, -b), (a1, -b), (a1, b), (a0, b))])
    mask = np.zeros(label.shape, np.uint8)
    K, X_WC = rig.intrinsics(), rig.camera_pose().GetAsMatrix4()
    cv2.fillConvexPoly(mask, np.round(project(corners, K, X_WC)).astype(np.int32), 1)
    pixels = label[mask.astype(bool)]
    return pixels.size > 0 and float(np.mean(pixels == rig.object_label(comp.target.name))) \
        >= min_visible
