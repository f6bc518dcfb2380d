"""The ``pile`` and ``packed`` families: a target anywhere in the workspace at any yaw.

``pile``: 4-8 other objects dropped from a few centimetres over the target's area, tilted
at random, and settled; 1-4 of them fall on the target at an offset ``d`` from its centre
(searched by the generator: 0 = centred on it, 1 = just overlapping its edge), one or two
more drop on its edge and tip against it, the rest land beside it. ``packed``: the objects
stand or lie side by side, touching, in rows across the target's long axis (nothing rests
on the target; its visibility is what the neighbours leave). Both draw the distractors from
the target's look-alike (same texture family), then its category, then the rest. No free
end is required.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from station.scenes.geometry import (
    footprint_radius,
    half_extent_along,
    long_axis_direction,
    resting,
    yawed,
)
from station.sim.catalog import ObjectInfo, get_object, lookalikes
from station.sim.object_sets import scenario_objects
from station.sim.scenario import Scenario
from station.sim.scene_spec import PlacedObject

TARGET_SPREAD = 0.15  # m: the target lies within this of the workspace centre (x and y)
ON_OVERLAP = 0.01  # m: an object "on" the target overlaps its edge at least this much at d = 1
MAX_TILT = 0.35  # rad: dropped objects start tilted up to this about x and y
DROP = (0.01, 0.05)  # m: drop height range above the surface below
AROUND_GAP = 0.015  # m: objects around the target land within this of its side
LEAN_OVERLAP = (0.02, 0.04)  # m: how far a leaning object's footprint overlaps the target
PACK_GAP = 0.0005  # m between neighbours in ``packed`` (they touch once settled)
ROW_LENGTH = 4  # objects per packed row
BLOCK_SPREAD = 0.1  # m: a packed block's centre lies within this of the workspace centre


@dataclass
class Drop:
    """One object to drop: where (xy for "around", heading for "on"), how turned and high."""

    info: ObjectInfo
    yaw: float
    roll: float
    pitch: float
    lift: float
    xy: np.ndarray  # its spot around the target (also used when nothing may cover)
    heading: float = 0.0  # direction of its offset from the target centre when "on" it
    lean_xy: np.ndarray | None = None  # where it drops to lean against the target, if it does


@dataclass
class PileComposition:
    target: ObjectInfo
    target_xy: np.ndarray
    target_yaw: float
    on: list[Drop] = field(default_factory=list)
    around: list[Drop] = field(default_factory=list)
    packed: list[PlacedObject] = field(default_factory=list)


def choose_distractors(rng: np.random.Generator, names: list[str], target: str,
                       n: int) -> list[str]:
    """``n`` others: the target's look-alike first, then one or two of its category, then
    any (each group in seeded random order)."""
    others = [x for x in names if x != target]
    twins = lookalikes(target, others)
    category = get_object(target).category
    same = [x for x in others if x not in twins and get_object(x).category == category]
    ordered = twins[:1] + [str(x) for x in rng.permutation(same)][: int(rng.integers(1, 3))]
    ordered += [str(x) for x in rng.permutation([x for x in others if x not in ordered])]
    return ordered[:n]


def _draw_target(rng: np.random.Generator, scenario: Scenario, target: str | None,
                 names: list[str]) -> tuple[ObjectInfo, np.ndarray, float]:
    cfg = scenario.scene
    info = get_object(target or cfg.target or str(rng.choice(sorted(cfg.targets) or names)))
    xy = np.asarray(cfg.workspace_center, float) + rng.uniform(-TARGET_SPREAD, TARGET_SPREAD, 2)
    return info, xy, float(rng.uniform(-math.pi, math.pi))


def _names(scenario: Scenario) -> list[str]:
    names = sorted(scenario.scene.objects or scenario_objects(scenario).names)
    for name in names:
        get_object(name)
    return names


def _count(rng: np.random.Generator, scenario: Scenario, available: int) -> int:
    """Number of other objects: the scenario's range clipped to 4..8 and to what exists."""
    lo = max(4, scenario.scene.min_objects - 1)
    hi = max(lo, min(8, scenario.scene.max_objects - 1))
    return max(1, min(int(rng.integers(lo, hi + 1)), available))


def _tilted(info: ObjectInfo, drop: Drop) -> RotationMatrix:
    return yawed(info, drop.yaw, drop.roll, drop.pitch)


def _height(R: RotationMatrix, info: ObjectInfo) -> float:
    """Half the vertical extent of the rotated primitive."""
    return 0.5 * float(np.sum(np.abs(R.matrix()[2, :]) * info.extents()))


class Pile:
    """Composition and placement of the ``pile`` family."""

    name = "pile"
    searchable = True
    settle_to_rest = True  # dropped objects tumble: settle at the station's step until at rest
    fresh_when_far = True  # a first settle far too visible: try the next composition
    min_cover = 0.03  # with objects dropped on it, at least this much of the target is hidden

    def compose(self, scenario: Scenario, seed: int, subseed: int,
                target: str | None) -> PileComposition:
        rng = np.random.default_rng([seed, subseed, 1])
        names = _names(scenario)
        info, xy, yaw = _draw_target(rng, scenario, target, names)
        others = choose_distractors(rng, names, info.name,
                                    _count(rng, scenario, len(names) - 1))
        drops = [self._drop(rng, get_object(n)) for n in others]
        n_on = int(rng.integers(1, min(4, len(drops)) + 1))
        on_index = set(rng.choice(len(drops), size=n_on, replace=False).tolist())
        taken = [(xy, footprint_radius(info))]
        for drop in drops:
            drop.xy = _spot_around(rng, info, xy, yaw, drop.info, drop.yaw, taken)
        leaning = [i for i in range(len(drops))
                   if i not in on_index and drops[i].info.shape == "box"][:int(rng.integers(1, 3))]
        for i in leaning:  # overlap the target's side so that it falls against it
            drops[i].roll = drops[i].pitch = 0.0
            heading = math.atan2(*(drops[i].xy - xy)[::-1])
            reach = (half_extent_along(info, yaw, heading)
                     + half_extent_along(drops[i].info, drops[i].yaw, heading)
                     - float(rng.uniform(*LEAN_OVERLAP)))
            drops[i].lean_xy = xy + reach * _unit(heading)
        return PileComposition(info, xy, yaw,
                               on=[d for i, d in enumerate(drops) if i in on_index],
                               around=[d for i, d in enumerate(drops) if i not in on_index])

    @staticmethod
    def _drop(rng: np.random.Generator, info: ObjectInfo) -> Drop:
        return Drop(info, float(rng.uniform(-math.pi, math.pi)),
                    float(rng.uniform(-MAX_TILT, MAX_TILT)),
                    float(rng.uniform(-MAX_TILT, MAX_TILT)), float(rng.uniform(*DROP)),
                    np.zeros(2), float(rng.uniform(-math.pi, math.pi)))

    def place(self, comp: PileComposition, scenario: Scenario,
              d: float | None) -> list[PlacedObject]:
        """Initial poses; ``d`` None = nothing on the target (every object lands around it)."""
        t = comp.target
        placed = [resting(t, comp.target_xy, comp.target_yaw)]
        z_top = 2.0 * t.resting_height()
        around = comp.around + (comp.on if d is None else [])
        for drop in around:
            R = _tilted(drop.info, drop)
            half = _height(R, drop.info)
            if d is not None and drop.lean_xy is not None:  # on the target's edge, tipping
                xy, z = drop.lean_xy, 2.0 * t.resting_height() + half + drop.lift
            else:
                xy, z = drop.xy, half + drop.lift
            placed.append(PlacedObject.from_pose(drop.info.name, RigidTransform(R, [*xy, z])))
        if d is None:
            return placed
        for drop in comp.on:
            R = _tilted(drop.info, drop)
            reach = (half_extent_along(t, comp.target_yaw, drop.heading)
                     + half_extent_along(drop.info, drop.yaw, drop.heading) - ON_OVERLAP)
            xy = comp.target_xy + d * reach * np.array([math.cos(drop.heading),
                                                        math.sin(drop.heading)])
            half = _height(R, drop.info)
            z = z_top + half + drop.lift
            z_top = z + half
            placed.append(PlacedObject.from_pose(drop.info.name, RigidTransform(R, [*xy, z])))
        return placed

    def occluders(self, comp: PileComposition, d: float | None) -> list[str]:
        return [] if d is None else [drop.info.name for drop in comp.on]

    def check(self, rig, comp, settled, label, d) -> str | None:
        return None


def _spot_around(rng: np.random.Generator, target: ObjectInfo, center: np.ndarray,
                 target_yaw: float, info: ObjectInfo, yaw: float, taken: list) -> np.ndarray:
    """A landing spot against the target (touching it, or up to ``AROUND_GAP`` away) that
    overlaps no spot already taken (``taken`` is extended); the least crowded of the tries
    when none is free."""
    radius = footprint_radius(info)
    best, best_clear = center, -math.inf
    for _ in range(100):
        heading = rng.uniform(-math.pi, math.pi)
        dist = (half_extent_along(target, target_yaw, heading)
                + half_extent_along(info, yaw, heading) + rng.uniform(-0.01, AROUND_GAP))
        xy = center + dist * _unit(heading)
        clear = min(np.linalg.norm(xy - c) - 0.8 * (r + radius) for c, r in taken[1:]) \
            if len(taken) > 1 else 1.0
        if clear > best_clear:
            best, best_clear = xy, clear
        if clear > 0:
            break
    taken.append((best, radius))
    return best


class Packed:
    """Composition and placement of the ``packed`` family (rows of touching objects)."""

    name = "packed"
    searchable = False  # nothing is put on the target: there is no cover to search
    settle_to_rest = True
    fresh_when_far = False
    min_cover = 0.0

    def compose(self, scenario: Scenario, seed: int, subseed: int,
                target: str | None) -> PileComposition:
        rng = np.random.default_rng([seed, subseed, 2])
        names = _names(scenario)
        info, xy, yaw = _draw_target(rng, scenario, target, names)
        others = choose_distractors(rng, names, info.name,
                                    _count(rng, scenario, len(names) - 1))
        order = [str(n) for n in rng.permutation(others)]
        slot = int(rng.integers(0, min(ROW_LENGTH, len(order) + 1)))
        order.insert(slot, info.name)
        long_axis = long_axis_direction(info, yaw)
        across = long_axis + 0.5 * math.pi
        rows = [order[i:i + ROW_LENGTH] for i in range(0, len(order), ROW_LENGTH)]
        poses: dict[str, tuple[np.ndarray, RotationMatrix]] = {}
        row_offset = 0.0
        for r, row in enumerate(rows):
            turns = {n: (yaw if n == info.name else yaw + float(rng.uniform(-0.03, 0.03)))
                     for n in row}
            stand = {n: n != info.name and rng.random() < 0.3 for n in row}
            widths = [2 * _half_along(get_object(n), turns[n], stand[n], across) for n in row]
            depth = max(2 * _half_along(get_object(n), turns[n], stand[n], long_axis)
                        for n in row)
            if r > 0:
                row_offset += 0.5 * depth + PACK_GAP
            start = -sum(widths[:row.index(info.name)]) - 0.5 * widths[row.index(info.name)] \
                if info.name in row else -0.5 * sum(widths)
            cursor = start
            for n, w in zip(row, widths, strict=True):
                centre = cursor + 0.5 * w
                cursor += w + PACK_GAP
                jitter = 0.0 if n == info.name else float(rng.uniform(-0.015, 0.015))
                p = xy + centre * _unit(across) + (row_offset + jitter) * _unit(long_axis)
                poses[n] = (p, _packed_rotation(get_object(n), turns[n], stand[n]))
            row_offset += 0.5 * depth
        # keep the block in the camera's view: its centre at most BLOCK_SPREAD off centre
        centroid = np.mean([p for p, _ in poses.values()], axis=0)
        center = np.asarray(scenario.scene.workspace_center, float)
        shift = np.clip(centroid, center - BLOCK_SPREAD, center + BLOCK_SPREAD) - centroid
        placed = []
        for n in [info.name] + others:
            p, R = poses[n]
            lift = _height(R, get_object(n)) + 1e-3
            placed.append(PlacedObject.from_pose(n, RigidTransform(R, [*(p + shift), lift])))
        return PileComposition(info, xy + shift, yaw, packed=placed)

    def place(self, comp: PileComposition, scenario: Scenario,
              d: float | None) -> list[PlacedObject]:
        return list(comp.packed)

    def occluders(self, comp: PileComposition, d: float | None) -> list[str]:
        return []

    def check(self, rig, comp, settled, label, d) -> str | None:
        return None


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _packed_rotation(info: ObjectInfo, yaw: float, stand: bool) -> RotationMatrix:
    """Resting pose at ``yaw``; ``stand`` turns a box onto its long side (90 deg about its
    long axis)."""
    if not stand or info.shape != "box":
        return yawed(info, yaw)
    return RotationMatrix(RollPitchYaw(0, 0, yaw)) @ RotationMatrix.MakeXRotation(
        0.5 * math.pi) @ RotationMatrix(info.resting_rotation())


def _half_along(info: ObjectInfo, yaw: float, stand: bool, direction: float) -> float:
    R = _packed_rotation(info, yaw, stand).matrix()
    u = np.array([math.cos(direction), math.sin(direction), 0.0])
    return 0.5 * float(np.sum(np.abs(R.T @ u) * info.extents()))
