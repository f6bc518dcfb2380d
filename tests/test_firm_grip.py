"""A firm grip where nothing lies on the target (``Scenario.gripper_firm_force``).

The WSG commanded shut presses with kp x opening (about 8 N on a 39 mm box at Drake's
200 N/m). With a firm force the cycle commands the fingers past shut, so they press with at
least that force, but only where nothing lies on the target: what the camera sees over the
target's outline (``SceneCloud.covered``, from the depth image alone), or for the oracle an
object resting on it in the simulator. Real renders, real detector, real diagrams.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from perception.scene_cloud import COVER_MARGIN, cover_share
from planning.planning_scene import PlanningScene
from station.sim.catalog import get_object
from station.sim.scenario import load_scenario
from station.testing import place, run_cycle, sensed_scene, staged_station

TARGET, ON_TOP = "cereal_box", "sponge"


def _stacked() -> list:
    """The cereal box on the table, the sponge lying on it (or nothing on it)."""
    box = place(TARGET, (0.6, 0.0))
    top = place(ON_TOP, (0.6, 0.01), lift=2 * get_object(TARGET).resting_height() + 1e-4)
    return [box, top]


def _scenes(objects):
    """(sensed planning scene from the camera with ``ours``' detection, truth scene)."""
    station = staged_station(*objects, target=TARGET)
    sensed, _ = sensed_scene(station, TARGET)
    ctx = station.diagram.CreateDefaultContext()
    truth = PlanningScene(station.diagram, station.plant, station.scene_graph, ctx,
                          station.object_body(TARGET))
    return sensed, truth


def test_cover_is_what_is_nearer_than_the_plane_through_the_matched_pixels():
    """A target whose top tilts 1 mm per pixel column (40 mm across the outline) with a
    20 x 10 px object lying on it: only that object is cover, found from the plane through
    the seeds; a constant ``target_depth`` takes the tilted top's nearest part for cover."""
    rows, cols = np.mgrid[0:60, 0:60]
    depth = (0.80 - 0.001 * (cols - 10)).astype(np.float32)  # nearer to the right
    region = (rows >= 10) & (rows < 50) & (cols >= 10) & (cols < 50)  # 1600 outline pixels
    depth[12:22, 30:50] -= 2 * COVER_MARGIN  # the object lying on it: 200 px
    depth[0:5, 0:5] = 0.5  # nearer, but outside the outline
    seeds = np.array([(u, v) for u in range(12, 30, 4) for v in range(25, 48, 5)], float)
    assert cover_share(depth, region, seeds) == pytest.approx(200 / 1600)
    flat = cover_share(depth, region, None, float(np.median(depth[region])))
    assert flat > 300 / 1600  # the tilted top's nearest 200 px, too
    depth[12:22, 30:50] += 1.5 * COVER_MARGIN  # within the margin of the top: not cover
    assert cover_share(depth, region, seeds) == 0.0
    assert cover_share(depth, np.zeros_like(region), seeds) is None
    assert cover_share(depth, region, seeds[:2]) is None  # too few seeds, no depth


def test_something_lying_on_the_target_is_seen_by_the_camera_and_known_to_the_oracle():
    sensed, truth = _scenes(_stacked())
    assert sensed.cloud.covered > 0.2 and sensed.target_covered()
    assert truth.target_covered()
    sensed, truth = _scenes(_stacked()[:1])
    assert sensed.cloud.covered < sensed.config.max_cover and not sensed.target_covered()
    assert not truth.target_covered()


def test_the_cycle_squeezes_only_a_target_nothing_lies_on():
    """``ours`` alone on the box: commanded past shut (one firm grip) and in the bin; with
    the sponge on it the oracle's cycle grips as commanded shut (no firm grip), unless it
    is told to squeeze under cover too (as clearing the table does)."""
    scenario = dataclasses.replace(load_scenario(), gripper_firm_force=80.0)
    alone = run_cycle(staged_station(_stacked()[0], scenario=scenario), "ours",
                      target=TARGET, timeout=30.0)
    assert alone.done and alone.in_bin == [TARGET], alone.reason
    assert alone.status.firm_grips == 1
    covered = run_cycle(staged_station(*_stacked(), target=TARGET, scenario=scenario),
                        "oracle", target=TARGET, timeout=30.0,
                        stop=lambda s: s.mode == "LIFT")
    assert covered.status.history[-1][0] in ("LIFT", "FAILED"), covered.status.history
    assert "CLOSE" in covered.status.stage_times and covered.status.firm_grips == 0
    under = run_cycle(staged_station(*_stacked(), target=TARGET, scenario=scenario),
                      "oracle", target=TARGET, timeout=30.0, pick={"firm_under_cover": True},
                      stop=lambda s: s.mode == "LIFT")
    assert under.status.firm_grips == 1
