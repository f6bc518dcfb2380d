"""The target's sides beyond its mapped outline (``perception.scene_cloud.descending_sides``).

A template seen from above maps onto a scene target as the outline of its top; a camera off to
the side also sees the target's flank beyond it. `dev` YCB episodes 8 and 31: a lying soup
can's flank, 20 px beyond the outline at 1280x960, was marked foreign, and every grasp was
refused with a jaw "on sensed points" (its own side). Rendered here with a lying bottle: the
outline is its pixels more than 58 mm up (the top a template would give); a jello box
touches the flank the camera sees.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from pydrake.math import RigidTransform

from perception.grasp import GraspCandidate
from perception.scene_cloud import (
    OUTLINE_GROW,
    grown_target,
    sense_cloud,
    side_grow_px,
    world_image,
)
from planning.run_pick import station_workspace
from planning.sensed_scene import SensedPlanningScene
from station.sim.catalog import get_object
from station.sim.cell import build_cell
from station.testing import capture_frame, place, staged_station
from station.truth.oracle import top_down_rotation

TARGET, NEIGHBOUR = "water_bottle", "jello_box"
XY = (0.62, 0.17)
TOP = 0.058  # m: the outline covers the bottle's pixels higher than this


def _bottle(neighbour: bool):
    """(station, camera frame, the outline of the bottle's top, seed pixels on it); with
    ``neighbour``, the jello box touches the flank the camera sees (world +y)."""
    r = 0.5 * get_object(TARGET).extents()[0]
    half = 0.5 * float(np.sort(get_object(NEIGHBOUR).extents())[1])
    objects = [place(TARGET, XY)]
    if neighbour:
        objects.append(place(NEIGHBOUR, (XY[0], XY[1] + r + half + 0.002)))
    station = staged_station(*objects)
    frame = capture_frame(station)
    true = frame.label == station.object_label(TARGET)
    top = true & (world_image(frame.depth, frame.K, frame.X_WC)[2] > TOP)
    contours, _ = cv2.findContours(top.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    outline = max(contours, key=cv2.contourArea)[:, 0].astype(float)
    rows, cols = np.nonzero(cv2.erode(top.astype(np.uint8), np.ones((5, 5), np.uint8)))
    seeds = np.c_[cols, rows][::40].astype(float)
    return station, frame, outline, seeds


@pytest.fixture(scope="module")
def bottle():
    return _bottle(neighbour=True)


@pytest.fixture(scope="module")
def lone_bottle():
    return _bottle(neighbour=False)


def test_the_flank_beyond_the_outline_is_the_targets_and_the_neighbour_is_not(bottle):
    station, frame, outline, seeds = bottle
    true = frame.label == station.object_label(TARGET)
    neighbour = frame.label == station.object_label(NEIGHBOUR)
    assert neighbour.sum() > 1000
    height = world_image(frame.depth, frame.K, frame.X_WC)[2]
    grow = side_grow_px(frame.K, frame.depth, seeds)
    assert grow > OUTLINE_GROW
    sides = grown_target(frame.depth, outline, seeds, height, grow)
    outline_only = grown_target(frame.depth, outline, seeds)
    assert (outline_only & true).sum() < 0.9 * true.sum()  # the flank is missed
    assert (sides & true).sum() > 0.97 * true.sum()
    # its flat top, touching the flank, is not followed (the ring at the contact, as before)
    assert (sides & neighbour).sum() <= (outline_only & neighbour).sum() < 0.03 * neighbour.sum()
    table_z = float(np.nanmin(height))
    assert np.all(height[sides & ~true & ~neighbour] < table_z + 0.005)  # and the table


@pytest.mark.parametrize("follow_sides", [True, False])
def test_a_grasp_across_the_bottle_is_refused_only_when_its_flank_is_foreign(
        lone_bottle, follow_sides, monkeypatch):
    station, frame, outline, seeds = lone_bottle
    if not follow_sides:
        monkeypatch.setattr("perception.scene_cloud.SIDE_GROW", 0.0)
    cloud = sense_cloud(frame.depth, frame.K, frame.X_WC, station_workspace(station), outline,
                        seeds=seeds)
    cell = build_cell(station.scenario)
    scene = SensedPlanningScene(cell.diagram, cell.plant, cell.scene_graph,
                                station.plant.GetDefaultPositions(station.arm), cloud)
    info = get_object(TARGET)
    X = RigidTransform(top_down_rotation(np.array([0.0, 1.0])), [*XY, info.resting_height()])
    checked, why = scene.grasp_check(GraspCandidate(X.GetAsMatrix4(), 1.0,
                                                    float(info.extents()[0]), "test"))
    if follow_sides:
        assert checked is not None, why
    else:
        assert checked is None and "jaw" in str(why), why
