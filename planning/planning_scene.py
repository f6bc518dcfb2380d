"""A scratch copy of the station's plant + SceneGraph state with the planner's collision filters.

The planner never touches the simulation context: it clones it (or builds a fresh one from
measurements) and applies SceneGraph *context* collision filters to the clones. Geometry is
split into robot (arm + gripper), the target, the other free objects and the static fixtures
(table, bin). Pairs that already touch in a settled scene (object on table, occluder on target)
are filtered so that only what the robot can change is checked. Three filtered copies:

* ``free``  -- robot vs everything (target included): pregrasp IK, the approach path.
* ``grasp`` -- as ``free`` but gripper-target excluded: grasp and lift IK, the lift path.
* ``carry`` -- the target travels with the hand (gripper-target excluded, target vs the static
  fixtures and the arm checked): place IK (target parked out of the way) and the place path.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Role
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex

from perception.grasp import GraspCandidate
from perception.gripper_model import default_gripper

ARM = "iiwa"
GRIPPER = "wsg"
GRASP_FRAME = "grasp_frame"
PARK = RigidTransform([5.0, -5.0, -3.0])  # far from every fixture
KINDS = ("free", "grasp", "carry")
RESTING_GAP = 0.003  # m: an object this near the target and above it lies on it


class PlanningScene:
    """Filtered planning copies of one scene state (see the module docstring)."""

    def __init__(self, diagram, plant, scene_graph, root_context, target_body,
                 open_width: float | None = None):
        """``root_context``: a context of ``diagram`` (which holds ``plant`` and
        ``scene_graph``) with the scene's current positions; it is cloned, never modified."""
        self.diagram, self.plant, self.scene_graph = diagram, plant, scene_graph
        self.target = target_body
        self.open_width = open_width or default_gripper().open_width
        self.arm = plant.GetModelInstanceByName(ARM)
        self.gripper = plant.GetModelInstanceByName(GRIPPER)
        self.grasp_frame = plant.GetFrameByName(GRASP_FRAME, self.gripper)
        base = root_context.Clone()
        set_gripper_opening(plant, diagram.GetMutableSubsystemContext(plant, base),
                            self.gripper, self.open_width)
        self.X_WO = self.target.EvalPoseInWorld(diagram.GetSubsystemContext(plant, base))
        gripper, objects, static = self._classify()
        target = plant.CollectRegisteredGeometries([self.target])
        env = _union(plant, objects + static + [self.target])
        self._base = base  # unfiltered: what touches what (``target_covered``)
        self._objects = objects
        self._roots = {}
        for kind in KINDS:
            ctx = base.Clone()
            decl = CollisionFilterDeclaration()
            if kind == "carry":
                decl.ExcludeWithin(_union(plant, objects + static))
                decl.ExcludeBetween(target, _union(plant, objects))
            else:
                decl.ExcludeWithin(env)
            if kind != "free":
                decl.ExcludeBetween(plant.CollectRegisteredGeometries(gripper), target)
            scene_graph.collision_filter_manager(
                diagram.GetMutableSubsystemContext(scene_graph, ctx)).Apply(decl)
            self._roots[kind] = ctx
        self.park_target("carry")

    @classmethod
    def from_measurements(cls, diagram, plant, scene_graph, q_arm: np.ndarray, body_poses,
                          target_body, open_width: float | None = None) -> PlanningScene:
        """A scene rebuilt from measured arm joints and the plant's body poses (a list of
        ``RigidTransform`` indexed by ``BodyIndex``) in a fresh context of ``diagram``."""
        root = diagram.CreateDefaultContext()
        ctx = diagram.GetMutableSubsystemContext(plant, root)
        plant.SetPositions(ctx, plant.GetModelInstanceByName(ARM), np.asarray(q_arm))
        for index in plant.GetFloatingBaseBodies():
            plant.SetFreeBodyPose(ctx, plant.get_body(index), body_poses[int(index)])
        return cls(diagram, plant, scene_graph, root, target_body, open_width)

    def _classify(self) -> tuple[list, list, list]:
        """(gripper bodies, other free objects, static non-robot bodies)."""
        plant = self.plant
        gripper, objects, static = [], [], []
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            if body.model_instance() == self.gripper:
                gripper.append(body)
            elif body.model_instance() == self.arm:
                continue
            elif body.index() == self.target.index():
                continue
            elif body.is_floating_base_body():
                objects.append(body)
            else:
                static.append(body)
        return gripper, objects, static

    def target_covered(self) -> bool:
        """Whether another object lies on the target (ground truth): one within
        ``RESTING_GAP`` of it whose closest point is above the target's (the direction
        between them within 60 deg of vertical). A firm grip would lift it along."""
        sg_ctx = self.diagram.GetSubsystemContext(self.scene_graph, self._base)
        query = self.scene_graph.get_query_output_port().Eval(sg_ctx)
        inspector = query.inspector()
        target = set(inspector.GetGeometries(self.plant.GetBodyFrameIdOrThrow(
            self.target.index()), Role.kProximity))
        others = [g for body in self._objects for g in inspector.GetGeometries(
            self.plant.GetBodyFrameIdOrThrow(body.index()), Role.kProximity)]
        for a in target:
            for b in others:
                try:
                    pair = query.ComputeSignedDistancePairClosestPoints(a, b)
                except RuntimeError:  # a shape pair Drake has no signed distance for
                    continue
                if pair.distance < RESTING_GAP and -pair.nhat_BA_W[2] > 0.5:
                    return True
        return False

    def grasp_check(self, candidate: GraspCandidate) -> tuple[GraspCandidate | None, str]:
        """(candidate, "") to plan, or (None, why not): the ground-truth scene leaves every
        candidate to the IK and path checks (a sensed scene looks at the jaws first)."""
        return candidate, ""

    def set_opening(self, opening: float) -> None:
        """Put the fingers at ``opening`` in every filtered copy."""
        for kind in KINDS:
            set_gripper_opening(self.plant, self.plant_context(kind), self.gripper, opening)

    def root(self, kind: str):
        """The filtered root context of ``kind`` (``free``, ``grasp`` or ``carry``)."""
        return self._roots[kind]

    def plant_context(self, kind: str):
        """The plant's (mutable) context inside the filtered copy ``kind``."""
        return self.diagram.GetMutableSubsystemContext(self.plant, self._roots[kind])

    def arm_positions(self, kind: str = "free") -> np.ndarray:
        """The arm's joint positions in copy ``kind``."""
        return self.plant.GetPositions(self.plant_context(kind), self.arm)

    def park_target(self, kind: str) -> None:
        """Move the target far away in copy ``kind`` (so fixed-object IK ignores it)."""
        self.plant.SetFreeBodyPose(self.plant_context(kind), self.target, PARK)

    def hand_pose(self, kind: str, q_arm: np.ndarray) -> RigidTransform:
        """X_WG of the grasp frame for arm joints ``q_arm`` (sets them in copy ``kind``)."""
        ctx = self.plant_context(kind)
        self.plant.SetPositions(ctx, self.arm, q_arm)
        return self.plant.CalcRelativeTransform(ctx, self.plant.world_frame(), self.grasp_frame)

    def first_collision(self, kind: str, q_samples: np.ndarray,
                        X_GO: RigidTransform | None = None, allowed_depth: float = 0.0,
                        carried: np.ndarray | None = None) -> tuple[int, str] | None:
        """(sample index, "A vs B") of the first colliding configuration, or None.

        With ``X_GO`` the target is carried: it is put at X_WG(q) X_GO at every sample.
        Penetrations up to ``allowed_depth`` (m) are tolerated (grazing contact).
        ``carried`` (a sensed scene's estimated target points) is unused: the body is whole.
        """
        ctx = self.plant_context(kind)
        sg_ctx = self.diagram.GetSubsystemContext(self.scene_graph, self._roots[kind])
        port = self.scene_graph.get_query_output_port()
        try:
            for i, q in enumerate(q_samples):
                X_WG = self.hand_pose(kind, q)
                if X_GO is not None:
                    self.plant.SetFreeBodyPose(ctx, self.target, X_WG @ X_GO)
                hit = self.penetration(port.Eval(sg_ctx), allowed_depth)
                if hit is not None:
                    return i, hit
        finally:
            if X_GO is not None:
                self.park_target(kind)
        return None

    def whole_target(self) -> tuple[RigidTransform, None]:
        """(X_WO, None): the target's pose; its body is whole (a sensed scene estimates its
        hidden part, ``SensedPlanningScene.whole_target``)."""
        return self.X_WO, None

    def penetration(self, query, allowed_depth: float = 0.0) -> str | None:
        """"A vs B" of the deepest penetrating pair of ``query`` (a QueryObject) when it is
        deeper than ``allowed_depth``, else None."""
        if not query.HasCollisions():
            return None
        deepest = max(query.ComputePointPairPenetration(), key=lambda p: p.depth, default=None)
        if deepest is None or deepest.depth > allowed_depth:
            return self._describe(deepest, query)
        return None

    def closest(self, kind: str, q_arm: np.ndarray, max_distance: float):
        """The closest unfiltered pair within ``max_distance`` at arm joints ``q_arm``:
        (signed distance, "A vs B", whether the gripper is one of them), or None."""
        self.hand_pose(kind, q_arm)
        query = self.scene_graph.get_query_output_port().Eval(
            self.diagram.GetSubsystemContext(self.scene_graph, self._roots[kind]))
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(max_distance)
        if not pairs:
            return None
        p = min(pairs, key=lambda pair: pair.distance)
        bodies = [self._body(query, gid) for gid in (p.id_A, p.id_B)]
        return (p.distance, self._names(bodies, -p.distance),
                any(b.model_instance() == self.gripper for b in bodies))

    def _describe(self, deepest, query) -> str:
        if deepest is None:
            return "collision"
        bodies = [self._body(query, gid) for gid in (deepest.id_A, deepest.id_B)]
        return self._names(bodies, deepest.depth)

    def _body(self, query, geometry_id):
        return self.plant.GetBodyFromFrameId(query.inspector().GetFrameId(geometry_id))

    def _names(self, bodies: list, depth: float) -> str:
        a, b = (f"{self.plant.GetModelInstanceName(x.model_instance())}::{x.name()}"
                for x in bodies)
        return f"{a} vs {b} ({1000 * depth:.1f} mm deep)"


def set_gripper_opening(plant, plant_context, gripper, opening: float) -> None:
    """Put the fingers symmetric at ``opening`` (m) in ``plant_context``."""
    plant.GetJointByName("left_finger_sliding_joint", gripper).set_translation(
        plant_context, -0.5 * opening)
    plant.GetJointByName("right_finger_sliding_joint", gripper).set_translation(
        plant_context, 0.5 * opening)


def _union(plant, bodies: list) -> GeometrySet:
    return plant.CollectRegisteredGeometries(bodies) if bodies else GeometrySet()
