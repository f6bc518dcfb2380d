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


def _grid_points(rects: Sequence[Grasp], step: float) -> np.ndarray:
    """(G, n, 2) sample points over the rectangles ``rects`` (one grid for all of them,
    sized by the largest)."""
    c = np.array([r.center for r in rects], float).reshape(-1, 2)
    u = np.array([r.closing_axis for r in rects], float).reshape(-1, 2)
    v = np.c_[-u[:, 1], u[:, 0]]
    half_a = 0.5 * np.array([r.w for r in rects], float)
    half_b = 0.5 * np.array([r.h for r in rects], float)
    A, B = _unit_grid(_cells(2 * half_a, step), _cells(2 * half_b, step))
    return (c[:, None, :] + (A[None, :] * half_a[:, None])[..., None] * u[:, None, :]
            + (B[None, :] * half_b[:, None])[..., None] * v[:, None, :])


def jaw_footprints(g: Grasp, finger_width: float) -> tuple[Grasp, Grasp]:
    """The two jaw footprints of ``g`` as rectangles (at -w/2, then +w/2): ``finger_width``
    along the closing axis, ``g.h`` across, centred on the rectangle's two short edges."""
    u = g.closing_axis
    feet = []
    for side in (-1.0, 1.0):
        c = g.center + side * (g.w / 2.0) * u
        feet.append(Grasp(float(c[0]), float(c[1]), finger_width, g.h, g.theta))
    return feet[0], feet[1]


def finger_footprints(g: Grasp, finger_width: float) -> list[np.ndarray]:
    """Corner arrays (4x2) of the two jaw footprints (``jaw_footprints``)."""
    return [f.corners() for f in jaw_footprints(g, finger_width)]


def region_points(grasps: Sequence[Grasp], finger_widths: Sequence[float],
                  step: float = STEP) -> list[np.ndarray]:
    """[rectangle, jaw at -w/2, jaw at +w/2] sample points, each (G, n, 2): the grasp
    rectangles and their ``jaw_footprints`` (``finger_widths[i]`` px wide)."""
    feet = [jaw_footprints(g, fw) for g, fw in zip(grasps, finger_widths, strict=True)]
    return [_grid_points(grasps, step), _grid_points([f[0] for f in feet], step),
            _grid_points([f[1] for f in feet], step)]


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


def chord_lengths(grasps: Sequence[Grasp], mask: np.ndarray, step: float = 1.0,
                  band: Sequence[float] = (-0.25, 0.0, 0.25)) -> np.ndarray:
    """Per grasp, the length (px) of the ``mask`` run that its closing line crosses: the line
    along the closing axis through the centre, and through the points ``band`` x h across it,
    each followed from where it meets the mask in both directions to the mask's edge; the
    longest of them (0 where none of those points lies on the mask)."""
    m = np.asarray(mask) > 0
    if not len(grasps):
        return np.zeros(0)
    h, w = m.shape[:2]
    reach = math.hypot(h, w)
    t = np.arange(-reach, reach + step, step)
    c0 = int(np.argmin(np.abs(t)))
    c = np.array([g.center for g in grasps], float)
    u = np.array([g.closing_axis for g in grasps], float)
    v = np.c_[-u[:, 1], u[:, 0]]
    off = np.array([[b * g.h for b in band] for g in grasps], float)  # (G, B)
    base = c[:, None, :] + off[..., None] * v[:, None, :]  # (G, B, 2)
    pts = base[:, :, None, :] + t[None, None, :, None] * u[:, None, None, :]  # (G, B, S, 2)
    ix, iy = np.floor(pts[..., 0]).astype(np.int64), np.floor(pts[..., 1]).astype(np.int64)
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    inside = ok & m[np.clip(iy, 0, h - 1), np.clip(ix, 0, w - 1)]
    right, left = ~inside[..., c0:], ~inside[..., c0::-1]
    n_right = np.where(right.any(axis=-1), right.argmax(axis=-1), right.shape[-1])
    n_left = np.where(left.any(axis=-1), left.argmax(axis=-1), left.shape[-1])
    runs = np.where(inside[..., c0], (n_right + n_left - 1) * step, 0.0)
    return runs.max(axis=1)
