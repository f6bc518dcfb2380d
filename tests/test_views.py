"""Multi-view templates: library round trip of extra views, and a rolled cylinder matched by
the view rendered nearest its roll (the scene's SIFT features shared by every view)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from core.errors import InputError
from perception.features import extract
from perception.grasp import Grasp
from perception.matching import corner_error, make_matcher
from perception.matching.synthetic import similarity_homography, textured_image, warp_into_scene
from perception.templates import MANIFEST, VERSION, TemplateLibrary
from perception.transfer import detect, match_views

RADIUS, LENGTH = 70, 260  # px: the can's radius and length as seen from above (axis = x)
LABEL = textured_image((LENGTH, int(2 * math.pi * RADIUS)), seed=11)  # the unrolled label
GRASP = [Grasp(LENGTH / 2, RADIUS, 2.2 * RADIUS, 20, math.pi / 2, 0.9)]


def cylinder_view(roll_deg: float) -> np.ndarray:
    """Orthographic top view of a lying cylinder whose label is rolled by ``roll_deg``:
    row v shows the label column at arc angle roll + asin((v - R) / R)."""
    v = np.arange(2 * RADIUS) + 0.5
    arc = math.radians(roll_deg) + np.arcsin(np.clip((v - RADIUS) / RADIUS, -1, 1))
    cols = np.round(arc / (2 * math.pi) * LABEL.shape[1]).astype(int) % LABEL.shape[1]
    return np.ascontiguousarray(LABEL[:, cols].T)  # (2R, LENGTH): axis along image x


def _rgb(grey: np.ndarray) -> np.ndarray:
    return np.dstack([grey] * 3)


@pytest.fixture
def can_library(tmp_path) -> TemplateLibrary:
    lib = TemplateLibrary(tmp_path / "lib", create=True)
    lib.add_template("can", _rgb(cylinder_view(0)), grasps=GRASP, meta={"roll": 0})
    for roll in (90, 180, 270):
        lib.add_view("can", f"roll{roll:03d}", _rgb(cylinder_view(roll)), grasps=GRASP,
                     meta={"roll": roll})
    return TemplateLibrary(tmp_path / "lib")


def test_views_round_trip_and_validation(can_library):
    t = can_library.get("can")
    assert [v.meta["roll"] for v in t.all_views] == [0, 90, 180, 270]
    assert all(v.name == "can" and not v.views for v in t.views)
    assert can_library.names() == ["can"]  # views are not templates of their own
    path = can_library.root / "can" / MANIFEST
    man = json.loads(path.read_text())
    assert man["version"] == VERSION and man["views"][0] == "views/roll090"
    man["views"].append("views/../../etc")
    path.write_text(json.dumps(man))
    with pytest.raises(InputError, match=f"{MANIFEST}.*bad view folder"):
        TemplateLibrary(can_library.root).get("can")


def test_version_1_manifest_still_loads(tmp_path):
    lib = TemplateLibrary(tmp_path, create=True)
    lib.add_template("can", _rgb(cylinder_view(0)), grasps=GRASP)
    path = tmp_path / "can" / MANIFEST
    man = json.loads(path.read_text())
    path.write_text(json.dumps({**man, "version": 1}))
    assert TemplateLibrary(tmp_path).get("can").all_views[0].name == "can"
    path.write_text(json.dumps({**man, "version": 1, "views": ["views/x"]}))
    with pytest.raises(InputError, match="views need version 2"):
        TemplateLibrary(tmp_path).get("can")


def test_add_view_needs_the_template(tmp_path):
    lib = TemplateLibrary(tmp_path, create=True)
    with pytest.raises(InputError, match="add it before its views"):
        lib.add_view("can", "roll090", _rgb(cylinder_view(90)), grasps=GRASP)


@pytest.mark.parametrize("matcher", ["sift", "ours"])
def test_rolled_cylinder_matched_by_the_right_view(can_library, matcher):
    M = similarity_homography((LENGTH / 2, RADIUS), (320, 240), 30.0, 1.0)
    scene, _ = warp_into_scene(cylinder_view(170), M)  # settled 10 deg from the 180 view
    fs = extract(scene)
    t = can_library.get("can")
    m = make_matcher(matcher)
    primary = m.match(t.features, fs)
    k, res = match_views(t, fs, m)
    assert k == 2 and res.ok, res.diagnostics
    assert res.diagnostics["view"] == 2 and res.diagnostics["views_tried"] == 2
    assert res.n_inliers > primary.n_inliers
    # 10 deg of roll slides the label by R sin(10 deg) = 12 px across the axis: a plane
    # homography fits the curved view only to about that
    slide = RADIUS * math.sin(math.radians(10))
    assert corner_error(res.M, M, t.image.shape) < 1.5 * slide
    det = detect(t, scene, matcher=m, scene_features=fs)
    assert det.view == 2 and det.reason is None and det.grasps
    # (sift transfers by eqs. 14-17: the centre snaps to a nearby inlier feature)
    assert np.linalg.norm(det.grasps[0].grasp.center - (320, 240)) < 2 * slide


def test_unrolled_cylinder_keeps_the_primary_view(can_library):
    M = similarity_homography((LENGTH / 2, RADIUS), (320, 240), -20.0, 1.1)
    scene, _ = warp_into_scene(cylinder_view(0), M)
    k, res = match_views(can_library.get("can"), extract(scene), make_matcher("ours"))
    assert k == 0 and res.ok and corner_error(res.M, M, cylinder_view(0).shape) < 4.0


def test_absent_cylinder_fails_with_the_best_ranked_views_reason(can_library):
    scene = textured_image((480, 640), seed=42)
    k, res = match_views(can_library.get("can"), extract(scene), make_matcher("ours"))
    assert not res.ok and res.reason in ("too_few_matches", "target_absent")
    assert 1 <= res.diagnostics["views_tried"] <= 4 and res.diagnostics["view"] == k
