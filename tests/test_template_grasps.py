"""Network grasps fitted to a template's silhouette, and template views no grasp holds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.errors import InputError
from perception.grasp import Grasp
from perception.labeler import Gripper
from perception.matching.synthetic import textured_image
from perception.template_grasps import MU, fit_to_mask
from perception.templates import TemplateLibrary
from perception.transfer import NO_GRASP, detect

G = Gripper()
K = np.array([[1000.0, 0, 150], [0, 1000.0, 150], [0, 0, 1]])  # 1 px per mm at 1 m
DEPTH = np.full((300, 300), 1.0)
CLEARANCE_PX, FINGER_PX = G.clearance * 1000, G.finger_width * 1000


@pytest.fixture
def box() -> np.ndarray:
    """A 60 x 140 mm box seen from 1 m: x 120-179, y 80-219."""
    mask = np.zeros((300, 300), bool)
    mask[80:220, 120:180] = True
    return mask


def test_a_short_proposal_is_widened_to_clear_the_box_and_centred(box):
    (f,) = fit_to_mask([Grasp(140, 150, 30, 10, 0.0, 0.7)], box, DEPTH, K)
    assert f.w == pytest.approx(59 + 2 * CLEARANCE_PX)  # pixel centres 120..179
    assert f.h == pytest.approx(FINGER_PX)
    assert (f.x, f.y, f.theta, f.score) == (pytest.approx(149.5), 150, 0.0, 0.7)


def test_a_proposal_along_the_long_side_is_dropped(box):
    """140 mm + clearances exceeds the 110 mm opening, and turning 30 deg cannot help."""
    assert fit_to_mask([Grasp(150, 150, 120, 20, math.pi / 2)], box, DEPTH, K) == []


def test_a_slanted_proposal_turns_into_the_friction_cone(box):
    (f,) = fit_to_mask([Grasp(150, 150, 80, 20, math.radians(40))], box, DEPTH, K)
    assert 0 < f.theta <= math.atan(MU) + 1e-9
    assert math.radians(40) - f.theta <= math.radians(30) + 1e-9
    # a flat pad as wide as the finger meets the slanted side along its whole width
    span = 59 / math.cos(f.theta) + FINGER_PX * math.tan(f.theta)
    assert f.w == pytest.approx(span + 2 * CLEARANCE_PX, abs=2.0)


def test_proposals_off_the_object_or_with_a_jaw_on_it_are_dropped(box):
    assert fit_to_mask([Grasp(60, 150, 60, 20, 0.0)], box, DEPTH, K) == []
    handle = box.copy()
    handle[140:160, 192:200] = True  # 12-20 px beyond the right side: under the open jaw
    assert fit_to_mask([Grasp(150, 150, 60, 20, 0.0)], handle, DEPTH, K) == []
    clear = box.copy()
    clear[140:160, 230:240] = True  # beyond the jaw
    assert len(fit_to_mask([Grasp(150, 150, 60, 20, 0.0)], clear, DEPTH, K)) == 1


def test_depth_sets_the_pixel_scale_and_duplicates_merge(box):
    near = fit_to_mask([Grasp(150, 150, 60, 20, 0.0)] * 3, box, DEPTH * 0.5, K)
    assert len(near) == 1  # the box is 30 mm wide from 0.5 m
    assert near[0].h == pytest.approx(2 * FINGER_PX)
    assert near[0].w == pytest.approx(59 + 4 * CLEARANCE_PX)
    assert fit_to_mask([Grasp(150, 150, 60, 20, 0.0)], box, DEPTH * 2.0, K) == []  # 120 mm


def test_a_view_no_grasp_holds_is_kept_matched_and_never_grasped(tmp_path):
    g = textured_image((240, 320), seed=5)
    rgb = np.dstack([g, np.roll(g, 3, axis=1), 255 - g])
    lib = TemplateLibrary(tmp_path / "lib", create=True)
    with pytest.raises(InputError, match="at least one grasp"):
        lib.add_template("slab", rgb)
    lib.add_template("slab", rgb, allow_no_grasps=True,
                     views={"side": {"image": rgb[::-1].copy(), "allow_no_grasps": True}})
    t = TemplateLibrary(tmp_path / "lib").get("slab")
    assert t.grasps == [] and [v.grasps for v in t.all_views] == [[], []]
    det = detect(t, rgb, np.full(rgb.shape[:2], 0.7))
    assert det.match.ok and det.grasps == [] and det.reason == NO_GRASP
