"""``PickCycle``: the pick-and-place state machine as a Drake ``LeafSystem``.

HOME -> PERCEIVE -> PLAN -> APPROACH -> CLOSE -> LIFT -> PLACE -> OPEN -> HOME -> DONE, or
FAILED with a reason. A missed grasp (fingers closed on air after CLOSE, or the target not
rising with the hand in LIFT) goes through RETREAT (open, back off) to PLAN with the next
candidate, at most ``PickConfig.max_retries`` times. The mode, trajectories, candidates and
status are one ``CycleState`` in the Context's abstract state, advanced by a periodic
unrestricted update; the outputs only read it. Planning (IK + path check) runs inside the
update that leaves PLAN, in a scratch ``PlanningScene`` rebuilt from the inputs each time.

Ports -- inputs: ``iiwa.position_measured`` (7), ``wsg.state_measured`` (opening, rate),
``candidates`` (abstract: ``list[GraspCandidate]``, see ``pick_modes.unpack_candidates``),
``body_poses`` (the plant's body poses); outputs: ``iiwa.position`` (7), ``wsg.position``
(1), ``status`` (abstract ``PickStatus``).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from planning.grasp_planner import arm_limits, plan_pick
from planning.pick_modes import (
    CycleState,
    Mode,
    PickConfig,
    PickStatus,
    anchor,
    closed_on_air,
    in_world,
    lift_missed,
    unpack_candidates,
)
from planning.planning_scene import ARM, GRIPPER, PlanningScene
from planning.trajectory import joint_trajectory


class PickCycle(LeafSystem):
    """Pick the target body with the best feasible candidate and drop it into the bin."""

    def __init__(self, plant, scene_graph, planning_diagram, target_body_index: int,
                 config: PickConfig | None = None):
        """``planning_diagram`` is the (station) diagram holding ``plant`` and ``scene_graph``;
        the cycle makes scratch contexts of it to plan. ``target_body_index``: the
        ``BodyIndex`` of the object to pick. These handles are structure only."""
        super().__init__()
        self.set_name("pick_cycle")
        self._config = config or PickConfig()
        self._plant, self._scene_graph, self._diagram = plant, scene_graph, planning_diagram
        self._target = plant.get_body(target_body_index)
        arm = plant.GetModelInstanceByName(ARM)
        self._hand = plant.GetBodyByName("body", plant.GetModelInstanceByName(GRIPPER)).index()
        self._q_home = plant.GetDefaultPositions(arm)
        _, _, self._v_max = arm_limits(plant, arm)
        self._q_in = self.DeclareVectorInputPort("iiwa.position_measured", 7)
        self._wsg_in = self.DeclareVectorInputPort("wsg.state_measured", 2)
        self._cand_in = self.DeclareAbstractInputPort("candidates", AbstractValue.Make([]))
        self._poses_in = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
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
                          Mode.RETREAT: self._retreat}

    @property
    def config(self) -> PickConfig:
        return self._config

    def cycle_state(self, context) -> CycleState:
        """The ``CycleState`` in this system's ``context``."""
        return context.get_abstract_state(self._state).get_value()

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

    def _z(self, context, body_index) -> float:
        return float(self._poses_in.Eval(context)[int(body_index)].translation()[2])

    def _home(self, s: CycleState, context, t: float) -> CycleState | None:
        if s.traj is None:  # the start of the cycle
            return s.to(Mode.PERCEIVE, t) if t >= self._config.start_delay else None
        return s.to(Mode.DONE, t) if s.traj_done(t, self._config.settle) else None

    def _perceive(self, s: CycleState, context, t: float) -> CycleState:
        if not self._cand_in.HasValue(context):
            return self._fail(s, t, "perception: the candidates input is not connected")
        start = time.perf_counter()
        value = self._cand_in.Eval(context)
        candidates, reason = unpack_candidates(value)
        diagnostics = dict(getattr(value, "diagnostics", None) or {})
        status = dataclasses.replace(s.status, n_candidates=len(candidates),
                                     perceive_wall_s=float(diagnostics.get(
                                         "wall_s", time.perf_counter() - start)),
                                     perceived=list(candidates),
                                     perceive_diagnostics=diagnostics)
        if not candidates:
            s = dataclasses.replace(s, status=status)
            return self._fail(s, t, f"perception: {reason or 'no grasp candidates'}")
        X_WO = self._poses_in.Eval(context)[int(self._target.index())]
        return s.to(Mode.PLAN, t, candidates_O=anchor(candidates, X_WO), next_rank=0,
                    status=status)

    def _plan(self, s: CycleState, context, t: float) -> CycleState:
        q, _, _ = self._measured(context)
        poses = self._poses_in.Eval(context)
        scene = PlanningScene.from_measurements(self._diagram, self._plant, self._scene_graph,
                                                q, poses, self._target,
                                                self._config.open_width)
        remaining = in_world(s.candidates_O[s.next_rank:], poses[int(self._target.index())])
        try:
            result = plan_pick(scene, remaining, q, self._config.planner)
        except RuntimeError as err:  # a solver or query error is a failed plan, not a crash
            return self._fail(s, t, f"planning error: {err}")
        status = dataclasses.replace(s.status, plan_wall_s=s.status.plan_wall_s + result.wall_s)
        if not result.success:
            return self._fail(dataclasses.replace(s, status=status), t, result.reason)
        rank = s.next_rank + result.chosen
        status = dataclasses.replace(status, candidate_rank=rank)
        return s.to(Mode.APPROACH, t, plan=result.plan, traj=result.plan.approach, traj_t0=t,
                    next_rank=rank + 1, status=status)

    def _approach(self, s: CycleState, context, t: float) -> CycleState | None:
        if s.traj_done(t, self._config.settle):
            return s.to(Mode.CLOSE, t, gripper=0.0)
        return None

    def _close(self, s: CycleState, context, t: float) -> CycleState | None:
        _, opening, rate = self._measured(context)
        dt, cfg = t - s.mode_t0, self._config
        if dt < cfg.close_min or (abs(rate) > cfg.close_rate and dt < cfg.close_max):
            return None
        if closed_on_air(opening, s.plan.candidate.width, cfg):
            return self._miss(s, context, t, f"fingers closed on air (opening "
                                             f"{1000 * opening:.1f} mm after CLOSE)")
        z0 = (self._z(context, self._target.index()), self._z(context, self._hand))
        return s.to(Mode.LIFT, t, traj=s.plan.lift, traj_t0=t, lift_z0=z0)

    def _lift(self, s: CycleState, context, t: float) -> CycleState | None:
        if not s.traj_done(t, self._config.settle):
            return None
        _, opening, _ = self._measured(context)
        rise = self._z(context, self._target.index()) - s.lift_z0[0]
        hand = self._z(context, self._hand) - s.lift_z0[1]
        if lift_missed(rise, hand, self._config) or closed_on_air(
                opening, s.plan.candidate.width, self._config):
            return self._miss(s, context, t, f"target rose {100 * rise:.1f} cm of the hand's "
                                             f"{100 * hand:.1f} cm during LIFT")
        return s.to(Mode.PLACE, t, traj=s.plan.place, traj_t0=t)

    def _place(self, s: CycleState, context, t: float) -> CycleState | None:
        if s.traj_done(t, self._config.settle):
            return s.to(Mode.OPEN, t, gripper=self._config.open_width)
        return None

    def _open(self, s: CycleState, context, t: float) -> CycleState | None:
        if t - s.mode_t0 < self._config.open_time:
            return None
        home = self._move(s.command(t), self._q_home)
        return s.to(Mode.HOME, t, traj=home, traj_t0=t)

    def _retreat(self, s: CycleState, context, t: float) -> CycleState | None:
        if t - s.mode_t0 < self._config.open_time or not s.traj_done(t, 0.0):
            return None
        return s.to(Mode.PLAN, t)

    # -- helpers ---------------------------------------------------------------------------
    def _move(self, q_from: np.ndarray, q_to: np.ndarray, speed_scale: float | None = None):
        cfg = self._config.planner
        scale = cfg.speed_scale if speed_scale is None else speed_scale
        return joint_trajectory([q_from, q_to], self._v_max * scale,
                                np.full(7, cfg.accel_limit))

    def _miss(self, s: CycleState, context, t: float, why: str) -> CycleState:
        """Record a missed grasp; RETREAT for a retry, or FAILED when the budget is spent."""
        status = dataclasses.replace(s.status, misses=[*s.status.misses, why])
        s = dataclasses.replace(s, status=status, gripper=self._config.open_width)
        if s.status.retries >= self._config.max_retries:
            return self._fail(s, t, f"missed grasp: {why}; {s.status.retries} retries used")
        if s.next_rank >= len(s.candidates_O):
            return self._fail(s, t, f"missed grasp: {why}; no candidates left")
        status = dataclasses.replace(status, retries=status.retries + 1)
        if s.mode == Mode.CLOSE:  # back off along the approach before planning again
            back = self._move(s.command(t), s.plan.q["pregrasp"],
                              self._config.planner.approach_speed_scale)
            return s.to(Mode.RETREAT, t, traj=back, traj_t0=t, status=status)
        return s.to(Mode.RETREAT, t, status=status)

    @staticmethod
    def _fail(s: CycleState, t: float, reason: str) -> CycleState:
        status = dataclasses.replace(s.status, reason=reason)
        return s.to(Mode.FAILED, t, status=status)
