"""Grasps moved onto the sensed target's widest part, and round tops not raised over: on
points sampled from the surfaces a top-down camera sees of a can and a box."""

from __future__ import annotations

import numpy as np
from sampled_surfaces import box_top, lying_can, standing_can

from perception.grasp3d import top_down_frame
from perception.gripper_model import default_gripper
from planning.grasp_centring import (
    centre_on_target,
    chord_shortfall,
    closing_extent,
    pads_on_target,
    round_across,
    rounded_across,
    to_grasp_frame,
)

GRIPPER = default_gripper()


def test_a_grasp_beside_a_standing_cans_axis_moves_onto_it():
    """A rectangle 20 mm beside the axis closes on a 53 mm chord of a 66 mm can: the grasp
    moves across the fingers onto the axis and its width becomes the diameter."""
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.004, 0.020, 0.095]))
    moved, width = centre_on_target(X, standing_can(), 0.053, GRIPPER)
    assert np.linalg.norm(moved[:2, 3]) < 0.004, moved[:3, 3]
    assert moved[2, 3] == X[2, 3] and np.allclose(moved[:3, :3], X[:3, :3])
    assert 0.062 < width < 0.068


def test_a_grasp_across_a_box_keeps_its_place_along_the_box():
    """A box is as wide everywhere along its length: the offset across the fingers stays,
    the closing axis is centred between its sides."""
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.006, 0.020, 0.035]))
    moved, width = centre_on_target(X, box_top(), 0.055, GRIPPER)
    assert abs(moved[0, 3]) < 0.002 and abs(moved[1, 3] - 0.020) < 0.003, moved[:3, 3]
    assert 0.057 < width < 0.062
    far = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.5, 0.035]))
    assert centre_on_target(far, box_top(), 0.055, GRIPPER) is None  # nothing between jaws


def test_a_grasp_across_a_box_slides_toward_its_centre_a_cans_stays_on_its_axis():
    """Given the target's estimated centre, a grasp 20 mm along a box from it slides onto it
    (the box is as wide there), one towards a centre beyond the scanned offsets slides the
    full ``MAX_SHIFT``; a can keeps its axis even when the estimate lies beside it."""
    from planning.grasp_centring import MAX_SHIFT

    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.006, 0.020, 0.035]))
    moved, width = centre_on_target(X, box_top(), 0.055, GRIPPER,
                                    toward=np.array([0.0, 0.0, 0.03]))
    assert abs(moved[0, 3]) < 0.002 and abs(moved[1, 3]) < 0.003, moved[:3, 3]
    assert 0.057 < width < 0.062 and moved[2, 3] == X[2, 3]
    beyond, _ = centre_on_target(X, box_top(), 0.055, GRIPPER,
                                 toward=np.array([0.0, -0.07, 0.03]))
    assert abs(beyond[1, 3] - (0.020 - MAX_SHIFT)) < 0.001, beyond[:3, 3]
    can = top_down_frame(np.array([1.0, 0.0]), np.array([0.004, 0.020, 0.095]))
    on_axis, _ = centre_on_target(can, standing_can(), 0.053, GRIPPER,
                                  toward=np.array([0.0, 0.008, 0.06]))
    assert np.linalg.norm(on_axis[:2, 3]) < 0.004, on_axis[:3, 3]


def test_a_can_lying_across_the_jaws_is_round_a_box_is_not():
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.04]))
    assert rounded_across(to_grasp_frame(X, lying_can()), GRIPPER)
    assert not rounded_across(to_grasp_frame(X, box_top()), GRIPPER)
    assert not rounded_across(to_grasp_frame(X, standing_can()), GRIPPER)
    along = top_down_frame(np.array([0.0, 1.0]), np.array([0.0, 0.0, 0.04]))
    assert not rounded_across(to_grasp_frame(along, lying_can()), GRIPPER)  # along its axis


def test_the_closing_extent_is_the_chord_between_the_jaws():
    """On a 66 mm can the jaws 20 mm beside the axis close on a chord of about 53 mm (56 mm
    at the near edge of the line's +-4 mm band); a box is as wide beside its middle as on
    it."""
    on, beside = (top_down_frame(np.array([1.0, 0.0]), np.array([0.0, dy, 0.095]))
                  for dy in (0.0, 0.020))
    assert 0.062 < closing_extent(on, standing_can(), GRIPPER) < 0.068
    assert 0.050 < closing_extent(beside, standing_can(), GRIPPER) < 0.058
    box = [closing_extent(top_down_frame(np.array([1.0, 0.0]), np.array([0.0, dy, 0.035])),
                          box_top(), GRIPPER) for dy in (0.0, 0.020)]
    assert abs(box[0] - box[1]) < 0.001 and 0.057 < box[0] < 0.062
    far = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.5, 0.035]))
    assert closing_extent(far, box_top(), GRIPPER) is None


def test_a_standing_can_narrows_like_a_circle_a_box_and_a_lying_can_do_not():
    """Seen from above at its widest part, a standing can's extent 20 mm to either side of
    the jaws is a chord of its diameter; a box and a can lying across the jaws are as wide
    there as in the middle, and a grasp with nothing to one side does not say."""
    on_can = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.095]))
    assert round_across(on_can, standing_can(), GRIPPER)
    assert round_across(on_can, standing_can(r=0.043, h=0.12), GRIPPER)
    on_box = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.035]))
    assert not round_across(on_box, box_top(), GRIPPER)
    across = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.04]))
    assert not round_across(across, lying_can(), GRIPPER)
    half = standing_can()
    assert not round_across(on_can, half[half[:, 1] < 0.01], GRIPPER)  # one side hidden


def _turned(points: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return points @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


def test_a_turned_box_narrowing_to_a_corner_is_not_round():
    """A 60 x 150 mm box turned 60 deg to the jaws, the grasp at its widest line: 25 mm to
    either side its extent falls away (towards its corners), as a circle's would, but both
    chords' middles shift along the closing line, which a circle's parallel chords do not."""
    from planning.grasp_centring import _above_tips, _extent

    box = _turned(box_top(), np.radians(60))
    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.035]))
    X, _ = centre_on_target(X, box, 0.07, GRIPPER)
    pts = _above_tips(X, box, GRIPPER)
    rows = [_extent(pts, dz, 0.004, 5) for dz in (-0.025, 0.0, 0.025)]
    assert rows[0][0] < rows[1][0] - 0.004 and rows[2][0] < rows[1][0] - 0.004
    assert abs(rows[0][1] - rows[1][1]) > 0.005 and abs(rows[2][1] - rows[1][1]) > 0.005
    assert not round_across(X, box, GRIPPER)
    assert chord_shortfall(X, X @ _shift(0.0, 0.020), box, GRIPPER) is None


def _shift(dx: float, dz: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [dx, 0.0, dz]
    return T


def test_a_chord_whose_end_is_hidden_is_taken_as_the_circles():
    """On a 66 mm can the jaws 20 mm beside its axis close on a chord 8 mm short of its
    widest part (56 mm at the near edge of the line's +-4 mm band). With the far half of
    that chord hidden (a neighbour lies over it) the chord seen is off the axis and says
    nothing of its length: the shortfall is that of a circle as wide as the widest part,
    20 mm off its axis (13 mm), not the seen piece's."""
    can = standing_can()
    on = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.095]))
    beside = on @ _shift(0.0, 0.020)
    seen = chord_shortfall(on, beside, can, GRIPPER)
    assert 0.006 < seen < 0.010
    can_G = to_grasp_frame(on, can)
    hidden = can[(np.abs(can_G[:, 2] - 0.020) > 0.006) | (can_G[:, 0] < 0.005)]
    assert round_across(on, hidden, GRIPPER)
    assert 0.011 < chord_shortfall(on, beside, hidden, GRIPPER) < 0.016


def test_widest_poses_slide_along_a_lying_can_nearest_first():
    """Along a lying can every offset is as wide: ``centre_on_target``'s pose comes first,
    then the others of the widest run 10 mm apart, nearest first, each on the can's axis
    and as wide as its diameter; a standing can has no other widest offset."""
    from planning.grasp_centring import SLIDE_STEP, widest_poses

    X = top_down_frame(np.array([1.0, 0.0]), np.array([0.002, 0.0, 0.04]))
    poses = widest_poses(X, lying_can(), 0.06, GRIPPER)
    first, _ = centre_on_target(X, lying_can(), 0.06, GRIPPER)
    assert np.array_equal(poses[0][0], first) and len(poses) >= 5
    along = [p[1, 3] - first[1, 3] for p, _ in poses]
    assert all(abs(b) >= abs(a) - 1e-9 for a, b in zip(along, along[1:], strict=False))
    assert min(abs(a - b) for i, a in enumerate(along) for b in along[:i]) >= SLIDE_STEP - 1e-9
    assert all(abs(p[0, 3]) < 0.003 and 0.062 < w < 0.07 for p, w in poses)
    can = top_down_frame(np.array([1.0, 0.0]), np.array([0.004, 0.020, 0.095]))
    assert len(widest_poses(can, standing_can(), 0.053, GRIPPER)) == 1


def test_the_pads_must_meet_the_target_across_their_width():
    """Across a 60 x 150 mm box, on a standing can's axis and across a lying can the target
    lies square between the pads, and 3 mm from the box's end a pad partly over it still
    holds; 10 mm beyond the end the jaws close on air, and near a corner of a box turned 45
    deg the target is much narrower at one edge of the pads than at the other: both are
    refused, unless something higher hides the corner (the jaw checks judge it then)."""
    across = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.035]))
    assert pads_on_target(across, box_top(), GRIPPER)
    assert pads_on_target(top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.095])),
                          standing_can(), GRIPPER)
    assert pads_on_target(top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.0, 0.04])),
                          lying_can(), GRIPPER)
    end = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.072, 0.035]))
    assert pads_on_target(end, box_top(), GRIPPER)  # a pad partly over the end holds
    beside = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.085, 0.035]))
    assert not pads_on_target(beside, box_top(), GRIPPER)  # past the end: closes on air
    corner = top_down_frame(np.array([1.0, 0.0]), np.array([0.0, 0.05, 0.035]))
    turned = _turned(box_top(), np.radians(45))
    assert closing_extent(corner, turned, GRIPPER) is not None
    assert not pads_on_target(corner, turned, GRIPPER)
    assert pads_on_target(across, turned, GRIPPER)  # its middle: as wide across the pads
    cover = box_top(0.04, 0.04, 0.09) + [0.0, 0.05, 0.0]  # lies over the turned box's corner
    assert pads_on_target(corner, turned, GRIPPER, foreign_W=cover)  # hidden: says nothing
