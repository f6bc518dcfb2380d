"""The singulating push's geometry (``planning.push_planner.push_geometry``) on point sets:
which way a boxed-in box can slide, how far, and why not. The whole push on a real Drake
round is ``test_unknown_objects.test_a_boxed_in_object_is_pushed_out_of_its_row_...``."""

from __future__ import annotations

import numpy as np
import pytest

from planning.push_planner import PushConfig, needs_push, push_geometry
from planning.refusals import Refusal, Refused


def _box_top(cx: float, cy: float, half_x: float, half_y: float, z: float) -> np.ndarray:
    """Points on the top face of an axis-aligned box, every 5 mm."""
    xs = np.arange(cx - half_x, cx + half_x + 1e-9, 0.005)
    ys = np.arange(cy - half_y, cy + half_y + 1e-9, 0.005)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)])


TARGET = _box_top(0.6, 0.0, 0.07, 0.035, 0.06)  # a 140 x 70 mm box, long axis along x
LEFT = _box_top(0.6, 0.0725, 0.09, 0.035, 0.05)  # touching neighbours, 180 mm long
RIGHT = _box_top(0.6, -0.0725, 0.07, 0.035, 0.06)


def test_a_box_between_two_neighbours_slides_along_its_length_until_its_middle_clears():
    options = push_geometry(TARGET, np.vstack([LEFT, RIGHT]), 0.0, PushConfig())
    assert not isinstance(options, str) and len(options) == 2
    for start, direction, distance in options:
        assert abs(abs(direction[0]) - 1.0) < 1e-6  # along the long axis
        # the longer neighbour reaches 90 mm from the middle: 90 + 30 mm clearance
        assert distance == pytest.approx(0.12, abs=0.006)
        assert np.dot(start - [0.6, 0.0], direction) == pytest.approx(-0.10, abs=0.006)


def test_a_lane_taken_ahead_or_no_room_behind_leaves_the_other_direction():
    ahead = _box_top(0.76, 0.0, 0.02, 0.02, 0.04)  # something 70 mm beyond the +x end
    options = push_geometry(TARGET, np.vstack([LEFT, RIGHT, ahead]), 0.0, PushConfig())
    assert len(options) == 1 and options[0][1][0] < 0  # only towards -x
    close = _box_top(0.70, 0.0, 0.01, 0.01, 0.04)  # 20 mm off the +x end: where the fingers
    why = push_geometry(TARGET, np.vstack([LEFT, RIGHT, close]), 0.0, PushConfig())  # go for -x
    assert isinstance(why, str) and why.startswith("no push:")
    assert "lane ahead" in why and "no room for the fingers" in why


def test_too_far_to_push_and_what_triggers_a_push():
    spatula = _box_top(0.6, 0.0, 0.14, 0.03, 0.02)  # 280 mm long, a 300 mm board beside it
    board = _box_top(0.6, 0.065, 0.15, 0.035, 0.03)
    why = push_geometry(spatula, board, 0.0, PushConfig())
    assert isinstance(why, str) and "neighbours reach" in why, why
    assert push_geometry(TARGET[:5], LEFT, 0.0, PushConfig()) == "too few target points to push"
    assert needs_push([(0, Refused(Refusal.JAW_ON_NEIGHBOUR, "grasp_check: a jaw lands on "
                                   "sensed points 37 mm above its fingertip")),
                       (1, Refused(Refusal.OUT_OF_REACH, "ik_infeasible at pregrasp"))])
    assert needs_push([(0, Refused(Refusal.JAW_ON_NEIGHBOUR, "reworded entirely"))])
    assert not needs_push([(0, Refused(Refusal.PALM, "a jaw lands on sensed points"))])
    assert not needs_push([(0, "a jaw lands on sensed points: a plain string has no code")])
