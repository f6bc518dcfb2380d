"""Grasp transfer under known homographies, occluded windows and depth blocking."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from perception.features import Features, extract
from perception.grasp import Grasp, angle_difference
from perception.grasp_regions import finger_footprints, flagged_fraction, region_points
from perception.matching import MatchResult, make_matcher
from perception.matching.geometry import apply_h
from perception.matching.synthetic import (
    paste_occluder,
    similarity_homography,
    textured_image,
    warp_into_scene,
)
from perception.transfer import map_grasp, transfer_ours, transfer_paper

SHAPE = (480, 640)
ANGLE = 35.0
M = similarity_homography((160, 120), (320, 240), ANGLE, 1.2)


def _features(pts: np.ndarray, shape) -> Features:
    n = len(pts)
    return Features(pts.astype(np.float32), np.ones(n, np.float32), np.zeros(n, np.float32),
                    np.zeros((n, 128), np.float32), shape)


def _result(t_pts: np.ndarray, occluded: np.ndarray | None = None):
    s_pts = apply_h(M, t_pts)
    pairs = np.c_[np.arange(len(t_pts)), np.arange(len(t_pts))]
    occ = np.zeros(SHAPE, bool) if occluded is None else occluded
    res = MatchResult(M, pairs, occ, {"reason": None})
    return _features(t_pts, (240, 320)), _features(s_pts, SHAPE), res


GRASPS = [Grasp(100, 80, 40, 16, 0.3, 0.9), Grasp(200, 150, 30, 12, -1.2, 0.8),
          Grasp(60, 200, 50, 20, 1.4, 0.5)]


def test_map_grasp_exact_under_similarity():
    for g in GRASPS:
        sg = map_grasp(g, M)
        np.testing.assert_allclose(sg.center, apply_h(M, g.center)[0], atol=1e-9)
        assert angle_difference(sg.theta, g.theta + math.radians(ANGLE)) < 1e-9
        assert sg.w == pytest.approx(1.2 * g.w) and sg.h == pytest.approx(1.2 * g.h)


def test_paper_transfer_snaps_to_features_and_adds_beta():
    t_pts = np.array([[g.x, g.y] for g in GRASPS] + [[10.0, 10.0], [300.0, 20.0]])
    tf, sf, res = _result(t_pts)
    out = transfer_paper(GRASPS, res, tf, sf)
    assert [s.template_index for s in out] == [0, 1, 2]  # ranked by score
    for s in out:
        g = GRASPS[s.template_index]
        np.testing.assert_allclose(s.grasp.center, apply_h(M, g.center)[0], atol=1e-3)
        assert angle_difference(s.grasp.theta, g.theta + math.radians(ANGLE)) < 1e-6
        assert (s.grasp.w, s.grasp.h) == (g.w, g.h)  # eq. (17) keeps w and h


def test_paper_transfer_drops_grasps_without_nearby_inlier():
    tf, sf, res = _result(np.array([[100.0, 82.0], [10.0, 10.0]]))
    out = transfer_paper(GRASPS, res, tf, sf, max_dist=10.0)
    assert [s.template_index for s in out] == [0]


def test_ours_rejects_grasps_over_occluded_windows():
    t_pts = np.random.default_rng(0).uniform([0, 0], [320, 240], (50, 2))
    c = apply_h(M, GRASPS[1].center)[0].astype(int)
    occ = np.zeros(SHAPE, bool)
    occ[c[1] - 40:c[1] + 40, c[0] - 40:c[0] + 40] = True
    tf, sf, res = _result(t_pts, occ)
    out = transfer_ours(GRASPS, res, sf, (240, 320))
    assert sorted(s.template_index for s in out) == [0, 2]
    assert all(s.visibility == 1.0 and s.grasp.score == s.network_score for s in out)


def test_ours_rejects_grasps_blocked_in_depth():
    t_pts = np.random.default_rng(0).uniform([0, 0], [320, 240], (50, 2))
    tf, sf, res = _result(t_pts)
    depth = np.full(SHAPE, 0.80, np.float32)  # table
    region = np.zeros(SHAPE, np.uint8)
    poly = apply_h(M, np.array([[0, 0], [319, 0], [319, 239], [0, 239]], float))
    cv2.fillConvexPoly(region, np.round(poly).astype(np.int32), 1)
    depth[region > 0] = 0.70  # target's top surface
    blocked = map_grasp(GRASPS[0], M)
    for f in finger_footprints(blocked, 6.0)[:1]:  # something on top of one finger's spot
        cv2.fillConvexPoly(depth, np.round(f).astype(np.int32), 0.60)
    out = transfer_ours(GRASPS, res, sf, (240, 320), scene_depth=depth)
    assert 0 not in [s.template_index for s in out] and len(out) == 2
    assert all(s.support == 1.0 for s in out)


def test_ours_keeps_tight_grasps_after_clear_ones():
    """Something above the target over the outer quarter of one jaw's footprint: the grasp
    stays, ranked after every clear one whatever its score; over all of it: rejected."""
    t_pts = np.random.default_rng(0).uniform([0, 0], [320, 240], (50, 2))
    tf, sf, res = _result(t_pts)
    grasps = [g.with_score(s) for g, s in zip(GRASPS, (0.99, 0.5, 0.4), strict=True)]
    depth = np.full(SHAPE, 0.70, np.float32)  # the target's top everywhere
    mapped, fw = map_grasp(grasps[0], M), 20.0
    outer = Grasp(*(mapped.center + (mapped.w / 2 + 0.375 * fw) * mapped.closing_axis),
                  0.25 * fw, mapped.h, mapped.theta)  # outer quarter of the +side jaw
    cv2.fillConvexPoly(depth, np.round(outer.corners()).astype(np.int32), 0.60)
    out = transfer_ours(grasps, res, sf, (240, 320), scene_depth=depth, finger_width=fw)
    assert [s.template_index for s in out] == [1, 2, 0]
    assert [s.clear for s in out] == [True, True, False]
    assert 0.15 < 1 - out[-1].support ** 0.25 < 0.35  # blocked fraction ~ 25 %
    strict = transfer_ours(grasps, res, sf, (240, 320), scene_depth=depth, finger_width=fw,
                           max_blocked_tight=0.1)
    assert [s.template_index for s in strict] == [1, 2]


def test_ours_ranks_rectangles_that_span_the_object_first():
    """A 60 px wide object in the template: a rectangle narrower than it would put its jaws on
    its top, so it ranks by the fraction it spans, and below half of it after all others."""
    t_pts = np.random.default_rng(0).uniform([0, 0], [320, 240], (50, 2))
    tf, sf, res = _result(t_pts)
    mask = np.zeros((240, 320), np.uint8)
    mask[90:150, 100:220] = 255  # 120 px long, 60 px across the closing axis below
    grasps = [Grasp(160, 120, 20, 14, math.pi / 2, 0.9),  # jaws on the top: span 1/3
              Grasp(160, 120, 45, 14, math.pi / 2, 0.6),  # span 0.75
              Grasp(160, 120, 80, 14, math.pi / 2, 0.5)]  # beside the object: span 1
    out = transfer_ours(grasps, res, sf, (240, 320), template_mask=mask)
    assert [s.template_index for s in out] == [2, 1, 0]
    assert [s.straddles for s in out] == [True, True, False]
    np.testing.assert_allclose([s.span for s in out], [1.0, 0.75, 1 / 3], atol=0.02)
    plain = transfer_ours(grasps, res, sf, (240, 320), template_mask=mask, span_power=None)
    assert [s.template_index for s in plain] == [0, 1, 2]  # off: the network's order


def test_grasp_region_fractions_match_the_area():
    g = Grasp(100.0, 80.0, 60.0, 20.0, 0.4)
    flags = np.zeros((200, 200), bool)
    flags[:, :100] = True  # the half-plane x < 100 through the centre
    rect, left, right = region_points([g], [10.0])
    assert flagged_fraction(flags, rect)[0][0] == pytest.approx(0.5, abs=0.05)
    assert flagged_fraction(flags, left)[0][0] == 1.0
    assert flagged_fraction(flags, right)[0][0] == 0.0
    window = flags[50:150, 40:160]  # the same test in a window of the image
    assert flagged_fraction(window, rect, (40, 50))[0][0] == pytest.approx(0.5, abs=0.05)


def test_end_to_end_occluded_scene_keeps_visible_grasps():
    tmpl = textured_image((240, 320), seed=3)
    Mt = similarity_homography((160, 120), (320, 240), 30.0, 1.0, (1e-4, 0.0))
    scene, _ = warp_into_scene(tmpl, Mt)
    grasps = [Grasp(80, 60, 40, 16, 0.0, 0.9), Grasp(240, 180, 40, 16, 0.5, 0.95)]
    occ_c = apply_h(Mt, grasps[1].center)[0].astype(int)
    scene = paste_occluder(scene, (occ_c[0] - 70, occ_c[1] - 70, occ_c[0] + 70, occ_c[1] + 70))
    tf, sf = extract(tmpl), extract(scene)
    res = make_matcher("ours").match(tf, sf)
    assert res.ok, res.diagnostics
    out = transfer_ours(grasps, res, sf, tmpl.shape)
    assert [s.template_index for s in out] == [0]
    paper_res = make_matcher("paper").match(tf, sf)
    paper_out = transfer_paper(grasps, paper_res, tf, sf, max_dist=10.0)
    assert 1 not in [s.template_index for s in paper_out]


def test_no_match_gives_no_grasps():
    _, sf, _ = _result(np.zeros((0, 2)))
    failed = MatchResult(None, np.zeros((0, 2), int), np.zeros(SHAPE, bool), {"reason": "x"})
    assert transfer_ours(GRASPS, failed, sf, (240, 320)) == []
    assert transfer_paper(GRASPS, failed, sf, sf) == []


def test_ours_rejects_grasps_on_an_occluded_half_outside_the_crop():
    """The crop hugs the visible half; the occlusion mask must still cover the hidden one."""
    tmpl = textured_image((240, 320), seed=3)
    Mt = similarity_homography((160, 120), (320, 240), -40.0, 0.9, (0.0, 1e-4))
    scene, _ = warp_into_scene(tmpl, Mt)
    band = np.zeros((240, 320), np.uint8)
    band[:, :150] = 1  # left half of the template hidden
    hidden = cv2.warpPerspective(band, Mt, (640, 480), flags=cv2.INTER_NEAREST) > 0
    scene[hidden] = textured_image((480, 640), seed=11)[hidden]
    grasps = [Grasp(x, y, 40, 16, th, 0.5 + 0.05 * k) for k, (x, y, th) in
              enumerate([(50, 60, 0.0), (60, 180, 1.0), (120, 120, -0.7), (190, 60, 0.3),
                         (250, 180, 1.2), (270, 100, 0.0)])]
    sf = extract(scene)
    res = make_matcher("ours").match(extract(tmpl), sf)
    kept = {s.template_index for s in transfer_ours(grasps, res, sf, tmpl.shape)}
    assert kept and kept <= {3, 4, 5}, kept


def test_ours_occluded_windows_need_depth_confirmation():
    """Windows marked occluded over a flat (textureless) part of the target do not reject its
    grasps when the depth shows nothing above the target; a real occluder there does."""
    t_pts = np.random.default_rng(0).uniform([0, 0], [320, 240], (50, 2))
    c = apply_h(M, GRASPS[1].center)[0].astype(int)
    occ = np.zeros(SHAPE, bool)
    occ[c[1] - 40:c[1] + 40, c[0] - 40:c[0] + 40] = True
    tf, sf, res = _result(t_pts, occ)
    depth = np.full(SHAPE, 0.70, np.float32)  # flat target surface, nothing on top
    kept = transfer_ours(GRASPS, res, sf, (240, 320), scene_depth=depth)
    assert sorted(s.template_index for s in kept) == [0, 1, 2]
    depth[c[1] - 40:c[1] + 40, c[0] - 40:c[0] + 40] = 0.6  # an occluder lies there
    out = transfer_ours(GRASPS, res, sf, (240, 320), scene_depth=depth)
    assert sorted(s.template_index for s in out) == [0, 2]
    loose = transfer_ours(GRASPS, res, sf, (240, 320), scene_depth=np.full(SHAPE, 0.7),
                          depth_confirms_windows=False)
    assert sorted(s.template_index for s in loose) == [0, 2]
