"""The episode judge: strict success and collateral, on the real station's plant state."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform

from planning.cell_model import bin_box
from station.scenes import generate_scene
from station.sim.builder import build_station
from station.sim.scenario import load_scenario
from station.truth.outcome import pick_outcome


@pytest.fixture(scope="module")
def settled():
    scenario = load_scenario()
    spec = generate_scene(scenario, 3)
    return spec, build_station(scenario, spec)


def _judge(station, spec, moves: dict[str, list[float]]) -> dict:
    context = station.diagram.CreateDefaultContext()
    plant_ctx = station.plant.GetMyMutableContextFromRoot(context)
    for name, xyz in moves.items():
        station.plant.SetFreeBodyPose(plant_ctx, station.object_body(name), RigidTransform(xyz))
    return pick_outcome(station, station.diagram, context, spec)


def test_bin_box_comes_from_the_bin_model(settled):
    _, station = settled
    box = bin_box(station.plant, station.scene_graph)
    np.testing.assert_allclose(box.center, [0.10, -0.60], atol=1e-9)  # station.dmd.yaml
    np.testing.assert_allclose(box.half, [0.175, 0.225], atol=1e-9)  # bin.sdf inner faces
    assert box.contains([0.1, -0.6, 0.05]) and not box.contains([0.1, -0.3, 0.05])


def test_target_alone_in_the_bin_is_a_strict_success(settled):
    spec, station = settled
    out = _judge(station, spec, {spec.target: [0.1, -0.6, 0.05]})
    assert out["in_bin"] and out["strict_success"] and out["reason"] is None
    assert out["collateral"] == {"moved": [], "lifted": [], "in_bin": []}


def test_an_occluder_dragged_into_the_bin_makes_the_pick_a_failure(settled):
    spec, station = settled
    occluder = spec.occluders[0]
    out = _judge(station, spec, {spec.target: [0.1, -0.6, 0.05],
                                 occluder: [0.15, -0.55, 0.05]})
    assert out["in_bin"] and not out["strict_success"]
    assert out["collateral"]["in_bin"] == [occluder] and occluder in out["collateral"]["moved"]
    assert "collateral" in out["reason"] and occluder in out["reason"]
    lifted = _judge(station, spec, {spec.target: [0.1, -0.6, 0.05],
                                    occluder: [0.6, 0.0, 0.30]})
    assert not lifted["strict_success"] and lifted["collateral"]["lifted"] == [occluder]
