"""``SensedPlanningScene``: the planner's collision world from the camera, not the simulator.

What a real cell has: the static cell from the model files (table, bin, robot) and the depth
camera's point cloud (``perception.scene_cloud.SceneCloud``), with the target's points known
only from the detection. ``diagram`` is the static cell's (``station.sim.cell``, which the
pick cycle plans in: it holds no scene object); given a plant that has free bodies anyway,
they are parked far away, so Drake's queries see only the robot and the static cell. The
cloud is checked with
signed-distance queries of the robot's collision shapes at the points
(``planning.cloud_collision``). Per copy (``PlanningScene`` kinds):

* ``free``  -- robot vs every point (target included);
* ``grasp`` -- arm vs every point, gripper vs the foreign points only;
* ``carry`` -- robot vs the foreign points; the target's points (extruded down to the table,
  the part the camera cannot see) travel with the hand and are checked against the static cell.

``grasp_check`` looks at a candidate's jaws before any IK: the volume each finger sweeps from
its open position to the object's edge must hold no foreign point (a jaw landing on or
pinching an occluder), nothing foreign may lie between the jaws, and the palm must be clear.
It chooses the opening (wide, else narrow) and raises the grasp over a low obstacle under a
jaw while the pads still hold the target, unless its top is round across the jaws
(``planning.jaw_clearance``, which can also raise it over what lies under the palm).
It first tries the grasp moved onto the target's widest part (``planning.grasp_centring``: a
can's axis, not a chord beside it; along a box, the place nearest the target's estimated
centre, ``X_WO``, so that it does not pivot out of the pads), then the grasp as perceived,
unless the target narrows like a circle there (its chords centred on one axis) and the
perceived jaws would close on a chord, also centred on it, more than
``max_chord_shortfall`` narrower than that widest part: where the axis is blocked, a can
squeezed on a chord beside it turns out of the hand as it is lifted. When both are refused,
up to ``slides`` other places of that widest part 10 mm apart are tried, nearest first
(``widest_poses``: beside a neighbour leaning over the chosen place; a standing can keeps
its axis).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex

from perception.grasp import GraspCandidate
from perception.gripper_model import GripperGeometry, default_gripper
from perception.scene_cloud import SceneCloud, voxel_downsample
from planning.cloud_collision import HeightMap, ShapeSet, body_shapes, world_shapes
from planning.grasp_centring import (
    chord_shortfall,
    pads_on_target,
    to_grasp_frame,
    widest_poses,
)
from planning.jaw_clearance import jaw_obstacles
from planning.planning_scene import ARM, GRASP_FRAME, GRIPPER, KINDS, PlanningScene
from planning.refusals import Refusal, Refused
from planning.sensed_config import SensedSceneConfig

CARRIED_VOXEL = 0.01  # m: the carried target's points, checked against the static cell


class SensedPlanningScene(PlanningScene):
    """Planning copies holding the robot and the static cell, plus the sensed cloud."""

    def __init__(self, diagram, plant, scene_graph, q_arm: np.ndarray, cloud: SceneCloud,
                 open_width: float | None = None, config: SensedSceneConfig | None = None,
                 gripper: GripperGeometry | None = None):
        self.diagram, self.plant, self.scene_graph = diagram, plant, scene_graph
        self.config = config or SensedSceneConfig()
        self.geometry = gripper or default_gripper()
        self.open_width = open_width or self.geometry.open_width
        self.target = None
        self.arm = plant.GetModelInstanceByName(ARM)
        self.gripper = plant.GetModelInstanceByName(GRIPPER)
        self.grasp_frame = plant.GetFrameByName(GRASP_FRAME, self.gripper)
        self.cloud = cloud
        root = diagram.CreateDefaultContext()
        ctx = diagram.GetMutableSubsystemContext(plant, root)
        plant.SetPositions(ctx, self.arm, np.asarray(q_arm, float))
        floating = [plant.get_body(i) for i in plant.GetFloatingBaseBodies()]
        for k, body in enumerate(floating):  # unknown to a real cell: out of the way
            plant.SetFreeBodyPose(ctx, body, RigidTransform([5.0 + k, -5.0, -3.0]))
        robot = [plant.get_body(i) for i in (*plant.GetBodyIndices(self.arm),
                                             *plant.GetBodyIndices(self.gripper))]
        static = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())
                  if plant.get_body(BodyIndex(i)).model_instance() not in (self.arm,
                                                                           self.gripper)
                  and not plant.get_body(BodyIndex(i)).is_floating_base_body()]
        if floating:
            decl = CollisionFilterDeclaration()
            decl.ExcludeWithin(plant.CollectRegisteredGeometries(floating + static))
            scene_graph.collision_filter_manager(
                diagram.GetMutableSubsystemContext(scene_graph, root)).Apply(decl)
        self._roots = {kind: root for kind in KINDS}  # one copy: the cloud differs by kind
        shapes = body_shapes(plant, scene_graph, robot, self.gripper)
        self._arm_shapes = ShapeSet([s for s in shapes if not s.gripper])
        self._gripper_shapes = ShapeSet([s for s in shapes if s.gripper])
        self._robot_bodies = sorted({s.body for s in shapes})
        self._pose_port = plant.get_body_poses_output_port()
        self._sets = self._point_sets()
        static_poses = {int(b.index()): b.EvalPoseInWorld(ctx).GetAsMatrix4() for b in static}
        self._static_shapes = ShapeSet(world_shapes(body_shapes(plant, scene_graph, static),
                                                    static_poses))
        self.X_WO, self._carried_O = self._target_model()
        self.set_opening(self.open_width)

    # -- the target as perceived ------------------------------------------------------------
    def _target_model(self) -> tuple[RigidTransform, np.ndarray]:
        """(X_WO at the target points' centroid, the carried points in O): the visible points
        extruded down to the table (the hidden part of a resting object). Without target
        points X_WO is the identity, unused: ``grasp_check`` refuses every grasp."""
        return self._solid(self.cloud.target_points)

    def whole_target(self) -> tuple[RigidTransform, np.ndarray]:
        """(X_WO, points in O) of the whole target as its outline says (``SceneCloud``'s
        ``footprint``, hidden part included, extruded to the table); the visible model when
        the cloud has no footprint."""
        pts = self.cloud.footprint
        if pts is None or not len(pts) or not len(self._carried_O):
            return self.X_WO, self._carried_O
        return self._solid(np.vstack([pts, self.cloud.target_points]))

    def _solid(self, pts: np.ndarray) -> tuple[RigidTransform, np.ndarray]:
        """``pts`` extruded down to the table, in a frame at their centre (see above)."""
        if not len(pts):
            return RigidTransform(), np.zeros((0, 3))
        cfg = self.config
        copies = [pts]
        depth = pts[:, 2] - cfg.table_z
        for k in range(1, int(np.ceil(depth.max() / cfg.extrude_step))):
            lower = pts[depth > k * cfg.extrude_step + 0.5 * cfg.extrude_step]
            if len(lower):
                copies.append(lower - [0.0, 0.0, k * cfg.extrude_step])
        solid = voxel_downsample(np.vstack(copies), CARRIED_VOXEL)
        centre = np.r_[solid[:, :2].mean(axis=0), 0.5 * (solid[:, 2].min() + pts[:, 2].max())]
        return RigidTransform(centre), solid - centre

    def park_target(self, kind: str) -> None:
        """No target body is ever placed in a sensed scene."""

    def target_covered(self) -> bool:
        """Whether the camera sees something lying on the target: more than ``max_cover``
        of its outline covered (``SceneCloud.covered``); also when that is unknown."""
        covered = self.cloud.covered
        return covered is None or covered > self.config.max_cover

    # -- PlanningScene queries --------------------------------------------------------------
    def _points(self, kind: str) -> tuple[str, str]:
        """(point set the arm is checked against, point set the gripper is checked against)."""
        if kind == "free":
            return "all", "all"
        if kind == "grasp":
            return "all", "foreign"
        return "foreign", "foreign"

    def _point_sets(self) -> dict[str, tuple[np.ndarray, tuple]]:
        sets = {"all": self.cloud.points, "foreign": self.cloud.foreign_points}
        return {k: (p, ((p.min(axis=0), p.max(axis=0)), HeightMap(p)) if len(p) else None)
                for k, p in sets.items()}

    def _cloud_closest(self, kind: str, max_distance: float):
        poses_all = self._pose_port.Eval(self.plant_context(kind))
        poses = {b: poses_all[b].GetAsMatrix4() for b in self._robot_bodies}
        hits = []
        for shapes, which in zip((self._arm_shapes, self._gripper_shapes), self._points(kind),
                                 strict=True):
            pts, index = self._sets[which]
            if index is not None:
                X = np.array([poses[b] for b in shapes.bodies])
                hits.append(shapes.closest(X, pts, max_distance, *index))
        hits = [h for h in hits if h is not None]
        return min(hits, key=lambda h: h.distance) if hits else None

    def _carried_closest(self, X_WG: RigidTransform, X_GO: RigidTransform, max_distance: float,
                         carried: np.ndarray | None = None):
        carried = self._carried_O if carried is None else carried
        if not len(carried):
            return None
        X = (X_WG @ X_GO).GetAsMatrix4()
        pts = carried @ X[:3, :3].T + X[:3, 3]
        return self._static_shapes.closest(None, pts, max_distance)

    def first_collision(self, kind: str, q_samples: np.ndarray,
                        X_GO: RigidTransform | None = None, allowed_depth: float = 0.0,
                        carried: np.ndarray | None = None) -> tuple[int, str] | None:
        """As ``PlanningScene.first_collision`` (robot vs the static cell), plus the robot vs
        the cloud and a carried target's points (``X_GO``: at the hand; ``carried``: these
        points in O instead of the visible model, e.g. ``whole_target``'s) vs the static
        cell."""
        sg_ctx = self.diagram.GetSubsystemContext(self.scene_graph, self._roots[kind])
        port = self.scene_graph.get_query_output_port()
        for i, q in enumerate(q_samples):
            X_WG = self.hand_pose(kind, q)
            hit = self.penetration(port.Eval(sg_ctx), allowed_depth)
            if hit is not None:
                return i, hit
            near = self._cloud_closest(kind, 0.0)
            if near is not None and -near.distance > allowed_depth:
                return i, f"{near.shape.name} vs sensed points ({-1000 * near.distance:.1f} mm)"
            if X_GO is not None:
                near = self._carried_closest(X_WG, X_GO, 0.0, carried)
                if near is not None and -near.distance > allowed_depth:
                    return i, (f"carried target vs {near.shape.name} "
                               f"({-1000 * near.distance:.1f} mm)")
        return None

    def closest(self, kind: str, q_arm: np.ndarray, max_distance: float):
        """The closest pair within ``max_distance`` among Drake's pairs (robot vs the static
        cell) and the robot vs the cloud: (signed distance, "A vs B", gripper?) or None."""
        drake = super().closest(kind, q_arm, max_distance)
        near = self._cloud_closest(kind, max_distance)
        if near is None or (drake is not None and drake[0] <= near.distance):
            return drake
        return (near.distance, f"{near.shape.name} vs sensed points "
                               f"({-1000 * near.distance:.1f} mm)", near.shape.gripper)

    # -- the jaws ---------------------------------------------------------------------------
    def grasp_check(self, candidate: GraspCandidate) -> tuple[GraspCandidate | None, str]:
        """(the candidate with its opening and height chosen, "") or (None, why it fails)."""
        cfg = self.config
        n_target = int(self.cloud.target.sum())
        if n_target < cfg.min_points:
            return None, Refused(Refusal.FEW_TARGET_POINTS, (
                f"the detected target has {n_target} sensed points (fewer than "
                f"{cfg.min_points}): it lies outside the cloud's crop box or its depth is "
                "missing, so there is nothing to grasp or carry"))
        X_WG = np.asarray(candidate.X_WG, float)
        toward = self._aim() if cfg.toward_centre else None
        widest = widest_poses(X_WG, self.cloud.target_points, candidate.width, self.geometry,
                              cfg.min_points, toward) if cfg.centre else []
        poses = [*widest[:1], (X_WG, float(candidate.width)), *widest[1:1 + cfg.slides]]
        first_why = None
        for k, (X, width) in enumerate(poses):
            if cfg.pads_on_target and not pads_on_target(
                    X, self.cloud.target_points, self.geometry, cfg.min_points,
                    self.cloud.foreign_points):
                first_why = first_why or Refused(Refusal.PADS_OFF_TARGET, (
                    "the target does not lie square between the pads: the jaws would close "
                    "beside it or on a corner"))
                continue
            checked, why = self._jaws(candidate, X, width)
            if checked is not None and widest and k == 1:  # the pose as perceived
                chord = self._chord(checked, widest[0][0])
                if chord:  # the widest part's refusal code decides (a push may free it)
                    return None, Refused(first_why.code,
                                         f"{first_why}; as perceived, {chord}")
            if checked is not None:
                return checked, ""
            first_why = first_why or why
        return None, first_why

    def _aim(self) -> np.ndarray:
        """Where ``grasp_check`` slides a grasp to along the target's widest part: the
        visible part's centre, or for a covered target with ``shed_offset`` the point that
        far from the whole target's centre away from the cover's centroid."""
        cover, shed = self.cloud.cover_centre, self.config.shed_offset
        if shed <= 0.0 or cover is None or not self.target_covered():
            return self.X_WO.translation()
        centre = self.whole_target()[0].translation()
        away = centre[:2] - cover[:2]
        norm = float(np.linalg.norm(away))
        if norm < 1e-3:
            return self.X_WO.translation()
        return np.r_[centre[:2] + shed * away / norm, centre[2]]

    def _chord(self, checked: GraspCandidate, X_widest: np.ndarray) -> str:
        """Why the jaws of ``checked`` (the grasp as perceived, possibly raised) close on a
        chord of a round target more than ``max_chord_shortfall`` narrower than its extent
        at the grasp pose ``X_widest`` (its widest part; ``chord_shortfall``), or "" when
        they do not."""
        cfg = self.config
        shortfall = chord_shortfall(X_widest, np.asarray(checked.X_WG, float),
                                    self.cloud.target_points, self.geometry, cfg.min_points)
        if shortfall is None or shortfall <= cfg.max_chord_shortfall:
            return ""
        return (f"its jaws would close on a chord {1000 * shortfall:.0f} mm narrower than the "
                "round target's widest part")

    def _jaws(self, candidate: GraspCandidate, X_WG: np.ndarray,
              width: float) -> tuple[GraspCandidate | None, Refused | str]:
        """``grasp_check`` of ``candidate`` at pose ``X_WG`` for an object ``width`` wide."""
        cfg = self.config
        why = Refused(Refusal.NO_OPENING, "no opening fits")
        for clearance in (cfg.wide_clearance, cfg.narrow_clearance):
            opening = min(self.open_width, width + 2.0 * clearance)
            if opening < width:
                return None, Refused(Refusal.TOO_WIDE, f"object {1000 * width:.0f} mm wide "
                                     "across the jaws, wider than the gripper opens")
            lift, why = self._jaw_obstacles(X_WG, width, opening)
            if lift is None:
                continue
            if lift > 0.0:
                X_WG = X_WG.copy()
                X_WG[2, 3] += lift
            return dataclasses.replace(candidate, X_WG=X_WG, width=float(width),
                                       opening=float(opening)), ""
        return None, why

    def _jaw_obstacles(self, X_WG: np.ndarray, width: float,
                       opening: float) -> tuple[float | None, Refused | str]:
        """(how far to raise the grasp, "") for a clear or raisable grasp, else (None, why):
        ``planning.jaw_clearance.jaw_obstacles`` at ``X_WG``."""
        return jaw_obstacles(to_grasp_frame(X_WG, self.cloud.foreign_points),
                             to_grasp_frame(X_WG, self.cloud.target_points), width, opening,
                             self.geometry, self.config, X_WG[2, 3] - self.config.table_z)

    def set_opening(self, opening: float) -> None:
        """Put the fingers at ``opening`` in every copy."""
        from planning.planning_scene import set_gripper_opening

        set_gripper_opening(self.plant, self.plant_context("free"), self.gripper, opening)

