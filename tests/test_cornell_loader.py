"""Cornell-layout loader and writer: real samples, NaN rectangles, splits, round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.errors import InputError
from perception.cornell import (
    CornellDataset,
    CornellSample,
    depth_from_pointcloud,
    read_rectangles,
    rectangle_groups,
    split,
    write_mapping,
    write_sample,
)
from perception.grasp import Grasp

CORNELL = Path(__file__).resolve().parents[2] / "shared" / "data" / "cornell_samples"
needs_cornell = pytest.mark.skipif(not CORNELL.is_dir(), reason="Cornell samples not present")


@needs_cornell
def test_real_samples_counts_equal_four_line_groups_minus_nan():
    ds = CornellDataset(CORNELL)
    assert len(ds) == 12
    nan_total = 0
    for image_id in ds.ids:
        s = ds.load(image_id)
        assert s.rgb.shape == (480, 640, 3) and s.rgb.dtype == np.uint8
        assert s.depth is not None and s.depth.shape == (480, 640)
        for kind, got in (("cpos", s.positives), ("cneg", s.negatives)):
            groups, nan = rectangle_groups(CORNELL / f"pcd{image_id:04d}{kind}.txt")
            assert len(got) == groups - nan
            nan_total += nan
    assert nan_total == 1  # pcd0165cpos.txt: one rectangle with NaN corners
    assert len(ds.load(165).positives) == 2


@needs_cornell
def test_first_edge_is_the_closing_axis_on_real_data():
    # Cornell's first edge spans the object: it is the longer one on (nearly) all rectangles
    ds = CornellDataset(CORNELL)
    pos = [g for i in ds.ids for g in ds.load(i).positives]
    assert np.mean([g.w >= g.h for g in pos]) > 0.9


def test_crlf_trailing_spaces_and_nan(tmp_path):
    p = tmp_path / "pcd0001cpos.txt"
    p.write_bytes(b"1 2 \r\n11 2\r\n11 7 \r\n1 7\r\nNaN NaN \r\n3 3\r\n4 4\r\nNaN NaN\r\n")
    (g,) = read_rectangles(p)
    assert (g.x, g.y, g.w, g.h, g.theta) == pytest.approx((6, 4.5, 10, 5, 0))


def test_corrupt_and_missing_files_name_the_file(tmp_path):
    bad = tmp_path / "pcd0002cpos.txt"
    bad.write_text("1 2\nfoo bar\n")
    with pytest.raises(InputError, match="pcd0002cpos.txt"):
        read_rectangles(bad)
    with pytest.raises(InputError, match="missing.txt"):
        read_rectangles(tmp_path / "missing.txt")
    (tmp_path / "pcd0003r.png").write_bytes(b"not a png")
    (tmp_path / "pcd0003cpos.txt").write_text("")
    with pytest.raises(InputError, match="pcd0003r.png"):
        CornellDataset(tmp_path).load(3)


def _sample(image_id: int, seed: int) -> CornellSample:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 0.8, (48, 64)).astype(np.float32)
    depth[0, 0] = np.nan
    pos = [Grasp(20.25, 30.5, 18.0, 6.0, 0.3), Grasp(40, 10, 12, 5, -1.4)]
    return CornellSample(image_id, rgb, depth, pos, [Grasp(5, 5, 8, 4, 1.0)], f"obj{image_id % 3}")


def test_writer_round_trips_through_the_loader(tmp_path):
    written = [_sample(i, i) for i in (7, 8, 123, 12345)]
    for s in written:
        write_sample(tmp_path, s)
    write_mapping(tmp_path / "z.txt", {s.image_id: s.object_id for s in written})
    ds = CornellDataset(tmp_path)
    assert ds.ids == [7, 8, 123, 12345]
    for s in written:
        r = ds.load(s.image_id)
        assert np.array_equal(r.rgb, s.rgb)
        np.testing.assert_array_equal(r.depth, s.depth)
        assert r.object_id == s.object_id
        for a, b in zip(r.positives + r.negatives, s.positives + s.negatives, strict=True):
            assert (a.x, a.y, a.w, a.h) == pytest.approx((b.x, b.y, b.w, b.h), abs=2e-3)
            assert a.theta == pytest.approx(b.theta, abs=1e-3)


def test_depth_from_point_cloud(tmp_path):
    pcd = tmp_path / "pcd0009.txt"
    pcd.write_text("# .PCD v.7\nVERSION .7\nFIELDS x y z rgb index\nPOINTS 2\nDATA ascii\n"
                   "0 0 1000 4.2e+06 0\n300 400 0 4.2e+06 65\n")
    d = depth_from_pointcloud(pcd, (5, 16))
    assert d[0, 0] == pytest.approx(1.0) and d[4, 1] == pytest.approx(0.5)
    assert np.isnan(d).sum() == 78


def _fake_dataset(tmp_path, n_images=20, n_objects=10):
    for i in range(n_images):
        write_sample(tmp_path, _sample(100 + i, i))
    write_mapping(tmp_path / "z.txt", {100 + i: f"o{i % n_objects}" for i in range(n_images)})
    return CornellDataset(tmp_path)


def test_five_fold_splits(tmp_path):
    ds = _fake_dataset(tmp_path)
    for mode in ("image", "object"):
        tests = []
        for fold in range(5):
            train, test = split(ds, mode, fold, seed=3)
            assert not set(train) & set(test) and sorted(train + test) == ds.ids
            if mode == "object":
                assert not {ds.object_of(i) for i in train} & {ds.object_of(i) for i in test}
            tests += test
        assert sorted(tests) == ds.ids  # every image tested exactly once
    assert split(ds, "image", 0, seed=3) == split(ds, "image", 0, seed=3)
    assert split(ds, "image", 0, seed=3) != split(ds, "image", 0, seed=4)
    with pytest.raises(InputError):
        split(ds, "image", 5)
