"""Match-set filters: crop region, sliding-window occlusion test, crossing-line removal,
orientation/scale Hough vote and the paper's few-iteration 4-point RANSAC (Algorithm 1).

Every function takes point arrays and returns index sets or masks; none extracts features.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (pixels, x1/y1 exclusive)


def match_box(pts: np.ndarray, shape: tuple[int, int], margin: float = 0.0,
              quantile: float = 0.0) -> Box:
    """Bounding box of ``pts`` (between the ``quantile`` and ``1 - quantile`` coordinate
    quantiles), grown by ``margin`` pixels and clipped to the image ``shape`` (h, w)."""
    h, w = shape[:2]
    lo = np.quantile(pts, quantile, axis=0) - margin
    hi = np.quantile(pts, 1.0 - quantile, axis=0) + margin
    x0, y0 = max(0, int(math.floor(lo[0]))), max(0, int(math.floor(lo[1])))
    x1, y1 = min(w, int(math.ceil(hi[0])) + 1), min(h, int(math.ceil(hi[1])) + 1)
    return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)


def in_box(pts: np.ndarray, box: Box) -> np.ndarray:
    """Boolean mask of the points inside ``box``."""
    x0, y0, x1, y1 = box
    return (pts[:, 0] >= x0) & (pts[:, 0] < x1) & (pts[:, 1] >= y0) & (pts[:, 1] < y1)


def window_test(pts: np.ndarray, box: Box, shape: tuple[int, int], size: int = 48,
                stride: int = 24, min_count: int = 2) -> tuple[np.ndarray, np.ndarray, int]:
    """The paper's sliding-window occlusion test on matched scene points ``pts``.

    Windows of ``size`` px slide with ``stride`` over ``box``; a window holding <= ``min_count``
    matched points is occluded. Overlapping windows are resolved by ownership: each window
    owns its central ``stride`` x ``stride`` cell (edge windows extend to the box edge), so
    with ``stride == size`` this is the paper's plain partition. Returns (keep mask over
    ``pts``: the point's owning window is not occluded; bool image of ``shape`` marking the
    cells of occluded windows; number of occluded windows).
    """
    x0, y0, x1, y1 = box
    h, w = shape[:2]
    xs = np.arange(x0, max(x0 + 1, x1 - size + stride), stride)
    ys = np.arange(y0, max(y0 + 1, y1 - size + stride), stride)
    ix = np.clip(np.floor(pts[:, 0]).astype(np.int64), 0, w - 1)
    iy = np.clip(np.floor(pts[:, 1]).astype(np.int64), 0, h - 1)
    xe, ye = np.minimum(xs + size, w), np.minimum(ys + size, h)
    # integral image of the point counts over the windows' extent only (local coordinates)
    counts = np.zeros((ye[-1] - y0 + 1, xe[-1] - x0 + 1), dtype=np.int32)
    sel = (ix >= x0) & (ix < xe[-1]) & (iy >= y0) & (iy < ye[-1])
    np.add.at(counts, (iy[sel] - y0 + 1, ix[sel] - x0 + 1), 1)
    integral = counts.cumsum(0).cumsum(1)
    lx, ly, lxe, lye = xs - x0, ys - y0, xe - x0, ye - y0
    per_window = (integral[lye][:, lxe] - integral[ly][:, lxe]
                  - integral[lye][:, lx] + integral[ly][:, lx])
    occluded = per_window <= min_count

    def owner(v, start, n):
        return np.clip((v - start - (size - stride) // 2) // stride, 0, n - 1)

    keep = ~occluded[owner(iy, y0, len(ys)), owner(ix, x0, len(xs))]
    keep &= (ix >= x0) & (ix < x1) & (iy >= y0) & (iy < y1)
    mask = np.zeros((h, w), dtype=bool)
    cols, rows = np.arange(x0, x1), np.arange(y0, y1)
    mask[y0:y1, x0:x1] = occluded[owner(rows, y0, len(ys))[:, None],
                                  owner(cols, x0, len(xs))[None, :]]
    return keep, mask, int(occluded.sum())


def _crossings(a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
    """(N,N) bool: segment i (a0[i]->a1[i]) properly crosses segment j."""
    d = a1 - a0

    def orient(p, q, r):  # sign of cross((q - p), (r - p)) for every pair (i: segment, j: point)
        return np.sign(d[:, None, 0] * (r[None, :, 1] - p[:, None, 1])
                       - d[:, None, 1] * (r[None, :, 0] - p[:, None, 0]))

    o1 = orient(a0, a1, a0)  # side of j's start w.r.t. segment i
    o2 = orient(a0, a1, a1)
    cross = (o1 * o2 < 0)
    x = cross & cross.T
    np.fill_diagonal(x, False)
    return x


def remove_crossings(t_pts: np.ndarray, s_pts: np.ndarray, template_width: float,
                     gap: float = 10.0, max_matches: int = 1500) -> np.ndarray:
    """Paper/Shi et al. mismatch removal: draw template and scene side by side (scene shifted
    right by ``template_width + gap``), then repeatedly drop the match whose connecting line
    crosses the most others until no two lines cross. Returns the kept indices (sorted).

    Only the first ``max_matches`` (caller-ordered) matches are considered, bounding the
    O(N^2) memory; the rest are dropped.
    """
    n = min(len(t_pts), max_matches)
    if n < 2:
        return np.arange(n)
    a0 = np.asarray(t_pts[:n], dtype=float)
    a1 = np.asarray(s_pts[:n], dtype=float) + np.array([template_width + gap, 0.0])
    x = _crossings(a0, a1)
    counts = x.sum(axis=1).astype(np.int64)
    alive = np.ones(n, dtype=bool)
    while True:
        worst = int(np.argmax(np.where(alive, counts, -1)))
        if counts[worst] <= 0:
            break
        alive[worst] = False
        counts -= x[:, worst]
        counts[worst] = -1
    return np.flatnonzero(alive)


def orientation_scale_vote(t_angles: np.ndarray, s_angles: np.ndarray, t_sizes: np.ndarray,
                           s_sizes: np.ndarray, angle_bin_deg: float = 20.0,
                           log_scale_bin: float = math.log(1.5)) -> np.ndarray:
    """Hough vote on each match's orientation difference and log size ratio.

    A correct match of a (locally) similar view changes every keypoint's orientation by the
    same rotation and its size by the same factor, whatever the rotation, so matches far from
    the densest (rotation, scale) cell are mismatches. Votes go to a 2-D histogram with
    half-bin-shifted copies (so a mode on a bin edge is not split); the matches within one bin
    width of the refined mode are kept. Returns the kept indices.
    """
    dth = np.mod(np.asarray(s_angles, float) - np.asarray(t_angles, float), 360.0)
    dls = np.log(np.maximum(s_sizes, 1e-6) / np.maximum(t_sizes, 1e-6))
    if len(dth) == 0:
        return np.zeros(0, dtype=np.int64)
    n_th = max(1, int(round(360.0 / angle_bin_deg)))
    best, mode = -1, (0.0, 0.0)
    for off_t in (0.0, 0.5):
        for off_s in (0.0, 0.5):
            it = np.floor(dth / angle_bin_deg + off_t).astype(np.int64) % n_th
            js = np.floor(dls / log_scale_bin + off_s).astype(np.int64)
            keys = it * 100003 + js
            uniq, counts = np.unique(keys, return_counts=True)
            k = int(np.argmax(counts))
            if counts[k] > best:
                members = keys == uniq[k]
                best, mode = int(counts[k]), (_circ_mean_deg(dth[members]),
                                              float(np.median(dls[members])))
    ang_err = np.abs((dth - mode[0] + 180.0) % 360.0 - 180.0)
    keep = (ang_err <= angle_bin_deg) & (np.abs(dls - mode[1]) <= log_scale_bin)
    return np.flatnonzero(keep)


def _circ_mean_deg(a: np.ndarray) -> float:
    r = np.radians(a)
    return float(np.degrees(math.atan2(np.sin(r).mean(), np.cos(r).mean())) % 360.0)


def few_iteration_ransac(src: np.ndarray, dst: np.ndarray, iterations: int = 5,
                         thresh: float = 3.0, seed: int = 0,
                         refine: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
    """Algorithm 1 steps 2-5: ``iterations`` random 4-point homographies, keep the one with the
    most pairs within ``thresh`` px; with ``refine`` (default) refit on its consensus set by
    least squares. Returns (M or None, inlier bool mask)."""
    n = len(src)
    none = (None, np.zeros(n, dtype=bool))
    if n < 4:
        return none
    rng = np.random.default_rng(seed)
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    best_M, best_in = None, np.zeros(n, dtype=bool)
    for _ in range(int(iterations)):
        idx = rng.choice(n, 4, replace=False)
        try:
            M = cv2.getPerspectiveTransform(src[idx].astype(np.float32),
                                            dst[idx].astype(np.float32))
        except cv2.error:  # degenerate (e.g. collinear) sample
            continue
        if not np.all(np.isfinite(M)) or abs(np.linalg.det(M)) < 1e-12:
            continue
        inl = _reproj_err(M, src, dst) < thresh
        if inl.sum() > best_in.sum():
            best_M, best_in = M, inl
    if best_M is None:
        return none
    if refine and best_in.sum() >= 4:
        M, _ = cv2.findHomography(src[best_in], dst[best_in], 0)
        if M is not None:
            inl = _reproj_err(M, src, dst) < thresh
            if inl.sum() >= best_in.sum():
                best_M, best_in = M, inl
    return best_M, best_in


def _reproj_err(M: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    q = np.c_[src, np.ones(len(src))] @ M.T
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.linalg.norm(q[:, :2] / q[:, 2:3] - dst, axis=1)
    return np.nan_to_num(err, nan=np.inf)
