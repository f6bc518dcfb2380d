"""Raising a grasp over what lies under a jaw or (``palm_raise``) the palm, while the pads
still hold the target, and a round top raised only with ``round_reach``: on points sampled
from a box top and a can lying on the table, with low sensed patches beside them
(``planning.jaw_clearance``)."""

from __future__ import annotations

import numpy as np
import pytest
from sampled_surfaces import box_top, lying_can

from perception.grasp3d import top_down_frame
from perception.gripper_model import default_gripper
from planning.grasp_centring import to_grasp_frame
from planning.jaw_clearance import jaw_obstacles, round_widest
from planning.refusals import Refusal
from planning.sensed_scene import SensedSceneConfig

GRIPPER = default_gripper()


def patch(x: tuple[float, float], z: float, half_y: float = 0.01) -> np.ndarray:
    """A flat sensed patch at height ``z``, ``x[0]..x[1]`` along the closing axis."""
    xs, ys = np.meshgrid(np.arange(x[0], x[1], 0.0025), np.arange(-half_y, half_y, 0.0025))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


def check(X, foreign, target, width, **config):
    cfg = SensedSceneConfig(**config)
    return jaw_obstacles(to_grasp_frame(X, foreign), to_grasp_frame(X, target), width,
                         min(GRIPPER.open_width, width + 2 * cfg.wide_clearance), GRIPPER, cfg,
                         X[2, 3] - cfg.table_z)


def test_a_low_patch_under_the_palm_raises_a_box_grasp_over_it():
    """The palm's underside is 72.5 mm above the grasp frame: a patch 80 mm above it (beside
    the jaws, above the finger roots) lifts the grasp 16.5 mm (4 mm jaw margin, 5 mm raise
    margin) and the pads still overlap the 50 mm box by more than ``min_overlap``; 10 mm
    higher they would not, and the refusal is the palm's. With ``palm_raise`` off (the
    default) the palm refuses at once, and so it does when it meets the target's own top
    (a box too tall for the grasp's depth: raised over it, the pads would leave the box)."""
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.035]))
    lift, why = check(X, patch((0.05, 0.07), 0.115), box_top(), 0.06, palm_raise=True)
    assert lift == pytest.approx(0.0165, abs=1e-3), why
    lift, why = check(X, patch((0.05, 0.07), 0.125), box_top(), 0.06, palm_raise=True)
    assert lift is None and why.code is Refusal.PALM
    lift, why = check(X, patch((0.05, 0.07), 0.115), box_top(), 0.06)
    assert lift is None and why.code is Refusal.PALM
    assert check(X, patch((0.05, 0.07), 0.25), box_top(), 0.06) == (0.0, "")  # above the palm
    lift, why = check(X, np.zeros((0, 3)), box_top(h=0.12), 0.06, palm_raise=True)
    assert lift is None and why.code is Refusal.PALM


def test_a_lying_can_is_raised_only_while_the_fingertips_stay_below_its_axis():
    """A can lying on the table (axis 33 mm up) with a patch under one jaw: by default a
    round top is not raised over at all. With ``round_reach`` 4 mm it is raised 9.5 mm over
    a 20 mm patch, the fingertips staying 8 mm below the axis; over a 30 mm patch they
    would end 2 mm above it, and the grasp is refused (the jaw's code) unless
    ``round_reach`` allows that. Its widest part is found from the table even where the
    jaws span a chord."""
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.033]))
    can = lying_can()
    lift, why = check(X, patch((0.045, 0.06), 0.020), can, 0.066)
    assert lift is None and why.code is Refusal.JAW_ON_NEIGHBOUR
    lift, why = check(X, patch((0.045, 0.06), 0.020), can, 0.066, round_reach=0.004)
    assert lift == pytest.approx(0.0095, abs=1e-3), why
    lift, why = check(X, patch((0.045, 0.06), 0.030), can, 0.066, round_reach=0.004)
    assert lift is None and why.code is Refusal.JAW_ON_NEIGHBOUR
    lift, why = check(X, patch((0.045, 0.06), 0.030), can, 0.066, round_reach=-0.003)
    assert lift == pytest.approx(0.0195, abs=1e-3), why
    t = to_grasp_frame(X, can)
    assert round_widest(t, 0.066, GRIPPER, 0.033) == pytest.approx(0.0, abs=2e-3)
    assert round_widest(t, 0.040, GRIPPER, 0.033) == pytest.approx(0.0, abs=2e-3)  # a chord
    assert round_widest(t, 0.040, GRIPPER) == pytest.approx(-0.013, abs=2e-3)  # no table


def test_a_box_top_raised_over_the_same_patch_keeps_its_overlap_rule():
    """Not round: the box is raised over a 30 mm patch (its pads overlap its top 22 mm)."""
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.035]))
    lift, why = check(X, patch((0.05, 0.065), 0.030), box_top(), 0.06)
    assert lift == pytest.approx(0.0175 - 0.005 + 0.005, abs=1e-3), why
