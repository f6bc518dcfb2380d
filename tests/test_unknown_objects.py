"""Model-free grasps on depth blobs no template explains, on real renders and a real round."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from station.catalog import get_object
from station.scene_spec import PlacedObject, SceneSpec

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
    from station.builder import build_station
    from station.camera_io import capture

    spec = SceneSpec(0, ON_SIDE[0], [_on_side(*ON_SIDE), _upright(*CAN)])
    station = build_station(scenario, spec)
    return station, capture(station, station.diagram.CreateDefaultContext())


@pytest.fixture(scope="module")
def grasper(scenario):
    from station.clear_task import unknown_grasper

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
    from station.paths import DEFAULT_LIBRARY

    station, _ = rendered
    library = TemplateLibrary.load(DEFAULT_LIBRARY)
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    det = builder.AddSystem(GraspDetector(library, intrinsics=station.intrinsics(),
                                          any_target=True, unknown=grasper))
    for port in ("color_image", "depth_image", "X_WC"):
        builder.Connect(st.GetOutputPort(f"camera.{port}"), det.GetInputPort(port))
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


@pytest.mark.slow  # ~30 s: a whole simulated round
def test_clear_round_picks_an_object_no_template_explains(scenario):
    from station.clear_task import EpisodeConfig, _perception_round, _Round

    spec = SceneSpec(0, ON_SIDE[0], [_on_side(*ON_SIDE)])
    config = EpisodeConfig(method="ours", objects=1)
    book = _Round(config)
    _perception_round(config, scenario, spec, book)
    assert book.attempts and book.attempts[0]["target"] == "unknown", book.attempts
    assert book.attempts[0]["success"], book.attempts[0]["reason"]
    assert book.end == "table clear"
    without = dataclasses.replace(config, unknown_objects=False)
    off = _Round(without)
    _perception_round(without, scenario, spec, off)
    assert not off.attempts and off.end.startswith("nothing detected")
