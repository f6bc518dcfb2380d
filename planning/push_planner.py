"""Singulating pushes: slide a boxed-in object along its long axis out of a row.

When every grasp of an object is refused because a jaw would land on a touching neighbour
(``SensedPlanningScene.grasp_check``: ``Refusal.JAW_ON_NEIGHBOUR``), no top-down grasp
can take it where it lies. A person slides it out first. ``plan_push`` plans that from the
sensed scene alone: the target's visible points give its long axis ``u`` (principal axis in
the table plane), its half-length and half-width; the neighbours beside it (foreign points
within the jaws' reach of its sides) say how far it must move along ``u`` for its centre to
clear them (``clearance`` beyond their last point). Of the two directions along ``u``, a
push needs free table where the closed fingers go down behind the object's end
(``standoff``) and a free lane ahead of it, as wide as the object, as far as it moves. The
gripper, closed (its closing axis along ``u``: the fingers' narrow side leads), goes down
behind the end with its fingertips ``tip_height`` above the table, moves straight along
``u`` and lifts straight up. Plain geometry and IK on the
sensed planning scene: nothing here reads the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from perception.grasp3d import top_down_frame
from planning.grasp_planner import PlannerConfig, arm_limits, fingertip_depth
from planning.ik import cartesian_path, solve_pose_ik
from planning.refusals import Refusal, Refused, code_of
from planning.trajectory import joint_trajectory, path_trajectory, sample_configurations


@dataclass
class PushConfig:
    """Geometry and speed of a singulating push (m, fractions of the velocity limits)."""

    standoff: float = 0.03  # fingertips go down this far behind the object's end
    clearance: float = 0.03  # the centre ends this far beyond the neighbours' last point
    min_distance: float = 0.04
    max_distance: float = 0.15
    tip_height: float = 0.012  # fingertips above the table during the push
    above: float = 0.10  # the gripper comes down from and leaves to this height above
    free_height: float = 0.008  # foreign points lower than this above the table are table
    finger_half: float = 0.035  # half the closed fingers' footprint across the push
    reach: float = 0.03  # a neighbour within this of the object's side blocks a jaw
    speed_scale: float = 0.25


@dataclass
class PushPlan:
    """A planned push: the trajectory (start -> above -> down -> along -> up), where it
    pushes from and to (world xy) and how far (``describe``: for the record)."""

    trajectory: object  # PiecewisePolynomial of the arm's joints
    start_xy: np.ndarray
    end_xy: np.ndarray
    distance: float

    def describe(self) -> str:
        return (f"pushed {1000 * self.distance:.0f} mm from ({self.start_xy[0]:.3f}, "
                f"{self.start_xy[1]:.3f}) towards ({self.end_xy[0]:.3f}, {self.end_xy[1]:.3f})")


def needs_push(failures: list[tuple[int, Refused]]) -> bool:
    """Whether a failed plan's refusals include a jaw landing on a neighbour (by code)."""
    return any(code_of(why) is Refusal.JAW_ON_NEIGHBOUR for _, why in failures)


def main_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre, unit direction of the long axis) in xy of (N, 2+) points seen from above:
    their mean and their first principal direction."""
    xy = np.asarray(points, float)[:, :2]
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
    return centre, vt[0] / np.linalg.norm(vt[0])


def push_geometry(target: np.ndarray, foreign: np.ndarray, table_z: float,
                  config: PushConfig) -> list[tuple[np.ndarray, np.ndarray, float]] | str:
    """The feasible pushes of an object seen as ``target`` points among ``foreign`` ones:
    (start xy of the fingertips, unit direction, distance) for each free direction along its
    long axis, the longer free lane first; or why there is none."""
    if len(target) < 10:
        return "too few target points to push"
    xy = target[:, :2]
    centre, u = main_axis(xy)
    v = np.array([-u[1], u[0]])
    along, across = (xy - centre) @ u, (xy - centre) @ v
    half_len, half_wid = float(np.abs(along).max()), float(np.abs(across).max())
    high = foreign[foreign[:, 2] > table_z + config.free_height] if len(foreign) else foreign
    rel = high[:, :2] - centre if len(high) else np.zeros((0, 2))
    fu, fv = rel @ u, rel @ v
    beside = (np.abs(fv) > half_wid - 0.005) & (np.abs(fv) < half_wid + config.reach) \
        & (np.abs(fu) < half_len + config.reach)
    options, why = [], []
    for sign, name in ((1.0, "+u"), (-1.0, "-u")):
        d_u = sign * fu
        neighbours = d_u[beside]
        last = float(neighbours.max()) if len(neighbours) else 0.0
        distance = max(config.min_distance, last + config.clearance)
        if distance > config.max_distance:
            why.append(f"{name}: the neighbours reach {1000 * last:.0f} mm ahead")
            continue
        lane = (np.abs(fv) < half_wid - 0.005) & (d_u > half_len) \
            & (d_u < half_len + distance + 0.01)
        start_at = -(half_len + config.standoff)
        behind = (np.abs(d_u - start_at) < config.standoff) & (np.abs(fv) < config.finger_half)
        if lane.any():
            why.append(f"{name}: something lies in the lane ahead")
            continue
        if behind.any():
            why.append(f"{name}: no room for the fingers behind the end")
            continue
        ahead = d_u[(np.abs(fv) < half_wid) & (d_u > half_len)]
        room = float(ahead.min() - half_len) if len(ahead) else np.inf
        options.append((room, centre + sign * start_at * u, sign * u, distance))
    if not options:
        return "no push: " + "; ".join(why)
    options.sort(key=lambda o: -o[0])
    return [(start, direction, distance) for _, start, direction, distance in options]


def plan_push(scene, q_start: np.ndarray, planner: PlannerConfig | None = None,
              config: PushConfig | None = None) -> PushPlan | str:
    """A collision-checked push of the sensed ``scene``'s target from the arm at
    ``q_start``, or the reason there is none."""
    planner, config = planner or PlannerConfig(), config or PushConfig()
    cloud = scene.cloud
    table_z = scene.config.table_z
    options = push_geometry(cloud.target_points, cloud.foreign_points, table_z, config)
    if isinstance(options, str):
        return options
    z = table_z + config.tip_height + fingertip_depth(scene.plant, scene.scene_graph)
    _, _, v_max = arm_limits(scene.plant, scene.arm)
    v, a = v_max * planner.speed_scale, np.full(7, planner.accel_limit)
    scene.set_opening(0.0)
    try:
        reasons = []
        for start, direction, distance in options:
            end = start + distance * direction
            R = RigidTransform(top_down_frame(direction, np.zeros(3))).rotation()
            poses = [RigidTransform(R, [*xy, h]) for xy, h in
                     ((start, z + config.above), (start, z), (end, z), (end, z + config.above))]
            trajectory = _solve(scene, poses, q_start, planner, config, v, a)
            if isinstance(trajectory, str):
                reasons.append(trajectory)
                continue
            return PushPlan(trajectory, start, end, distance)
        return "no push: " + "; ".join(reasons)
    finally:
        scene.set_opening(scene.open_width)


def _solve(scene, poses: list[RigidTransform], q_start: np.ndarray, planner: PlannerConfig,
           config: PushConfig, v: np.ndarray, a: np.ndarray):
    """The arm's trajectory through ``poses`` (above, down, along, up), or why not."""
    plant, frame, arm = scene.plant, scene.grasp_frame, scene.arm
    ctx = scene.plant_context("free")
    above = solve_pose_ik(plant, ctx, frame, poses[0], arm, q_start,
                          min_distance=planner.min_distance, restarts=planner.restarts,
                          pos_tol=planner.pos_tol, ang_tol=planner.ang_tol, seed=planner.seed)
    if not above.success:
        return f"ik_infeasible above the push: {above.reason}"
    legs = [above.q]
    paths = []
    for X in poses[1:]:
        path = cartesian_path(plant, ctx, frame, arm, legs[-1], X)
        if path is None:
            return "ik_infeasible along the push"
        paths.append(path)
        legs.append(path[-1])
    move = joint_trajectory([np.asarray(q_start, float), above.q], v, a)
    for k, path in enumerate(paths):
        leg = path_trajectory([legs[k], *path], v, a, t0=move.end_time(),
                              speed_scale=config.speed_scale)
        move.ConcatenateInTime(leg)
    samples = sample_configurations(move, planner.check_spacing)
    hit = scene.first_collision("grasp", samples, None, planner.allowed_penetration)
    if hit is not None:
        return f"collision on the push path: {hit[1]}"
    return move
