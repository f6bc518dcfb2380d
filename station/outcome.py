"""Judging a pick from the final simulation state: target in the bin, occluders disturbed."""

from __future__ import annotations

import numpy as np

from station.scene_spec import SceneSpec

BIN_CENTER = np.array([0.10, -0.60])
BIN_HALF = np.array([0.175, 0.225])
BIN_TOP = 0.13
DISTURB_M = 0.02  # an occluder moved more than this counts as disturbed
LIFT_M = 0.03  # ... and one raised more than this (or carried to the bin) as lifted


def in_bin(position: np.ndarray) -> bool:
    """Whether a point lies inside the bin's walls, below their top."""
    return bool(np.all(np.abs(position[:2] - BIN_CENTER) < BIN_HALF) and position[2] < BIN_TOP)


def pick_outcome(station, station_system, context, scene: SceneSpec) -> dict:
    """Final target/occluder state in ``context`` (the episode diagram's root context)."""
    plant = station.plant
    plant_ctx = plant.GetMyContextFromRoot(context)
    start = {o.name: np.asarray(o.position) for o in scene.objects}
    final = {n: plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(n)).translation()
             for n in station.objects}
    others = [n for n in station.objects if n != scene.target]
    moved = {n: float(np.linalg.norm(final[n] - start[n])) for n in others}
    lifted = [n for n in others
              if in_bin(final[n]) or final[n][2] - start[n][2] > LIFT_M]
    target_in_bin = in_bin(final[scene.target])
    reason = None
    if not target_in_bin:
        reason = "target_not_in_bin"
    return {"in_bin": target_in_bin, "target_final": final[scene.target].tolist(),
            "occluder_disturbed": any(d > DISTURB_M for d in moved.values()),
            "occluder_lifted": bool(lifted), "lifted": lifted, "moved_m": moved,
            "reason": reason}
