"""Cornell rectangle metric: exact rotated Jaccard and the angle/Jaccard criterion."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from perception.grasp import Grasp
from perception.metric import evaluate, is_correct, jaccard, matches

CORNELL = Path(__file__).resolve().parents[2] / "shared" / "data" / "cornell_samples"


def test_identical_rectangles_have_jaccard_one():
    g = Grasp(100, 80, 60, 20, 0.4)
    assert jaccard(g, g) == pytest.approx(1.0, abs=1e-6)
    assert matches(g, g)


def test_square_rotated_90_deg_fails_the_angle_test():
    a = Grasp(50, 50, 30, 30, 0.0)
    b = Grasp(50, 50, 30, 30, math.pi / 2)
    assert jaccard(a, b) == pytest.approx(1.0, abs=1e-5)  # same square, other closing axis
    assert not matches(a, b)


def test_hand_computed_overlaps():
    # two 10x10 squares shifted by 5 along x: inter 50, union 150
    assert jaccard(Grasp(0, 0, 10, 10, 0), Grasp(5, 0, 10, 10, 0)) == pytest.approx(1 / 3)
    # 20x10 and 10x20 centred crosses: inter 100, union 300
    assert jaccard(Grasp(0, 0, 20, 10, 0), Grasp(0, 0, 10, 20, 0)) == pytest.approx(1 / 3)
    # a square and itself rotated 45 deg: octagon of area 2 (sqrt2 - 1) s^2 ... for s = 10
    inter = 10 * 10 * 2 * (math.sqrt(2) - 1)
    expected = inter / (200 - inter)
    assert jaccard(Grasp(0, 0, 10, 10, 0), Grasp(0, 0, 10, 10, math.pi / 4)) == pytest.approx(
        expected, rel=1e-5)
    # disjoint
    assert jaccard(Grasp(0, 0, 10, 10, 0), Grasp(30, 0, 10, 10, 0)) == 0.0


def test_angle_limit_is_30_deg_modulo_180():
    gt = Grasp(0, 0, 40, 10, math.radians(85))
    assert matches(Grasp(0, 0, 40, 10, math.radians(-80)), gt)  # 15 deg apart through 90
    assert not matches(Grasp(0, 0, 40, 10, math.radians(50)), gt)


def test_shifted_by_own_width_fails():
    g = Grasp(100, 100, 50, 20, 0.7)
    shifted = Grasp(g.x + g.w * math.cos(g.theta), g.y + g.w * math.sin(g.theta), g.w, g.h,
                    g.theta)
    assert jaccard(g, shifted) == pytest.approx(0.0, abs=1e-6)
    assert not is_correct(shifted, [g])


def test_topk_evaluation():
    gt = [[Grasp(0, 0, 40, 10, 0)], [Grasp(0, 0, 40, 10, 0)]]
    good, bad = Grasp(1, 0, 40, 10, 0.05, 0.5), Grasp(100, 0, 40, 10, 0, 0.9)
    r = evaluate([[bad, good], [good]], gt, ks=(1, 2))
    assert r["images"] == 2 and r["top1"] == 0.5 and r["topk"] == {"1": 0.5, "2": 1.0}


def _raster_jaccard(a: Grasp, b: Grasp, scale: int = 8) -> float:
    import cv2
    import numpy as np

    masks = []
    for g in (a, b):
        m = np.zeros((480 * scale // 4, 640 * scale // 4), np.uint8)
        cv2.fillPoly(m, [np.round(g.corners() * scale / 4).astype(np.int32)], 1)
        masks.append(m.astype(bool))
    return (masks[0] & masks[1]).sum() / max((masks[0] | masks[1]).sum(), 1)


@pytest.mark.skipif(not CORNELL.is_dir(), reason="shared Cornell samples not present")
def test_real_cornell_ground_truths_against_each_other():
    """Each ground truth, scored as a prediction against the others of its image, passes
    where it overlaps one of them (Cornell's overlapping rectangles agree on the angle);
    the exact Jaccard matches a fine rasterisation; a shift by its own width fails."""
    from perception.cornell import CornellDataset

    ds = CornellDataset(CORNELL)
    overlapping = 0
    for image_id in ds.ids:
        pos = ds.load(image_id).positives
        for i, g in enumerate(pos):
            others = pos[:i] + pos[i + 1:]
            for o in others:
                j = jaccard(g, o)
                if j > 0:
                    assert j == pytest.approx(_raster_jaccard(g, o), abs=0.03)
            if any(jaccard(g, o) > 0.25 for o in others):
                overlapping += 1
                assert is_correct(g, others), f"pcd{image_id:04d} rectangle {i}"
            shifted = Grasp(g.x + g.w * math.cos(g.theta), g.y + g.w * math.sin(g.theta),
                            g.w, g.h, g.theta)
            assert not is_correct(shifted, [g])
    assert overlapping >= 5
