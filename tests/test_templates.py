"""Template library round trip, user grasp files and bad-input errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from core.errors import InputError
from perception.grasp import Grasp
from perception.matching.synthetic import textured_image
from perception.templates import (
    MANIFEST,
    VERSION,
    TemplateLibrary,
    read_depth,
    read_image,
    read_user_grasps,
)

REAL_TEMPLATE = "pcd0100"  # a real Cornell image (cornell_samples) for `templates add`
GRASPS = [Grasp(100, 80, 40, 16, 0.3, 0.9), Grasp(200, 150, 30, 12, -1.2, 0.8)]


@pytest.fixture
def rgb() -> np.ndarray:
    g = textured_image((240, 320), seed=5)
    return np.dstack([g, np.roll(g, 3, axis=1), 255 - g])


def test_library_round_trip(tmp_path, rgb):
    lib = TemplateLibrary(tmp_path / "lib", create=True)
    depth = np.full(rgb.shape[:2], 0.7, np.float32)
    mask = np.zeros(rgb.shape[:2], bool)
    mask[20:220, 30:300] = True
    K = np.array([[600.0, 0, 160], [0, 600.0, 120], [0, 0, 1]])
    made = lib.add_template("mug", rgb, depth=depth, mask=mask, K=K, grasps=GRASPS)
    assert made.features.pts[:, 0].min() >= 29  # SIFT only inside the mask

    again = TemplateLibrary(tmp_path / "lib").get("mug")
    assert again.name == "mug" and lib.names() == ["mug"] and len(lib) == 1
    np.testing.assert_array_equal(again.image, rgb)
    np.testing.assert_array_equal(again.mask, mask)
    np.testing.assert_allclose(again.depth, depth)
    np.testing.assert_allclose(again.K, K)
    np.testing.assert_allclose(again.features.descriptors, made.features.descriptors)
    np.testing.assert_allclose(again.features.angles, made.features.angles)
    assert again.grasps == GRASPS
    man = json.loads((tmp_path / "lib" / "mug" / MANIFEST).read_text())
    assert man["version"] == VERSION and man["feature_count"] == len(made.features)


def test_user_grasp_file_ranked_in_order(tmp_path):
    rects = [g.corners() for g in GRASPS] + [np.full((4, 2), np.nan)]
    text = "".join(f"{x} {y} \r\n" for r in rects for x, y in r)  # Cornell: CRLF + space
    path = tmp_path / "g.txt"
    path.write_text(text)
    got = read_user_grasps(path)
    assert len(got) == 2 and got[0].score > got[1].score == 0.5
    assert got[0].x == pytest.approx(100) and got[0].theta == pytest.approx(0.3)


def test_missing_library_folder(tmp_path):
    with pytest.raises(InputError, match="library folder not found.*nowhere"):
        TemplateLibrary(tmp_path / "nowhere")


def test_missing_template_lists_known(tmp_path, rgb):
    lib = TemplateLibrary(tmp_path, create=True)
    lib.add_template("mug", rgb, grasps=GRASPS)
    with pytest.raises(InputError, match="no template 'cup'.*has: mug"):
        lib.get("cup")


def test_corrupt_image(tmp_path, rgb):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG not really")
    with pytest.raises(InputError, match="corrupt.*bad.png"):
        read_image(bad)
    lib = TemplateLibrary(tmp_path / "lib", create=True)
    lib.add_template("mug", rgb, grasps=GRASPS)
    (tmp_path / "lib" / "mug" / "image.png").write_bytes(b"garbage")
    with pytest.raises(InputError, match="image.png"):
        TemplateLibrary(tmp_path / "lib").get("mug")


def test_corrupt_manifest_and_features_name_the_file(tmp_path, rgb):
    lib = TemplateLibrary(tmp_path, create=True)
    lib.add_template("mug", rgb, grasps=GRASPS)
    (tmp_path / "mug" / "features.npz").write_bytes(b"zip?")
    with pytest.raises(InputError, match="features.npz"):
        TemplateLibrary(tmp_path).get("mug")
    (tmp_path / "mug" / MANIFEST).write_text("{not json")
    with pytest.raises(InputError, match=MANIFEST):
        TemplateLibrary(tmp_path).get("mug")
    (tmp_path / "mug" / MANIFEST).write_text(json.dumps({"schema": "occgrasp-template",
                                                          "version": 99}))
    with pytest.raises(InputError, match="unsupported template version"):
        TemplateLibrary(tmp_path).get("mug")


def test_textureless_template_has_no_features(tmp_path):
    flat = np.full((240, 320, 3), 140, np.uint8)
    cv2.rectangle(flat, (100, 80), (220, 160), (90, 90, 90), -1)  # a plain box: few corners
    lib = TemplateLibrary(tmp_path, create=True)
    with pytest.raises(InputError, match="no features"):
        lib.add_template("plain", flat, grasps=GRASPS)
    assert "plain" not in lib


def test_bad_depth(tmp_path, rgb):
    nan = tmp_path / "d.npy"
    np.save(nan, np.full((240, 320), np.nan, np.float32))
    with pytest.raises(InputError, match="no valid pixel"):
        read_depth(nan)
    lib = TemplateLibrary(tmp_path, create=True)
    with pytest.raises(InputError, match="all NaN"):
        lib.add_template("mug", rgb, depth=np.full((240, 320), np.nan), grasps=GRASPS)
    with pytest.raises(InputError, match="at least one grasp"):
        lib.add_template("mug", rgb, grasps=[])


def test_cli_templates_add_and_detect(tmp_path, rgb):
    from perception.matching.synthetic import similarity_homography, warp_into_scene
    from station.cli import main

    cv2.imwrite(str(tmp_path / "t.png"), rgb)
    gfile = tmp_path / "g.txt"
    gfile.write_text("".join(f"{x} {y}\r\n" for g in GRASPS for x, y in g.corners()))
    lib = str(tmp_path / "lib")
    add = ["templates", "add", "--library", lib, "--name", "mug", "--image",
           str(tmp_path / "t.png")]
    assert main(add + ["--weights", str(tmp_path / "none.pt")]) == 2  # no such weights
    assert main(add + ["--grasps", str(gfile)]) == 0
    M = similarity_homography((160, 120), (320, 240), 25.0, 0.9)
    scene, _ = warp_into_scene(rgb[:, :, 0], M)
    cv2.imwrite(str(tmp_path / "s.png"), scene)
    out = tmp_path / "o.json"
    detect = ["detect", "--library", lib, "--target", "mug", "--json", str(out),
              "--out", str(tmp_path / "fig.png")]
    assert main(detect + ["--scene", str(tmp_path / "s.png")]) == 0
    rec = json.loads(out.read_text())
    assert rec["target"] == "mug" and rec["matcher"] == "ours" and rec["reason"] is None
    assert np.asarray(rec["homography"]).shape == (3, 3) and rec["inliers"] > 20
    assert len(rec["grasps"][0]["corners"]) == 4 and (tmp_path / "fig.png").stat().st_size
    cv2.imwrite(str(tmp_path / "empty.png"), textured_image((480, 640), seed=42))
    assert main(detect + ["--scene", str(tmp_path / "empty.png")]) == 1
    assert json.loads(out.read_text())["reason"] in ("too_few_matches", "target_absent")
    np.save(tmp_path / "nan.npy", np.full((480, 640), np.nan, np.float32))
    assert main(detect + ["--scene", str(tmp_path / "s.png"), "--depth",
                          str(tmp_path / "nan.npy")]) == 2
    (tmp_path / "bad.png").write_bytes(b"nope")
    assert main(detect + ["--scene", str(tmp_path / "bad.png")]) == 2
    assert main(["detect", "--library", str(tmp_path / "none"), "--target", "mug",
                 "--scene", str(tmp_path / "s.png")]) == 2


ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "models" / "templates"
ANALYTIC = ROOT / "models" / "templates_analytic"
CORNELL = ROOT.parent / "shared" / "data" / "cornell_samples"


def _distinct(grasps: list[Grasp]) -> bool:
    """Every pair differs by the Cornell criterion (Jaccard < 0.25 or angle >= 30 deg)."""
    return len(_distinct_subset(grasps)) == len(grasps)


def _distinct_subset(grasps: list[Grasp]) -> list[Grasp]:
    """The grasps left after greedily dropping each one that matches a kept one."""
    from perception.metric import matches

    kept: list[Grasp] = []
    for g in grasps:
        if not any(matches(g, k) for k in kept):
            kept.append(g)
    return kept


def test_shipped_library_holds_network_grasps():
    """The shipped library's grasps come from the shipped weights (named and hashed in each
    manifest), >= 10 distinct ones per view; the analytic library ships beside it."""
    from station.datagen.template_builder import weights_info
    from station.sim.paths import DEFAULT_WEIGHTS

    info = weights_info(DEFAULT_WEIGHTS)
    lib = TemplateLibrary.load(SHIPPED)
    templates = lib.load_all()
    assert len(templates) >= 15
    for t in templates:
        for view in t.all_views:
            assert view.grasp_source == "network", view.name
            assert view.meta["grasp_weights"] == info, view.name
            assert len(view.grasps) >= 10 and _distinct(view.grasps), view.name
    analytic = TemplateLibrary.load(ANALYTIC)
    assert analytic.names() == lib.names()
    assert {t.grasp_source for t in analytic.load_all()} == {"analytic"}


def test_network_template_of_a_rendered_object_has_10_distinct_grasps():
    """As the network gave them (``templates build``'s default): ten distinct grasps. Fitted
    to the silhouette (``--fit-grasps mask``): ten or more at five or more distinct places."""
    from perception.template_grasps import fit_to_mask
    from station.datagen.template_builder import FIT_PROPOSALS, network_grasp_fn, render_view
    from station.sim.paths import DEFAULT_WEIGHTS
    from station.sim.single_object import SingleObjectRenderer

    renderer = SingleObjectRenderer()
    for fit, network in ((False, network_grasp_fn(DEFAULT_WEIGHTS)),
                         (True, network_grasp_fn(DEFAULT_WEIGHTS, FIT_PROPOSALS))):
        for name in ("cracker_box", "soda_can"):
            view = render_view(renderer, name, renderer.canonical_pose(name), "network",
                               network, fit=fit)
            assert view["grasp_source"] == "network"
            assert view["meta"]["grasp_fit"] == ("mask" if fit else "none")
            if not fit:
                assert len(view["grasps"]) >= 10 and _distinct(view["grasps"]), name
                continue
            # fitted: fixed points of the fit, several per place, at 5+ distinct places
            assert len(view["grasps"]) >= 10, name
            assert len(_distinct_subset(view["grasps"])) >= 5, name
            again = fit_to_mask(view["grasps"], view["mask"], view["depth"], view["K"])
            assert len(again) == len(view["grasps"]), name


@pytest.mark.skipif(not CORNELL.is_dir(), reason="real Cornell samples not staged")
def test_templates_add_predicts_grasps_on_a_real_cornell_image(tmp_path):
    """``templates add`` without --grasps runs the shipped network on a real photograph; at
    least one of its grasps passes the Cornell metric against the image's own cpos.txt."""
    from perception.cornell import read_rectangles
    from perception.metric import is_correct
    from station.cli import main

    stem = CORNELL / REAL_TEMPLATE
    lib = tmp_path / "lib"
    assert main(["templates", "add", "--library", str(lib), "--name", "real", "--image",
                 f"{stem}r.png", "--depth", f"{stem}d.tiff"]) == 0
    t = TemplateLibrary.load(lib).get("real")
    assert t.grasp_source == "network" and t.meta["grasp_weights"]["file"] == "fcgn_small.pt"
    truth = read_rectangles(Path(f"{stem}cpos.txt"))
    assert any(is_correct(g, truth) for g in t.grasps)
