"""Camera-only planning: the sensed planning scene and the pick cycle's inputs (real diagrams,
real renders, the real detector)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from perception.detection import detect_candidates
from perception.grasp import GraspCandidate, GraspDetections
from perception.templates import TemplateLibrary
from planning.cell_model import bin_box
from planning.grasp_planner import GraspPlan, plan_grasp
from planning.ik import solve_pose_ik
from planning.pick_modes import Mode
from planning.refusals import Refusal, code_of
from planning.run_pick import station_workspace
from planning.sensed_scene import SensedPlanningScene
from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.paths import DEFAULT_LIBRARY
from station.sim.scenario import load_scenario
from station.sim.scene_spec import PlacedObject, SceneSpec
from station.testing import capture_frame, sensed_scene
from station.truth.oracle import top_down_rotation

TARGET, OCCLUDER = "mustard_bottle", "jello_box"
X0, Y0 = 0.6, 0.0


@pytest.fixture(scope="module")
def staged():
    """The target lying along world x; a jello box leaning on its +y side near its +x end."""
    scenario = load_scenario()
    info = get_object(TARGET)
    half_y = 0.5 * info.extents()[1]
    target = PlacedObject.from_pose(TARGET, RigidTransform(
        RotationMatrix(info.resting_rotation()), [X0, Y0, info.resting_height()]))
    occ = get_object(OCCLUDER)
    tilt = RotationMatrix(RollPitchYaw(math.radians(-35.0), 0.0, 0.0))
    lean = PlacedObject.from_pose(OCCLUDER, RigidTransform(
        tilt @ RotationMatrix(occ.resting_rotation()),
        [X0 + 0.045, Y0 + half_y + 0.028, 0.045]))
    return _sensed(scenario, [target, lean], TARGET)


def _sensed(scenario, objects: list[PlacedObject], target: str, workspace=None, **config):
    """(station, the sensed planning scene of its camera frame with ``target`` detected by
    ``ours``, the arm's default joints); ``workspace``: the cloud's crop box (default: the
    station's), ``config``: ``SensedSceneConfig`` fields."""
    from planning.sensed_scene import SensedSceneConfig

    station = build_station(scenario, SceneSpec(0, target, objects))
    scene, _ = sensed_scene(station, target, workspace=workspace,
                            config=SensedSceneConfig(**config))
    return station, scene, station.plant.GetDefaultPositions(station.arm)


def _across(x: float) -> GraspCandidate:
    """A top-down grasp closing along world y (across the target) at ``x``."""
    z = get_object(TARGET).resting_height()
    X = RigidTransform(top_down_rotation(np.array([0.0, 1.0])), [x, Y0, z])
    return GraspCandidate(X.GetAsMatrix4(), 1.0, get_object(TARGET).extents()[1], "test")


def test_cloud_marks_the_target_from_the_detection_only(staged):
    station, scene, _ = staged
    cloud = scene.cloud
    assert 200 < len(cloud) < 20000 and cloud.target.sum() > 50
    extents = get_object(TARGET).extents()
    t = cloud.target_points
    inside = (np.abs(t[:, 0] - X0) < 0.5 * extents[0] + 0.01) & (
        np.abs(t[:, 1] - Y0) < 0.5 * extents[1] + 0.01)
    assert inside.mean() > 0.95  # the target's points lie on the target
    f = cloud.foreign_points
    on_occluder = (f[:, 1] > Y0 + 0.02) & (f[:, 2] > 0.02)
    assert on_occluder.sum() > 30  # the leaning box is foreign
    # nothing of the simulator's objects is in the planning copies: the cell has no free body
    assert not scene.plant.GetFloatingBaseBodies() and station.plant.GetFloatingBaseBodies()


def test_jaw_on_the_leaning_occluder_is_rejected_and_the_clear_grasp_planned(staged):
    station, scene, q0 = staged
    blocked, why = scene.grasp_check(_across(X0 + 0.055))
    assert blocked is None and ("jaw" in why or "between" in why), why
    outcome = plan_grasp(scene, _across(X0 + 0.055), q0)
    assert isinstance(outcome, str) and outcome.startswith("grasp_check"), outcome
    checked, why = scene.grasp_check(_across(X0 - 0.05))
    assert checked is not None, why
    assert get_object(TARGET).extents()[1] < checked.opening <= scene.open_width
    plan = plan_grasp(scene, _across(X0 - 0.05), q0)
    assert isinstance(plan, GraspPlan), plan
    _assert_placed_over_the_bin(station, plan)


def _assert_placed_over_the_bin(station, plan: GraspPlan) -> None:
    """The place pose puts the perceived target's centre over the bin from the model."""
    box = bin_box(station.plant, station.scene_graph)
    carried = RigidTransform(plan.poses.place) @ RigidTransform(plan.X_GO)
    assert np.linalg.norm(carried.translation()[:2] - box.center) < 0.03


def test_a_can_at_the_edge_of_the_view_is_planned_from_its_own_points():
    """`dev` clear round 5360: a soup can rolled to y = 0.31 m, beyond the old crop box (the
    scene area grown by 0.12 m). Its detection got no cloud points, the target's centre
    estimate stayed at the world origin and the place IK refused every grasp. The box takes
    in the camera's whole view of the table now: the can's points lie on the can and the
    grasp on its axis is planned into the bin. With the old box the grasp is refused, and the
    reason says why."""
    from perception.grasp3d import grasp_point_height
    from perception.scene_cloud import Workspace
    from station.scenes.geometry import resting

    info = get_object("soup_can")
    xy = np.array([0.70, 0.305])
    can = resting(info, tuple(xy), 0.0)
    X = RigidTransform(top_down_rotation(np.array([1.0, 0.0])),
                       [*xy, grasp_point_height(2 * can.position[2])])
    grasp = GraspCandidate(X.GetAsMatrix4(), 1.0, info.extents()[0], "test")
    station, scene, q0 = _sensed(load_scenario(), [can], "soup_can")
    t = scene.cloud.target_points
    assert len(t) > 50
    assert np.all(np.linalg.norm(t[:, :2] - xy, axis=1) < 0.5 * info.extents()[0] + 0.01)
    plan = plan_grasp(scene, grasp, q0)
    assert isinstance(plan, GraspPlan), plan
    _assert_placed_over_the_bin(station, plan)
    old = station_workspace(station)
    old = Workspace((old.lo[0] + 0.12, old.lo[1] + 0.12, old.lo[2]),
                    (old.hi[0] - 0.12, old.hi[1] - 0.12, old.hi[2]))
    _, narrow, _ = _sensed(load_scenario(), [can], "soup_can", workspace=old)
    refused, why = narrow.grasp_check(grasp)
    assert refused is None and "0 sensed points" in why and "crop box" in why, why


def test_a_grasp_beside_a_standing_cans_axis_is_planned_on_the_axis():
    """A tuna can standing alone, a grasp rectangle 20 mm beside its axis (a 75 mm chord of
    its 85 mm): the jaws are moved onto the axis and opened for the diameter; with
    ``centre=False`` it is refused where it was put (the can is 19 mm narrower at the pads'
    outer edge than at their inner one: ``pads_on_target``), and with that check off too it
    is planned there."""
    from perception.grasp3d import grasp_point_height
    from station.scenes.geometry import resting

    scenario = load_scenario()
    info = get_object("tuna_can")
    can = resting(info, (X0, Y0), 0.0)
    z = grasp_point_height(2 * can.position[2])
    X = RigidTransform(top_down_rotation(np.array([1.0, 0.0])), [X0, Y0 + 0.02, z])
    chord = GraspCandidate(X.GetAsMatrix4(), 1.0, 0.075, "test")
    _, as_put, _ = _sensed(scenario, [can], "tuna_can", centre=False)
    refused, why = as_put.grasp_check(chord)
    assert refused is None and code_of(why) is Refusal.PADS_OFF_TARGET, why
    for centre in (True, False):
        _, scene, _ = _sensed(scenario, [can], "tuna_can", centre=centre,
                              pads_on_target=centre)
        checked, why = scene.grasp_check(chord)
        assert checked is not None, why
        offset = np.asarray(checked.X_WG)[:2, 3] - [X0, Y0]
        if centre:
            assert np.linalg.norm(offset) < 0.005, offset
            assert checked.width > 0.08 and checked.opening > checked.width
        else:
            assert offset[1] == pytest.approx(0.02) and checked.width == 0.075


def test_a_chord_beside_a_cans_blocked_axis_is_refused():
    """A tuna can standing, a grasp 24 mm beside its axis (a traced `dev` clear-the-table
    slip), a sponge lying beside the can where the jaw moved onto the axis lands on it: the
    perceived jaws are free, but they close on a chord about 9 mm narrower than the
    diameter, and a can squeezed there turns out of the hand as it is lifted, so the grasp
    is refused (its pads also meet a can 20 mm narrower at their outer edge than at their
    inner one: ``pads_on_target``); with the tolerance raised and that check off it is
    planned where it was perceived."""
    from perception.grasp3d import grasp_point_height
    from station.scenes.geometry import resting

    scenario = load_scenario()
    can = resting(get_object("tuna_can"), (X0, Y0), 0.0)
    sponge = get_object("sponge")  # 110 x 70 x 35 mm, its long side along world x
    beside = resting(sponge, (X0 + 0.105, Y0 - 0.0025 - 0.5 * sponge.extents()[1]), 0.0)
    z = grasp_point_height(2 * can.position[2])
    X = RigidTransform(top_down_rotation(np.array([1.0, 0.0])), [X0, Y0 + 0.024, z])
    chord = GraspCandidate(X.GetAsMatrix4(), 1.0, 0.075, "test")
    _, scene, _ = _sensed(scenario, [can, beside], "tuna_can")
    checked, why = scene.grasp_check(chord)
    assert checked is None
    assert why.code is Refusal.JAW_ON_NEIGHBOUR  # the widest part's: a push may free it
    assert why.startswith("a jaw lands on sensed points"), why
    _, scene, _ = _sensed(scenario, [can, beside], "tuna_can", pads_on_target=False)
    checked, why = scene.grasp_check(chord)
    assert checked is None and why.code is Refusal.JAW_ON_NEIGHBOUR
    assert "as perceived, its jaws would close on a chord" in why, why
    _, scene, _ = _sensed(scenario, [can, beside], "tuna_can", max_chord_shortfall=0.02,
                          pads_on_target=False)
    checked, why = scene.grasp_check(chord)  # tolerating the chord: planned where perceived
    assert checked is not None, why
    assert np.asarray(checked.X_WG)[1, 3] == pytest.approx(Y0 + 0.024)


def test_cloud_collision_queries_see_a_finger_in_the_occluder(staged):
    """Without the jaw check, the planner's own queries still find the finger in the cloud."""
    station, scene, q0 = staged
    plan = plan_grasp(scene, _across(X0 - 0.05), q0)
    assert isinstance(plan, GraspPlan), plan
    X_blocked = RigidTransform(_across(X0 + 0.055).X_WG)
    ik = solve_pose_ik(scene.plant, scene.plant_context("grasp"), scene.grasp_frame,
                       X_blocked, scene.arm, plan.q["grasp"], min_distance=None)
    assert ik.success, ik.reason
    scene.set_opening(scene.open_width)
    hit = scene.first_collision("grasp", [plan.q["grasp"], ik.q])
    assert hit is not None and hit[0] == 1 and "sensed points" in hit[1], hit
    distance, pair, gripper = scene.closest("grasp", ik.q, 0.01)
    assert distance < 0.0 and gripper and "wsg::" in pair


def test_perception_cycles_have_no_pose_input_and_only_the_oracle_reads_poses():
    """Structural: the diagram of a perception method gives its cycle camera images, the
    camera pose and the robot's measured state -- no port that carries object poses."""
    from station.scenes import generate_scene
    from station.tasks.single import build_episode_diagram

    scenario = load_scenario()
    spec = generate_scene(scenario, 3)
    allowed = {"camera.depth_image", "camera.X_WC", "iiwa.position_measured",
               "wsg.state_measured"}
    for method in ("ours", "oracle"):
        station = build_station(scenario, spec)
        diagram, station_sys, source, cycle = build_episode_diagram(station, method,
                                                                    spec.target)
        sources = {}
        for (sys_in, port_in), (sys_out, port_out) in diagram.connection_map().items():
            if sys_in is cycle:
                sources[cycle.get_input_port(port_in).get_name()] = (
                    sys_out, sys_out.get_output_port(port_out).get_name())
        assert sources["observation"] == (source, "observation")
        fed = {name for s, name in sources.values() if s is station_sys}
        if method == "ours":
            assert not cycle.uses_truth and not cycle.HasInputPort("body_poses")
            assert fed == allowed
            assert not cycle.plant.GetFloatingBaseBodies()  # plans in the cell: no free body
            assert source.GetInputPort("X_WC") is not None  # the detector: images + pose
        else:
            assert cycle.uses_truth and "body_poses" in fed


class _RaiseTheBest(LeafSystem):
    """Test fault between the detector and the cycle: the detector's candidates pass on with
    the best one 5 cm too high (its pads close on air). ``calls`` notes, for the test only,
    the sim time and the detector's own wall time of every evaluation."""

    def __init__(self):
        super().__init__()
        self.calls: list[tuple[float, float]] = []
        self._in = self.DeclareAbstractInputPort("candidates",
                                                 AbstractValue.Make(GraspDetections([])))
        self.DeclareAbstractOutputPort("candidates",
                                       lambda: AbstractValue.Make(GraspDetections([])),
                                       self._calc)

    def _calc(self, context, output) -> None:
        det = self._in.Eval(context)
        self.calls.append((context.get_time(), float((det.diagnostics or {})["wall_s"])))
        if det.candidates:
            X = np.array(det.candidates[0].X_WG)
            X[2, 3] += 0.05
            det = GraspDetections([dataclasses.replace(det.candidates[0], X_WG=X),
                                   *det.candidates[1:]], det.reason, det.diagnostics)
        output.set_value(det)


def test_forced_miss_reperceives_from_a_new_image_with_the_real_detector(monkeypatch):
    """Sensed cycle + the real GraspDetector: the miss sends the arm home and the detector's
    output is computed again, at a later time, from the camera's new image. (The planner
    would refuse the raised grasp, its pads above the target: that check is off here.)"""
    import planning.sensed_scene

    monkeypatch.setattr(planning.sensed_scene, "pads_on_target", lambda *a, **k: True)
    from planning.run_pick import add_pick_cycle
    from station.scenes import generate_scene
    from station.tasks.single import add_grasp_source, simulate_until_done

    scenario = load_scenario()
    spec = generate_scene(scenario, 3)  # the toothpaste box, partly under a jello box
    station = build_station(scenario, spec)
    builder = DiagramBuilder()
    station_sys = builder.AddSystem(station.diagram)
    detector = add_grasp_source(builder, station, station_sys, "ours", spec.target, None)
    fault = builder.AddSystem(_RaiseTheBest())
    cycle = add_pick_cycle(builder, station, station_system=station_sys)
    builder.Connect(detector.GetOutputPort("candidates"), fault.get_input_port())
    builder.Connect(fault.get_output_port(), cycle.GetInputPort("observation"))
    _, status, _ = simulate_until_done(builder.Build(), cycle, 40.0)
    assert not cycle.uses_truth
    assert status.retries == 1 and "closed on air" in status.misses[0], status.misses
    modes = [m for m, _ in status.history]
    assert modes.count("RESET") == 1 and modes.count("PERCEIVE") == 2
    assert status.perceptions == 2 and status.perceive_times[1] > status.perceive_times[0] + 1
    times = sorted({t for t, _ in fault.calls})
    assert times == pytest.approx(status.perceive_times)  # evaluated at each PERCEIVE only
    walls = {t: w for t, w in fault.calls}
    assert walls[times[0]] != walls[times[1]]  # a second detection ran, not a cached one
    assert status.last_target == spec.target  # what the last look's detection names
    assert status.mode == Mode.DONE.value, status.reason


def _fixture_scene(name: str) -> SceneSpec:
    import json
    from pathlib import Path

    data = json.loads((Path(__file__).parent / "data" / name).read_text())
    return SceneSpec.from_dict(data["scene"])


@pytest.fixture(scope="module")
def tea_box_over_sponge():
    """Dev round 5814's scene (stored: its poses differ between CPUs), the tea box lying
    over the edge of a sponge, detected by ``ours``: (station, sensed scene, arm joints)."""
    spec = _fixture_scene("scene_dev5814_clear.json")
    return _sensed(load_scenario(), spec.objects, "tea_box")


def _low_pad_overlap(scene, checked) -> float:
    """How far the pad of ``checked`` on the target's lower side reaches below the target's
    top there (the planner's own measure, ``lower_side_top``, at its default band)."""
    from planning.grasp_centring import to_grasp_frame
    from planning.jaw_clearance import lower_side_top

    t = to_grasp_frame(np.asarray(checked.X_WG), scene.cloud.target_points)
    return scene.geometry.fingertip_below - lower_side_top(t, checked.width, scene.geometry,
                                                           scene.config)


def test_a_raised_grasp_whose_low_side_pad_barely_overlaps_is_refused(tea_box_over_sponge):
    """Raised 39 mm over the sponge, the best grasp's pads overlapped the tea box 21 mm at its
    highest point but 4 mm on its low side: measured at the highest point between the jaws
    it was planned, and in the round it slid out during LIFT. Each pad's own side is checked
    now, and the box's low flank beyond its mapped outline is the box's
    (``tests/test_target_sides.py``): that grasp is refused, with or without slides along
    the box, and the grasp planned has both pads overlapping the box by ``min_overlap``."""
    from planning.grasp_planner import plan_pick
    from planning.sensed_scene import SensedSceneConfig

    station, scene, q0 = tea_box_over_sponge
    frame = capture_frame(station)
    det = detect_candidates(TemplateLibrary.load(DEFAULT_LIBRARY).get("tea_box"), frame.color,
                            frame.depth, frame.K, frame.X_WC, "ours")
    best = det.candidates[0]
    def scene_with(**config):  # the same cloud, another SensedSceneConfig
        return SensedPlanningScene(scene.diagram, scene.plant, scene.scene_graph, q0,
                                   scene.cloud, config=SensedSceneConfig(**config))

    for config in ({}, {"slides": 0}, {"toward_centre": False}, {"side_band": 0.0}):
        refused, why = scene_with(**config).grasp_check(best)
        assert refused is None and why, (config, why)
    result = plan_pick(scene, det.candidates, q0)
    assert result.success, result.reason
    assert _low_pad_overlap(scene, result.plan.candidate) >= scene.config.min_overlap - 1e-3


def test_the_tea_box_over_the_sponge_is_picked_at_the_first_grasp():
    """The whole camera-only attempt on dev round 5814's scene (real detector over every
    template, sensed planner, simulated grasp, judge): the first grasp takes the tea box
    into the bin (it slid out while the pad overlap was measured at the highest point)."""
    from station.tasks.clear import EpisodeConfig, Round, _perception_round

    book = Round(EpisodeConfig(method="ours", objects=5, max_attempts=1))
    _perception_round(book.config, load_scenario(), _fixture_scene("scene_dev5814_clear.json"),
                      book)
    (attempt,) = book.attempts
    assert attempt["object"] == "tea_box" and attempt["executed"], attempt
    assert attempt["success"] and attempt["grasps"] == 1, attempt["reason"]
