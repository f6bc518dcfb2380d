"""SIFT keypoints + descriptors, computed once per image and kept as plain arrays.

``Features`` holds everything the matchers need (positions, sizes, orientations and
descriptors) as numpy arrays, so a template's features can be saved to ``.npz`` and a scene's
features can be shared by every template and every sliding window without re-extraction.
``kind`` names the extractor (``"sift"`` here; ``"xfeat"`` from ``perception.matching.xfeat``):
features of different kinds are never matched against each other.
``SceneFeatureCache`` extracts one image's features once per extractor (``FeatureSource``:
every ``perception.matching`` matcher is one), so matchers that read the same kind share them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

RATIO = 0.75  # Lowe's ratio test threshold (the paper's "original SIFT")


@dataclass(frozen=True)
class Features:
    """Features of one image: ``pts`` (N,2) x/y pixels, ``sizes`` (N,) keypoint diameters,
    ``angles`` (N,) OpenCV orientations in degrees, ``descriptors`` (N,D) float32 (D = 128 for
    SIFT); ``kind`` names the extractor."""

    pts: np.ndarray
    sizes: np.ndarray
    angles: np.ndarray
    descriptors: np.ndarray
    image_shape: tuple[int, int]  # (height, width) of the source image
    kind: str = "sift"

    def __len__(self) -> int:
        return int(self.pts.shape[0])

    def subset(self, idx: np.ndarray) -> Features:
        """The features at ``idx`` (an index array or boolean mask)."""
        return Features(self.pts[idx], self.sizes[idx], self.angles[idx],
                        self.descriptors[idx], self.image_shape, self.kind)

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays for ``np.savez`` (keys ``{prefix}pts`` ... ``{prefix}image_shape``)."""
        return {f"{prefix}pts": self.pts, f"{prefix}sizes": self.sizes,
                f"{prefix}angles": self.angles, f"{prefix}descriptors": self.descriptors,
                f"{prefix}image_shape": np.asarray(self.image_shape, dtype=np.int64)}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "", descriptor_dim: int = 128,
                    kind: str = "sift") -> Features:
        """Inverse of :meth:`to_arrays` (``descriptor_dim`` and ``kind`` of the stored
        features); raises ``KeyError``/``ValueError`` on bad arrays."""
        pts = np.asarray(arrays[f"{prefix}pts"], dtype=np.float32).reshape(-1, 2)
        n = pts.shape[0]
        sizes = np.asarray(arrays[f"{prefix}sizes"], dtype=np.float32).reshape(n)
        angles = np.asarray(arrays[f"{prefix}angles"], dtype=np.float32).reshape(n)
        desc = np.asarray(arrays[f"{prefix}descriptors"], dtype=np.float32).reshape(
            n, descriptor_dim)
        h, w = (int(v) for v in np.asarray(arrays[f"{prefix}image_shape"]).reshape(2))
        return cls(pts, sizes, angles, desc, (h, w), kind)

    @classmethod
    def empty(cls, image_shape: tuple[int, int], descriptor_dim: int = 128,
              kind: str = "sift") -> Features:
        """No features (of ``kind``, with ``descriptor_dim``-long descriptors)."""
        z = np.zeros(0, np.float32)
        return cls(np.zeros((0, 2), np.float32), z, z.copy(),
                   np.zeros((0, descriptor_dim), np.float32), image_shape, kind)


# Both sides use the same type; the aliases document which image a value came from.
TemplateFeatures = Features
SceneFeatures = Features


class FeatureSource(Protocol):
    """An extractor (every ``perception.matching`` matcher is one): the ``Features.kind`` it
    makes, a versioned key of its settings (equal keys make equal features), and its scene
    and template extractors."""

    feature_kind: str
    feature_key: str

    def extract(self, image: np.ndarray, mask: np.ndarray | None = None) -> Features: ...

    def extract_template(self, image: np.ndarray,
                         mask: np.ndarray | None = None) -> Features: ...


class SceneFeatureCache:
    """One scene image's features, extracted once per ``feature_key`` (SIFT once for sift,
    paper and ours; XFeat once for xfeat and xfeat+lg); ``seconds(source)`` is how long that
    extraction took."""

    def __init__(self, image: np.ndarray) -> None:
        self.image = image
        self._features: dict[str, tuple[Features, float]] = {}

    def get(self, source: FeatureSource) -> Features:
        """``source``'s features of the image (extracted on the first request for its key)."""
        key = str(source.feature_key)
        if key not in self._features:
            t0 = time.perf_counter()
            feats = source.extract(self.image)
            self._features[key] = (feats, time.perf_counter() - t0)
        return self._features[key][0]

    def seconds(self, source: FeatureSource) -> float:
        """Wall time of ``source``'s extraction (0 before :meth:`get`)."""
        hit = self._features.get(str(source.feature_key))
        return 0.0 if hit is None else hit[1]


def to_gray(image: np.ndarray) -> np.ndarray:
    """8-bit greyscale view of an RGB/RGBA/grey image (uint8 or float in [0, 1])."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.dtype != np.uint8:
        scale = 255.0 if np.nanmax(img) <= 1.0 else 1.0
        img = np.clip(np.nan_to_num(img.astype(np.float32)) * scale, 0, 255).astype(np.uint8)
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(img)


def extract(image: np.ndarray, mask: np.ndarray | None = None,
            n_features: int = 0) -> Features:
    """Detect SIFT keypoints and descriptors once (``mask``: nonzero = where to detect)."""
    gray = to_gray(image)
    m = None if mask is None else (np.asarray(mask) > 0).astype(np.uint8) * 255
    sift = cv2.SIFT_create(nfeatures=int(n_features))
    kps, desc = sift.detectAndCompute(gray, m)
    if not kps or desc is None:
        return Features.empty(gray.shape[:2])
    pts = np.array([k.pt for k in kps], dtype=np.float32)
    sizes = np.array([k.size for k in kps], dtype=np.float32)
    angles = np.array([k.angle for k in kps], dtype=np.float32)
    return Features(pts, sizes, angles, desc.astype(np.float32), gray.shape[:2])


def ratio_match(a: Features, b: Features, ratio: float = RATIO,
                method: str = "bf") -> np.ndarray:
    """Lowe ratio-test matches from ``a`` to ``b`` as an (K,2) int array of (a idx, b idx).

    ``method`` is ``"bf"`` (exact, deterministic) or ``"flann"`` (kd-tree, faster on big sets).
    A ``b`` feature claimed by several ``a`` features keeps only its best match.
    """
    if len(a) == 0 or len(b) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if method == "flann":
        matcher = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
    elif method == "bf":
        matcher = cv2.BFMatcher(cv2.NORM_L2)
    else:
        raise ValueError(f"unknown descriptor matcher {method!r} (use 'bf' or 'flann')")
    knn = matcher.knnMatch(a.descriptors, b.descriptors, k=2)
    rows = [(m[0].queryIdx, m[0].trainIdx, m[0].distance) for m in knn
            if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    if not rows:
        return np.zeros((0, 2), dtype=np.int64)
    arr = np.array(rows)
    order = np.argsort(arr[:, 2], kind="stable")
    _, first = np.unique(arr[order, 1], return_index=True)
    keep = np.sort(order[first])
    return arr[keep, :2].astype(np.int64)
