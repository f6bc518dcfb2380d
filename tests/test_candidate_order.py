"""The planner's candidate order: ``PlannerConfig.centre_first`` tries the grasps near the
target's estimated centre first (a real render, the real detector, the sensed scene)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform

from perception.grasp import GraspCandidate
from perception.grasp3d import grasp_point_height
from planning.grasp_planner import PlannerConfig, centre_first_order, plan_pick
from station.oracle import top_down_rotation
from station.scenario import load_scenario
from station.scenes.geometry import resting
from tests.test_sensed_scene import X0, Y0, _sensed


@pytest.fixture(scope="module")
def lone_book():
    """(sensed scene, arm joints, grasps across a book lying along world x: 70 mm before its
    centre, at it, 70 mm beyond it)."""
    from station.catalog import get_object

    book = resting(get_object("book"), (X0, Y0), 0.0)
    _, scene, q0 = _sensed(load_scenario(), [book], "book")
    t = scene.cloud.target_points
    z, width = grasp_point_height(t[:, 2].max()), float(np.ptp(t[:, 1]))

    def across(dx: float) -> GraspCandidate:
        X = RigidTransform(top_down_rotation(np.array([0.0, 1.0])), [X0 + dx, Y0, z])
        return GraspCandidate(X.GetAsMatrix4(), 1.0, width, "test")

    return scene, q0, [across(-0.07), across(0.0), across(0.07)]


def test_centre_first_plans_the_central_grasp_a_lower_rank_offers(lone_book):
    """Every grasp is feasible; the first feasible one wins, so in rank order the book is
    taken 40 mm from its centre (the end grasp, 70 mm out, slid the 30 mm the jaw check
    slides one at most).
    With ``centre_first`` the central grasp, ranked second, is tried first and planned."""
    scene, q0, grasps = lone_book
    assert abs(scene.X_WO.translation()[0] - X0) < 0.005
    assert centre_first_order(scene, grasps, 0.02) == [1, 0, 2]
    assert centre_first_order(scene, grasps, 0.05) == [0, 1, 2]  # all near: rank order
    ranked = plan_pick(scene, grasps, q0)
    assert ranked.chosen == 0, ranked.reason
    assert abs(np.asarray(ranked.plan.candidate.X_WG)[0, 3] - X0) == pytest.approx(0.04,
                                                                                   abs=0.002)
    central = plan_pick(scene, grasps, q0, PlannerConfig(centre_first=0.02))
    assert central.chosen == 1 and not central.failures, central.reason
    assert abs(np.asarray(central.plan.candidate.X_WG)[0, 3] - X0) < 0.005
