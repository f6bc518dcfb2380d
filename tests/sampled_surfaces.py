"""Points sampled from the surfaces a top-down camera sees of a can and a box, at about the
sensed cloud's spacing: the synthetic targets of the grasp-centring and jaw-clearance tests."""

from __future__ import annotations

import numpy as np

STEP = 0.0025  # m between samples, about the cloud's voxel size at the camera's distance


def _grid(lo, hi):
    xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + 1e-9, STEP), np.arange(lo[1], hi[1] + 1e-9,
                                                                          STEP))
    return xs.ravel(), ys.ravel()


def standing_can(r: float = 0.033, h: float = 0.12) -> np.ndarray:
    """Its top disk and the upper half of its wall on the side facing the camera (+x)."""
    x, y = _grid((-r, -r), (r, r))
    disk = np.c_[x, y, np.full_like(x, h)][np.hypot(x, y) <= r]
    a, z = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 45), np.arange(h / 2, h, STEP))
    wall = np.c_[r * np.cos(a.ravel()), r * np.sin(a.ravel()), z.ravel()]
    return np.vstack([disk, wall])


def lying_can(r: float = 0.033, length: float = 0.12) -> np.ndarray:
    """The upper half of a can lying along world y (axis at height r)."""
    a, y = np.meshgrid(np.linspace(0.05, np.pi - 0.05, 60), np.arange(-length / 2, length / 2,
                                                                        STEP))
    return np.c_[r * np.cos(a.ravel()), y.ravel(), r + r * np.sin(a.ravel())]


def box_top(sx: float = 0.06, sy: float = 0.15, h: float = 0.05) -> np.ndarray:
    x, y = _grid((-sx / 2, -sy / 2), (sx / 2, sy / 2))
    return np.c_[x, y, np.full_like(x, h)]
