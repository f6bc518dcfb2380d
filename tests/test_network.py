"""FCGN grasp network: preprocessing maps, anchors, backbones, training fit, CLI verbs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from perception.cornell import CornellDataset
from perception.grasp import Grasp
from perception.labeler import write_toy_dataset
from perception.network import GraspNet, config_for
from perception.network.anchors import decode, encode, make_anchors
from perception.network.backbones import build_backbone
from perception.network.losses import angle_class, class_angle
from perception.preprocess import CropTransform, Region, augment, prepare

torch.set_num_threads(1)  # 1 thread beats 2 on a shared 2-core machine


def toy_dataset(root, n: int, seed: int = 0) -> CornellDataset:
    """``n`` labelled box/cylinder scenes (no Drake) written in Cornell layout."""
    write_toy_dataset(root, n, seed)
    return CornellDataset(root)


def test_crop_transform_inverse_and_rotation():
    tf = CropTransform(Region(300.0, 200.0, 250.0), 160, rotation=0.7)
    g = Grasp(280.0, 230.0, 60.0, 20.0, 0.2)
    back = tf.to_image(tf.to_input(g))
    assert (back.x, back.y, back.w, back.h, back.theta) == pytest.approx(
        (g.x, g.y, g.w, g.h, g.theta))
    # the warped image of a drawn rectangle lands on the mapped rectangle's corners
    import cv2

    img = np.zeros((480, 640, 3), np.uint8)
    cv2.fillPoly(img, [np.round(g.corners()).astype(np.int32)], (255, 255, 255))
    warped = tf.warp(img)
    c = tf.to_input(g)
    assert warped[int(round(c.y)), int(round(c.x))].min() == 255
    rot, (r,) = augment(warped, [c], math.radians(100))
    assert rot[int(round(r.y)), int(round(r.x))].min() > 200
    assert r.theta == pytest.approx(Grasp(0, 0, 1, 1, c.theta + math.radians(100)).theta)


def test_crop_ignores_labels_and_finds_the_object(tmp_path):
    ds = toy_dataset(tmp_path, 2, seed=3)
    s = ds.load(ds.ids[0])
    image, tf = prepare(s.rgb, s.depth, 160)
    assert image.shape == (160, 160, 3)
    for g in map(tf.to_input, s.positives):
        assert 0 <= g.x < 160 and 0 <= g.y < 160
    rgb_only, _ = prepare(s.rgb, None, 160)
    assert rgb_only.shape == (160, 160, 3)


def test_angle_bins_and_box_coding():
    theta = torch.tensor([-math.pi / 2, -0.01, 0.0, 1.5, math.pi / 2 - 1e-4])
    cls = angle_class(theta, 19)
    assert cls.min() >= 1 and cls.max() <= 19
    assert torch.all((class_angle(cls, 19) - theta).abs() <= math.pi / 38 + 1e-6)
    anchors = make_anchors(3, 4)
    assert anchors.shape == (3 * 4 * 9, 4)
    boxes = anchors * torch.tensor([1.1, 0.9, 1.3, 0.7])
    assert torch.allclose(decode(encode(boxes, anchors), anchors), boxes, atol=1e-4)


@pytest.mark.parametrize("name,feat,head", [("small", 64, 128), ("resnet18", 256, 512),
                                            ("resnet50", 1024, 2048)])
def test_backbones(name, feat, head):
    bb = build_backbone(name).eval()
    with torch.no_grad():
        f = bb.features(torch.zeros(1, 3, 160, 160))
        assert f.shape[1:] == (feat, 10, 10) and bb.feature_channels == feat
        assert bb.head(torch.zeros(2, feat, 8, 8)).shape == (2, head, 4, 4)


def test_predict_save_load_and_bad_input(tmp_path):
    from core.errors import InputError

    net = GraspNet(config_for("small"))
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = np.full((480, 640), 0.8, np.float32)
    grasps = net.predict(rgb, depth)
    assert grasps and all(isinstance(g, Grasp) for g in grasps)
    assert [g.score for g in grasps] == sorted((g.score for g in grasps), reverse=True)
    net.save(tmp_path / "w.pt")
    again = GraspNet.load_weights(tmp_path / "w.pt")
    assert [g.as_dict() for g in again.predict(rgb, None)] == [
        g.as_dict() for g in net.predict(rgb, None)]
    with pytest.raises(InputError):
        net.predict(rgb[..., 0], depth)
    with pytest.raises(InputError, match="nope.pt"):
        GraspNet.load_weights(tmp_path / "nope.pt")
    (tmp_path / "bad.pt").write_bytes(b"garbage")
    with pytest.raises(InputError, match="bad.pt"):
        GraspNet.load_weights(tmp_path / "bad.pt")


@pytest.mark.slow  # ~45 s on an idle 2-core CPU (1 thread)
def test_training_fits_16_images(tmp_path, request):
    """A few hundred steps drive the loss down and fit the 16 training images (top-1)."""
    from perception.metric import evaluate
    from perception.training import fit, prepare_item

    ds = toy_dataset(tmp_path, 16)
    samples = [ds.load(i) for i in ds.ids]
    assert all(len(s.positives) >= 5 for s in samples)
    torch.manual_seed(0)  # the initial weights: not whatever earlier tests left in the RNG
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the sums' order, hence the fit, depends on the thread count
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    net = GraspNet(config_for("small"))
    items = [prepare_item(s, net.config.input_size) for s in samples]
    losses = fit(net, items, steps=300, batch_size=8, lr=3e-3, seed=0, progress=False,
                 augment=False)
    assert np.mean(losses[-20:]) < 0.4 * np.mean(losses[:20])
    result = evaluate([net.predict(s.rgb, s.depth) for s in samples],
                      [s.positives for s in samples])
    assert result["top1"] >= 0.9, result


def test_cli_train_resume_and_eval(tmp_path):
    from station.cli import main

    toy_dataset(tmp_path / "data", 6, seed=5)
    ckpt, out = tmp_path / "w.pt", tmp_path / "eval.json"
    args = ["train", "--data", str(tmp_path / "data"), "--all", "--epochs", "2",
            "--batch-size", "4", "--threads", "1", "--out", str(ckpt)]
    assert main(args) == 0 and ckpt.exists()
    assert torch.load(ckpt, weights_only=False)["step"] == 3
    assert main(args[:5] + ["4", *args[6:], "--resume"]) == 0
    assert torch.load(ckpt, weights_only=False)["step"] == 6
    assert main(["eval-cornell", "--data", str(tmp_path / "data"), "--split", "image",
                 "--fold", "1", "--weights", str(ckpt), "--json", str(out), "--show", "1",
                 "--threads", "1"]) == 0
    result = json.loads(out.read_text())
    assert result["split"] == "image" and result["images"] >= 1
    assert set(result["topk"]) == {"1", "2", "3", "4", "5"}
    assert list((tmp_path / "show").glob("*.png"))
    assert main(["eval-cornell", "--data", str(tmp_path / "none"), "--weights", str(ckpt)]) == 2


def test_training_selects_on_the_mean_of_each_validation_set(tmp_path):
    """Each --val set is scored on its own; their mean top-1 picks the best weights."""
    from perception.training import train

    ds = toy_dataset(tmp_path / "data", 6, seed=7)
    a, b = f"{tmp_path / 'data'}@{ds.ids[0]}-{ds.ids[1]}", f"{tmp_path / 'data'}@{ds.ids[2]}"
    out = tmp_path / "w.pt"
    summary = train(str(tmp_path / "data"), out, use_all=True, epochs=2, batch_size=4,
                    progress=False, val=[a, b], val_every=1)
    history = torch.load(out, weights_only=False)["meta"]["val_history"]
    assert [row[0] for row in history] == [0, 1, 2, 3]
    assert all(len(row) == 4 and row[1] == pytest.approx((row[2] + row[3]) / 2)
               for row in history)
    best = GraspNet.load_weights(out.with_name("w.best.pt")).meta["val"]
    assert set(best["per_spec"]) == {a, b} and best["per_spec"][b]["images"] == 1
    assert best["score"] == max(row[1] for row in history) == summary["best_val"]["top1"]


def test_select_grasps_per_class_nms_and_distinct():
    """Rotated NMS runs within each orientation class; survivors that match a better grasp
    by the Cornell criterion are dropped, so every pair left is distinct."""
    from perception.metric import matches
    from perception.network.fcgn import select_grasps

    rows = [[50, 50, 40, 12, 0.0, 0.9], [51, 50, 40, 12, 0.0, 0.8],   # same class: NMS
            [50, 50, 40, 12, 0.15, 0.7],                               # next class, same spot
            [50, 50, 40, 12, math.pi / 2, 0.6],                        # crossing: distinct
            [50, 80, 40, 12, 0.0, 0.5], [50, 110, 40, 12, 0.0, 0.01]]  # along; under min_score
    cand = np.array(rows, dtype=float)
    classes = np.array([9, 9, 10, 0, 9, 9])
    out = select_grasps(cand, classes, max_grasps=10, min_score=0.05, iou=0.3)
    assert out[:, 5].tolist() == [0.9, 0.6, 0.5]
    grasps = [Grasp(*r) for r in out]
    assert not any(matches(a, b) for i, a in enumerate(grasps) for b in grasps[:i])
    assert len(select_grasps(cand, classes, 2, 0.05, 0.3)) == 2


def test_sources_select_ids_and_objects(tmp_path):
    from core.errors import InputError
    from perception.network.sources import open_source, parse_ids

    assert parse_ids("3-5,9") == {3, 4, 5, 9}
    with pytest.raises(InputError):
        parse_ids("5-3")
    ds = toy_dataset(tmp_path, 6, seed=2)
    a, b = ds.ids[1:3]
    assert open_source(f"{tmp_path}@{a}-{b}").ids == [a, b]
    first = ds.object_of(ds.ids[0])
    only = open_source(f"{tmp_path}@objects={first}").ids
    rest = open_source(f"{tmp_path}@except={first}").ids
    assert only and sorted(only + rest) == ds.ids
    with pytest.raises(InputError):
        open_source(f"{tmp_path}@900-999")


def test_augmented_views_keep_grasps_and_move_the_crop():
    from perception.network.augment import EXTEND, AugmentConfig, augmented, random_view

    ext = int(math.ceil(160 * EXTEND))
    image = np.full((ext, ext, 3), 128, np.uint8)
    g = Grasp(ext / 2, ext / 2, 40.0, 12.0, 0.3)
    rng = np.random.default_rng(0)
    centres = {(round(random_view(ext, 160, rng, AugmentConfig()).region.cx, 3))
               for _ in range(5)}
    assert len(centres) == 5  # the crop is never pinned to the same (label) centre
    out, kept = augmented(image, [g], 160, rng, AugmentConfig())
    assert out.shape == (160, 160, 3) and len(kept) == 1
    assert abs(kept[0].x - 80) < 0.2 * 160 and abs(kept[0].y - 80) < 0.2 * 160


def test_multi_view_predict_pools_views(tmp_path):
    ds = toy_dataset(tmp_path, 1, seed=4)
    s = ds.load(ds.ids[0])
    net = GraspNet(config_for("small"))
    many = net.predict(s.rgb, s.depth, views=4, max_grasps=50, min_score=0.0)
    assert many and all(isinstance(g, Grasp) for g in many)
    assert many == sorted(many, key=lambda g: -g.score)
