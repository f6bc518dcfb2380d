"""The camera's depth image as a world-frame point cloud, with the detected target's points.

What a real cell knows about its clutter: ``sense_cloud`` back-projects the depth image
(Drake's camera convention: +z forward, +x right, +y down), keeps the points inside the
workspace box (the table itself cut off), voxel-downsamples them, and marks as the *target*
the points inside the detection's mapped template outline that are not above the target's
sensed surface (an occluder lying on the target is nearer the camera, so it stays foreign).
No label image, no simulator pose: only the image, the camera model and the detection.

With the matched features' pixels (``seeds``) the target is grown over the depth image instead:
the smooth (discontinuity-free) pixels inside the outline that connect to the seeds, plus the
edge pixels next to them that are not above them. That follows a tilted or leaning target,
whose top is not one depth, and still stops at an occluder's edge. The outline is the mapped
template's, a view from above; a camera off to the side also sees the target's flank beyond
it (a lying can's side, 20 px at 1280x960). Up to ``SIDE_GROW`` beyond the outline the
target takes the smooth pixels that keep falling away from it (``descending_sides``), so that
a jaw beside the target is not refused for landing on its own side; a neighbour's flat top
or a neighbour rising from the contact stays foreign.

``SceneCloud.covered`` is the share of the outline's pixels nearer the camera than the
target's top (the plane through the depth at the seeds, else ``target_depth``) by more than
``COVER_MARGIN``: what lies on the target (or leans over it). None without an outline.

``SceneCloud.footprint`` is the whole outline, hidden part included, on that top: the
outline's pixels (every ``FOOTPRINT_STRIDE``-th) at the plane's depth, back-projected. The
mapped template says how far the target reaches under what covers it; the planner uses it
for a carried target's far end (``planning.carry_clearance``). None without an outline.

``SceneCloud.cover_centre`` is the world centroid of those cover pixels (at their own depth):
where what lies on the target is, which a weak grip's grasp is moved away from
(``SensedSceneConfig.shed_offset``). None with fewer than ``COVER_MIN_PIXELS`` of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

VOXEL = 0.005  # m
SURFACE_MARGIN = 0.012  # m: nearer the camera than the target surface by more = foreign
EDGE_STEP = 0.004  # m (+ EDGE_RELATIVE x depth): a larger jump between neighbours is an edge
EDGE_RELATIVE = 0.005
OUTLINE_GROW = 6  # px the outline is grown by (homography error at its border)
SIDE_GROW = 0.02  # m: how far beyond its outline the target's smooth surface is followed
SIDE_DROP = 0.0002  # m: a side pixel lies at least this much lower than the target beside it
COVER_MARGIN = 0.015  # m: an outline pixel this much nearer than the target's surface is cover
FOOTPRINT_STRIDE = 4  # px between the outline pixels of ``SceneCloud.footprint``
COVER_MIN_PIXELS = 10  # fewer cover pixels than this give no ``SceneCloud.cover_centre``


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned world box the cloud is cropped to (the table top cut at ``lo[2]``)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass
class SceneCloud:
    """World points (N, 3) and which of them belong to the detected target."""

    points: np.ndarray
    target: np.ndarray  # (N,) bool
    covered: float | None = None  # share of the target's outline something lies on (module)
    footprint: np.ndarray | None = None  # (M, 3) the whole outline on the target's top
    cover_centre: np.ndarray | None = None  # (3,) world centroid of what lies on it

    @property
    def target_points(self) -> np.ndarray:
        return self.points[self.target]

    @property
    def foreign_points(self) -> np.ndarray:
        return self.points[~self.target]

    def __len__(self) -> int:
        return len(self.points)


def depth_to_points(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
                    stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(world points (M, 3), pixel columns, pixel rows) of the valid depth pixels."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[:, :, 0]
    rows, cols = np.mgrid[0:d.shape[0]:stride, 0:d.shape[1]:stride]
    z = d[rows, cols]
    ok = np.isfinite(z) & (z > 0)
    return back_project(cols[ok], rows[ok], z[ok], K, X_WC), cols[ok], rows[ok]


def back_project(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray,
                 X_WC: np.ndarray) -> np.ndarray:
    """World points (M, 3) of pixels (``u``, ``v``) at camera depths ``z``."""
    u, v, z = (np.asarray(a, float) for a in (u, v, z))
    K, X = np.asarray(K, float), np.asarray(X_WC, float)
    p_C = np.c_[(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z]
    return p_C @ X[:3, :3].T + X[:3, 3]


def world_image(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
    """(3, H, W): the world point of every pixel of ``depth`` (NaN where it has none)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
    return back_project(u.ravel(), v.ravel(), z.ravel(), K, X_WC).T.reshape(3, h, w)


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point (the mean) per occupied ``voxel``-sized cube."""
    if not len(points):
        return points.reshape(0, 3)
    keys = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), points)
    return sums / counts[:, None]


def outline_mask(outline: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """Boolean image of the filled polygon ``outline`` (P, 2 pixels); all False for None."""
    mask = np.zeros(shape[:2], np.uint8)
    if outline is not None and len(outline) >= 3:
        cv2.fillPoly(mask, [np.round(np.asarray(outline)).astype(np.int32)], 1)
    return mask.astype(bool)


def grown_mask(mask: np.ndarray, grow_px: int) -> np.ndarray:
    """Boolean ``mask`` grown by ``grow_px`` pixels (a round structuring element)."""
    k = 2 * int(grow_px) + 1
    return cv2.dilate(np.asarray(mask).astype(np.uint8),
                      cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0


def seed_pixels(seeds: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """(N, 2) integer (column, row) of the ``seeds`` that lie inside an image of ``shape``."""
    if seeds is None:
        return np.zeros((0, 2), int)
    s = np.round(np.asarray(seeds, float).reshape(-1, 2)).astype(int)
    return s[(s[:, 0] >= 0) & (s[:, 0] < shape[1]) & (s[:, 1] >= 0) & (s[:, 1] < shape[0])]


def side_grow_px(K: np.ndarray, depth: np.ndarray, seeds: np.ndarray | None) -> int:
    """``SIDE_GROW`` in pixels at the seeds' median depth (at least ``OUTLINE_GROW``)."""
    s = seed_pixels(seeds, depth.shape)
    z = depth[s[:, 1], s[:, 0]] if len(s) else np.zeros(0)
    z = z[np.isfinite(z) & (z > 0)]
    if not len(z):
        return OUTLINE_GROW
    return max(OUTLINE_GROW, int(round(float(K[0, 0]) * SIDE_GROW / float(np.median(z)))))


def grown_target(depth: np.ndarray, outline: np.ndarray | None, seeds: np.ndarray,
                 height: np.ndarray | None = None, grow_px: int = OUTLINE_GROW) -> np.ndarray:
    """Boolean image of the target grown from the ``seeds`` pixels (see the module); with
    the pixels' world ``height``, its sides are followed down to ``grow_px`` pixels beyond
    the outline (``descending_sides``)."""
    d = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    jump = np.zeros_like(d)
    for axis in (0, 1):
        step = np.abs(np.diff(d, axis=axis))
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 0)
        jump = np.maximum(jump, np.pad(step, pad))
        pad[axis] = (0, 1)
        jump = np.maximum(jump, np.pad(step, pad))
    outlined = outline_mask(outline, d.shape)
    region = grown_mask(outlined, OUTLINE_GROW) if outlined.any() else outlined
    even = (d > 0) & (jump < EDGE_STEP + EDGE_RELATIVE * d)
    smooth = region & even
    _, labels = cv2.connectedComponents(smooth.astype(np.uint8), connectivity=4)
    s = seed_pixels(seeds, d.shape)
    hit = labels[s[:, 1], s[:, 0]]
    ids, counts = np.unique(hit[hit > 0], return_counts=True)
    keep = ids[counts >= max(2, 0.05 * len(s))]
    target = np.isin(labels, keep)
    if height is not None and grow_px > OUTLINE_GROW and outlined.any():
        band = grown_mask(outlined, grow_px) & ~region & even & np.isfinite(height)
        target = descending_sides(target, height, band, grow_px - OUTLINE_GROW)
        region = region | band
        smooth = smooth | band
    # Edge pixels beside the grown region belong to it unless they are above it.
    near = np.where(target, d, np.inf).astype(np.float32)
    nearest = cv2.erode(near, np.ones((5, 5), np.uint8))
    edge = region & ~smooth & (d > 0) & np.isfinite(nearest)
    return target | (edge & (d >= nearest - EDGE_STEP))


def descending_sides(target: np.ndarray, height: np.ndarray, band: np.ndarray,
                     steps: int) -> np.ndarray:
    """``target`` grown ring by ring (at most ``steps``) into the ``band`` pixels whose world
    ``height`` is at least ``SIDE_DROP`` below the lowest target pixel beside them: a convex
    object's side seen beyond its outline falls away, while a neighbour's flat top or a
    neighbour touching it does not keep falling."""
    kernel = np.ones((3, 3), np.uint8)
    grown = target.copy()
    h = np.where(np.isfinite(height), height, np.inf).astype(np.float32)
    for _ in range(steps):
        lowest = cv2.erode(np.where(grown, h, np.inf).astype(np.float32), kernel)
        ring = band & ~grown & np.isfinite(lowest) & (h <= lowest - SIDE_DROP)
        if not ring.any():
            break
        grown |= ring
    return grown


def sense_cloud(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray, workspace: Workspace,
                target_outline: np.ndarray | None = None, target_depth: float | None = None,
                voxel: float = VOXEL, surface_margin: float = SURFACE_MARGIN,
                seeds: np.ndarray | None = None) -> SceneCloud:
    """The cropped, voxelized cloud of the depth image, target points marked (see module)."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[:, :, 0]
    p, cols, rows = depth_to_points(d, K, X_WC)
    height = np.full(d.shape, np.nan)  # every pixel's world z, from the points just made
    height[rows, cols] = p[:, 2]
    lo, hi = np.asarray(workspace.lo), np.asarray(workspace.hi)
    inside = np.all((p >= lo) & (p <= hi), axis=1)
    p, cols, rows = p[inside], cols[inside], rows[inside]
    region = outline_mask(target_outline, d.shape)
    if seeds is not None and len(seeds):
        target_image = grown_target(d, target_outline, seeds, height,
                                    side_grow_px(K, d, seeds))
    else:
        target_image = region.copy()
        if target_depth is not None:
            target_image &= d >= target_depth - surface_margin
    is_target = target_image[rows, cols]
    target = voxel_downsample(p[is_target], voxel)
    foreign = voxel_downsample(p[~is_target], voxel)
    cover = cover_pixels(d, region, seeds, target_depth)
    return SceneCloud(np.vstack([target, foreign]),
                      np.r_[np.ones(len(target), bool), np.zeros(len(foreign), bool)],
                      _share(cover), footprint(d, K, X_WC, region, seeds, target_depth, voxel),
                      cover_centre(d, K, X_WC, cover))


def footprint(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray, region: np.ndarray,
              seeds: np.ndarray | None = None, target_depth: float | None = None,
              voxel: float = VOXEL) -> np.ndarray | None:
    """World points of ``region`` (the target's outline, hidden part included) at the depth
    of the plane through the ``seeds`` (else ``target_depth``), voxel-downsampled; None when
    neither is known or the region is empty (see the module)."""
    rows, cols = np.nonzero(region[::FOOTPRINT_STRIDE, ::FOOTPRINT_STRIDE])
    if not len(rows):
        return None
    rows, cols = rows * FOOTPRINT_STRIDE, cols * FOOTPRINT_STRIDE
    z = _top_depth(np.asarray(depth, np.float32), seeds, cols, rows, target_depth)
    if z is None:
        return None
    ok = np.isfinite(z) & (z > 0)
    return voxel_downsample(back_project(cols[ok], rows[ok], z[ok], K, X_WC), voxel)


def cover_share(depth: np.ndarray, region: np.ndarray, seeds: np.ndarray | None = None,
                target_depth: float | None = None) -> float | None:
    """Share of the valid pixels of ``region`` (the target's outline) nearer the camera than
    the target's top by more than ``COVER_MARGIN``. The top is the plane fitted to the depth
    at the ``seeds`` (the matched pixels, on the target's visible part: a tilted target's
    own top is not cover, an object lying on it is, even where the grown target took it in),
    else the depth ``target_depth``; None when neither is known or the region is empty."""
    return _share(cover_pixels(depth, region, seeds, target_depth))


def _share(cover: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> float | None:
    return None if cover is None else float(np.count_nonzero(cover[2]) / len(cover[2]))


def cover_pixels(depth: np.ndarray, region: np.ndarray, seeds: np.ndarray | None = None,
                 target_depth: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(cols, rows, is_cover) of the valid pixels of ``region``, cover as in
    ``cover_share``; None when the target's top is unknown or the region has none."""
    d = np.asarray(depth, np.float32)
    valid = region & np.isfinite(d) & (d > 0)
    if not valid.any():
        return None
    rows, cols = np.nonzero(valid)
    top = _top_depth(d, seeds, cols, rows, target_depth)
    if top is None:
        return None
    return cols, rows, d[rows, cols] < top - COVER_MARGIN


def cover_centre(depth: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
                 cover: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                 min_pixels: int = COVER_MIN_PIXELS) -> np.ndarray | None:
    """World centroid of the cover pixels of ``cover`` (``cover_pixels``) at their depth;
    None with fewer than ``min_pixels`` of them."""
    if cover is None or np.count_nonzero(cover[2]) < min_pixels:
        return None
    cols, rows, is_cover = cover
    z = np.asarray(depth, np.float32)[rows[is_cover], cols[is_cover]]
    return back_project(cols[is_cover], rows[is_cover], z, K, X_WC).mean(axis=0)


def _top_depth(d: np.ndarray, seeds: np.ndarray | None, cols: np.ndarray, rows: np.ndarray,
               target_depth: float | None) -> np.ndarray | None:
    """The target's top at pixels (``cols``, ``rows``): ``_seed_plane``'s, else the depth
    ``target_depth`` everywhere; None when neither is known."""
    top = _seed_plane(d, seeds, cols, rows)
    if top is None and target_depth is not None:
        top = np.full(len(rows), float(target_depth))
    return top


def _seed_plane(d: np.ndarray, seeds: np.ndarray | None, cols: np.ndarray,
                rows: np.ndarray) -> np.ndarray | None:
    """Depth at pixels (``cols``, ``rows``) of the plane d = a u + b v + c fitted to the depth
    at ``seeds`` (least squares, refitted once without residuals over ``COVER_MARGIN``);
    None with fewer than 3 valid seeds."""
    if seeds is None or not len(seeds):
        return None
    s = seed_pixels(seeds, d.shape)
    z = d[s[:, 1], s[:, 0]] if len(s) else np.zeros(0)
    ok = np.isfinite(z) & (z > 0)
    A, z = np.c_[s[ok], np.ones(ok.sum())].astype(float), z[ok].astype(float)
    if len(z) < 3:
        return None
    coef = np.linalg.lstsq(A, z, rcond=None)[0]
    keep = np.abs(A @ coef - z) <= COVER_MARGIN
    if keep.sum() >= 3:
        coef = np.linalg.lstsq(A[keep], z[keep], rcond=None)[0]
    return np.c_[cols, rows, np.ones(len(cols))] @ coef
