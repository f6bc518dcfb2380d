"""A box held at one end pivots in the pads and is carried hanging: the carry goes higher.

The YCB sugar box lying flat (170 mm long, 0.514 kg), grasped across its 87 mm width 34 mm
from its centre, turns about the closing axis as it is lifted with the station's weak grip
and hangs from the pads. Carried at the plan's height its low end catches the bin's wall
and the box is knocked out of the hand ("slid out during PLACE"); the planner checks the
place path with the box hanging too and goes up first.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from ycb_marks import needs_ycb

from perception.grasp import GraspCandidate
from planning.carry_clearance import SWING, hanging_pose
from planning.grasp_planner import GraspPlan, PlannerConfig, plan_grasp
from planning.pick_cycle import PickCycle
from planning.pick_modes import CycleState, Failure, Mode, PickConfig
from planning.planning_scene import PlanningScene
from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.scenario import load_scenario, with_object_set
from station.sim.scene_spec import PlacedObject, SceneSpec
from station.testing import fix_inputs, place, run_cycle, sensed_scene, staged_station
from station.truth.oracle import top_down_rotation

SUGAR = "004_sugar_box"
THICK = 0.0391  # m: the sugar box's collision box is 86.7 x 170.3 x 39.1 mm
YAW, OFFSET = -1.86, 0.034  # its long axis's heading; the grasp's distance from its centre


def test_the_hanging_pose_puts_the_centre_below_the_closing_axis():
    R_WG = top_down_rotation(np.array([1.0, 0.0]))  # G.y (the approach) points down
    X_GO = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.0, 0.006, -0.034])
    hang = hanging_pose(X_GO, R_WG)
    lever = math.hypot(0.006, 0.034)
    np.testing.assert_allclose(hang.translation(), [0.0, lever + SWING, 0.0], atol=1e-12)
    # a rotation about the closing axis: the object's own x axis keeps its x component
    np.testing.assert_allclose(hang.rotation().matrix()[0], X_GO.rotation().matrix()[0],
                               atol=1e-12)
    assert hanging_pose(RigidTransform([0.02, 0.004, 0.003]), R_WG) is None  # on the axis
    vertical = RotationMatrix(np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]))  # G.x = world z
    assert hanging_pose(X_GO, vertical) is None


def test_a_sensed_target_half_under_a_book_is_whole_from_its_outline():
    """The camera sees the cereal box's -x half (a book lies over the rest): the visible
    model's centre is 35 mm off, the footprint of the matched outline puts it back."""
    box = get_object("cereal_box").extents()  # 190 x 80 x 50 mm
    station = staged_station(place("cereal_box", (0.6, 0.0)),
                             place("book", (0.67, 0.0), yaw=np.pi / 2, lift=box[2] + 0.002))
    scene, found = sensed_scene(station, "cereal_box")
    assert found.reason is None
    visible = scene.cloud.target_points
    assert visible[:, 0].max() < 0.6 + 0.04  # the book hides x > 0.625
    assert scene.X_WO.translation()[0] < 0.6 - 0.025
    X_WO, whole = scene.whole_target()
    np.testing.assert_allclose(X_WO.translation()[:2], [0.6, 0.0], atol=0.01)
    extent = whole.max(axis=0) - whole.min(axis=0)
    np.testing.assert_allclose(extent[:2], box[:2], atol=0.015)
    np.testing.assert_allclose(scene.cloud.footprint[:, 2], box[2], atol=0.004)  # its top


def _station():
    ycb = with_object_set(load_scenario(), "ycb")
    R = RotationMatrix.MakeZRotation(YAW)
    spec = SceneSpec(0, SUGAR, [PlacedObject.from_pose(
        SUGAR, RigidTransform(R, [0.6, 0.0, 0.5 * THICK + 0.001]))])
    return build_station(ycb, spec)


def _grasp(offset: float) -> GraspCandidate:
    R = RotationMatrix.MakeZRotation(YAW).matrix()
    p = np.array([0.6, 0.0, 0.5 * THICK + 0.001]) + offset * R[:, 1]
    X = RigidTransform(top_down_rotation(R[:2, 0]), p)
    return GraspCandidate(X.GetAsMatrix4(), 1.0, 0.03, "test")


@needs_ycb
def test_a_grasp_at_one_end_is_carried_higher_and_a_centred_one_is_not():
    station = _station()
    scene = PlanningScene(station.diagram, station.plant, station.scene_graph,
                          station.diagram.CreateDefaultContext(), station.object_body(SUGAR))
    q0 = scene.arm_positions()
    end = plan_grasp(scene, _grasp(OFFSET), q0)
    assert isinstance(end, GraspPlan) and end.carry_raise in PlannerConfig().carry_raises
    flat = plan_grasp(scene, _grasp(OFFSET), q0, PlannerConfig(carry_raises=()))
    assert isinstance(flat, GraspPlan) and flat.carry_raise == 0.0
    # over the bin it comes down again: released from the usual place pose
    assert end.poses.place.translation() == pytest.approx(flat.poses.place.translation(),
                                                         abs=1e-9)
    assert end.q["place"] == pytest.approx(flat.q["place"], abs=1e-6)
    assert flat.descent is None and end.descent is not None  # a separate way down ...
    np.testing.assert_allclose(end.descent.value(end.descent.end_time()).ravel(),
                               flat.q["place"], atol=1e-6)  # ... to the usual place pose
    np.testing.assert_allclose(end.place.value(end.place.end_time()).ravel(),
                               end.descent.value(end.descent.start_time()).ravel(), atol=1e-9)
    assert set(end.durations) == {"approach", "lift", "place", "descent"}
    centred = plan_grasp(scene, _grasp(0.0), q0)
    assert isinstance(centred, GraspPlan) and centred.carry_raise == 0.0


@needs_ycb
def test_the_hanging_box_is_knocked_out_at_the_plans_height_and_placed_when_carried_higher():
    """At the plan's height the box's low end catches the bin's wall near the end of the
    carry and it leaves the hand, falling into the bin: released into the bin, placed. Not
    watching where the hand empties (``release_margin=None``), the cycle missed it there."""
    default = PickConfig().release_margin

    def pick(raises, margin=default):
        return run_cycle(_station(), [_grasp(OFFSET)], target=SUGAR, truth=True, timeout=20.0,
                         pick={"max_retries": 0, "release_margin": margin,
                               "planner": {"carry_raises": raises}})

    low = pick(())
    assert low.mode == Mode.DONE.value and low.in_bin == [SUGAR], low.reason
    assert low.status.released_over_bin and not low.status.misses
    blind = pick((), None)
    assert blind.mode == Mode.FAILED.value and blind.status.failure is Failure.MISSED
    assert blind.in_bin == [SUGAR] and not blind.status.released_over_bin
    high = pick(PlannerConfig().carry_raises)
    assert high.mode == Mode.DONE.value and high.in_bin == [SUGAR], high.reason
    assert not high.status.released_over_bin
    assert (low.status.raised_carries, high.status.raised_carries) == (0, 1)
    modes = [mode for mode, _ in high.status.history]  # the carry, then the way down
    assert modes[modes.index(Mode.PLACE.value):][:3] == [Mode.PLACE.value] * 2 + [Mode.OPEN.value]


@needs_ycb
@pytest.mark.parametrize("where, released", [("place", True), ("lift", False)])
def test_a_hand_found_empty_during_the_carry_counts_as_placed_only_where_it_falls_in_the_bin(
        where, released):
    """A ``PickCycle`` alone, its measured inputs fixed: the hand reads empty during the
    carry with the arm at the carry's end (over the bin) or at its start (over the table)."""
    station = _station()
    scene = PlanningScene(station.diagram, station.plant, station.scene_graph,
                          station.diagram.CreateDefaultContext(), station.object_body(SUGAR))
    plan = plan_grasp(scene, _grasp(0.0), scene.arm_positions())
    assert isinstance(plan, GraspPlan) and plan.descent is None
    cycle = PickCycle(station.plant, station.scene_graph, station.diagram,
                      truth_target_index=station.object_body(SUGAR).index())
    context = cycle.CreateDefaultContext()
    fix_inputs(cycle, context, **{"iiwa.position_measured": plan.q[where],
                                  "wsg.state_measured": [0.0, 0.0]})
    carry = CycleState(q_hold=plan.q["lift"], plan=plan, grip_opening=0.08).to(
        Mode.PLACE, 0.0, traj=plan.place, traj_t0=0.0)
    context.SetAbstractState(0, carry)
    Simulator(cycle, context).AdvanceTo(plan.place.end_time() + 1.0)
    state = cycle.cycle_state(context)
    assert state.status.released_over_bin is released
    after_place = state.status.history[1][0]
    assert after_place == (Mode.OPEN if released else Mode.RETREAT).value, state.status.history
    assert bool(state.status.misses) is not released
