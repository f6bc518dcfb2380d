"""Analytic antipodal labeler on primitives of known size."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.grasp import angle_difference
from perception.labeler import AntipodalLabeler, Gripper, Primitive, default_camera, project


def _pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    X = np.eye(4)
    X[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    X[:3, 3] = [x, y, z]
    return X


def _image_direction(K, X_WC, p_w, d_w) -> float:
    uv = project(np.array([p_w, p_w + 0.01 * d_w]), K, X_WC)
    v = uv[1] - uv[0]
    return math.atan2(v[1], v[0])


@pytest.mark.parametrize("yaw", [0.0, 0.5, 2.0])
def test_box_positives_span_the_short_side_within_the_opening(yaw):
    K, X_WC = default_camera()
    size = (0.16, 0.06, 0.05)  # long side beyond the 0.110 m opening
    X_WO = _pose(0.62, 0.03, size[2] / 2, yaw)
    gripper = Gripper()
    pos, neg = AntipodalLabeler(gripper).label(Primitive("box", size), X_WO, K, X_WC, seed=1)
    assert 5 <= len(pos) <= 10 and neg
    top = np.array([0.62, 0.03, size[2]])
    short_axis = _image_direction(K, X_WC, top, X_WO[:3, 1])
    px_per_m = K[0, 0] / (X_WC[2, 3] - size[2])
    max_w = gripper.max_opening * px_per_m
    for g in pos:
        assert angle_difference(g.theta, short_axis) <= math.atan(0.5) + 1e-6  # friction cone
        a = angle_difference(g.theta, short_axis)
        span = (size[1] / math.cos(a) + 2 * gripper.clearance) * px_per_m
        pad_edges = gripper.finger_width * math.tan(a) * px_per_m  # pad corners touch first
        assert 0.98 * span <= g.w <= 1.02 * (span + pad_edges)
        assert g.w <= max_w
        assert g.h == pytest.approx(gripper.finger_width * px_per_m, rel=0.02)
    # a varied set: several centres along the box and more than one angle
    centres = np.array([[g.x, g.y] for g in pos])
    assert np.ptp(centres, axis=0).max() > 0.04 * px_per_m
    assert len({round(g.theta, 2) for g in pos}) > 1


def test_object_wider_than_the_gripper_has_no_positive():
    K, X_WC = default_camera()
    pos, neg = AntipodalLabeler().label(Primitive("box", (0.2, 0.15, 0.05)),
                                        _pose(0.6, 0.0, 0.025, 0.3), K, X_WC, seed=2)
    assert pos == [] and neg


def test_lying_cylinder_is_grasped_across_its_axis():
    K, X_WC = default_camera()
    r = 0.033
    X_WO = np.eye(4)
    X_WO[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # axis along world x
    X_WO[:3, 3] = [0.6, 0.0, r]
    pos, _ = AntipodalLabeler().label(Primitive("cylinder", (r, 0.12)), X_WO, K, X_WC, seed=3)
    assert len(pos) >= 5
    across = _image_direction(K, X_WC, np.array([0.6, 0.0, 2 * r]), np.array([0.0, 1.0, 0.0]))
    assert all(angle_difference(g.theta, across) <= math.atan(0.5) + 1e-6 for g in pos)


def test_seeded():
    K, X_WC = default_camera()
    args = (Primitive("cylinder", (0.03, 0.1)), _pose(0.6, 0.05, 0.05, 0.0), K, X_WC)
    lab = AntipodalLabeler()
    assert lab.label(*args, seed=4) == lab.label(*args, seed=4)
