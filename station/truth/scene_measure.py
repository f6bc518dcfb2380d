"""What a settled scene offers: objects touching the target, and whether the oracle has a
collision-free top-down grasp on it at all (``graspable``).

A grasp counts as collision-free when it survives the oracle's label-image checks
(``station.truth.oracle.oracle_candidates``) and, in the rendered point cloud, nothing stands in
either finger's column below the palm down to the fingertips, nor under the palm.
"""

from __future__ import annotations

import numpy as np

from perception.grasp3d import FINGERTIP_BELOW
from perception.gripper_model import default_gripper
from perception.scene_cloud import depth_to_points
from station.scenes.rig import SceneRig
from station.sim.catalog import get_object
from station.sim.scene_spec import PlacedObject
from station.truth.oracle import oracle_candidates, pixel_heights, pregrasp_opening

CLEARANCE = 0.002  # m: a point this far above the fingertips' lowest reach collides
NEAR = 0.25  # m: only points within this of the target (horizontally) are checked
TOUCH_DISTANCE = 0.002  # m: objects this close to the target count as touching it
VIEW_MARGIN_PX = 30  # an object's centre must project at least this far inside the image


def out_of_view(rig: SceneRig, settled: list[PlacedObject],
                margin_px: int = VIEW_MARGIN_PX) -> list[str]:
    """Those of ``settled`` whose centre projects outside the camera image shrunk by
    ``margin_px`` (or lies behind the camera): objects no camera-only method can see."""
    from perception.labeler import project

    intrinsics = rig.camera.default_color_render_camera().core().intrinsics()
    X_WC = rig.camera_pose().GetAsMatrix4()
    p_W = np.array([o.position for o in settled], dtype=float)
    in_front = (p_W - X_WC[:3, 3]) @ X_WC[:3, 2] > 0.0
    uv = project(p_W, intrinsics.intrinsic_matrix(), X_WC)
    inside = in_front & np.all((uv >= margin_px) & (uv <= np.array(
        [intrinsics.width(), intrinsics.height()]) - margin_px), axis=1)
    return sorted(o.name for o, ok in zip(settled, inside, strict=True) if not ok)


def touching(rig: SceneRig, context, target: str, names: list[str]) -> list[str]:
    """Those of ``names`` whose collision geometry lies within ``TOUCH_DISTANCE`` of the
    target's (in contact, or resting against it), sorted. An object may have several
    collision geometries (a compound, point-contact spheres): the closest pair counts."""
    plant = rig.plant
    query = plant.get_geometry_query_input_port().Eval(plant.GetMyContextFromRoot(context))
    target_ids = plant.GetCollisionGeometriesForBody(rig.object_body(target))
    out = []
    for name in names:
        if name == target:
            continue
        other_ids = plant.GetCollisionGeometriesForBody(rig.object_body(name))
        if min(query.ComputeSignedDistancePairClosestPoints(a, b).distance
               for a in target_ids for b in other_ids) < TOUCH_DISTANCE:
            out.append(name)
    return sorted(out)


def _clear(X_WG: np.ndarray, width: float, points: np.ndarray) -> bool:
    """Whether no point lies in either finger's column (from the palm down to the tips)
    or under the palm, for a vertical approach with the pregrasp opening."""
    g = default_gripper()
    local = (points - X_WG[:3, 3]) @ X_WG[:3, :3]  # grasp frame: x closing, y approach
    x, down, across = local[:, 0], local[:, 1], local[:, 2]
    tip = g.fingertip_below - CLEARANCE
    half_open = 0.5 * pregrasp_opening(width)
    in_finger = ((np.abs(x) > half_open) & (np.abs(x) < half_open + g.finger_thickness)
                 & (np.abs(across) < 0.5 * g.finger_width) & (down < tip))
    under_palm = ((np.abs(x) < 0.5 * g.palm_size[0]) & (np.abs(across) < 0.5 * g.palm_size[2])
                  & (down < -g.palm_depth + CLEARANCE))
    return not bool(np.any(in_finger) or np.any(under_palm))


def clear_grasps(rig: SceneRig, context, settled: list[PlacedObject], target: str,
                 label: np.ndarray) -> int:
    """How many of the oracle's top-down grasps on ``target`` are collision-free."""
    K, X_WC = rig.intrinsics(), rig.camera_pose().GetAsMatrix4()
    X_WO = next(o for o in settled if o.name == target).pose()
    obstacles = [rig.object_label(o.name) for o in settled if o.name != target]
    depth = rig.depth(context)
    candidates = oracle_candidates(get_object(target), X_WO, label, rig.object_label(target),
                                   obstacles, K, X_WC, fingertip_below=FINGERTIP_BELOW,
                                   heights=pixel_heights(depth, K, X_WC))
    if not candidates:
        return 0
    points = depth_to_points(depth, K, X_WC)[0]
    near = np.linalg.norm(points[:, :2] - X_WO.translation()[:2], axis=1) < NEAR
    points = points[near & (points[:, 2] > 1e-3)]
    return sum(_clear(np.asarray(c.X_WG), c.width, points) for c in candidates)
