"""Network input preparation: RG-D image, label-free object crop, resize, rotation augmentation.

* RG-D (as the paper): the blue channel is replaced by depth normalised to 0..255 over the crop
  (near = bright); NaN/0 depth is filled with the crop's median depth. Without depth the blue
  channel is kept (plain RGB input; the RGB-only fallback).
* The square crop comes from the image and depth alone, never from the labels: the scene
  background is the depth image with object-sized near blobs closed away (robust to a tilted
  table and to steps such as table edges); the object is the most central large blob nearer
  than it (not touching the image border). Without usable depth the object is
  what differs from the border colour; failing that, the image centre.
* ``CropTransform`` is the similarity map image -> network input (crop, resize, rotation), with
  its inverse for mapping predicted grasps back to original image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from perception.grasp import Grasp

DEFAULT_SIZE = 227
MIN_CROP_SIDE = 300


@dataclass(frozen=True)
class Region:
    """Square image region: centre (pixels) and side length."""

    cx: float
    cy: float
    side: float


@dataclass(frozen=True)
class CropTransform:
    """Similarity ``p_in = s R(phi) (p - c) + size/2`` from image to network-input pixels."""

    region: Region
    size: int
    rotation: float = 0.0  # radians, image +x towards +y

    @property
    def scale(self) -> float:
        return self.size / self.region.side

    @property
    def matrix(self) -> np.ndarray:
        """2x3 affine matrix image -> input (for cv2.warpAffine)."""
        s, c, r = self.scale, np.array([self.region.cx, self.region.cy]), self.rotation
        rot = s * np.array([[math.cos(r), -math.sin(r)], [math.sin(r), math.cos(r)]])
        return np.hstack([rot, (self.size / 2.0 - rot @ c)[:, None]])

    def rotated(self, angle: float) -> CropTransform:
        """The same crop with an extra rotation (radians) about the crop centre."""
        return CropTransform(self.region, self.size, self.rotation + angle)

    def warp(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """Crop/resize/rotate an image (border pixels replicated outside the image)."""
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.warpAffine(image, self.matrix, (self.size, self.size), flags=flags,
                              borderMode=cv2.BORDER_REPLICATE)

    def _map(self, g: Grasp, m: np.ndarray, scale: float, rotation: float) -> Grasp:
        x, y = m @ np.array([g.x, g.y, 1.0])
        return Grasp(float(x), float(y), g.w * scale, g.h * scale, g.theta + rotation, g.score)

    def to_input(self, g: Grasp) -> Grasp:
        """Map a grasp from image pixels to network-input pixels."""
        return self._map(g, self.matrix, self.scale, self.rotation)

    def to_image(self, g: Grasp) -> Grasp:
        """Map a grasp from network-input pixels back to original image pixels."""
        inv = cv2.invertAffineTransform(self.matrix)
        return self._map(g, inv, 1.0 / self.scale, -self.rotation)


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Mask of usable depth pixels (finite and > 0)."""
    return np.isfinite(depth) & (depth > 0)


def background_depth(depth: np.ndarray, max_object: int = 320, factor: int = 4) -> np.ndarray:
    """Depth with every blob narrower than ``max_object`` pixels removed (the table/scene).

    Objects are local minima of depth; a grey-level closing (dilate then erode) with a disc
    wider than the object removes them while keeping broad structure such as table edges or
    a tilted table. Done at 1/``factor`` resolution; invalid depth counts as far.
    """
    d = np.where(valid_depth(depth), depth, np.nan).astype(np.float32)
    far = float(np.nanmax(d)) if np.isfinite(d).any() else 1.0
    d = np.nan_to_num(d, nan=far)
    h, w = d.shape
    small = cv2.resize(d, (max(1, w // factor), max(1, h // factor)),
                       interpolation=cv2.INTER_AREA)
    k = max(3, (max_object // factor) | 1)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    closed = cv2.morphologyEx(small, cv2.MORPH_CLOSE, disc, borderType=cv2.BORDER_REPLICATE)
    return cv2.resize(closed, (w, h), interpolation=cv2.INTER_LINEAR)


def _central_blob(mask: np.ndarray, min_area: int) -> tuple[int, int, int, int] | None:
    """Box of the most central large blob (area weighted by a Gaussian of the distance to the
    image centre); blobs touching the border or centred in the outer 12-15% are clutter."""
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    h, w = mask.shape
    sigma2 = (0.2 * math.hypot(w, h)) ** 2
    best, best_score = None, 0.0
    for (x, y, bw, bh, area), (cx, cy) in zip(stats[1:], cents[1:], strict=True):
        inner = x > 0 and y > 0 and x + bw < w and y + bh < h
        central = 0.12 * w < cx < 0.88 * w and 0.15 * h < cy < 0.85 * h
        score = area * math.exp(-((cx - w / 2) ** 2 + (cy - h / 2) ** 2) / sigma2)
        if inner and central and area >= min_area and score > best_score:
            best, best_score = (int(x), int(y), int(bw), int(bh)), score
    return best


def foreground_box(rgb: np.ndarray, depth: np.ndarray | None,
                   margin: float = 0.008) -> tuple[int, int, int, int] | None:
    """Bounding box (x, y, w, h) of the object from depth (above the table) or colour."""
    h, w = rgb.shape[:2]
    min_area = max(30, h * w // 2000)
    if depth is not None and valid_depth(depth).mean() > 0.2:
        with np.errstate(invalid="ignore"):
            above = valid_depth(depth) & (depth < background_depth(depth) - margin)
        box = _central_blob(above, min_area)
        if box is not None:
            return box
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    border = np.concatenate([lab[:8].reshape(-1, 3), lab[-8:].reshape(-1, 3),
                             lab[:, :8].reshape(-1, 3), lab[:, -8:].reshape(-1, 3)])
    diff = np.linalg.norm(lab - np.median(border, axis=0), axis=2)
    return _central_blob(diff > 25.0, min_area)


def object_region(rgb: np.ndarray, depth: np.ndarray | None,
                  min_side: float = MIN_CROP_SIDE) -> Region:
    """Square region around the object, from image/depth only (never from labels)."""
    h, w = rgb.shape[:2]
    box = foreground_box(rgb, depth)
    if box is None:
        return Region(w / 2.0, h / 2.0, float(min(h, w)))
    x, y, bw, bh = box
    side = float(np.clip(1.25 * max(bw, bh) + 16, min_side, max(h, w)))
    return Region(x + bw / 2.0, y + bh / 2.0, side)


def rgd_image(rgb: np.ndarray, depth: np.ndarray | None,
              region: Region | None = None) -> np.ndarray:
    """RG-D uint8 image: blue <- depth normalised to 0..255 over ``region`` (near = 255).

    With ``depth=None`` the RGB image is returned unchanged (RGB-only fallback).
    """
    out = np.array(rgb, dtype=np.uint8, copy=True)
    if depth is None:
        return out
    d = np.asarray(depth, dtype=np.float32)
    ok = valid_depth(d)
    if not ok.any():
        out[..., 2] = 0
        return out
    win = ok
    if region is not None:
        h, w = d.shape
        x0, x1 = int(max(0, region.cx - region.side / 2)), int(min(w, region.cx + region.side / 2))
        y0, y1 = int(max(0, region.cy - region.side / 2)), int(min(h, region.cy + region.side / 2))
        win = np.zeros_like(ok)
        win[y0:y1, x0:x1] = ok[y0:y1, x0:x1]
        if not win.any():
            win = ok
    lo, med, hi = np.percentile(d[win], [1.0, 50.0, 99.0])
    filled = np.where(ok, d, med)
    scaled = (hi - filled) / max(hi - lo, 1e-6)
    out[..., 2] = np.clip(scaled * 255.0, 0, 255).astype(np.uint8)
    return out


def prepare(rgb: np.ndarray, depth: np.ndarray | None, size: int = DEFAULT_SIZE,
            rotation: float = 0.0, min_side: float = MIN_CROP_SIDE
            ) -> tuple[np.ndarray, CropTransform]:
    """Network input (size x size x 3 uint8 RG-D) and the transform image -> input."""
    region = object_region(rgb, depth, min_side)
    tf = CropTransform(region, size, rotation)
    return tf.warp(rgd_image(rgb, depth, region)), tf


def augment(image: np.ndarray, grasps: list[Grasp], angle: float) -> tuple[np.ndarray,
                                                                           list[Grasp]]:
    """Rotate a square input image about its centre by ``angle`` with its rectangles."""
    n = image.shape[0]
    tf = CropTransform(Region(n / 2.0, n / 2.0, float(n)), n, angle)
    return tf.warp(image), [tf.to_input(g) for g in grasps]
