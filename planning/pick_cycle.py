"""``PickCycle``: the pick-and-place state machine as a Drake ``LeafSystem``.

HOME -> PERCEIVE -> PLAN -> APPROACH -> CLOSE -> LIFT -> PLACE -> OPEN -> HOME -> DONE, or
FAILED with a reason. With ``PickConfig.max_pushes`` > 0 (sensed planning only), a PLAN whose
every grasp is refused with a jaw landing on a touching neighbour slides the object out of
its row instead (PUSH, ``planning.push_planner``), then RESET and PERCEIVE again. A missed
grasp (fingers closed on air after CLOSE, or closing further during LIFT or PLACE: the
object slid out) goes through RETREAT (open, back off) and RESET (home, out of the camera's
view) to PERCEIVE again from a new image, at most ``PickConfig.max_retries`` times;
candidates that repeat a missed grasp are skipped. A hand first seen empty during the carry
where a body let go would fall into the bin released the object into it: placed
(``PickStatus.released_over_bin``), not missed. The mode, trajectories, candidates, sensed
cloud and status are one ``CycleState`` in the Context's abstract state, advanced by a
periodic unrestricted update; the outputs only read it.

Two planning sources, one planner:

* **sensed** (every perception method): the cycle sees what a real cell has -- the camera's
  depth image and pose, the arm's and gripper's measured state and the static cell from the
  model files. PLAN builds a ``SensedPlanningScene`` from the depth cloud of the last
  PERCEIVE. There is no input that carries object poses.
* **truth** (the oracle only): a ``body_poses`` input; PLAN builds the ground-truth
  ``PlanningScene`` from the plant's body poses.

PLAN calls the cycle's ``planner`` (``planning.planner.GraspPlanner``; default
``planning.grasp_planner.plan_pick``).

Ports -- inputs: ``iiwa.position_measured`` (7), ``wsg.state_measured`` (opening, rate),
``observation`` (abstract ``perception.observation.GraspObservation``: the grasp-source
contract; a ``GraspDetections`` or a plain ``list[GraspCandidate]`` is accepted too),
sensed: ``depth_image`` (ImageDepth32F), ``X_WC`` (camera pose); truth: ``body_poses``.
Outputs: ``iiwa.position`` (7), ``wsg.position`` (1), ``status`` (abstract ``PickStatus``).
The sensed cloud marks the target from the observation's ``outline``, ``pixels`` and
``depth``; an observation without an outline is marked from its candidates' jaw rectangles
(``perception.observation.target_region``).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from perception.observation import GraspObservation, as_observation, target_region
from perception.scene_cloud import Workspace, sense_cloud
from planning.cell_model import bin_box
from planning.grasp_planner import arm_limits, plan_pick
from planning.pick_modes import (
    CycleState,
    Mode,
    PickConfig,
    PickStatus,
    closed_on_air,
    slipped,
    untried,
)
from planning.planner import GraspPlanner
from planning.planning_scene import ARM, GRASP_FRAME, GRIPPER, PlanningScene
from planning.push_planner import PushPlan, needs_push, plan_push
from planning.refusals import Failure
from planning.sensed_scene import SensedPlanningScene, SensedSceneConfig
from planning.trajectory import joint_trajectory


class PickCycle(LeafSystem):
    """Pick the detected target with the best feasible candidate and drop it into the bin."""

    def __init__(self, plant, scene_graph, planning_diagram, config: PickConfig | None = None,
                 *, intrinsics: np.ndarray | None = None, workspace: Workspace | None = None,
                 truth_target_index=None, planner: GraspPlanner | None = None):
        """``planning_diagram`` is the (station) diagram holding ``plant`` and ``scene_graph``;
        the cycle makes scratch contexts of it to plan. Sensed planning (the default) needs
        the camera's ``intrinsics`` (3x3 K) and crops its cloud to ``workspace``; only the
        oracle passes ``truth_target_index`` (the target's ``BodyIndex``), which replaces
        the camera inputs by ``body_poses``. These handles are structure only.
        ``planner``: what PLAN calls (``planning.planner.GraspPlanner``; default
        ``plan_pick``)."""
        super().__init__()
        self.set_name("pick_cycle")
        self._config = config or PickConfig()
        self._planner: GraspPlanner = planner or plan_pick
        self._plant, self._scene_graph, self._diagram = plant, scene_graph, planning_diagram
        arm = self._arm = plant.GetModelInstanceByName(ARM)
        self._grasp_frame = plant.GetFrameByName(GRASP_FRAME,
                                                 plant.GetModelInstanceByName(GRIPPER))
        self._bin = bin_box(plant, scene_graph)
        self._q_home = plant.GetDefaultPositions(arm)
        _, _, self._v_max = arm_limits(plant, arm)
        self._q_in = self.DeclareVectorInputPort("iiwa.position_measured", 7)
        self._wsg_in = self.DeclareVectorInputPort("wsg.state_measured", 2)
        self._obs_in = self.DeclareAbstractInputPort("observation",
                                                     AbstractValue.Make(GraspObservation()))
        self._truth = truth_target_index is not None
        if self._truth:
            self._target = plant.get_body(truth_target_index)
            self._poses_in = self.DeclareAbstractInputPort(
                "body_poses", plant.get_body_poses_output_port().Allocate())
        else:
            if intrinsics is None or workspace is None:
                raise ValueError("a sensed PickCycle needs the camera intrinsics and the "
                                 "cloud's crop box (planning.run_pick.station_workspace)")
            self._K = np.asarray(intrinsics, float).reshape(3, 3)
            self._workspace = workspace
            self._depth_in = self.DeclareAbstractInputPort("depth_image",
                                                           AbstractValue.Make(ImageDepth32F()))
            self._camera_in = self.DeclareAbstractInputPort("X_WC",
                                                            AbstractValue.Make(RigidTransform()))
        initial = CycleState(q_hold=self._q_home.copy(), gripper=self._config.open_width)
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        deps = {self.time_ticket(), self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort("iiwa.position", 7, self._calc_arm,
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("wsg.position", 1, self._calc_gripper,
                                     prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(PickStatus("HOME")),
                                       self._calc_status,
                                       prerequisites_of_calc={
                                           self.abstract_state_ticket(self._state)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._config.period, 0.0, self._update)
        self._handlers = {Mode.HOME: self._home, Mode.PERCEIVE: self._perceive,
                          Mode.PLAN: self._plan, Mode.APPROACH: self._approach,
                          Mode.CLOSE: self._close, Mode.LIFT: self._lift,
                          Mode.PLACE: self._place, Mode.OPEN: self._open,
                          Mode.RETREAT: self._retreat, Mode.RESET: self._reset,
                          Mode.PUSH: self._push}

    @property
    def config(self) -> PickConfig:
        return self._config

    @property
    def plant(self):
        """The plant it plans with (a sensed cycle's: the static cell's, no free body)."""
        return self._plant

    @property
    def planner(self) -> GraspPlanner:
        """What PLAN calls."""
        return self._planner

    @property
    def uses_truth(self) -> bool:
        """True for the oracle's cycle (plans on the plant's body poses)."""
        return self._truth

    def cycle_state(self, context) -> CycleState:
        """The ``CycleState`` in this system's ``context``."""
        return context.get_abstract_state(self._state).get_value()

    def reset(self, context, keep_missed: bool = False) -> None:
        """Start a new pick in ``context`` (this system's): a fresh ``CycleState`` that looks
        again from HOME; an arm away from home (a failed cycle) first moves there (RESET).
        ``keep_missed``: the grasps that missed so far stay remembered (not repeated)."""
        t = context.get_time()
        old = self.cycle_state(context)
        q = old.command(t)
        fresh = CycleState(q_hold=self._q_home.copy(), gripper=self._config.open_width,
                           missed=list(old.missed) if keep_missed else [])
        if q is not None and not np.allclose(q, self._q_home, atol=1e-3):
            fresh = fresh.to(Mode.RESET, t, traj=self._move(q, self._q_home), traj_t0=t)
        context.get_mutable_abstract_state(self._state).set_value(fresh)

    # -- outputs ---------------------------------------------------------------------------
    def _calc_arm(self, context, output) -> None:
        output.SetFromVector(self.cycle_state(context).command(context.get_time()))

    def _calc_gripper(self, context, output) -> None:
        output.SetFromVector([self.cycle_state(context).gripper])

    def _calc_status(self, context, output) -> None:
        output.set_value(self.cycle_state(context).status)

    # -- the update ------------------------------------------------------------------------
    def _update(self, context, state) -> None:
        s = self.cycle_state(context)
        handler = self._handlers.get(s.mode)
        new = handler(s, context, context.get_time()) if handler else None
        if new is not None:
            state.get_mutable_abstract_state(self._state).set_value(new)

    def _measured(self, context) -> tuple[np.ndarray, float, float]:
        """(arm joints, finger opening, opening rate)."""
        wsg = self._wsg_in.Eval(context)
        return np.asarray(self._q_in.Eval(context)), float(wsg[0]), float(wsg[1])

    def _home(self, s: CycleState, context, t: float) -> CycleState | None:
        if s.traj is None:  # the start of the cycle
            return s.to(Mode.PERCEIVE, t) if t >= self._config.start_delay else None
        return s.to(Mode.DONE, t) if s.traj_done(t, self._config.settle) else None

    def _perceive(self, s: CycleState, context, t: float) -> CycleState:
        if not self._obs_in.HasValue(context):
            return self._fail(s, t, "perception: the observation input is not connected",
                              Failure.PERCEPTION)
        start = time.perf_counter()
        obs = as_observation(self._obs_in.Eval(context))
        candidates = list(obs.candidates)
        wall = float(obs.wall_s if obs.wall_s is not None else time.perf_counter() - start)
        first = s.status.perceptions == 0
        status = dataclasses.replace(
            s.status, n_candidates=len(candidates) if first else s.status.n_candidates,
            perceive_wall_s=s.status.perceive_wall_s + wall,
            perceived=list(candidates) if first else s.status.perceived,
            perceive_diagnostics=dict(obs.diagnostics) if first else
            s.status.perceive_diagnostics,
            observation=obs if first else s.status.observation,
            perceptions=s.status.perceptions + 1,
            perceive_times=[*s.status.perceive_times, t],
            last_target=obs.target)
        ranks = untried(candidates, s.missed, self._config)
        candidates = [candidates[r] for r in ranks]
        if not candidates:
            s = dataclasses.replace(s, status=status)
            why = obs.reason or ("no grasp candidates" if not s.missed else
                                 "every candidate repeats a grasp that missed")
            return self._fail(s, t, f"perception: {why}", Failure.PERCEPTION)
        cloud = None if self._truth else self._sense(context, obs)
        return s.to(Mode.PLAN, t, candidates=candidates, ranks=ranks, cloud=cloud, next_rank=0,
                    status=status)

    def _sense(self, context, obs: GraspObservation):
        """The cloud of the current depth image, target points from the observation."""
        depth = np.asarray(self._depth_in.Eval(context).data)[:, :, 0]
        X_WC = self._camera_in.Eval(context).GetAsMatrix4()
        outline, seeds, target_depth = target_region(obs, self._K, X_WC)
        return sense_cloud(depth, self._K, X_WC, self._workspace, outline, target_depth,
                           seeds=seeds)

    def planning_scene(self, context, cloud=None) -> PlanningScene:
        """The scene PLAN uses in ``context``: sensed from ``cloud`` or, for the oracle,
        the ground truth of the plant's body poses."""
        q, _, _ = self._measured(context)
        if self._truth:
            return PlanningScene.from_measurements(
                self._diagram, self._plant, self._scene_graph, q, self._poses_in.Eval(context),
                self._target, self._config.open_width)
        shed = 0.0 if self._config.firm_under_cover else self._config.shed_offset
        return SensedPlanningScene(self._diagram, self._plant, self._scene_graph, q, cloud,
                                   self._config.open_width, SensedSceneConfig(shed_offset=shed))

    def _plan(self, s: CycleState, context, t: float) -> CycleState:
        q, _, _ = self._measured(context)
        try:
            scene = self.planning_scene(context, s.cloud)
            result = self._planner(scene, s.candidates[s.next_rank:], q, self._config.planner)
        except RuntimeError as err:  # a solver or query error is a failed plan, not a crash
            return self._fail(s, t, f"planning error: {err}", Failure.PLANNING_ERROR)
        status = dataclasses.replace(s.status, plan_wall_s=s.status.plan_wall_s + result.wall_s)
        if not result.success:
            s = dataclasses.replace(s, status=status)
            if (not self._truth and len(status.pushes) < self._config.max_pushes
                    and needs_push(result.failures)):
                push = plan_push(scene, q, self._config.planner)
                if isinstance(push, PushPlan):
                    status = dataclasses.replace(status, pushes=[*status.pushes,
                                                                 push.describe()])
                    return s.to(Mode.PUSH, t, traj=push.trajectory, traj_t0=t, gripper=0.0,
                                status=status)
                return self._fail(s, t, f"{result.reason}; {push}", Failure.NO_PUSH)
            return self._fail(s, t, result.reason, Failure.NO_FEASIBLE_GRASP)
        rank = s.next_rank + result.chosen
        status = dataclasses.replace(status, candidate_rank=s.ranks[rank],
                                     grasp_source=result.plan.candidate.source,
                                     raised_carries=status.raised_carries
                                     + (result.plan.carry_raise > 0.0))
        opening = result.plan.candidate.opening or self._config.open_width
        squeeze = self._config.firm_squeeze
        if squeeze > 0 and not self._config.firm_under_cover and scene.target_covered():
            squeeze = 0.0  # a firm grip would carry what lies on the target along
        return s.to(Mode.APPROACH, t, plan=result.plan, traj=result.plan.approach, traj_t0=t,
                    next_rank=rank + 1, status=status, gripper=opening, squeeze=squeeze)

    def _approach(self, s: CycleState, context, t: float) -> CycleState | None:
        if s.traj_done(t, self._config.settle):
            status = dataclasses.replace(s.status,
                                         firm_grips=s.status.firm_grips + (s.squeeze > 0))
            return s.to(Mode.CLOSE, t, gripper=-s.squeeze, status=status)
        return None

    def _close(self, s: CycleState, context, t: float) -> CycleState | None:
        _, opening, rate = self._measured(context)
        dt, cfg = t - s.mode_t0, self._config
        if dt < cfg.close_min or (abs(rate) > cfg.close_rate and dt < cfg.close_max):
            return None
        if closed_on_air(opening, s.plan.candidate.width, cfg):
            return self._miss(s, context, t, f"fingers closed on air (opening "
                                             f"{1000 * opening:.1f} mm after CLOSE)")
        return s.to(Mode.LIFT, t, traj=s.plan.lift, traj_t0=t, grip_opening=opening)

    def _lift(self, s: CycleState, context, t: float) -> CycleState | None:
        if not s.traj_done(t, self._config.settle):
            return None
        return self._dropped(s, context, t, "LIFT") or s.to(Mode.PLACE, t, traj=s.plan.place,
                                                            traj_t0=t, over_bin=None)

    def _place(self, s: CycleState, context, t: float) -> CycleState | None:
        if not s.traj_done(t, self._config.settle):
            return None if s.descending else self._watch_release(s, context)
        if s.descending:  # lowered into the bin: what left the hand on the way down is in it
            return s.to(Mode.OPEN, t, gripper=self._config.open_width, descending=False)
        if s.over_bin and self._slid_out(s, context):  # it fell from the hand into the bin
            status = dataclasses.replace(s.status, released_over_bin=True)
            return s.to(Mode.OPEN, t, gripper=self._config.open_width, status=status)
        dropped = self._dropped(s, context, t, "PLACE")
        if dropped is not None:
            return dropped
        if s.plan.descent is not None:  # held over the bin at the raised height: lower it
            return s.to(Mode.PLACE, t, traj=s.plan.descent, traj_t0=t, descending=True)
        return s.to(Mode.OPEN, t, gripper=self._config.open_width)

    def _watch_release(self, s: CycleState, context) -> CycleState | None:
        """During the carry: the first time the hand is seen empty, remember whether the
        object, falling from there, lands inside the bin."""
        if s.over_bin is not None or not self._slid_out(s, context):
            return None
        return dataclasses.replace(s, over_bin=self._lands_in_bin(s, context))

    def _lands_in_bin(self, s: CycleState, context) -> bool:
        """Whether a body let go at the measured grasp frame, moving with the carry's
        commanded velocity, falls to the bin's floor ``release_margin`` inside its walls
        (the bin from the model files, ``planning.cell_model.bin_box``)."""
        if self._config.release_margin is None:
            return False
        t, dt, q = context.get_time(), self._config.period, self._measured(context)[0]
        p = self._grasp_position(q)
        v = (self._grasp_position(q + s.command(t + dt) - s.command(t)) - p) / dt
        fall = np.sqrt(2.0 * max(p[2] - self._bin.floor_z, 0.0) / 9.81)  # s to the floor
        return self._bin.covers(p + v * fall, self._config.release_margin)

    def _grasp_position(self, q: np.ndarray) -> np.ndarray:
        """The grasp frame's origin in the world at arm joints ``q``."""
        plant_context = self._plant.CreateDefaultContext()
        self._plant.SetPositions(plant_context, self._arm, q)
        return self._grasp_frame.CalcPoseInWorld(plant_context).translation()

    def _slid_out(self, s: CycleState, context) -> bool:
        """Whether the measured opening says the hand no longer holds the object."""
        _, opening, _ = self._measured(context)
        return slipped(opening, s.grip_opening, self._config) or closed_on_air(
            opening, s.plan.candidate.width, self._config)

    def _dropped(self, s: CycleState, context, t: float, stage: str) -> CycleState | None:
        """A miss when the measured opening says the object slid out during ``stage``."""
        if not self._slid_out(s, context):
            return None
        _, opening, _ = self._measured(context)
        return self._miss(s, context, t, f"the object slid out during {stage} (opening "
                                         f"{1000 * s.grip_opening:.1f} -> "
                                         f"{1000 * opening:.1f} mm)")

    def _open(self, s: CycleState, context, t: float) -> CycleState | None:
        if t - s.mode_t0 < self._config.open_time:
            return None
        home = self._move(s.command(t), self._q_home)
        return s.to(Mode.HOME, t, traj=home, traj_t0=t)

    def _retreat(self, s: CycleState, context, t: float) -> CycleState | None:
        if t - s.mode_t0 < self._config.open_time or not s.traj_done(t, 0.0):
            return None
        home = self._move(s.command(t), self._q_home)
        return s.to(Mode.RESET, t, traj=home, traj_t0=t)

    def _push(self, s: CycleState, context, t: float) -> CycleState | None:
        """The push done (the gripper above the object's new place): home, look again."""
        if not s.traj_done(t, self._config.settle):
            return None
        home = self._move(s.command(t), self._q_home)
        return s.to(Mode.RESET, t, traj=home, traj_t0=t, gripper=self._config.open_width)

    def _reset(self, s: CycleState, context, t: float) -> CycleState | None:
        """Home (out of the camera's view), then look again: a new image, a new detection."""
        if not s.traj_done(t, self._config.settle):
            return None
        return s.to(Mode.PERCEIVE, t, candidates=[], cloud=None, plan=None)

    # -- helpers ---------------------------------------------------------------------------
    def _move(self, q_from: np.ndarray, q_to: np.ndarray, speed_scale: float | None = None):
        cfg = self._config.planner
        scale = cfg.speed_scale if speed_scale is None else speed_scale
        return joint_trajectory([q_from, q_to], self._v_max * scale,
                                np.full(7, cfg.accel_limit))

    def _miss(self, s: CycleState, context, t: float, why: str) -> CycleState:
        """Record a missed grasp; RETREAT for a retry (re-perceiving from a new image), or
        FAILED when the budget is spent. The missed grasp's pose is remembered so that a
        new detection that repeats it is skipped."""
        status = dataclasses.replace(s.status, misses=[*s.status.misses, why])
        missed = [*s.missed, np.asarray(s.plan.candidate.X_WG, float)]
        s = dataclasses.replace(s, status=status, gripper=self._config.open_width,
                                missed=missed)
        if s.status.retries >= self._config.max_retries:
            return self._fail(s, t, f"missed grasp: {why}; {s.status.retries} retries used",
                              Failure.MISSED)
        status = dataclasses.replace(status, retries=status.retries + 1)
        if s.mode == Mode.CLOSE:  # back off along the approach before planning again
            back = self._move(s.command(t), s.plan.q["pregrasp"],
                              self._config.planner.approach_speed_scale)
            return s.to(Mode.RETREAT, t, traj=back, traj_t0=t, status=status)
        return s.to(Mode.RETREAT, t, status=status)

    @staticmethod
    def _fail(s: CycleState, t: float, reason: str, failure: Failure) -> CycleState:
        status = dataclasses.replace(s.status, reason=reason, failure=failure)
        return s.to(Mode.FAILED, t, status=status)
