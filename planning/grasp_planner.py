"""Grasp planning: from ranked ``GraspCandidate`` s to a collision-checked joint-space plan.

For a candidate X_WG (G.x closing axis, G.y approach) the planner makes four gripper poses --
pregrasp (backed off along the approach), grasp, lift (straight up) and place (above the
bin, the object's centre over the bin's centre, turned with the arm's base so the wrist
barely rotates) -- and solves each with ``planning.ik.solve_pose_ik`` in the filtered
copies of ``planning.planning_scene.PlanningScene``, each seeded from the previous solution
(the first from the current joints); the descent to the grasp and the lift are straight
lines, followed exactly by ``planning.ik.cartesian_path`` waypoints. Then rest-to-rest
trajectories (``planning.trajectory.joint_trajectory``, ``path_trajectory`` through the
straight-line waypoints) within the arm's velocity limits and a chosen acceleration limit,
and a collision check of interpolated configurations; on the place segment the target is
carried. Candidates are tried in the source's rank order until one is feasible
end to end; otherwise the result lists the reason for each candidate.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial

from perception.grasp import GraspCandidate
from perception.gripper_model import default_gripper
from planning.carry_clearance import raised_carry
from planning.cell_model import bin_box
from planning.ik import IkResult, cartesian_path, refine_pose_ik, solve_pose_ik
from planning.planning_scene import PlanningScene
from planning.refusals import Refusal, Refused, code_of
from planning.tilted_grasps import (
    arm_base_xy,
    blocked,
    lean_sign,
    leaned,
    out_of_reach,
    tilted_sideways,
)
from planning.trajectory import joint_trajectory, path_trajectory, sample_configurations

STAGES = ("pregrasp", "grasp", "lift", "place")


@dataclass
class PlannerConfig:
    """Offsets, IK tolerances, distance margins and motion limits of the grasp planner."""

    pregrasp_offset: float = 0.10  # m back along the approach direction
    lift_height: float = 0.20  # m straight up (world z)
    lift_along_approach: bool = False  # lift back along the approach instead (tilted grasps)
    drop_height: float = 0.25  # m: the object's bottom above the table when released
    bin_xy: tuple[float, float] | None = None  # None: the bin model's pose in the plant
    pos_tol: float = 0.003
    ang_tol: float = math.radians(2.0)
    place_pos_tol: float = 0.02
    place_ang_tol: float = math.radians(8.0)
    min_distance: float = 0.005  # robot vs table / objects (pregrasp, lift, place)
    grasp_min_distance: float = 0.002  # at the grasp the fingertips are close to the table
    restarts: int = 3  # random restarts for the pregrasp (the first, farthest move)
    stage_restarts: int = 1  # for grasp, lift, place (seeded from the previous stage)
    blocked_depth: float = 0.01  # m: the gripper this deep in something = blocked
    seed: int = 0
    accel_limit: float = 4.0  # rad/s^2, every joint
    speed_scale: float = 1.0  # fraction of the plant's (datasheet) velocity limits
    approach_speed_scale: float = 0.6  # the straight descent to the grasp and the lift
    carry_speed_scale: float = 1.0  # the move to the bin holding the object
    # m: when the object hanging from the pads (planning.carry_clearance) would hit the cell
    # on the way to the bin, go up by the first of these that clears it; (): never
    carry_raises: tuple[float, ...] = (0.05, 0.10, 0.15)
    check_spacing: float = 0.02  # s between checked configurations
    allowed_penetration: float = 0.001  # m of grazing contact tolerated along the paths
    max_candidates: int = 8
    lean_angles: tuple[float, ...] = (math.radians(15.0), math.radians(25.0))  # see below
    max_leaned: int = 4  # candidates retried leaning when all failed top-down for reach
    tilt_angles: tuple[float, ...] = (math.radians(20.0), math.radians(35.0))  # see below
    max_tilted: int = 3  # candidates retried tilted sideways when blocked from above


@dataclass
class GraspPoses:
    """The four gripper (``grasp_frame``) poses of one pick."""

    pregrasp: RigidTransform
    grasp: RigidTransform
    lift: RigidTransform
    place: RigidTransform

    def items(self) -> list[tuple[str, RigidTransform]]:
        return [(s, getattr(self, s)) for s in STAGES]


@dataclass
class GraspPlan:
    """A feasible plan: joint waypoints, trajectories (each from t = 0) and wall timings."""

    candidate: GraspCandidate
    poses: GraspPoses
    q: dict[str, np.ndarray]  # start, pregrasp, grasp, lift, place
    approach: PiecewisePolynomial  # start -> pregrasp -> grasp
    lift: PiecewisePolynomial  # grasp -> lift
    place: PiecewisePolynomial  # lift -> place
    X_GO: np.ndarray  # 4x4 target pose in the grasp frame at the grasp
    carry_raise: float = 0.0  # m the carry goes up first for an object hanging from the pads
    paths: dict[str, list[np.ndarray]] = field(default_factory=dict)  # straight-line moves
    timings: dict[str, float] = field(default_factory=dict)  # wall s per IK stage, path, total
    # a raised carry's way down over the bin, place's end -> the place pose (None: released
    # where ``place`` ends); the cycle checks the grip between the two
    descent: PiecewisePolynomial | None = None

    @property
    def durations(self) -> dict[str, float]:
        """Motion duration (s) of each trajectory (``descent`` only when there is one)."""
        trajs = (("approach", self.approach), ("lift", self.lift), ("place", self.place),
                 ("descent", self.descent))
        return {name: t.end_time() - t.start_time() for name, t in trajs if t is not None}


@dataclass
class PlanResult:
    """The first feasible plan (or None) and why each tried candidate failed."""

    plan: GraspPlan | None
    failures: list[tuple[int, Refused]] = field(default_factory=list)  # (candidate rank, why)
    chosen: int | None = None  # rank of the planned candidate
    wall_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.plan is not None

    @property
    def reason(self) -> str | None:
        """One line summarising the failures (None on success)."""
        if self.plan is not None:
            return None
        if not self.failures:
            return "no_candidates"
        return "no feasible grasp: " + "; ".join(f"#{i}: {r}" for i, r in self.failures)


def arm_limits(plant, arm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper position limits, velocity limits) of the arm's joints, from the plant."""
    q0 = plant.GetJointByName("iiwa_joint_1", arm).position_start()
    v0 = plant.GetJointByName("iiwa_joint_1", arm).velocity_start()
    return (plant.GetPositionLowerLimits()[q0:q0 + 7], plant.GetPositionUpperLimits()[q0:q0 + 7],
            plant.GetVelocityUpperLimits()[v0:v0 + 7])


def bin_position(plant, scene_graph, plant_context,
                 bin_xy: tuple[float, float] | None = None) -> np.ndarray:
    """xy of the bin's inside: ``bin_xy`` if given, else the ``bin`` model's (its pose and
    walls in the plant, ``planning.cell_model.bin_box``)."""
    if bin_xy is not None:
        return np.asarray(bin_xy, dtype=float)
    return bin_box(plant, scene_graph, plant_context).center


def fingertip_depth(plant, scene_graph) -> float:
    """How far the fingertips reach beyond ``grasp_frame`` along the approach (G.y), in m."""
    from pydrake.geometry import Box

    gripper = plant.GetModelInstanceByName("wsg")
    ctx = plant.CreateDefaultContext()
    grasp = plant.GetFrameByName("grasp_frame", gripper)
    inspector = scene_graph.model_inspector()
    depth = 0.0
    for name in ("left_finger", "right_finger"):
        body = plant.GetBodyByName(name, gripper)
        X_GB = plant.CalcRelativeTransform(ctx, grasp, body.body_frame())
        for gid in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(gid)
            if not isinstance(shape, Box):
                continue
            half = 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                for sz in (-1, 1)]) * half
            X_GG = X_GB @ inspector.GetPoseInFrame(gid)
            depth = max(depth, float(np.max((X_GG.rotation().matrix() @ corners.T)[1]
                                            + X_GG.translation()[1])))
    return depth


def grasp_poses(candidate: GraspCandidate, X_WO: RigidTransform, bin_xy: np.ndarray,
                config: PlannerConfig, place_turn: float = 0.0) -> GraspPoses:
    """Pregrasp, grasp, lift and place poses for ``candidate`` on an object at ``X_WO``.

    The place pose turns the grasp about world z by the base rotation from the grasp to the
    bin (plus ``place_turn``) and puts the object's centre over the bin at ``drop_height``.
    """
    X_WG = RigidTransform(np.asarray(candidate.X_WG))
    R, p = X_WG.rotation(), X_WG.translation()
    approach = R.matrix()[:, 1]
    pregrasp = RigidTransform(R, p - config.pregrasp_offset * approach)
    rise = (-config.lift_height * approach if config.lift_along_approach
            else np.array([0.0, 0.0, config.lift_height]))
    lift = RigidTransform(R, p + rise)
    turn = math.atan2(bin_xy[1], bin_xy[0]) - math.atan2(p[1], p[0]) + place_turn
    R_place = RotationMatrix.MakeZRotation(turn) @ R
    p_GO = (X_WG.inverse() @ X_WO).translation()
    p_place = np.array([*(bin_xy - (R_place.matrix() @ p_GO)[:2]), p[2] + config.drop_height])
    return GraspPoses(pregrasp, X_WG, lift, RigidTransform(R_place, p_place))


def plan_grasp(scene: PlanningScene, candidate: GraspCandidate, q_start: np.ndarray,
               config: PlannerConfig | None = None) -> GraspPlan | Refused:
    """Plan one candidate end to end: a ``GraspPlan``, or why it is infeasible (a
    ``planning.refusals.Refused``: its message and code)."""
    config = config or PlannerConfig()
    t_all = time.perf_counter()
    candidate, why = scene.grasp_check(candidate)
    if candidate is None:
        return Refused(code_of(why) or Refusal.OTHER, f"grasp_check: {why}")
    scene.set_opening(candidate.opening or scene.open_width)
    plant = scene.plant
    bin_xy = bin_position(plant, scene.scene_graph, scene.plant_context("free"), config.bin_xy)
    timings: dict[str, float] = {}
    q = {"start": np.asarray(q_start, dtype=float)}
    paths: dict[str, list[np.ndarray]] = {}
    for turn in (0.0, math.pi):  # the gripper is symmetric: the place pose may turn by pi
        poses = grasp_poses(candidate, scene.X_WO, bin_xy, config, place_turn=turn)
        failure = _solve_stages(scene, poses, q, paths, timings, config, first=(turn == 0.0))
        if failure is None or failure.code is not Refusal.PLACE:
            break
    if failure is not None:
        return failure.prefixed("ik_infeasible at ")
    t0 = time.perf_counter()
    _, _, v_max = arm_limits(plant, scene.arm)
    v, a = v_max * config.speed_scale, np.full(7, config.accel_limit)
    approach = joint_trajectory([q["start"], q["pregrasp"]], v, a)
    approach.ConcatenateInTime(path_trajectory(
        [q["pregrasp"], *paths.get("grasp", [q["grasp"]])], v, a, t0=approach.end_time(),
        speed_scale=config.approach_speed_scale))
    lift = path_trajectory([q["grasp"], *paths.get("lift", [q["lift"]])], v, a,
                           speed_scale=config.approach_speed_scale)
    place = joint_trajectory([q["lift"], q["place"]], v, a,
                             speed_scale=config.carry_speed_scale)
    X_GO = scene.hand_pose("grasp", q["grasp"]).inverse() @ scene.X_WO
    for name, traj, kind, carried in (("approach", approach, "free", None),
                                      ("lift", lift, "grasp", None),
                                      ("place", place, "carry", X_GO)):
        samples = sample_configurations(traj, config.check_spacing)
        hit = scene.first_collision(kind, samples, carried, config.allowed_penetration)
        if hit is not None:
            t_hit = hit[0] / (len(samples) - 1) * (traj.end_time() - traj.start_time())
            return Refused(Refusal.COLLISION,
                           f"collision on the {name} path at {t_hit:.2f} s: {hit[1]}")
    raised = raised_carry(scene, poses, q, place, X_GO, v, a, config, _solve_stage) \
        if config.carry_raises else None
    rise, descent = 0.0, None
    if raised is not None:
        place, descent, q["place"], rise = raised
        if descent is None:  # released from the raised pose
            poses = dataclasses.replace(poses, place=RigidTransform([0.0, 0.0, rise]) @ poses.place)
    timings["path_check"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    return GraspPlan(candidate, poses, q, approach, lift, place, X_GO.GetAsMatrix4(), rise,
                     paths, timings, descent)


def _solve_stages(scene: PlanningScene, poses: GraspPoses, q: dict, paths: dict,
                  timings: dict, config: PlannerConfig, first: bool) -> Refused | None:
    """Solve the IK of each stage into ``q`` (seeded from the previous one; straight-line
    waypoints into ``paths``); the failing stage and its reason (code ``PLACE`` at the
    place, ``GRIPPER_BLOCKED`` for a gripper inside something, else ``OUT_OF_REACH``), or
    None. With ``first`` False only the place stage is re-solved."""
    seed = q["start"]
    for k, (stage, X) in enumerate(poses.items()):
        if not first and stage != "place":
            seed = q[stage]
            continue
        t0 = time.perf_counter()
        result = _solve_stage(scene, stage, X, seed, config, k)
        timings[f"ik_{stage}"] = time.perf_counter() - t0
        if not result.success:
            code = Refusal.PLACE if stage == "place" else (
                code_of(result.reason) or Refusal.OUT_OF_REACH)
            return Refused(code, f"{stage}: {result.reason.removeprefix('ik_infeasible: ')}")
        q[stage] = seed = result.q
        if result.path is not None:
            paths[stage] = result.path
        else:
            paths.pop(stage, None)
    return None


def _solve_stage(scene: PlanningScene, stage: str, X: RigidTransform, seed: np.ndarray,
                 config: PlannerConfig, k: int) -> IkResult:
    """IK for one stage. The grasp and the lift are straight-line moves from the previous
    stage: first followed exactly by ``cartesian_path`` (Jacobian steps). Otherwise solve
    without the distance constraint (cheap; pregrasp polished to the exact pose); keep that
    solution when it already has the clearance, reject at once when the gripper is deep
    inside something (no arm posture can fix that within the pose tolerance), else solve
    again with ``AddMinimumDistanceLowerBoundConstraint``."""
    kind = {"pregrasp": "free", "grasp": "grasp", "lift": "grasp", "place": "carry"}[stage]
    place = stage == "place"
    margin = config.grasp_min_distance if stage == "grasp" else config.min_distance
    args = dict(pos_tol=config.place_pos_tol if place else config.pos_tol,
                ang_tol=config.place_ang_tol if place else config.ang_tol, seed=config.seed + k)
    plant, ctx = scene.plant, scene.plant_context(kind)
    restarts = config.restarts if stage == "pregrasp" else config.stage_restarts
    quick = None
    if stage in ("grasp", "lift"):
        path = cartesian_path(plant, ctx, scene.grasp_frame, scene.arm, seed, X)
        if path is not None:
            quick = IkResult(True, path[-1], path=path)
    if quick is None:
        quick = solve_pose_ik(plant, ctx, scene.grasp_frame, X, scene.arm, seed,
                              min_distance=None, restarts=restarts, **args)
        if not quick.success:
            return quick
        if stage == "pregrasp":
            exact = refine_pose_ik(plant, ctx, scene.grasp_frame, scene.arm, quick.q, X)
            quick.q = quick.q if exact is None else exact
    near = scene.closest(kind, quick.q, margin)
    if near is None:
        return quick
    distance, pair, gripper = near
    if gripper and distance < 0.0:  # within the pose tolerance no posture frees it
        word = "blocked" if distance < -config.blocked_depth else "in contact"
        return IkResult(False, None, Refused(Refusal.GRIPPER_BLOCKED, f"gripper {word}: {pair}"))
    return solve_pose_ik(plant, ctx, scene.grasp_frame, X, scene.arm, seed, min_distance=margin,
                         restarts=restarts, **args)


def plan_pick(scene: PlanningScene, candidates: list[GraspCandidate], q_start: np.ndarray,
              config: PlannerConfig | None = None) -> PlanResult:
    """Try ``candidates`` in the order given (at most ``config.max_candidates``): every grasp
    source ranks its output best first, and that ranking is more than the score (the
    detector puts partly blocked "tight" grasps after all clear ones). First feasible wins;
    ranks in the result are indices into ``candidates``. When none is feasible, the first
    ``max_leaned`` that failed for reach are tried again leaning by each of ``lean_angles``
    (``planning.tilted_grasps``). Then the first ``max_tilted`` whose palm or gripper was
    blocked are tried tilted sideways about their closing axis, both ways, by each of
    ``tilt_angles``, lifted back out along their approach (the way they came in clear of
    the neighbour) instead of straight up.
    """
    config = config or PlannerConfig()
    t0 = time.perf_counter()
    failures, far = [], []
    for rank, candidate in enumerate(candidates[:config.max_candidates]):
        outcome = plan_grasp(scene, candidate, q_start, config)
        if isinstance(outcome, GraspPlan):
            return PlanResult(outcome, failures, rank, time.perf_counter() - t0)
        failures.append((rank, outcome))
        if out_of_reach(outcome):
            far.append((rank, candidate))
    if far and config.lean_angles:  # beyond top-down reach: lean the approach radially
        base = arm_base_xy(scene.plant, scene.plant_context("free"), scene.arm)
        for rank, candidate in far[:config.max_leaned]:
            sign = lean_sign(candidate.X_WG, base)
            for angle in config.lean_angles:
                outcome = plan_grasp(scene, leaned(candidate, sign * angle, base), q_start,
                                     config)
                if isinstance(outcome, GraspPlan):
                    return PlanResult(outcome, failures, rank, time.perf_counter() - t0)
                failures.append((rank, outcome.prefixed(
                    f"leaning {math.degrees(sign * angle):+.0f} deg: ")))
    stuck = list(dict.fromkeys(rank for rank, why in failures if blocked(why)))  # in order
    geometry = getattr(scene, "geometry", None) or default_gripper()
    back_out = dataclasses.replace(config, lift_along_approach=True)
    for rank in stuck[:config.max_tilted]:
        candidate = candidates[rank]
        for angle in config.tilt_angles:
            for signed in (angle, -angle):
                outcome = plan_grasp(scene, tilted_sideways(candidate, signed, geometry),
                                     q_start, back_out)
                if isinstance(outcome, GraspPlan):
                    return PlanResult(outcome, failures, rank, time.perf_counter() - t0)
                failures.append((rank, outcome.prefixed(
                    f"tilted {math.degrees(signed):+.0f} deg: ")))
    return PlanResult(None, failures, None, time.perf_counter() - t0)
