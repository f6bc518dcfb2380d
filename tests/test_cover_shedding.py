"""A target something lies on, gripped weakly, is held off its centre away from what lies on
it (``SensedSceneConfig.shed_offset``, the scenario's ``cover_shed_offset``): held there it
pivots in the pads and the cover slides off; held through its centre it carries it along.
Real render, the real ``ours`` detection, the sensed planning scene."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform

from perception.grasp import GraspCandidate
from planning.sensed_scene import SensedSceneConfig
from station.sim.catalog import get_object
from station.sim.scenario import load_scenario
from station.testing import place, sensed_scene, staged_station
from station.truth.oracle import top_down_rotation

TARGET, ON_TOP = "cereal_box", "sponge"  # 190 x 80 x 50 mm, its long side along world x
X0 = 0.6
END = X0 + 0.05  # the sponge lies across the box's +x end


@pytest.fixture(scope="module")
def covered_box():
    box = place(TARGET, (X0, 0.0))
    top = place(ON_TOP, (END, 0.0), yaw=0.5 * math.pi,
                lift=2 * get_object(TARGET).resting_height() + 1e-4)
    return staged_station(box, top, target=TARGET)


def _grasp_x(station, shed: float, x: float) -> float:
    scene, _ = sensed_scene(station, TARGET, config=SensedSceneConfig(shed_offset=shed))
    assert scene.target_covered()
    z = 2 * get_object(TARGET).resting_height() - 0.02
    X = RigidTransform(top_down_rotation(np.array([0.0, 1.0])), [x, 0.0, z])
    checked, why = scene.grasp_check(GraspCandidate(X.GetAsMatrix4(), 1.0, 0.08, "test"))
    assert checked is not None, why
    return float(np.asarray(checked.X_WG)[0, 3])


def test_the_cover_centre_is_where_the_sponge_lies(covered_box):
    scene, _ = sensed_scene(covered_box, TARGET)
    centre = scene.cloud.cover_centre
    assert centre is not None
    np.testing.assert_allclose(centre[:2], [END, 0.0], atol=0.02)
    assert centre[2] > 2 * get_object(TARGET).resting_height()  # on the box's top


def test_a_covered_grasp_slides_away_from_the_cover_only_with_shed_offset(covered_box):
    """From the visible part's centre (the sponge hides the box beyond x = 0.615), the grasp
    stays there without shedding and slides towards the free end with it (at most the 30 mm
    slide), though the whole box's centre lies the other way."""
    start = X0 - 0.04
    kept = _grasp_x(covered_box, 0.0, start)
    shed = _grasp_x(covered_box, 0.2, start)
    assert abs(kept - start) < 0.02
    assert shed < kept - 0.015 and shed > X0 - 0.095  # still on the box (its end at 0.505)


def test_the_scenario_bounds_the_offset(tmp_path):
    from core.errors import InputError

    path = tmp_path / "bad.yaml"
    path.write_text("cover_shed_offset: -0.1\n")
    with pytest.raises(InputError, match="cover_shed_offset"):
        load_scenario(path)
    assert load_scenario().cover_shed_offset == 0.0
