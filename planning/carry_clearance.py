"""Room for a carried object that pivots in the pads and hangs below the closing axis.

Two pads hold an object by friction about one axis, the closing axis: an object grasped
away from its centre of mass turns about that axis as it is lifted (with a weak grip, on
purpose: what leaned on it slides off) and is carried hanging, its far end lower than it
was on the table. A place path checked with the object as it was grasped then carries the
hanging end into the bin's wall, which knocks it out of the hand (the YCB sugar box held at
one end: "the object slid out during PLACE").

``hanging_pose`` is the object turned about the closing axis until its centre lies straight
below the axis. A sensed scene sees only the target's visible part; its ``whole_target``
adds the hidden part from the matched template's outline (``SceneCloud.footprint``), whose
centre is what hangs below the axis and whose far end is what swings low.

``raised_carry`` checks the place path with the object hanging as well; when that collides
it goes up first, straight above the lift pose, and carries the object higher, trying each
of ``PlannerConfig.carry_raises`` in turn. Over the bin it comes down again to the plan's
place pose (a separate ``descent``, so that the cycle checks the grip over the bin before
it: coming down, the hanging object may touch the floor and leave the hand, into the bin),
and the object is released from the usual height (released from the raised height, a long
box bounced out of the bin); when that descent is not clear it releases from the raised
pose. When no raise is clear (or reachable) the plan is kept as it was:
the object may not pivot at all.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial

from planning.planning_scene import PlanningScene
from planning.trajectory import joint_trajectory, sample_configurations

MIN_LEVER = 0.01  # m: an object's centre this near the closing axis does not swing far
SWING = 0.03  # m: the hanging object is checked this much lower (it swings out and lags as
#               the arm turns to the bin; a planned clearance of 1 cm hit the wall)


def hanging_pose(X_GO: RigidTransform, R_WG: RotationMatrix,
                 drop: float = SWING) -> RigidTransform | None:
    """X_GO turned about the closing axis (G.x) so that the object's origin lies below it
    (world -z as seen in G at orientation ``R_WG``) and moved ``drop`` further down, or None
    when the origin is within ``MIN_LEVER`` of the axis or the axis is vertical."""
    down = R_WG.inverse().multiply(np.array([0.0, 0.0, -1.0]))
    p = X_GO.translation()
    lever = math.hypot(p[1], p[2])
    if lever < MIN_LEVER or math.hypot(down[1], down[2]) < 0.5:
        return None
    turn = math.atan2(down[2], down[1]) - math.atan2(p[2], p[1])
    return RigidTransform(drop * down) @ RigidTransform(RotationMatrix.MakeXRotation(turn)) @ X_GO


def path_clear(scene: PlanningScene, traj: PiecewisePolynomial, carried: list[tuple],
               spacing: float, allowed_depth: float) -> bool:
    """Whether ``traj`` (kind ``carry``) is free of collisions carrying each of ``carried``
    (pairs of X_GO and the scene's carried points, None for its own model)."""
    samples = sample_configurations(traj, spacing)
    return all(scene.first_collision("carry", samples, X_GO, allowed_depth, model) is None
               for X_GO, model in carried)


def raised_carry(scene: PlanningScene, poses, q: dict, place: PiecewisePolynomial,
                 X_GO: RigidTransform, v: np.ndarray, a: np.ndarray, config,
                 solve_stage: Callable
                 ) -> tuple[PiecewisePolynomial, PiecewisePolynomial | None, np.ndarray,
                            float] | None:
    """(carry to the raised pose over the bin, the descent from there to the place pose or
    None when it releases from the raised pose, arm joints at the release, raise in m) that
    carries ``X_GO`` hanging clear of the cell, or None when ``place`` already does (or no
    raise helps).

    ``poses``: the plan's ``GraspPoses``; ``q``: its stage joints; ``v``, ``a``: the arm's
    velocity and acceleration limits; ``solve_stage``: the planner's per-stage IK,
    ``(scene, stage, X_WG, seed, config, k) -> IkResult``.
    """
    X_WO, whole = scene.whole_target()  # a sensed target's hidden part from its outline
    hang = hanging_pose(X_GO @ scene.X_WO.inverse() @ X_WO, poses.lift.rotation())
    spacing, depth = config.check_spacing, config.allowed_penetration
    if hang is None or path_clear(scene, place, [(hang, whole)], spacing, depth):
        return None
    for k, rise in enumerate(config.carry_raises):
        up = RigidTransform([0.0, 0.0, rise])
        top = solve_stage(scene, "lift", up @ poses.lift, q["lift"], config, 10 + k)
        if not top.success:
            continue
        over = solve_stage(scene, "place", up @ poses.place, q["place"], config, 20 + k)
        if not over.success:
            continue
        carried = [(X_GO, None), (hang, whole)]
        carry = joint_trajectory([q["lift"], top.q, over.q], v, a,
                                 speed_scale=config.carry_speed_scale)
        if not path_clear(scene, carry, carried, spacing, depth):
            continue
        descent = joint_trajectory([over.q, q["place"]], v, a,
                                   speed_scale=config.carry_speed_scale)
        if path_clear(scene, descent, carried, spacing, depth):
            return carry, descent, q["place"], rise
        return carry, None, over.q, rise
    return None

