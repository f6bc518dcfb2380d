"""Grasp rectangles and their jaw footprints as sample points, for many grasps at once.

The occlusion and depth-blocking tests of the ``ours`` transfer ask, for every transferred
grasp, what fraction of its rectangle and of each jaw's footprint lies on flagged pixels
(occluded windows, something above the target). Sampling each region on a regular grid
(``step`` px apart, cell centres) answers that for all grasps with a few array lookups,
instead of rasterising three polygons per grasp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from perception.grasp import Grasp

STEP = 3.0  # px between sample points along each axis
MAX_CELLS = 48  # samples per axis at most: a huge rectangle (a wild M) is sampled coarser


def _unit_grid(n_a: int, n_b: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres of an n_a x n_b grid over [-1, 1]^2 (flattened a, b)."""
    a = (np.arange(n_a) + 0.5) / n_a * 2.0 - 1.0
    b = (np.arange(n_b) + 0.5) / n_b * 2.0 - 1.0
    A, B = np.meshgrid(a, b)
    return A.ravel(), B.ravel()


def _cells(extent: np.ndarray, step: float) -> int:
    return min(MAX_CELLS, max(2, int(math.ceil(float(np.max(extent)) / step))))


def _grid_points(centres: np.ndarray, u: np.ndarray, v: np.ndarray, half_a: np.ndarray,
                 half_b: np.ndarray, step: float) -> np.ndarray:
    """(G, n, 2) points over the rectangles centred at ``centres`` with half extents
    ``half_a`` along ``u`` and ``half_b`` along ``v``."""
    A, B = _unit_grid(_cells(2 * half_a, step), _cells(2 * half_b, step))
    return (centres[:, None, :] + (A[None, :] * half_a[:, None])[..., None] * u[:, None, :]
            + (B[None, :] * half_b[:, None])[..., None] * v[:, None, :])


def region_points(grasps: Sequence[Grasp], finger_widths: Sequence[float],
                  step: float = STEP) -> list[np.ndarray]:
    """[rectangle, jaw at -w/2, jaw at +w/2] sample points, each (G, n, 2): the grasp
    rectangles, and the jaw footprints (``finger_widths[i]`` px along the closing axis,
    ``h`` across, centred on the rectangle's short edges)."""
    c = np.array([g.center for g in grasps], float).reshape(-1, 2)
    u = np.array([g.closing_axis for g in grasps], float).reshape(-1, 2)
    v = np.c_[-u[:, 1], u[:, 0]]
    w = np.array([g.w for g in grasps], float)
    hh = 0.5 * np.array([g.h for g in grasps], float)
    fw = 0.5 * np.asarray(finger_widths, float)
    out = [_grid_points(c, u, v, 0.5 * w, hh, step)]
    for side in (-1.0, 1.0):
        out.append(_grid_points(c + side * (0.5 * w)[:, None] * u, u, v, fw, hh, step))
    return out


def finger_footprints(g: Grasp, finger_width: float) -> list[np.ndarray]:
    """Corner arrays (4x2) of the two jaw footprints: ``finger_width`` along the closing axis,
    ``g.h`` across, centred on the rectangle's two short edges."""
    u = g.closing_axis
    out = []
    for side in (-1.0, 1.0):
        c = g.center + side * (g.w / 2.0) * u
        out.append(Grasp(c[0], c[1], finger_width, g.h, g.theta).corners())
    return out


def flagged_fraction(flags: np.ndarray, pts: np.ndarray, origin: tuple[int, int] = (0, 0),
                     valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(fraction, count) per grasp: of the points ``pts`` (G, n, 2; full-image pixels) that
    fall inside ``flags`` (an image window whose pixel (0, 0) is the full image's pixel
    ``origin``) and on ``valid`` pixels, the fraction on set ``flags`` (0 where none count),
    and how many counted."""
    ix = np.floor(pts[..., 0]).astype(np.int64) - origin[0]
    iy = np.floor(pts[..., 1]).astype(np.int64) - origin[1]
    h, w = flags.shape[:2]
    inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    ix, iy = np.clip(ix, 0, w - 1), np.clip(iy, 0, h - 1)
    if valid is not None:
        inside &= valid[iy, ix]
    n = inside.sum(axis=1)
    hit = (flags[iy, ix] & inside).sum(axis=1)
    return np.where(n > 0, hit / np.maximum(n, 1), 0.0), n
