"""The benchmark's visible ground truth on a label image with one end of the target covered."""

from __future__ import annotations

import cv2
import numpy as np

from perception.labeler import AntipodalLabeler, Primitive, default_camera, diverse_subset, project
from perception.metric import is_correct
from station.sim.catalog import get_object
from station.truth.ground_truth import grasp_is_usable, visible_ground_truth

TARGET, OBSTACLE = 5, 9


def _scene():
    """A tea box lying on the table (its long side along image y, the camera's x being
    world -y); an obstacle over its +y image half."""
    info = get_object("tea_box")
    K, X_WC = default_camera()
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.6, 0.0, info.size[2] / 2]
    prim = Primitive(info.shape, info.size)
    uv = project(prim.corners() @ X_WO[:3, :3].T + X_WO[:3, 3], K, X_WC)
    label = np.ones((480, 640), np.int32)
    cv2.fillConvexPoly(label, cv2.convexHull(np.round(uv).astype(np.int32)), TARGET)
    assert np.ptp(uv[:, 1]) > np.ptp(uv[:, 0])
    cy = int(round(uv[:, 1].mean()))
    label[cy:][label[cy:] == TARGET] = OBSTACLE  # seen from above: the obstacle on top
    return info, prim, X_WO, K, X_WC, label


def test_label_is_the_thinned_sample():
    _, prim, X_WO, K, X_WC, _ = _scene()
    lab = AntipodalLabeler()
    pos, neg = lab.sample(prim, X_WO, K, X_WC, n_samples=300, seed=2)
    assert lab.label(prim, X_WO, K, X_WC, n_samples=300, n_positive=8, n_negative=4,
                     seed=2) == (diverse_subset(pos, 8), diverse_subset(neg, 4))


def test_ground_truth_covers_every_usable_sample_and_nothing_blocked():
    info, prim, X_WO, K, X_WC, label = _scene()
    gt = visible_ground_truth(info, X_WO, label, TARGET, [OBSTACLE], K, X_WC, seed=3)
    assert gt and all(grasp_is_usable(g, label, TARGET, [OBSTACLE]) for g in gt)
    cy = np.flatnonzero((label == OBSTACLE).any(axis=1)).min()
    assert all(g.y < cy for g in gt)  # only the free half is graspable
    # Filtering before thinning: every usable sampled positive is represented.
    pos, _ = AntipodalLabeler().sample(prim, X_WO, K, X_WC, n_samples=800, seed=3)
    usable = [g for g in pos if grasp_is_usable(g, label, TARGET, [OBSTACLE])]
    assert usable and all(is_correct(g, gt) for g in usable)
