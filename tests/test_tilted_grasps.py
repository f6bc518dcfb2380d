"""Leaning grasps beyond the top-down reach and grasps tilted sideways away from a neighbour,
on a real station and a simulated pick."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform

from perception.grasp import GraspCandidate
from perception.gripper_model import default_gripper
from planning.grasp_planner import PlannerConfig, plan_grasp, plan_pick
from planning.pick_modes import Mode
from planning.planning_scene import PlanningScene
from planning.refusals import Refusal, Refused
from planning.tilted_grasps import (
    arm_base_xy,
    blocked,
    lean_sign,
    leaned,
    out_of_reach,
    tilted_sideways,
)
from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.scene_spec import PlacedObject, SceneSpec
from station.testing import place, run_cycle, staged_scene
from station.truth.oracle import top_down_rotation

TARGET = "mustard_bottle"  # lies with its 8 cm side along world y at zero yaw
FAR = (0.86, 0.0)  # beyond the top-down reach


def _spec(xy) -> SceneSpec:
    return staged_scene(place(TARGET, xy))


def _candidate(xy, closing=(0.0, 1.0)) -> GraspCandidate:
    X = RigidTransform(top_down_rotation(np.asarray(closing)),
                       [*xy, get_object(TARGET).resting_height()])
    return GraspCandidate(X.GetAsMatrix4(), 1.0, 0.08, "test")


@pytest.fixture(scope="module")
def far_scene(scenario):
    station = build_station(scenario, _spec(FAR))
    context = station.diagram.CreateDefaultContext()
    return station, PlanningScene(station.diagram, station.plant, station.scene_graph,
                                  context, station.object_body(TARGET))


def test_leaning_turns_the_approach_radially_and_keeps_the_lower_jaw_height():
    base = np.zeros(2)
    across = _candidate(FAR)  # closing axis perpendicular to the radial direction
    out = leaned(across, math.radians(20), base)
    approach = out.X_WG[:3, 1]
    assert approach[0] == pytest.approx(math.sin(math.radians(20)))  # outwards (+x)
    assert approach[2] == pytest.approx(-math.cos(math.radians(20)))
    assert np.allclose(out.X_WG[:3, 3], across.X_WG[:3, 3])  # jaws level: no raise
    assert out.source == "test+lean20"
    radial = leaned(_candidate(FAR, closing=(1.0, 0.0)), math.radians(-20), base)
    half = 0.5 * (0.08 + 0.02)
    assert abs(radial.X_WG[2, 0]) == pytest.approx(math.sin(math.radians(20)))
    assert radial.X_WG[2, 3] - across.X_WG[2, 3] == pytest.approx(
        half * math.sin(math.radians(20)))
    assert radial.X_WG[0, 1] < 0  # inwards: the approach points back towards the base
    assert lean_sign(across.X_WG, base) == 1.0
    assert lean_sign(_candidate((0.32, 0.0)).X_WG, base) == -1.0


def test_out_of_reach_is_decided_by_the_refusal_code_not_its_wording():
    assert out_of_reach(Refused(Refusal.OUT_OF_REACH, "ik_infeasible at pregrasp: SNOPT"))
    assert out_of_reach(Refused(Refusal.OUT_OF_REACH, "reworded: any text at all"))
    assert not out_of_reach(Refused(Refusal.GRIPPER_BLOCKED, "ik_infeasible at grasp: ..."))
    assert not out_of_reach(Refused(Refusal.PLACE, "ik_infeasible at place: SNOPT"))
    assert not out_of_reach(Refused(Refusal.COLLISION, "ik_infeasible at pregrasp: words"))
    assert not out_of_reach("ik_infeasible at pregrasp: a plain string has no code")


def test_far_object_is_planned_leaning_after_top_down_fails(far_scene):
    station, scene = far_scene
    q0 = scene.arm_positions()
    base = arm_base_xy(station.plant, scene.plant_context("free"), station.arm)
    assert np.allclose(base, [0.0, 0.0], atol=1e-6)
    top_down = plan_grasp(scene, _candidate(FAR), q0, PlannerConfig(restarts=2))
    assert isinstance(top_down, str) and out_of_reach(top_down), top_down
    assert top_down.code is Refusal.OUT_OF_REACH and top_down.startswith("ik_infeasible at")
    assert not plan_pick(scene, [_candidate(FAR)], q0,
                         PlannerConfig(restarts=2, lean_angles=())).success
    result = plan_pick(scene, [_candidate(FAR)], q0, PlannerConfig(restarts=2))
    assert result.success, result.reason
    assert result.chosen == 0 and result.failures[0][1] == top_down
    assert "+lean" in result.plan.candidate.source
    assert result.plan.poses.grasp.rotation().matrix()[0, 1] > 0.2  # leaned outwards


@pytest.mark.slow  # ~20 s: the whole simulated pick
def test_far_object_is_picked_leaning_into_the_bin(scenario):
    station = build_station(scenario, _spec(FAR))
    out = run_cycle(station, [_candidate(FAR)], target=TARGET, truth=True)
    assert out.mode == Mode.DONE.value, out.reason
    assert TARGET in out.in_bin, out.positions[TARGET]


BOXED = "tea_box"  # 140 x 75 x 65 mm lying, its long side along world x
WALL = "soda_can"  # standing beside the tea box's +x end: 122 mm tall
BOX_XY = (0.6, 0.0)


def _boxed_in():
    """The tea box with the soda can standing 5 mm beyond its +x end."""
    box = place(BOXED, BOX_XY)
    half = 0.5 * get_object(BOXED).extents()
    wall = get_object(WALL).extents()
    stood = PlacedObject.from_pose(WALL, RigidTransform(
        [BOX_XY[0] + half[0] + 0.005 + 0.5 * wall[0], BOX_XY[1], 0.5 * wall[2]]))
    return staged_scene(box, stood)


def _near_the_wall() -> GraspCandidate:
    """A top-down grasp across the tea box 20 mm from its +x end: the fingers (25 mm wide)
    clear the wall by 7 mm; the palm (73 mm across) would reach 11 mm into it."""
    info = get_object(BOXED)
    X = RigidTransform(top_down_rotation(np.array([0.0, 1.0])),
                       [BOX_XY[0] + 0.5 * info.extents()[0] - 0.02, BOX_XY[1],
                        info.resting_height()])
    return GraspCandidate(X.GetAsMatrix4(), 1.0, float(info.extents()[1]), "test")


def test_sideways_tilt_turns_about_the_closing_axis_and_keeps_the_fingertips_up():
    geometry = default_gripper()
    down = _near_the_wall()
    out = tilted_sideways(down, math.radians(20), geometry)
    assert np.allclose(out.X_WG[:3, 0], down.X_WG[:3, 0])  # the pads close the same way
    assert out.X_WG[:3, 1] @ down.X_WG[:3, 1] == pytest.approx(math.cos(math.radians(20)))
    half, tip = 0.5 * geometry.finger_width, geometry.fingertip_below

    def lowest(X):
        return min((X[:3, :3] @ [0.0, tip, z] + X[:3, 3])[2] for z in (-half, half))

    assert lowest(out.X_WG) == pytest.approx(lowest(down.X_WG))
    assert out.X_WG[2, 3] > down.X_WG[2, 3]  # raised: the turned finger's corner dips
    assert out.source == "test+tilt20"
    assert blocked(Refused(Refusal.PALM, "reworded")) and blocked(
        Refused(Refusal.GRIPPER_BLOCKED, "x")) and blocked(Refused(Refusal.COLLISION, "x"))
    assert not blocked(Refused(Refusal.JAW_ON_NEIGHBOUR, "x")) and not blocked("a plain str")


def test_a_grasp_whose_palm_meets_a_standing_neighbour_is_planned_tilted_away(scenario):
    station = build_station(scenario, _boxed_in())
    scene = PlanningScene(station.diagram, station.plant, station.scene_graph,
                          station.diagram.CreateDefaultContext(), station.object_body(BOXED))
    q0 = scene.arm_positions()
    top_down = plan_grasp(scene, _near_the_wall(), q0, PlannerConfig(restarts=2))
    assert isinstance(top_down, str) and top_down.code is Refusal.GRIPPER_BLOCKED, top_down
    assert WALL in top_down
    assert not plan_pick(scene, [_near_the_wall()], q0,
                         PlannerConfig(restarts=2, tilt_angles=())).success
    result = plan_pick(scene, [_near_the_wall()], q0, PlannerConfig(restarts=2))
    assert result.success, result.reason
    assert "+tilt" in result.plan.candidate.source
    approach = result.plan.poses.grasp.rotation().matrix()[:, 1]
    assert approach[0] > 0.3  # tilted: the palm (up the approach) swung away from the wall
    lift = result.plan.poses.lift.translation() - result.plan.poses.grasp.translation()
    assert lift @ approach == pytest.approx(-PlannerConfig().lift_height)  # back out


@pytest.mark.slow  # ~20 s: the whole simulated pick
def test_a_tilted_grasp_picks_the_boxed_in_target_into_the_bin(scenario):
    station = build_station(scenario, _boxed_in())
    out = run_cycle(station, [_near_the_wall()], target=BOXED, truth=True)
    assert out.mode == Mode.DONE.value, out.reason
    assert BOXED in out.in_bin and WALL not in out.in_bin, out.positions
    assert "+tilt" in out.status.grasp_source
