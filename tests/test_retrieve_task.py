"""Retrieving a buried target (``station.tasks.retrieve``): the detector's ``near`` preference on
a real render, the bookkeeping's stop rules, whole episodes on a pile scene and the CLI."""

from __future__ import annotations

import pytest

# dev seed 8196 at 0.49 requested: a pile whose tuna can lies under a cracker box
# (the scene has no collision-free top-down grasp on it: ``graspable`` False)
SEED, VISIBLE = 8196, 0.49381800463745895


def _near_scene(scenario):
    from station.scenes.geometry import resting
    from station.sim.builder import build_station
    from station.sim.catalog import get_object
    from station.sim.scene_spec import SceneSpec
    from station.testing import capture_frame

    objects = [("jello_box", (0.60, 0.10), 0.0), ("soup_can", (0.60, 0.175), 0.0),
               ("cracker_box", (0.62, -0.10), 0.3)]
    placed = [resting(get_object(n), xy, yaw) for n, xy, yaw in objects]
    station = build_station(scenario, SceneSpec(seed=0, target="jello_box", objects=placed))
    return station, capture_frame(station)


def test_detector_prefers_the_objects_next_to_the_named_one(scenario):
    """A jello box with a soup can beside it and a cracker box 20 cm away: with the jello box
    excluded the detector's best-supported object is the cracker box; given the jello box's
    outline on its ``near`` input it names the soup can."""
    from perception.detection import detect_candidates
    from perception.detector_system import GraspDetector
    from station.sim.paths import DEFAULT_LIBRARY
    from station.testing import camera_inputs, fix_inputs

    station, frame = _near_scene(scenario)
    detector = GraspDetector(DEFAULT_LIBRARY, intrinsics=station.intrinsics(), any_target=True)
    ctx = detector.CreateDefaultContext()
    fix_inputs(detector, ctx, **camera_inputs(frame), exclude=["jello_box", "unknown"])
    anywhere = detector.GetOutputPort("candidates").Eval(ctx)
    assert anywhere.diagnostics["target"] == "cracker_box", anywhere.diagnostics["ranking"]
    assert detector.GetOutputPort("observation").Eval(ctx).target == "cracker_box"

    jello = detect_candidates(detector.library.get("jello_box"), frame.color, frame.depth,
                              frame.K, frame.X_WC)
    assert jello.candidates and jello.diagnostics["target_outline"]
    detector.GetInputPort("near").FixValue(ctx, jello.diagnostics["target_outline"])
    near = detector.GetOutputPort("candidates").Eval(ctx)
    assert near.diagnostics["target"] == "soup_can" and near.diagnostics["near"] is True
    assert near.candidates


def test_the_oracle_is_not_blocked_by_what_lies_below_its_fingertips(scenario):
    """A soda can standing between a book and a pair of scissors: the finger regions of the
    grasps closing towards them show them in the label image, so label-only checks drop
    those grasps; with the rendered depth their tops lie below the fingertips' reach and
    every grasp of the can is kept."""
    from pydrake.math import RigidTransform

    from perception.grasp3d import FINGERTIP_BELOW
    from station.scenes.geometry import resting
    from station.sim.builder import build_station
    from station.sim.catalog import get_object
    from station.sim.scene_spec import PlacedObject, SceneSpec
    from station.testing import capture_frame
    from station.truth.oracle import oracle_candidates, pixel_heights

    can = get_object("soda_can")
    standing = PlacedObject.from_pose(can.name, RigidTransform(
        [0.6, 0.0, 0.5 * can.extents()[2] + 1e-3]))
    low = [resting(get_object("book"), (0.6, -0.078), 0.0),
           resting(get_object("scissors"), (0.6, 0.073), 0.0)]
    station = build_station(scenario, SceneSpec(seed=0, target=can.name,
                                                objects=[standing, *low]))
    frame = capture_frame(station)
    args = (can, standing.pose(), frame.label, station.object_label(can.name),
            station.obstacle_labels(can.name), frame.K, frame.X_WC)
    label_only = oracle_candidates(*args, fingertip_below=FINGERTIP_BELOW)
    with_depth = oracle_candidates(*args, fingertip_below=FINGERTIP_BELOW,
                                   heights=pixel_heights(frame.depth, frame.K, frame.X_WC))
    assert len(label_only) < len(with_depth) == 8, (len(label_only), len(with_depth))


def _book(declutter=2, max_failures=2):
    from station.tasks.retrieve import EpisodeConfig, _Retrieval

    return _Retrieval(EpisodeConfig(declutter=declutter, max_failures=max_failures), "tea_box")


def _try(name, executed, success, placed=None):
    """An attempt entry: the judge's ``success``, the cycle's ``placed`` (default: the same)."""
    return {"object": name, "target": name, "executed": executed, "success": success,
            "placed": success if placed is None else placed,
            "reason": None if success else "why"}


def test_retrieval_bookkeeping_alternates_and_stops():
    """A blocked target hands the turn to a removal; a removal whose plan fails is skipped
    next time; the budget counts executed removals only; the target binned by its own grasp
    ends the episode as picked, binned along with a removal as not."""
    book = _book(declutter=2)
    assert book.go_on()
    book.add(_try("tea_box", False, False), [])
    assert book.remove_next
    book.add(_try("book", False, False), [])  # its plan failed: skipped, still removing
    assert book.remove_next and book.skip == ["book"] and book.removals == 0
    book.add(_try("sponge", True, True), ["sponge"])
    assert not book.remove_next and book.removed == ["sponge"] and book.skip == []
    book.add(_try("tea_box", False, False), ["sponge"])
    book.add(_try("jello_box", True, False), ["sponge"])  # a failed removal grasp
    assert book.removals == 2 and book.failures == 1 and book.go_on()
    book.add(_try("tea_box", False, False), ["sponge"])
    assert not book.go_on() and "after 2 removal grasps" in book.end
    assert [a["role"] for a in book.attempts] == ["target", "remove", "remove", "target",
                                                 "remove", "target"]

    picked = _book()
    picked.add(_try("tea_box", True, True), ["tea_box"])
    assert picked.end == "target picked" and not picked.go_on()
    along = _book()
    along.add(_try("tea_box", False, False), [])
    along.add({**_try("book", True, False), "reason": "collateral"}, ["book", "tea_box"])
    assert along.end.startswith("target went into the bin with a remove grasp")

    failing = _book(max_failures=2)
    failing.add(_try("tea_box", True, False), [])
    failing.add(_try("tea_box", True, False), [])
    assert not failing.go_on() and failing.end == "2 consecutive failed grasps"

    # the turn, the skip list and the failures follow the cycle; the judge only scores
    cycle = _book()
    cycle.add(_try("tea_box", False, False), [])
    cycle.add(_try("book", False, False), [])
    cycle.add(_try("sponge", True, False, placed=True), [])  # placed, though not judged so
    assert cycle.skip == [] and cycle.failures == 0 and cycle.removed == []
    cycle.add(_try("tea_box", True, True, placed=False), [])  # judged fine, the cycle missed
    assert cycle.failures == 1 and cycle.go_on()


def _attempts(record):
    return [(a["role"], a["object"], a["executed"], a["success"]) for a in record["attempts"]]


def test_ours_moves_the_cracker_box_off_the_tuna_can_then_picks_it():
    """Camera only: no grasp of the tuna can transfers to its visible part (nothing
    executed), the cracker box lying on it goes into the bin; the next look finds the can's
    axis blocked by the scissors beside it and refuses the pose beside the axis (a can
    squeezed on a chord turns out of the hand; since the pads must meet the target square,
    `pads_on_target` refuses it before the chord check does), the scissors go into the bin,
    and the third look picks the tuna can."""
    from station.tasks.retrieve import EpisodeConfig, run_retrieval

    record = run_retrieval(EpisodeConfig(method="ours", visible_fraction=VISIBLE,
                                         scene_family="pile", declutter=3), SEED)
    assert record["graspable"] is False and record["target"] == "tuna_can"
    assert record["pick_success"] and record["target_in_bin"], record["attempts"]
    assert record["removed"] == ["cracker_box", "scissors"] and record["removal_grasps"] == 2
    assert _attempts(record) == [("target", "tuna_can", False, False),
                                 ("remove", "cracker_box", True, True),
                                 ("target", "tuna_can", False, False),
                                 ("remove", "scissors", True, True),
                                 ("target", "tuna_can", True, True)]

    none = run_retrieval(EpisodeConfig(method="ours", visible_fraction=VISIBLE,
                                       scene_family="pile", declutter=0), SEED)
    assert not none["pick_success"] and none["removed"] == []
    assert none["end_reason"] == "target still not graspable after 0 removal grasps"


@pytest.mark.slow
def test_oracle_retrieves_the_tuna_can_on_ground_truth():
    """The oracle on the same scene: its target grasps are all blocked, it removes the
    most graspable object touching the tuna can's pixels and then picks the tuna can."""
    from station.tasks.retrieve import EpisodeConfig, run_retrieval

    record = run_retrieval(EpisodeConfig(method="oracle", visible_fraction=VISIBLE,
                                         scene_family="pile"), SEED)
    first = record["attempts"][0]
    assert first["role"] == "target" and "all_blocked" in first["reason"]
    assert record["attempts"][1]["role"] == "remove"
    assert record["pick_success"], record["attempts"]


@pytest.mark.parametrize("extra, match", [
    ("--declutter 2", "--declutter needs --task retrieve"),
    ("--task retrieve --declutter 99", "--declutter takes 0..8"),
    ("--task retrieve --declutter x", "--declutter must be an integer"),
    ("--task retrieve --rounds 3", "--rounds needs --task clear"),
])
def test_retrieve_flags_are_checked(tmp_path, capsys, extra, match):
    from station.cli import main

    out = tmp_path / "out"
    assert main(["evaluate", "--episodes", "1", "--methods", "ours", "--out", str(out),
                 *extra.split()]) == 2
    assert match in capsys.readouterr().err and not out.exists()
