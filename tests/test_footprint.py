"""A target wider than the gripper opens in every direction is refused before any IK.

The YCB cracker box lying flat is 158 x 207 mm; the WSG opens 110 mm. A grasp near one of its
corners closes on a short chord there, which the jaws' own width check passes, and the box
turns out of the pads. The sensed cloud measures the target's outline at its depth
(``SceneCloud.footprint``: a template's outline is the whole face, hidden parts included)
and the sensed scene refuses every grasp of a target wider than the gripper opens in every
direction (``Refusal.TOO_WIDE``). Real renders, the real detector and model-free grasper.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from perception.detection import detect_candidates
from perception.scene_cloud import outline_footprint, sense_cloud
from perception.templates import TemplateLibrary
from planning.refusals import Refusal, code_of
from planning.run_pick import station_workspace
from planning.sensed_scene import SensedPlanningScene
from station.sim.builder import build_station
from station.sim.cell import build_cell
from station.sim.object_sets import LOCAL_DRAKE_MODELS
from station.sim.paths import DEFAULT_LIBRARY
from station.sim.scenario import load_scenario, with_object_set
from station.sim.scene_spec import SceneSpec
from station.testing import capture_frame, place

needs_ycb = pytest.mark.skipif(not (LOCAL_DRAKE_MODELS / "ycb").is_dir(),
                               reason="no local drake_models package")


def test_outline_footprint_is_the_outlines_narrowest_width_at_its_depth():
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    X_WC = RigidTransform(RollPitchYaw(math.pi, 0, 0), [0.6, 0.0, 0.8]).GetAsMatrix4()
    # a 150 x 60 px rectangle turned 30 deg, 0.75 m from the camera: 187.5 x 75 mm
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    corners = np.array([[-75, -30], [75, -30], [75, 30], [-75, 30]]) @ [[c, s], [-s, c]]
    outline = corners + [320, 240]
    assert outline_footprint(outline, K, X_WC, 0.75) == pytest.approx(0.075, rel=1e-3)
    assert outline_footprint(outline, K, X_WC, None) is None
    assert outline_footprint(outline[:2], K, X_WC, 0.75) is None


def _sensed(scenario, name: str, library: str | None):
    """(sensed planning scene of ``name`` lying alone at (0.6, 0), marked from ``ours``'
    detection with ``library``, else from the model-free grasper's blob; the candidates)."""
    from station.tasks.clear import unknown_grasper

    station = build_station(scenario, SceneSpec(0, name, [place(name, (0.6, 0.0))]))
    frame = capture_frame(station)
    if library:
        found = detect_candidates(TemplateLibrary.load(library).get(name), frame.color,
                                  frame.depth, frame.K, frame.X_WC, "ours")
    else:
        found = unknown_grasper(scenario).detect(frame.color, frame.depth, frame.K,
                                                 frame.X_WC, "nothing_detected")
    assert found.candidates, found.reason
    d = found.diagnostics
    cloud = sense_cloud(frame.depth, frame.K, frame.X_WC, station_workspace(station),
                        np.asarray(d["target_outline"]), d.get("target_depth"),
                        seeds=np.asarray(d["target_pixels"]))
    cell = build_cell(scenario)
    q0 = station.plant.GetDefaultPositions(station.arm)
    return SensedPlanningScene(cell.diagram, cell.plant, cell.scene_graph, q0, cloud), \
        found.candidates


@needs_ycb
def test_every_grasp_of_the_flat_cracker_box_is_refused_as_too_wide():
    scene, candidates = _sensed(with_object_set(load_scenario(), "ycb"), "003_cracker_box",
                                None)
    assert 0.15 < scene.cloud.footprint < 0.17  # its 158 mm side
    for candidate in candidates:
        checked, why = scene.grasp_check(candidate)
        assert checked is None and code_of(why) is Refusal.TOO_WIDE, why


@pytest.mark.parametrize("library", [DEFAULT_LIBRARY, None])
def test_a_box_the_gripper_spans_is_not_refused_for_its_footprint(library):
    scene, candidates = _sensed(load_scenario(), "cereal_box", library)  # 190 x 80 mm
    assert scene.cloud.footprint == pytest.approx(0.08, abs=0.005)
    assert any(scene.grasp_check(c)[0] is not None for c in candidates)
