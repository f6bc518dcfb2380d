"""The station diagram, its camera, and the scene generator (real Drake diagrams)."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import InputError
from station.sim.builder import build_station
from station.sim.camera_io import capture
from station.sim.scenario import load_scenario


def test_default_scenario_builds_and_renders(scenario, occluded_scene):
    station = build_station(scenario, occluded_scene)
    diagram = station.diagram
    for name in ("iiwa.position", "wsg.position", "wsg.force_limit"):
        assert diagram.HasInputPort(name)
    for name in ("iiwa.position_measured", "iiwa.state_estimated", "wsg.state_measured",
                 "camera.color_image", "camera.depth_image", "camera.label_image",
                 "camera.X_WC", "body_poses"):
        assert diagram.HasOutputPort(name)
    assert station.plant.num_actuators() == 9  # 7 arm joints + 2 fingers
    frame = capture(station, diagram.CreateDefaultContext())
    assert frame.color.shape == (480, 640, 3) and frame.color.std() > 10
    # Finite depth on the table around the workspace: 0.8 m below the camera.
    center = frame.depth[200:280, 280:360]
    assert np.isfinite(center).all() and 0.6 < float(np.median(center)) < 0.81
    target_pixels = np.count_nonzero(frame.label == station.object_label(occluded_scene.target))
    assert target_pixels == occluded_scene.target_pixels > 200
    np.testing.assert_allclose(frame.X_WC[:3, 3], [0.6, 0.0, 0.8], atol=1e-9)


def test_arm_home_keeps_workspace_in_view(scenario):
    """At home, no robot pixel falls in the central workspace region of the image."""
    station = build_station(scenario, None)
    frame = capture(station, station.diagram.CreateDefaultContext())
    plant = station.plant
    robot = {int(i) for inst in (station.arm, station.gripper) for i in plant.GetBodyIndices(inst)}
    central = frame.label[120:360, 160:480]
    assert not np.isin(central, list(robot)).any()


def test_scene_generator_is_deterministic_and_hits_visibility(scenario, occluded_scene):
    from station.scenes import generate_scene

    again = generate_scene(scenario, seed=8, visible=(0.4, 0.6))
    assert again.to_dict() == occluded_scene.to_dict()
    assert 0.35 <= occluded_scene.visible_fraction <= 0.65
    assert occluded_scene.occluders, "the target must be covered by objects resting on it"
    assert 3 <= len(occluded_scene.objects) <= 8
    other = generate_scene(scenario, seed=9, visible=(0.4, 0.6))
    assert other.to_dict() != occluded_scene.to_dict()


@pytest.mark.parametrize("visible", [(0.7, 0.9), (1.0, 1.0)])
def test_scene_generator_other_ranges(scenario, visible):
    from station.scenes import generate_scene

    spec = generate_scene(scenario, seed=3, visible=visible)
    assert visible[0] - 0.05 <= spec.visible_fraction <= visible[1] + 0.05


def test_bad_scenario_inputs(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: spaceship\n")
    with pytest.raises(InputError, match="robot"):
        load_scenario(bad)
    with pytest.raises(InputError, match="visible"):
        load_scenario(overrides="scene: {visible_fraction: [0.8, 0.2]}")
    for grip in ("gripper_kp: 0.0", "gripper_force_limit: -1.0", "gripper_firm_force: -5.0"):
        with pytest.raises(InputError, match="gripper_firm_force >= 0"):
            load_scenario(overrides=grip)
