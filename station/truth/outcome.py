"""Judging a pick from the final simulation state (the judge may read the simulator's truth).

Strict success: the target is inside the bin (the bin model's inner box) and no other object is
in the bin or was lifted with it. ``collateral`` lists what else the pick did: objects moved,
lifted, or carried into the bin.
"""

from __future__ import annotations

import numpy as np

from planning.cell_model import bin_box
from station.sim.scene_spec import SceneSpec

DISTURB_M = 0.02  # an object moved more than this counts as moved
LIFT_M = 0.03  # ... and one raised more than this as lifted


def pick_outcome(station, station_system, context, scene: SceneSpec) -> dict:
    """Final target / other objects' state in ``context`` (the episode diagram's root)."""
    plant = station.plant
    plant_ctx = plant.GetMyContextFromRoot(context)
    box = bin_box(plant, station.scene_graph, plant_ctx)
    start = {o.name: np.asarray(o.position) for o in scene.objects}
    final = {n: station.object_pose(plant_ctx, n).translation() for n in station.objects}
    others = [n for n in station.objects if n != scene.target]
    moved = {n: float(np.linalg.norm(final[n] - start[n])) for n in others}
    in_bin = [n for n in others if box.contains(final[n])]
    lifted = [n for n in others if n not in in_bin and final[n][2] - start[n][2] > LIFT_M]
    collateral = {"moved": sorted(n for n, d in moved.items() if d > DISTURB_M),
                  "lifted": sorted(lifted), "in_bin": sorted(in_bin)}
    target_in_bin = box.contains(final[scene.target])
    reason = None
    if not target_in_bin:
        reason = "target_not_in_bin"
    elif in_bin or lifted:
        reason = "collateral: " + ", ".join(
            [f"{n} in the bin" for n in in_bin] + [f"{n} lifted" for n in lifted])
    return {"in_bin": target_in_bin, "strict_success": target_in_bin and not (in_bin or lifted),
            "target_final": final[scene.target].tolist(),
            "occluder_disturbed": bool(collateral["moved"]),
            "occluder_lifted": bool(in_bin or lifted), "lifted": sorted(in_bin + lifted),
            "moved_m": moved, "collateral": collateral, "reason": reason}
