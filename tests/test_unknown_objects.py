"""Model-free grasps on depth blobs no template explains, on real renders and a real round."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from station.sim.catalog import get_object
from station.sim.scene_spec import PlacedObject, SceneSpec

ON_SIDE = ("jello_box", (0.60, 0.05))  # stood on a long side: a face no template view holds
CAN = ("soda_can", (0.52, -0.12))


def _on_side(name: str, xy) -> PlacedObject:
    half = 0.5 * get_object(name).extents()[1]
    return PlacedObject.from_pose(name, RigidTransform(RollPitchYaw(math.pi / 2, 0, 0.3),
                                                       [*xy, half + 1e-3]))


def _upright(name: str, xy) -> PlacedObject:
    from station.scenes.geometry import resting

    return resting(get_object(name), xy, 0.0)


@pytest.fixture(scope="module")
def rendered(scenario):
    from station.sim.builder import build_station
    from station.sim.camera_io import capture

    spec = SceneSpec(0, ON_SIDE[0], [_on_side(*ON_SIDE), _upright(*CAN)])
    station = build_station(scenario, spec)
    return station, capture(station, station.diagram.CreateDefaultContext())


@pytest.fixture(scope="module")
def grasper(scenario):
    from station.tasks.clear import unknown_grasper

    return unknown_grasper(scenario)


def test_blobs_are_the_objects_and_grasps_lie_on_the_largest(rendered, grasper):
    station, frame = rendered
    blobs = grasper.blobs(frame.depth, frame.K, frame.X_WC)
    assert len(blobs) == 2
    masks = {n: frame.label == station.object_label(n) for n in (ON_SIDE[0], CAN[0])}
    largest = max(masks, key=lambda n: masks[n].sum())
    iou = (blobs[0] & masks[largest]).sum() / (blobs[0] | masks[largest]).sum()
    assert iou > 0.7, iou
    out = grasper.detect(frame.color, frame.depth, frame.K, frame.X_WC, "nothing_detected")
    assert out.reason is None and out.candidates
    assert out.diagnostics["target"] == "unknown"
    diag = out.diagnostics
    assert len(diag["target_pixels"]) > 50 and len(diag["target_outline"]) >= 3
    xy = dict([ON_SIDE, CAN])[largest]
    for cand in out.candidates:
        assert np.linalg.norm(cand.X_WG[:2, 3] - xy) < 0.06
        assert cand.X_WG[2, 1] == pytest.approx(-1.0)  # top-down approach
    empty = type(grasper)(grasper.net, (2.0, 2.5, 2.0, 2.5))  # a region with nothing in it
    none = empty.detect(frame.color, frame.depth, frame.K, frame.X_WC, "too_few_matches",
                        {"templates": 3})
    assert none.candidates == [] and none.reason == "too_few_matches"
    assert none.diagnostics == {"templates": 3}


def test_detector_falls_back_only_when_no_template_is_detected(rendered, grasper):
    from pydrake.systems.framework import DiagramBuilder

    from perception.detector_system import GraspDetector
    from perception.templates import TemplateLibrary
    from station.sim.camera_io import connect_camera
    from station.sim.paths import DEFAULT_LIBRARY

    station, _ = rendered
    library = TemplateLibrary.load(DEFAULT_LIBRARY)
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    det = builder.AddSystem(GraspDetector(library, intrinsics=station.intrinsics(),
                                          any_target=True, unknown=grasper))
    connect_camera(builder, st, det)
    context = builder.Build().CreateDefaultContext()
    ctx = det.GetMyContextFromRoot(context)
    found = det.GetOutputPort("candidates").Eval(ctx)
    assert found.diagnostics["target"] == CAN[0]  # a template is detected: no fallback
    det.GetInputPort("exclude").FixValue(ctx, [CAN[0]])
    unknown = det.GetOutputPort("candidates").Eval(ctx)
    assert unknown.candidates and unknown.diagnostics["target"] == "unknown"
    assert unknown.diagnostics["template_reason"] in ("nothing_detected", "too_few_matches")
    det.GetInputPort("exclude").FixValue(ctx, [CAN[0], "unknown"])
    assert det.GetOutputPort("candidates").Eval(ctx).candidates == []


def test_an_object_recognised_in_a_pose_no_grasp_holds_is_not_unknown(rendered, grasper,
                                                                       tmp_path):
    """A soda-can template whose views hold no grasp: ``detect_any`` recognises the can,
    detects nothing, and outlines the can as explained; the fallback then grasps the other
    object only, and nothing once both are explained."""
    import cv2

    from perception.detect_any import NOTHING_DETECTED, UNGRASPABLE, detect_any
    from perception.scene_cloud import outline_mask
    from perception.templates import TemplateLibrary
    from station.sim.paths import DEFAULT_LIBRARY

    station, frame = rendered
    can = TemplateLibrary.load(DEFAULT_LIBRARY).get(CAN[0])
    lib = TemplateLibrary(tmp_path / "lib", create=True)
    lib.add_template(CAN[0], can.image, depth=can.depth, mask=can.mask, K=can.K,
                     allow_no_grasps=True)
    found = detect_any(lib, frame.color, frame.depth, frame.K, frame.X_WC)
    assert found.candidates == [] and found.reason == NOTHING_DETECTED
    (outline,) = found.diagnostics[UNGRASPABLE]
    can_px = frame.label == station.object_label(CAN[0])
    drawn = outline_mask(np.asarray(outline), can_px.shape)
    assert (drawn & can_px).sum() > 0.8 * can_px.sum()
    out = grasper.detect(frame.color, frame.depth, frame.K, frame.X_WC, found.reason,
                         found.diagnostics)
    xy = dict([ON_SIDE, CAN])
    assert out.candidates and all(np.linalg.norm(c.X_WG[:2, 3] - xy[ON_SIDE[0]]) < 0.06
                                  for c in out.candidates)
    jello = (frame.label == station.object_label(ON_SIDE[0])).astype(np.uint8)
    contours, _ = cv2.findContours(jello, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    both = {UNGRASPABLE: [outline, max(contours, key=cv2.contourArea)[:, 0].tolist()]}
    none = grasper.detect(frame.color, frame.depth, frame.K, frame.X_WC, NOTHING_DETECTED,
                          both)
    assert none.candidates == [] and none.reason == NOTHING_DETECTED


def _jello_on_book(scenario, *others: PlacedObject):
    """A station with a jello box on its side lying on a book (and ``others``), and its
    camera frame."""
    from station.scenes.staged import jello_on_book
    from station.sim.builder import build_station
    from station.sim.camera_io import capture

    station = build_station(scenario, jello_on_book(*others))
    return station, capture(station, station.diagram.CreateDefaultContext())


def _any_target_detections(station, grasper, *specs: tuple[bool, list[str]]):
    """The candidates of one any-target ``GraspDetector`` per (``on_top_first``, its
    ``exclude`` input) of ``specs``, in ``station``'s default context."""
    from pydrake.systems.framework import DiagramBuilder

    from perception.detector_system import GraspDetector
    from perception.templates import TemplateLibrary
    from station.sim.camera_io import connect_camera
    from station.sim.paths import DEFAULT_LIBRARY

    library = TemplateLibrary.load(DEFAULT_LIBRARY)
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    dets = [builder.AddSystem(GraspDetector(library, intrinsics=station.intrinsics(),
                                            any_target=True, unknown=grasper,
                                            on_top_first=flag)) for flag, _ in specs]
    for det in dets:
        connect_camera(builder, st, det)
    context = builder.Build().CreateDefaultContext()
    out = []
    for det, (_, exclude) in zip(dets, specs, strict=True):
        ctx = det.GetMyContextFromRoot(context)
        det.GetInputPort("exclude").FixValue(ctx, list(exclude))
        out.append(det.GetOutputPort("candidates").Eval(ctx))
    return out


def test_what_lies_on_the_detected_object_is_picked_first(scenario, grasper):
    """A jello box on its side lying on a book: the book is detected (the jello box's face has
    no template view); the pixels inside its outline that rise over its top are the jello
    box, whose network grasps come first: lifting the book would carry it into the bin."""
    from perception.on_top import covering_blob

    station, frame = _jello_on_book(scenario)
    first, plain = _any_target_detections(station, grasper, (True, []), (False, []))
    assert plain.candidates and plain.diagnostics["target"] == "book"
    jello = frame.label == station.object_label(ON_SIDE[0])
    blob = covering_blob(frame.depth, frame.K, frame.X_WC, plain.diagnostics["target_outline"],
                         plain.diagnostics["target_pixels"])
    assert blob is not None and (blob & jello).sum() / (blob | jello).sum() > 0.6
    assert first.candidates and first.diagnostics["target"] == "unknown"
    assert first.diagnostics["on_top_of"] == "book"
    g = first.candidates[0]
    assert jello[int(round(g.image_grasp.y)), int(round(g.image_grasp.x))]
    assert np.linalg.norm(g.X_WG[:2, 3] - [0.6, 0.0]) < 0.06
    alone = covering_blob(frame.depth, frame.K, frame.X_WC, plain.diagnostics["target_outline"],
                          plain.diagnostics["target_pixels"][:3])
    assert alone is None  # too few features to know the book's top
    holes = np.full_like(frame.depth, np.nan)  # no valid depth at all: nothing lies on it
    assert covering_blob(holes, frame.K, frame.X_WC, plain.diagnostics["target_outline"],
                         plain.diagnostics["target_pixels"]) is None


def test_an_object_under_one_that_cannot_be_grasped_is_left_for_another(scenario, grasper,
                                                                       monkeypatch):
    """With unknown objects excluded (the jello box's grasps were refused), the book under
    it is not picked (the jello box would go along): the detector takes the soup can, whose
    detection scores below the book's; with nothing else to take, the book is still output
    (a grasp is better than none). The detection score's centring factor is off here: with
    it the can outranks the book anyway (the jello box hides the book's middle, so its free
    grasps lie towards its ends), and the pass-over would not be exercised."""
    import perception.detect_any as detect_any_module

    can = ("soup_can", CAN[1])
    centred, = _any_target_detections(_jello_on_book(scenario, _upright(*can))[0], grasper,
                                      (False, []))
    assert centred.diagnostics["target"] == can[0], centred.diagnostics["ranking"]
    monkeypatch.setattr(detect_any_module, "CENTRING_POWER", 0.0)
    station, _ = _jello_on_book(scenario, _upright(*can))
    plain, first = _any_target_detections(station, grasper, (False, []), (True, ["unknown"]))
    assert plain.diagnostics["target"] == "book"  # the best-supported template
    assert first.candidates and first.diagnostics["target"] == can[0]
    assert np.linalg.norm(first.candidates[0].X_WG[:2, 3] - can[1]) < 0.04
    alone, _ = _jello_on_book(scenario)
    only, = _any_target_detections(alone, grasper, (True, ["unknown"]))
    assert only.candidates and only.diagnostics["target"] == "book"


@pytest.mark.slow  # ~30 s: a whole simulated round
def test_clear_round_picks_an_object_no_template_explains(scenario):
    from station.tasks.clear import EpisodeConfig, Round, _perception_round

    spec = SceneSpec(0, ON_SIDE[0], [_on_side(*ON_SIDE)])
    config = EpisodeConfig(method="ours", objects=1)
    book = Round(config)
    _perception_round(config, scenario, spec, book)
    assert book.attempts and book.attempts[0]["target"] == "unknown", book.attempts
    assert book.attempts[0]["success"], book.attempts[0]["reason"]
    assert book.end == "table clear"
    without = dataclasses.replace(config, unknown_objects=False)
    off = Round(without)
    _perception_round(without, scenario, spec, off)
    assert not off.attempts and off.end.startswith("nothing detected")


def _tea_boxes_side_by_side() -> SceneSpec:
    """A tea box and its mint look-alike lying side by side, long sides touching."""
    from station.scenes.geometry import half_extent_along, resting

    tall, low = get_object("tea_box"), get_object("tea_box_mint")
    gap = half_extent_along(tall, 0.0, 0.5 * math.pi) + half_extent_along(low, 0.0, 0.5 * math.pi)
    objects = [resting(tall, (0.6, -0.04), 0.0), resting(low, (0.6, -0.04 + gap + 5e-4), 0.0)]
    return SceneSpec(0, tall.name, objects)


def test_a_round_whose_objects_left_are_all_refused_says_so(scenario):
    """Two tea boxes side by side, touching, no pushes and no sideways tilts: a jaw of every
    grasp across either lands on the other (raised onto its top, a pad would overlap too
    little of its own box), and their merged depth blob is wider than the gripper opens. The
    round ends naming what the planner refused, not as if nothing had been seen. (With the
    default tilts a grasp of the merged blob tilted 20 deg plans and the round clears.)"""
    from station.tasks.clear import GRASPS_REFUSED, EpisodeConfig, Round, _perception_round

    config = EpisodeConfig(method="ours", objects=2, pushes=0,
                           pick={"planner": {"tilt_angles": ()}})
    book = Round(config)
    _perception_round(config, scenario, _tea_boxes_side_by_side(), book)
    assert not any(a["executed"] for a in book.attempts), book.attempts
    assert book.end.startswith(GRASPS_REFUSED), book.end
    assert "tea_box" in book.end and "tea_box_mint" in book.end


def test_a_boxed_in_object_is_pushed_out_of_its_row_then_both_are_picked(scenario):
    """The same two boxes with the default one push per attempt: the first attempt's grasps
    are all blocked by the neighbour, so the closed gripper slides the box along its long
    axis (``planning.push_planner``, from the sensed scene only), the camera looks again and
    the box is picked; then the other one. Real Drake physics and renders."""
    from station.tasks.clear import EpisodeConfig, Round, _perception_round

    config = EpisodeConfig(method="ours", objects=2)
    book = Round(config)
    _perception_round(config, scenario, _tea_boxes_side_by_side(), book)
    assert book.end == "table clear", (book.end, book.attempts)
    first = book.attempts[0]
    assert first["success"] and len(first["pushes"]) == 1, first
    assert first["pushes"][0].startswith("pushed ")
    assert len(book.attempts) == 2 and all(a["success"] for a in book.attempts)


def test_a_blob_wider_than_the_stroke_is_passed_over_for_one_that_fits(tmp_path):
    """A box lying flat, wider than the WSG's 110 mm stroke in every direction (the YCB
    cracker box, unrecognised, drew 9 grasps that closed on air or slid in the `test`
    clear-the-table rounds): none of the network's rectangles on it is kept, and the
    fallback grasps the next blob, a book, whose width fits."""
    from test_object_sets import BOOK, write_sdf_object, write_set

    from station.sim.scenario import load_scenario, with_object_set
    from station.tasks.clear import unknown_grasper
    from station.testing import capture_frame, place, staged_station

    write_sdf_object(tmp_path / "models", "flat_tray", size=(0.21, 0.16, 0.06))
    scenario = with_object_set(load_scenario(), str(write_set(
        tmp_path / "set.yaml", ["models/flat_tray.sdf", BOOK])))
    station = staged_station(place("flat_tray", (0.62, 0.04)), place("book", (0.45, -0.16)),
                             scenario=scenario)
    frame = capture_frame(station)
    grasper = unknown_grasper(scenario)
    wide, book = (frame.label == station.object_label(n) for n in ("flat_tray", "book"))
    blobs = grasper.blobs(frame.depth, frame.K, frame.X_WC)
    assert len(blobs) == 2 and (blobs[0] & wide).sum() > 0.9 * wide.sum()
    alone = grasper.detect_blob(frame.color, frame.depth, frame.K, frame.X_WC, blobs[0], "x")
    assert not alone.candidates and alone.diagnostics["too_wide_blobs"] == 1
    out = grasper.detect(frame.color, frame.depth, frame.K, frame.X_WC, "nothing_detected")
    assert out.candidates and out.diagnostics["too_wide_blobs"] == 1
    centres = np.array([np.asarray(c.X_WG)[:2, 3] for c in out.candidates])
    assert np.all(np.linalg.norm(centres - [0.45, -0.16], axis=1) < 0.08)
    u, v = np.asarray(out.diagnostics["target_pixels"], int).T
    assert book[v, u].mean() > 0.9
    # on the book alone, a rectangle closing along its 150 mm length is dropped
    for c in out.candidates:
        closing = np.asarray(c.X_WG)[:2, 0]
        assert abs(closing[1]) > 0.6, closing  # across the book (its length lies along x)
