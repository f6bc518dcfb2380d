"""Matchers on known homographies: synthetic warps, the Oxford boat pairs, occluders and
planted mismatches."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.features import Features, extract, ratio_match
from perception.matching import corner_error, make_matcher
from perception.matching.filters import orientation_scale_vote, remove_crossings, window_test
from perception.matching.geometry import apply_h, horizon_crossing, implausibility
from perception.matching.synthetic import (
    paste_occluder,
    similarity_homography,
    textured_image,
    warp_into_scene,
)

BOAT = Path(__file__).resolve().parents[2] / "shared" / "data" / "homography" / "boat"
needs_boat = pytest.mark.skipif(not BOAT.is_dir(), reason="staged boat data not present")
HALF = np.diag([0.5, 0.5, 1.0])


def _boat(k: int) -> np.ndarray:
    img = cv2.imread(str(BOAT / f"img{k}.pgm"), cv2.IMREAD_GRAYSCALE)
    return cv2.resize(img, (425, 340), interpolation=cv2.INTER_AREA)  # half size: faster


@pytest.fixture(scope="module")
def templates() -> dict[str, np.ndarray]:
    out = {"synthetic": textured_image((240, 320), seed=3)}
    if BOAT.is_dir():
        out["boat"] = cv2.resize(_boat(1), (320, 256), interpolation=cv2.INTER_AREA)
    return out


@pytest.fixture(scope="module")
def template_features(templates) -> dict[str, Features]:
    return {k: extract(v) for k, v in templates.items()}


WARPS = {  # angle deg, scale, perspective row
    "identity": (0.0, 1.0, (0.0, 0.0)),
    "rot30_s0.7_persp": (30.0, 0.7, (2e-4, 0.0)),
    "rot-60_s1.3_persp": (-60.0, 1.3, (0.0, 2e-4)),
    "rot160_s0.9": (160.0, 0.9, (1e-4, 1e-4)),
}


def _scene(tmpl: np.ndarray, warp: str) -> tuple[np.ndarray, np.ndarray]:
    ang, scale, persp = WARPS[warp]
    h, w = tmpl.shape[:2]
    M = similarity_homography((w / 2, h / 2), (320, 240), ang, scale, persp)
    return warp_into_scene(tmpl, M)[0], M


@pytest.mark.parametrize("name", ["synthetic", "boat"])
@pytest.mark.parametrize("warp", list(WARPS))
def test_matchers_recover_known_homography(templates, template_features, name, warp):
    if name not in templates:
        pytest.skip("boat data not present")
    scene, M_true = _scene(templates[name], warp)
    fs = extract(scene)
    for matcher in ("sift", "paper", "ours"):
        r = make_matcher(matcher).match(template_features[name], fs)
        err = corner_error(r.M, M_true, templates[name].shape)
        if matcher == "paper" and warp == "rot160_s0.9":
            # Known limitation of the paper's cross-line step: under a half turn every pair of
            # correct lines crosses, so it keeps a thin, badly conditioned subset.
            continue
        assert err < 2.0, f"{matcher} on {name}/{warp}: corner error {err:.2f} px, {r.diagnostics}"


@needs_boat
@pytest.mark.parametrize("k", [2, 3])
def test_boat_pairs_with_ground_truth(k):
    img1, imgk = _boat(1), _boat(k)
    H = HALF @ np.loadtxt(BOAT / f"H1to{k}p") @ np.linalg.inv(HALF)
    f1, fk = extract(img1), extract(imgk)
    errors = {}
    for matcher in ("sift", "paper", "ours"):
        r = make_matcher(matcher).match(f1, fk)
        errors[matcher] = corner_error(r.M, H, img1.shape)
    print(f"boat img1->img{k} (half size) corner error px:",
          {m: round(e, 2) for m, e in errors.items()})
    assert errors["sift"] < 2.0 and errors["ours"] < 2.0 and errors["paper"] < 3.0


def test_occluder_windows_marked_and_free_of_inliers(templates, template_features):
    tmpl = templates["synthetic"]
    scene, M = _scene(tmpl, "rot30_s0.7_persp")
    box = (260, 180, 400, 310)  # over the middle of the warped object
    occluded_scene = paste_occluder(scene, box)
    fs = extract(occluded_scene)
    x0, y0, x1, y1 = box
    for matcher in ("paper", "ours"):
        m = make_matcher(matcher)
        r = m.match(template_features["synthetic"], fs)
        assert corner_error(r.M, M, tmpl.shape) < 2.0, r.diagnostics
        # pixels farther than one window from the occluder's edge lie only in windows that
        # are entirely on the occluder
        inner = r.occluded[y0 + m.window:y1 - m.window, x0 + m.window:x1 - m.window]
        assert inner.mean() > 0.9, f"{matcher}: only {inner.mean():.0%} of occluder marked"
        s = fs.pts[r.pairs[:, 1]]
        inside = (s[:, 0] >= x0) & (s[:, 0] < x1) & (s[:, 1] >= y0) & (s[:, 1] < y1)
        assert not inside.any(), f"{matcher}: {inside.sum()} inliers inside the occluder"
        assert r.diagnostics["occluded_windows"] > 0


def test_window_test_counts_threshold():
    pts = np.array([[5, 5], [6, 6], [7, 7], [60, 60], [61, 61]], float)
    keep, occ, n_occ = window_test(pts, (0, 0, 80, 80), (80, 80), size=40, stride=40)
    assert keep.tolist() == [True, True, True, False, False]  # 3 > 2 kept, 2 <= 2 dropped
    assert n_occ == 3 and occ[70, 70] and not occ[10, 10]


def _grid_pairs(n: int, seed: int, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = rng.uniform([20, 20], [300, 220], size=(n, 2))
    return t, apply_h(M, t)


def test_cross_line_step_removes_planted_crossing_mismatches():
    M = similarity_homography((160, 120), (330, 250), 0.0, 0.8, (1e-4, 0.0))
    t, s = _grid_pairs(120, 0, M)
    rng = np.random.default_rng(1)
    planted = rng.choice(len(t), 12, replace=False)
    s_bad = s.copy()
    s_bad[planted] = s[np.roll(planted, 6)]  # swap destinations between far-apart pairs
    kept = remove_crossings(t, s_bad, template_width=320)
    assert not np.isin(planted, kept).any(), "a planted crossing mismatch survived"
    assert len(kept) >= 0.85 * (len(t) - len(planted))


def test_vote_removes_planted_mismatches_on_rotated_pair(templates, template_features):
    tmpl, ft = templates["synthetic"], template_features["synthetic"]
    scene, M = _scene(tmpl, "rot-60_s1.3_persp")
    fs = extract(scene)
    pairs = ratio_match(ft, fs)
    good = np.linalg.norm(apply_h(M, ft.pts[pairs[:, 0]]) - fs.pts[pairs[:, 1]], axis=1) < 3
    pairs = pairs[good]
    rng = np.random.default_rng(2)
    bad = np.c_[rng.choice(len(ft), 60), rng.choice(len(fs), 60)]
    allp = np.r_[pairs, bad]
    kept = orientation_scale_vote(ft.angles[allp[:, 0]], fs.angles[allp[:, 1]],
                                  ft.sizes[allp[:, 0]], fs.sizes[allp[:, 1]])
    is_bad = np.r_[np.zeros(len(pairs), bool), np.ones(len(bad), bool)]
    dth = (fs.angles[bad[:, 1]] - ft.angles[bad[:, 0]] - (-60.0) + 180.0) % 360.0 - 180.0
    inconsistent = np.flatnonzero(np.abs(dth) > 45.0) + len(pairs)
    assert not np.isin(inconsistent, kept).any()
    assert is_bad[kept].sum() <= 0.15 * len(bad)
    assert (~is_bad[kept]).sum() >= 0.95 * len(pairs)
    # the paper's cross-line step, by contrast, throws away most correct matches here
    assert len(remove_crossings(ft.pts[pairs[:, 0]], fs.pts[pairs[:, 1]], 320)) < 0.5 * len(pairs)


def test_failure_reasons(template_features):
    ft = template_features["synthetic"]
    others = [extract(textured_image((480, 640), seed=s)) for s in (99, 100, 101, 102)]
    flat = extract(np.full((480, 640), 128, np.uint8))
    for name in ("sift", "paper", "ours"):
        m = make_matcher(name)
        assert m.match(ft, flat).reason == "no_features"
        for other in others:  # guided matching must not grow a match out of nothing
            r = m.match(ft, other)
            assert r.M is None and r.reason in ("too_few_matches", "target_absent"), \
                r.diagnostics


def test_guided_matching_recovers_matches_lost_to_a_duplicate(templates, template_features):
    """A copy of the template's top-left quarter elsewhere in the scene makes the global
    ratio test send those features to the copy; guided matching finds them on the target."""
    tmpl, ft = templates["synthetic"], template_features["synthetic"]
    M = similarity_homography((160, 120), (220, 240), 30.0, 0.8, (1e-4, 0.0))
    scene, mask = warp_into_scene(tmpl, M)
    assert not mask[300:420, 470:630].any()
    scene[300:420, 470:630] = tmpl[0:120, 0:160]
    fs = extract(scene)
    quarter = (ft.pts[:, 0] < 160) & (ft.pts[:, 1] < 120)
    counts = {}
    for guided in (False, True):
        # guide_below: guided matching runs however many seeds there are (by default only
        # below 40, where the ratio test's losses matter)
        r = make_matcher("ours", guided=guided, guide_below=10**6).match(ft, fs)
        assert r.ok and corner_error(r.M, M, tmpl.shape) < 2.0
        err = np.linalg.norm(apply_h(M, ft.pts[r.pairs[:, 0]]) - fs.pts[r.pairs[:, 1]], axis=1)
        assert err.max() < 4.0  # every inlier is a true correspondence on the target
        counts[guided] = int(quarter[r.pairs[:, 0]].sum())
    assert counts[True] >= 2 * counts[False] + 20, counts


def test_implausibility_check():
    box = (0, 0, 320, 240)
    assert implausibility(np.eye(3), box) is None
    assert implausibility(np.diag([-1.0, 1.0, 1.0]), box) == "flip"
    assert implausibility(np.array([[1, 1.5, 0], [0, 1, 0], [0, 0, 1.0]]), box) is not None
    assert implausibility(np.array([[1, 0, 0], [0, 1, 0], [3e-3, 0, 1.0]]), box) is not None


def test_horizon_crossing_over_the_whole_template():
    tilted = np.array([[1, 0, 0], [0, 1, 0], [1e-2, 0, 1.0]])  # horizon at x = -100
    assert horizon_crossing(np.eye(3), (0, 0, 320, 240)) is None
    assert horizon_crossing(tilted, (0, 0, 320, 240)) is None
    assert horizon_crossing(tilted, (-200, 0, 320, 240)) == "horizon_inside"


def test_affine_fallback_replaces_an_implausible_homography():
    """Matches on a small patch of the template (a can's label) leave the homography's
    perspective free: the fallback fits an affine model to the same matches instead."""
    rng = np.random.default_rng(0)
    src = rng.uniform([60, 30], [116, 93], (40, 2))  # a 56 x 63 px matched patch
    c, s_ = np.cos(np.radians(40)), np.sin(np.radians(40))
    truth = np.array([[0.9 * c, -0.9 * s_, 600.0], [0.9 * s_, 0.9 * c, 400.0], [0, 0, 1.0]])
    dst = apply_h(truth, src) + rng.normal(0, 0.3, src.shape)
    bad = np.array([[-28.9, -39.2, 966.8], [-15.0, -28.0, 475.4], [-0.039, -0.058, 1.0]])
    inl = np.ones(len(src), bool)
    shape = (240, 320)
    assert implausibility(bad, (60, 30, 116, 93)) is not None
    M, _, why = make_matcher("ours", affine_fallback=False)._checked(bad, inl, src, dst,
                                                                     shape, {})
    assert why is not None and M is bad  # without the fallback the homography is refused
    diag: dict = {}
    M, kept, why = make_matcher("ours")._checked(bad, inl, src, dst, shape, diag)  # default
    assert why is None and diag["model"] == "affine" and kept.sum() >= 36
    corners = np.array([[0, 0], [319, 0], [319, 239], [0, 239]], float)
    assert np.abs(apply_h(M, corners) - apply_h(truth, corners)).max() < 3.0
    diag = {}  # a plausible homography is kept as it is
    M, _, why = make_matcher("ours")._checked(truth, inl, src, dst, shape, diag)
    assert why is None and M is truth and "model" not in diag


def test_matching_is_deterministic(templates, template_features):
    scene, _ = _scene(templates["synthetic"], "rot30_s0.7_persp")
    fs = extract(scene)
    for name in ("sift", "paper", "ours"):
        a = make_matcher(name).match(template_features["synthetic"], fs)
        b = make_matcher(name).match(template_features["synthetic"], fs)
        np.testing.assert_array_equal(a.M, b.M)
        np.testing.assert_array_equal(a.pairs, b.pairs)


def test_unknown_matcher():
    with pytest.raises(ValueError, match="unknown matcher"):
        make_matcher("orb")
