"""Grasp planner, trajectories and the pick cycle on real station diagrams."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from perception.grasp import GraspCandidate, GraspDetections
from perception.observation import GraspObservation, as_observation
from planning.grasp_planner import (
    GraspPlan,
    PlannerConfig,
    arm_limits,
    fingertip_depth,
    plan_grasp,
    plan_pick,
)
from planning.ik import forward_kinematics, pose_error, solve_pose_ik
from planning.pick_modes import (
    Mode,
    PickConfig,
    closed_on_air,
    slipped,
    unpack_candidates,
    untried,
)
from planning.planning_scene import PlanningScene
from planning.refusals import Failure
from planning.run_pick import add_pick_cycle
from station.scenes import generate_scene
from station.sim.builder import build_station
from station.sim.camera_io import capture
from station.sim.catalog import get_object
from station.sim.scenario import load_scenario
from station.sim.scene_spec import SceneSpec
from station.testing import place, run_cycle
from station.truth.oracle import oracle_candidates, top_down_rotation

TARGET = "mustard_bottle"  # lies with its 8 cm side along world y
TARGET_XY = (0.6, 0.0)
OCCLUDER = "tea_box"
CYCLE_SEED = 3  # toothpaste_box, partly under a jello_box


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def bench(scenario):
    """A hand-made scene: the target, and a tall box pressed against its +y side."""
    half_width = 0.5 * get_object(TARGET).extents()[1]
    occ_half = 0.5 * get_object(OCCLUDER).extents()[1]
    objects = [place(TARGET, TARGET_XY),
               place(OCCLUDER, (TARGET_XY[0], half_width + occ_half + 0.004))]
    station = build_station(scenario, SceneSpec(0, TARGET, objects))
    return station, station.diagram.CreateDefaultContext()


def _scene(station, context, move_occluder: bool = False) -> PlanningScene:
    if move_occluder:
        context = context.Clone()
        station.plant.SetFreeBodyPose(station.plant.GetMyMutableContextFromRoot(context),
                                      station.object_body(OCCLUDER),
                                      RigidTransform([0.6, 0.35, 0.04]))
    return PlanningScene(station.diagram, station.plant, station.scene_graph, context,
                         station.object_body(TARGET))


def _top_down(xy, z: float, closing=(0.0, 1.0), score: float = 1.0) -> GraspCandidate:
    X = RigidTransform(top_down_rotation(np.asarray(closing)), [*xy, z])
    return GraspCandidate(X.GetAsMatrix4(), score, 0.08, "test")


def _target_grasp() -> GraspCandidate:
    return _top_down(TARGET_XY, get_object(TARGET).resting_height())


def test_ik_reachable_pose_meets_forward_kinematics(bench):
    station, context = bench
    scene = _scene(station, context, move_occluder=True)
    X = RigidTransform(_target_grasp().X_WG)
    q0 = scene.arm_positions()
    result = solve_pose_ik(station.plant, scene.plant_context("grasp"), scene.grasp_frame, X,
                           station.arm, q0, pos_tol=0.003, min_distance=0.002)
    assert result.success, result.reason
    lo, hi, _ = arm_limits(station.plant, station.arm)
    assert np.all(result.q >= lo - 1e-9) and np.all(result.q <= hi + 1e-9)
    dp, da = pose_error(forward_kinematics(station.plant, scene.grasp_frame, station.arm,
                                           result.q), X)
    assert dp <= np.sqrt(3) * 0.003 + 1e-6 and da <= np.radians(2.0) + 1e-6  # box tolerance


def test_ik_unreachable_pose_is_infeasible_not_an_error(bench):
    station, context = bench
    scene = _scene(station, context)
    far = RigidTransform(top_down_rotation(np.array([0.0, 1.0])), [2.0, 0.0, 0.3])
    result = solve_pose_ik(station.plant, scene.plant_context("free"), scene.grasp_frame, far,
                           station.arm, scene.arm_positions(), restarts=1)
    assert not result.success and result.q is None
    assert result.reason.startswith("ik_infeasible")
    outcome = plan_grasp(scene, _top_down((2.0, 0.0), 0.3), scene.arm_positions(),
                         PlannerConfig(restarts=1))
    assert isinstance(outcome, str) and outcome.startswith("ik_infeasible at pregrasp")


def test_finger_through_occluder_is_rejected(bench):
    station, context = bench
    grasp = _target_grasp()  # the +y finger would land inside the tea box
    scene = _scene(station, context)
    X, q0 = RigidTransform(grasp.X_WG), scene.arm_positions()
    args = (station.plant, scene.plant_context("grasp"), scene.grasp_frame, X, station.arm, q0)
    assert solve_pose_ik(*args, min_distance=None).success  # reachable, ignoring collisions
    assert not solve_pose_ik(*args, min_distance=0.002, restarts=1).success
    blocked = plan_grasp(scene, grasp, q0, PlannerConfig(restarts=1))
    assert isinstance(blocked, str) and blocked.startswith("ik_infeasible at grasp"), blocked
    clear_scene = _scene(station, context, move_occluder=True)
    clear = plan_grasp(clear_scene, grasp, clear_scene.arm_positions())
    assert isinstance(clear, GraspPlan), clear
    # the path check (same filters) sees the finger inside the box at that configuration
    hit = scene.first_collision("grasp", [clear.q["pregrasp"], clear.q["grasp"]])
    assert hit is not None and hit[0] == 1 and f"{OCCLUDER}::base_link" in hit[1], hit
    assert "wsg::" in hit[1]


def test_plan_pick_tries_candidates_in_rank_order_and_reports_reasons(bench):
    """The source's order, not the score: the detector ranks tight grasps after clear ones."""
    station, context = bench
    scene = _scene(station, context)
    q0 = scene.arm_positions()
    config = PlannerConfig(restarts=1)
    far = _top_down((2.0, 0.0), 0.3, score=0.9)
    blocked = dataclasses.replace(_target_grasp(), score=0.8)
    none = plan_pick(scene, [far, blocked], q0, config)
    # top-down in rank order, then the one out of reach leaning (15 and 25 deg outwards),
    # then the blocked one tilted sideways (20 and 35 deg, both ways)
    assert not none.success and [r for r, _ in none.failures] == [0, 1, 0, 0, 1, 1, 1, 1]
    assert "pregrasp" in none.failures[0][1] and "grasp" in none.failures[1][1]
    assert [r.split(":")[0] for _, r in none.failures[2:]] == [
        "leaning +15 deg", "leaning +25 deg", "tilted +20 deg", "tilted -20 deg",
        "tilted +35 deg", "tilted -35 deg"]
    assert none.reason.startswith("no feasible grasp")
    free = _top_down(TARGET_XY, 0.25, score=0.1)
    found = plan_pick(scene, [far, blocked, free], q0, config)
    assert found.success and found.chosen == 2 and len(found.failures) == 2
    first = plan_pick(scene, [free, far], q0, config)  # listed first, tried first
    assert first.success and first.chosen == 0 and not first.failures


def test_trajectories_respect_joint_position_and_velocity_limits(bench):
    station, context = bench
    scene = _scene(station, context, move_occluder=True)
    config = PlannerConfig()
    plan = plan_grasp(scene, _target_grasp(), scene.arm_positions(), config)
    assert isinstance(plan, GraspPlan), plan
    lo, hi, v_max = arm_limits(station.plant, station.arm)
    for traj in (plan.approach, plan.lift, plan.place):
        times = np.linspace(traj.start_time(), traj.end_time(), 400)
        q = np.array([traj.value(t).ravel() for t in times])
        v = np.array([traj.EvalDerivative(t, 1).ravel() for t in times])
        a = np.array([traj.EvalDerivative(t, 2).ravel() for t in times])
        assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
        assert np.all(np.abs(v) <= v_max * config.speed_scale + 1e-6)
        assert np.all(np.abs(a) <= config.accel_limit + 1e-6)
    np.testing.assert_allclose(plan.approach.value(plan.approach.end_time()).ravel(),
                               plan.q["grasp"], atol=1e-9)
    np.testing.assert_allclose(plan.lift.value(0.0).ravel(), plan.q["grasp"], atol=1e-9)
    assert plan.timings["total"] < 10.0 and set(plan.durations) == {"approach", "lift", "place"}


def test_the_carry_to_the_bin_slows_with_its_own_speed_scale(bench):
    """``carry_speed_scale`` slows only the move to the bin holding the object: half the
    speed and a quarter of the acceleration take twice as long between the same lift and
    place configurations, and the limits still hold."""
    from planning.trajectory import joint_trajectory

    station, context = bench
    scene = _scene(station, context, move_occluder=True)
    config = PlannerConfig(carry_speed_scale=0.5)
    plan = plan_grasp(scene, _target_grasp(), scene.arm_positions(), config)
    assert isinstance(plan, GraspPlan), plan
    _, _, v_max = arm_limits(station.plant, station.arm)
    full = joint_trajectory([plan.q["lift"], plan.q["place"]], v_max,
                            np.full(7, config.accel_limit))
    assert plan.durations["place"] == pytest.approx(2.0 * (full.end_time() - full.start_time()),
                                                    rel=1e-6)
    np.testing.assert_allclose(plan.place.value(plan.place.end_time()).ravel(),
                               plan.q["place"], atol=1e-9)
    times = np.linspace(plan.place.start_time(), plan.place.end_time(), 200)
    v = np.array([plan.place.EvalDerivative(t, 1).ravel() for t in times])
    assert np.all(np.abs(v) <= 0.5 * v_max + 1e-6)


def test_descent_and_lift_follow_straight_vertical_lines(bench):
    station, context = bench
    scene = _scene(station, context, move_occluder=True)
    plan = plan_grasp(scene, _target_grasp(), scene.arm_positions())
    assert isinstance(plan, GraspPlan), plan
    assert len(plan.paths["grasp"]) > 2 and len(plan.paths["lift"]) > 2
    xy = plan.poses.grasp.translation()[:2]
    t_pre = next(t for t in plan.approach.get_segment_times()  # start -> pregrasp ends here
                 if np.allclose(plan.approach.value(t).ravel(), plan.q["pregrasp"], atol=1e-9))
    for traj, t0 in ((plan.approach, t_pre), (plan.lift, 0.0)):
        for t in np.linspace(t0, traj.end_time(), 25):
            X = scene.hand_pose("free", traj.value(t).ravel())
            assert np.linalg.norm(X.translation()[:2] - xy) < 1e-3, t
            assert pose_error(X, RigidTransform(plan.poses.grasp.rotation(),
                                                X.translation()))[1] < np.radians(0.5)
    dp, da = pose_error(scene.hand_pose("free", plan.q["grasp"]), plan.poses.grasp)
    assert dp < 1e-3 and da < np.radians(0.5)  # the grasp pose is met exactly


# -- the full pick cycle ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def cycle_scene(scenario):
    """The seeded scene and the oracle's candidates from its label image."""
    spec = generate_scene(scenario, CYCLE_SEED)
    station = build_station(scenario, spec)
    context = station.diagram.CreateDefaultContext()
    frame = capture(station, context)
    plant = station.plant
    X_WO = station.object_body(spec.target).EvalPoseInWorld(plant.GetMyContextFromRoot(context))
    others = station.obstacle_labels(spec.target)
    candidates = oracle_candidates(get_object(spec.target), X_WO, frame.label,
                                   station.object_label(spec.target), others, frame.K,
                                   frame.X_WC, fingertip_depth(plant, station.scene_graph))
    assert candidates, "the oracle found no grasp on the test scene"
    return spec, candidates


def _run_cycle(scenario, spec, candidates, t_max: float = 30.0):
    """The oracle's truth cycle on a fresh station, fed ``candidates`` (station.testing)."""
    return run_cycle(build_station(scenario, spec), candidates, target=spec.target, truth=True,
                     timeout=t_max)


def _assert_occluders_on_table(spec, positions):
    for name in spec.occluders:
        p = positions[name]
        assert p[2] < 0.12 and np.linalg.norm(p[:2] - [0.6, 0.0]) < 0.35, (name, p)


def test_cycle_picks_target_into_bin(scenario, cycle_scene):
    spec, candidates = cycle_scene
    out = _run_cycle(scenario, spec, candidates)
    status, positions = out.status, out.positions
    assert status.mode == Mode.DONE.value, status.reason
    assert status.retries == 0 and status.reason is None and status.failure is None
    assert spec.target in out.in_bin, positions[spec.target]
    _assert_occluders_on_table(spec, positions)
    order = [m for m, _ in status.history]
    assert order == ["PERCEIVE", "PLAN", "APPROACH", "CLOSE", "LIFT", "PLACE", "OPEN", "HOME",
                     "DONE"]
    assert status.stage_times["LIFT"] > status.stage_times["CLOSE"] > 0.0
    assert status.n_candidates == len(candidates) and 0.0 < status.plan_wall_s < 10.0
    spent = status.mode_durations(status.stage_times["DONE"])
    assert spent["APPROACH"] > 1.0 and spent["LIFT"] > 1.0 and "DONE" in spent


def test_forced_miss_is_detected_and_retried(scenario, cycle_scene):
    spec, candidates = cycle_scene
    best = candidates[0]
    X = np.array(best.X_WG)
    X[2, 3] += 0.05  # 5 cm too high: the pads close above the object
    missed = dataclasses.replace(best, X_WG=X, score=best.score + 1.0)
    out = _run_cycle(scenario, spec, [missed, *candidates])
    status, positions = out.status, out.positions
    assert status.retries == 1 and len(status.misses) == 1
    assert "closed on air" in status.misses[0]
    modes = [m for m, _ in status.history]
    assert modes.count("RETREAT") == 1 and modes.count("RESET") == 1
    # the miss sends the arm home and the cycle looks again: a second PERCEIVE, later in time
    assert modes.count("PERCEIVE") == 2 and status.perceptions == 2
    assert status.perceive_times[1] > status.perceive_times[0] + 1.0
    assert modes.index("RESET") < len(modes) - 1 - modes[::-1].index("PERCEIVE")
    assert status.candidate_rank == 1  # the missed grasp is not repeated: the next one is
    assert status.mode == Mode.DONE.value, status.reason
    assert spec.target in out.in_bin
    _assert_occluders_on_table(spec, positions)
    # a new pick (the next attempt of a round) may keep remembering the grasp that missed
    cycle, ctx = out.cycle, out.cycle.GetMyContextFromRoot(out.context)
    cycle.reset(ctx, keep_missed=True)
    state = cycle.cycle_state(ctx)
    assert len(state.missed) == 1 and np.allclose(state.missed[0], X)
    assert state.status.retries == 0 and state.mode in (Mode.HOME, Mode.RESET)
    cycle.reset(ctx)
    assert cycle.cycle_state(ctx).missed == []


def test_cycle_without_candidates_fails_with_the_reason(scenario, cycle_scene):
    spec, _ = cycle_scene
    status = _run_cycle(scenario, spec, ([], "target_not_found"), t_max=1.0).status
    assert status.mode == Mode.FAILED.value and status.failure is Failure.PERCEPTION
    assert "target_not_found" in status.reason
    builder = DiagramBuilder()  # without a station system, add_pick_cycle adds the diagram
    station = build_station(scenario, spec)
    add_pick_cycle(builder, station, spec.target, truth=True)
    assert station.diagram in builder.GetSystems()


def test_miss_predicates_and_candidate_input_forms():
    cfg = PickConfig()
    assert closed_on_air(0.001, 0.08, cfg) and not closed_on_air(0.078, 0.08, cfg)
    assert slipped(0.01, 0.07, cfg) and not slipped(0.068, 0.07, cfg)
    c = _top_down(TARGET_XY, 0.03)
    assert unpack_candidates([c]) == ([c], None)
    assert unpack_candidates(([], "occluded")) == ([], "occluded")
    assert unpack_candidates(None)[0] == []
    for value, reason in (([c], None), (([], "occluded"), "occluded"),
                          (GraspDetections([c], None, {"target": "a"}), None)):
        obs = as_observation(value)
        assert isinstance(obs, GraspObservation) and obs.reason == reason
    assert as_observation(GraspDetections([c], None, {"target": "a"})).target == "a"


def test_rank_order_is_kept_and_missed_grasps_are_not_repeated():
    """A tight candidate with a higher score stays after the clear one the detector put
    first; only a repeat of a grasp that missed is dropped."""
    cfg = PickConfig()
    clear = _top_down(TARGET_XY, 0.03, score=0.5)
    tight = _top_down((0.65, 0.0), 0.03, score=0.9)
    assert untried([clear, tight], [], cfg) == [0, 1]
    missed = [np.asarray(clear.X_WG)]
    assert untried([clear, tight], missed, cfg) == [1]
    turned = _top_down(TARGET_XY, 0.03, closing=(1.0, 0.0))  # same spot, turned 90 degrees
    assert untried([turned], missed, cfg) == [0]


def test_slipping_grasp_is_caught_in_lift_and_retries_are_bounded(scenario, cycle_scene):
    spec, candidates = cycle_scene
    weak = dataclasses.replace(scenario, gripper_force_limit=1.0)  # 1 N cannot hold it
    out = _run_cycle(weak, spec, candidates)
    status = out.status
    assert status.mode == Mode.FAILED.value and status.retries == PickConfig().max_retries
    assert status.failure is Failure.MISSED
    assert len(status.misses) == status.retries + 1
    assert all("during LIFT" in m for m in status.misses)
    assert "missed grasp" in status.reason and "retries used" in status.reason
    assert spec.target not in out.in_bin
