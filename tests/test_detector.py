"""GraspDetector in a Drake diagram, 3D grasps from depth, bad input, templates build and
the occlusion benchmark CLI."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from core.errors import InputError
from perception.grasp import Grasp
from perception.grasp3d import (
    FINGERTIP_BELOW,
    TABLE_MARGIN,
    grasp_point_height,
    image_grasp_to_candidate,
)
from perception.labeler import default_camera
from station.cli import main
from station.sim.paths import DEFAULT_LIBRARY

K, X_WC = default_camera()


def test_grasp_point_height_rule():
    lowest = FINGERTIP_BELOW + TABLE_MARGIN
    assert grasp_point_height(0.20) == pytest.approx(0.175)  # tall: 2.5 cm below the top
    assert grasp_point_height(0.08) == pytest.approx(0.055)  # 2.5 cm below beats mid-height
    assert grasp_point_height(0.04) == pytest.approx(max(0.02, lowest))  # low: mid-height
    assert grasp_point_height(0.02) == pytest.approx(lowest)  # fingertips stay above table
    assert grasp_point_height(0.30, 0.20) == pytest.approx(0.275)  # resting on something


def test_oracle_shares_height_rule():
    from pydrake.math import RigidTransform, RotationMatrix

    from station.sim.catalog import get_object
    from station.truth.oracle import grasp_height

    info = get_object("cracker_box")
    X_WO = RigidTransform(RotationMatrix(info.resting_rotation()),
                          [0.6, 0.0, info.resting_height()])
    top = 2 * info.resting_height()
    assert grasp_height(info, X_WO, FINGERTIP_BELOW) == pytest.approx(grasp_point_height(top))


def test_image_grasp_to_candidate_top_down():
    depth = np.full((480, 640), 0.7, np.float32)  # top surface at z = 0.1
    g = Grasp(K[0, 2], K[1, 2], 100, 20, 0.0, 0.8)  # the principal point: (319.5, 239.5)
    c = image_grasp_to_candidate(g, depth, K, X_WC, source="t")
    X = c.X_WG
    np.testing.assert_allclose(X[:3, 3], [0.6, 0.0, grasp_point_height(0.1)], atol=1e-6)
    np.testing.assert_allclose(X[:3, 1], [0, 0, -1])  # approach straight down
    np.testing.assert_allclose(abs(X[:3, 0] @ [0, 1, 0]), 1.0, atol=1e-9)  # image x = world y
    np.testing.assert_allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(X[:3, :3]) == pytest.approx(1.0)
    assert c.width == pytest.approx(100 * 0.7 / K[0, 0] - 0.016)
    assert c.image_grasp is g and c.score == 0.8
    turned = image_grasp_to_candidate(Grasp(K[0, 2], K[1, 2], 100, 20, math.pi / 4), depth, K, X_WC)
    assert abs(turned.X_WG[:3, 0] @ X[:3, 0]) == pytest.approx(math.cos(math.pi / 4))
    depth[228:253, :] = np.nan  # the centre strip has no valid depth
    assert image_grasp_to_candidate(g, depth, K, X_WC) is None


@pytest.fixture(scope="module")
def library():
    from perception.templates import TemplateLibrary

    return TemplateLibrary.load(DEFAULT_LIBRARY)


def _detector_diagram(scenario, scene, library):
    from pydrake.systems.framework import DiagramBuilder

    from perception.detector_system import GraspDetector
    from station.sim.builder import build_station
    from station.sim.camera_io import connect_camera

    station = build_station(scenario, scene)
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    det = builder.AddSystem(GraspDetector(library, matcher="ours", target=scene.target,
                                          intrinsics=station.intrinsics()))
    connect_camera(builder, st, det)
    builder.ExportInput(det.GetInputPort("target"), "target")
    builder.ExportOutput(det.GetOutputPort("candidates"), "candidates")
    builder.ExportOutput(det.GetOutputPort("best_X_WG"), "best_X_WG")
    builder.ExportOutput(st.GetOutputPort("camera.label_image"), "label")
    return station, builder.Build()


def test_detector_in_diagram(scenario, occluded_scene, library):
    scene = occluded_scene
    station, diagram = _detector_diagram(scenario, scene, library)
    context = diagram.CreateDefaultContext()
    out = diagram.GetOutputPort("candidates").Eval(context)  # target input unconnected
    assert out.reason is None and out.candidates, out.reason
    best = out.candidates[0]
    label = diagram.GetOutputPort("label").Eval(context).data[:, :, 0]
    g = best.image_grasp
    assert label[int(round(g.y)), int(round(g.x))] == station.object_label(scene.target)
    X_WO = next(o for o in scene.objects if o.name == scene.target).pose()
    assert np.linalg.norm(best.X_WG[:2, 3] - X_WO.translation()[:2]) < 0.12
    assert 0.0 < best.X_WG[2, 3] < 0.2 and 0.0 < best.width < 0.11
    np.testing.assert_allclose(diagram.GetOutputPort("best_X_WG").Eval(context)
                               .GetAsMatrix4(), best.X_WG)
    diag = out.diagnostics
    assert diag["inliers"] >= 8 and np.asarray(diag["homography"]).shape == (3, 3)
    assert diag["wall_s"] > 0 and len(diag["template_indices"]) == len(out.candidates)
    assert diagram.GetOutputPort("candidates").Eval(context) is out  # cached: one SIFT pass

    absent = next(n for n in library.names() if n not in scene_names(scene))
    diagram.GetInputPort("target").FixValue(context, absent)
    out = diagram.GetOutputPort("candidates").Eval(context)
    assert out.candidates == [] and out.reason in {
        "too_few_matches", "target_absent", "implausible_homography", "no_transferable_grasp"}
    assert out.diagnostics["target"] == absent
    np.testing.assert_allclose(diagram.GetOutputPort("best_X_WG").Eval(context)
                               .GetAsMatrix4(), np.eye(4))


def scene_names(scene) -> set[str]:
    return {o.name for o in scene.objects}


def test_detection_reasons_without_simulation(library):
    from perception.detection import detect_candidates

    t = library.get(library.names()[0])
    rgb = np.full((480, 640, 3), 120, np.uint8)
    nan = np.full((480, 640), np.nan, np.float32)
    assert detect_candidates(t, rgb, nan, K, X_WC).reason == "depth_invalid"
    flat = detect_candidates(t, rgb, np.full((480, 640), 0.7, np.float32), K, X_WC)
    assert flat.candidates == [] and flat.reason == "no_features"


def test_detector_constructor_errors(tmp_path, library):
    from perception.detector_system import GraspDetector

    with pytest.raises(InputError, match="library folder not found"):
        GraspDetector(tmp_path / "missing", target="book")
    with pytest.raises(InputError, match="no template 'mug'"):
        GraspDetector(library, target="mug")
    with pytest.raises(InputError, match="unknown matcher"):
        GraspDetector(library, matcher="orb")


def _run_cli(argv, capsys) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def test_bad_input_exit_code_2(tmp_path, capsys):
    import tifffile

    scene = tmp_path / "scene.png"
    cv2.imwrite(str(scene), np.full((480, 640, 3), 90, np.uint8))
    base = ["detect", "--target", "book", "--scene", scene]
    code, err = _run_cli([*base, "--library", tmp_path / "nowhere"], capsys)
    assert code == 2 and "library folder not found" in err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG broken")
    code, err = _run_cli(["detect", "--library", DEFAULT_LIBRARY, "--target", "book",
                          "--scene", bad], capsys)
    assert code == 2 and "corrupt" in err and "bad.png" in err
    nan = tmp_path / "nan.tiff"
    tifffile.imwrite(nan, np.full((480, 640), np.nan, np.float32))
    code, err = _run_cli([*base, "--library", DEFAULT_LIBRARY, "--depth", nan], capsys)
    assert code == 2 and "no valid pixel" in err
    grasps = tmp_path / "g.txt"
    grasps.write_text("".join(f"{x} {y}\n" for x, y in Grasp(40, 40, 30, 10, 0).corners()))
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((120, 160, 3), 200, np.uint8))
    code, err = _run_cli(["templates", "add", "--library", tmp_path / "lib", "--name", "cup",
                          "--image", flat, "--grasps", grasps], capsys)
    assert code == 2 and "no features" in err and "textureless" in err


def test_templates_build_two_objects(tmp_path, capsys):
    from perception.templates import TemplateLibrary
    from station.evaluation.occlusion_bench import true_homography

    code, _ = _run_cli(["templates", "build", "--objects", "soda_can,cracker_box",
                        "--out", tmp_path / "lib", "--grasps", "analytic", "--rolls", "4"],
                       capsys)
    assert code == 0
    lib = TemplateLibrary.load(tmp_path / "lib")
    assert lib.names() == ["cracker_box", "soda_can"]
    can = lib.get("soda_can")  # lies on its side: one view per 90 deg of roll
    assert [round(math.degrees(v.meta.get("roll", 0.0))) for v in can.all_views] == [0, 90,
                                                                                    180, 270]
    assert all(v.grasps and len(v.features) >= 20 for v in can.all_views)
    t = lib.get("cracker_box")
    # a box settles on either big face: the resting view and the turned-over one; a box as
    # tall as this one is also knocked onto either long side in a pile
    assert [bool(v.meta.get("flip")) for v in t.all_views] == [False, True, False, False]
    assert [v.meta.get("side") for v in t.all_views] == [None, None, 90, 270]
    flip = t.all_views[1]
    assert flip.grasps and len(flip.features) >= 50
    assert not np.array_equal(flip.image, t.image)  # the other face (the box's bottom)
    for side in t.all_views[2:]:  # the 18 x 5.5 cm side face: narrower than the 8.5 cm top
        assert side.grasps and len(side.features) >= 30
        assert 0.45 < side.mask.sum() / t.mask.sum() < 0.85, side.mask.sum() / t.mask.sum()
    assert t.grasp_source == "analytic" and len(t.grasps) >= 4 and len(t.features) >= 50
    assert t.mask.any() and t.depth is not None and np.nanmax(t.depth) < 1.0
    scores = [g.score for g in t.grasps]
    assert scores == sorted(scores, reverse=True)
    # the template's own pose and camera: the true homography is the crop's translation
    x0, y0 = t.meta["crop"][:2]
    M = true_homography(t, np.asarray(t.meta["X_WO"]), t.K + [[0, 0, x0], [0, 0, y0], [0, 0, 0]],
                        np.asarray(t.meta["X_WC"]))
    np.testing.assert_allclose(M, [[1, 0, x0], [0, 1, y0], [0, 0, 1]], atol=1e-6)
    code, err = _run_cli(["templates", "build", "--objects", "teapot", "--out", tmp_path], capsys)
    assert code == 2 and "unknown object 'teapot'" in err


def test_bench_occlusion_cli(tmp_path, capsys):
    out = tmp_path / "bench"
    code, _ = _run_cli(["bench", "occlusion", "--scenes", "2", "--levels", "1.0,0.5",
                        "--methods", "sift,paper,ours,network", "--out", out,
                        "--no-progress"], capsys)
    assert code == 0
    report = json.loads((out / "occlusion.json").read_text())
    assert report["scenes_per_level"] == 2 and set(report["methods"]) >= {"sift", "ours"}
    for per in report["methods"].values():
        assert set(per) == {"1.0", "0.5"}
        for v in per.values():
            assert {"success", "top3", "corner_err_px", "time_ms"} <= set(v)
            assert v["time_ms"] > 0
    assert report["methods"]["ours"]["1.0"]["corner_err_px"] < 3.0
    assert (out / "occlusion.png").stat().st_size > 1000
    assert len(list((out / "scenes").glob("*/scene.json"))) == 4
    code, err = _run_cli(["bench", "occlusion", "--levels", "1.5", "--out", out], capsys)
    assert code == 2 and "visible fractions" in err


def _bench_details(capsys, out, *flags: str) -> dict:
    """``bench occlusion`` of 2 scenes a level into ``out`` (exit 0): its details JSON."""
    code, _ = _run_cli(["bench", "occlusion", "--scenes", "2", *flags, "--out", out,
                        "--no-progress"], capsys)
    assert code == 0
    return json.loads((out / "occlusion_details.json").read_text())


def test_bench_occlusion_workers_cache_the_serial_scenes(tmp_path, capsys):
    """``--workers 2`` generates the level's scenes in two processes: the cache then holds
    the scenes a serial run generates for those seeds (same spec, same depth image)."""
    from station.evaluation.seeds import split_seed
    from station.scenes.bench_scenes import get_scene, load_scene, scene_dir
    from station.sim.scenario import load_scenario

    out = tmp_path / "par"
    details = _bench_details(capsys, out, "--levels", "0.6", "--methods", "ours",
                             "--workers", "2")
    assert any("2 scenes generated by 2 workers" in n for n in details["notes"])
    for index, row in enumerate(details["scenes"]):
        seed = split_seed("test", index)
        cached = load_scene(scene_dir(out / "scenes", 0.6, seed))
        serial = get_scene(load_scenario(), tmp_path / "serial", 0.6, seed, row["target"])
        assert cached.spec.to_dict() == serial.spec.to_dict()
        assert np.array_equal(cached.depth, serial.depth)
    code, err = _run_cli(["bench", "occlusion", "--workers", "0", "--out", out], capsys)
    assert code == 2 and "--workers" in err


def test_bench_occlusion_targets_restrict_the_scenes_and_need_their_templates(tmp_path,
                                                                             capsys):
    """``--targets`` draws every scene's target from those objects, in turn; a library
    without one of them is refused before any scene is made."""
    details = _bench_details(capsys, tmp_path / "only", "--levels", "0.7", "--methods",
                             "sift", "--targets", "soda_can,sponge")
    assert sorted(row["target"] for row in details["scenes"]) == ["soda_can", "sponge"]
    lib = tmp_path / "lib"
    assert _run_cli(["templates", "build", "--objects", "soda_can", "--out", lib],
                    capsys)[0] == 0
    code, err = _run_cli(["bench", "occlusion", "--library", lib, "--targets",
                          "soda_can,sponge", "--out", tmp_path / "refused"], capsys)
    assert code == 2 and "no template for sponge" in err
    assert not (tmp_path / "refused").exists()
