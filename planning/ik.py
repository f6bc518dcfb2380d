"""Inverse kinematics for gripper poses with Drake's ``InverseKinematics``.

Position and orientation constraints with small tolerances, joint limits, and optionally a
minimum-distance constraint against everything the scene's collision filters leave in play
(table, bin, other objects). Seeded from the current joints plus a few seeded random restarts.
Infeasibility is a result with a reason, never an exception.

``refine_pose_ik`` / ``cartesian_path`` are the cheap, exact complement: damped least-squares
Newton steps on the frame's Jacobian from a nearby configuration (the previous stage), used
for the straight-line moves (descent to the grasp, the lift) and to polish SNOPT's answers
to the exact pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.solvers import Solve


@dataclass
class IkResult:
    """Outcome of one IK query: joint positions of the arm (or None) and why it failed."""

    success: bool
    q: np.ndarray | None
    reason: str | None = None
    position_error: float = float("nan")
    angle_error: float = float("nan")
    path: list[np.ndarray] | None = None  # waypoints of a straight-line move ending at q


def pose_error(X_a: RigidTransform, X_b: RigidTransform) -> tuple[float, float]:
    """(position error m, rotation angle error rad) between two poses."""
    dp = float(np.linalg.norm(X_a.translation() - X_b.translation()))
    dR = X_a.rotation().inverse() @ X_b.rotation()
    return dp, float(abs(dR.ToAngleAxis().angle()))


def solve_pose_ik(plant, plant_context, frame, X_WF: RigidTransform, arm, q_seed: np.ndarray,
                  pos_tol: float = 0.004, ang_tol: float = np.radians(2.0),
                  min_distance: float | None = 0.005, restarts: int = 3,
                  seed: int = 0) -> IkResult:
    """Arm joints that put ``frame`` at ``X_WF``; other joints stay as in ``plant_context``.

    ``plant_context`` must belong to a diagram context (so SceneGraph queries work) and
    holds the scene's current positions; its collision filters decide what the
    minimum-distance constraint sees.
    """
    rng = np.random.default_rng(seed)
    q_all = plant.GetPositions(plant_context).copy()
    arm_slice = _arm_position_indices(plant, arm)
    last_reason = "ik_infeasible"
    for attempt in range(restarts + 1):
        ik = InverseKinematics(plant, plant_context, with_joint_limits=True)
        q_var = ik.q()
        prog = ik.get_mutable_prog()
        p = X_WF.translation()
        ik.AddPositionConstraint(frame, np.zeros(3), plant.world_frame(), p - pos_tol, p + pos_tol)
        ik.AddOrientationConstraint(plant.world_frame(), X_WF.rotation(), frame,
                                    RotationMatrix(), ang_tol)
        others = np.setdiff1d(np.arange(plant.num_positions()), arm_slice)
        for i in others:  # everything but the arm is fixed at its current value
            prog.AddBoundingBoxConstraint(q_all[i], q_all[i], q_var[i])
        if min_distance is not None:
            ik.AddMinimumDistanceLowerBoundConstraint(min_distance, 0.02)
        guess = q_all.copy()
        seed_arm = np.asarray(q_seed, dtype=float)
        if attempt > 0:
            seed_arm = seed_arm + rng.normal(0.0, 0.5, size=seed_arm.shape)
        guess[arm_slice] = seed_arm
        prog.AddQuadraticErrorCost(0.01 * np.eye(len(arm_slice)), np.asarray(q_seed),
                                   q_var[arm_slice])
        prog.SetInitialGuess(q_var, guess)
        result = Solve(prog)
        if result.is_success():
            q = result.GetSolution(q_var)
            check = plant.CreateDefaultContext()
            plant.SetPositions(check, q)
            dp, da = pose_error(plant.CalcRelativeTransform(check, plant.world_frame(), frame),
                                X_WF)
            return IkResult(True, q[arm_slice], None, dp, da)
        last_reason = _failure_reason(result, prog)
    return IkResult(False, None, last_reason)


def _failure_reason(result, prog) -> str:
    names = [n for n in result.GetInfeasibleConstraintNames(prog) if n]
    solver = result.get_solver_id().name()
    detail = f" ({', '.join(sorted(set(names))[:3])})" if names else ""
    return f"ik_infeasible: {solver} found no solution{detail}"


def _arm_position_indices(plant, arm) -> np.ndarray:
    start = plant.GetJointByName("iiwa_joint_1", arm).position_start()
    return np.arange(start, start + 7)


def forward_kinematics(plant, frame, arm, q_arm: np.ndarray,
                       context=None) -> RigidTransform:
    """X_WF of ``frame`` for arm joints ``q_arm`` (others as in ``context``/defaults)."""
    ctx = context.Clone() if context is not None else plant.CreateDefaultContext()
    plant.SetPositions(ctx, arm, q_arm)
    return plant.CalcRelativeTransform(ctx, plant.world_frame(), frame)


def _pose_twist_error(X_WF: RigidTransform, X_goal: RigidTransform) -> np.ndarray:
    """(rotation vector, translation) from ``X_WF`` to ``X_goal``, in the world frame."""
    aa = (X_goal.rotation() @ X_WF.rotation().inverse()).ToAngleAxis()
    return np.concatenate([aa.angle() * aa.axis(), X_goal.translation() - X_WF.translation()])


def refine_pose_ik(plant, plant_context, frame, arm, q_seed: np.ndarray, X_WF: RigidTransform,
                   iterations: int = 40, damping: float = 1e-4, pos_tol: float = 2e-4,
                   ang_tol: float = 2e-3) -> np.ndarray | None:
    """Arm joints near ``q_seed`` that put ``frame`` at ``X_WF`` exactly (damped least squares,
    joint limits by clamping), or None when it does not converge. Sets the arm's positions
    in ``plant_context`` (other joints stay as they are)."""
    cols = _arm_position_indices(plant, arm)
    lo, hi = (lim[cols] for lim in
              (plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()))
    q = np.clip(np.asarray(q_seed, dtype=float), lo, hi)
    for _ in range(iterations):
        plant.SetPositions(plant_context, arm, q)
        err = _pose_twist_error(plant.CalcRelativeTransform(plant_context, plant.world_frame(),
                                                            frame), X_WF)
        if np.linalg.norm(err[3:]) < pos_tol and np.linalg.norm(err[:3]) < ang_tol:
            return q
        J = plant.CalcJacobianSpatialVelocity(plant_context, JacobianWrtVariable.kQDot, frame,
                                              np.zeros(3), plant.world_frame(),
                                              plant.world_frame())[:, cols]
        step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
        q = np.clip(q + step / max(1.0, np.max(np.abs(step)) / 0.3), lo, hi)
    return None


def cartesian_path(plant, plant_context, frame, arm, q_from: np.ndarray, X_to: RigidTransform,
                   step: float = 0.02) -> list[np.ndarray] | None:
    """Joint waypoints (``q_from`` excluded) that move ``frame`` from where ``q_from`` puts it
    along the straight line to ``X_to`` (rotation interpolated), every ``step`` m; None when a
    waypoint cannot be reached."""
    plant.SetPositions(plant_context, arm, np.asarray(q_from, dtype=float))
    X_from = plant.CalcRelativeTransform(plant_context, plant.world_frame(), frame)
    n = max(1, int(np.ceil(np.linalg.norm(X_to.translation() - X_from.translation()) / step)))
    q_from_quat = X_from.rotation().ToQuaternion()
    path, q = [], np.asarray(q_from, dtype=float)
    for k in range(1, n + 1):
        s = k / n
        R = RotationMatrix(q_from_quat.slerp(s, X_to.rotation().ToQuaternion()))
        p = (1 - s) * X_from.translation() + s * X_to.translation()
        q = refine_pose_ik(plant, plant_context, frame, arm, q, RigidTransform(R, p))
        if q is None:
            return None
        path.append(q)
    return path
