"""Leaning grasps beyond the top-down reach, on a real station and a simulated pick."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform

from perception.grasp import GraspCandidate
from planning.grasp_planner import PlannerConfig, plan_grasp, plan_pick
from planning.pick_modes import Mode
from planning.planning_scene import PlanningScene
from planning.refusals import Refusal, Refused
from planning.tilted_grasps import arm_base_xy, lean_sign, leaned, out_of_reach
from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.scene_spec import SceneSpec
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
