"""Judging clear-the-table attempts from the simulator (the judge may read the truth).

An attempt succeeds when exactly one object that was not in the bin before is in it after
(resting on the bin's floor or on what lies in it already, above the rim when it is full),
and no other object was lifted. ``collateral`` lists what else the attempt did: objects
moved, lifted, or carried into the bin beside the one picked. An object is off the table
once it is in the bin or has fallen below the table top; the table is clear when every
object is off it. An object left on the table in a pose no top-down grasp can hold
(``ungraspable_at_rest``: the cracker box lying flat is wider than the WSG opens) is counted
per round, so that what was left can be told from what could not be taken.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from pydrake.math import RigidTransform

from planning.cell_model import BinBox
from station.sim.catalog import get_object
from station.truth.oracle import top_down_graspable
from station.truth.outcome import DISTURB_M, LIFT_M

FALLEN_Z = -0.05  # m: an object below this (the table top is z = 0) fell off the table
PILED_ABOVE_RIM = 0.15  # m: an object this far above the bin's rim, within its walls, rests
# on what is already in the bin (the arm's home pose is far from the bin: nothing held there)


def ungraspable_at_rest(poses: Mapping[str, RigidTransform]) -> list[str]:
    """Those of ``poses`` (object name -> pose) that no top-down grasp can hold in the pose
    they rest in, sorted."""
    return sorted(n for n, X in poses.items() if not top_down_graspable(get_object(n), X))


def object_poses(station, plant_context) -> dict[str, RigidTransform]:
    """World poses of the station's scene objects in ``plant_context``."""
    return {n: station.object_pose(plant_context, n) for n in station.objects}


def object_positions(station, plant_context) -> dict[str, np.ndarray]:
    """World positions of the station's scene objects in ``plant_context``."""
    return positions_of(object_poses(station, plant_context))


def positions_of(poses: Mapping[str, RigidTransform]) -> dict[str, np.ndarray]:
    """The translations of ``poses`` (object name -> pose)."""
    return {n: np.asarray(X.translation()) for n, X in poses.items()}


def in_bin(positions: Mapping[str, np.ndarray], box: BinBox) -> list[str]:
    """The objects (sorted) whose positions lie in the bin, those piled on its contents above
    the rim included (up to ``PILED_ABOVE_RIM``)."""
    return sorted(n for n, p in positions.items() if box.contains(p, PILED_ABOVE_RIM))


def on_table(positions: Mapping[str, np.ndarray], box: BinBox) -> list[str]:
    """The objects (sorted) neither in the bin nor fallen off the table."""
    binned = set(in_bin(positions, box))
    return sorted(n for n, p in positions.items() if n not in binned and p[2] > FALLEN_Z)


def judge_attempt(start: Mapping[str, np.ndarray], final: Mapping[str, np.ndarray],
                  box: BinBox) -> dict:
    """``{success, picked, collateral, reason}`` of one attempt from the object positions
    before (``start``) and after (``final``) it; ``picked`` is the one new object in the bin
    (None unless exactly one went in)."""
    before = set(in_bin(start, box))
    new = [n for n in in_bin(final, box) if n not in before]
    rest = [n for n in final if n not in before and n not in new]
    lifted = sorted(n for n in rest if final[n][2] - start[n][2] > LIFT_M)
    moved = sorted(n for n in rest
                   if float(np.linalg.norm(final[n] - start[n])) > DISTURB_M)
    fallen = sorted(n for n in rest if final[n][2] <= FALLEN_Z < start[n][2])
    picked = new[0] if len(new) == 1 else None
    success = picked is not None and not lifted
    reason = None
    if not new:
        reason = "nothing went into the bin"
    elif len(new) > 1:
        reason = "collateral: " + ", ".join(new) + " went into the bin together"
    elif lifted:
        reason = "collateral: " + ", ".join(f"{n} lifted" for n in lifted)
    extra = [n for n in new if n != picked]
    return {"success": success, "picked": picked, "reason": reason,
            "collateral": {"moved": moved, "lifted": lifted, "in_bin": sorted(extra),
                           "fallen": fallen}}
